"""
Replay rosbag2 recordings over DDS with rclpy, and record topics back into a new bag.

This replaces ``ros2 bag play`` / ``ros2 bag record`` where no rosbag2 install exists (e.g. a
venv with ROS 2 from PyPI wheels).  Bags are read with ``rosbags`` (sqlite3 and MCAP storage,
bag format versions 4 to 9); every message's raw CDR bytes are published unchanged, with the
recorded timing scaled by ``--rate`` (or as fast as possible with ``--fast``) and with each
topic's recorded offered QoS, so a best-effort ``/odom`` is replayed best effort.

Usage::

    motion_model_replay BAG [--topics /odom /cmd_vel ...] [--rate 1.0] [--fast]
        [--clock] [--clock-rate 100] [--remap /odom:=/robot/odom]
        [--wait-for-subscribers N] [--wait-timeout S] [--settle S] [--quiet]
        [--record OUT_BAG] [--record-topics particlecloud pose_estimate]
        [--record-types particlecloud:=geometry_msgs/msg/PoseArray]
        [--record-storage sqlite3|mcap]

With ``--record`` each received message is stamped with its receive time in bag time (the
input bag's timeline as played, i.e. the ``/clock`` time with ``--clock``), so input and output
bags line up.

Exit codes: 0 success; 1 internal error; 2 bad arguments or bag (missing, corrupt, unknown
message type, missing topic, output exists, subscriber wait timed out), reported in one line on
stderr; 130 interrupted by SIGINT/SIGTERM (the recording made so far is closed and kept).

The tool does not set any ROS environment variable: the DDS discovery range and domain come
from the caller's environment, so on a robot it talks to the network as configured.
"""

import argparse
from dataclasses import dataclass, field
import importlib
import math
import os
from pathlib import Path
import queue
import shutil
import sys
import threading
import time
from typing import (
    Callable, Dict, Iterable, Iterator, List, Optional, Sequence, TextIO, Tuple, Union)

import rclpy
from rclpy.context import Context
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rosbags.interfaces import (
    Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime)
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.typesys import get_typestore, Stores

from . import cli_common
from .cli_common import one_line, run_tool, ToolError

PROG = 'motion_model_replay'
#: History depth used when a bag records none (Humble-era bags record depth 0).
DEFAULT_DEPTH = 10
#: Subscription depth of the recorder: deep, so a burst in --fast mode is not overwritten.
RECORD_DEPTH = 1000
#: Wall time to keep waiting after the subscriber count is reached (s): the subscriber side
#: may match our writer a little after our writer matched it, and best-effort samples sent
#: before that are lost.
SUBSCRIBER_GRACE = 0.3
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

PathLike = Union[str, os.PathLike]
_STORAGES = {'sqlite3': StoragePlugin.SQLITE3, 'mcap': StoragePlugin.MCAP}
_NS = 1_000_000_000


class ReplayError(ToolError):
    """A user-facing error: one line on stderr, exit code 2."""


# --------------------------------------------------------------------------------------------
# QoS


_RELIABILITY_NAMES = {
    'system_default': 'default', 'reliable': 'reliable', 'best_effort': 'best_effort',
    'unknown': 'default', 'best_available': 'default',
}
_RELIABILITY_INTS = {0: 'default', 1: 'reliable', 2: 'best_effort', 3: 'default', 4: 'default'}
_DURABILITY_NAMES = {
    'system_default': 'default', 'transient_local': 'transient_local', 'volatile': 'volatile',
    'unknown': 'default', 'best_available': 'default',
}
_DURABILITY_INTS = {0: 'default', 1: 'transient_local', 2: 'volatile', 3: 'default',
                    4: 'default'}
_HISTORY_NAMES = {'system_default': 'default', 'keep_last': 'keep_last',
                  'keep_all': 'keep_all', 'unknown': 'default'}
_HISTORY_INTS = {0: 'default', 1: 'keep_last', 2: 'keep_all', 3: 'default'}


