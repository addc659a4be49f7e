"""
Generate sample rosbag2 recordings of a differential-drive robot driving a known loop.

The path is modelled on Probabilistic Robotics, Figure 5.10: a closed loop of straight legs
joined by in-arc 90-degree turns.  A robot with first-order velocity lag follows piecewise
constant ``cmd_vel`` commands; its true motion is the ground truth, and its odometry is the
integral of noisy wheel-encoder increments (seeded systematic scale and wheelbase errors plus
random per-tick noise), so odometry drifts slowly away from the ground truth the way real
odometry does.

Topics written (bag timestamps equal header stamps, starting at a fixed epoch):

* ``/odom`` -- ``nav_msgs/msg/Odometry`` at ``odom_rate`` Hz, frame ``odom``, child
  ``base_link``, twist = measured velocity; offered best effort like real robot drivers.
* ``/cmd_vel`` -- ``geometry_msgs/msg/Twist`` at ``cmd_rate`` Hz, the commanded (v, omega).
* ``/ground_truth`` -- ``nav_msgs/msg/Odometry`` at ``odom_rate`` Hz, frame ``odom``.

Only numpy and rosbags are needed (no rclpy).  Console entry point::

    motion_model_sample_bag OUT_DIR [--storage sqlite3|mcap] [--seed N] [--overwrite]
"""

import argparse
from dataclasses import dataclass, field
import math
import os
from pathlib import Path
import sys
from typing import Callable, List, NamedTuple, Optional, Sequence, Tuple, Union

import numpy as np
from rosbags.typesys import get_typestore, Stores

from .. import cli
from ..core.angles import wrap_angle
from ..ros.interface import CMD_VEL, ODOM
from .qos import offered_qos
from .write import BagWriter, check_new_bag, STORAGES, storage_plugin, TopicSpec

#: Header stamp of the first message (s since the Unix epoch): a realistic 2023 date.
DEFAULT_START_TIME = 1.7e9
#: Wheel separation of the simulated robot (m), about that of a Neato.
WHEEL_BASE = 0.235
#: Time constant of the first-order lag from commanded to actual velocity (s).
VELOCITY_LAG = 0.15
#: Standstill before the loop starts and (for runs of at least 5 s) at its end (s).
IDLE_TIME = 0.5
#: Loop geometry: lengths of the straight legs (m), each followed by a 90-degree left arc.
LEG_LENGTHS = (3.0, 2.0, 3.0, 2.0)
#: Forward speed on straight legs (m/s).
STRAIGHT_SPEED = 0.25
#: Turn rate (rad/s) and forward speed (m/s) on the arcs: radius 0.5 m, 3 s per turn.  All
#: segment durations are whole multiples of the 0.1 s command period, so the loop closes.
TURN_RATE = math.pi / 6.0
TURN_SPEED = 0.5 * TURN_RATE
#: Integration sub-steps per odometry period for the ground truth.
SUBSTEPS = 10

ODOM_TOPIC = ODOM.absolute
CMD_TOPIC = CMD_VEL.absolute
GROUND_TRUTH_TOPIC = '/ground_truth'
ODOMETRY_TYPE = ODOM.msgtype
TWIST_TYPE = CMD_VEL.msgtype
PROG = 'motion_model_sample_bag'


@dataclass(frozen=True)
class OdometryNoise:
    """
    Wheel-odometry error model.

    Systematic errors are drawn once per seed: ``scale_sigma`` is the standard deviation of
    each wheel's relative scale error (dimensionless), ``wheelbase_sigma`` that of the relative
    error of the wheelbase used by the odometry integration (dimensionless).  Random errors are
    drawn per odometry tick: a wheel increment ``d`` (m) gets zero-mean noise of standard
    deviation ``random_fraction * |d| + random_floor`` (m).
    """

    scale_sigma: float = 0.001
    wheelbase_sigma: float = 0.004
    random_fraction: float = 0.02
    random_floor: float = 2e-6


class GroundTruthPath(NamedTuple):
    """
    Ground-truth samples of the loop, one per odometry tick.

    ``t`` (s, from the start of the run), ``x``, ``y`` (m, in ``odom``), ``theta`` (rad,
    wrapped to [-pi, pi)), ``v`` (m/s) and ``omega`` (rad/s).
    """

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    theta: np.ndarray
    v: np.ndarray
    omega: np.ndarray


