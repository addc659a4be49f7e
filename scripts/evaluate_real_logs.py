#!/usr/bin/env python3
"""
Evaluate the calibration on the shared real logs with a temporal split; print Markdown tables.

For each dataset (three corrected CARMEN logs: odometry model on the keyframe intervals; MRCLAM
dataset 6, robots 1 and 2: velocity model on the commanded velocities against Vicon) the
calibration runs with ``motion_model_calibrate``'s defaults on the first half of the recording
(the pose-space fit picks normal or Student-t noise by held-out likelihood on that half), and
the written alphas, with that distribution, are judged on **every** interval of the second half
(standing still and turning in place included; only intervals without a reference are left
out, counted) in pose space, against Nav2's defaults (every alpha 0.2), with the model convolved
with the reference noise (estimated on the first half, see
:mod:`motion_model_ros.calibration_evaluation`) and, for comparison, with the model alone.

Usage (from the repository; the data is read from ``../shared/data`` or ``--data``)::

    PYTHONPATH=$PWD python3 scripts/evaluate_real_logs.py [--data DIR] [--only NAME] \
        [--rotation-center auto] [--reference-noise independent|judged]

``--reference-noise independent`` convolves every model with one reference noise of the judged
half, estimated once by the judge's own joint fit of alphas and reference noise there (its
alphas discarded; :mod:`motion_model_ros.calibration.judge_noise`), independent of the models
judged, so that a model's too-small alphas cannot hide in it. ``--reference-noise judged``
convolves each model with the reference noise estimated on the judged half with *its* alphas
and distribution fixed: only a diagnostic of how much of a miss is the reference's noise
changing between the halves.
"""

import argparse
import math
import os
from pathlib import Path
import sys
import time

import numpy as np

from motion_model_ros import calibration as cal
from motion_model_ros.calibration import judge as ev
from motion_model_ros.calibration.judge_noise import judge_reference_noise
from motion_model_ros.calibration import robot
from motion_model_ros.calibration.keyframes import calibrate_keyframes, correct_poses
from motion_model_ros.calibration.logs import read_carmen, read_mrclam
from motion_model_ros.calibration.pose import odometry_pose_problem, velocity_pose_problem
from motion_model_ros.calibration.stop_noise import rest_segments
from motion_model_ros.calibration.streams import INTERPOLATION_REASONS

DATASETS = (
    ('ACES', 'carmen', 'carmen_corrected/aces-corrected.log.gz'),
    ('CSAIL', 'carmen', 'carmen_corrected/csail-corrected.log.gz'),
    ('Freiburg 079', 'carmen', 'carmen_corrected/freiburg-079-corrected.log.gz'),
    ('MRCLAM robot 1', 'mrclam', 'utias_mrclam_dataset6/Robot1_Odometry.dat'),
    ('MRCLAM robot 2', 'mrclam', 'utias_mrclam_dataset6/Robot2_Odometry.dat'),
)
NAV2 = cal.NAV2_DEFAULT_ALPHA


def _corrected(poses, corrections):
    lever = (corrections.get('lever_arm_x', 0.0), corrections.get('lever_arm_y', 0.0))
    return correct_poses(poses, corrections.get('heading_offset', 0.0), lever)


