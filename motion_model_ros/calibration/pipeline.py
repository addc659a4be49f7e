"""
The calibration from streams to alphas: :func:`calibrate_odometry`, :func:`calibrate_velocity`.

Align the streams, cut intervals like the node, drop and count what cannot be used, estimate
(and optionally correct) the systematic errors, fit, and evaluate on held-out blocks.
"""

from collections import Counter
from dataclasses import dataclass, field, replace
import math
import time
from typing import Any, Dict, List, Optional, Tuple

import numpy as np

from .errors import CalibrationError
from .fit import AlphaFit, fit_alphas, NAV2_DEFAULT_ALPHA
from .heldout import cross_validate, HeldOut
from .intervals import (classify_motion, KINDS, odometry_gate_intervals,
                        velocity_grid_intervals)
from .problem import (interval_log_likelihood, NoiseProblem, odometry_problem, omni_problem,
                      velocity_problem)
from .report import format_report
from .se2 import se2_compose, se2_relative, sin_over
from .settings import CalibrationSettings, NODE_CMD_VEL_TIMEOUT
from .streams import (estimate_reference_jitter, interpolate_poses, INTERPOLATION_REASONS,
                      PoseStream, VelocityStream)
from .systematic import (correct_reference, Estimate, estimate_systematic_errors,
                         estimate_time_offset, rest_offsets, RestOffsets, SystematicErrors)


@dataclass
class CalibrationResult:
    """Everything :func:`calibrate_odometry` / :func:`calibrate_velocity` found."""

    model: str
    settings: CalibrationSettings
    fit: AlphaFit
    nav2_log_likelihood: float
    intervals_cut: int
    intervals_used: int
    dropped: Dict[str, int]
    notes: Dict[str, int]
    systematic: SystematicErrors
    systematic_after: Optional[SystematicErrors]
    corrections: Dict[str, float]
    time_offset_estimate: Tuple[float, float]
    reference_jitter: float
    rest: RestOffsets
    heldout: HeldOut
    kind_counts: Dict[str, int]
    timing: Dict[str, float]
    dt: Optional[float] = None
    warnings: List[str] = field(default_factory=list)
    #: the pose-space fit on every interval (:class:`~.pose.PoseStage`), if run
    pose: Optional[object] = None
    #: robot-side corrections applied to the control and written for the node (factors for
    #: scales), and their estimates (scales as deviations from 1)
    robot_corrections: Dict[str, float] = field(default_factory=dict)
    robot_estimates: Dict[str, Estimate] = field(default_factory=dict)
    #: settings derived from the data, and how (printed in the report)
    derived: Dict[str, str] = field(default_factory=dict)
    #: the intervals were a keyframe log's (:func:`.keyframes.calibrate_keyframes`)
    keyframes: bool = False
    #: the odometry model's rotation centre fit (:mod:`.rotation_center`), if it ran
    rotation_center: Optional[object] = None
    #: the velocity model's noise after a stop (:class:`.stop_noise.StopNoise`), if fitted
    stop_noise: Optional[object] = None

    @property
    def alphas(self) -> np.ndarray:
        """
        Return the alphas to use.

        The pose-space fit's if run (for its chosen distribution, :attr:`distribution`), else
        the noise-space fit's.
        """
        if self.pose is not None:
            return np.asarray(self.pose.alphas)
        return np.asarray(self.fit.alphas_object().as_tuple())

    @property
    def distribution(self) -> str:
        """Return the node's distribution for :attr:`alphas` (``'student_t:<nu>'`` or a name)."""
        if self.pose is not None:
            return str(self.pose.distribution)
        return self.fit.distribution

    def summary(self) -> str:
        """Return a human-readable report (see :func:`format_report`)."""
        return format_report(self)


def _still(delta: np.ndarray, duration: np.ndarray, settings: CalibrationSettings,
           jitter: float) -> np.ndarray:
    distance = np.hypot(delta[:, 0], delta[:, 1])
    return (distance < settings.still_speed * duration + 3.0 * jitter) & \
        (np.abs(delta[:, 2]) < settings.still_turn_rate * duration)


def _kind_counts(kinds: np.ndarray) -> Dict[str, int]:
    return {kind: int(np.count_nonzero(kinds == index)) for index, kind in enumerate(KINDS)}


