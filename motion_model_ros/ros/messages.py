"""
ROS messages to engine events and back (no rclpy import: messages are read by attribute).

Everything here reads messages by attribute only (``msg.header.stamp.sec``, ...), so it works on
rclpy messages and on the message objects of the ``rosbags`` library alike: the live node and the
offline bag mode turn the same messages into the same events. No rclpy import.

Stamps: ``builtin_interfaces/Time`` (``sec``, ``nanosec``) becomes float seconds for the engine.
A float keeps about 0.24 microseconds of resolution at today's epoch times, so a stamp that must
be echoed exactly (the odometry stamp that triggered an update) should be kept as the original
``(sec, nanosec)`` pair rather than rebuilt from the float.
"""

import math
from typing import Any, Optional, Tuple

import numpy as np
import numpy.typing as npt

from ..core.angles import yaw_from_quaternion
from ..engine.config import MAX_INPUT_MAGNITUDE

#: A ``builtin_interfaces/Time`` as ``(sec, nanosec)``: kept exact where a stamp is echoed.
Stamp = Tuple[int, int]
#: Nanoseconds per second.
NS = 1_000_000_000
FloatArray = npt.NDArray[np.float64]

#: Indices of x, y and yaw (rotation about Z) in a ROS 6x6 pose covariance.
POSE_COVARIANCE_XYT = (0, 1, 5)
#: Their 3x3 block's flat indices in the row-major 6x6 matrix.
_XYT_FLAT = np.array([6 * row + column for row in POSE_COVARIANCE_XYT
                      for column in POSE_COVARIANCE_XYT])


class InvalidOrientation(ValueError):
    """A quaternion that has no yaw: zero or not finite."""


# --- stamps ----------------------------------------------------------------------------------

def stamp_to_seconds(stamp: Any) -> float:
    """
    Return a ``builtin_interfaces/Time``-like ``stamp`` (``sec``, ``nanosec``) in seconds.

    Computed from the exact integer nanosecond count, so the result is the float nearest to the
    true time.
    """
    return (int(stamp.sec) * NS + int(stamp.nanosec)) / 1e9


def recorded_stamp_seconds(sec: int, nanosec: int, receive_ns: int) -> float:
    """
    Return a recorded header stamp in seconds as the node reads it (:func:`stamp_to_seconds`).

    A zero stamp means unset (``ros2 topic pub`` sends one): the receive time ``receive_ns``
    (ns, e.g. a bag's recording time) stands in for it, as the node uses the time of receipt.
    """
    if int(sec) == 0 and int(nanosec) == 0:
        return receive_ns / 1e9
    return (int(sec) * NS + int(nanosec)) / 1e9


def seconds_to_stamp(seconds: float) -> Stamp:
    """
    Return float ``seconds`` as ``(sec, nanosec)``, rounded to the nearest nanosecond.

    ``nanosec`` is in ``[0, 10^9)``; negative times have a negative ``sec``. Raises
    ``ValueError`` for non-finite input.
    """
    if not math.isfinite(seconds):
        raise ValueError(f'time must be finite, got {seconds}')
    sec = math.floor(seconds)
    nanosec = round((seconds - sec) * 1e9)  # seconds - sec is exact in floating point
    if nanosec >= NS:
        sec, nanosec = sec + 1, nanosec - NS
    return int(sec), int(nanosec)


# --- messages --------------------------------------------------------------------------------

def _yaw(orientation: Any) -> float:
    try:
        return yaw_from_quaternion(float(orientation.x), float(orientation.y),
                                   float(orientation.z), float(orientation.w))
    except ValueError as error:
        raise InvalidOrientation(str(error)) from None


