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

``fast_trig`` (the node parameter; here the quaternions, in the samplers the heading step,
:func:`motion_model_ros.core._kernels.unit_vectors`) evaluates the trigonometry in float32
with SIMD instead of float64: quaternion components change by at most 1.2e-7, position steps by
less than 1e-6 of their length. The float64 paths already avoid libm's scalar sine and cosine
(a table and a short series: about 7 ns a heading on an AVX2 EPYC, against about 6 for numpy's
float32 SIMD sine and cosine with their casts), so ``fast_trig`` saves little
(``benchmarks/results.md``). This is the one place that says so.

This module is ROS-free: it needs only numpy, the standard library and ``motion_model_ros.core``.
"""

import functools
import math
import operator
import struct
import sys
import threading
from typing import Any, Callable, Optional, Tuple

import numpy as np

from ..core._kernels import unit_vectors

__all__ = [
    'decode_pose_array',
    'decode_pose_array_table',
    'encode_pose_array',
    'encode_pose_with_covariance_stamped',
    'pose_array_layout',
    'pose_with_covariance_stamped_layout',
    'yaw_quaternions',
]

# Encapsulation header of plain CDR, little endian (RTPS CDR_LE), options zero.
_ENCAPSULATION_LE = b'\x00\x01\x00\x00'
_ENCAPSULATION_BE = b'\x00\x00\x00\x00'
_ENCAPSULATION_SIZE = 4

# A geometry_msgs/Pose is position (x, y, z) then orientation (x, y, z, w), all float64.
_POSE_DOUBLES = 7
_POSE_SIZE = 8 * _POSE_DOUBLES
_COVARIANCE_SIZE = 8 * 36

# Poses are encoded in chunks of this many, built in a per-thread scratch table that stays in
# the CPU cache (56 bytes a pose: 448 KiB), then copied once into the message.
_CHUNK_POSES = 8192
_SCRATCH = threading.local()

_INT32_MIN = -(2 ** 31)
_INT32_MAX = 2 ** 31 - 1
_UINT32_MAX = 2 ** 32 - 1


def _align(offset: int, alignment: int) -> int:
    """Round ``offset`` (bytes) up to a multiple of ``alignment`` (bytes)."""
    return (offset + alignment - 1) // alignment * alignment


def _new_bytes_api() -> Optional[Tuple[Callable[..., bytes], Callable[..., int], Any]]:
    """
    Return CPython's ``PyBytes_FromStringAndSize``, ``PyBytes_AsString`` and ``c_char``, or None.

    Private prototypes (not ``ctypes.pythonapi``'s shared function objects, whose ``restype``
    other code may rely on). None off CPython, where the encoder falls back to a copy.
    """
    if sys.implementation.name != 'cpython':
        return None
    try:
        import ctypes
        from_size = ctypes.PYFUNCTYPE(ctypes.py_object, ctypes.c_void_p, ctypes.c_ssize_t)(
            ('PyBytes_FromStringAndSize', ctypes.pythonapi))
        as_string = ctypes.PYFUNCTYPE(ctypes.c_void_p, ctypes.py_object)(
            ('PyBytes_AsString', ctypes.pythonapi))
    except (ImportError, AttributeError, OSError):
        return None
    return from_size, as_string, ctypes.c_char


_BYTES_API = _new_bytes_api()


def _new_message(size: int) -> Tuple[Any, np.ndarray]:
    """
    Return ``(message, view)``: a new message of ``size`` bytes and a writable uint8 view.

    On CPython the message is a ``bytes`` object created uninitialised with
    ``PyBytes_FromStringAndSize(NULL, size)`` and filled through ``view``, so the encoded
    cloud is never copied. This is safe because, as C extensions do: (1) for ``size >= 2``
    CPython always returns a new object (only sizes 0 and 1 can be shared singletons, and
    this is only called with a header of at least 24 bytes), (2) nothing else holds a
    reference to it until the encoder returns it, so nobody can observe it half-written or
    hash it (the hash is cached only when first computed), (3) ``view`` is a local that does
    not outlive the call, and the object stays alive while it exists (the encoder holds it).
    Elsewhere ``message`` is a ``bytearray`` that the caller copies into ``bytes``.
    """
    if _BYTES_API is not None and size >= 2:
        from_size, as_string, c_char = _BYTES_API
        message = from_size(None, size)
        view = np.frombuffer((c_char * size).from_address(as_string(message)), dtype=np.uint8)
        return message, view
    message = bytearray(size)
    return message, np.frombuffer(message, dtype=np.uint8)


# A message of at least this many bytes (about 600k poses) is kept and rewritten in place by
# the next encoding of the same layout, if nobody else holds it by then (see _reused_message).
# glibc serves such blocks with a fresh mmap every time (its threshold never rises above 32
# MiB), so each would fault in its pages again; smaller ones come from reused heap memory, and
# rewriting them in place measured no faster (11.0 against 11.0 ns/pose at 10^5 poses, 15.7
# against 22.1 at 10^6).
_REUSE_MIN_BYTES = 2 ** 25
_REUSE = threading.local()


def _hash_field_offset() -> Optional[int]:
    """
    Return the offset of a ``bytes`` object's cached hash if this interpreter has it, or None.

    Rewriting a message in place needs two CPython details, both checked here on a live
    object: the data follows a 32-byte header, and the hash is cached at offset 24
    (``ob_shash``: -1 until first computed), so that a rewritten message can forget a hash
    computed from its old contents. None (never reuse) on any other layout, or with the GIL
    disabled, where reference counts are not a reliable test of who holds an object.
    """
    if _BYTES_API is None or not getattr(sys, '_is_gil_enabled', lambda: True)():
        return None
    try:
        import ctypes
        probe = _BYTES_API[0](b'motion_model_ros', 16)
        if _BYTES_API[1](probe) != id(probe) + 32:
            return None
        field = ctypes.c_ssize_t.from_address(id(probe) + 24)
        if field.value != -1:
            return None
        computed = hash(probe)
        if field.value != computed:
            return None
        return 24
    except (ImportError, AttributeError, OSError, ValueError):
        return None


_HASH_OFFSET = _hash_field_offset()


def _cache_holds_the_only_reference() -> bool:
    """
    Return whether nothing but this thread's cache refers to its message.

    Reads the object's own reference count (``ob_refcnt``, offset 0) once no local name of
    ours refers to it, so the answer is exact: ``sys.getrefcount`` would also count
    references that the interpreter, a tracer or a debugger hold for a while.
    """
    import ctypes
    address = id(_REUSE.message)  # an int: the reference taken to read it is gone again
    return ctypes.c_ssize_t.from_address(address).value == 1


def _reference_count_works() -> bool:
    """Check :func:`_cache_holds_the_only_reference` on a live object: sole, then shared."""
    try:
        _REUSE.message = bytes(bytearray(16))
        sole = _cache_holds_the_only_reference()
        shared_by = _REUSE.message
        shared = _cache_holds_the_only_reference()
        del shared_by
        return sole and not shared
    except (ImportError, AttributeError, OSError, ValueError):
        return False
    finally:
        _REUSE.message = None


if _HASH_OFFSET is not None and not _reference_count_works():
    _HASH_OFFSET = None


def _reused_message(layout: Tuple[int, int]) -> Optional[Tuple[bytes, np.ndarray]]:
    """
    Return this thread's last message and a writable view if it may be rewritten, else None.

    Building a message of 10^6 poses in fresh memory costs more in page faults than the
    encoding itself (56 MB, tens of milliseconds), and a node publishes one such message per
    update and drops it: rclpy's ``publish`` copies the bytes before it returns. So the last
    large message is kept, and rewritten for the next one of the same ``layout``
    (``(poses_offset, total)``) only if its reference count shows that nobody but this cache
    holds it (:func:`_cache_holds_the_only_reference`): whoever still holds a reference (a
    list of clouds, a bag writer's queue, a numpy view) keeps an immutable ``bytes`` and the
    encoder makes a new one. Its cached hash is reset. This is what CPython itself does when
    it resizes a string or bytes object in place, and only on the checked CPython layout
    (see :func:`_hash_field_offset` and :func:`_reference_count_works`). Each thread keeps
    at most one such message (56 MB for 10^6 poses) until it encodes a smaller one.
    """
    # Counted before any local name refers to it: the count must be the cache's alone.
    if (getattr(_REUSE, 'message', None) is None or _REUSE.layout != layout
            or not _cache_holds_the_only_reference()):
        return None
    message = _REUSE.message
    import ctypes
    ctypes.c_ssize_t.from_address(id(message) + _HASH_OFFSET).value = -1
    size = layout[1]
    view = np.frombuffer((_BYTES_API[2] * size).from_address(_BYTES_API[1](message)),
                         dtype=np.uint8)
    return message, view


def _remember_message(message: Any, layout: Tuple[int, int]) -> None:
    """Keep ``message`` for :func:`_reused_message` if it is large and reuse is possible."""
    if _HASH_OFFSET is not None and isinstance(message, bytes) \
            and layout[1] >= _REUSE_MIN_BYTES:
        _REUSE.message, _REUSE.layout = message, layout
    elif getattr(_REUSE, 'message', None) is not None:
        _REUSE.message = _REUSE.layout = None  # do not pin a large message needlessly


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


def _checked_stamp(stamp_sec: Any, stamp_nanosec: Any) -> Tuple[int, int]:
    """:func:`_check_stamp`, with plain ints in range (the node's stamps) taken at once."""
    if (type(stamp_sec) is int and type(stamp_nanosec) is int
            and _INT32_MIN <= stamp_sec <= _INT32_MAX and 0 <= stamp_nanosec <= _UINT32_MAX):
        return stamp_sec, stamp_nanosec
    return _check_stamp(stamp_sec, stamp_nanosec)


_STAMP = struct.Struct('<iI')
_STAMP_OFFSET = _ENCAPSULATION_SIZE


@functools.lru_cache(maxsize=64)
def _pose_array_head(frame_id: str, n_poses: int) -> Tuple[np.ndarray, int, int]:
    """
    Return ``(head, poses_offset, total)``: a PoseArray's bytes before its poses, stamp zero.

    Encapsulation, header (the checked ``frame_id``), sequence length and all padding, as a
    read-only uint8 array; the encoder copies it and packs the stamp over its zeros. Cached:
    a node encodes the same frame and count every update.
    """
    frame = _check_frame_id(frame_id)
    count_offset, poses_offset, total = pose_array_layout(len(frame), n_poses)
    head = bytearray(poses_offset)
    _pack_header(head, frame, 0, 0)
    struct.pack_into('<I', head, count_offset, n_poses)
    array = np.frombuffer(bytes(head), dtype=np.uint8)
    return array, poses_offset, total


@functools.lru_cache(maxsize=64)
def _estimate_packer(frame_id: str) -> Tuple[struct.Struct, bytes]:
    """
    Return ``(packer, frame)`` of a PoseWithCovarianceStamped in the frame ``frame_id``.

    ``packer`` writes everything before the covariance: encapsulation, stamp, the string
    (``frame`` and its NUL), the padding (zero) and the seven pose doubles.
    """
    frame = _check_frame_id(frame_id)
    pose_offset, _ = pose_with_covariance_stamped_layout(len(frame))
    padding = pose_offset - (_ENCAPSULATION_SIZE + 12 + len(frame) + 1)
    return struct.Struct(f'<4siII{len(frame) + 1}s{padding}x7d'), frame


def _check_float_array(value: Any, name: str, shape: Tuple[int, ...],
                       check_finite: bool = True) -> np.ndarray:
    """
    Return ``value`` as an aligned, C-contiguous float64 array of ``shape``.

    A ``-1`` in ``shape`` matches any length.  Only real floating dtypes are accepted, so that
    e.g. an integer array of particle indices passed by mistake is not silently converted.
    ``check_finite=False`` leaves the finiteness check to the caller.
    """
    flags = value.flags if type(value) is np.ndarray else None
    if (flags is not None and value.dtype == np.float64 and flags.c_contiguous and flags.aligned
            and (value.shape == shape or (value.ndim == len(shape) and all(
                size < 0 or got == size for got, size in zip(value.shape, shape))))):
        array = value  # the common case (the engine's arrays): nothing to convert
        if check_finite and not np.logical_and.reduce(np.isfinite(array), axis=None):
            raise ValueError(f'{name} must be finite (no NaN or inf)')
        return array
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
    if check_finite and not np.isfinite(array).all():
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
    ``(0, 0, sin(theta / 2), cos(theta / 2))``, computed by :func:`yaw_quaternions` (within
    4e-16 of the exact values). The result can be passed to ``publisher.publish()`` of a
    PoseArray publisher, or to ``rclpy.serialization.deserialize_message``.

    A message of at least 32 MiB is rewritten in place by the next call with the same layout
    once the caller has dropped every reference to it (see :func:`_reused_message`): a
    message that is still referenced anywhere never changes.

    :param poses: ``(N, 3)`` finite float array of ``(x, y, theta)``: metres, metres, radians.
        N may be 0.
    :param frame_id: header frame id (no NUL characters)
    :param stamp_sec: header stamp seconds, int32 range (s)
    :param stamp_nanosec: header stamp nanoseconds, uint32 range (ns)
    :param fast_trig: compute the quaternion in float32 (:func:`yaw_quaternions`).
    :returns: the serialised message, encapsulation header included
    :raises ValueError: on a wrongly shaped, non-float or non-finite ``poses``, a non-str
        ``frame_id`` or a stamp that is not an integer in range
    """
    poses = _check_float_array(poses, 'poses', (-1, 3), check_finite=False)  # chunk by chunk
    n_poses = poses.shape[0]
    if n_poses > _UINT32_MAX:
        raise ValueError(f'too many poses for a CDR sequence: {n_poses}')
    if not isinstance(frame_id, str):
        _check_frame_id(frame_id)  # raises (and an unhashable one must not reach the cache)
    head, poses_offset, total = _pose_array_head(frame_id, n_poses)  # checks the frame
    stamp_sec, stamp_nanosec = _checked_stamp(stamp_sec, stamp_nanosec)
    layout = (poses_offset, total)
    reused = _reused_message(layout) if total >= _REUSE_MIN_BYTES else None
    message, view = _new_message(total) if reused is None else reused
    view[:poses_offset] = head  # all of it: a reused message's old frame_id too
    _STAMP.pack_into(view, _STAMP_OFFSET, stamp_sec, stamp_nanosec)
    if n_poses:
        _encode_poses(poses, view[poses_offset:], fast_trig)
    del view  # nothing may keep a view of the message once it is returned
    message = message if isinstance(message, bytes) else bytes(message)
    _remember_message(message, layout)
    return message


def yaw_quaternions(theta: np.ndarray, fast_trig: bool = False) -> Tuple[np.ndarray, np.ndarray]:
    """
    Return the z and w components of the planar yaw quaternions, ``(sin(theta/2), cos(theta/2))``.

    This is what :func:`encode_pose_array` writes into every pose's orientation (x and y are
    zero). float64 takes both from :func:`motion_model_ros.core._kernels.unit_vectors` of
    ``theta / 2`` (a table and a short series in whole-array float64 steps: numpy's float64
    ``sin`` and ``cos`` are scalar libm calls on AVX2 machines): each component within
    ``2^-53 + 1e-17`` (1.2e-16) of the exact value for yaws within 32 rad, libm's beyond,
    so within 4e-16 for every finite yaw (a yaw error below 6e-16 rad, about one float64
    spacing at pi). ``fast_trig`` evaluates ``sin`` and ``cos`` in float32 (SIMD) instead:
    for yaws in ``[-pi, pi)`` (the engine's) the components then differ by at most 1.2e-7;
    a block with a yaw beyond float32's range (3.4e38 rad) is computed in float64.

    :param theta: float array of yaws (rad), any shape, finite
    :param fast_trig: use float32 trigonometry (see above)
    :returns: ``(qz, qw)``, new float64 arrays of ``theta``'s shape
    """
    theta = np.ascontiguousarray(theta, dtype=np.float64)  # so that reshape(-1) is a view
    qz, qw = np.empty(theta.shape), np.empty(theta.shape)
    _yaw_quaternions_into(theta.reshape(-1), qz.reshape(-1), qw.reshape(-1), fast_trig,
                          np.empty((2, theta.size)))
    return qz, qw


def _yaw_quaternions_into(theta: np.ndarray, qz: np.ndarray, qw: np.ndarray, fast_trig: bool,
                          work: np.ndarray) -> None:
    """Write :func:`yaw_quaternions` of 1-D ``theta`` into ``qz``, ``qw`` (``work``: scratch)."""
    if fast_trig:
        with np.errstate(over='ignore', invalid='ignore'):  # a yaw beyond float32: inf
            half32 = theta.astype(np.float32)
            half32 *= 0.5  # exact: a power of two
            in_range = np.isfinite(np.add.reduce(half32, dtype=np.float64))
        if in_range:
            np.sin(half32, out=qz, casting='unsafe')
            np.cos(half32, out=qw, casting='unsafe')
            return
    unit = unit_vectors(np.multiply(theta, 0.5, out=work[0]))  # exact: a power of two
    np.copyto(qz, unit.imag)
    np.copyto(qw, unit.real)


def _encode_poses(poses: np.ndarray, out: np.ndarray, fast_trig: bool) -> None:
    """
    Write the ``(N, 7)`` float64 table of ``poses`` into the uint8 array ``out``.

    Chunk by chunk, in cache: check the poses are finite, fill the scratch table (x, y as one
    complex128 per pose, the yaw quaternion's z and w; z, qx, qy stay zero), then copy its
    bytes to ``out``, whose float64 are 4 mod 8 aligned (the encapsulation header), which
    numpy would otherwise write through slow buffered loops.
    """
    scratch = _scratch()
    xy_poses = poses[:, :2].view(np.complex128)[:, 0]
    _advise_huge_pages(out)
    count = poses.shape[0]
    for start in range(0, count, _CHUNK_POSES):
        stop = min(start + _CHUNK_POSES, count)
        size = stop - start
        finite, xy_table, qz, qw, work, table_bytes = scratch.views(size)
        chunk = poses[start:stop]
        if not np.logical_and.reduce(np.isfinite(chunk, out=finite), axis=None):
            raise ValueError('poses must be finite (no NaN or inf)')
        np.copyto(xy_table, xy_poses[start:stop])
        _yaw_quaternions_into(chunk[:, 2], qz, qw, fast_trig, work)
        np.copyto(out[_POSE_SIZE * start:_POSE_SIZE * stop], table_bytes)


class _Scratch:
    """This thread's chunk buffers; table columns 2 to 4 (z, qx, qy) are zero, never written."""

    def __init__(self) -> None:
        self.table = np.zeros((_CHUNK_POSES, _POSE_DOUBLES))
        self.work = np.empty((2, _CHUNK_POSES))
        self.finite = np.empty((_CHUNK_POSES, 3), dtype=np.bool_)
        self._size = -1
        self._views: Tuple[np.ndarray, ...] = ()

    def views(self, size: int) -> Tuple[np.ndarray, ...]:
        """
        Return the buffers of a chunk of ``size`` poses (kept for the last size).

        ``(finite, xy, qz, qw, work, table_bytes)``: the finiteness flags, the table's
        ``(x, y)`` as complex128, its quaternion z and w columns, the quaternions' scratch and
        the table's first ``size`` rows as bytes.
        """
        if size != self._size:
            table = self.table[:size]
            self._views = (self.finite[:size], table[:, :2].view(np.complex128)[:, 0],
                           table[:, 5], table[:, 6], self.work[:, :size],
                           table.reshape(-1).view(np.uint8))
            self._size = size
        return self._views


def _scratch() -> _Scratch:
    scratch = getattr(_SCRATCH, 'scratch', None)
    if scratch is None:
        scratch = _SCRATCH.scratch = _Scratch()
    return scratch


def _madvise() -> Optional[Callable[..., int]]:
    """Return libc's ``madvise`` on Linux (for transparent huge pages), else None."""
    if not sys.platform.startswith('linux'):
        return None
    try:
        import ctypes
        function = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_size_t,
                                    ctypes.c_int)(('madvise', ctypes.CDLL(None)))
    except (ImportError, AttributeError, OSError):
        return None
    return function


_MADVISE = _madvise()
_MADV_HUGEPAGE = 14
_HUGE_PAGE = 2 ** 21


def _advise_huge_pages(out: np.ndarray) -> None:
    """
    Ask Linux to back the 2 MiB-aligned interior of a large, fresh ``out`` with huge pages.

    glibc serves a message over 32 MiB (about 600k poses) with a fresh ``mmap`` each time, and
    first touching it page by page costs more than encoding it (about 13000 faults for 10^6
    poses, 2 us each in a VM); with transparent huge pages in ``madvise`` mode one fault
    maps 2 MiB. Advisory only: the range lies inside the message's own allocation, an error
    is ignored, and smaller messages (reused heap memory) are left alone.
    """
    if _MADVISE is None or out.nbytes < 16 * _HUGE_PAGE:
        return
    address = out.ctypes.data
    start = -(-address // _HUGE_PAGE) * _HUGE_PAGE
    stop = (address + out.nbytes) // _HUGE_PAGE * _HUGE_PAGE
    if stop > start:
        _MADVISE(start, stop - start, _MADV_HUGEPAGE)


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
    if not isinstance(frame_id, str):
        _check_frame_id(frame_id)  # raises (and an unhashable one must not reach the cache)
    packer, frame = _estimate_packer(frame_id)  # checks the frame
    stamp_sec, stamp_nanosec = _checked_stamp(stamp_sec, stamp_nanosec)
    x, y, theta = mean_xyt.tolist()
    # math.sin/cos match np.sin/np.cos bit for bit (both are libm) and are faster for 1 value.
    return packer.pack(_ENCAPSULATION_LE, stamp_sec, stamp_nanosec, len(frame) + 1, frame,
                       x, y, 0.0, 0.0, 0.0, math.sin(theta / 2.0), math.cos(theta / 2.0)
                       ) + covariance.astype('<f8', copy=False).tobytes()


def decode_pose_array_table(data: bytes) -> Tuple[int, int, str, np.ndarray]:
    """
    Read a serialised geometry_msgs/PoseArray (plain CDR, either byte order) as a table.

    :param data: the serialised message, encapsulation header included (``bytes``,
        ``bytearray`` or anything else with the buffer protocol)
    :returns: ``(stamp_sec, stamp_nanosec, frame_id, table)``: ``table`` is a read-only
        ``(N, 7)`` float64 view of the poses in ``data``, columns position ``x, y, z`` and
        orientation ``x, y, z, w`` (values as sent: not checked for finiteness)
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
    return stamp_sec, stamp_nanosec, frame_id, table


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
    stamp_sec, stamp_nanosec, frame_id, table = decode_pose_array_table(data)
    poses = np.empty((table.shape[0], 3), dtype=np.float64)
    poses[:, :2] = table[:, :2]
    theta = poses[:, 2]
    np.arctan2(table[:, 5], table[:, 6], out=theta)
    theta *= 2.0
    # 2 * atan2 lies in [-2 pi, 2 pi]; shift only what is outside, to keep the rest exact.
    theta[theta >= math.pi] -= 2.0 * math.pi
    theta[theta < -math.pi] += 2.0 * math.pi
    return stamp_sec, stamp_nanosec, frame_id, poses
