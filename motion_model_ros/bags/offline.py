"""
Offline mode: the node's prediction over a bag, without DDS, as fast as the machine allows.

``motion_model_offline BAG OUT_BAG [--params-file FILE.yaml ...] [-p name:=value ...]
[--odom-topic /odom] [--cmd-vel-topic /cmd_vel] [--storage sqlite3|mcap] [--threads N]
[--overwrite] [--quiet]`` reads the odometry and velocity commands of ``BAG`` (rosbag2,
sqlite3 or MCAP), and the particle sets a measurement step sent on ``/particles_in`` if the
bag has them (each handled at its record time, as the node handles it on receipt), feeds them
to the same
:class:`~motion_model_ros.engine.predictor.MotionPredictor` the node runs, with the same
message handling (:class:`~motion_model_ros.ros.handling.MessageHandler`), and writes what
the node would publish into the new bag ``OUT_BAG``: a ``geometry_msgs/PoseArray`` on
``/particlecloud`` and a ``geometry_msgs/PoseWithCovarianceStamped`` on ``/pose_estimate``
for every cloud, each stored at its header stamp (ns). Parameters are read exactly like the
node's ``--ros-args --params-file FILE -p name:=value``
(:func:`motion_model_ros.params.parameters_from_sources`), except that an unknown name is an
error instead of being ignored.

Time: the node runs with ``use_sim_time`` and the bag is replayed with ``/clock``, so the
node clock is the bag's record time; offline, "now" is the record timestamp of the message
being handled. Hence (:class:`~motion_model_ros.ros.handling.MessageHandler`):

* odometry and ``TwistStamped`` use their header stamps (a zero stamp: the record time);
* an unstamped ``Twist`` holds from its record time (the node stamps it with its clock on
  receipt, which with ``/clock`` is the record time up to the clock's granularity);
* the node's timer, which calls ``advance(now - 1 / update_rate)`` on the ROS clock, fires at
  every multiple of its period that the bag clock passes (:class:`TimerEmulation`, reading
  the clock 1 us past the multiple, as the node reads the first ``/clock`` after it); after the
  last message the clock runs on until no command can be in force any more
  (``cmd_vel_timeout`` + 3 periods), as it does online while the replay settles.

Threads (``--threads N``, default every CPU of the process; ``run_offline``'s default 1): each
motion update and each estimate run on ``N`` threads (:mod:`~motion_model_ros.engine.blocks`:
contiguous particle blocks, one generator each spawned from the seed, fewer threads below
10^4 particles per thread). A cloud depends on the seed and ``N``, never on scheduling:
``--threads 1`` samples exactly as the node does; other counts give statistically equivalent
clouds with other bits.

Bit-identity with the node (``--threads 1``, same bag, seed and parameters,
``max_publish_rate: 0``, replayed with ``motion_model_replay --clock`` and a ``--settle S`` with
``S * rate`` above ``cmd_vel_timeout + 3 / update_rate``), provided the node received every
message (``/odom`` is often best effort):

* odometry model: always the same clouds and estimates, byte for byte, one for one (neither
  the timer nor the commands move its cloud);
* velocity model with ``velocity.source: odom`` (or ``cmd_vel_stamped: true``): every cloud
  the node publishes has the same particles, byte for byte, as the offline cloud of the same
  stamp, if the node handles every message before its clock passes the message's stamp plus
  one update period (the timer waits one period for late messages; a recording whose
  odometry arrives up to 0.32 s after its stamp needs ``update_rate`` below 3 Hz). Two
  differences remain where the timer acts: after the last message (and in gaps longer than a
  period) offline writes a cloud for every grid time, the node one per timer callback, which
  covers two grid times when the callback runs late; and a grid time that coincides with a
  message stamp is stamped with that exact stamp if the message processed it, else with the
  rounded float grid time (at most 1 us apart), which online depends on which came first.
  With ``TwistStamped``, the node must also handle commands and odometry in bag order around
  each grid time;
* velocity model from an unstamped ``Twist``: approximately only (the node's clock at receipt
  may lag the record time by one ``/clock`` tick): same statistics, not the same bits.
* particle sets on ``/particles_in``: the same bits as well, if the node handles each set
  between the same two messages as the bag orders them (a set handled before the odometry
  message recorded just ahead of it re-applies the same motions with the noise drawn in
  another order); the motion since each set's stamp is re-applied in both modes, and a set
  stamped in the future is judged against the node's clock online, the record time offline.

What differs by design: ``max_publish_rate`` (wall-time throttling) is ignored, every cloud is
written; ``coalesce_backlog`` is ignored, every message is handled on its own (a node that
falls behind coalesces a backlog: the same motion, other draws; with 0 it never does); the
initial cloud of ``initial_pose_from_odom: false`` is stamped with the bag's first record time
(the node stamps it with its clock at start-up, before ``/clock`` runs); a message that cannot
be deserialised is skipped with a warning, as the node skips it.

Exit codes (:mod:`motion_model_ros.cli`): 2 for bad arguments, parameters or bag (missing,
corrupt, truncated, no odometry topic, unexpected message type, output exists). The output bag
appears at ``OUT_BAG`` only when complete (:mod:`.write`).
"""

