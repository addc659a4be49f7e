"""
The fields of a serialised ``nav_msgs/Odometry`` that the node reads, without a message object.

rclpy's ``deserialize_message`` builds 14 message objects per ``Odometry`` (two covariance
arrays of 36 checked floats among them): 85 us a message, 135 us with
``ROS_PYTHON_CHECK_FIELDS=1``, against 10 us here (measured in-process, 2-core machine).
:func:`read_odometry` reads the stamp, the pose and the twist straight from the bytes into an
object with the same attribute paths (``msg.header.stamp.sec``, ``msg.pose.pose.position.x``,
``msg.twist.twist.angular.z``, ...), which is all
:class:`~motion_model_ros.ros.handling.MessageHandler` reads.

It only takes messages that rclpy surely reads to the same values: plain CDR (XCDR1), little
endian, both strings with their terminating NUL and no other, valid UTF-8, the
whole message inside the data. For anything else it returns None and the caller hands the
bytes to rclpy, whose result or error (``malformed_message``) is then the node's, as before.

Layout (XCDR1, offsets from the body, just after the 4-byte encapsulation): header stamp
``int32 sec, uint32 nanosec``, ``frame_id`` (uint32 length counting the NUL, bytes),
``child_frame_id`` (aligned to 4), then 85 float64 aligned to 8: pose position (3), orientation
(4), covariance (36), twist linear (3), angular (3), covariance (36).

ROS-free: the standard library only.
"""

import struct
from types import SimpleNamespace as _Fields  # attributes as a message object's
from typing import Any, Optional, Tuple

_ENCAPSULATION_SIZE = 4
_DOUBLES = 85
# CDR_LE, what ROS 2 sends (options ignored, as by rclpy); big endian is rclpy's to read
_ORDERS = {b'\x00\x01': '<'}
_STAMP = {order: struct.Struct(f'{order}iII') for order in _ORDERS.values()}
_UINT32 = {order: struct.Struct(f'{order}I') for order in _ORDERS.values()}
# position x y z, orientation x y z w; after the covariance, twist linear x y z, angular x y z
_POSE = {order: struct.Struct(f'{order}7d') for order in _ORDERS.values()}
_TWIST = {order: struct.Struct(f'{order}6d') for order in _ORDERS.values()}
_TWIST_AT = 8 * (7 + 36)  # bytes after the start of the pose


def _string(view: memoryview, at: int, order: str) -> Optional[Tuple[str, int]]:
    """Return ``(text, offset after it)`` of the CDR string at ``at`` (body offset), or None."""
    at = (at + 3) & ~3
    start = _ENCAPSULATION_SIZE + at + 4
    if start > len(view):
        return None
    (size,) = _UINT32[order].unpack_from(view, start - 4)
    end = start + size  # the NUL included
    if size == 0 or end > len(view) or view[end - 1] != 0:
        return None
    raw = bytes(view[start:end - 1])
    if b'\x00' in raw:
        return None
    try:
        return raw.decode('utf-8'), at + 4 + size
    except UnicodeDecodeError:
        return None


def read_odometry(data: Any) -> Optional[_Fields]:
    """
    Return the serialised ``nav_msgs/Odometry`` ``data`` as attributes, or None (see module).

    Values as sent (rclpy's floats: not checked). Covariances are not read (the node does not
    use them): their attributes are absent.
    """
    view = memoryview(data).cast('B')
    order = _ORDERS.get(bytes(view[:2]))
    if order is None or len(view) < _ENCAPSULATION_SIZE + 12:
        return None
    sec, nanosec, _ = _STAMP[order].unpack_from(view, _ENCAPSULATION_SIZE)
    frame = _string(view, 8, order)
    child = _string(view, frame[1], order) if frame is not None else None
    if child is None:
        return None
    pose_at = _ENCAPSULATION_SIZE + ((child[1] + 7) & ~7)
    if pose_at + 8 * _DOUBLES > len(view):
        return None
    px, py, pz, qx, qy, qz, qw = _POSE[order].unpack_from(view, pose_at)
    vx, vy, vz, wx, wy, wz = _TWIST[order].unpack_from(view, pose_at + _TWIST_AT)
    header = _Fields(stamp=_Fields(sec=sec, nanosec=nanosec), frame_id=frame[0])
    pose = _Fields(position=_Fields(x=px, y=py, z=pz),
                   orientation=_Fields(x=qx, y=qy, z=qz, w=qw))
    twist = _Fields(linear=_Fields(x=vx, y=vy, z=vz), angular=_Fields(x=wx, y=wy, z=wz))
    return _Fields(header=header, child_frame_id=child[0], pose=_Fields(pose=pose),
                   twist=_Fields(twist=twist))
