"""
Direct CDR encoding of particle clouds, without building ROS message objects.

Building a ``geometry_msgs/PoseArray`` of 100k poses from Python message objects and
serialising it costs most of a second; this module writes the serialised form straight from a
numpy array instead.  The output is byte-identical to what ``rclpy.serialization.
serialize_message`` produces with ``rmw_fastrtps_cpp`` (XCDR1, little endian, encapsulation
``00 01 00 00``), except that alignment padding is always zero (Fast-CDR leaves it
uninitialised).  An rclpy publisher accepts the ``bytes`` in ``publish()``; a raw subscription
(``create_subscription(..., raw=True)``) delivers ``bytes`` that :func:`decode_pose_array`
reads back.

Layout rules (XCDR1): every primitive is aligned to its own size (8 for float64), measured from
the start of the body, i.e. from just after the 4-byte encapsulation header.  A string is a
uint32 length that counts the terminating NUL, then the bytes, then the NUL.

This module is ROS-free: it needs only numpy and the standard library.
"""

import math
import operator
import struct
import threading
from typing import Any, Tuple

import numpy as np

__all__ = [
    'decode_pose_array',
    'encode_pose_array',
    'encode_pose_with_covariance_stamped',
    'pose_array_layout',
    'pose_with_covariance_stamped_layout',
]

# Encapsulation header of plain CDR, little endian (RTPS CDR_LE), options zero.
_ENCAPSULATION_LE = b'\x00\x01\x00\x00'
_ENCAPSULATION_BE = b'\x00\x00\x00\x00'
_ENCAPSULATION_SIZE = 4

# A geometry_msgs/Pose is position (x, y, z) then orientation (x, y, z, w), all float64.
_POSE_DOUBLES = 7
_POSE_SIZE = 8 * _POSE_DOUBLES
_COVARIANCE_SIZE = 8 * 36

# One reusable encode buffer per thread.  A fresh multi-megabyte allocation per message costs
# more in page faults (glibc trims or unmaps it on free) than encoding the poses does.
_SCRATCH = threading.local()

_INT32_MIN = -(2 ** 31)
_INT32_MAX = 2 ** 31 - 1
_UINT32_MAX = 2 ** 32 - 1


def _align(offset: int, alignment: int) -> int:
    """Round ``offset`` (bytes) up to a multiple of ``alignment`` (bytes)."""
    return (offset + alignment - 1) // alignment * alignment


def _zeroed_scratch(size: int) -> np.ndarray:
    """
    Return a zeroed, 8-byte aligned uint8 array of ``size`` bytes, private to this thread.

    The array is reused by the next call in the same thread, so callers must copy out of it
    before returning.  The buffer only grows: it stays as large as the largest request.
    """
    buffer = getattr(_SCRATCH, 'buffer', None)
    if buffer is None or buffer.size < size:
        buffer = np.zeros(size, dtype=np.uint8)
        _SCRATCH.buffer = buffer
        return buffer
    view = buffer[:size]
    view.fill(0)
    return view


def _check_stamp(stamp_sec: Any, stamp_nanosec: Any) -> Tuple[int, int]:
    """Validate a builtin_interfaces/Time (int32 seconds, uint32 nanoseconds)."""
    values = []
    for name, value, low, high in (('stamp_sec', stamp_sec, _INT32_MIN, _INT32_MAX),
                                   ('stamp_nanosec', stamp_nanosec, 0, _UINT32_MAX)):
        if isinstance(value, (bool, np.bool_)):
            raise ValueError(f'{name} must be an integer, got bool {value!r}')
        try:
            value = operator.index(value)
        except TypeError:
            raise ValueError(
                f'{name} must be an integer, got {type(value).__name__} {value!r}') from None
        if not low <= value <= high:
            raise ValueError(f'{name} must be in [{low}, {high}], got {value}')
        values.append(value)
    return values[0], values[1]


def _check_frame_id(frame_id: Any) -> bytes:
    """Validate ``frame_id`` and return it UTF-8 encoded (without the NUL)."""
    if not isinstance(frame_id, str):
        raise ValueError(f'frame_id must be a str, got {type(frame_id).__name__}')
    if '\x00' in frame_id:
        # rclpy would silently cut the string at the NUL; refuse instead.
        raise ValueError(f'frame_id must not contain NUL characters: {frame_id!r}')
    encoded = frame_id.encode('utf-8')
    if len(encoded) + 1 > _UINT32_MAX:
        raise ValueError('frame_id is too long for a CDR string')
    return encoded


