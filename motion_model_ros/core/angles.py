"""Angle arithmetic: the one angle wrap of the package, and yaw <-> quaternion (numpy only)."""

import math
from typing import Optional, Tuple, Union, overload

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

TWO_PI = 2.0 * math.pi

_INV_TWO_PI = 1.0 / TWO_PI
_BELOW_PI = math.nextafter(math.pi, 0.0)


def wrap_turns(angle: FloatArray, turns: FloatArray, result: FloatArray,
               out: FloatArray) -> FloatArray:
    """
    Wrap ``angle`` into ``out``: ``a - 2 pi floor(a / (2 pi) + 1/2)``, clipped to ``[-pi, pi)``.

    The arithmetic of :func:`wrap_angle` on caller-given buffers: ``turns`` receives the whole
    turns, ``result`` the difference (scratch: may be ``angle`` itself, then lost), ``out``
    the clipped angles (may be ``result``, or a strided column). No ``errstate``: the caller
    decides.
    """
    np.multiply(angle, _INV_TWO_PI, out=turns)
    turns += 0.5
    np.floor(turns, out=turns)
    turns *= TWO_PI
    np.subtract(angle, turns, out=result)
    # np.clip's bits in two ufunc calls, without its four Python-level wrappers
    np.maximum(result, -math.pi, out=result)
    return np.minimum(result, _BELOW_PI, out=out)


@overload
def wrap_angle(angle: float, out: None = None, scratch: None = None) -> float: ...


@overload
def wrap_angle(angle: npt.ArrayLike, out: Optional[FloatArray] = None,
               scratch: Optional[FloatArray] = None) -> Union[float, FloatArray]: ...


def wrap_angle(angle: npt.ArrayLike, out: Optional[FloatArray] = None,
               scratch: Optional[FloatArray] = None) -> Union[float, FloatArray]:
    """
    Map angles (radians) into ``[-pi, pi)``, element-wise.

    Every angle difference in the motion models goes through this: the book warns that
    forgetting it is "a common error that tends to be difficult to debug". Computed as
    ``a - 2 pi floor(a / (2 pi) + 1/2)`` (eight times cheaper than ``np.mod``), then clipped
    so that rounding can never leave the interval (:func:`wrap_turns`).

    :param angle: scalar or array of angles in radians.
    :param out: optional float64 array to write the result into (may be ``angle`` itself).
    :param scratch: optional float64 array of the same shape for the intermediate turns.
    :return: the wrapped angles; a Python float for a scalar input without ``out``.
    """
    if out is None and (isinstance(angle, float) or np.ndim(angle) == 0):
        value = float(angle)  # type: ignore[arg-type]
        if not math.isfinite(value):
            return math.nan
        wrapped = value - TWO_PI * math.floor(value * _INV_TWO_PI + 0.5)
        return min(max(wrapped, -math.pi), _BELOW_PI)
    array = np.asarray(angle, dtype=np.float64)
    turns = np.empty_like(array) if scratch is None else scratch
    result = np.empty_like(array) if out is None else out
    with np.errstate(invalid='ignore', over='ignore'):  # inf and NaN map to NaN quietly
        return wrap_turns(array, turns, result, result)


def yaw_from_quaternion(x: float, y: float, z: float, w: float) -> float:
    """
    Return the yaw (rotation about z, radians in ``[-pi, pi)``) of a quaternion.

    Non-normalised quaternions are accepted (the formula is scale-invariant); a zero or
    non-finite quaternion has no orientation and raises ``ValueError``.
    """
    norm2 = x * x + y * y + z * z + w * w
    if not math.isfinite(norm2) or norm2 < 1e-12:
        raise ValueError(f'quaternion ({x}, {y}, {z}, {w}) is zero or not finite')
    return wrap_angle(math.atan2(2.0 * (w * z + x * y), w * w + x * x - y * y - z * z))


def quaternion_from_yaw(yaw: float) -> Tuple[float, float, float, float]:
    """Return the unit quaternion ``(x, y, z, w)`` of a rotation by ``yaw`` radians about z."""
    half = 0.5 * yaw
    return (0.0, 0.0, math.sin(half), math.cos(half))