def _outcome(result, problem, kinds, subset, excluded, fit_total, total,
             reference_noise: str = 'fit', settings=None, extra=None) -> dict:
    """
    Judge a held-out pose-space problem with the fit's alphas and reference noise.

    ``reference_noise``: ``'fit'`` convolves with the reference noise the fit estimated on the
    first half (scaled with the t, see :class:`~motion_model_ros.calibration.pose.PoseStage`);
    ``'judged'`` estimates it on the judged half by maximum likelihood, for each prediction
    (fitted, Nav2's, the normal) with its alphas and distribution fixed
    (:func:`~motion_model_ros.calibration.judge.estimate_reference_noise`): the noise of the
    reference where it judges, which the calibration does not deliver to the node;
    ``'independent'`` estimates it once on the judged half by the judge's own joint fit
    (:func:`~motion_model_ros.calibration.judge_noise.judge_reference_noise`, ``settings``'
    outlier component) and convolves every prediction with it (the t's scaled version for a t).
    ``extra``: the ``(n, 3, 3)`` covariance the node adds to the fitted model (its noise after
    a stop, :mod:`motion_model_ros.calibration.stop_noise`); Nav2's and the normal column have
    none.
    """
    alphas = result.alphas
    nav2 = np.full(alphas.shape, NAV2)
    dof = None
    if result.pose is not None:  # the node's distribution, chosen by held-out likelihood
        noise, dof = result.pose.noise, result.pose.dof
        gaussian = (np.asarray(result.pose.fit.alphas), result.pose.fit.noise)
    else:  # a noise-space fit: estimate the noise with its alphas fixed
        noise = ev.ReferenceNoise(0.0, 0.0, 'none')
        gaussian = (alphas, noise)
    judged = {}
    noises = {}
    first_half = {'fitted': noise, 'nav2': gaussian[1], 'normal': gaussian[1]}
    judge_noise = None
    if reference_noise == 'independent':
        settings = settings if settings is not None else cal.CalibrationSettings()
        judge_noise = judge_reference_noise(problem, robust=settings.robust,
                                            max_outlier_fraction=settings.max_outlier_fraction)
    added = {'fitted': 0.0 if extra is None else extra, 'nav2': 0.0, 'normal': 0.0}
    for name, values, base, tails in (('fitted', alphas, noise, dof),
                                      ('nav2', nav2, gaussian[1], None),
                                      ('normal', gaussian[0], gaussian[1], None)):
        model = problem.covariance(values, None) + added[name]
        if reference_noise == 'judged':
            base = ev.estimate_reference_noise(problem.observed, problem.mean, model, dof=tails)
        elif judge_noise is not None:
            base = judge_noise.for_distribution(tails)
        noises[name] = base
        judged[name] = {
            'alone': ev.judge(problem.observed, problem.mean, model, kinds, None, dof=tails),
            'convolved': ev.judge(problem.observed, problem.mean,
                                  problem.covariance(values, base) + added[name], kinds, None,
                                  dof=tails)}
    return dict(result=result, noise=noises['fitted'], noises=noises, excluded=excluded,
                first_half=first_half, judge_noise=judge_noise,
                judged=len(problem), total=total,
                fit_total=fit_total, fitted=judged['fitted'], nav2=judged['nav2'],
                normal=judged['normal'], dof=dof,
                subset=ev.judge(problem.observed, problem.mean,
                                problem.covariance(alphas, noises['fitted']) + added['fitted'],
                                kinds, None, mask=subset, dof=dof))


def evaluate_carmen(path: Path, settings: cal.CalibrationSettings,
                    reference_noise: str = 'fit') -> dict:
    """Fit on the first half of the keyframe intervals, judge the second half."""
    log = read_carmen(path)
    half = len(log) // 2
    fit_part, judge_part = log.subset(np.arange(half)), log.subset(np.arange(half, len(log)))
    result = calibrate_keyframes(fit_part, settings)
    u = np.stack([judge_part.odom_start, judge_part.odom_end], axis=1)
    if result.robot_corrections:  # the node scales its odometry input as the fit did
        delta = robot.apply_odometry_corrections(cal.se2_relative(u[:, 0], u[:, 1]),
                                                 result.robot_corrections)
        u = np.stack([u[:, 0], cal.se2_compose(u[:, 0], delta)], axis=1)
    problem = odometry_pose_problem(u, _corrected(judge_part.reference_start, result.corrections),
                                    _corrected(judge_part.reference_end, result.corrections),
                                    settings.min_translation, settings.fold_reverse,
                                    result.robot_corrections.get('rotation_center_offset', 0.0))
    durations = np.where(judge_part.durations > 0, judge_part.durations, 1.0)
    kinds = ev.odometry_kinds(u, durations, settings.still_speed, settings.still_turn_rate,
                              settings.turn_radius)
    subset = np.ones(len(judge_part), bool)  # a keyframe log uses every interval
    return _outcome(result, problem, kinds, subset, {}, len(fit_part), len(judge_part),
                    reference_noise, settings)