import argparse
import dataclasses
from dataclasses import dataclass, field
import math
import os
from pathlib import Path
import sys
import time
from typing import Any, Callable, Dict, Iterator, List, Mapping, Optional, Sequence, TextIO, Tuple

from .. import cli, params
from ..engine.blocks import available_cores
from ..engine.predictor import MotionPredictor
from ..errors import one_line
from ..ros import amcl
from ..ros.handling import clock_reading, encode_cloud, encode_estimate, MessageHandler
from ..ros.interface import (absolute_topic, CLOUD, CMD_VEL, CMD_VEL_STAMPED, INITIALPOSE, ODOM,
                             PARTICLES_IN, POSE_ESTIMATE)
from ..ros.messages import NS, Stamp
from .errors import BagError
from .open import open_bag
from .qos import endpoint_qos
from .write import check_new_bag, STORAGES, ThreadedBagWriter, TopicSpec

#: A handler that takes the serialised bytes (the node subscribes raw to particles_in).
RAW = 'raw'

PROG = 'motion_model_offline'
#: The emulated timer reads the clock this long (ns) after the multiple of its period at
#: which it fires, as the node reads the first /clock value past it: ``now - period`` then
#: lies past the grid time one period back despite float rounding, so each firing processes
#: exactly one grid time (fired exactly at the multiple, rounding could leave it for the next).
TIMER_READING_DELAYNS = 1000
#: Period of the progress line (s).
PROGRESS_PERIOD = 1.0
#: Clouds queued for the writer thread at most (a 10^5-particle cloud is 5.6 MB).
QUEUE_DEPTH = 4