def _check_float_array(value: Any, name: str, shape: Tuple[int, ...]) -> np.ndarray:
    """
    Return ``value`` as an aligned, C-contiguous float64 array of ``shape``.

    A ``-1`` in ``shape`` matches any length.  Only real floating dtypes are accepted, so that
    e.g. an integer array of particle indices passed by mistake is not silently converted.
    """
    try:
        array = np.asarray(value)
    except (TypeError, ValueError) as error:
        raise ValueError(f'{name} must be a float array: {error}') from None
    if array.dtype.kind != 'f':
        raise ValueError(f'{name} must have a real floating dtype, got {array.dtype}')
    if array.ndim != len(shape) or any(
            size >= 0 and got != size for got, size in zip(array.shape, shape)):
        wanted = ', '.join('N' if size < 0 else str(size) for size in shape)
        raise ValueError(f'{name} must have shape ({wanted}), got {array.shape}')
    # Aligned C order is needed for the strided views in the encoders.
    array = np.require(array, dtype=np.float64, requirements=('C', 'A'))
    if not np.isfinite(array).all():
        raise ValueError(f'{name} must be finite (no NaN or inf)')
    return array


def _header_end(frame_length: int) -> int:
    """Body offset (bytes) just after a std_msgs/Header with a frame_id of ``frame_length``."""
    # int32 sec, uint32 nanosec, uint32 string length, bytes, NUL.
    return 4 + 4 + 4 + frame_length + 1


def pose_array_layout(frame_id_bytes: int, n_poses: int) -> Tuple[int, int, int]:
    """
    Return the byte layout of a serialised geometry_msgs/PoseArray.

    :param frame_id_bytes: length of the UTF-8 encoded frame_id, without the NUL (bytes)
    :param n_poses: number of poses
    :returns: ``(count_offset, poses_offset, total_size)`` in bytes from the start of the
        serialised message (encapsulation header included): where the uint32 sequence length
        sits, where the first float64 of the poses starts, and the total size.  Everything
        between the end of the frame_id and ``count_offset``, and between ``count_offset + 4``
        and ``poses_offset``, is alignment padding.
    """
    count_body = _align(_header_end(frame_id_bytes), 4)
    # An empty sequence has no elements, hence nothing to align for.
    poses_body = _align(count_body + 4, 8) if n_poses else count_body + 4
    return (_ENCAPSULATION_SIZE + count_body, _ENCAPSULATION_SIZE + poses_body,
            _ENCAPSULATION_SIZE + poses_body + _POSE_SIZE * n_poses)


def pose_with_covariance_stamped_layout(frame_id_bytes: int) -> Tuple[int, int]:
    """
    Return the byte layout of a serialised geometry_msgs/PoseWithCovarianceStamped.

    :param frame_id_bytes: length of the UTF-8 encoded frame_id, without the NUL (bytes)
    :returns: ``(pose_offset, total_size)`` in bytes from the start of the serialised message
        (encapsulation header included).  The bytes between the end of the frame_id and
        ``pose_offset`` are alignment padding; the 36 covariance doubles follow the pose.
    """
    pose_body = _align(_header_end(frame_id_bytes), 8)
    return (_ENCAPSULATION_SIZE + pose_body,
            _ENCAPSULATION_SIZE + pose_body + _POSE_SIZE + _COVARIANCE_SIZE)


def _pack_header(buffer: Any, frame: bytes, stamp_sec: int, stamp_nanosec: int) -> None:
    """Write encapsulation and std_msgs/Header at the start of the writable ``buffer``."""
    struct.pack_into(f'<4siII{len(frame)}s', buffer, 0, _ENCAPSULATION_LE,
                     stamp_sec, stamp_nanosec, len(frame) + 1, frame)
    # The NUL and all padding are already zero: callers hand in zeroed buffers.


