"""
Stationary motion model (Beluga's ``StationaryModel``), numpy only.

For a robot without odometry, or docked: the pose is not moved, but the belief diffuses
with time as a random walk, so that a filter can still follow small unmodelled motion (a
push, a slipping dock) and does not collapse onto one pose. Over ``dt`` seconds every
particle draws ``e_x``, ``e_y``, ``e_theta`` of variance ``q_x dt``, ``q_y dt``,
``q_theta dt`` and moves by them in its own frame::

    x' = x + e_x cos(theta) - e_y sin(theta)
    y' = y + e_x sin(theta) + e_y cos(theta)
    theta' = wrap(theta + e_theta)

The variance grows linearly with time whatever the update rate: ``n`` updates of ``dt / n``
spread the cloud exactly as one of ``dt`` (for Gaussian noise and ``q_x = q_y``; otherwise
to first order, as the heading turns between them). Beluga instead adds a fixed standard
deviation of 0.02 (m and rad) per update, so its cloud's spread depends on how often the
filter runs; here the parameters are rates, :class:`StationaryDiffusion`
(``sqrt(q)`` is the standard deviation after one second).

The map from ``(e_x, e_y, e_theta)`` to the pose is a rotation (Jacobian 1), so the density
over those errors is the density over poses.
"""

import math
from typing import Any, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

from ._kernels import (block_noise, blocks, check_variances, joint_log_density, output_array,
                       particle_array, scratch, unmoved, wrap_into)
from .alphas import StationaryDiffusion
from .angles import wrap_angle
from .noise import check_distribution
from .omni_model import _rotate_step


DiffusionLike = Union[StationaryDiffusion, Sequence[float]]
FloatArray = npt.NDArray[np.float64]
Triple = Tuple[FloatArray, FloatArray, FloatArray]
Density = Union[float, FloatArray]


def _check_dt(dt: Any) -> float:
    try:
        seconds = float(dt)
    except (TypeError, ValueError):
        raise ValueError(f'dt must be a number of seconds, got {dt!r}') from None
    if not math.isfinite(seconds) or seconds < 0.0:
        raise ValueError(f'dt must be finite and >= 0, got {seconds}')
    return seconds


def stationary_variances(dt: npt.ArrayLike, diffusion: DiffusionLike) -> Triple:
    """Return the variances ``(q_x dt, q_y dt, q_theta dt)`` (m^2, m^2, rad^2) of ``dt`` s."""
    rates = StationaryDiffusion.coerce(diffusion)
    seconds = np.asarray(dt, dtype=np.float64)
    with np.errstate(over='ignore'):  # an overflow is rejected by check_variances
        return (np.asarray(rates.x * seconds), np.asarray(rates.y * seconds),
                np.asarray(rates.theta * seconds))


def sample_motion_model_stationary(dt: float, x_prev: npt.ArrayLike, diffusion: DiffusionLike,
                                   rng: np.random.Generator, distribution: str = 'normal', *,
                                   out: Optional[FloatArray] = None,
                                   check_finite: bool = True,
                                   fast_trig: bool = False,
                                   prepared_noise: Optional[FloatArray] = None) -> FloatArray:
    """
    Diffuse every particle for ``dt`` seconds (see the module docstring), whole-array.

    :param dt: seconds since the last update, ``>= 0``; 0 leaves the poses unchanged (theta
        wrapped) and draws no random numbers.
    :param x_prev: particles, shape ``(N, 3)``, metres and radians.
    :param diffusion: :class:`StationaryDiffusion` or ``(q_x, q_y, q_theta)`` in m^2/s,
        m^2/s, rad^2/s.
    :param rng: the random generator.
    :param distribution: ``'normal'``, ``'normal_12'`` or ``'triangular'``.
    :param out: ``(N, 3)`` float64 array for the result; may be ``x_prev`` itself (in place).
    :param check_finite: reject non-finite particles.
    :param fast_trig: evaluate the heading's cosine and sine in float32 (error below 1e-6 of
        the step; :func:`~._kernels.unit_vectors`).
    :param prepared_noise: the standardised noise for this call from
        :func:`motion_model_ros.draw_sampler_noise`; consumed, same result as drawing here.
    :return: the new particles, shape ``(N, 3)``, theta wrapped into ``[-pi, pi)``.
    """
    check_distribution(distribution)
    dt = _check_dt(dt)
    variances = stationary_variances(dt, diffusion)
    check_variances(*variances)
    x_prev = particle_array(x_prev, check_finite)
    out = output_array(x_prev, out)
    if dt == 0.0:
        return unmoved(x_prev, out)
    scale_x, scale_y, scale_theta = (math.sqrt(float(v)) for v in variances)
    # A circular Gaussian is the same in every frame: no rotation needed (not so for the
    # triangular and 12-uniform noises, whose 2-D shape is a square's).
    isotropic = distribution == 'normal' and scale_x == scale_y
    for block in blocks(x_prev.shape[0]):
        error_x, error_y, error_theta = block_noise(rng, distribution, block, prepared_noise)
        previous = x_prev[block]
        target = out[block]
        error_theta *= scale_theta
        error_theta += previous[:, 2]  # final heading before wrapping
        error_x *= scale_x
        error_y *= scale_y
        if isotropic:
            np.add(previous[:, 0], error_x, out=target[:, 0])
            np.add(previous[:, 1], error_y, out=target[:, 1])
        else:
            heading = scratch('omni_heading', block.stop - block.start)
            np.copyto(heading, previous[:, 2])
            _rotate_step(previous, target, heading, error_x, error_y, fast_trig)
        wrap_into(error_theta, target[:, 2])
    return out