class TimerEmulation:
    """
    The node's ``update_rate`` timer on the ROS clock, driven by the bag clock.

    rclpy's timer fires when the clock passes its next call time; call times lie on the
    multiples of the period (``int(1 / update_rate * 1e9)`` ns, as ``create_timer`` rounds
    it) counted from the clock at creation, which with ``use_sim_time`` is 0. Here each
    multiple the bag clock passes fires once (``fire`` gets the multiple). Where the clock
    jumps over more than ``max_fires`` multiples at once (a long gap), the first ones and the
    last one fire: after ``cmd_vel_timeout`` no command is in force, the engine skips idle grid
    times, and the particles are the same either way.

    :param rate: ``update_rate`` (Hz).
    :param fire: called with the clock (ns) at each firing.
    :param max_fires: the most firings for one clock step.
    """

    def __init__(self, rate: float, fire: Callable[[int], None], max_fires: int) -> None:
        self.period_ns = max(1, int(float(1.0 / rate) * NS))
        self.period = 1.0 / rate  # the node's self._period (s)
        self.fire = fire
        self.max_fires = max(1, max_fires)
        self.next_ns: Optional[int] = None

    def run_until(self, clock_ns: int) -> None:
        """Fire for every multiple of the period up to ``clock_ns`` not fired yet."""
        if self.next_ns is None:
            # the first reading: nothing has happened before it, so nothing to advance
            self.next_ns = (clock_ns // self.period_ns + 1) * self.period_ns
            return
        if clock_ns < self.next_ns:
            return
        count = (clock_ns - self.next_ns) // self.period_ns + 1
        if count <= self.max_fires:
            steps = range(count)
        else:
            steps = list(range(self.max_fires - 1)) + [count - 1]
        for step in steps:
            self.fire(self.next_ns + step * self.period_ns)
        self.next_ns += count * self.period_ns


# --------------------------------------------------------------------------------------------
# The bag


def _topic_connections(reader: Any, topic: str) -> Tuple[List[Any], Optional[str]]:
    conns = [c for c in reader.connections if c.topic == topic]
    types = {c.msgtype for c in conns}
    if len(types) > 1:
        raise BagError(f'topic {topic} has several message types in the bag: '
                       f'{", ".join(sorted(types))}')
    return conns, (types.pop() if types else None)


@dataclass
class OfflineStats:
    """
    What one offline run did.

    ``messages`` handled (of ``total``); ``updates``: motion updates of the engine;
    ``clouds``: PoseArray messages written (as many estimates); ``particles``: cloud size;
    ``wall_time``: s from opening the bag to the renamed output; ``engine_time``: s of it in
    the engine's calls; ``encode_time``: s in computing the estimates and encoding the
    messages; ``bag_time``: s of bag time covered; ``warnings``: kind -> count; ``threads``:
    per motion update.
    """

    messages: int = 0
    total: int = 0
    updates: int = 0
    clouds: int = 0
    particles: int = 0
    wall_time: float = 0.0
    engine_time: float = 0.0
    encode_time: float = 0.0
    bag_time: float = 0.0
    first_stamp: Optional[Stamp] = None
    last_stamp: Optional[Stamp] = None
    warnings: Dict[str, int] = field(default_factory=dict)
    out: Optional[Path] = None
    threads: int = 1

    @property
    def particle_updates_per_second(self) -> float:
        """Particles moved per second of wall time (updates x particles / wall time)."""
        return self.updates * self.particles / self.wall_time if self.wall_time > 0 else 0.0


@dataclass
class CloudOutput:
    """One published cloud: header stamp, serialised PoseArray and PoseWithCovarianceStamped."""

    stamp: Stamp
    cloud: Optional[bytes]
    estimate: Optional[bytes]

    @property
    def stamp_ns(self) -> int:
        """Return the stamp in ns (the record timestamp of both messages)."""
        return self.stamp[0] * NS + self.stamp[1]


class OfflinePredictor:
    """
    The node's prediction over the messages of a bag, without DDS.

    Construct it (opens the bag, checks topics and parameters), then iterate
    :meth:`clouds`, which yields a :class:`CloudOutput` whenever the node would publish.

    :param bag: rosbag2 directory (or .db3/.mcap file).
    :param parameters: node parameter values (``{name: value}``, unknown names rejected).
    :param odom_topic: odometry topic in the bag (``nav_msgs/msg/Odometry``), required.
    :param cmd_vel_topic: velocity command topic (``Twist``, or ``TwistStamped`` with
        ``cmd_vel_stamped``); optional unless the velocity model uses it.
    :param initialpose_topic: ``PoseWithCovarianceStamped`` topic; used if in the bag.
    :param particles_in_topic: ``PoseArray`` topic of particle sets from a measurement step
        (the node's ``particles_in``); used if in the bag, each set at its record time.
    :param threads: threads each motion update runs on (``--threads``, module docstring).
    :raises BagError: bad parameters, unreadable bag, missing or mistyped topics.
    """

    def __init__(self, bag: os.PathLike, parameters: Optional[Mapping[str, Any]] = None, *,
                 odom_topic: str = '/odom', cmd_vel_topic: str = '/cmd_vel',
                 initialpose_topic: str = '/initialpose',
                 particles_in_topic: str = '/particles_in',
                 warn: Optional[Callable[[str, str], None]] = None, threads: int = 1) -> None:
        self.values = params.resolve_parameters(parameters or {})
        try:
            self.config = dataclasses.replace(params.config_from_parameters(self.values),
                                              sampler_threads=threads).validate()
        except ValueError as error:
            raise BagError(str(error)) from None
        self.frame_id: str = self.values['global_frame_id']
        self.max_poses: int = self.values['max_published_poses']
        self.path = Path(bag)
        self.stats = OfflineStats(particles=self.config.num_particles,
                                  threads=self.config.sampler_threads)
        self._warn_hook = warn
        self.reader = open_bag(self.path)
        try:
            self._plan(absolute_topic(odom_topic), absolute_topic(cmd_vel_topic),
                       absolute_topic(initialpose_topic), absolute_topic(particles_in_topic))
        except BaseException:
            self.reader.close()
            raise

    def _plan(self, odom_topic: str, cmd_vel_topic: str, initialpose_topic: str,
              particles_in_topic: str) -> None:
        from rosbags.typesys import get_typestore, Stores
        self.typestore = get_typestore(Stores.ROS2_JAZZY)
        topics = sorted({c.topic for c in self.reader.connections})
        odom, odom_type = _topic_connections(self.reader, odom_topic)
        if not odom:
            raise BagError(f'odometry topic {odom_topic} not in the bag (it has '
                           f'{", ".join(topics) or "no topics"}; use --odom-topic)')
        if odom_type != ODOM.msgtype:
            raise BagError(f'odometry topic {odom_topic} has type {odom_type}, expected '
                           f'{ODOM.msgtype}')
        if sum(c.msgcount for c in odom) == 0:
            raise BagError(f'odometry topic {odom_topic} has no messages')
        handlers: Dict[str, Tuple[str, str]] = {odom_topic: (ODOM.msgtype, 'odometry')}
        stamped = self.values['cmd_vel_stamped']
        wanted = CMD_VEL_STAMPED.msgtype if stamped else CMD_VEL.msgtype
        cmd, cmd_type = _topic_connections(self.reader, cmd_vel_topic)
        uses_cmd = self.config.uses_commands
        if cmd and cmd_type == wanted:
            handlers[cmd_vel_topic] = (wanted, 'twist_stamped' if stamped else 'twist')
        elif uses_cmd:
            if not cmd:
                raise BagError(f'the velocity model with velocity.source=cmd_vel needs '
                               f'{cmd_vel_topic}, which is not in the bag (it has '
                               f'{", ".join(topics)}; use --cmd-vel-topic)')
            raise BagError(f'{cmd_vel_topic} has type {cmd_type}, but the node subscribes '
                           f'{wanted} (cmd_vel_stamped={str(stamped).lower()}) and would '
                           'not receive it')
        elif cmd:
            self._warn('cmd_vel_type', f'{cmd_vel_topic} is {cmd_type}, the node subscribes '
                       f'{wanted}: ignored, as the node would not receive it')
        pose, pose_type = _topic_connections(self.reader, initialpose_topic)
        if pose and pose_type == INITIALPOSE.msgtype:
            handlers[initialpose_topic] = (INITIALPOSE.msgtype, 'initial_pose')
        elif pose:
            self._warn('initialpose_type', f'{initialpose_topic} is {pose_type}: ignored')
        sets, sets_type = _topic_connections(self.reader, particles_in_topic)
        if sets and sets_type == PARTICLES_IN.msgtype:
            handlers[particles_in_topic] = (RAW, 'particles')  # the node takes raw bytes too
        elif sets:
            self._warn('particles_in_type', f'{particles_in_topic} is {sets_type}: ignored')
        self.handlers = handlers
        self.connections = [c for c in self.reader.connections if c.topic in handlers]
        self.stats.total = sum(c.msgcount for c in self.connections)

    def _warn(self, kind: str, detail: str) -> None:
        self.stats.warnings[kind] = self.stats.warnings.get(kind, 0) + 1
        if self._warn_hook is not None:
            self._warn_hook(kind, detail)

    def close(self) -> None:
        """Close the bag."""
        if self.reader.is_open:
            self.reader.close()

    def _messages(self) -> Iterator[Tuple[Any, int, Any]]:
        try:
            for conn, timestamp, data in self.reader.messages(connections=self.connections):
                yield conn, timestamp, data
        except Exception as exc:  # noqa: B902 - storage errors of any kind mid-bag
            raise BagError(f'cannot read bag {str(self.path)!r} after '
                           f'{self.stats.messages} messages: {one_line(exc)}') from None

    def _encode(self, engine: MotionPredictor, stamp: Stamp) -> CloudOutput:
        cloud = estimate = None
        try:
            cloud = encode_cloud(engine, self.frame_id, self.max_poses, stamp)
        except ValueError as error:  # as the node: never write a NaN cloud
            self._warn('cloud_not_published', str(error))
        try:
            estimate = encode_estimate(engine, self.frame_id, stamp)
        except ValueError as error:
            self._warn('cloud_not_published', str(error))
        return CloudOutput(stamp, cloud, estimate)

    def clouds(self, progress: Optional[Callable[['OfflineStats', int], None]] = None
               ) -> Iterator[CloudOutput]:
        """
        Run the engine over the bag; yield each cloud the node would publish, in order.

        :param progress: called as ``progress(stats, record_time_ns)`` after each message.
        A message that cannot be deserialised is counted as ``malformed_message`` and skipped,
        as the node skips it.

        :raises BagError: the bag cannot be read on.
        """
        engine = MotionPredictor(self.config)
        try:  # the engine's threads end with the iteration, however it ends
            yield from self._clouds(engine, progress)
        finally:
            engine.close()

    def _clouds(self, engine: MotionPredictor,
                progress: Optional[Callable[['OfflineStats', int], None]]
                ) -> Iterator[CloudOutput]:
        stats = self.stats
        pending: List[CloudOutput] = []
        clock = [0]

        def now() -> Tuple[float, Stamp]:
            return clock_reading(clock[0])

        def publish(stamp: Stamp) -> None:
            tic = time.perf_counter()
            pending.append(self._encode(engine, stamp))
            stats.encode_time += time.perf_counter() - tic

        handler = MessageHandler(engine, self.frame_id, now, publish, warn=self._warn)
        timer = None
        if self.config.motion.on_time_grid:
            span = self.config.cmd_vel_timeout + 3.0 / self.config.update_rate
            timer = TimerEmulation(self.config.update_rate, None,
                                   math.ceil(span * self.config.update_rate) + 2)

            def fire(clock_ns: int) -> None:
                clock[0] = clock_ns + TIMER_READING_DELAYNS
                handler.timer(timer.period)
            timer.fire = fire
        dispatch = {topic: (msgtype, getattr(handler, method))
                    for topic, (msgtype, method) in self.handlers.items()}
        deserialize = self.typestore.deserialize_cdr
        stamped_methods = (handler.odometry, handler.twist_stamped)
        first_ns = latest_ns = None
        started = False
        for conn, timestamp, data in self._messages():
            msgtype, method = dispatch[conn.topic]
            stats.messages += 1
            if msgtype is RAW:
                msgtype, raw = None, bytes(data)
            # the clock reaches the message's record time (with /clock, just before it)
            tic, encoded = time.perf_counter(), stats.encode_time
            if timer is not None:
                timer.run_until(timestamp)
            clock[0] = timestamp
            if not started:
                first_ns = timestamp
                handler.start()
                started = True
            try:
                msg = raw if msgtype is None else deserialize(data, msgtype)
            except Exception as exc:  # noqa: B902 - malformed CDR of any kind
                # the node deserialises what it receives itself and ignores what fails
                self._warn('malformed_message', f"on '{conn.topic}' at {timestamp} ns, "
                           f'{len(data)} bytes: {one_line(exc)}')
                msg = None
            if msg is not None:
                method(msg)
            stats.engine_time += time.perf_counter() - tic - (stats.encode_time - encoded)
            latest_ns = max(timestamp, latest_ns or timestamp)
            if msg is not None and method in stamped_methods:  # engine times may run ahead
                stamp = msg.header.stamp
                latest_ns = max(latest_ns, int(stamp.sec) * NS + int(stamp.nanosec))
            stats.updates = handler.updates
            yield from self._drain(pending)
            if progress is not None:
                progress(stats, timestamp)
        if timer is not None and latest_ns is not None:
            # the clock runs on after the bag (the replay settles): the grid times at which a
            # command may still be in force are processed by the timer
            tic, encoded = time.perf_counter(), stats.encode_time
            timer.run_until(latest_ns + math.ceil(
                (self.config.cmd_vel_timeout + 3.0 * timer.period) * NS))
            stats.engine_time += time.perf_counter() - tic - (stats.encode_time - encoded)
            stats.updates = handler.updates
            yield from self._drain(pending)
        if first_ns is not None:
            stats.bag_time = (max(latest_ns, first_ns) - first_ns) / 1e9

    def _drain(self, pending: List[CloudOutput]) -> Iterator[CloudOutput]:
        while pending:
            output = pending.pop(0)
            self.stats.clouds += 1
            if self.stats.first_stamp is None:
                self.stats.first_stamp = output.stamp
            self.stats.last_stamp = output.stamp
            yield output


# --------------------------------------------------------------------------------------------
# Running


class Progress:
    """A progress line on ``stream`` every ``period`` s: percent, rates, ETA."""

    def __init__(self, stream: TextIO, period: float = PROGRESS_PERIOD) -> None:
        self.stream = stream
        self.period = period
        self.started = time.monotonic()
        self._last = self.started

    def __call__(self, stats: OfflineStats, timestamp: int) -> None:
        """Print the line if a period passed since the last one."""
        now = time.monotonic()
        if now - self._last < self.period:
            return
        self._last = now
        elapsed = now - self.started
        done = stats.messages / max(stats.total, 1)
        eta = elapsed * (1.0 - done) / done if done > 0 else math.inf
        rate = stats.updates * stats.particles / elapsed if elapsed > 0 else 0.0
        print(f'[{PROG}] {100.0 * done:5.1f}% {stats.messages}/{stats.total} msgs, '
              f'{stats.updates} updates, {rate:.3g} particle-updates/s, ETA {eta:.1f} s',
              file=self.stream, flush=True)


def run_offline(bag: os.PathLike, out: os.PathLike,
                parameters: Optional[Mapping[str, Any]] = None, *,
                odom_topic: str = '/odom', cmd_vel_topic: str = '/cmd_vel',
                initialpose_topic: str = '/initialpose',
                particles_in_topic: str = '/particles_in', storage: str = 'sqlite3',
                overwrite: bool = False, stream: Optional[TextIO] = None,
                threads: int = 1) -> OfflineStats:
    """
    Run the node's prediction over ``bag`` and write its clouds to the new bag ``out``.

    :param bag: input rosbag2 (directory, or .db3/.mcap file).
    :param out: output bag directory: ``/particlecloud`` and ``/pose_estimate``, each message
        at its header stamp (ns).
    :param parameters: node parameters ``{name: value}``
        (:func:`motion_model_ros.params.parameters_from_sources` reads parameter files).
    :param odom_topic: odometry topic of ``bag``.
    :param cmd_vel_topic: velocity command topic of ``bag``.
    :param initialpose_topic: initial pose topic of ``bag``, used if present.
    :param particles_in_topic: particle set topic of ``bag`` (``particles_in``), used if present.
    :param storage: ``'sqlite3'`` or ``'mcap'`` for ``out``.
    :param overwrite: replace an existing bag ``out``.
    :param stream: where progress and warning lines go (None: silent).
    :param threads: threads per motion update (1: the node's sampling, bit for bit).
    :returns: the run's :class:`OfflineStats`.
    :raises BagError: bad parameters, bag or output path; nothing is left at ``out``.
    """
    started = time.monotonic()
    check_new_bag(out, overwrite=overwrite, inputs=[bag])
    reported = set()

    def warn(kind: str, detail: str) -> None:
        if stream is not None and kind not in reported:
            reported.add(kind)
            print(f'[{PROG}] warning: {kind}' + (f': {detail}' if detail else '') +
                  ' (further ones counted in the summary)', file=stream, flush=True)

    predictor = OfflinePredictor(bag, parameters, odom_topic=odom_topic,
                                 cmd_vel_topic=cmd_vel_topic,
                                 initialpose_topic=initialpose_topic,
                                 particles_in_topic=particles_in_topic, warn=warn,
                                 threads=threads)
    output = None
    try:
        output = ThreadedBagWriter(
            out, [TopicSpec(CLOUD.absolute, CLOUD.msgtype, endpoint_qos(CLOUD)),
                  TopicSpec(POSE_ESTIMATE.absolute, POSE_ESTIMATE.msgtype,
                            endpoint_qos(POSE_ESTIMATE))],
            storage, overwrite, queue_depth=2 * QUEUE_DEPTH)
        progress = Progress(stream) if stream is not None else None
        for cloud in predictor.clouds(progress):
            if cloud.cloud is not None:
                output.write(0, cloud.stamp_ns, cloud.cloud)
            if cloud.estimate is not None:
                output.write(1, cloud.stamp_ns, cloud.estimate)
        predictor.close()
        output.close()
        output = None
    finally:
        if output is not None:
            output.abort()
        predictor.close()
    stats = predictor.stats
    stats.out = Path(out)
    stats.wall_time = time.monotonic() - started
    return stats


def summary(stats: OfflineStats, values: Mapping[str, Any]) -> List[str]:
    """Return the summary lines of a run."""
    lines = [
        (f'[{PROG}] {stats.messages} messages ({stats.bag_time:.2f} s of bag time): '
         f'{stats.updates} updates of {stats.particles} particles, {stats.clouds} clouds '
         f'written to {stats.out}'),
        (f'[{PROG}] {stats.wall_time:.2f} s wall time, '
         f'{stats.particle_updates_per_second:.4g} particle-updates/s on {stats.threads} '
         f'thread{"s" if stats.threads > 1 else ""} ({stats.engine_time:.2f} s '
         f'in the engine, {stats.encode_time:.2f} s estimating and encoding; '
         f'{stats.bag_time / stats.wall_time if stats.wall_time > 0 else 0.0:.1f}x real time)'),
    ]
    if stats.first_stamp is not None:
        lines.append(f'[{PROG}] cloud stamps {stats.first_stamp[0]}.{stats.first_stamp[1]:09d}'
                     f' .. {stats.last_stamp[0]}.{stats.last_stamp[1]:09d}')
    if values.get('max_publish_rate', 0.0) > 0.0:
        lines.append(f'[{PROG}] note: max_publish_rate={values["max_publish_rate"]:g} is a '
                     'wall-time limit of the node; offline writes every cloud')
    if stats.warnings:
        lines.append(f'[{PROG}] warnings: ' + ', '.join(
            f'{kind}={count}' for kind, count in sorted(stats.warnings.items())))
    return lines


class _Sources(argparse.Action):
    """Collect ``--params-file`` and ``-p`` in command-line order."""

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace,
                 values: Any, option_string: Optional[str] = None) -> None:
        sources = getattr(namespace, self.dest, None) or []
        kind = 'file' if option_string in ('--params-file',) else 'param'
        sources.append((kind, values))
        setattr(namespace, self.dest, sources)


