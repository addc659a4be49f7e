"""
Bags for tests: replay one into the running stack, read clouds, estimates and paths back.

:func:`replay_bag` runs ``motion_model_replay`` (this package's player, built on rosbags)
as a subprocess with the kit's isolated DDS, optionally recording topics into a new bag;
:func:`read_clouds`, :func:`read_estimates` and :func:`read_path` read such a recording (or
any bag) into numpy. Needs ``rosbags``.
"""

from dataclasses import dataclass
import math
import os
from pathlib import Path
import subprocess
import sys
from typing import List, Optional, Sequence, Union

import numpy as np

from ..ros.cdr import decode_pose_array
from .environment import isolated_environment
from .processes import PACKAGE_PARENT

PathLike = Union[str, os.PathLike]


class ReplayError(RuntimeError):
    """The replay tool exited with an error; the message has its stderr."""


@dataclass
class BagCloud:
    """A ``PoseArray`` from a bag: record time (ns), header stamp (ns), frame, poses (N, 3)."""

    record_ns: int
    stamp_ns: int
    frame_id: str
    poses: np.ndarray


@dataclass
class BagEstimate:
    """
    A ``PoseWithCovarianceStamped`` from a bag.

    ``pose`` is ``(x, y, yaw)`` (m, m, rad; yaw from the planar quaternion), ``covariance``
    the 3x3 of ``(x, y, yaw)`` taken from the 6x6 (m^2, m rad, rad^2).
    """

    record_ns: int
    stamp_ns: int
    frame_id: str
    pose: np.ndarray
    covariance: np.ndarray


@dataclass
class BagPath:
    """Poses of an odometry-like topic: ``stamp_ns`` (M,) and ``poses`` (M, 3) (m, m, rad)."""

    stamp_ns: np.ndarray
    poses: np.ndarray


def replay_bag(bag: PathLike, *, topics: Optional[Sequence[str]] = None, rate: float = 1.0,
               fast: bool = False, clock: bool = True, remaps: Sequence[str] = (),
               record: Optional[PathLike] = None,
               record_topics: Sequence[str] = ('particlecloud', 'pose_estimate'),
               record_storage: str = 'sqlite3', wait_for_subscribers: int = 1,
               wait_timeout: float = 30.0, settle: Optional[float] = None,
               extra_args: Sequence[str] = (), timeout: float = 300.0,
               env: Optional[dict] = None) -> subprocess.CompletedProcess:
    """
    Play ``bag`` into the running stack with ``motion_model_replay``; wait until it ends.

    :param bag: the bag (rosbag2 directory, or a .db3 / .mcap file).
    :param topics: the topics to play (default: all).
    :param rate: playback rate factor (bag seconds per wall second).
    :param fast: as fast as possible instead.
    :param clock: publish ``/clock`` (for nodes with ``use_sim_time``).
    :param remaps: ``from:=to`` topic remaps of the player.
    :param record: record ``record_topics`` into this new bag while playing.
    :param record_topics: the topics to record (relative names resolve in the root namespace).
    :param record_storage: ``'sqlite3'`` or ``'mcap'``.
    :param wait_for_subscribers: start once each played topic has this many subscribers.
    :param wait_timeout: give up waiting for them after this many seconds.
    :param settle: keep recording this long (s) after the last message.
    :param extra_args: further arguments of ``motion_model_replay``.
    :param timeout: wall seconds before the player is killed (``subprocess.TimeoutExpired``).
    :param env: the base environment (default ``os.environ``); DDS isolation is applied.
    :returns: the finished process (stdout, stderr as text).
    :raises ReplayError: the player exited with an error (message: its stderr).
    """
    command = [sys.executable, '-m', 'motion_model_ros.bags.replay', str(bag)]
    if topics:
        command += ['--topics', *topics]
    command += ['--fast'] if fast else ['--rate', repr(float(rate))]
    if clock:
        command.append('--clock')
    for remap in remaps:
        command += ['--remap', remap]
    if record is not None:
        command += ['--record', str(record), '--record-topics', *record_topics,
                    '--record-storage', record_storage]
    command += ['--wait-for-subscribers', str(wait_for_subscribers),
                '--wait-timeout', repr(float(wait_timeout)), '--quiet']
    if settle is not None:
        command += ['--settle', repr(float(settle))]
    command += [str(arg) for arg in extra_args]
    environment = isolated_environment(env)
    environment['PYTHONPATH'] = os.pathsep.join(
        [str(PACKAGE_PARENT)] + [p for p in [environment.get('PYTHONPATH')] if p])
    result = subprocess.run(command, env=environment, capture_output=True, text=True,
                            timeout=timeout, check=False)
    if result.returncode != 0:
        raise ReplayError(f'motion_model_replay exited with {result.returncode}: '
                          f'{result.stderr.strip()}')
    return result


