"""
Odometry motion model, Probabilistic Robotics section 5.4 (Tables 5.5 and 5.6), numpy only.

The control ``u_t = (odom_prev, odom_now)`` is two consecutive poses in the odometry frame; only
their relative motion is used, as rotate (``delta_rot1``), translate (``delta_trans``), rotate
(``delta_rot2``).

Two refinements from real stacks (Nav2 AMCL, ROS 1 amcl, Beluga) are keyword options of every
function here, on by default:

* ``min_translation`` (m, default 0.01): below this translation ``delta_rot1 = atan2(noise)`` is
  meaningless, so it is taken as 0 and the whole turn goes into ``delta_rot2`` (rotation in
  place).
* ``fold_reverse`` (default True): when driving backwards ``delta_rot1`` is near ``+-pi`` and
  ``alpha1 delta_rot1^2`` would explode; the rotation noise is taken from
  ``min(|delta_rot|, pi - |delta_rot|)`` instead (for ``delta_rot1`` and ``delta_rot2``).

With ``min_translation=0.0, fold_reverse=False`` the functions are exactly the book's tables.

A third option, off by default, is a refinement for turning in place (issue 16, item 5):

* ``rotation_center_offset`` ``c`` (m, along the robot's x axis, default 0): the heading error
  of a motion is a rotation about the point ``c`` ahead of the robot, not about the odometry
  frame's origin. With ``theta_bar = theta + rot1 + rot2`` the noise-free heading and
  ``theta'`` the sampled one, the book's sample moves by
  ``c (cos theta_bar - cos theta', sin theta_bar - sin theta')`` (about ``c e`` sideways for a
  heading error ``e``); the heading is the book's. The noise-free motion is the odometry's
  exactly, and a turn in place now spreads in 2-D. The map adds to the position a function of
  the heading only, so its Jacobian is triangular with determinant 1: the density is the book's
  at the pose moved back, ``x* = x_t - c (cos theta_bar - cos theta_t, sin theta_bar -
  sin theta_t, 0)``, and with ``jacobian=True`` still ``p(errors) / |trans_hat|``. ``c = 0``
  takes the book's code path unchanged.
"""

import math
from typing import Any, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

from ._kernels import (advance_positions, block_noise, block_of, BLOCK_SIZE, blocks,
                       check_variances, divide_by_jacobian, joint_log_density, odometry_control,
                       output_array, particle_array)
from .alphas import OdometryAlphas
from .angles import wrap_angle, wrap_turns
from .noise import check_distribution

DEFAULT_MIN_TRANSLATION = 0.01
AlphasLike = Union[OdometryAlphas, Sequence[float]]
FloatArray = npt.NDArray[np.float64]
Deltas = Tuple[FloatArray, FloatArray, FloatArray]
Number = Union[float, FloatArray]
#: A density: a Python float for one pose, else one value per broadcast pose.
Density = Union[float, FloatArray]


def odometry_deltas(pose_prev: npt.ArrayLike, pose_now: npt.ArrayLike,
                    min_translation: float = DEFAULT_MIN_TRANSLATION) -> Deltas:
    """
    Decompose the motion ``pose_prev -> pose_now`` into ``(rot1, trans, rot2)``.

    Lines 2 to 4 of Table 5.5 (and 2 to 4 of Table 5.6). Poses are ``(..., 3)`` arrays
    ``(x, y, theta)`` in metres and radians; the result broadcasts over their leading axes.
    Rotations are wrapped into ``[-pi, pi)``; a translation below ``min_translation`` metres
    counts as rotation in place (``rot1 = 0``).

    :return: ``(delta_rot1, delta_trans, delta_rot2)`` as float arrays (rad, m, rad); for two
        single poses as 0-d arrays.
    """
    before = np.asarray(pose_prev, dtype=np.float64)
    after = np.asarray(pose_now, dtype=np.float64)
    if before.shape == after.shape == (3,):
        return tuple(np.asarray(delta) for delta in _deltas_of_one(
            before.tolist(), after.tolist(), min_translation))  # type: ignore[return-value]
    dx = after[..., 0] - before[..., 0]
    dy = after[..., 1] - before[..., 1]
    delta_trans = np.hypot(dx, dy)
    delta_rot1 = np.where(delta_trans < min_translation, 0.0,
                          wrap_angle(np.arctan2(dy, dx) - before[..., 2]))
    delta_rot2 = wrap_angle(after[..., 2] - before[..., 2] - delta_rot1)
    return np.asarray(delta_rot1), np.asarray(delta_trans), np.asarray(delta_rot2)


