"""Planar rigid motions: relative pose, composition and geodesic interpolation."""

import numpy as np
from numpy.typing import ArrayLike

from ..core.angles import wrap_angle


def se2_relative(pose_a: ArrayLike, pose_b: ArrayLike) -> np.ndarray:
    """
    Return ``pose_b`` in the frame of ``pose_a``: ``(forward m, left m, turn rad)``, ``(..., 3)``.

    Broadcasts over leading axes; the turn is wrapped into ``[-pi, pi)``.
    """
    pose_a = np.asarray(pose_a, dtype=np.float64)
    pose_b = np.asarray(pose_b, dtype=np.float64)
    dx = pose_b[..., 0] - pose_a[..., 0]
    dy = pose_b[..., 1] - pose_a[..., 1]
    c, s = np.cos(pose_a[..., 2]), np.sin(pose_a[..., 2])
    return np.stack([c * dx + s * dy, c * dy - s * dx,
                     wrap_angle(pose_b[..., 2] - pose_a[..., 2])], axis=-1)


def se2_compose(pose: ArrayLike, delta: ArrayLike) -> np.ndarray:
    """Return ``pose * delta`` (``delta`` in ``pose``'s frame), ``(..., 3)``, theta wrapped."""
    pose = np.asarray(pose, dtype=np.float64)
    delta = np.asarray(delta, dtype=np.float64)
    c, s = np.cos(pose[..., 2]), np.sin(pose[..., 2])
    return np.stack([pose[..., 0] + c * delta[..., 0] - s * delta[..., 1],
                     pose[..., 1] + s * delta[..., 0] + c * delta[..., 1],
                     wrap_angle(pose[..., 2] + delta[..., 2])], axis=-1)


def sin_over(x: np.ndarray) -> np.ndarray:
    """Return ``sin(x) / x`` (1 at 0)."""
    with np.errstate(invalid='ignore', divide='ignore'):
        return np.where(np.abs(x) < 1e-6, 1.0 - x * x / 6.0, np.sin(x) / x)


def one_minus_cos_over(x: np.ndarray) -> np.ndarray:
    """Return ``(1 - cos(x)) / x`` (0 at 0)."""
    with np.errstate(invalid='ignore', divide='ignore'):
        return np.where(np.abs(x) < 1e-6, 0.5 * x, (1.0 - np.cos(x)) / x)


def se2_interpolate(pose_a: ArrayLike, pose_b: ArrayLike, fraction: ArrayLike) -> np.ndarray:
    """
    Interpolate along the SE(2) geodesic (constant twist) from ``pose_a`` to ``pose_b``.

    ``fraction`` 0 gives ``pose_a``, 1 gives ``pose_b``; a robot moving on a circular arc at
    constant speed is interpolated exactly. Broadcasts; ``(..., 3)``.
    """
    delta = se2_relative(pose_a, pose_b)
    w = delta[..., 2]
    half = 0.5 * w
    # twist (vx, vy) with exp(twist) = delta: V(w)^-1 (dx, dy), V^-1 = [[A, B], [-B, A]]
    with np.errstate(invalid='ignore', divide='ignore'):
        a = np.where(np.abs(half) < 1e-6, 1.0 - half * half / 3.0,
                     half * np.cos(half) / np.sin(half))
    vx = a * delta[..., 0] + half * delta[..., 1]
    vy = -half * delta[..., 0] + a * delta[..., 1]
    fraction = np.asarray(fraction, dtype=np.float64)
    ws = w * fraction
    sx, sy = vx * fraction, vy * fraction
    p, q = sin_over(ws), one_minus_cos_over(ws)
    step = np.stack([p * sx - q * sy, q * sx + p * sy, ws], axis=-1)
    return se2_compose(pose_a, step)