def _policy(value: object, names: Dict[str, str], ints: Dict[int, str]) -> str:
    """Normalise one QoS policy given as an rosbags enum, an int or a (rmw) name."""
    if hasattr(value, 'name') and not isinstance(value, (int, str)):  # enum member
        value = value.name
    if isinstance(value, bool):
        return 'default'
    if isinstance(value, int):
        return ints.get(value, 'default')
    if isinstance(value, str):
        text = value.strip().lower()
        if text.lstrip('-').isdigit():
            return ints.get(int(text), 'default')
        for prefix in ('rmw_qos_policy_reliability_', 'rmw_qos_policy_durability_',
                       'rmw_qos_policy_history_'):
            if text.startswith(prefix):
                text = text[len(prefix):]
        return names.get(text, 'default')
    return 'default'


@dataclass(frozen=True)
class OfferedQos:
    """
    One recorded offered QoS profile, normalised.

    Each policy is ``'default'`` when the bag says system default, unknown or best available.
    ``depth`` is the history depth (0 when not recorded).
    """

    reliability: str = 'default'
    durability: str = 'default'
    history: str = 'default'
    depth: int = 0


def parse_offered_qos(profiles: object) -> List[OfferedQos]:
    """
    Parse ``offered_qos_profiles`` in any form a bag or rosbags version exposes.

    Accepts a list of rosbags ``Qos`` tuples (what rosbags >= 0.10 returns for every bag
    version), a list of dicts (the version-9 metadata form, string enums), the YAML string of
    versions 4 to 8 (integer enums, rmw numbering), or ``None``/empty.
    """
    if profiles is None or profiles == '' or profiles == []:
        return []
    if isinstance(profiles, str):
        from ruamel.yaml import YAML  # rosbags dependency
        try:
            profiles = YAML(typ='safe').load(profiles)
        except Exception as exc:  # noqa: B902 - any YAML error is a bad bag
            raise ReplayError(f'cannot parse offered_qos_profiles: {exc}') from None
        if not profiles:
            return []
    if isinstance(profiles, (dict, Qos)):
        profiles = [profiles]
    result = []
    for item in profiles:
        if isinstance(item, Qos):
            get = item._asdict().get
        elif isinstance(item, dict):
            get = item.get
        else:
            get = (lambda key, default=None, _item=item: getattr(_item, key, default))
        depth = get('depth', 0)
        try:
            depth = max(0, int(depth or 0))
        except (TypeError, ValueError):
            depth = 0
        result.append(OfferedQos(
            reliability=_policy(get('reliability'), _RELIABILITY_NAMES, _RELIABILITY_INTS),
            durability=_policy(get('durability'), _DURABILITY_NAMES, _DURABILITY_INTS),
            history=_policy(get('history'), _HISTORY_NAMES, _HISTORY_INTS),
            depth=depth))
    return result


def qos_from_offered(profiles: object, default_depth: int = DEFAULT_DEPTH) -> QoSProfile:
    """
    Return the publisher QoS that reproduces a topic's recorded offered QoS.

    ``profiles`` is anything ``parse_offered_qos`` accepts.  Reliability and durability are
    taken from the recording when all recorded publishers agree (as ``ros2 bag play`` does);
    when they disagree, or nothing was recorded, the default reliable / volatile is used, which
    every subscriber accepts.  History is keep-all if recorded so, else keep-last with the
    recorded depth, or ``default_depth`` if none was recorded (Humble records depth 0).
    """
    offers = parse_offered_qos(profiles)
    reliability = ReliabilityPolicy.RELIABLE
    durability = DurabilityPolicy.VOLATILE
    history = HistoryPolicy.KEEP_LAST
    depth = default_depth
    if offers:
        rel = {o.reliability for o in offers}
        if rel == {'best_effort'}:
            reliability = ReliabilityPolicy.BEST_EFFORT
        dur = {o.durability for o in offers}
        if dur == {'transient_local'}:
            durability = DurabilityPolicy.TRANSIENT_LOCAL
        if {o.history for o in offers} == {'keep_all'}:
            history = HistoryPolicy.KEEP_ALL
        depths = [o.depth for o in offers if o.history == 'keep_last' and o.depth > 0]
        if depths:
            depth = max(depths)
    return QoSProfile(history=history, depth=depth, reliability=reliability,
                      durability=durability)


