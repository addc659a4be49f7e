"""
Omnidirectional (holonomic) odometry motion model: Nav2 AMCL's ``OmniMotionModel``, numpy only.

The control ``u_t = (odom_prev, odom_now)`` is two consecutive odometry poses, as for the
odometry model; only their relative motion counts. It is decomposed into the step's length
``t = hypot(dx, dy)`` (m), its bearing relative to the odometry heading
``beta = wrap(atan2(dy, dx) - theta_prev)`` (rad) and the rotation
``r = wrap(theta_now - theta_prev)`` (rad). A holonomic base can move in any direction, so
unlike the odometry model there is no rotate-translate-rotate: each particle moves by
``trans_hat`` along and ``strafe_hat`` across the bearing ``theta + beta`` of its own
heading ``theta``, and turns by ``rot_hat``::

    trans_hat  = t + sample(alpha3 t^2 + alpha4 r^2)
    rot_hat    = r + sample(alpha1 r^2 + alpha2 t^2)
    strafe_hat =     sample(alpha4 r^2 + alpha5 t^2)
    x' = x + trans_hat cos(theta + beta) - strafe_hat sin(theta + beta)
    y' = y + trans_hat sin(theta + beta) + strafe_hat cos(theta + beta)
    theta' = wrap(theta + rot_hat)

(Nav2 subtracts the strafe where this adds it; the noise is symmetric, the distribution the
same.) The map from ``(trans_hat, strafe_hat, rot_hat)`` to the pose is a rotation, Jacobian
1, so the density over those errors is the density over poses and integrates to 1.

Where Nav2's form departs from a principled one (there is no omnidirectional data in
``../shared/data`` to decide between them, so Nav2's form is the default):

* **alpha4 is used twice.** The same ``alpha4 r^2`` widens the cloud along and across the
  step, so the position noise that rotation causes is forced to be isotropic. Wheels that
  slip differently when a base turns (mecanum rollers) would need a separate strafe alpha:
  ``OmniAlphas(..., alpha6=...)`` gives ``strafe_hat`` the variance ``alpha6 r^2 + alpha5 t^2``.
  Nav2's reuse has one merit: the noise axes follow the bearing, which is noise itself when
  the robot barely moves (rotation in place); isotropic rotation noise makes that harmless.
  With a separate ``alpha6`` it is not, so ``min_translation`` (m, default 0.01) then takes
  the noise axes from each particle's heading at or below that step length (the mean step
  stays exact, unlike Beluga's 1 cm threshold, which moves a small sideways step forward).
* **The ROS 1 history.** ROS 1 amcl's ``omni`` passed the variance expressions to the
  Gaussian as standard deviations (ros-planning/navigation issue 20, 2013), so its noise
  grew with the square of the motion and had no consistent units; ``omni-corrected`` added
  the square roots but kept ROS 1's omni numbering, in which ``alpha1`` and ``alpha4`` swap
  roles relative to the differential model and the documentation (issue 499):
  ``trans sqrt(a3 t^2 + a1 r^2)``, ``rot sqrt(a4 r^2 + a2 t^2)``,
  ``strafe sqrt(a1 r^2 + a5 t^2)``. Nav2 kept only the corrected form (navigation2 PR 226)
  and numbers its alphas as above, as its differential model does, so ROS 1
  ``omni-corrected`` alphas map onto these with ``alpha1`` and ``alpha4`` exchanged
  (:meth:`OmniAlphas.from_ros1`); ROS 1 ``omni`` alphas do not carry over at all.
* **No reverse fold.** The rotation noise grows with ``|r|`` itself. Beluga's omni model
  folds it to ``min(|r|, pi - |r|)`` as for a differential base driving backwards, which
  would make a half turn nearly noise-free; for a holonomic base a turn is a turn.
"""

import math
from typing import Any, Callable, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

from ._kernels import (block_noise, block_of, blocks, check_variances, joint_log_density,
                       odometry_control, output_array, particle_array, scratch, unit_vectors,
                       wrap_into, xy_view)
from .alphas import OmniAlphas
from .angles import wrap_angle
from .noise import check_distribution


#: With a separate strafe alpha: steps at or below this (m) take their noise axes from the
#: particle's heading (as the odometry model's rotation-in-place threshold).
DEFAULT_MIN_TRANSLATION = 0.01
AlphasLike = Union[OmniAlphas, Sequence[float]]
FloatArray = npt.NDArray[np.float64]
Triple = Tuple[FloatArray, FloatArray, FloatArray]
#: A density: a Python float for one pose, else one value per broadcast pose.
Density = Union[float, FloatArray]