def _decide_corrections(systematic: SystematicErrors, settings: CalibrationSettings,
                        measured_control: bool = True) -> Dict[str, float]:
    corrections: Dict[str, float] = {}
    if settings.reference_correction == 'off' or \
            (settings.reference_correction == 'auto' and not measured_control):
        return corrections
    force = settings.reference_correction == 'on'
    if np.isfinite(systematic.heading_offset.value) and \
            (force or systematic.heading_offset.significant):
        corrections['heading_offset'] = systematic.heading_offset.value
    if np.isfinite(systematic.lever_arm_x.value) and \
            (force or systematic.lever_arm_significant):
        corrections['lever_arm_x'] = systematic.lever_arm_x.value
        corrections['lever_arm_y'] = systematic.lever_arm_y.value
    return corrections


def _apply_corrections(reference: PoseStream, corrections: Dict[str, float]) -> PoseStream:
    if not corrections:
        return reference
    return correct_reference(reference, corrections.get('heading_offset', 0.0),
                             (corrections.get('lever_arm_x', 0.0),
                              corrections.get('lever_arm_y', 0.0)))


def _finish(model: str, problem: NoiseProblem, kinds: np.ndarray, settings: CalibrationSettings,
            drops: 'Counter[str]', **fields_: Any) -> CalibrationResult:
    timing = fields_.pop('timing')
    hints: Dict[str, str] = fields_.pop('hints', {})
    began = time.perf_counter()
    impossible = problem.impossible()
    if np.any(impossible):
        drops['impossible_under_model'] += int(np.count_nonzero(impossible))
        problem = problem.subset(~impossible)
        kinds = kinds[~impossible]
    if len(problem) < 3 * problem.n_alphas:
        causes = [f'{reason} ({count}): {hints[reason]}'
                  for reason, count in drops.most_common() if reason in hints]
        raise CalibrationError(f'only {len(problem)} usable intervals for the {model} model '
                               f'(dropped: {dict(drops)}); need at least '
                               f'{3 * problem.n_alphas}'
                               + ('. ' + '; '.join(causes) if causes else ''))
    fit = fit_alphas(problem, settings.distribution, robust=settings.robust,
                     max_outlier_fraction=settings.max_outlier_fraction)
    timing['fit'] = time.perf_counter() - began
    began = time.perf_counter()
    heldout = cross_validate(problem, fit, kinds, settings)
    timing['cross_validation'] = time.perf_counter() - began
    nav2 = np.full(problem.n_alphas, NAV2_DEFAULT_ALPHA)
    nav2_ll = float(np.sum(interval_log_likelihood(problem, nav2, fit.distribution)))
    warnings = []
    se_h, se_s = fit.standard_errors('hessian'), fit.standard_errors('sandwich')
    ratio = se_s / se_h
    if np.any(ratio[np.isfinite(ratio)] > 1.5):
        warnings.append('sandwich standard errors exceed the Hessian ones by up to '
                        f'{np.nanmax(ratio):.1f}x: the model does not describe these data '
                        'exactly (quote the sandwich errors)')
    if fit.robust and fit.outlier_fraction > 0.99 * settings.max_outlier_fraction:
        warnings.append(f'the outlier component is at its limit ({fit.outlier_fraction:.1%}): '
                        'more intervals than rare slips disagree with the model, a systematic '
                        'error (see below); the alphas are inflated to cover the rest')
    if fit.agreeing_starts < 2:
        warnings.append('only one start reached the best optimum: the likelihood may have '
                        'several local maxima')
    unidentified = np.isfinite(se_h) & (se_h > 3.0)
    for j in np.flatnonzero(unidentified):
        warnings.append(f'alpha{j + 1} is barely determined by these data (log-scale error '
                        f'{se_h[j]:.1f}): the motions that would excite it are missing')
    return CalibrationResult(
        model=model, settings=settings, fit=fit, nav2_log_likelihood=nav2_ll,
        intervals_used=len(problem), dropped=dict(drops), heldout=heldout,
        kind_counts=_kind_counts(kinds), timing=timing, warnings=warnings,
        dt=problem.dt, **fields_)