def encode_pose_array(poses: np.ndarray, frame_id: str, stamp_sec: int,
                      stamp_nanosec: int, fast_trig: bool = False) -> bytes:
    """
    Serialise planar poses as a geometry_msgs/PoseArray in CDR (XCDR1, little endian).

    Position z is 0 and the orientation is the yaw quaternion
    ``(0, 0, sin(theta / 2), cos(theta / 2))``.  The result can be passed to
    ``publisher.publish()`` of a PoseArray publisher, or to
    ``rclpy.serialization.deserialize_message``.

    :param poses: ``(N, 3)`` finite float array of ``(x, y, theta)``: metres, metres, radians.
        N may be 0.
    :param frame_id: header frame id (no NUL characters)
    :param stamp_sec: header stamp seconds, int32 range (s)
    :param stamp_nanosec: header stamp nanoseconds, uint32 range (ns)
    :param fast_trig: compute the quaternion's sin and cos in float32 (SIMD, about 10 times
        cheaper than numpy's float64 libm calls); components then differ from the float64
        values by at most 1.2e-7 (a yaw error below 2.4e-7 rad, far below any particle's
        meaning). The default is float64 and bit-identical to ``math.sin``/``math.cos``.
    :returns: the serialised message, encapsulation header included
    :raises ValueError: on a wrongly shaped, non-float or non-finite ``poses``, a non-str
        ``frame_id`` or a stamp that is not an integer in range
    """
    poses = _check_float_array(poses, 'poses', (-1, 3))
    frame = _check_frame_id(frame_id)
    stamp_sec, stamp_nanosec = _check_stamp(stamp_sec, stamp_nanosec)
    n_poses = poses.shape[0]
    if n_poses > _UINT32_MAX:
        raise ValueError(f'too many poses for a CDR sequence: {n_poses}')
    count_offset, poses_offset, total = pose_array_layout(len(frame), n_poses)

    # The 4-byte encapsulation header puts every body double at 4 mod 8 in the message, so
    # the message starts 4 bytes into the buffer to keep the float64 views aligned (unaligned
    # numpy views take slow buffered loops).  Zeroing the whole buffer with one memset is
    # cheaper than zeroing the padding and the z / qx / qy columns one by one.
    storage = _zeroed_scratch(total + 4)
    message = storage[4:]
    _pack_header(message, frame, stamp_sec, stamp_nanosec)
    struct.pack_into('<I', message, count_offset, n_poses)
    if n_poses:
        start = 4 + poses_offset
        table = storage[start:].view(np.float64).reshape(n_poses, _POSE_DOUBLES)
        # Copy (x, y) as one complex128 per pose: one strided pass instead of two.
        xy_in = np.ndarray((n_poses,), np.complex128, buffer=poses, strides=(24,))
        xy_out = np.ndarray((n_poses,), np.complex128, buffer=storage, offset=start,
                            strides=(_POSE_SIZE,))
        xy_out[...] = xy_in
        if fast_trig:
            half_theta = np.multiply(poses[:, 2], 0.5, dtype=np.float32)
        else:
            half_theta = np.multiply(poses[:, 2], 0.5)
        table[:, 5] = np.sin(half_theta)
        table[:, 6] = np.cos(half_theta)
    return message.tobytes()


def encode_pose_with_covariance_stamped(mean_xyt: np.ndarray, covariance_6x6: np.ndarray,
                                        frame_id: str, stamp_sec: int,
                                        stamp_nanosec: int) -> bytes:
    """
    Serialise a planar pose estimate as geometry_msgs/PoseWithCovarianceStamped in CDR.

    :param mean_xyt: ``(3,)`` finite float array ``(x, y, theta)``: metres, metres, radians.
        Position z is 0, orientation is the yaw quaternion ``(0, 0, sin(theta/2),
        cos(theta/2))``.
    :param covariance_6x6: ``(6, 6)`` finite float array, row-major over
        ``(x, y, z, rotation about X, rotation about Y, rotation about Z)``: m^2, m rad,
        rad^2.  Written as given (not symmetrised).
    :param frame_id: header frame id (no NUL characters)
    :param stamp_sec: header stamp seconds, int32 range (s)
    :param stamp_nanosec: header stamp nanoseconds, uint32 range (ns)
    :returns: the serialised message, encapsulation header included
    :raises ValueError: on wrongly shaped, non-float or non-finite arrays, a non-str
        ``frame_id`` or a stamp that is not an integer in range
    """
    mean_xyt = _check_float_array(mean_xyt, 'mean_xyt', (3,))
    covariance = _check_float_array(covariance_6x6, 'covariance_6x6', (6, 6))
    frame = _check_frame_id(frame_id)
    stamp_sec, stamp_nanosec = _check_stamp(stamp_sec, stamp_nanosec)
    pose_offset, total = pose_with_covariance_stamped_layout(len(frame))

    message = bytearray(total)
    _pack_header(message, frame, stamp_sec, stamp_nanosec)
    x, y, theta = (float(value) for value in mean_xyt)
    # math.sin/cos match np.sin/np.cos bit for bit (both are libm) and are faster for 1 value.
    struct.pack_into('<7d', message, pose_offset, x, y, 0.0, 0.0, 0.0,
                     math.sin(theta / 2.0), math.cos(theta / 2.0))
    message[pose_offset + _POSE_SIZE:] = covariance.astype('<f8', copy=False).tobytes()
    return bytes(message)