def omni_deltas(pose_prev: npt.ArrayLike, pose_now: npt.ArrayLike) -> Triple:
    """
    Decompose the motion ``pose_prev -> pose_now`` into ``(bearing, trans, rot)``.

    ``bearing = wrap(atan2(dy, dx) - theta_prev)`` (rad; 0 for a step of length 0),
    ``trans = hypot(dx, dy)`` (m), ``rot = wrap(theta_now - theta_prev)`` (rad). Poses are
    ``(..., 3)`` arrays; the result broadcasts over their leading axes.
    """
    before = np.asarray(pose_prev, dtype=np.float64)
    after = np.asarray(pose_now, dtype=np.float64)
    dx = after[..., 0] - before[..., 0]
    dy = after[..., 1] - before[..., 1]
    trans = np.hypot(dx, dy)
    bearing = np.where(trans == 0.0, 0.0, wrap_angle(np.arctan2(dy, dx) - before[..., 2]))
    rot = wrap_angle(after[..., 2] - before[..., 2])
    return np.asarray(bearing), np.asarray(trans), np.asarray(rot)


def omni_variances(trans: npt.ArrayLike, rot: npt.ArrayLike, alphas: AlphasLike) -> Triple:
    """
    Variances of the three errors for a step of length ``trans`` (m) turning ``rot`` (rad).

    :return: ``(var_trans, var_rot, var_strafe)`` = ``(alpha3 t^2 + alpha4 r^2,
        alpha1 r^2 + alpha2 t^2, alpha6 r^2 + alpha5 t^2)`` in m^2, rad^2, m^2
        (``alpha6 = alpha4`` in Nav2's form).
    """
    alphas = OmniAlphas.coerce(alphas)
    with np.errstate(over='ignore'):  # an overflow is rejected by check_variances
        trans2 = np.square(np.asarray(trans, dtype=np.float64))
        rot2 = np.square(np.asarray(rot, dtype=np.float64))
        return (alphas.alpha3 * trans2 + alphas.alpha4 * rot2,
                alphas.alpha1 * rot2 + alphas.alpha2 * trans2,
                alphas.strafe_from_rotation * rot2 + alphas.alpha5 * trans2)


def _noise_frame(pose_prev: npt.ArrayLike, pose_now: npt.ArrayLike, alphas: OmniAlphas,
                 min_translation: float) -> Tuple[FloatArray, FloatArray, FloatArray,
                                                  FloatArray, Triple]:
    """
    Return the step in its noise frame: ``(axes, along, across, rot, variances)``.

    ``axes`` is the angle of the noise axes relative to the odometry heading (the bearing,
    or 0 for steps at or below ``min_translation`` when ``alpha6`` is set), ``along`` and
    ``across`` the mean step on those axes (m): ``(trans, 0)`` when the axes are the bearing.
    """
    bearing, trans, rot = omni_deltas(pose_prev, pose_now)
    variances = omni_variances(trans, rot, alphas)
    if alphas.alpha6 is None or min_translation <= 0.0:
        return bearing, trans, np.zeros_like(trans), rot, variances
    short = trans <= min_translation
    axes = np.asarray(np.where(short, 0.0, bearing))
    along = np.asarray(np.where(short, trans * np.cos(bearing), trans))
    across = np.asarray(np.where(short, trans * np.sin(bearing), 0.0))
    return axes, along, across, rot, variances


def _check_min_translation(min_translation: float) -> float:
    value = float(min_translation)
    if not math.isfinite(value) or value < 0.0:
        raise ValueError(f'min_translation must be finite and >= 0, got {value}')
    return value


def _rotate_step(previous: FloatArray, target: FloatArray, heading: FloatArray,
                 along: FloatArray, across: FloatArray, fast_trig: bool) -> None:
    """
    Set ``target[:, :2] = previous[:, :2] + R(heading) (along, across)``.

    As complex numbers the step is ``exp(i h) (along + i across)``: :func:`~._kernels.unit_vectors`
    (accuracy and ``fast_trig`` there), then one complex product.
    """
    size = heading.shape[0]
    unit = unit_vectors(heading, fast_trig)
    offset = scratch('omni_offset', size, np.complex128)
    np.copyto(offset.real, along)
    np.copyto(offset.imag, across)
    step = np.multiply(unit, offset, out=unit)
    xy_previous, xy_target = xy_view(previous), xy_view(target)
    if xy_previous is not None and xy_target is not None:
        np.add(xy_previous, step, out=xy_target)
    else:
        np.add(previous[:, 0], step.real, out=target[:, 0])
        np.add(previous[:, 1], step.imag, out=target[:, 1])