def _drop_hints(settings: CalibrationSettings, reference: PoseStream, control_stamps: np.ndarray,
                jitter: float, odom: Optional[PoseStream] = None) -> Dict[str, str]:
    """Say, for each reason an interval can be dropped, which flag or data property caused it."""
    steps = np.diff(reference.stamps)
    period = float(np.median(steps)) if steps.size else math.nan
    longest = float(np.max(steps)) if steps.size else math.nan
    hints = {
        'reference_gap': f'raise --max-reference-gap (now {settings.max_reference_gap:g} s; the '
                         f"reference's median sample period is {period:.3g} s, its longest gap "
                         f'{longest:.3g} s)',
        'outside_reference': f'the reference covers {reference.stamps[0]:.3f} to '
                             f'{reference.stamps[-1]:.3f} s, the control {control_stamps[0]:.3f} '
                             f'to {control_stamps[-1]:.3f} s: another clock? (--time-offset)',
        'ill_conditioned': f'the reference moved less than 10 sqrt(2) times its jitter '
                           f'({jitter * 1000:.3g} mm, estimated): --ill-conditioned floor or '
                           '--reference-jitter',
        'standing_still': 'no command in force over the interval (the node does not update)',
        'impossible_under_model': 'an error whose variance is 0 for every alpha',
    }
    if odom is not None and len(odom) > 1:
        step = se2_relative(odom.poses[:-1], odom.poses[1:])
        hints['odometry_jump'] = (
            f'raise --max-odom-jump-distance / --max-odom-jump-angle (now '
            f'{settings.max_odom_jump_distance:g} m / {settings.max_odom_jump_angle:.3g} rad; the '
            f'largest step is {float(np.max(np.hypot(step[:, 0], step[:, 1]))):.3g} m, '
            f'{float(np.max(np.abs(step[:, 2]))):.3g} rad); an odometry that restarts at '
            'every keyframe (a corrected CARMEN log) is read with --log')
    return hints


def _robot_mode(settings: CalibrationSettings) -> str:
    return 'on' if settings.correct_scale else settings.robot_correction


def _odometry_robot_corrections(systematic: SystematicErrors, settings: CalibrationSettings
                                ) -> Tuple[Dict[str, Estimate], Dict[str, float]]:
    """Return the odometry's scale estimates and the factors to apply (``robot_correction``)."""
    from .robot import decide
    estimates = {'translation_scale': systematic.translation_scale,
                 'rotation_scale': systematic.rotation_scale}
    return estimates, decide(estimates, _robot_mode(settings))


#: An estimated time offset is applied (``time_offset=None``) when the correlation peak is at
#: least this high and the offset exceeds two control periods and 20 ms.
TIME_OFFSET_MIN_CORRELATION = 0.3


def _auto_time_offset(estimate: Tuple[float, float], period: float,
                      settings: CalibrationSettings) -> float:
    """Return the estimated time offset if significant and corrections are allowed, else 0."""
    tau, correlation = estimate
    if settings.reference_correction == 'off' or not np.isfinite(tau):
        return 0.0
    if settings.reference_correction == 'on':
        return float(tau)
    significant = correlation >= TIME_OFFSET_MIN_CORRELATION and \
        abs(tau) > max(2.0 * period, 0.02)
    return float(tau) if significant else 0.0


def _pose_stage(result: CalibrationResult, problem, kinds: np.ndarray, subset: np.ndarray,
                drops: Dict[str, int], settings: CalibrationSettings) -> None:
    """Run the pose-space fit on every interval with a reference (see ``fit_space``)."""
    from .pose import pose_stage
    began = time.perf_counter()
    excluded = {k: v for k, v in drops.items() if k in INTERPOLATION_REASONS.values()}
    result.pose = pose_stage(problem, kinds, subset, excluded, starts=[result.fit.alphas],
                             robust=settings.robust,
                             max_outlier_fraction=settings.max_outlier_fraction,
                             folds=settings.folds, block_length=settings.block_length,
                             seed=settings.seed, levels=settings.levels)
    result.timing['pose_space'] = time.perf_counter() - began


def _time_offset_warning(result: CalibrationResult, period: float) -> None:
    tau, correlation = result.time_offset_estimate
    applied = result.corrections.get('time_offset', 0.0)
    if np.isfinite(tau) and abs(tau - applied) > max(2.0 * period, 0.02) and correlation > 0.5:
        what = 'latency from command to motion' if result.model == 'velocity' else \
            'misaligned stamps'
        result.warnings.append(f'the reference lags the control by {tau:.3f} s ({what}); the '
                               'model has no delay, so this inflates the alphas; rerun with '
                               'time_offset=auto (--time-offset auto) if the node will see '
                               'aligned data')