def build_parser() -> argparse.ArgumentParser:
    """Return the argument parser of the console tool."""
    parser = argparse.ArgumentParser(
        prog=PROG,
        description="Run the motion model node's prediction over a bag without DDS and write "
                    'its particlecloud and pose_estimate into a new bag.')
    parser.add_argument('bag', help='input rosbag2 directory (or a .db3/.mcap file)')
    parser.add_argument('out_bag', help='output bag directory (must not exist)')
    parser.add_argument('--params-file', dest='sources', action=_Sources, metavar='FILE',
                        help='ROS 2 parameter file, as the node takes it (repeatable)')
    parser.add_argument('-p', '--param', dest='sources', action=_Sources,
                        metavar='NAME:=VALUE', help='one parameter, as the node takes it '
                        '(repeatable; applied in command-line order with the files)')
    parser.add_argument('--node-name', default=params.DEFAULT_NODE_NAME,
                        help='node name whose params-file section applies besides /** '
                             '(default: %(default)s; may include a namespace)')
    parser.add_argument('--odom-topic', default='/odom',
                        help='nav_msgs/Odometry topic (default: %(default)s)')
    parser.add_argument('--cmd-vel-topic', default='/cmd_vel',
                        help='velocity command topic (default: %(default)s)')
    parser.add_argument('--initialpose-topic', default='/initialpose',
                        help='initial pose topic, used if in the bag (default: %(default)s)')
    parser.add_argument('--particles-in-topic', default='/particles_in',
                        help='particle sets from a measurement step (geometry_msgs/PoseArray), '
                             'used if in the bag (default: %(default)s)')
    parser.add_argument('--storage', choices=STORAGES, default='sqlite3',
                        help='storage of the output bag (default: %(default)s)')
    parser.add_argument('--overwrite', action='store_true',
                        help='replace an existing output bag (once the new one is complete)')
    parser.add_argument('--threads', type=cli.positive_integer, default=None, metavar='N',
                        help='threads per motion update (default: every CPU of the process; '
                             "1: the node's sampling, bit for bit; the clouds depend on the "
                             'seed and N, not on scheduling)')
    parser.add_argument('--quiet', action='store_true',
                        help='no progress, warning or summary lines')
    return parser