@dataclass
class SampleTrajectory:
    """
    Everything a sample bag contains, as arrays (SI units, time from the run start).

    ``truth`` and ``odom`` are (N, 3) poses (x m, y m, theta rad, unwrapped) at times ``t``;
    ``odom_twist`` and ``truth_twist`` are (N, 2) velocities (v m/s, omega rad/s); ``cmd`` is
    (M, 2) commanded velocities at times ``cmd_t``.
    """

    t: np.ndarray
    truth: np.ndarray
    truth_twist: np.ndarray
    odom: np.ndarray
    odom_twist: np.ndarray
    cmd_t: np.ndarray
    cmd: np.ndarray
    odom_period_ns: int
    cmd_period_ns: int


@dataclass
class SampleBagInfo:
    """
    Summary of a written sample bag.

    ``duration`` is the span of the bag's timestamps (s); ``path_length`` the distance driven
    by the ground truth (m); ``total_rotation`` its total absolute rotation (rad);
    ``final_drift`` the odometry position error at the end (m).
    """

    path: Path
    storage: str
    seed: int
    message_counts: dict = field(default_factory=dict)
    duration: float = 0.0
    path_length: float = 0.0
    total_rotation: float = 0.0
    final_drift: float = 0.0
    start_time_ns: int = 0

    @property
    def message_count(self) -> int:
        """Total number of messages in the bag."""
        return sum(self.message_counts.values())


def loop_duration() -> float:
    """Return the time one loop of the path takes at the nominal speeds (s)."""
    straight = sum(LEG_LENGTHS) / STRAIGHT_SPEED
    turns = len(LEG_LENGTHS) * (math.pi / 2.0) / TURN_RATE
    return straight + turns


def default_duration() -> float:
    """Return the default run length: idle, one full loop, idle (s)."""
    return loop_duration() + 2.0 * IDLE_TIME


def _loop_segments() -> List[Tuple[float, float, float]]:
    """Return the loop as (duration s, v m/s, omega rad/s) segments."""
    segments = []
    for length in LEG_LENGTHS:
        segments.append((length / STRAIGHT_SPEED, STRAIGHT_SPEED, 0.0))
        segments.append(((math.pi / 2.0) / TURN_RATE, TURN_SPEED, TURN_RATE))
    return segments


def command_at(t: float, duration: float) -> Tuple[float, float]:
    """
    Return the commanded (v m/s, omega rad/s) at time ``t`` (s) of a run of ``duration`` s.

    The robot stands still for ``IDLE_TIME`` at the start and, for runs of at least 5 s, at
    the end; in between it drives the loop, repeating it if the run is longer than one loop.
    """
    if t < IDLE_TIME or (duration >= 5.0 and t >= duration - IDLE_TIME):
        return 0.0, 0.0
    u = (t - IDLE_TIME) % loop_duration()
    for seg_duration, v, omega in _loop_segments():
        if u < seg_duration:
            return v, omega
        u -= seg_duration
    return 0.0, 0.0


def _arc_step(x: float, y: float, theta: float, ds: float, dtheta: float
              ) -> Tuple[float, float, float]:
    """Move a pose along an arc of length ``ds`` (m) turning by ``dtheta`` (rad)."""
    if abs(dtheta) < 1e-9:
        mid = theta + 0.5 * dtheta
        return x + ds * math.cos(mid), y + ds * math.sin(mid), theta + dtheta
    radius = ds / dtheta
    return (x + radius * (math.sin(theta + dtheta) - math.sin(theta)),
            y - radius * (math.cos(theta + dtheta) - math.cos(theta)),
            theta + dtheta)


def _period_ns(rate: float) -> int:
    if not rate > 0.0:
        raise ValueError(f'rate must be positive, got {rate!r} Hz')
    return round(1e9 / rate)