def log_motion_model_stationary(x_t: npt.ArrayLike, dt: npt.ArrayLike, x_prev: npt.ArrayLike,
                                diffusion: DiffusionLike, distribution: str = 'normal', *,
                                jacobian: bool = False) -> Density:
    """Natural log of :func:`motion_model_stationary` (no underflow for unlikely poses)."""
    check_distribution(distribution)
    del jacobian  # 1: the same density either way (see motion_model_stationary)
    seconds = np.asarray(dt, dtype=np.float64)
    if not np.all(np.isfinite(seconds) & (seconds >= 0.0)):
        raise ValueError('dt must be finite and >= 0')
    variances = stationary_variances(seconds, diffusion)
    after = np.asarray(x_t, dtype=np.float64)
    before = np.asarray(x_prev, dtype=np.float64)
    cos_theta, sin_theta = np.cos(before[..., 2]), np.sin(before[..., 2])
    dx = after[..., 0] - before[..., 0]
    dy = after[..., 1] - before[..., 1]
    errors = (dx * cos_theta + dy * sin_theta, dy * cos_theta - dx * sin_theta,
              wrap_angle(after[..., 2] - before[..., 2]))
    total = joint_log_density(errors, variances, distribution)
    return float(total) if np.ndim(total) == 0 else total


def motion_model_stationary(x_t: npt.ArrayLike, dt: npt.ArrayLike, x_prev: npt.ArrayLike,
                            diffusion: DiffusionLike, distribution: str = 'normal', *,
                            jacobian: bool = False) -> Density:
    """
    Density ``p(x_t | dt, x_prev)`` of the stationary model: the sampler's, exactly.

    ``prob(e_x, q_x dt) prob(e_y, q_y dt) prob(e_theta, q_theta dt)`` with ``(e_x, e_y)`` the
    displacement in the frame of ``x_prev`` and ``e_theta`` the wrapped rotation.

    :param x_t: hypothesised poses, ``(..., 3)``; broadcasts against ``x_prev``.
    :param dt: seconds, ``>= 0``, scalar or one per pose (0 gives a Dirac at ``x_prev``).
    :param x_prev: previous poses, ``(..., 3)``.
    :param diffusion: :class:`StationaryDiffusion` or 3 numbers.
    :param distribution: ``'normal'`` (also used for ``'normal_12'``) or ``'triangular'``.
    :param jacobian: accepted for symmetry with the other models: the errors map to the pose
        by a rotation (Jacobian 1), so the result is always the density over poses,
        1/(m^2 rad), which integrates to 1 (each heading counted once: exact while the
        heading's spread is well below pi).
    :return: one density per broadcast pose. NaN inputs give NaN.
    """
    log_density = log_motion_model_stationary(x_t, dt, x_prev, diffusion, distribution,
                                              jacobian=jacobian)
    return float(np.exp(log_density)) if np.ndim(log_density) == 0 else np.exp(log_density)