def amcl_values(values: Mapping[str, Any], stream: Optional[TextIO]) -> Dict[str, Any]:
    """
    Return ``values`` with a Nav2 AMCL section's names mapped onto ours (``--node-name amcl``).

    As the node does (:mod:`~motion_model_ros.ros.amcl`), reported once on ``stream``; AMCL's
    other parameters are dropped, unknown names kept (:func:`params.resolve_parameters`
    refuses them).
    """
    translation = amcl.translate_amcl_parameters(values, params.PARAMETER_SPECS)
    handled = {name for name, _, _ in translation.mapped} | {
        name for name, _ in translation.overridden} | set(translation.ignored)
    result = {name: value for name, value in values.items() if name not in handled}
    result.update(translation.values)
    if stream is not None:
        for _, text in translation.messages():
            if not text.startswith('unknown parameters'):  # an error below, with hints
                print(f'{PROG}: {text}', file=stream, flush=True)
    return result


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Console entry point; returns the exit code (0, 2 on errors, 130 on Ctrl-C)."""
    args = build_parser().parse_args(argv)

    def body() -> int:
        stream = None if args.quiet else sys.stderr
        given = params.parameters_from_sources(args.sources or [], args.node_name)
        values = amcl_values(given, stream)
        resolved = params.resolve_parameters(values)
        stats = run_offline(args.bag, args.out_bag, values, odom_topic=args.odom_topic,
                            cmd_vel_topic=args.cmd_vel_topic,
                            initialpose_topic=args.initialpose_topic,
                            particles_in_topic=args.particles_in_topic, storage=args.storage,
                            overwrite=args.overwrite, stream=stream,
                            threads=args.threads or available_cores())
        if stream is not None:
            for line in summary(stats, resolved):
                print(line, file=stream, flush=True)
        return 0

    return cli.run_tool(PROG, body, interrupted='interrupted (no output bag written)')


if __name__ == '__main__':
    sys.exit(main())