def odometry_event(msg: Any) -> Tuple[float, float, float, float, float, float]:
    """
    Turn a ``nav_msgs/Odometry`` into ``(stamp_s, x, y, yaw, v, omega)``.

    ``stamp_s`` from the header (s); pose ``x, y`` (m) and ``yaw`` (rad) from the quaternion
    (non-normalised is fine, the yaw formula is scale-invariant); ``v = twist.linear.x`` (m/s),
    ``omega = twist.angular.z`` (rad/s) in the child (base) frame. Values are not checked for
    finiteness (the engine rejects that, by kind); a zero or non-finite quaternion raises
    :class:`InvalidOrientation`.
    """
    pose = msg.pose.pose
    twist = msg.twist.twist
    return (stamp_to_seconds(msg.header.stamp), float(pose.position.x),
            float(pose.position.y), _yaw(pose.orientation), float(twist.linear.x),
            float(twist.angular.z))


def twist_command(msg: Any) -> Tuple[float, float]:
    """Turn a ``geometry_msgs/Twist`` into ``(v, omega)`` (m/s, rad/s); it has no stamp."""
    return float(msg.linear.x), float(msg.angular.z)


def twist_stamped_command(msg: Any) -> Tuple[float, float, float]:
    """Turn a ``geometry_msgs/TwistStamped`` into ``(stamp_s, v, omega)`` (s, m/s, rad/s)."""
    v, omega = twist_command(msg.twist)
    return stamp_to_seconds(msg.header.stamp), v, omega


def initial_pose_event(msg: Any) -> Tuple[str, FloatArray, FloatArray]:
    """
    Turn a ``geometry_msgs/PoseWithCovarianceStamped`` into ``(frame_id, mean, cov)``.

    ``mean = (x, y, yaw)`` (m, m, rad), ``cov`` the 3x3 block of x, y and rotation about Z of
    the row-major 6x6 covariance (m^2, m rad, rad^2), as RViz's "2D Pose Estimate" sends it.
    Not checked for finiteness or positive semi-definiteness (the engine's
    ``initialize`` rejects those); a zero quaternion raises :class:`InvalidOrientation`, a
    position beyond :data:`~motion_model_ros.engine.config.MAX_INPUT_MAGNITUDE` (m) or a
    covariance entry beyond its square ``ValueError``.
    """
    pose = msg.pose.pose
    mean = np.array([float(pose.position.x), float(pose.position.y), _yaw(pose.orientation)])
    full = np.asarray(msg.pose.covariance, dtype=np.float64)
    if full.size != 36:
        raise ValueError(f'pose covariance must have 36 entries, got {full.size}')
    index = np.array(POSE_COVARIANCE_XYT)
    cov = full.reshape(6, 6)[np.ix_(index, index)].copy()
    if np.any(np.abs(mean[:2]) > MAX_INPUT_MAGNITUDE):
        raise ValueError(f'initial pose position beyond {MAX_INPUT_MAGNITUDE:g} m')
    if np.any(np.abs(cov) > MAX_INPUT_MAGNITUDE ** 2):
        raise ValueError(f'initial pose covariance beyond {MAX_INPUT_MAGNITUDE ** 2:g}')
    return str(msg.header.frame_id), mean, cov


def pose_covariance_6x6(cov_xyt: npt.ArrayLike) -> FloatArray:
    """Embed a 3x3 covariance of ``(x, y, yaw)`` in a ROS 6x6 pose covariance (zeros elsewhere)."""
    full = np.zeros(36)
    full[_XYT_FLAT] = np.reshape(cov_xyt, 9)  # the 3x3 block at rows and columns x, y, yaw
    return full.reshape(6, 6)


def decimation_indices(count: int, limit: int) -> Optional[npt.NDArray[np.int64]]:
    """
    Return the indices of at most ``limit`` of ``count`` particles, spread evenly (or None).

    ``limit <= 0`` or ``limit >= count`` means all (None). Otherwise exactly ``limit``
    distinct, increasing indices ``floor(i * count / limit)``; the particles are exchangeable,
    so an even spread is an unbiased thinning of the cloud.
    """
    if limit <= 0 or limit >= count:
        return None
    return np.arange(limit, dtype=np.int64) * count // limit