def calibrate_odometry(odom: PoseStream, reference: PoseStream,
                       settings: Optional[CalibrationSettings] = None,
                       model: str = 'odometry') -> CalibrationResult:
    """
    Calibrate the odometry model's alpha1..alpha4 from an odometry and a reference stream.

    Intervals are cut with the node's update gates (``update_min_d`` / ``update_min_a``) on the
    odometry stream; the reference is interpolated (SE(2)) at the intervals' end stamps plus the
    time offset. The alphas thus describe the node's updates as configured; other gates need
    another calibration (the noise is not rate-invariant).

    :param model: ``'odometry'``, or ``'omni'`` for Nav2's omni model's alpha1..alpha5 on the
        same intervals (:func:`calibrate_omni`).
    """
    if model not in ('odometry', 'omni'):
        raise CalibrationError(f"model must be 'odometry' or 'omni', got {model!r}")
    settings = (settings or CalibrationSettings()).validate()
    settings, gap_text = settings.with_reference_gap(reference.stamps)
    timing: Dict[str, float] = {}
    began = time.perf_counter()
    notes = {f'odometry_{k}': v for k, v in odom.notes.items()}
    notes.update({f'reference_{k}': v for k, v in reference.notes.items()})
    if len(odom) < 2 or len(reference) < 2:
        raise CalibrationError('need at least 2 odometry and 2 reference poses')
    odom_delta = se2_relative(odom.poses[:-1], odom.poses[1:])
    odom_dt = np.diff(odom.stamps)
    odom_velocity = np.stack([odom_delta[:, 0] / odom_dt, odom_delta[:, 2] / odom_dt], axis=1)
    tau_estimate = estimate_time_offset(0.5 * (odom.stamps[:-1] + odom.stamps[1:]),
                                        odom_velocity, reference)
    tau = settings.time_offset
    if tau is None:
        tau = _auto_time_offset(tau_estimate, float(np.median(np.diff(odom.stamps))), settings)
    jitter = settings.reference_jitter
    if jitter is None:
        still = np.flatnonzero(np.all(odom_delta == 0.0, axis=1))
        rest_start, _ = interpolate_poses(reference, odom.stamps[still] + (tau or 0.0),
                                          settings.max_reference_gap)
        rest_end, _ = interpolate_poses(reference, odom.stamps[still + 1] + (tau or 0.0),
                                        settings.max_reference_gap)
        valid = np.all(np.isfinite(rest_start), axis=1) & np.all(np.isfinite(rest_end), axis=1)
        jitter = min(estimate_reference_jitter(reference, rest_start[valid], rest_end[valid]),
                     estimate_reference_jitter(reference))
    first, last, jumps = odometry_gate_intervals(
        odom, settings.update_min_d, settings.update_min_a, settings.max_odom_jump_distance,
        settings.max_odom_jump_angle)
    drops: 'Counter[str]' = Counter()
    if jumps:
        drops['odometry_jump'] = jumps
    if first.size == 0:
        jumped = '' if not jumps else (
            f'; {jumps} steps were odometry jumps, each a restart of the gates: '
            + _drop_hints(settings, reference, odom.stamps, 0.0, odom)['odometry_jump'])
        raise CalibrationError('the odometry never passed the update gates '
                               f'(--update-min-d {settings.update_min_d} m, '
                               f'--update-min-a {settings.update_min_a} rad): no intervals'
                               + jumped)
    t0, t1 = odom.stamps[first], odom.stamps[last]

    def intervals(ref: PoseStream) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        x_prev, code0 = interpolate_poses(ref, t0 + tau, settings.max_reference_gap)
        x_t, code1 = interpolate_poses(ref, t1 + tau, settings.max_reference_gap)
        return x_prev, x_t, np.maximum(code0, code1)

    x_prev, x_t, code = intervals(reference)
    for value, reason in INTERPOLATION_REASONS.items():
        if np.any(code == value):
            drops[reason] = int(np.count_nonzero(code == value))
    ok = code == 0
    u = np.stack([odom.poses[first], odom.poses[last]], axis=1)[ok]
    duration = (t1 - t0)[ok]
    control_delta = se2_relative(u[:, 0], u[:, 1])
    systematic = estimate_systematic_errors(control_delta, se2_relative(x_prev[ok], x_t[ok]))
    corrections = _decide_corrections(systematic, settings)
    systematic_after = None
    if corrections:
        reference = _apply_corrections(reference, corrections)
        x_prev, x_t, code = intervals(reference)
        x_prev, x_t = x_prev[ok], x_t[ok]
        systematic_after = estimate_systematic_errors(control_delta,
                                                      se2_relative(x_prev, x_t))
    else:
        x_prev, x_t = x_prev[ok], x_t[ok]
    corrections['time_offset'] = float(tau)
    robot_estimates, robot = _odometry_robot_corrections(systematic, settings)
    if robot:
        from .robot import apply_odometry_corrections
        control_delta = apply_odometry_corrections(control_delta, robot)
        u = np.stack([u[:, 0], se2_compose(u[:, 0], control_delta)], axis=1)
    reference_delta = se2_relative(x_prev, x_t)
    rest = rest_offsets(control_delta, reference_delta, duration,
                        _still(control_delta, duration, settings, 0.0),
                        _still(reference_delta, duration, settings, jitter))
    if model == 'omni':  # the step's bearing is the odometry's: no ill-conditioned reference
        problem = omni_problem(u, x_prev, x_t)
    else:
        problem = odometry_problem(u, x_prev, x_t, min_translation=settings.min_translation,
                                   fold_reverse=settings.fold_reverse,
                                   reference_min_translation=settings.reference_min_translation)
    reference_trans = np.hypot(reference_delta[:, 0], reference_delta[:, 1])
    control_trans = np.hypot(control_delta[:, 0], control_delta[:, 1])
    # the reference's direction of motion (rot1_hat) is noise when it moved little more than
    # its jitter: sqrt(2) jitter / trans > 0.1 rad
    ill = (reference_trans >= settings.reference_min_translation) & (reference_trans > 0.0) & \
        (reference_trans < 10.0 * math.sqrt(2.0) * jitter) & (model == 'odometry')
    straddle = (control_trans < settings.min_translation) & \
        (reference_trans >= settings.min_translation)
    if np.any(straddle):
        notes['rotation_in_place_reference_translated'] = int(np.count_nonzero(straddle))
    kinds = classify_motion(control_trans, control_delta[:, 2], duration, settings.still_speed,
                            settings.still_turn_rate, settings.turn_radius)
    if np.any(ill):
        notes['ill_conditioned'] = int(np.count_nonzero(ill))
        if settings.ill_conditioned == 'drop':
            drops['ill_conditioned'] = int(np.count_nonzero(ill))
            problem, kinds = problem.subset(~ill), kinds[~ill]
    timing['prepare'] = time.perf_counter() - began
    result = _finish(model, problem, kinds, settings, drops, intervals_cut=int(first.size),
                     notes=notes, systematic=systematic, systematic_after=systematic_after,
                     corrections=corrections, time_offset_estimate=tau_estimate,
                     reference_jitter=float(jitter), rest=rest, timing=timing,
                     hints=_drop_hints(settings, reference, odom.stamps, jitter, odom))
    result.derived['max_reference_gap'] = gap_text
    _time_offset_warning(result, float(np.median(odom_dt)))
    result.robot_corrections, result.robot_estimates = robot, robot_estimates
    # the omni model's density is over poses already (a rotation from its errors): its fit
    # is the pose-space fit, no second stage
    if settings.fit_space == 'pose' and result.fit.distribution == 'normal' and \
            model == 'odometry':
        from .judge import odometry_kinds
        from .pose import odometry_pose_problem
        judge_kinds = odometry_kinds(u, duration, settings.still_speed, settings.still_turn_rate,
                                     settings.turn_radius)
        subset = ~ill if settings.ill_conditioned == 'drop' else np.ones(ill.shape, bool)
        _pose_stage(result, odometry_pose_problem(u, x_prev, x_t, settings.min_translation,
                                                  settings.fold_reverse),
                    judge_kinds, subset, drops, settings)
        if settings.rotation_center == 'auto':
            from .rotation_center import apply_rotation_center
            began = time.perf_counter()
            apply_rotation_center(result, u, x_prev, x_t, judge_kinds, subset,
                                  result.pose.excluded, settings)
            result.timing['rotation_center'] = time.perf_counter() - began
    return result