def qos_to_bag(profile: QoSProfile) -> Qos:
    """Convert an rclpy QoS profile into a rosbags ``Qos`` for bag metadata."""
    def enum(cls, policy, fallback):
        return cls.__members__.get(getattr(policy, 'name', str(policy)).upper(), fallback)

    zero = QosTime(0, 0)
    return Qos(
        enum(QosHistory, profile.history, QosHistory.KEEP_LAST), int(profile.depth),
        enum(QosReliability, profile.reliability, QosReliability.RELIABLE),
        enum(QosDurability, profile.durability, QosDurability.VOLATILE),
        zero, zero, enum(QosLiveliness, profile.liveliness, QosLiveliness.AUTOMATIC),
        zero, bool(profile.avoid_ros_namespace_conventions))


def subscription_qos(publisher_profiles: Sequence[QoSProfile],
                     depth: int = RECORD_DEPTH) -> QoSProfile:
    """
    Return a subscription QoS that matches every given publisher.

    Best effort if any publisher offers best effort (a reliable subscription would not match
    it), else reliable; transient local only if every publisher offers it.
    """
    reliability = ReliabilityPolicy.RELIABLE
    durability = DurabilityPolicy.VOLATILE
    if not publisher_profiles or any(
            p.reliability != ReliabilityPolicy.RELIABLE for p in publisher_profiles):
        reliability = ReliabilityPolicy.BEST_EFFORT
    if publisher_profiles and all(
            p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in publisher_profiles):
        durability = DurabilityPolicy.TRANSIENT_LOCAL
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=reliability,
                      durability=durability)


# --------------------------------------------------------------------------------------------
# Names and types


def absolute_topic(name: str) -> str:
    """Return ``name`` with a leading slash (topics are resolved in the root namespace)."""
    name = name.strip()
    if not name or name == '/':
        raise ReplayError(f'invalid topic name {name!r}')
    return name if name.startswith('/') else '/' + name


def parse_mapping(items: Iterable[str], what: str) -> Dict[str, str]:
    """Parse ``FROM:=TO`` pairs into a dict (``what`` names the option in errors)."""
    mapping = {}
    for item in items:
        if ':=' not in item:
            raise ReplayError(f'{what} {item!r} is not of the form FROM:=TO')
        src, dst = item.split(':=', 1)
        if not src or not dst:
            raise ReplayError(f'{what} {item!r} is not of the form FROM:=TO')
        mapping[src] = dst
    return mapping


def load_message_class(msgtype: str) -> type:
    """
    Return the rclpy message class for ``pkg/msg/Name`` (or ``pkg/Name``).

    Uses ``rosidl_runtime_py.utilities.get_message`` when installed, else imports ``pkg.msg``.

    :raises ReplayError: the type is malformed or its package is not installed.
    """
    parts = msgtype.split('/')
    if len(parts) == 2:
        parts = [parts[0], 'msg', parts[1]]
    if len(parts) != 3 or parts[1] != 'msg' or not all(parts):
        raise ReplayError(f'malformed message type {msgtype!r}')
    pkg, _, name = parts
    try:
        from rosidl_runtime_py.utilities import get_message
    except ImportError:
        get_message = None
    try:
        if get_message is not None:
            cls = get_message(f'{pkg}/msg/{name}')
        else:
            cls = getattr(importlib.import_module(f'{pkg}.msg'), name)
    except (ImportError, AttributeError, ValueError) as exc:
        raise ReplayError(f'unknown message type {msgtype!r}: {exc}') from None
    if not hasattr(cls, 'get_fields_and_field_types'):
        raise ReplayError(f'unknown message type {msgtype!r}: not a ROS message class')
    return cls


# --------------------------------------------------------------------------------------------
# Reading bags


def open_bag(path: PathLike) -> Reader:
    """
    Open a rosbag2 directory (or a single .db3/.mcap file) for reading.

    :raises ReplayError: the path does not exist, is not a bag, or the bag is corrupt.
    """
    return cli_common.open_bag(path, ReplayError)


_one_line = one_line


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