def _deltas_of_one(before: Sequence[float], after: Sequence[float], min_translation: float
                   ) -> Tuple[float, float, float]:
    """:func:`odometry_deltas` of one pose pair as Python floats (the samplers' control)."""
    dx = after[0] - before[0]
    dy = after[1] - before[1]
    # numpy's hypot and arctan2 (not math's): the bits of the array path on every CPU
    delta_trans = float(np.hypot(dx, dy))
    delta_rot1 = (0.0 if delta_trans < min_translation
                  else wrap_angle(float(np.arctan2(dy, dx)) - before[2]))
    return delta_rot1, delta_trans, wrap_angle(after[2] - before[2] - delta_rot1)


def check_rotation_center_offset(offset: float) -> float:
    """Return ``offset`` (m) as a float if it is finite, else raise ``ValueError``."""
    value = float(offset)
    if not math.isfinite(value):
        raise ValueError(f'rotation_center_offset must be finite, got {offset}')
    return value


def rotation_noise_magnitude(delta_rot: npt.ArrayLike, fold_reverse: bool = True
                             ) -> FloatArray:
    """
    Return the rotation (rad) that scales the rotation noise.

    ``|delta_rot|`` as in the book, or with ``fold_reverse`` AMCL's
    ``min(|delta_rot|, pi - |delta_rot|)``, so that driving backwards is as noisy as forwards.
    """
    if isinstance(delta_rot, float):  # one control: Python floats are cheaper than numpy's
        scalar = abs(wrap_angle(delta_rot))
        return min(scalar, math.pi - scalar) if fold_reverse else scalar
    magnitude = np.abs(np.asarray(wrap_angle(delta_rot)))
    if fold_reverse:
        magnitude = np.minimum(magnitude, math.pi - magnitude)
    return np.asarray(magnitude)


def odometry_variances(delta_rot1: npt.ArrayLike, delta_trans: npt.ArrayLike,
                       delta_rot2: npt.ArrayLike, alphas: AlphasLike,
                       fold_reverse: bool = True) -> Deltas:
    """
    Variances of the three error variables of Tables 5.5/5.6 for the given deltas.

    :return: ``(var_rot1, var_trans, var_rot2)`` in rad^2, m^2, rad^2.
    """
    alphas = OdometryAlphas.coerce(alphas)  # fields directly: as_tuple() deep-copies
    a1, a2, a3, a4 = alphas.alpha1, alphas.alpha2, alphas.alpha3, alphas.alpha4
    rot1 = rotation_noise_magnitude(delta_rot1, fold_reverse)
    rot2 = rotation_noise_magnitude(delta_rot2, fold_reverse)
    # x * x is np.square's value; on floats it overflows to inf (checked by the caller)
    trans2 = delta_trans * delta_trans if isinstance(delta_trans, float) else np.square(
        delta_trans)
    rot1_2 = rot1 * rot1 if isinstance(rot1, float) else np.square(rot1)
    rot2_2 = rot2 * rot2 if isinstance(rot2, float) else np.square(rot2)
    return (a1 * rot1_2 + a2 * trans2,
            a3 * trans2 + a4 * rot1_2 + a4 * rot2_2,
            a1 * rot2_2 + a2 * trans2)


