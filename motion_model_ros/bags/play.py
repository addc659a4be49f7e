"""
Playing a bag over DDS with rclpy: raw CDR, recorded timing, recorded offered QoS.

Part of ``motion_model_replay`` (:mod:`.replay`): :class:`BagPlayer` publishes a bag's messages
unchanged, with the recorded timing scaled by ``rate`` (or as fast as possible) and with each
topic's recorded offered QoS (:func:`~.qos.qos_from_offered`), so a best-effort ``/odom`` is
replayed best effort.
"""

from dataclasses import dataclass, field
import math
from pathlib import Path
import sys
import threading
import time
from typing import Any, Callable, Dict, Iterator, List, Optional, Sequence, TextIO, Tuple

from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from ..ros.interface import absolute_topic
from ..errors import one_line
from ..ros.messages import NS
from .errors import BagError
from .open import open_bag, PathLike
from .qos import parse_offered_qos, qos_from_offered
from .record import load_message_class

PROG = 'motion_model_replay'
#: Wall time to keep waiting after the subscriber count is reached (s): the subscriber side
#: may match our writer after our writer matched it, and best-effort samples sent before that
#: are lost (on a loaded 2-core machine the node's side came more than 0.3 s later).
SUBSCRIBER_GRACE = 1.0
#: After the last message, the longest total wait for reliable acknowledgements (s): the tail
#: of a reliable topic must not be lost because the publisher went away.  Fast DDS often
#: acknowledges only on its next heartbeat, so this wait usually runs to its end.
ACK_TIMEOUT = 0.5
#: After the last message, how long best-effort topics keep their publisher (s). There is no
#: acknowledgement to wait for, and a reader that had not yet fetched the last sample from
#: the publisher's shared memory lost it when the player exited at once (seen on a loaded
#: 2-core machine: the last /odom message of a replay missing).
BEST_EFFORT_LINGER = 0.3
#: In --fast mode, wall time yielded after every message (s).  Measured on a 2-core machine
#: with a Python subscriber of depth 10: 0 gives ~6600 msgs/s but drops ~2.5% of reliable
#: samples (reader keep-last overflow while the subscriber stalls); 200 us gives ~2000-2800
#: msgs/s and no drops in repeated runs.
FAST_YIELD = 200e-6
#: Period of the progress line (s).
PROGRESS_PERIOD = 1.0
#: Longest sleep between checks for stop requests and clock ticks while waiting (s).
MAX_SLEEP = 0.05


@dataclass
class PlayTopic:
    """One topic to play: bag name, published name, type, class, QoS and message count."""

    topic: str
    out_topic: str
    msgtype: str
    msg_class: type
    qos: QoSProfile
    count: int
    connections: list = field(default_factory=list, repr=False)
    publisher: object = field(default=None, repr=False)
    published: int = 0