def plan_topics(reader: Reader, topics: Optional[Sequence[str]] = None,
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

    :raises ReplayError: a requested topic is missing, a type is unknown, or nothing is left.
    """
    remap = {absolute_topic(k): absolute_topic(v) for k, v in (remap or {}).items()}
    by_topic: Dict[str, list] = {}
    for conn in reader.connections:
        by_topic.setdefault(conn.topic, []).append(conn)
    if topics:
        wanted = [absolute_topic(t) for t in topics]
        missing = [t for t in wanted if t not in by_topic]
        if missing:
            raise ReplayError(f'topic(s) {", ".join(missing)} not in the bag (it has '
                              f'{", ".join(sorted(by_topic)) or "no topics"})')
        names = list(dict.fromkeys(wanted))
    else:
        names = sorted(by_topic)
    unknown_remaps = [t for t in remap if t not in names]
    if unknown_remaps:
        raise ReplayError(f'--remap source(s) {", ".join(unknown_remaps)} not among the '
                          'played topics')
    plans = []
    for name in names:
        conns = by_topic[name]
        msgtypes = {c.msgtype for c in conns}
        if len(msgtypes) != 1:
            raise ReplayError(f'topic {name} has several message types in the bag: '
                              f'{", ".join(sorted(msgtypes))}')
        msgtype = msgtypes.pop()
        try:
            cls = load_message_class(msgtype)
        except ReplayError as exc:
            if skip_unknown:
                warn(f'skipping topic {name}: {exc}')
                continue
            raise ReplayError(f'topic {name}: {exc} (use --topics to leave it out, or '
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
        raise ReplayError('no topics to play')
    outs = [p.out_topic for p in plans]
    if len(set(outs)) != len(outs):
        raise ReplayError('two played topics would be published under the same name')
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

        :raises ReplayError: bad arguments, unreadable bag, missing topic or unknown type.
        """
        if not fast and not (rate > 0.0 and math.isfinite(rate)):
            raise ReplayError(f'--rate must be a positive number, got {rate}')
        if clock and not (clock_rate > 0.0 and math.isfinite(clock_rate)):
            raise ReplayError(f'--clock-rate must be a positive number, got {clock_rate}')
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
                raise ReplayError(f'cannot publish {topic.out_topic} ({topic.msgtype}): '
                                  f'{_one_line(exc)}') from None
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

        :raises ReplayError: not reached within ``timeout`` s.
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
                raise ReplayError(f'timed out after {timeout:g} s waiting for {count} '
                                  f'subscriber(s): {short}')
            if stop is not None and stop.is_set():
                return
            time.sleep(0.02)
        time.sleep(SUBSCRIBER_GRACE)

    # -- Bag time ------------------------------------------------------------------------------

    def now_ns(self) -> int:
        """Return the current bag time (ns since the epoch of the bag's stamps)."""
        wall0, t0, speed, cap = self._timeline
        value = t0 + int((time.monotonic() - wall0) * speed * _NS) if speed else t0
        return max(self._floor, min(cap, value))

    def _set_timeline(self, wall0: float, t0: int, speed: float, cap: int) -> None:
        self._timeline = (wall0, t0, speed, cap)

    def _publish_clock(self, stamp: int) -> None:
        stamp = max(stamp, self._floor)
        self._floor = stamp
        if self._clock_pub is None:
            return
        msg = self._clock_msg
        msg.clock.sec = int(stamp // _NS)
        msg.clock.nanosec = int(stamp % _NS)
        self._clock_pub.publish(msg)
        self.stats.clock_published += 1

    # -- Playback ------------------------------------------------------------------------------

    def _messages(self) -> Iterator[Tuple[str, int, bytes]]:
        conns = [c for t in self.topics for c in t.connections]
        try:
            for conn, stamp, data in self.reader.messages(connections=conns):
                yield conn.topic, stamp, data
        except ReplayError:
            raise
        except Exception as exc:  # noqa: B902 - storage errors of any kind mid-bag
            raise ReplayError(f'cannot read bag {str(self.path)!r} after '
                              f'{self.stats.published} messages: {_one_line(exc)}') from None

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

        :raises ReplayError: the bag cannot be read to the end.
        """
        stats = self.stats
        speed = 0.0 if self.fast else self.rate
        reporter = (ProgressReporter(self.total, (self.end_ns - self.start_ns) / _NS,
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
                    target = wall0 + (stamp - t0) / _NS / self.rate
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
                    reporter.update(stats.published, (stamp - first_stamp) / _NS,
                                    last_wall - first_wall)
            else:
                finished = True
        finally:
            stats.interrupted = not finished
            stats.wall_time = last_wall - first_wall
            stats.bag_time = (last_stamp - first_stamp) / _NS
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


# --------------------------------------------------------------------------------------------
# Recording


@dataclass
class RecordTopic:
    """One recorded topic: name, type, subscription QoS and the publishers' offered QoS."""

    topic: str
    msgtype: str
    qos: QoSProfile
    offered: List[QoSProfile]
    received: int = 0


class TopicRecorder:
    """
    Records topics (raw CDR) from the ROS graph into a new rosbag2.

    Messages are stamped with ``time_source()`` at reception (the player's bag time in the
    console tool) and written by a dedicated thread (sqlite3 connections are single-threaded)
    into a hidden sibling directory that is renamed to ``out`` only when the bag has been
    closed completely, so no half-written bag ever appears under ``out``.
    """

    def __init__(self, node: Node, out: PathLike, topics: Sequence[str],
                 types: Optional[Dict[str, str]] = None, storage: str = 'sqlite3',
                 time_source: Callable[[], int] = time.time_ns,
                 depth: int = RECORD_DEPTH) -> None:
        """
        Prepare recording ``topics`` on ``node`` into the new bag ``out``.

        :param node: the node to subscribe with (spun by the caller's executor).
        :param out: output bag directory; must not exist, its parent must.
        :param topics: topic names (relative names are taken from the root namespace).
        :param types: topic -> message type overrides, for topics not (yet) in the graph.
        :param storage: ``'sqlite3'`` or ``'mcap'``.
        :param time_source: returns the receive timestamp (ns) written to the bag.
        :param depth: subscription history depth.

        :raises ReplayError: bad storage, output exists or its parent is missing.
        """
        if storage not in _STORAGES:
            raise ReplayError(f'unknown storage {storage!r} (use sqlite3 or mcap)')
        check_output_path(out)
        self.node = node
        self.out = Path(out)
        self.topics = [absolute_topic(t) for t in topics]
        if not self.topics:
            raise ReplayError('no topics to record')
        self.types = {absolute_topic(k): v for k, v in (types or {}).items()}
        self.storage = storage
        self.time_source = time_source
        self.depth = depth
        self.tmp = self.out.parent / f'.{self.out.name}.partial-{os.getpid()}'
        self.plan: Dict[str, RecordTopic] = {}
        self._subs = []
        self._queue: 'queue.Queue' = queue.Queue()
        self._thread = None
        self._error = None
        self._writer_ready = threading.Event()
        self._stopped = False

    def discover(self, timeout: float, stop: Optional[threading.Event] = None) -> None:
        """
        Find each topic's type and publishers' QoS in the graph, polling up to ``timeout`` s.

        A topic with a type override whose publisher has not appeared is subscribed best
        effort (which matches any publisher).

        :raises ReplayError: a topic without override did not appear in time, or its type is
            unknown.
        """
        deadline = time.monotonic() + timeout
        pending = list(self.topics)
        while True:
            graph = dict(self.node.get_topic_names_and_types())
            for topic in list(pending):
                pubs = self.node.get_publishers_info_by_topic(topic)
                msgtype = self.types.get(topic) or (graph.get(topic) or [None])[0]
                if msgtype and pubs:
                    self._add(topic, msgtype, [p.qos_profile for p in pubs])
                    pending.remove(topic)
            if not pending:
                return
            if time.monotonic() >= deadline or (stop is not None and stop.is_set()):
                break
            time.sleep(0.05)
        missing = [t for t in pending if t not in self.types]
        if missing:
            raise ReplayError(f'topic(s) to record {", ".join(missing)} did not appear in '
                              f'{timeout:g} s (give the type with --record-types '
                              'TOPIC:=pkg/msg/Type to record it anyway)')
        for topic in pending:
            self._add(topic, self.types[topic], [])

    def _add(self, topic: str, msgtype: str, offered: List[QoSProfile]) -> None:
        msgtype = normalise_msgtype(msgtype)
        load_message_class(msgtype)
        self.plan[topic] = RecordTopic(topic=topic, msgtype=msgtype,
                                       qos=subscription_qos(offered, self.depth),
                                       offered=offered)

    def start(self) -> None:
        """Open the output bag and subscribe to every discovered topic."""
        if len(self.plan) != len(self.topics):
            raise ReplayError('TopicRecorder.start() called before discover()')
        self._thread = threading.Thread(target=self._write_loop, name='bag-writer',
                                        daemon=True)
        self._thread.start()
        self._writer_ready.wait()
        if self._error is not None:
            raise ReplayError(f'cannot create {self.out}: {_one_line(self._error)}')
        for rec in self.plan.values():
            cls = load_message_class(rec.msgtype)
            self._subs.append(self.node.create_subscription(
                cls, rec.topic, self._callback(rec), rec.qos, raw=True))

    def _callback(self, rec: RecordTopic) -> Callable[[bytes], None]:
        def receive(data: bytes) -> None:
            if self._stopped:
                return
            rec.received += 1
            self._queue.put((rec.topic, self.time_source(), data))
        return receive

    def received(self, topic: str) -> int:
        """Return how many messages of ``topic`` were received."""
        rec = self.plan.get(absolute_topic(topic))
        return rec.received if rec else 0

    def _write_loop(self) -> None:
        writer = None
        try:
            store = get_typestore(Stores.ROS2_JAZZY)
            writer = Writer(self.tmp, version=Writer.VERSION_LATEST,
                            storage_plugin=_STORAGES[self.storage])
            writer.open()
            conns = {}
            for rec in self.plan.values():
                offered = [qos_to_bag(p) for p in rec.offered] or [qos_to_bag(rec.qos)]
                if rec.msgtype in store.fielddefs:
                    conns[rec.topic] = writer.add_connection(
                        rec.topic, rec.msgtype, typestore=store, offered_qos_profiles=offered)
                else:  # no definition at hand: store the type name only
                    conns[rec.topic] = writer.add_connection(
                        rec.topic, rec.msgtype, msgdef='', rihs01='RIHS01_' + '0' * 64,
                        offered_qos_profiles=offered)
        except Exception as exc:  # noqa: B902 - reported by start()
            self._error = exc
            if writer is not None:
                writer.abort()
            shutil.rmtree(self.tmp, ignore_errors=True)
            self._writer_ready.set()
            return
        self._writer_ready.set()
        abort = False
        try:
            while True:
                item = self._queue.get()
                if item is None:
                    break
                if item == 'abort':
                    abort = True
                    break
                topic, stamp, data = item
                writer.write(conns[topic], stamp, data)
        except Exception as exc:  # noqa: B902 - reported by stop()
            self._error = exc
            abort = True
        if abort:
            writer.abort()
            shutil.rmtree(self.tmp, ignore_errors=True)
            return
        try:
            writer.close()
        except Exception as exc:  # noqa: B902 - reported by stop()
            self._error = exc
            shutil.rmtree(self.tmp, ignore_errors=True)

    def stop(self, abort: bool = False) -> int:
        """
        Unsubscribe, write out and close the bag, and move it to ``out``.

        With ``abort`` the partial bag is deleted instead.  Returns the number of messages
        written.

        :raises ReplayError: writing or renaming failed (the partial bag is deleted).
        """
        self._stopped = True
        for sub in self._subs:
            self.node.destroy_subscription(sub)
        self._subs = []
        if self._thread is None:
            return 0
        self._queue.put('abort' if abort else None)
        self._thread.join()
        self._thread = None
        total = sum(r.received for r in self.plan.values())
        if abort:
            return 0
        if self._error is not None:
            raise ReplayError(f'recording to {self.out} failed: {_one_line(self._error)}')
        try:
            os.rename(self.tmp, self.out)
        except OSError as exc:
            shutil.rmtree(self.tmp, ignore_errors=True)
            raise ReplayError(f'cannot move the recording to {self.out}: {exc}') from None
        return total


def normalise_msgtype(msgtype: str) -> str:
    """Return ``pkg/msg/Name`` for ``pkg/msg/Name`` or ``pkg/Name``."""
    parts = msgtype.strip().split('/')
    if len(parts) == 2:
        return f'{parts[0]}/msg/{parts[1]}'
    return msgtype.strip()


def check_output_path(out: PathLike) -> None:
    """
    Fail unless ``out`` can become a new bag directory.

    :raises ReplayError: ``out`` exists or its parent directory does not.
    """
    out = Path(out)
    if out.exists():
        raise ReplayError(f'output bag {str(out)!r} already exists')
    if not out.parent.is_dir():
        raise ReplayError(f'parent directory of output bag {str(out)!r} does not exist')


# --------------------------------------------------------------------------------------------
# Console


def build_parser() -> argparse.ArgumentParser:
    """Return the argument parser of the console tool."""
    parser = argparse.ArgumentParser(
        prog=PROG,
        description='Play a rosbag2 (sqlite3 or MCAP, format 4-9) over ROS 2 with its '
                    'recorded timing and QoS, optionally recording topics into a new bag.')
    parser.add_argument('bag', help='rosbag2 directory (or a .db3/.mcap file)')
    parser.add_argument('--topics', nargs='+', metavar='TOPIC',
                        help='bag topics to play (default: all)')
    parser.add_argument('--rate', type=float, default=1.0,
                        help='playback speed factor (default: %(default)s)')
    parser.add_argument('--fast', action='store_true',
                        help='publish as fast as possible (in order), ignoring timing')
    parser.add_argument('--clock', action='store_true',
                        help='publish rosgraph_msgs/Clock on /clock in bag time')
    parser.add_argument('--clock-rate', type=float, default=100.0,
                        help='/clock rate in Hz of wall time (default: %(default)s)')
    parser.add_argument('--remap', action='append', default=[], metavar='FROM:=TO',
                        help='publish bag topic FROM as TO (repeatable)')
    parser.add_argument('--skip-unknown', action='store_true',
                        help='skip topics whose message type is not installed')
    parser.add_argument('--wait-for-subscribers', type=int, default=0, metavar='N',
                        help='before playing, wait until each played topic has N subscribers')
    parser.add_argument('--wait-timeout', type=float, default=10.0, metavar='S',
                        help='limit of the subscriber wait and of record-topic discovery, s '
                             '(default: %(default)s)')
    parser.add_argument('--settle', type=float, default=None, metavar='S',
                        help='keep running (and recording) S s after the last message '
                             '(default: 1.0 with --record, else 0)')
    parser.add_argument('--record', metavar='OUT_BAG',
                        help='record --record-topics into this new bag')
    parser.add_argument('--record-topics', nargs='+', metavar='TOPIC',
                        default=['particlecloud', 'pose_estimate'],
                        help='topics to record (default: %(default)s)')
    parser.add_argument('--record-types', action='append', nargs='+', default=[],
                        metavar='TOPIC:=TYPE',
                        help='message type of a recorded topic, e.g. '
                             'particlecloud:=geometry_msgs/msg/PoseArray')
    parser.add_argument('--record-storage', choices=sorted(_STORAGES), default='sqlite3',
                        help='storage of the recorded bag (default: %(default)s)')
    parser.add_argument('--quiet', action='store_true', help='no progress or summary lines')
    return parser


def run(args: argparse.Namespace, stream: TextIO = sys.stderr) -> int:
    """
    Run the console tool for parsed ``args``; returns the exit code.

    :raises ReplayError: for every user-facing error (``main`` prints it and returns 2).
    """
    if args.wait_for_subscribers < 0:
        raise ReplayError('--wait-for-subscribers must be >= 0')
    if not args.wait_timeout >= 0:
        raise ReplayError('--wait-timeout must be >= 0')
    settle = args.settle if args.settle is not None else (1.0 if args.record else 0.0)
    if not settle >= 0:
        raise ReplayError('--settle must be >= 0')
    remap = parse_mapping(args.remap, '--remap')
    record_types = parse_mapping([x for group in args.record_types for x in group],
                                 '--record-types')
    if args.record:
        check_output_path(args.record)
        recorded_names = {absolute_topic(t) for t in args.record_topics}
        stray = [t for t in record_types if absolute_topic(t) not in recorded_names]
        if stray:
            raise ReplayError(f'--record-types given for {", ".join(stray)}, which is not in '
                              '--record-topics')
    player = BagPlayer(args.bag, topics=args.topics, rate=args.rate, fast=args.fast,
                       clock=args.clock, clock_rate=args.clock_rate, remap=remap,
                       skip_unknown=args.skip_unknown, progress=not args.quiet, stream=stream)
    context = Context()
    recorder = None
    spinner = None
    stop_spin = threading.Event()
    stop = threading.Event()
    node = None
    executor = None
    rc = 0
    try:
        rclpy.init(args=[], context=context, signal_handler_options=SignalHandlerOptions.NO)
        node = rclpy.create_node('motion_model_replay', context=context,
                                 start_parameter_services=False)
        player.create_publishers(node)
        if args.record:
            recorder = TopicRecorder(node, args.record, args.record_topics, record_types,
                                     args.record_storage, time_source=player.now_ns)
            recorder.discover(args.wait_timeout, stop)
            executor = SingleThreadedExecutor(context=context)
            executor.add_node(node)

            def spin() -> None:
                while not stop_spin.is_set() and context.ok():
                    executor.spin_once(timeout_sec=0.05)

            spinner = threading.Thread(target=spin, name='recorder-spin', daemon=True)
            spinner.start()
            recorder.start()
            # Our own subscriptions to played topics must be matched before playing.
            own = [t for t in player.topics if t.out_topic in recorder.plan]
            if own and args.wait_for_subscribers < 1:
                _wait_own(own, args.wait_timeout)
        player.wait_for_subscribers(args.wait_for_subscribers, args.wait_timeout, stop)
        try:
            stats = player.play(stop)
            player.settle(settle, stop)
            player.linger(stop)
        except KeyboardInterrupt:
            player.stats.interrupted = True
            stats = player.stats
        recorded = recorder.stop() if recorder is not None else None
        recorder = None
        if stats.interrupted:
            print(f'{PROG}: interrupted after {stats.published} of {player.total} messages',
                  file=stream, flush=True)
            rc = 130
        if not args.quiet:
            timing = (f', mean lateness {stats.mean_lateness * 1e3:.2f} ms, max '
                      f'{stats.max_lateness * 1e3:.2f} ms' if not args.fast else
                      f', {stats.throughput:.0f} msgs/s')
            timing += f', final ack wait {stats.ack_wait * 1e3:.0f} ms'
            print(f'[{PROG}] published {stats.published} messages in {stats.wall_time:.2f} s '
                  f'(bag {stats.bag_time:.2f} s, rate {stats.rate_achieved:.2f}x{timing})',
                  file=stream, flush=True)
            if recorded is not None:
                print(f'[{PROG}] recorded {recorded} messages to {args.record}',
                      file=stream, flush=True)
    except KeyboardInterrupt:
        print(f'{PROG}: interrupted', file=stream, flush=True)
        rc = 130
        if recorder is not None:
            try:
                recorder.stop()
            except ReplayError as exc:
                print(f'{PROG}: error: {exc}', file=stream, flush=True)
            recorder = None
    finally:
        if recorder is not None:  # an error: do not leave a partial recording behind
            recorder.stop(abort=True)
        stop_spin.set()
        if spinner is not None:
            spinner.join(timeout=2.0)
        if executor is not None:
            executor.shutdown(timeout_sec=1.0)
        player.close()
        if node is not None:
            node.destroy_node()
        if context.ok():
            context.try_shutdown()
    return rc


def _wait_own(topics: List[PlayTopic], timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while any(t.publisher.get_subscription_count() < 1 for t in topics):
        if time.monotonic() >= deadline:
            raise ReplayError('the recorder did not match the played topics')
        time.sleep(0.02)
    time.sleep(SUBSCRIBER_GRACE)


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Console entry point; returns the process exit code (0, 2 on errors, 130 on Ctrl-C)."""
    args = build_parser().parse_args(argv)
    return run_tool(PROG, lambda: run(args), 'MOTION_MODEL_REPLAY_DEBUG')


if __name__ == '__main__':
    sys.exit(main())