def _reader(bag: PathLike):
    from rosbags.rosbag2 import Reader
    return Reader(Path(bag))


def _topic_matches(topic: str, name: str) -> bool:
    """Whether ``topic`` is ``name`` (absolute) or ends in ``/name`` (relative)."""
    return topic == name if name.startswith('/') else (topic == '/' + name
                                                       or topic.endswith('/' + name))


def read_clouds(bag: PathLike, topic: str = 'particlecloud') -> List[BagCloud]:
    """Return the ``PoseArray`` messages of ``topic`` in ``bag``, in bag order."""
    clouds = []
    with _reader(bag) as reader:
        connections = [c for c in reader.connections if _topic_matches(c.topic, topic)]
        if not connections:  # rosbags reads every topic for an empty list
            return []
        for _, timestamp, data in reader.messages(connections=connections):
            sec, nanosec, frame_id, poses = decode_pose_array(data)
            clouds.append(BagCloud(timestamp, sec * 1_000_000_000 + nanosec, frame_id,
                                   poses))
    return clouds


def _yaw(orientation) -> float:
    return 2.0 * math.atan2(orientation.z, orientation.w)


def read_estimates(bag: PathLike, topic: str = 'pose_estimate') -> List[BagEstimate]:
    """Return the ``PoseWithCovarianceStamped`` messages of ``topic``, in bag order."""
    from rosbags.typesys import get_typestore, Stores
    store = get_typestore(Stores.ROS2_JAZZY)
    index = np.array([0, 1, 5])
    estimates = []
    with _reader(bag) as reader:
        connections = [c for c in reader.connections if _topic_matches(c.topic, topic)]
        if not connections:  # rosbags reads every topic for an empty list
            return []
        for connection, timestamp, data in reader.messages(connections=connections):
            msg = store.deserialize_cdr(data, connection.msgtype)
            pose = msg.pose.pose
            covariance = np.asarray(msg.pose.covariance, dtype=np.float64).reshape(6, 6)
            estimates.append(BagEstimate(
                timestamp, msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec,
                msg.header.frame_id,
                np.array([pose.position.x, pose.position.y, _yaw(pose.orientation)]),
                covariance[np.ix_(index, index)]))
    return estimates


def read_path(bag: PathLike, topic: str = '/ground_truth') -> BagPath:
    """
    Return the poses of a ``nav_msgs/Odometry`` or ``PoseStamped`` topic, by header stamp.

    :raises ValueError: ``topic`` is not in ``bag`` or has another type.
    """
    from rosbags.typesys import get_typestore, Stores
    store = get_typestore(Stores.ROS2_JAZZY)
    stamps, poses = [], []
    with _reader(bag) as reader:
        connections = [c for c in reader.connections if _topic_matches(c.topic, topic)]
        if not connections:
            raise ValueError(f'topic {topic} not in {bag}')
        for connection, _, data in reader.messages(connections=connections):
            msg = store.deserialize_cdr(data, connection.msgtype)
            if connection.msgtype == 'nav_msgs/msg/Odometry':
                pose = msg.pose.pose
            elif connection.msgtype == 'geometry_msgs/msg/PoseStamped':
                pose = msg.pose
            else:
                raise ValueError(f'{topic} has type {connection.msgtype}, expected '
                                 'nav_msgs/msg/Odometry or geometry_msgs/msg/PoseStamped')
            stamps.append(msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec)
            poses.append((pose.position.x, pose.position.y, _yaw(pose.orientation)))
    order = np.argsort(np.asarray(stamps, dtype=np.int64), kind='stable')
    return BagPath(np.asarray(stamps, dtype=np.int64)[order],
                   np.asarray(poses, dtype=np.float64).reshape(-1, 3)[order])