def velocity_half(part, reference, result, settings: cal.CalibrationSettings,
                  until: float) -> dict:
    """
    Cut the command stream ``part`` like the node the fit describes and build its pose problem.

    The fit's derived settings (``cmd_vel_timeout``, reference gap), its reference corrections
    and its robot-side corrections are applied, as the node would. Returns ``problem``,
    ``kinds``, ``start`` (s), ``pieces``, ``durations``, ``moving``, ``excluded`` and ``total``.
    """
    dt = 1.0 / settings.update_rate
    corrections = result.corrections
    tau = corrections.get('time_offset', 0.0)
    timeout = result.settings.cmd_vel_timeout  # as the fit derived it, written for the node
    grid = cal.velocity_grid_intervals(part, settings.update_rate, timeout,
                                       until=min(until, reference.stamps[-1] - tau))
    corrected = cal.PoseStream(reference.stamps, _corrected(reference.poses, corrections))
    gap = result.settings.max_reference_gap  # as the fit derived it
    x_prev, code0 = cal.interpolate_poses(corrected, grid.start + tau, gap)
    x_t, code1 = cal.interpolate_poses(corrected, grid.end + tau, gap)
    code = np.maximum(code0, code1)
    ok = code == 0
    excluded = {INTERPOLATION_REASONS[c]: int(np.count_nonzero(code == c))
                for c in INTERPOLATION_REASONS if np.any(code == c)}
    pieces, durations = grid.piece_controls[ok], grid.piece_durations[ok]
    if result.robot_corrections:  # the node corrects its commands as the fit did
        pieces = np.where(durations[..., None] > 0.0,
                          robot.apply_velocity_corrections(pieces, result.robot_corrections),
                          0.0)
    problem = velocity_pose_problem(pieces, durations, dt, x_prev[ok], x_t[ok])
    kinds = ev.velocity_kinds(pieces, durations, dt, settings.still_speed,
                              settings.still_turn_rate, settings.turn_radius)
    return dict(problem=problem, kinds=kinds, start=grid.start[ok], pieces=pieces,
                durations=durations, moving=grid.moving[ok], excluded=excluded,
                total=code.size)


def evaluate_mrclam(path: Path, settings: cal.CalibrationSettings, commands_filter=None,
                    reference_noise: str = 'fit') -> dict:
    """
    Fit on the first half of the overlap of commands and Vicon, judge the second half.

    ``commands_filter``: a function of the command stream applied before both halves (see
    ``scripts/measure_coasting.py``). The outcome also holds the judged half's intervals
    (:func:`velocity_half`) and the fit half's (``fit_half``), for ``scripts/measure_rest.py``.
    """
    commands, reference, _ = read_mrclam(path)
    if commands_filter is not None:
        commands = commands_filter(commands)
    begin = max(commands.stamps[0], reference.stamps[0])
    end = min(commands.stamps[-1], reference.stamps[-1])
    middle = 0.5 * (begin + end)
    first = commands.stamps < middle
    early = reference.stamps < middle + 1.0
    fit_commands = cal.VelocityStream(commands.stamps[first], commands.velocities[first])
    fit_reference = cal.PoseStream(reference.stamps[early], reference.poses[early])
    result = cal.calibrate_velocity(fit_commands, fit_reference, settings)
    keep = commands.stamps >= middle
    part = cal.VelocityStream(commands.stamps[keep], commands.velocities[keep])
    half = velocity_half(part, reference, result, settings, end + 1.0)
    problem, kinds = half['problem'], half['kinds']
    # the noise-space fit's own filter on the held-out half: moving, well-conditioned
    observed = problem.observed
    chord = np.hypot(observed[:, 0], observed[:, 1])
    subset = half['moving'] & ~((chord > 0) &
                                (chord < 10.0 * math.sqrt(2.0) * result.reference_jitter))
    extra = None
    if result.stop_noise is not None:  # the node's noise after a stop, as it cuts the rest
        dt = 1.0 / settings.update_rate
        segments = rest_segments(commands, half['start'], half['start'] + dt,
                                 result.settings.cmd_vel_timeout)
        extra = result.stop_noise.covariance(segments.weights(result.stop_noise.decay))
    outcome = _outcome(result, problem, kinds, subset, half['excluded'], result.intervals_cut +
                       result.dropped.get('standing_still', 0), half['total'], reference_noise,
                       settings, extra)
    outcome.update(half, commands=commands, reference=reference, middle=middle,
                   fit_half=lambda: velocity_half(fit_commands, fit_reference, result, settings,
                                                  middle))
    return outcome