def plan_topics(reader: Any, topics: Optional[Sequence[str]] = None,
                remap: Optional[Dict[str, str]] = None,
                skip_unknown: bool = False,
                warn: Callable[[str], None] = lambda text: None) -> List[PlayTopic]:
    """
    Choose the bag topics to play and resolve their message classes and QoS.

    :param reader: an open rosbags ``Reader``.
    :param topics: bag topic names to play; default all.
    :param remap: bag topic name -> published topic name.
    :param skip_unknown: skip topics whose message type is not installed instead of failing.
    :param warn: called with a one-line warning for each skipped topic.

    :raises BagError: a requested topic is missing, a type is unknown, or nothing is left.
    """
    remap = {absolute_topic(k): absolute_topic(v) for k, v in (remap or {}).items()}
    by_topic: Dict[str, list] = {}
    for conn in reader.connections:
        by_topic.setdefault(conn.topic, []).append(conn)
    if topics:
        wanted = [absolute_topic(t) for t in topics]
        missing = [t for t in wanted if t not in by_topic]
        if missing:
            raise BagError(f'topic(s) {", ".join(missing)} not in the bag (it has '
                           f'{", ".join(sorted(by_topic)) or "no topics"})')
        names = list(dict.fromkeys(wanted))
    else:
        names = sorted(by_topic)
    unknown_remaps = [t for t in remap if t not in names]
    if unknown_remaps:
        raise BagError(f'--remap source(s) {", ".join(unknown_remaps)} not among the '
                       'played topics')
    plans = []
    for name in names:
        conns = by_topic[name]
        msgtypes = {c.msgtype for c in conns}
        if len(msgtypes) != 1:
            raise BagError(f'topic {name} has several message types in the bag: '
                           f'{", ".join(sorted(msgtypes))}')
        msgtype = msgtypes.pop()
        try:
            cls = load_message_class(msgtype)
        except BagError as exc:
            if skip_unknown:
                warn(f'skipping topic {name}: {exc}')
                continue
            raise BagError(f'topic {name}: {exc} (use --topics to leave it out, or '
                           '--skip-unknown)') from None
        offers = []
        for conn in conns:
            ext = getattr(conn, 'ext', None)
            offered = getattr(ext, 'offered_qos_profiles', None)
            offers.extend(parse_offered_qos(offered))
        plans.append(PlayTopic(
            topic=name, out_topic=remap.get(name, name), msgtype=msgtype, msg_class=cls,
            qos=qos_from_offered(offers), count=sum(c.msgcount for c in conns),
            connections=conns))
    if not plans:
        raise BagError('no topics to play')
    outs = [p.out_topic for p in plans]
    if len(set(outs)) != len(outs):
        raise BagError('two played topics would be published under the same name')
    return plans


# --------------------------------------------------------------------------------------------
# Playing


@dataclass
class PlayStats:
    """
    Outcome of one playback.

    ``wall_time`` and ``bag_time`` are the spans (s) from the first to the last published
    message; ``rate_achieved`` is their ratio; ``mean_lateness`` and ``max_lateness`` (s) say
    how much later than scheduled messages went out in timed mode (0 in --fast mode);
    ``ack_wait`` (s) is the time spent at the end waiting for reliable acknowledgements.
    """

    published: int = 0
    per_topic: Dict[str, int] = field(default_factory=dict)
    wall_time: float = 0.0
    bag_time: float = 0.0
    rate_achieved: float = 0.0
    mean_lateness: float = 0.0
    max_lateness: float = 0.0
    clock_published: int = 0
    ack_wait: float = 0.0
    interrupted: bool = False

    @property
    def throughput(self) -> float:
        """Messages per wall-clock second."""
        return self.published / self.wall_time if self.wall_time > 0 else 0.0


class ProgressReporter:
    """Prints a progress line to ``stream`` at most every ``period`` s."""

    def __init__(self, total: int, bag_span: float, rate: Optional[float],
                 stream: TextIO = sys.stderr, period: float = PROGRESS_PERIOD) -> None:
        self.total = max(total, 1)
        self.bag_span = bag_span
        self.rate = rate
        self.stream = stream
        self.period = period
        self._last = None

    def update(self, published: int, bag_elapsed: float, wall_elapsed: float,
               force: bool = False) -> None:
        now = time.monotonic()
        if not force and self._last is not None and now - self._last < self.period:
            return
        if self._last is None and not force:
            self._last = now
            return
        self._last = now
        factor = bag_elapsed / wall_elapsed if wall_elapsed > 0 else 0.0
        if self.rate is None:  # fast mode: extrapolate from the message rate
            eta = ((self.total - published) * wall_elapsed / published) if published else 0.0
        else:
            eta = max(0.0, self.bag_span - bag_elapsed) / self.rate
        percent = 100.0 * published / self.total
        print(f'[{PROG}] {percent:5.1f}% {published}/{self.total} msgs, bag '
              f'{bag_elapsed:.1f}/{self.bag_span:.1f} s, rate {factor:.2f}x, ETA {eta:.1f} s',
              file=self.stream, flush=True)


