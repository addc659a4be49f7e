"""
Velocity motion model, Probabilistic Robotics section 5.3 (Tables 5.1 and 5.3), numpy only.

The control ``u_t = (v, omega)`` (m/s, rad/s) is held for ``dt`` seconds. Two departures from
the book's literal formulas make the model exact everywhere, without changing its values where
the book's formulas are defined:

* Sampling uses the closed form ``x' = x + v dt S cos(theta + phi/2)``,
  ``y' = y + v dt S sin(theta + phi/2)`` with ``phi = omega_hat dt`` and
  ``S = sin(phi/2) / (phi/2)`` (``S = 1`` at 0), which equals Table 5.3's
  ``x - v/omega sin(theta) + v/omega sin(theta + omega dt)`` and stays exact as
  ``omega_hat -> 0`` (a straight line, not a division by zero).
* The density inverts the motion with the **signed** radius (the centre's offset along the
  robot's left normal), so that driving forward on a clockwise arc gets ``v_hat > 0`` and the
  model is mirror-symmetric; straight-line motion (centre at infinity) is the limit, not a
  special case. See :func:`velocity_inverse`.
"""

import math
from typing import Any, List, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

from ._kernels import (advance_positions, block_noise, block_of, blocks, check_variances,
                       divide_by_jacobian, joint_log_density, output_array, particle_array,
                       scratch, unit_vectors, unmoved, wrap_into)
from .alphas import VelocityAlphas
from .angles import wrap_angle
from .noise import check_distribution

AlphasLike = Union[VelocityAlphas, Sequence[float]]
FloatArray = npt.NDArray[np.float64]
#: A density: a Python float for one pose, else one value per broadcast pose.
Density = Union[float, FloatArray]


def _check_dt(dt: float, allow_zero: bool) -> float:
    try:
        seconds = float(dt)
    except (TypeError, ValueError):
        raise ValueError(f'dt must be a number of seconds, got {dt!r}') from None
    if not np.isfinite(seconds) or seconds < 0.0 or (seconds == 0.0 and not allow_zero):
        raise ValueError(f'dt must be finite and {">=" if allow_zero else ">"} 0, '
                         f'got {seconds}')
    return seconds


def _check_dt_array(dt: npt.ArrayLike) -> FloatArray:
    """Densities take one ``dt`` or one per broadcast pose (intervals of different length)."""
    try:
        seconds = np.asarray(dt, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f'dt must be seconds, got {dt!r}') from None
    if not np.all(np.isfinite(seconds) & (seconds > 0.0)):
        raise ValueError('dt must be finite and > 0')
    return seconds


def _sinc_series() -> Tuple[List[float], List[float]]:
    """
    Return the coefficients and ranges of the truncated Taylor series of ``sin(h) / (2 h)``.

    ``coefficients[k] = (-1)^k / (2 (2k + 1)!)`` multiplies ``h^(2k)``; ``limits[K]`` is the
    largest ``h^2`` for which the terms up to ``k = K`` are exact to ``2^-53`` relative, one
    float64 rounding (the first omitted term of this alternating series bounds the error,
    and the sum is at least ``sin(1.14) / 1.14 > 0.77``).
    """
    coefficients = [(-1.0) ** k / (2.0 * math.factorial(2 * k + 1)) for k in range(10)]
    limits = [(math.factorial(2 * k + 3) * 0.77 * 2.0 ** -53) ** (1.0 / (k + 1))
              for k in range(9)]
    return coefficients, limits


_SINC_COEFFICIENTS, _SINC_LIMITS = _sinc_series()


def _half_chord(half_turn: FloatArray, fast_trig: bool) -> FloatArray:
    """
    Return ``sin(h) / (2 h)`` element-wise (``S / 2``), ``1/2`` at ``h = 0``.

    A particle's half turn ``h = omega_hat dt / 2`` is small in practice, so the block is
    evaluated as the shortest Taylor polynomial in ``h^2`` that is exact to ``2^-53`` for
    the block's largest ``|h|`` (4 terms for ``|h| < 0.048``, 9 up to ``|h| < 1.13``): a few
    float64 roundings, no division, no ``0 / 0``. Beyond that, ``sin h`` comes from
    :func:`~._kernels.unit_vectors` (float64, or float32 with ``fast_trig``); there the series
    ``1 - h^2 / 6`` (error below ``h^4 / 120 < 1e-18`` for ``|h| < 1e-4``) avoids ``0 / 0``
    and underflow.
    """
    size = half_turn.shape[0]
    ratio = scratch('chord', size)
    square = np.square(half_turn, out=scratch('temporary_a', size))
    largest = float(np.maximum.reduce(square)) if size else 0.0
    for terms, limit in enumerate(_SINC_LIMITS):
        if largest <= limit:
            if terms == 0:
                ratio.fill(0.5)
                return ratio
            np.multiply(square, _SINC_COEFFICIENTS[terms], out=ratio)
            ratio += _SINC_COEFFICIENTS[terms - 1]
            for coefficient in _SINC_COEFFICIENTS[terms - 2::-1]:
                ratio *= square
                ratio += coefficient
            return ratio
    with np.errstate(invalid='ignore', divide='ignore'):  # 0 / 0 at h = 0: series below
        np.divide(unit_vectors(half_turn, fast_trig).imag, half_turn, out=ratio)
        ratio *= 0.5
    small = np.less(np.abs(half_turn, out=square), 1e-4, out=scratch('small', size, np.bool_))
    if small.any():
        where = np.flatnonzero(small)
        series = np.square(half_turn[where])
        series *= -1.0 / 6.0
        series += 1.0
        series *= 0.5
        ratio[where] = series
    return ratio