def _percent(value: float) -> str:
    return 'n/a' if not math.isfinite(value) else f'{100 * value:.0f}'


def _cells(judgement: ev.Judgement, kind: str) -> str:
    return '/'.join(_percent(judgement.coverage[kind][level][0]) for level in ev.JUDGE_LEVELS)


def print_tables(name: str, model: str, outcome: dict, out) -> None:
    """Print one dataset's Markdown rows (one per kind)."""
    result = outcome['result']
    dropped = ', '.join(f'{k} {v}' for k, v in sorted(result.dropped.items())) or 'none'
    print(f'\n### {name} ({model} model)\n', file=out)
    print(f'- fit (first half): {result.intervals_used} of {outcome["fit_total"]} intervals '
          f'used by the noise-space fit ({result.intervals_cut} with motion; dropped: '
          f'{dropped}); written alphas ' + ', '.join(f'{a:.3g}' for a in result.alphas)
          + (f' (pose-space fit on {result.pose.fit.n_intervals} intervals)'
             if result.pose is not None else ''), file=out)
    applied = {k: v for k, v in result.corrections.items() if v}
    print('- reference corrections applied: '
          + (', '.join(f'{k} {v:.4g}' for k, v in applied.items()) or 'none')
          + '; robot-side (written for the node): '
          + (', '.join(f'{k} {v:.4g}' for k, v in result.robot_corrections.items()) or 'none'),
          file=out)
    if result.pose is not None:
        print(f'- {result.pose.choice}', file=out)
    if result.rotation_center is not None:
        print(f'- {result.rotation_center.reason}', file=out)
    if 'cmd_vel_timeout' in result.derived:
        print(f'- cmd_vel_timeout: {result.derived["cmd_vel_timeout"]}', file=out)
    print('- reference noise: ' + '; '.join(f'{k} {v}' for k, v in outcome['noises'].items())
          + f'; judged {outcome["judged"]} of '
          f'{outcome["total"]} held-out intervals (excluded: '
          + (', '.join(f'{k} {v}' for k, v in outcome['excluded'].items()) or 'none') + ')',
          file=out)
    judge_noise, dof = outcome.get('judge_noise'), outcome['dof']
    if judge_noise is not None:
        se = judge_noise.standard_error()
        fit = judge_noise.fit
        first = outcome['first_half']['normal']
        errors = [f'+- {1000 * e:.2g}' if math.isfinite(e) else 'at its bound'
                  for e in (se.position, se.heading)]
        print(f"- reference noise of the judged half (the judge's joint fit, {fit.n_intervals} "
              f'intervals, {fit.agreeing_starts}/{fit.starts} starts agree): '
              f'{judge_noise.normal.position * 1000:.3g} mm {errors[0]}, '
              f'{judge_noise.normal.heading * 1000:.3g} mrad {errors[1]} '
              f'(first half: {first.position * 1000:.3g} mm, {first.heading * 1000:.3g} mrad); '
              + ('the fitted model is normal' if dof is None else
                 f'for the fitted t: x {math.sqrt(judge_noise.factor(dof)):.3g}')
              + f"; the judge's own nu {judge_noise.dof:.3g}; its alphas, discarded: "
              + ', '.join(f'{a:.3g}' for a in fit.alphas), file=out)
    print('\n| kind | n | coverage 50/90/99 % fitted (model alone) | Nav2 (alone) | '
          "fit's subset: n, fitted | log-lik. fitted vs Nav2 (alone) | normal: coverage, "
          'log-lik. |', file=out)
    print('|---|---|---|---|---|---|---|', file=out)
    fitted, nav2, subset = outcome['fitted'], outcome['nav2'], outcome['subset']
    normal = outcome['normal']['convolved']
    for kind in ev.JUDGE_KINDS + ('all',):
        count = fitted['convolved'].coverage[kind][0.5][1]
        if count == 0:
            continue
        sub_n = subset.coverage[kind][0.5][1]
        print(f'| {kind} | {count} | {_cells(fitted["convolved"], kind)} '
              f'({_cells(fitted["alone"], kind)}) | {_cells(nav2["convolved"], kind)} '
              f'({_cells(nav2["alone"], kind)}) | {sub_n}: '
              f'{_cells(subset, kind) if sub_n else "n/a"} | '
              f'{fitted["convolved"].mean_log_density[kind]:.2f} vs '
              f'{nav2["convolved"].mean_log_density[kind]:.2f} '
              f'({fitted["alone"].mean_log_density[kind]:.3g} vs '
              f'{nav2["alone"].mean_log_density[kind]:.3g}) | {_cells(normal, kind)}, '
              f'{normal.mean_log_density[kind]:.2f} |', file=out)


