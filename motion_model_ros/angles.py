"""Angle arithmetic shared by the models, the particle set and the node (ROS-free)."""

import math

import numpy as np

TWO_PI = 2.0 * math.pi


def wrap_angle(angle, out=None):
    """Map angles (radians) into ``[-pi, pi)``, element-wise.

    Every angle difference in the motion models goes through this: the book warns that
    forgetting it is "a common error that tends to be difficult to debug".

    :param angle: scalar or array of angles in radians.
    :param out: optional float array to write the result into (may be ``angle`` itself).
    :return: the wrapped angles; a Python float for a scalar input without ``out``.
    """
    if out is None:
        wrapped = np.mod(np.add(angle, math.pi), TWO_PI) - math.pi
        return float(wrapped) if np.ndim(wrapped) == 0 else wrapped
    np.add(angle, math.pi, out=out)
    np.mod(out, TWO_PI, out=out)
    np.subtract(out, math.pi, out=out)
    return out


def yaw_from_quaternion(x: float, y: float, z: float, w: float) -> float:
    """Return the yaw (rotation about z, radians in ``[-pi, pi)``) of a quaternion.

    Non-normalised quaternions are accepted (the formula is scale-invariant); a zero or
    non-finite quaternion has no orientation and raises ``ValueError``.
    """
    norm2 = x * x + y * y + z * z + w * w
    if not math.isfinite(norm2) or norm2 < 1e-12:
        raise ValueError(f'quaternion ({x}, {y}, {z}, {w}) is zero or not finite')
    return wrap_angle(math.atan2(2.0 * (w * z + x * y), w * w + x * x - y * y - z * z))


def quaternion_from_yaw(yaw: float) -> tuple:
    """Return the unit quaternion ``(x, y, z, w)`` of a rotation by ``yaw`` radians about z."""
    half = 0.5 * yaw
    return (0.0, 0.0, math.sin(half), math.cos(half))