def velocity_variances(v: npt.ArrayLike, omega: npt.ArrayLike, alphas: AlphasLike
                       ) -> Tuple[FloatArray, FloatArray, FloatArray]:
    """
    Variances of the errors of ``v``, ``omega`` and ``gamma`` (Tables 5.1 and 5.3).

    :return: ``(alpha1 v^2 + alpha2 omega^2, alpha3 v^2 + alpha4 omega^2,
        alpha5 v^2 + alpha6 omega^2)`` in (m/s)^2, (rad/s)^2, (rad/s)^2.
    """
    alphas = VelocityAlphas.coerce(alphas)  # fields directly: as_tuple() deep-copies
    a1, a2, a3, a4, a5, a6 = (alphas.alpha1, alphas.alpha2, alphas.alpha3, alphas.alpha4,
                              alphas.alpha5, alphas.alpha6)
    v2 = np.square(v)
    omega2 = np.square(omega)
    return a1 * v2 + a2 * omega2, a3 * v2 + a4 * omega2, a5 * v2 + a6 * omega2


def sample_motion_model_velocity(u_t: npt.ArrayLike, x_prev: npt.ArrayLike, dt: float,
                                 alphas: AlphasLike,
                                 rng: np.random.Generator, distribution: str = 'normal', *,
                                 out: Optional[FloatArray] = None,
                                 check_finite: bool = True,
                                 fast_trig: bool = False,
                                 prepared_noise: Optional[FloatArray] = None) -> FloatArray:
    """
    Sample ``x_t ~ p(x_t | u_t, x_prev)`` for every particle (Table 5.3), whole-array.

    ``v_hat = v + sample(alpha1 v^2 + alpha2 omega^2)``,
    ``omega_hat = omega + sample(alpha3 v^2 + alpha4 omega^2)``,
    ``gamma_hat = sample(alpha5 v^2 + alpha6 omega^2)``; the pose moves along the arc of
    ``(v_hat, omega_hat)`` for ``dt`` and then turns by ``gamma_hat dt``.

    :param u_t: ``(v, omega)`` in m/s and rad/s, shape ``(2,)`` (or ``(N, 2)``). Must be finite.
    :param x_prev: particles, shape ``(N, 3)``, metres and radians.
    :param dt: seconds the control is held, ``>= 0``; ``dt = 0`` leaves the poses unchanged
        (theta wrapped) and draws no random numbers.
    :param alphas: :class:`VelocityAlphas` or 6 numbers.
    :param rng: the random generator.
    :param distribution: ``'normal'``, ``'normal_12'`` or ``'triangular'``.
    :param out: ``(N, 3)`` float64 array for the result; may be ``x_prev`` itself (in place).
    :param fast_trig: the heading's trigonometry in float32 (:func:`~._kernels.unit_vectors`).
    :param prepared_noise: this call's standardised noise, drawn ahead by
        :func:`~._kernels.draw_sampler_noise` (see :mod:`~.prefetch`); consumed.
    :param check_finite: reject non-finite particles.
    :return: the new particles, shape ``(N, 3)``, theta wrapped into ``[-pi, pi)``.
    """
    check_distribution(distribution)
    u_t = np.asarray(u_t, dtype=np.float64)
    if u_t.shape[-1:] != (2,):
        raise ValueError(f'u_t must have shape (..., 2) = (v, omega), got {u_t.shape}')
    if not np.all(np.isfinite(u_t)):
        raise ValueError('u_t (v, omega) must be finite')
    dt = _check_dt(dt, allow_zero=True)
    x_prev = particle_array(x_prev, check_finite)
    out = output_array(x_prev, out)
    if dt == 0.0:
        return unmoved(x_prev, out)

    v: Any
    omega: Any
    scale_v: Any
    scale_omega: Any
    scale_gamma: Any
    v, omega = u_t[..., 0], u_t[..., 1]
    var_v, var_omega, var_gamma = velocity_variances(v, omega, alphas)
    check_variances(var_v, var_omega, var_gamma)
    scale_v, scale_omega, scale_gamma = (np.sqrt(var_v), np.sqrt(var_omega),
                                         np.sqrt(var_gamma) * dt)
    per_particle = any(np.ndim(value) for value in (scale_v, scale_omega, scale_gamma, v,
                                                    omega))
    if not per_particle:  # one control for all: Python floats are the cheapest operands
        scale_v, scale_omega, scale_gamma, v, omega = (
            float(value) for value in (scale_v, scale_omega, scale_gamma, v, omega))
        arc_scale, arc_offset = scale_v * 2.0 * dt, v * 2.0 * dt
        turn_scale, turn_offset = scale_omega * 0.5 * dt, omega * 0.5 * dt
    for block in blocks(x_prev.shape[0]):
        noise = block_noise(rng, distribution, block, prepared_noise)
        v_hat, half_turn, turn = noise  # views, filled in place below
        if per_particle:
            v_hat *= block_of(scale_v, block)
            v_hat += block_of(v, block)
            v_hat *= 2.0 * dt  # now twice the arc length, 2 v_hat dt
        else:  # (noise scale_v + v) 2 dt, folded
            v_hat *= arc_scale
            v_hat += arc_offset
        if per_particle:
            half_turn *= block_of(scale_omega, block)
            half_turn += block_of(omega, block)
            half_turn *= 0.5 * dt  # phi / 2 = omega_hat dt / 2
        else:  # (noise scale_omega + omega) dt / 2, folded
            half_turn *= turn_scale
            half_turn += turn_offset
        turn *= block_of(scale_gamma, block) if per_particle else scale_gamma

        # chord = v_hat dt S, with S = sin(phi/2) / (phi/2)
        chord = _half_chord(half_turn, fast_trig)
        chord *= v_hat
        previous = x_prev[block]
        heading = v_hat  # theta + phi/2, reusing the buffer
        np.add(previous[:, 2], half_turn, out=heading)
        turn += heading
        turn += half_turn  # theta + phi + gamma_hat dt
        target = out[block]
        advance_positions(previous, target, heading, chord, fast_trig)
        wrap_into(turn, target[:, 2])
    return out


