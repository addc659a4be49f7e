"""
Stationary motion model (Beluga's ``StationaryModel``), ROS-free.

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

from dataclasses import astuple, dataclass, fields
import math
from typing import Optional, Sequence, Union

import numpy as np

from ._particle_arrays import (block_noise, blocks, check_variances, combine_log_terms,
                               output_array, particle_array, scratch, wrap_into)
from .angles import wrap_angle
from .noise import check_distribution, log_prob
from .omni_model import _rotate_step


@dataclass(frozen=True)
class StationaryDiffusion:
    """
    Diffusion rates of the stationary model: variance added per second (all >= 0).

    ``x`` and ``y`` (m^2/s) are along and across each particle's heading, ``theta``
    (rad^2/s). After ``dt`` seconds the displacement has variance ``x dt`` etc.; ``sqrt(x)``
    is the standard deviation after one second (m). This is the spectral density ``q`` of
    continuous white noise (a Kalman filter's process noise), not the physicists' diffusion
    coefficient ``D`` (variance ``2 D t``).
    """

    x: float = 0.0
    y: float = 0.0
    theta: float = 0.0

    def __post_init__(self) -> None:
        for field in fields(self):
            value = getattr(self, field.name)
            try:
                value = float(value)
            except (TypeError, ValueError):
                raise ValueError(f'diffusion {field.name} must be a number, got {value!r}'
                                 ) from None
            if not math.isfinite(value) or value < 0.0:
                raise ValueError(f'diffusion {field.name} must be finite and >= 0, '
                                 f'got {value!r}')
            object.__setattr__(self, field.name, value)

    @classmethod
    def coerce(cls, diffusion: Union['StationaryDiffusion', Sequence[float]]
               ) -> 'StationaryDiffusion':
        """Return ``diffusion`` as ``StationaryDiffusion``, from an instance or 3 numbers."""
        if isinstance(diffusion, cls):
            return diffusion
        values = tuple(np.asarray(diffusion, dtype=object).ravel())
        if len(values) != 3:
            raise ValueError('stationary model needs 3 diffusion rates (x, y, theta), '
                             f'got {len(values)}')
        return cls(*values)

    def as_tuple(self) -> tuple:
        """Return ``(x, y, theta)`` in m^2/s, m^2/s, rad^2/s."""
        return astuple(self)


DiffusionLike = Union[StationaryDiffusion, Sequence[float]]


def _check_dt(dt) -> float:
    try:
        dt = float(dt)
    except (TypeError, ValueError):
        raise ValueError(f'dt must be a number of seconds, got {dt!r}') from None
    if not math.isfinite(dt) or dt < 0.0:
        raise ValueError(f'dt must be finite and >= 0, got {dt}')
    return dt


def stationary_variances(dt, diffusion: DiffusionLike):
    """Return the variances ``(q_x dt, q_y dt, q_theta dt)`` (m^2, m^2, rad^2) of ``dt`` s."""
    diffusion = StationaryDiffusion.coerce(diffusion)
    dt = np.asarray(dt, dtype=np.float64)
    with np.errstate(over='ignore'):  # an overflow is rejected by check_variances
        return diffusion.x * dt, diffusion.y * dt, diffusion.theta * dt


def sample_motion_model_stationary(dt: float, x_prev, diffusion: DiffusionLike,
                                   rng: np.random.Generator, distribution: str = 'normal', *,
                                   out: Optional[np.ndarray] = None,
                                   check_finite: bool = True,
                                   fast_trig: bool = False,
                                   prepared_noise: Optional[np.ndarray] = None) -> np.ndarray:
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
    :param fast_trig: evaluate the heading's tangent in float32 (error below 1e-6 of the step).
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
        if out is not x_prev:
            out[...] = x_prev
        wrap_angle(out[:, 2], out=out[:, 2])
        return out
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


def log_motion_model_stationary(x_t, dt, x_prev, diffusion: DiffusionLike,
                                distribution: str = 'normal', *, jacobian: bool = False):
    """Natural log of :func:`motion_model_stationary` (no underflow for unlikely poses)."""
    check_distribution(distribution)
    del jacobian  # 1: the same density either way (see motion_model_stationary)
    dt = np.asarray(dt, dtype=np.float64)
    if not np.all(np.isfinite(dt) & (dt >= 0.0)):
        raise ValueError('dt must be finite and >= 0')
    variances = stationary_variances(dt, diffusion)
    x_t = np.asarray(x_t, dtype=np.float64)
    x_prev = np.asarray(x_prev, dtype=np.float64)
    cos_theta, sin_theta = np.cos(x_prev[..., 2]), np.sin(x_prev[..., 2])
    dx = x_t[..., 0] - x_prev[..., 0]
    dy = x_t[..., 1] - x_prev[..., 1]
    errors = (dx * cos_theta + dy * sin_theta, dy * cos_theta - dx * sin_theta,
              wrap_angle(x_t[..., 2] - x_prev[..., 2]))
    total = combine_log_terms(tuple(log_prob(error, variance, distribution)
                                    for error, variance in zip(errors, variances)))
    return float(total) if np.ndim(total) == 0 else total


def motion_model_stationary(x_t, dt, x_prev, diffusion: DiffusionLike,
                            distribution: str = 'normal', *, jacobian: bool = False):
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