def summary_rows(name: str, model: str, outcome: dict) -> list:
    """Return the README table's rows of one dataset (kinds with intervals)."""
    result, noise = outcome['result'], outcome['noise']
    fitted, nav2 = outcome['fitted']['convolved'], outcome['nav2']['convolved']
    used = result.pose.fit.n_intervals if result.pose is not None else result.intervals_used
    dof = outcome['dof']
    head = [f'{name} ({model})', f'{used}/{outcome["fit_total"]}',
            'normal' if dof is None else f't, nu {dof:.2g}',
            f'{noise.position * 1000:.3g} mm, {noise.heading * 1000:.2g} mrad']
    normal = outcome['normal']['convolved']
    rows = []
    for kind in ev.JUDGE_KINDS:
        count = fitted.coverage[kind][0.5][1]
        if count < 5:  # a kind with a handful of intervals has no coverage worth a row
            continue
        cells = head if not rows else ['', '', '', '']
        rows.append('| ' + ' | '.join(cells + [
            f'{kind} ({count})', _cells(fitted, kind), _cells(nav2, kind),
            f'{fitted.mean_log_density[kind]:.2f} / {nav2.mean_log_density[kind]:.2f}',
            f'{_cells(normal, kind)}, {normal.mean_log_density[kind]:.2f}']) + ' |')
    return rows


#: Issue 16's targets: (kind, points from nominal allowed at the 50 % and 90 % regions).
TARGET_TOLERANCES = (('driving', 5.0), ('turning', 10.0), ('still', 10.0))
#: At least this share of the intervals used by the fit.
TARGET_USED = 0.9
#: A kind with fewer judged intervals than this has no coverage worth a target (as the table).
TARGET_MIN_INTERVALS = 5


def target_checks(used: int, total: int, coverage: dict, log_likelihood: dict) -> list:
    """
    Return ``(target, measured, met)`` for each of issue 16's targets on one dataset.

    :param coverage: ``{kind: (count, share in the 50 % region, share in the 90 % region)}``
        of the fitted model; kinds with fewer than :data:`TARGET_MIN_INTERVALS` intervals are
        not judged.
    :param log_likelihood: ``{kind: (fitted, nav2)}`` mean held-out log-likelihoods.
    Percentages are printed to a tenth so that a miss is never rounded into the tolerance,
    with the binomial standard errors of a calibrated model's coverage over that many intervals.
    """
    checks = [(f'intervals used >= {100 * TARGET_USED:.0f} %', f'{used}/{total}',
               total > 0 and used >= TARGET_USED * total)]
    for kind, tolerance in TARGET_TOLERANCES:
        count, half, most = coverage.get(kind, (0, math.nan, math.nan))
        if count < TARGET_MIN_INTERVALS:
            continue
        # the sampling noise of a calibrated model's coverage over ``count`` intervals: the
        # binomial standard errors at 50 % and 90 %, in points (context, not part of the target)
        errors = (100 * math.sqrt(0.25 / count), 100 * math.sqrt(0.09 / count))
        measured = (f'{100 * half:.1f} / {100 * most:.1f} % '
                    f'(s.e. {errors[0]:.1f} / {errors[1]:.1f})')
        # in points, with room for the rounding of 100 k / n (11 / 20 is 55.000000000000007)
        met = (abs(100 * half - 50.0) <= tolerance + 1e-9 and
               abs(100 * most - 90.0) <= tolerance + 1e-9)
        checks.append((f'{kind} ({count}): 50 / 90 % within {tolerance:.0f} points', measured,
                       bool(met)))
    below = [f'{kind} {fitted:.2f} vs {nav2:.2f}' for kind, (fitted, nav2)
             in log_likelihood.items() if not fitted > nav2]
    checks.append(('log-likelihood above Nav2 on every kind',
                   'yes' if not below else 'no: ' + ', '.join(below), not below))
    return checks