def velocity_inverse(x_t: npt.ArrayLike, x_prev: npt.ArrayLike, dt: npt.ArrayLike
                     ) -> Tuple[FloatArray, FloatArray, FloatArray]:
    """
    Invert the motion ``x_prev -> x_t`` into ``(v_hat, omega_hat, gamma_hat)`` (Table 5.1).

    Lines 2 to 9 of Table 5.1 with the signed radius: the circle through both positions,
    tangent to the start heading, has its centre at signed offset ``r`` along the robot's left
    normal. In the start pose's frame, with ``(a, b)`` the displacement (forward, left), the
    chord angle ``atan2(b, a)`` is half the turn (tangent-chord angle), so
    ``omega_hat dt = wrap(2 atan2(b, a))`` and ``v_hat dt`` is the signed arc length
    ``sign(a) |chord| / S`` with ``S = sin(phi/2) / (phi/2)``. This equals the book's
    ``omega_hat r*`` with ``r*`` signed, and is exact for straight lines (``b = 0``) where the
    book's ``mu`` divides by zero. A pose that did not move (``a = b = 0``) has an undefined
    circle; its rotation is taken as ``omega_hat`` (so ``gamma_hat = 0``).

    :param x_t: poses after the motion, ``(..., 3)``.
    :param x_prev: poses before the motion, ``(..., 3)`` (broadcasts against ``x_t``).
    :param dt: seconds, ``> 0``; a scalar or one per broadcast pose.
    :return: ``(v_hat, omega_hat, gamma_hat)`` in m/s, rad/s, rad/s.
    """
    dt = _check_dt_array(dt)
    x_t = np.asarray(x_t, dtype=np.float64)
    x_prev = np.asarray(x_prev, dtype=np.float64)
    dx = x_t[..., 0] - x_prev[..., 0]
    dy = x_t[..., 1] - x_prev[..., 1]
    cos_theta = np.cos(x_prev[..., 2])
    sin_theta = np.sin(x_prev[..., 2])
    forward = dx * cos_theta + dy * sin_theta
    left = dy * cos_theta - dx * sin_theta
    chord = np.hypot(forward, left)
    total_turn = wrap_angle(x_t[..., 2] - x_prev[..., 2])
    half_turn = 0.5 * np.asarray(wrap_angle(2.0 * np.arctan2(left, forward)))
    half_turn = np.where(chord == 0.0, 0.5 * total_turn, half_turn)
    with np.errstate(invalid='ignore', divide='ignore'):
        sinc = np.where(half_turn == 0.0, 1.0, np.sin(half_turn) / half_turn)
    arc = np.where(forward < 0.0, -chord, chord) / sinc
    omega_hat = 2.0 * half_turn / dt
    gamma_hat = np.asarray(wrap_angle(total_turn - 2.0 * half_turn)) / dt
    return arc / dt, omega_hat, gamma_hat