def sample_motion_model_odometry(u_t: npt.ArrayLike, x_prev: npt.ArrayLike, alphas: AlphasLike,
                                 rng: np.random.Generator, distribution: str = 'normal', *,
                                 min_translation: float = DEFAULT_MIN_TRANSLATION,
                                 fold_reverse: bool = True,
                                 out: Optional[FloatArray] = None,
                                 check_finite: bool = True,
                                 fast_trig: bool = False,
                                 prepared_noise: Optional[FloatArray] = None,
                                 rotation_center_offset: float = 0.0) -> FloatArray:
    """
    Sample ``x_t ~ p(x_t | u_t, x_prev)`` for every particle (Table 5.6), whole-array.

    ``rot1_hat = delta_rot1 - sample(alpha1 rot1^2 + alpha2 trans^2)``,
    ``trans_hat = delta_trans - sample(alpha3 trans^2 + alpha4 rot1^2 + alpha4 rot2^2)``,
    ``rot2_hat = delta_rot2 - sample(alpha1 rot2^2 + alpha2 trans^2)``, then
    ``x' = x + trans_hat cos(theta + rot1_hat)``, ``y' = y + trans_hat sin(theta + rot1_hat)``,
    ``theta' = wrap(theta + rot1_hat + rot2_hat)``.

    :param u_t: ``(odom_prev, odom_now)``, shape ``(2, 3)`` (or ``(N, 2, 3)``, one control per
        particle), metres and radians in the odometry frame. Must be finite.
    :param x_prev: particles, shape ``(N, 3)``, metres and radians.
    :param alphas: :class:`OdometryAlphas` or 4 numbers.
    :param rng: the random generator (seed it for reproducible runs).
    :param distribution: ``'normal'``, ``'normal_12'`` or ``'triangular'``.
    :param out: ``(N, 3)`` float64 array for the result; may be ``x_prev`` itself (in place).
    :param fast_trig: the heading's trigonometry in float32 (:func:`~._kernels.unit_vectors`).
    :param prepared_noise: this call's standardised noise, drawn ahead by
        :func:`~._kernels.draw_sampler_noise` (see :mod:`~.prefetch`); consumed.
    :param check_finite: reject non-finite particles (the node's particles are always finite).
    :param rotation_center_offset: ``c`` (m): the heading error turns about ``c`` ahead of the
        odometry origin (module docstring); 0 is the book's form.
    :return: the new particles, shape ``(N, 3)``, theta wrapped into ``[-pi, pi)``.
    """
    if rotation_center_offset != 0.0:
        return _sample_about_center(u_t, x_prev, alphas, rng, distribution, min_translation,
                                    fold_reverse, out, check_finite, fast_trig, prepared_noise,
                                    check_rotation_center_offset(rotation_center_offset))
    check_distribution(distribution)
    odom_prev, odom_now = odometry_control(u_t)
    x_prev = particle_array(x_prev, check_finite)
    n = x_prev.shape[0]
    out = output_array(x_prev, out)

    rot1: Any
    trans: Any
    rot2: Any
    scale_rot1: Any
    scale_trans: Any
    scale_rot2: Any
    per_particle = odom_prev.ndim > 1
    if per_particle:
        rot1, trans, rot2 = odometry_deltas(odom_prev, odom_now, min_translation)
    else:  # one control for all: Python floats are the cheapest operands
        rot1, trans, rot2 = _deltas_of_one(odom_prev.tolist(), odom_now.tolist(),
                                           min_translation)
    var_rot1, var_trans, var_rot2 = odometry_variances(rot1, trans, rot2, alphas, fold_reverse)
    check_variances(var_rot1, var_trans, var_rot2)
    if per_particle:
        scale_rot1, scale_trans, scale_rot2 = (-np.sqrt(var_rot1), -np.sqrt(var_trans),
                                               -np.sqrt(var_rot2))
    else:
        scale_rot1, scale_trans, scale_rot2 = (-math.sqrt(var_rot1), -math.sqrt(var_trans),
                                               -math.sqrt(var_rot2))
    if not per_particle:
        # one control: the three rows scaled, then shifted, in one call each (the same bits
        # as row by row)
        scales = np.array(((scale_rot1,), (scale_trans,), (scale_rot2,)))
        deltas = np.array(((rot1,), (trans,), (rot2,)))
        if 0 < n <= BLOCK_SIZE:  # one block: no slices
            noise = block_noise(rng, distribution, slice(0, n), prepared_noise)
            noise *= scales
            noise += deltas
            _move_block(x_prev, out, noise, fast_trig)
            return out
    for block in blocks(n):
        noise = block_noise(rng, distribution, block, prepared_noise)
        if per_particle:
            rot1_hat, trans_hat, rot2_hat = noise  # views, filled in place below
            rot1_hat *= block_of(scale_rot1, block)
            rot1_hat += block_of(rot1, block)
            trans_hat *= block_of(scale_trans, block)
            trans_hat += block_of(trans, block)
            rot2_hat *= block_of(scale_rot2, block)
            rot2_hat += block_of(rot2, block)
        else:
            noise *= scales
            noise += deltas
        _move_block(x_prev[block], out[block], noise, fast_trig)
    return out


def _move_block(previous: FloatArray, target: FloatArray, noise: FloatArray,
                fast_trig: bool) -> None:
    """
    Move one block: ``noise`` holds ``(rot1_hat, trans_hat, rot2_hat)`` (consumed).

    ``target`` may be ``previous`` (in place).
    """
    heading, trans_hat, rot2_hat = noise  # views
    heading += previous[:, 2]  # theta + rot1_hat
    rot2_hat += heading  # final heading before wrapping
    advance_positions(previous, target, heading, trans_hat, fast_trig)
    # wrap_into's bits, with the heading row (done with) as its scratch
    wrap_turns(rot2_hat, heading, rot2_hat, target[:, 2])