def _constant(value: Any, block: slice) -> Any:
    """Return the one control of every particle as it is (a Python float: cheapest)."""
    return value


def sample_motion_model_omni(u_t: npt.ArrayLike, x_prev: npt.ArrayLike, alphas: AlphasLike,
                             rng: np.random.Generator, distribution: str = 'normal', *,
                             min_translation: float = DEFAULT_MIN_TRANSLATION,
                             out: Optional[FloatArray] = None,
                             check_finite: bool = True,
                             fast_trig: bool = False,
                             prepared_noise: Optional[FloatArray] = None) -> FloatArray:
    """
    Sample ``x_t ~ p(x_t | u_t, x_prev)`` of the omnidirectional model for every particle.

    ``trans_hat = t + sample(alpha3 t^2 + alpha4 r^2)``,
    ``rot_hat = r + sample(alpha1 r^2 + alpha2 t^2)``,
    ``strafe_hat = sample(alpha4 r^2 + alpha5 t^2)`` (``alpha6`` for ``alpha4`` where set),
    then the particle moves by ``(trans_hat, strafe_hat)`` along and across the bearing
    ``theta + beta`` and turns by ``rot_hat`` (see the module docstring).

    :param u_t: ``(odom_prev, odom_now)``, shape ``(2, 3)`` (or ``(N, 2, 3)``, one control per
        particle), metres and radians in the odometry frame. Must be finite.
    :param x_prev: particles, shape ``(N, 3)``, metres and radians.
    :param alphas: :class:`OmniAlphas` or 5 numbers (Nav2's ``alpha1``..``alpha5``), or 6.
    :param rng: the random generator (seed it for reproducible runs).
    :param distribution: ``'normal'``, ``'normal_12'`` or ``'triangular'``.
    :param min_translation: with a separate ``alpha6`` only: at or below this step length (m,
        default 0.01) the noise axes are each particle's heading instead of the
        (meaningless) bearing; Nav2's form has isotropic rotation noise and ignores it.
    :param out: ``(N, 3)`` float64 array for the result; may be ``x_prev`` itself (in place).
    :param check_finite: reject non-finite particles.
    :param fast_trig: evaluate the heading's cosine and sine in float32: step error below
        1e-6 of the step length (:func:`~._kernels.unit_vectors`).
    :param prepared_noise: the standardised noise for this call from
        :func:`motion_model_ros.draw_sampler_noise`; consumed, same result as drawing here.
    :return: the new particles, shape ``(N, 3)``, theta wrapped into ``[-pi, pi)``.
    """
    check_distribution(distribution)
    axes_from = _check_min_translation(min_translation)
    odom_prev, odom_now = odometry_control(u_t)
    poses = particle_array(x_prev, check_finite)
    result = output_array(poses, out)

    frame = _noise_frame(odom_prev, odom_now, OmniAlphas.coerce(alphas), axes_from)
    variances = frame[4]
    check_variances(*variances)
    values: Tuple[Any, ...] = (*frame[:4], *(np.sqrt(v) for v in variances))
    per_particle = any(np.ndim(value) for value in values)
    if not per_particle:  # one control for all: Python floats are the cheapest operands
        values = tuple(float(value) for value in values)
    axes, along, across, rot, scale_trans, scale_rot, scale_strafe = values
    sideways = per_particle or across != 0.0
    take: Callable[[Any, slice], Any] = block_of if per_particle else _constant
    for block in blocks(poses.shape[0]):
        noise = block_noise(rng, distribution, block, prepared_noise)
        trans_hat, rot_hat, strafe_hat = noise  # views, filled in place below
        trans_hat *= take(scale_trans, block)
        trans_hat += take(along, block)
        rot_hat *= take(scale_rot, block)
        rot_hat += take(rot, block)
        strafe_hat *= take(scale_strafe, block)
        if sideways:
            strafe_hat += take(across, block)
        previous = poses[block]
        target = result[block]
        heading = np.add(previous[:, 2], take(axes, block),
                         out=scratch('omni_heading', block.stop - block.start))
        rot_hat += previous[:, 2]  # final heading before wrapping; read before target is
        _rotate_step(previous, target, heading, trans_hat, strafe_hat, fast_trig)
        wrap_into(rot_hat, target[:, 2])
    return result