def calibrate_omni(odom: PoseStream, reference: PoseStream,
                   settings: Optional[CalibrationSettings] = None) -> CalibrationResult:
    """
    Calibrate Nav2's omni model's alpha1..alpha5 from an odometry and a reference stream.

    The intervals, corrections and checks of :func:`calibrate_odometry`; the problem is
    :func:`~.problem.omni_problem` (errors along the step, in rotation, across the step).
    """
    return calibrate_odometry(odom, reference, settings, model='omni')


def calibrate_velocity(commands: VelocityStream, reference: PoseStream,
                       settings: Optional[CalibrationSettings] = None) -> CalibrationResult:
    """
    Calibrate the velocity model's alpha1..alpha6 from velocities and a reference stream.

    ``commands`` are ``cmd_vel`` commands or measured velocities (the node's
    ``velocity_source``). Intervals are the node's update grid ``k / update_rate`` with the
    commands in force (``cmd_vel_timeout``, derived from the command gaps when ``None``:
    :mod:`.command_gaps`); the reference is interpolated at the grid times
    plus the time offset. Intervals without a nonzero command (the node applies no update) are
    not fitted; they measure the reference's motion at rest.
    """
    settings = (settings or CalibrationSettings()).validate()
    settings, gap_text = settings.with_reference_gap(reference.stamps)
    timing: Dict[str, float] = {}
    began = time.perf_counter()
    notes = {f'velocity_{k}': v for k, v in commands.notes.items()}
    notes.update({f'reference_{k}': v for k, v in reference.notes.items()})
    if len(commands) < 1 or len(reference) < 2:
        raise CalibrationError('need at least 1 velocity and 2 reference poses')
    tau_estimate = estimate_time_offset(commands.stamps, commands.velocities, reference,
                                        hold=True)
    tau = settings.time_offset
    if tau is None:
        period = float(np.median(np.diff(commands.stamps))) if len(commands) > 1 else 0.0
        tau = _auto_time_offset(tau_estimate, period, settings)
    timeout_text = None
    if settings.cmd_vel_timeout is None:  # the node's default unless the robot holds commands
        from .command_gaps import derive_cmd_vel_timeout
        timeout, timeout_text = derive_cmd_vel_timeout(
            commands, reference, NODE_CMD_VEL_TIMEOUT, tau, settings.max_reference_gap,
            settings.update_rate, settings.still_speed, settings.still_turn_rate)
        settings = replace(settings, cmd_vel_timeout=timeout)
    grid = velocity_grid_intervals(commands, settings.update_rate, settings.cmd_vel_timeout,
                                   until=min(reference.stamps[-1] - tau,
                                             commands.stamps[-1] + settings.cmd_vel_timeout))
    if grid.start.size == 0:
        raise CalibrationError('the velocity stream and the reference do not overlap on the '
                               'update grid: no intervals')
    dt = 1.0 / settings.update_rate
    drops: 'Counter[str]' = Counter()

    def intervals(ref: PoseStream) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        x_prev, code0 = interpolate_poses(ref, grid.start + tau, settings.max_reference_gap)
        x_t, code1 = interpolate_poses(ref, grid.end + tau, settings.max_reference_gap)
        return x_prev, x_t, np.maximum(code0, code1)

    x_prev, x_t, code = intervals(reference)
    for value, reason in INTERPOLATION_REASONS.items():
        if np.any(code == value):
            drops[reason] = int(np.count_nonzero(code == value))
    ok = code == 0
    moving = grid.moving & ok
    standing = ~grid.moving & ok
    if np.any(standing):
        drops['standing_still'] = int(np.count_nonzero(standing))
    jitter = settings.reference_jitter
    if jitter is None:
        # deep rest: no motion command for a second (the robot may coast after a stop)
        window = max(1, round(settings.update_rate))
        moving_count = np.convolve(grid.moving.astype(float), np.ones(window), 'full')
        recent = moving_count[:grid.moving.size]
        deep = standing & (recent == 0.0)
        jitter = min(estimate_reference_jitter(reference, x_prev[deep], x_t[deep]),
                     estimate_reference_jitter(reference))
    v, w = grid.mean_control[:, 0], grid.mean_control[:, 1]
    half = 0.5 * w * dt
    chord = v * dt * sin_over(half)
    control_delta = np.stack([chord * np.cos(half), chord * np.sin(half), w * dt], axis=1)
    systematic = estimate_systematic_errors(control_delta[moving],
                                            se2_relative(x_prev[moving], x_t[moving]))
    # estimated after the time alignment and with the scale errors in the model, so that
    # latency and scale do not pass for a lever arm or a heading offset
    corrections = _decide_corrections(systematic, settings)
    systematic_after = None
    if corrections:
        reference = _apply_corrections(reference, corrections)
        x_prev, x_t, _ = intervals(reference)
        systematic_after = estimate_systematic_errors(
            control_delta[moving], se2_relative(x_prev[moving], x_t[moving]))
    corrections['time_offset'] = float(tau)
    reference_delta = se2_relative(x_prev, x_t)
    duration = np.full(grid.start.size, dt)
    rest = rest_offsets(control_delta[ok], reference_delta[ok], duration[ok],
                        standing[ok],
                        _still(reference_delta[ok], duration[ok], settings, jitter))
    pieces = grid.piece_controls[moving]
    weights = np.square(grid.piece_durations[moving] / dt)
    mean = grid.mean_control[moving]
    from .robot import apply_velocity_corrections, decide, estimate_velocity_corrections
    robot_estimates = estimate_velocity_corrections(mean, reference_delta[moving], dt)
    robot = decide(robot_estimates, _robot_mode(settings))
    if robot:
        pieces = apply_velocity_corrections(pieces, robot)
        mean = np.sum(pieces * grid.piece_durations[moving][..., None], axis=1) / dt
    notes['multi_piece_intervals'] = int(np.count_nonzero(
        np.count_nonzero(grid.piece_durations[moving], axis=1) > 1))
    problem = velocity_problem(mean, dt, x_prev[moving], x_t[moving], piece_controls=pieces,
                               piece_weights=weights)
    moved = reference_delta[moving]
    chord_ref = np.hypot(moved[:, 0], moved[:, 1])
    ill = (chord_ref > 0.0) & (chord_ref < 10.0 * math.sqrt(2.0) * jitter)
    kinds = classify_motion(np.abs(mean[:, 0]) * dt, mean[:, 1] * dt, np.full(mean.shape[0], dt),
                            settings.still_speed, settings.still_turn_rate, settings.turn_radius)
    if np.any(ill):
        notes['ill_conditioned'] = int(np.count_nonzero(ill))
        if settings.ill_conditioned == 'drop':
            drops['ill_conditioned'] = int(np.count_nonzero(ill))
            problem, kinds = problem.subset(~ill), kinds[~ill]
    timing['prepare'] = time.perf_counter() - began
    result = _finish('velocity', problem, kinds, settings, drops,
                     intervals_cut=int(np.count_nonzero(grid.moving)), notes=notes,
                     systematic=systematic, systematic_after=systematic_after,
                     corrections=corrections, time_offset_estimate=tau_estimate,
                     reference_jitter=float(jitter), rest=rest, timing=timing,
                     hints=_drop_hints(settings, reference, commands.stamps, jitter))
    result.derived['max_reference_gap'] = gap_text
    if timeout_text is not None:
        result.derived['cmd_vel_timeout'] = timeout_text
    _time_offset_warning(result, dt)
    result.robot_corrections, result.robot_estimates = robot, robot_estimates
    if settings.fit_space == 'pose' and result.fit.distribution == 'normal':
        from .judge import velocity_kinds
        from .pose import velocity_pose_problem
        all_pieces = grid.piece_controls[ok]
        if robot:
            all_pieces = np.where(grid.piece_durations[ok][..., None] > 0.0,
                                  apply_velocity_corrections(all_pieces, robot), 0.0)
        judge_kinds = velocity_kinds(all_pieces, grid.piece_durations[ok], dt,
                                     settings.still_speed, settings.still_turn_rate,
                                     settings.turn_radius)
        subset = grid.moving[ok].copy()
        if settings.ill_conditioned == 'drop':
            subset[np.flatnonzero(subset)[ill]] = False
        pose_problem = velocity_pose_problem(all_pieces, grid.piece_durations[ok], dt,
                                             x_prev[ok], x_t[ok])
        _pose_stage(result, pose_problem, judge_kinds, subset, drops, settings)
        if result.pose is not None:  # with the written alphas and distribution
            from .stop_noise import fit_stop_noise, rest_segments
            began = time.perf_counter()
            segments = rest_segments(commands, grid.start[ok], grid.end[ok],
                                     settings.cmd_vel_timeout)
            pose = result.pose
            result.stop_noise = fit_stop_noise(pose_problem, segments, pose.alphas, pose.noise,
                                               pose.dof)
            result.timing['stop_noise'] = time.perf_counter() - began
    return result