def _sample_about_center(u_t: npt.ArrayLike, x_prev: npt.ArrayLike, alphas: AlphasLike,
                         rng: np.random.Generator, distribution: str, min_translation: float,
                         fold_reverse: bool, out: Optional[FloatArray], check_finite: bool,
                         fast_trig: bool, prepared_noise: Optional[FloatArray],
                         offset: float) -> FloatArray:
    """Table 5.6, then the heading error turned about the rotation centre (module docstring)."""
    odom_prev, odom_now = odometry_control(u_t)
    particles = particle_array(x_prev, check_finite)
    rot1, _, rot2 = odometry_deltas(odom_prev, odom_now, min_translation)
    nominal = particles[:, 2] + rot1 + rot2  # before an in-place sampler overwrites it
    out = sample_motion_model_odometry(u_t, particles, alphas, rng, distribution,
                                       min_translation=min_translation,
                                       fold_reverse=fold_reverse, out=out,
                                       check_finite=check_finite, fast_trig=fast_trig,
                                       prepared_noise=prepared_noise)
    out[:, :2] += lever_shift(nominal, out[:, 2], offset)
    return out


def lever_shift(nominal_heading: npt.ArrayLike, heading: npt.ArrayLike,
                offset: float) -> FloatArray:
    """
    Return the position shift ``c (cos theta_bar - cos theta, sin theta_bar - sin theta)``, m.

    A heading error ``theta - theta_bar`` turned about the point ``c`` ahead of the robot moves
    the robot by this (``(..., 2)``).
    """
    nominal = np.asarray(nominal_heading, dtype=np.float64)
    actual = np.asarray(heading, dtype=np.float64)
    return np.stack([offset * (np.cos(nominal) - np.cos(actual)),
                     offset * (np.sin(nominal) - np.sin(actual))], axis=-1)


def _preimage_log_density(control: Sequence[Number], hypothesis: Sequence[Number],
                          variances: Sequence[Number], distribution: str) -> FloatArray:
    """Log-density of the three errors ``control - hypothesis`` (Table 5.5, lines 8 to 11)."""
    rot1, trans, rot2 = control
    rot1_hat, trans_hat, rot2_hat = hypothesis
    return joint_log_density((wrap_angle(rot1 - rot1_hat), trans - trans_hat,
                              wrap_angle(rot2 - rot2_hat)), variances, distribution)


def _log_density(x_t: npt.ArrayLike, u_t: npt.ArrayLike, x_prev: npt.ArrayLike,
                 alphas: AlphasLike, distribution: str, min_translation: float,
                 fold_reverse: bool, variance_from: str, jacobian: bool,
                 rotation_center_offset: float = 0.0) -> Density:
    check_distribution(distribution)
    if variance_from not in ('hypothesis', 'control'):
        raise ValueError("variance_from must be 'hypothesis' or 'control'")
    control = np.asarray(u_t, dtype=np.float64)
    if control.shape[-2:] != (2, 3):
        raise ValueError(f'u_t must have shape (..., 2, 3), got {control.shape}')
    offset = check_rotation_center_offset(rotation_center_offset)
    if offset != 0.0:  # the book's density at the pose moved back (the map's Jacobian is 1)
        nominal_rot1, _, nominal_rot2 = odometry_deltas(control[..., 0, :], control[..., 1, :],
                                                        min_translation)
        before = np.asarray(x_prev, dtype=np.float64)
        moved = np.array(x_t, dtype=np.float64)
        moved[..., :2] -= lever_shift(before[..., 2] + nominal_rot1 + nominal_rot2,
                                      moved[..., 2], offset)
        x_t = moved
    rot1, trans, rot2 = odometry_deltas(control[..., 0, :], control[..., 1, :],
                                        min_translation)
    if variance_from == 'hypothesis':  # the book's Table 5.5, refinements on both sides
        rot1_hat, trans_hat, rot2_hat = odometry_deltas(x_prev, x_t, min_translation)
        variances = odometry_variances(rot1_hat, trans_hat, rot2_hat, alphas, fold_reverse)
        total = _preimage_log_density((rot1, trans, rot2), (rot1_hat, trans_hat, rot2_hat),
                                      variances, distribution)
    else:
        # The exact density of Table 5.6's samples: its variances, the exact geometry of the
        # hypothesis (the sampler never zeroes rot1_hat), and both preimages of a pose, since
        # a draw with trans_hat < 0 lands where (rot1_hat + pi, -trans_hat, rot2_hat - pi)
        # does (half the draws of a rotation in place).
        rot1_hat, trans_hat, rot2_hat = odometry_deltas(x_prev, x_t, 0.0)
        variances = odometry_variances(rot1, trans, rot2, alphas, fold_reverse)
        forward = _preimage_log_density((rot1, trans, rot2), (rot1_hat, trans_hat, rot2_hat),
                                        variances, distribution)
        reversed_ = _preimage_log_density(
            (rot1, trans, rot2),
            (wrap_angle(rot1_hat + math.pi), -trans_hat, wrap_angle(rot2_hat - math.pi)),
            variances, distribution)
        with np.errstate(invalid='ignore'):
            total = np.logaddexp(forward, reversed_)
    if jacobian:
        total = divide_by_jacobian(total, trans_hat)
    return float(total) if np.ndim(total) == 0 else total


