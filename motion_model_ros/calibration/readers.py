"""
The calibration's inputs: streams from a rosbag2 (read with ``rosbags``) or a CSV file.

CSV format (header row required; ``#`` lines are comments; one clock for all columns)::

    t,odom_x,odom_y,odom_yaw,v,omega,ref_x,ref_y,ref_yaw

``t`` seconds; ``odom_x, odom_y`` m and ``odom_yaw`` rad: the odometry pose (odometry model);
``v`` m/s and ``omega`` rad/s: the command or measured velocity, in force from ``t`` on
(velocity model); ``ref_x, ref_y`` m and ``ref_yaw`` rad: the reference pose. A stream's
columns may be left empty in a row that has no sample of it, so the streams need not share
stamps (the reference is interpolated); columns of a model that is not fitted may be absent.
"""

import math
from pathlib import Path
from typing import Any, Dict, List, Optional, Tuple

import numpy as np

from ..bags.open import open_bag
from ..core.angles import yaw_from_quaternion
from ..ros.messages import recorded_stamp_seconds
from .errors import InputError
from .streams import PoseStream, VelocityStream

POSE_TYPES = ('nav_msgs/msg/Odometry', 'geometry_msgs/msg/PoseStamped',
              'geometry_msgs/msg/PoseWithCovarianceStamped', 'geometry_msgs/msg/TransformStamped')
TWIST_TYPES = ('geometry_msgs/msg/Twist', 'geometry_msgs/msg/TwistStamped')
CSV_COLUMNS = ('t', 'odom_x', 'odom_y', 'odom_yaw', 'v', 'omega', 'ref_x', 'ref_y', 'ref_yaw')


def _stamp(header: Any, bag_time_ns: int) -> float:
    """Return a header's stamp in seconds (:func:`~..ros.messages.recorded_stamp_seconds`)."""
    return recorded_stamp_seconds(header.stamp.sec, header.stamp.nanosec, bag_time_ns)


def _yaw(q: Any) -> float:
    try:
        return yaw_from_quaternion(q.x, q.y, q.z, q.w)
    except ValueError:
        return math.nan


def _pose_of(message: Any, msgtype: str) -> Tuple[float, float, float]:
    if msgtype == 'nav_msgs/msg/Odometry':
        pose = message.pose.pose
    elif msgtype == 'geometry_msgs/msg/PoseStamped':
        pose = message.pose
    elif msgtype == 'geometry_msgs/msg/PoseWithCovarianceStamped':
        pose = message.pose.pose
    else:  # TransformStamped
        t = message.transform
        return t.translation.x, t.translation.y, _yaw(t.rotation)
    return pose.position.x, pose.position.y, _yaw(pose.orientation)