def decode_pose_array(data: bytes) -> Tuple[int, int, str, np.ndarray]:
    """
    Read a serialised geometry_msgs/PoseArray (plain CDR, either byte order).

    Intended for test subscribers and benchmarks with raw subscriptions.  The yaw is
    ``2 * atan2(qz, qw)``, which is only the yaw for planar quaternions (qx = qy = 0); position
    z and qx, qy are ignored.

    :param data: the serialised message, encapsulation header included (``bytes``,
        ``bytearray`` or anything else with the buffer protocol)
    :returns: ``(stamp_sec, stamp_nanosec, frame_id, poses)`` where poses is a new ``(N, 3)``
        float64 array of ``(x, y, theta)``: metres, metres, radians in ``[-pi, pi)``
    :raises ValueError: if the data is not a well-formed plain-CDR PoseArray
    """
    try:
        view = memoryview(data).cast('B')
    except TypeError:
        raise ValueError(f'data must be bytes, got {type(data).__name__}') from None
    if len(view) < _ENCAPSULATION_SIZE + 12:
        raise ValueError(f'PoseArray data too short: {len(view)} bytes')
    encapsulation = bytes(view[:_ENCAPSULATION_SIZE])
    if encapsulation[:2] == _ENCAPSULATION_LE[:2]:
        order = '<'
    elif encapsulation[:2] == _ENCAPSULATION_BE[:2]:
        order = '>'
    else:
        raise ValueError(
            f'unsupported CDR encapsulation {encapsulation.hex(" ")}: expected plain CDR '
            '(00 01 little endian or 00 00 big endian)')
    stamp_sec, stamp_nanosec, string_size = struct.unpack_from(f'{order}iII', view, 4)
    if string_size == 0:
        raise ValueError('invalid CDR string: length 0 (the NUL must be counted)')
    frame_length = string_size - 1
    count_offset, _, _ = pose_array_layout(frame_length, 0)
    if count_offset + 4 > len(view):
        raise ValueError(f'PoseArray data truncated: frame_id of {frame_length} bytes does '
                         f'not fit in {len(view)} bytes')
    frame_start = _ENCAPSULATION_SIZE + 12
    if view[frame_start + frame_length] != 0:
        raise ValueError('invalid CDR string: missing terminating NUL')
    try:
        frame_id = bytes(view[frame_start:frame_start + frame_length]).decode('utf-8')
    except UnicodeDecodeError as error:
        raise ValueError(f'frame_id is not valid UTF-8: {error}') from None
    (n_poses,) = struct.unpack_from(f'{order}I', view, count_offset)
    _, poses_offset, total = pose_array_layout(frame_length, n_poses)
    if total > len(view):
        raise ValueError(f'PoseArray data truncated: {n_poses} poses need {total} bytes, '
                         f'got {len(view)}')
    table = np.frombuffer(view, dtype=f'{order}f8', count=n_poses * _POSE_DOUBLES,
                          offset=poses_offset).reshape(n_poses, _POSE_DOUBLES)
    poses = np.empty((n_poses, 3), dtype=np.float64)
    poses[:, :2] = table[:, :2]
    theta = poses[:, 2]
    np.arctan2(table[:, 5], table[:, 6], out=theta)
    theta *= 2.0
    # 2 * atan2 lies in [-2 pi, 2 pi]; shift only what is outside, to keep the rest exact.
    theta[theta >= math.pi] -= 2.0 * math.pi
    theta[theta < -math.pi] += 2.0 * math.pi
    return stamp_sec, stamp_nanosec, frame_id, poses