def log_motion_model_odometry(x_t: npt.ArrayLike, u_t: npt.ArrayLike, x_prev: npt.ArrayLike,
                              alphas: AlphasLike, distribution: str = 'normal', *,
                              min_translation: float = DEFAULT_MIN_TRANSLATION,
                              fold_reverse: bool = True,
                              variance_from: str = 'hypothesis',
                              jacobian: bool = False,
                              rotation_center_offset: float = 0.0) -> Density:
    """Natural log of :func:`motion_model_odometry` (no underflow for unlikely poses)."""
    return _log_density(x_t, u_t, x_prev, alphas, distribution, min_translation, fold_reverse,
                        variance_from, jacobian, rotation_center_offset)


def motion_model_odometry(x_t: npt.ArrayLike, u_t: npt.ArrayLike, x_prev: npt.ArrayLike,
                          alphas: AlphasLike, distribution: str = 'normal', *,
                          min_translation: float = DEFAULT_MIN_TRANSLATION,
                          fold_reverse: bool = True, variance_from: str = 'hypothesis',
                          jacobian: bool = False,
                          rotation_center_offset: float = 0.0) -> Density:
    """
    Density ``p(x_t | u_t, x_prev)`` of the odometry motion model (Table 5.5).

    The deltas of the odometry ``u_t`` are compared with those of the hypothesised motion
    ``x_prev -> x_t``: ``p1 p2 p3`` with
    ``p1 = prob(wrap(delta_rot1 - rot1_hat), alpha1 rot1_hat^2 + alpha2 trans_hat^2)`` etc.

    :param x_t: hypothesised poses, ``(..., 3)``; broadcasts against ``x_prev``.
    :param u_t: ``(odom_prev, odom_now)``, ``(..., 2, 3)``.
    :param x_prev: previous poses, ``(..., 3)``.
    :param distribution: ``'normal'`` (also used for ``'normal_12'``) or ``'triangular'``.
    :param variance_from: ``'hypothesis'`` (the book: variances from the hypothesised deltas,
        the refinements applied to both motions) or ``'control'``: the exact density of
        Table 5.6's sampler, with the variances from the odometry deltas, the hypothesis
        decomposed exactly, and both of its preimages (a sampled ``trans_hat < 0`` reaches a
        pose also reached by ``(rot1_hat + pi, -trans_hat, rot2_hat - pi)``).
    :param jacobian: divide by ``|trans_hat|``, the Jacobian of ``(rot1, trans, rot2) ->
        (x, y, theta)``, so the result is a density over poses (units 1/(m^2 rad)); with
        ``variance_from='control'`` it is the sampler's and integrates to 1. With the book's
        ``'hypothesis'`` variances it does not quite (1.06 to 1.3 for the figures' settings):
        the variances then change with the hypothesis. The book's table returns the density
        over the three error variables (``jacobian=False``, units 1/(rad^2 m)).
    :param rotation_center_offset: ``c`` (m): the heading error turns about ``c`` ahead
        (module docstring; the same value in both units, the map's Jacobian is 1).
    :return: one density per broadcast pose. NaN inputs give NaN.
    """
    log_density = _log_density(x_t, u_t, x_prev, alphas, distribution, min_translation,
                               fold_reverse, variance_from, jacobian, rotation_center_offset)
    return float(np.exp(log_density)) if np.ndim(log_density) == 0 else np.exp(log_density)