def omni_errors(x_t: npt.ArrayLike, u_t: npt.ArrayLike, x_prev: npt.ArrayLike,
                alphas: AlphasLike, min_translation: float = DEFAULT_MIN_TRANSLATION
                ) -> Tuple[Triple, Triple]:
    """
    Invert the motion ``x_prev -> x_t`` into the errors the sampler would have drawn.

    :return: ``((trans_error, rot_error, strafe_error), (var_trans, var_rot, var_strafe))``:
        the hypothesis' displacement along and across the noise axes minus the odometry's
        mean step (m), the wrapped rotation minus the odometry's (rad), and their variances.
    """
    control = np.asarray(u_t, dtype=np.float64)
    if control.shape[-2:] != (2, 3):
        raise ValueError(f'u_t must have shape (..., 2, 3), got {control.shape}')
    axes, along, across, rot, variances = _noise_frame(
        control[..., 0, :], control[..., 1, :], OmniAlphas.coerce(alphas),
        _check_min_translation(min_translation))
    after = np.asarray(x_t, dtype=np.float64)
    before = np.asarray(x_prev, dtype=np.float64)
    heading = before[..., 2] + axes
    cos_heading, sin_heading = np.cos(heading), np.sin(heading)
    dx = after[..., 0] - before[..., 0]
    dy = after[..., 1] - before[..., 1]
    errors = (np.asarray(dx * cos_heading + dy * sin_heading - along),
              np.asarray(wrap_angle(after[..., 2] - before[..., 2] - rot)),
              np.asarray(dy * cos_heading - dx * sin_heading - across))
    return errors, variances


def log_motion_model_omni(x_t: npt.ArrayLike, u_t: npt.ArrayLike, x_prev: npt.ArrayLike,
                          alphas: AlphasLike, distribution: str = 'normal', *,
                          min_translation: float = DEFAULT_MIN_TRANSLATION,
                          jacobian: bool = False) -> Density:
    """Natural log of :func:`motion_model_omni` (no underflow for unlikely poses)."""
    check_distribution(distribution)
    del jacobian  # 1: the same density either way (see motion_model_omni)
    errors, variances = omni_errors(x_t, u_t, x_prev, alphas, min_translation)
    total = joint_log_density(errors, variances, distribution)
    return float(total) if np.ndim(total) == 0 else total


def motion_model_omni(x_t: npt.ArrayLike, u_t: npt.ArrayLike, x_prev: npt.ArrayLike,
                      alphas: AlphasLike, distribution: str = 'normal', *,
                      min_translation: float = DEFAULT_MIN_TRANSLATION,
                      jacobian: bool = False) -> Density:
    """
    Density ``p(x_t | u_t, x_prev)`` of the omnidirectional model: the sampler's, exactly.

    ``prob(trans_error, alpha3 t^2 + alpha4 r^2) prob(rot_error, alpha1 r^2 + alpha2 t^2)
    prob(strafe_error, alpha4 r^2 + alpha5 t^2)`` with the errors of :func:`omni_errors`
    and the variances from the odometry's step (as the sampler draws them).

    :param x_t: hypothesised poses, ``(..., 3)``; broadcasts against ``x_prev``.
    :param u_t: ``(odom_prev, odom_now)``, ``(..., 2, 3)``.
    :param x_prev: previous poses, ``(..., 3)``.
    :param distribution: ``'normal'`` (also used for ``'normal_12'``) or ``'triangular'``.
    :param jacobian: accepted for symmetry with the other models: the map from the errors to
        the pose is a rotation (Jacobian 1), so the result is always the density over poses,
        1/(m^2 rad), which integrates to 1 (each heading counted once: the rotation error is
        wrapped, exact while its spread is well below pi).
    :return: one density per broadcast pose. NaN inputs give NaN.
    """
    log_density = log_motion_model_omni(x_t, u_t, x_prev, alphas, distribution,
                                        min_translation=min_translation, jacobian=jacobian)
    return float(np.exp(log_density)) if np.ndim(log_density) == 0 else np.exp(log_density)