def simulate(seed: int = 0, duration: Optional[float] = None, odom_rate: float = 50.0,
             cmd_rate: float = 10.0, noise: Optional[OdometryNoise] = None,
             command: Optional[Callable[[float, float], Tuple[float, float]]] = None
             ) -> SampleTrajectory:
    """
    Simulate the loop and the robot's wheel odometry.

    :param seed: seed of the odometry noise (the ground truth does not depend on it).
    :param duration: run length (s); default ``default_duration()`` (one loop plus idle).
    :param odom_rate: odometry and ground-truth rate (Hz).
    :param cmd_rate: command rate (Hz); the robot holds the last command between ticks.
    :param noise: odometry error model; default ``OdometryNoise()``.
    :param command: ``f(t s, duration s) -> (v m/s, omega rad/s)``; default ``command_at``.

    :returns: The sampled trajectory (see ``SampleTrajectory``).
    """
    duration = default_duration() if duration is None else float(duration)
    if not duration > 0.0:
        raise ValueError(f'duration must be positive, got {duration!r} s')
    noise = OdometryNoise() if noise is None else noise
    command = command_at if command is None else command
    odom_ns = _period_ns(odom_rate)
    cmd_ns = _period_ns(cmd_rate)
    duration_ns = round(duration * 1e9)
    n_odom = max(1, -(-duration_ns // odom_ns))  # ceil: ticks at 0, T, ... < duration
    n_cmd = max(1, -(-duration_ns // cmd_ns))
    cmd_t = np.arange(n_cmd, dtype=np.int64) * cmd_ns
    cmd = np.array([command(k * 1e-9, duration) for k in cmd_t], dtype=float).reshape(-1, 2)

    rng = np.random.default_rng(seed)
    scale_r = 1.0 + noise.scale_sigma * rng.standard_normal()
    scale_l = 1.0 + noise.scale_sigma * rng.standard_normal()
    base_odom = WHEEL_BASE * (1.0 + noise.wheelbase_sigma * rng.standard_normal())

    truth = np.zeros((n_odom, 3))
    truth_twist = np.zeros((n_odom, 2))
    odom = np.zeros((n_odom, 3))
    odom_twist = np.zeros((n_odom, 2))
    x = y = th = 0.0
    ox = oy = oth = 0.0
    v = w = 0.0
    dt = odom_ns * 1e-9
    h = dt / SUBSTEPS
    alpha = 1.0 - math.exp(-h / VELOCITY_LAG)
    for k in range(1, n_odom):
        ds_tick = dth_tick = 0.0
        for j in range(SUBSTEPS):
            t_ns = (k - 1) * odom_ns + (j * odom_ns) // SUBSTEPS
            v_cmd, w_cmd = cmd[min(t_ns // cmd_ns, n_cmd - 1)]
            v += alpha * (v_cmd - v)
            w += alpha * (w_cmd - w)
            x, y, th = _arc_step(x, y, th, v * h, w * h)
            ds_tick += v * h
            dth_tick += w * h
        truth[k] = (x, y, th)
        truth_twist[k] = (v, w)
        # Wheel increments of the true motion, then what the encoders report.
        d_r = ds_tick + 0.5 * WHEEL_BASE * dth_tick
        d_l = ds_tick - 0.5 * WHEEL_BASE * dth_tick
        m_r = scale_r * d_r + rng.normal(0.0, noise.random_fraction * abs(d_r)
                                         + noise.random_floor)
        m_l = scale_l * d_l + rng.normal(0.0, noise.random_fraction * abs(d_l)
                                         + noise.random_floor)
        if d_r == 0.0 and d_l == 0.0:
            m_r = m_l = 0.0  # encoders do not tick while the wheels stand still
        ds_m = 0.5 * (m_r + m_l)
        dth_m = (m_r - m_l) / base_odom
        ox, oy, oth = _arc_step(ox, oy, oth, ds_m, dth_m)
        odom[k] = (ox, oy, oth)
        odom_twist[k] = (ds_m / dt, dth_m / dt)
    t = np.arange(n_odom, dtype=np.int64) * odom_ns * 1e-9
    return SampleTrajectory(t=t, truth=truth, truth_twist=truth_twist, odom=odom,
                            odom_twist=odom_twist, cmd_t=cmd_t * 1e-9, cmd=cmd,
                            odom_period_ns=odom_ns, cmd_period_ns=cmd_ns)


def ground_truth_path(duration: Optional[float] = None, rate: float = 50.0,
                      cmd_rate: float = 10.0) -> GroundTruthPath:
    """
    Return the ground-truth path sampled at ``rate`` Hz for a run of ``duration`` s.

    The ground truth is the same for every seed; it equals the ``/ground_truth`` topic of a
    bag written with the same duration and rates.
    """
    traj = simulate(seed=0, duration=duration, odom_rate=rate, cmd_rate=cmd_rate)
    return GroundTruthPath(t=traj.t, x=traj.truth[:, 0].copy(), y=traj.truth[:, 1].copy(),
                           theta=np.asarray(wrap_angle(traj.truth[:, 2])),
                           v=traj.truth_twist[:, 0].copy(), omega=traj.truth_twist[:, 1].copy())


class _MessageFactory:
    """Build and serialise the bag's messages with a rosbags typestore."""

    def __init__(self) -> None:
        self.store = get_typestore(Stores.ROS2_JAZZY)
        types = self.store.types
        self.Time = types['builtin_interfaces/msg/Time']
        self.Header = types['std_msgs/msg/Header']
        self.Point = types['geometry_msgs/msg/Point']
        self.Quaternion = types['geometry_msgs/msg/Quaternion']
        self.Pose = types['geometry_msgs/msg/Pose']
        self.PoseWithCovariance = types['geometry_msgs/msg/PoseWithCovariance']
        self.Vector3 = types['geometry_msgs/msg/Vector3']
        self.Twist = types['geometry_msgs/msg/Twist']
        self.TwistWithCovariance = types['geometry_msgs/msg/TwistWithCovariance']
        self.Odometry = types[ODOMETRY_TYPE]
        self.odom_pose_cov = np.diag([1e-3, 1e-3, 1e6, 1e6, 1e6, 1e-2]).ravel()
        self.odom_twist_cov = np.diag([1e-4, 1e-4, 1e6, 1e6, 1e6, 1e-3]).ravel()
        self.zero_cov = np.zeros(36)

    def twist(self, v: float, omega: float) -> object:
        return self.Twist(linear=self.Vector3(x=float(v), y=0.0, z=0.0),
                          angular=self.Vector3(x=0.0, y=0.0, z=float(omega)))

    def odometry(self, stamp_ns: int, child: str, pose: np.ndarray, vel: np.ndarray,
                 pose_cov: np.ndarray, twist_cov: np.ndarray) -> bytes:
        half = 0.5 * float(pose[2])
        msg = self.Odometry(
            header=self.Header(
                stamp=self.Time(sec=int(stamp_ns // 1_000_000_000),
                                nanosec=int(stamp_ns % 1_000_000_000)),
                frame_id='odom'),
            child_frame_id=child,
            pose=self.PoseWithCovariance(
                pose=self.Pose(
                    position=self.Point(x=float(pose[0]), y=float(pose[1]), z=0.0),
                    orientation=self.Quaternion(x=0.0, y=0.0, z=math.sin(half),
                                                w=math.cos(half))),
                covariance=pose_cov),
            twist=self.TwistWithCovariance(twist=self.twist(vel[0], vel[1]),
                                           covariance=twist_cov))
        return bytes(self.store.serialize_cdr(msg, ODOMETRY_TYPE))

    def cmd_vel(self, v: float, omega: float) -> bytes:
        return bytes(self.store.serialize_cdr(self.twist(v, omega), TWIST_TYPE))


def write_sample_bag(path: Union[str, os.PathLike], storage: str = 'sqlite3', seed: int = 0,
                     duration: Optional[float] = None, odom_rate: float = 50.0,
                     cmd_rate: float = 10.0, start_time: float = DEFAULT_START_TIME,
                     noise: Optional[OdometryNoise] = None, ground_truth: bool = True,
                     overwrite: bool = False) -> SampleBagInfo:
    """
    Write a sample bag of the loop to the new rosbag2 directory ``path``.

    :param path: output directory (must not exist unless ``overwrite``).
    :param storage: ``'sqlite3'`` or ``'mcap'``.
    :param seed: seed of the odometry noise; the bag is byte-for-byte reproducible per seed.
    :param duration: run length (s); default one loop plus idle, 53 s.
    :param odom_rate: ``/odom`` and ``/ground_truth`` rate (Hz).
    :param cmd_rate: ``/cmd_vel`` rate (Hz).
    :param start_time: stamp of the first message (s since the Unix epoch).
    :param noise: odometry error model; default ``OdometryNoise()``.
    :param ground_truth: also write ``/ground_truth``.
    :param overwrite: replace an existing bag directory at ``path``.

    :returns: A ``SampleBagInfo`` with message counts, duration (s) and path length (m).

    :raises BagExistsError: ``path`` exists and ``overwrite`` is false (a ``FileExistsError``).
    :raises BagError: unknown storage, or ``path`` exists and is not a bag.
    :raises ValueError: non-positive rate or duration.
    """
    storage_plugin(storage)
    path = Path(path)
    check_new_bag(path, overwrite=overwrite)
    traj = simulate(seed=seed, duration=duration, odom_rate=odom_rate, cmd_rate=cmd_rate,
                    noise=noise)
    start_ns = round(start_time * 1e9)
    factory = _MessageFactory()

    # (stamp ns, order, topic, data): commands first at equal stamps, they cause the motion.
    records = []
    for j in range(len(traj.cmd_t)):
        stamp = start_ns + j * traj.cmd_period_ns
        records.append((stamp, 0, CMD_TOPIC, factory.cmd_vel(*traj.cmd[j])))
    for k in range(len(traj.t)):
        stamp = start_ns + k * traj.odom_period_ns
        records.append((stamp, 1, ODOM_TOPIC, factory.odometry(
            stamp, 'base_link', traj.odom[k], traj.odom_twist[k],
            factory.odom_pose_cov, factory.odom_twist_cov)))
        if ground_truth:
            records.append((stamp, 2, GROUND_TRUTH_TOPIC, factory.odometry(
                stamp, 'base_link_ground_truth', traj.truth[k], traj.truth_twist[k],
                factory.zero_cov, factory.zero_cov)))
    records.sort(key=lambda r: (r[0], r[1]))

    counts = {CMD_TOPIC: 0, ODOM_TOPIC: 0}
    if ground_truth:
        counts[GROUND_TRUTH_TOPIC] = 0
    topics = [TopicSpec(ODOM_TOPIC, ODOMETRY_TYPE, offered_qos(10, reliable=False)),
              TopicSpec(CMD_TOPIC, TWIST_TYPE, offered_qos(10, reliable=True))]
    if ground_truth:
        topics.append(TopicSpec(GROUND_TRUTH_TOPIC, ODOMETRY_TYPE,
                                offered_qos(10, reliable=True)))
    index = {spec.topic: number for number, spec in enumerate(topics)}
    with BagWriter(path, topics, storage, overwrite) as bag:
        for stamp, _, topic, data in records:
            bag.write(index[topic], stamp, data)
            counts[topic] += 1

    steps = np.diff(traj.truth, axis=0)
    return SampleBagInfo(
        path=path, storage=storage, seed=seed, message_counts=counts,
        duration=(records[-1][0] - records[0][0]) * 1e-9,
        path_length=float(np.hypot(steps[:, 0], steps[:, 1]).sum()),
        total_rotation=float(np.abs(steps[:, 2]).sum()),
        final_drift=float(np.hypot(*(traj.odom[-1, :2] - traj.truth[-1, :2]))),
        start_time_ns=start_ns)


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Console entry point: write a sample bag; returns the process exit code."""
    parser = argparse.ArgumentParser(
        prog=PROG,
        description='Write a sample rosbag2 of a differential-drive robot driving a loop '
                    '(/odom best effort at 50 Hz, /cmd_vel at 10 Hz, /ground_truth).')
    parser.add_argument('out_dir', help='output bag directory (must not exist)')
    parser.add_argument('--storage', choices=STORAGES, default='sqlite3',
                        help='storage format (default: %(default)s)')
    parser.add_argument('--seed', type=int, default=0, help='odometry noise seed')
    parser.add_argument('--duration', type=float, default=None,
                        help=f'run length in s (default: {default_duration():.1f})')
    parser.add_argument('--odom-rate', type=float, default=50.0, help='odometry rate, Hz')
    parser.add_argument('--cmd-rate', type=float, default=10.0, help='command rate, Hz')
    parser.add_argument('--no-ground-truth', action='store_true',
                        help='do not write /ground_truth')
    parser.add_argument('--overwrite', action='store_true',
                        help='replace an existing bag directory')
    args = parser.parse_args(argv)

    def body() -> int:
        try:
            info = write_sample_bag(args.out_dir, storage=args.storage, seed=args.seed,
                                    duration=args.duration, odom_rate=args.odom_rate,
                                    cmd_rate=args.cmd_rate,
                                    ground_truth=not args.no_ground_truth,
                                    overwrite=args.overwrite)
        except ValueError as exc:  # a bad rate or duration
            raise cli.ToolError(str(exc)) from None
        counts = ', '.join(f'{topic} {n}' for topic, n in info.message_counts.items())
        print(f'wrote {info.path} ({info.storage}): {counts} messages, {info.duration:.2f} s, '
              f'path {info.path_length:.2f} m, odometry drift {info.final_drift:.3f} m')
        return 0

    return cli.run_tool(PROG, body, interrupted='interrupted (no bag written)')


if __name__ == '__main__':
    sys.exit(main())