class BagPlayer:
    """
    Publishes a bag's messages with rclpy: raw CDR, recorded timing and offered QoS.

    Construct it (this opens the bag and checks topics and types without touching ROS), call
    ``create_publishers(node)``, optionally ``wait_for_subscribers``, then ``play()``.
    ``now_ns()`` is the current bag time (what ``/clock`` says when ``clock`` is on).
    """

    def __init__(self, bag: PathLike, topics: Optional[Sequence[str]] = None, rate: float = 1.0,
                 fast: bool = False, clock: bool = False, clock_rate: float = 100.0,
                 remap: Optional[Dict[str, str]] = None, skip_unknown: bool = False,
                 progress: bool = False, stream: TextIO = sys.stderr) -> None:
        """
        Open ``bag`` and plan playback.

        :param bag: rosbag2 directory (or a .db3/.mcap file).
        :param topics: bag topics to play (default all).
        :param rate: playback speed factor (bag s per wall s); ignored with ``fast``.
        :param fast: publish as fast as possible, in order.
        :param clock: publish ``rosgraph_msgs/Clock`` on ``/clock`` in bag time.
        :param clock_rate: ``/clock`` rate (Hz of wall time), besides one before every message.
        :param remap: bag topic -> published topic.
        :param skip_unknown: skip topics of uninstalled message types instead of failing.
        :param progress: print a progress line every second on ``stream``.
        :param stream: where progress and warnings go.

        :raises BagError: bad arguments, unreadable bag, missing topic or unknown type.
        """
        if not fast and not (rate > 0.0 and math.isfinite(rate)):
            raise BagError(f'--rate must be a positive number, got {rate}')
        if clock and not (clock_rate > 0.0 and math.isfinite(clock_rate)):
            raise BagError(f'--clock-rate must be a positive number, got {clock_rate}')
        self.path = Path(bag)
        self.rate = float(rate)
        self.fast = fast
        self.clock = clock
        self.clock_period = 1.0 / clock_rate if clock else None
        self.progress = progress
        self.stream = stream
        self.reader = open_bag(self.path)
        try:
            self.topics = plan_topics(self.reader, topics, remap, skip_unknown, self._warn)
        except BaseException:
            self.reader.close()
            raise
        self.total = sum(t.count for t in self.topics)
        self.start_ns = self.reader.start_time if self.reader.message_count else 0
        self.end_ns = max(self.start_ns, self.reader.end_time - 1)
        self._by_topic = {t.topic: t for t in self.topics}
        self._node = None
        self._clock_pub = None
        self._clock_msg = None
        # Bag-time timeline: now = max(floor, min(cap, t0 + (monotonic - wall0) * speed)).
        self._timeline = (time.monotonic(), self.start_ns, 0.0, self.start_ns)
        self._floor = self.start_ns
        self._last_publish_wall = -math.inf  # time.monotonic() of the last message played
        self._next_tick = None
        self.stats = PlayStats(per_topic={t.topic: 0 for t in self.topics})

    def _warn(self, text: str) -> None:
        print(f'[{PROG}] warning: {text}', file=self.stream, flush=True)

    # -- ROS side ------------------------------------------------------------------------------

    def create_publishers(self, node: Node) -> None:
        """Create one publisher per played topic (and ``/clock``) on ``node``."""
        self._node = node
        for topic in self.topics:
            try:
                topic.publisher = node.create_publisher(topic.msg_class, topic.out_topic,
                                                        topic.qos)
            except Exception as exc:  # noqa: B902 - rclpy raises assorted errors
                raise BagError(f'cannot publish {topic.out_topic} ({topic.msgtype}): '
                               f'{one_line(exc)}') from None
        if self.clock:
            from rosgraph_msgs.msg import Clock
            self._clock_msg = Clock()
            self._clock_pub = node.create_publisher(
                Clock, '/clock', QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                                            durability=DurabilityPolicy.VOLATILE))

    def destroy_publishers(self) -> None:
        """Destroy the publishers created by ``create_publishers``."""
        if self._node is None:
            return
        for topic in self.topics:
            if topic.publisher is not None:
                self._node.destroy_publisher(topic.publisher)
                topic.publisher = None
        if self._clock_pub is not None:
            self._node.destroy_publisher(self._clock_pub)
            self._clock_pub = None

    def close(self) -> None:
        """Destroy publishers and close the bag."""
        self.destroy_publishers()
        if self.reader.is_open:
            self.reader.close()

    def wait_for_subscribers(self, count: int, timeout: float,
                             stop: Optional[threading.Event] = None) -> None:
        """
        Block until every played topic has at least ``count`` matched subscriptions.

        :raises BagError: not reached within ``timeout`` s.
        """
        if count <= 0:
            return
        deadline = time.monotonic() + timeout
        while True:
            have = {t.out_topic: t.publisher.get_subscription_count() for t in self.topics}
            if all(n >= count for n in have.values()):
                break
            if time.monotonic() >= deadline:
                short = ', '.join(f'{k} has {n}' for k, n in have.items() if n < count)
                raise BagError(f'timed out after {timeout:g} s waiting for {count} '
                               f'subscriber(s): {short}')
            if stop is not None and stop.is_set():
                return
            time.sleep(0.02)
        time.sleep(SUBSCRIBER_GRACE)

    # -- Bag time ------------------------------------------------------------------------------

    def now_ns(self) -> int:
        """Return the current bag time (ns since the epoch of the bag's stamps)."""
        wall0, t0, speed, cap = self._timeline
        value = t0 + int((time.monotonic() - wall0) * speed * NS) if speed else t0
        return max(self._floor, min(cap, value))

    def _set_timeline(self, wall0: float, t0: int, speed: float, cap: int) -> None:
        self._timeline = (wall0, t0, speed, cap)

    def _publish_clock(self, stamp: int) -> None:
        stamp = max(stamp, self._floor)
        self._floor = stamp
        if self._clock_pub is None:
            return
        msg = self._clock_msg
        msg.clock.sec = int(stamp // NS)
        msg.clock.nanosec = int(stamp % NS)
        self._clock_pub.publish(msg)
        self.stats.clock_published += 1

    # -- Playback ------------------------------------------------------------------------------

    def _messages(self) -> Iterator[Tuple[str, int, bytes]]:
        conns = [c for t in self.topics for c in t.connections]
        try:
            for conn, stamp, data in self.reader.messages(connections=conns):
                yield conn.topic, stamp, data
        except BagError:
            raise
        except Exception as exc:  # noqa: B902 - storage errors of any kind mid-bag
            raise BagError(f'cannot read bag {str(self.path)!r} after '
                           f'{self.stats.published} messages: {one_line(exc)}') from None

    def _sleep_until(self, target: float, stop: Optional[threading.Event]) -> bool:
        """Sleep until monotonic time ``target``, ticking ``/clock``; False if stopped."""
        while True:
            now = time.monotonic()
            if stop is not None and stop.is_set():
                return False
            if self.clock:
                if self._next_tick is None or self._next_tick < now - self.clock_period:
                    self._next_tick = now + self.clock_period  # (re)start the tick grid
                elif now >= self._next_tick:
                    self._publish_clock(self.now_ns())
                    self._next_tick += self.clock_period
            if now >= target:
                return True
            wake = min(target, now + MAX_SLEEP)
            if self._next_tick is not None:
                wake = min(wake, self._next_tick)
            time.sleep(max(0.0, wake - now))

    def play(self, stop: Optional[threading.Event] = None) -> PlayStats:
        """
        Publish every message of the played topics in bag order.

        Timed mode sleeps until each message's bag time scaled by ``rate``; a late message goes
        out at once and the schedule is kept (no catching up by skipping).  ``--fast`` mode
        publishes back to back, yielding ``FAST_YIELD`` s of wall time after each message.
        At the end, waits up to ``ACK_TIMEOUT`` s for reliable readers to acknowledge.

        :returns: ``PlayStats``; ``interrupted`` is set if ``stop`` was set (or Ctrl-C came)
            before the end.

        :raises BagError: the bag cannot be read to the end.
        """
        stats = self.stats
        speed = 0.0 if self.fast else self.rate
        reporter = (ProgressReporter(self.total, (self.end_ns - self.start_ns) / NS,
                                     None if self.fast else self.rate, self.stream)
                    if self.progress else None)
        t0 = None
        wall0 = first_wall = last_wall = time.monotonic()
        first_stamp = last_stamp = self.start_ns
        lateness_sum = 0.0
        finished = False
        try:
            for topic_name, stamp, data in self._messages():
                if stop is not None and stop.is_set():
                    break
                topic = self._by_topic[topic_name]
                if t0 is None:
                    t0 = first_stamp = last_stamp = stamp
                    wall0 = time.monotonic()
                    self._set_timeline(wall0, t0, speed, stamp)
                    self._publish_clock(stamp)
                if self.fast:
                    now = max(stamp, self._floor)
                    self._set_timeline(wall0, now, 0.0, now)
                else:
                    target = wall0 + (stamp - t0) / NS / self.rate
                    self._set_timeline(wall0, t0, speed, max(stamp, self._floor))
                    if not self._sleep_until(target, stop):
                        break
                    late = time.monotonic() - target
                    lateness_sum += late
                    stats.max_lateness = max(stats.max_lateness, late)
                self._publish_clock(stamp)
                topic.publisher.publish(data if isinstance(data, bytes) else bytes(data))
                last_wall = time.monotonic()
                if stats.published == 0:
                    first_wall = last_wall
                last_stamp = max(last_stamp, stamp)
                topic.published += 1
                stats.published += 1
                stats.per_topic[topic_name] += 1
                if self.fast:
                    time.sleep(FAST_YIELD)
                if reporter is not None:
                    reporter.update(stats.published, (stamp - first_stamp) / NS,
                                    last_wall - first_wall)
            else:
                finished = True
        finally:
            stats.interrupted = not finished
            stats.wall_time = last_wall - first_wall
            stats.bag_time = (last_stamp - first_stamp) / NS
            stats.rate_achieved = (stats.bag_time / stats.wall_time
                                   if stats.wall_time > 0 else 0.0)
            if not self.fast and stats.published:
                stats.mean_lateness = lateness_sum / stats.published
            # From here on bag time runs on from the last message at the playback rate.
            end = max(last_stamp, self._floor)
            self._set_timeline(time.monotonic(), end, 1.0 if self.fast else self.rate,
                               2**63 - 1)
        if finished:
            ack_start = time.monotonic()
            deadline = ack_start + ACK_TIMEOUT
            for topic in self.topics:  # let reliable readers fetch the tail
                left = deadline - time.monotonic()
                if left > 0 and topic.publisher is not None and \
                        topic.qos.reliability == ReliabilityPolicy.RELIABLE:
                    topic.publisher.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9)))
            stats.ack_wait = time.monotonic() - ack_start
        self._last_publish_wall = last_wall
        if reporter is not None and stats.published:
            reporter.update(stats.published, stats.bag_time, stats.wall_time, force=True)
        return stats

    def settle(self, seconds: float, stop: Optional[threading.Event] = None) -> None:
        """Wait ``seconds`` of wall time after playback, bag time (and /clock) running on."""
        if seconds > 0:
            self._sleep_until(time.monotonic() + seconds, stop)

    def linger(self, stop: Optional[threading.Event] = None) -> None:
        """
        Keep best-effort publishers :data:`BEST_EFFORT_LINGER` s after the last message.

        A grace period of the transport before the publishers go away, not bag time: /clock
        does not run on. A no-op when that long has passed already (e.g. in :meth:`settle`)
        or every played topic is reliable (:meth:`play` waited for their acknowledgements).
        """
        if not any(topic.publisher is not None
                   and topic.qos.reliability != ReliabilityPolicy.RELIABLE
                   for topic in self.topics):
            return
        left = self._last_publish_wall + BEST_EFFORT_LINGER - time.monotonic()
        if left > 0:
            if stop is not None:
                stop.wait(left)
            else:
                time.sleep(left)