def read_bag(path: str, odom_topic: str, reference_topic: str, cmd_topic: Optional[str],
             need_odom: bool, need_cmd: bool) -> Dict[str, Any]:
    """
    Read the streams from a rosbag2 directory (or file) with ``rosbags``.

    :return: ``{'odom': PoseStream, 'twist': VelocityStream, 'reference': PoseStream,
        'cmd': VelocityStream}`` (only those found). Stamps: header stamps, or the recording
        time for ``Twist`` (no header) and unset headers.
    """
    try:
        from rosbags.typesys import get_typestore, Stores
    except ImportError as exc:  # pragma: no cover - rosbags is a dependency of the extra
        raise InputError(f'reading bags needs rosbags ({exc}); or use --csv') from None
    typestore = get_typestore(Stores.ROS2_JAZZY)
    reader = open_bag(path, InputError)
    try:
        topics = {c.topic: c.msgtype for c in reader.connections}
        roles = [('reference', reference_topic, POSE_TYPES, True),
                 ('odometry', odom_topic, ('nav_msgs/msg/Odometry',), need_odom)]
        if need_cmd and cmd_topic:
            roles.append(('command', cmd_topic, TWIST_TYPES, True))
        wanted = set()
        for role, topic, types, required in roles:
            if topic not in topics:
                if not required:
                    continue
                flag = {'reference': '--reference-topic', 'odometry': '--odom-topic',
                        'command': '--cmd-topic'}[role]
                listed = ', '.join(f'{t} ({m})' for t, m in sorted(topics.items()))
                raise InputError(f'{role} topic {topic} not in the bag (it has '
                                 f'{listed or "no topics"}; use {flag})')
            if topics[topic] not in types:
                raise InputError(f'{role} topic {topic} has type {topics[topic]}, expected '
                                 f'one of {", ".join(types)}')
            wanted.add(topic)
        data: Dict[str, List[Tuple[float, ...]]] = {'odom': [], 'twist': [], 'reference': [],
                                                    'cmd': []}
        connections = [c for c in reader.connections if c.topic in wanted]
        for connection, bag_time, raw in reader.messages(connections=connections):
            message: Any = typestore.deserialize_cdr(raw, connection.msgtype)
            if connection.topic == reference_topic:
                data['reference'].append((_stamp(message.header, bag_time),
                                          *_pose_of(message, connection.msgtype)))
            if connection.topic == odom_topic:
                stamp = _stamp(message.header, bag_time)
                data['odom'].append((stamp, *_pose_of(message, connection.msgtype)))
                twist = message.twist.twist
                data['twist'].append((stamp, twist.linear.x, twist.angular.z))
            if cmd_topic and connection.topic == cmd_topic:
                if connection.msgtype == 'geometry_msgs/msg/TwistStamped':
                    stamp, twist = _stamp(message.header, bag_time), message.twist
                else:
                    stamp, twist = bag_time / 1e9, message
                data['cmd'].append((stamp, twist.linear.x, twist.angular.z))
    finally:
        reader.close()
    streams: Dict[str, Any] = {}
    for key, rows in data.items():
        if not rows:
            continue
        array = np.asarray(rows, dtype=np.float64)
        if key in ('odom', 'reference'):
            streams[key] = PoseStream(array[:, 0], array[:, 1:4])
        else:
            streams[key] = VelocityStream(array[:, 0], array[:, 1:3])
    if 'reference' not in streams:
        raise InputError(f'reference topic {reference_topic} has no messages')
    return streams


def read_csv(path: str) -> Dict[str, Any]:
    """Read the streams from a CSV file (see the module docstring for the columns)."""
    file = Path(path)
    if not file.is_file():
        raise InputError(f'CSV file {str(path)!r} does not exist')
    try:
        with open(file, newline='') as handle:
            lines = [line for line in handle if line.strip() and not line.lstrip().startswith('#')]
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f'{path}: cannot read: {exc}') from None
    if len(lines) < 2:
        raise InputError(f'{path}: needs a header row and data rows')
    header = [name.strip() for name in lines[0].strip().split(',')]
    unknown = [name for name in header if name not in CSV_COLUMNS]
    if unknown:
        raise InputError(f'{path}: unknown column(s) {unknown}; expected some of {CSV_COLUMNS}')
    for required in ('t', 'ref_x', 'ref_y', 'ref_yaw'):
        if required not in header:
            raise InputError(f'{path}: missing column {required!r}')
    rows = []
    for number, line in enumerate(lines[1:], start=2):
        cells = line.strip().split(',')
        if len(cells) != len(header):
            raise InputError(f'{path}: row {number} has {len(cells)} cells, header has '
                             f'{len(header)}')
        try:
            rows.append([float(c) if c.strip() else math.nan for c in cells])
        except ValueError:
            raise InputError(f'{path}: row {number} has a cell that is not a number') from None
    table = np.asarray(rows, dtype=np.float64)
    column = {name: table[:, i] for i, name in enumerate(header)}
    streams: Dict[str, Any] = {}

    def poses(prefix: str) -> Optional[PoseStream]:
        names = [f'{prefix}_x', f'{prefix}_y', f'{prefix}_yaw']
        if not all(name in column for name in names):
            return None
        values = np.stack([column[name] for name in names], axis=1)
        present = np.all(np.isfinite(values), axis=1) & np.isfinite(column['t'])
        return PoseStream(column['t'][present], values[present]) if np.any(present) else None

    reference = poses('ref')
    if reference is None:
        raise InputError(f'{path}: no complete reference rows (ref_x, ref_y, ref_yaw)')
    streams['reference'] = reference
    odom = poses('odom')
    if odom is not None:
        streams['odom'] = odom
    if 'v' in column and 'omega' in column:
        values = np.stack([column['v'], column['omega']], axis=1)
        present = np.all(np.isfinite(values), axis=1) & np.isfinite(column['t'])
        if np.any(present):
            streams['cmd'] = VelocityStream(column['t'][present], values[present])
    return streams