def target_rows(name: str, outcome: dict) -> list:
    """Return one dataset's rows of the targets table (:func:`target_checks`)."""
    result, fitted, nav2 = outcome['result'], outcome['fitted']['convolved'], \
        outcome['nav2']['convolved']
    used = result.pose.fit.n_intervals if result.pose is not None else result.intervals_used
    counted = [kind for kind in ev.JUDGE_KINDS
               if fitted.coverage[kind][0.5][1] >= TARGET_MIN_INTERVALS]
    coverage = {kind: (fitted.coverage[kind][0.5][1], fitted.coverage[kind][0.5][0],
                       fitted.coverage[kind][0.9][0]) for kind in counted}
    log_likelihood = {kind: (fitted.mean_log_density[kind], nav2.mean_log_density[kind])
                      for kind in counted}
    rows = []
    for target, measured, met in target_checks(used, outcome['fit_total'], coverage,
                                               log_likelihood):
        rows.append(f'| {name if not rows else ""} | {target} | {measured} | '
                    f'{"met" if met else "NOT met"} |')
    return rows


def main(argv=None) -> int:
    """Run the evaluation; return the exit status."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    default = Path(os.environ.get('MOTION_MODEL_SHARED_DATA',
                                  Path(__file__).resolve().parents[1].parent / 'shared' / 'data'))
    parser.add_argument('--data', type=Path, default=default, help='the shared data folder')
    parser.add_argument('--only', help='evaluate the datasets whose name contains this')
    parser.add_argument('--summary', action='store_true',
                        help="also print the README's tables (one row per dataset and kind, and "
                             "the targets met or not)")
    parser.add_argument('--rotation-center', choices=('auto', 'off'), default='off',
                        help="as motion_model_calibrate's flag (auto: fit the rotation centre "
                             'offset of the odometry model)')
    parser.add_argument('--reference-noise', choices=('fit', 'independent', 'judged'),
                        default='fit',
                        help='the reference noise the judged models are convolved with: fit = '
                             'estimated by the calibration on the first half (default); '
                             "independent = estimated once on the judged half by the judge's "
                             'own joint fit, the same for every model; judged = estimated on '
                             'the judged half, each model with its alphas fixed (a diagnostic)')
    args = parser.parse_args(argv)
    # motion_model_calibrate's defaults
    settings = cal.CalibrationSettings(rotation_center=args.rotation_center)
    print('Temporal split: fit on the first half, judge every interval of the second half. '
          'Coverage in % of the 50/90/99 % regions, convolved with the reference noise '
          '(model alone in brackets); log-likelihood: mean log density of the relative '
          'motion, log 1/(m^2 rad).')
    targets = ['| dataset | target | measured | |', '|---|---|---|---|']
    summary = [('| dataset (model) | used | noise | reference noise | kind (n) | '
                'fitted 50/90/99 | Nav2 50/90/99 | log-lik. fitted / Nav2 | '
                'normal instead: 50/90/99, log-lik. |'), '|---|---|---|---|---|---|---|---|---|']
    for name, kind, relative in DATASETS:
        if args.only and args.only.lower() not in name.lower():
            continue
        path = args.data / relative
        if not path.is_file():
            print(f'\n### {name}: {path} not found', file=sys.stdout)
            continue
        began = time.perf_counter()
        try:
            outcome = (evaluate_carmen if kind == 'carmen' else evaluate_mrclam)(
                path, settings, reference_noise=args.reference_noise)
        except cal.CalibrationError as exc:
            print(f'\n### {name}\n\ncalibration failed: {exc}')
            continue
        model = 'odometry' if kind == 'carmen' else 'velocity'
        print_tables(name, model, outcome, sys.stdout)
        summary += summary_rows(name, model, outcome)
        targets += target_rows(name, outcome)
        print(f'\n({time.perf_counter() - began:.1f} s)')
    if args.summary:
        print('\n' + '\n'.join(summary))
        print("\nIssue 16's targets (the fitted model, coverage to a tenth of a point):\n\n"
              + '\n'.join(targets))
    return 0


if __name__ == '__main__':
    sys.exit(main())