def velocity_jacobian(v_hat: npt.ArrayLike, omega_hat: npt.ArrayLike, dt: npt.ArrayLike
                      ) -> FloatArray:
    """
    ``|det d(x', y', theta') / d(v_hat, omega_hat, gamma_hat)|`` of Table 5.3's motion.

    ``dt^4 |v_hat| S^2 / 2`` with ``S = sin(phi/2) / (phi/2)``, ``phi = omega_hat dt``: the
    arc ``(v dt, omega dt) -> (x', y')`` has determinant ``dt^2 (|v| dt / 2) S^2`` and
    ``theta'`` moves by ``dt`` per unit of ``gamma_hat``.
    Dividing the density over the noise variables by it gives the density over poses.
    """
    dt = _check_dt_array(dt)
    half_turn = 0.5 * np.asarray(omega_hat, dtype=np.float64) * dt
    with np.errstate(invalid='ignore', divide='ignore'):
        sinc = np.where(half_turn == 0.0, 1.0, np.sin(half_turn) / half_turn)
    return 0.5 * dt ** 4 * np.abs(v_hat) * sinc * sinc


def _log_density(x_t: npt.ArrayLike, u_t: npt.ArrayLike, x_prev: npt.ArrayLike,
                 dt: npt.ArrayLike, alphas: AlphasLike, distribution: str,
                 jacobian: bool) -> Density:
    check_distribution(distribution)
    u_t = np.asarray(u_t, dtype=np.float64)
    if u_t.shape[-1:] != (2,):
        raise ValueError(f'u_t must have shape (..., 2) = (v, omega), got {u_t.shape}')
    v, omega = u_t[..., 0], u_t[..., 1]
    v_hat, omega_hat, gamma_hat = velocity_inverse(x_t, x_prev, dt)
    var_v, var_omega, var_gamma = velocity_variances(v, omega, alphas)
    total = joint_log_density((v - v_hat, omega - omega_hat, gamma_hat),
                              (var_v, var_omega, var_gamma), distribution)
    if jacobian:
        total = divide_by_jacobian(total, velocity_jacobian(v_hat, omega_hat, dt))
    return float(total) if np.ndim(total) == 0 else total


def log_motion_model_velocity(x_t: npt.ArrayLike, u_t: npt.ArrayLike, x_prev: npt.ArrayLike,
                              dt: npt.ArrayLike, alphas: AlphasLike,
                              distribution: str = 'normal', *,
                              jacobian: bool = False) -> Density:
    """Natural log of :func:`motion_model_velocity` (no underflow for unlikely poses)."""
    return _log_density(x_t, u_t, x_prev, dt, alphas, distribution, jacobian)


def motion_model_velocity(x_t: npt.ArrayLike, u_t: npt.ArrayLike, x_prev: npt.ArrayLike,
                          dt: npt.ArrayLike, alphas: AlphasLike,
                          distribution: str = 'normal', *, jacobian: bool = False) -> Density:
    """
    Density ``p(x_t | u_t, x_prev)`` of the velocity motion model (Table 5.1).

    ``prob(v - v_hat, alpha1 v^2 + alpha2 omega^2) prob(omega - omega_hat, alpha3 v^2 +
    alpha4 omega^2) prob(gamma_hat, alpha5 v^2 + alpha6 omega^2)`` with
    ``(v_hat, omega_hat, gamma_hat)`` from :func:`velocity_inverse`.

    :param x_t: hypothesised poses ``(..., 3)``; broadcasts against ``x_prev`` and ``u_t``.
    :param u_t: ``(v, omega)``, ``(..., 2)``, m/s and rad/s.
    :param x_prev: previous poses ``(..., 3)``.
    :param dt: seconds, ``> 0`` (``ValueError`` otherwise); a scalar or one per pose.
    :param distribution: ``'normal'`` (also for ``'normal_12'``) or ``'triangular'``.
    :param jacobian: divide by :func:`velocity_jacobian` so that the result is the density of
        Table 5.3's samples over poses (1/(m^2 rad)), which integrates to 1. The book's table
        (``jacobian=False``) is the density over the three noise variables.
    :return: one density per broadcast pose. NaN inputs give NaN.
    """
    log_density = _log_density(x_t, u_t, x_prev, dt, alphas, distribution, jacobian)
    return float(np.exp(log_density)) if np.ndim(log_density) == 0 else np.exp(log_density)
