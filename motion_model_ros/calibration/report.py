"""The calibration's outputs: the text report, the JSON summary, the plot, the parameter file."""

from __future__ import annotations

import itertools
import math
from typing import Any, Dict, List, Optional, Sequence, Tuple, TYPE_CHECKING

import numpy as np

from ..core.noise import STUDENT_T, student_t_dof
from ..params import parameter_file_text, STUDENT_T_DOF_RANGE
from .errors import CalibrationError, InputError
from .fit import ALPHA_MIN, AlphaFit, NAV2_DEFAULT_ALPHA
from .intervals import KINDS
from .problem import ALPHA_UNITS, ERROR_NAMES
from .settings import NODE_CMD_VEL_TIMEOUT
from .systematic import Estimate, ROTATION_MIN_INTERVALS, SYSTEMATIC_MIN_INTERVALS

if TYPE_CHECKING:  # the pipeline imports this module
    from .pipeline import CalibrationResult

#: A held-out log-likelihood (per interval) below this is an interval the model cannot explain.
HOPELESS_LOG_LIKELIHOOD = -100.0


def _interval_text(fit: AlphaFit) -> List[str]:
    low, high = fit.interval(0.95)
    se = fit.standard_errors('hessian')
    se_sandwich = fit.standard_errors('sandwich')
    units = ALPHA_UNITS[fit.model]
    lines = []
    for j, alpha in enumerate(fit.alphas):
        name = f'alpha{j + 1}'
        if fit.at_bound[j]:
            lines.append(f'  {name} = 0 (at the lower bound {ALPHA_MIN:g}; 95% upper limit '
                         f'{high[j]:.3g})  [{units[j]}]')
        else:
            lines.append(f'  {name} = {alpha:.4g}  95% [{low[j]:.3g}, {high[j]:.3g}]  '
                         f'se(log) {se[j]:.3f} (sandwich {se_sandwich[j]:.3f})  [{units[j]}]')
    return lines


def format_report(result: CalibrationResult) -> str:
    """Format a :class:`CalibrationResult` as the text report the command prints."""
    s = result.settings
    fit = result.fit
    lines = [f'== {result.model} model, {fit.distribution} noise ==']
    if result.keyframes:
        lines.append(f"intervals: the log's keyframe intervals (every one), "
                     f'min_translation={s.min_translation} m, fold_reverse={s.fold_reverse}; '
                     "these alphas suit updates of the keyframes' size (the noise is not "
                     'rate-invariant)')
    elif result.model == 'odometry':
        lines.append(f'intervals cut like the node: update_min_d={s.update_min_d} m, '
                     f'update_min_a={s.update_min_a} rad, min_translation={s.min_translation}'
                     f' m, fold_reverse={s.fold_reverse}; these alphas suit the node only '
                     'with these settings')
    elif result.model == 'omni':
        lines.append(f'intervals cut like the node: update_min_d={s.update_min_d} m, '
                     f'update_min_a={s.update_min_a} rad; these alphas suit the node only '
                     'with these settings')
    else:
        lines.append(f'intervals cut like the node: update_rate={s.update_rate} Hz '
                     f'(dt={1.0 / s.update_rate:.3f} s), cmd_vel_timeout={s.cmd_vel_timeout} s;'
                     ' these alphas suit the node only with these settings')
    dropped = ', '.join(f'{k} {v}' for k, v in sorted(result.dropped.items())) or 'none'
    lines.append(f'intervals: {result.intervals_cut} cut, {result.intervals_used} fitted; '
                 f'dropped: {dropped}')
    if result.notes:
        lines.append('notes: ' + ', '.join(f'{k} {v}' for k, v in sorted(result.notes.items())))
    lines.append('kinds (fitted intervals): ' + ', '.join(
        f'{k} {v}' for k, v in result.kind_counts.items()))
    lines.append(f'fit: {fit.seconds:.2f} s, {fit.evaluations} evaluations, '
                 f'{fit.agreeing_starts}/{fit.starts} starts agree, converged={fit.converged}')
    lines.extend(_interval_text(fit))
    if fit.robust:
        lines.append(f'outliers: mixture weight {fit.outlier_fraction:.2%}, '
                     f'{int(np.count_nonzero(fit.outliers))} intervals more likely outliers '
                     'than not (wheel slip, kidnapping, reference glitches)')
    n = max(fit.n_intervals, 1)
    lines.append('log-likelihood per interval (all data, robust objective): fitted '
                 f'{fit.log_likelihood / n:.3f}; model alone: fitted '
                 f'{fit.model_log_likelihood / n:.3f}, Nav2 defaults (0.2) '
                 f'{result.nav2_log_likelihood / n:.3f}')
    held = result.heldout
    if held is not None:
        fitted, nav2 = held.log_likelihood, held.nav2_log_likelihood
        finite = np.isfinite(fitted) & np.isfinite(nav2)
        means = [f'{np.mean(values[finite]):.3f}' if np.any(finite) else 'none'
                 for values in (fitted, nav2)]
        lines.append(f'held-out ({held.folds}-fold, blocks of {s.block_length}): mean '
                     f'log-likelihood fitted {means[0]} vs Nav2 {means[1]} (median '
                     f'{np.median(fitted):.3f} vs {np.median(nav2):.3f}); fitted better on '
                     f'{np.mean(fitted > nav2):.0%} of intervals')
        hopeless = int(np.count_nonzero(finite & (fitted < HOPELESS_LOG_LIKELIHOOD)))
        if hopeless:
            lines.append(f'  {hopeless} intervals below {HOPELESS_LOG_LIKELIHOOD:g} each '
                         'dominate the fitted mean (the medians are typical): this stage takes '
                         'the reference as exact, and a small motion against a reference with '
                         'noise of its own (turning in place, short keyframe steps) is near '
                         'impossible under it; the pose-space fit below judges them with that '
                         'noise')
        impossible = np.count_nonzero(~np.isfinite(fitted)), np.count_nonzero(~np.isfinite(nav2))
        if any(impossible):
            lines.append(f'  impossible under the model (outside the noise support, left out of '
                         f'the means): fitted {impossible[0]}, Nav2 {impossible[1]} intervals')
        lines.append('held-out coverage of the predicted cloud (fraction of truths inside the '
                     'p-region):')
        header = '  kind        n     ' + '  '.join(
            f'fit {round(100 * lv)}% / nav2' for lv in s.levels)
        lines.append(header)
        for kind in KINDS + ('all',):
            count = held.coverage['fitted'][kind][s.levels[0]][1]
            if not count:
                lines.append(f'  {kind:9s} {count:6d}  none')
                continue
            cells = []
            for level in s.levels:
                f_cov = held.coverage['fitted'][kind][level][0]
                n_cov = held.coverage['nav2'][kind][level][0]
                cells.append(f'{f_cov:8.1%} / {n_cov:6.1%}')
            lines.append(f'  {kind:9s} {count:6d}  ' + '  '.join(cells))
    lines += _systematic_text(result)
    lines.append(f'  reference jitter: {result.reference_jitter * 1000:.3f} mm')
    for name, how in result.derived.items():
        lines.append(f'  {name}: {how}')
    if result.pose is not None:
        from .pose import format_pose_stage
        lines.extend(format_pose_stage(result.pose, ALPHA_UNITS[result.model]))
    if result.rotation_center is not None:
        lines.append(f'rotation centre for the node: {result.rotation_center.reason}')
    if result.stop_noise is not None:
        lines.append(result.stop_noise.describe())
    for warning in result.warnings:
        lines.append(f'warning: {warning}')
    return '\n'.join(lines)


def _flagged(estimate: Estimate, significant: bool, none: str) -> str:
    """Return an estimate's text, ``none`` if there was no data, flagged if significant."""
    if not estimate.estimated:
        return none
    return f'{estimate}' + ('  SIGNIFICANT' if significant else '')


def _at_rest(what: str, v: Estimate, omega: Estimate, count: int) -> str:
    """Return one half of the report's line on velocities at rest."""
    if not count:
        return f'{what}: none (0 intervals)'
    return f'{what}: v {v} m/s, omega {omega} rad/s ({count} intervals)'


def _systematic_text(result: CalibrationResult) -> List[str]:
    """Return the report's lines on systematic errors, time offset and velocities at rest."""
    found = result.systematic
    lines = ['systematic errors (zero-mean model cannot represent them):']
    if found.n_intervals < SYSTEMATIC_MIN_INTERVALS:
        lines.append(f'  none estimated: {found.n_intervals} intervals, '
                     f'{SYSTEMATIC_MIN_INTERVALS} needed')
    else:
        lines.append('  translation scale - 1: ' + _flagged(
            found.translation_scale, found.translation_scale.significant, 'none'))
        lines.append('  rotation scale - 1:    ' + _flagged(
            found.rotation_scale, found.rotation_scale.significant,
            f'none (fewer than {ROTATION_MIN_INTERVALS} intervals turned)'))
        lines.append('  heading offset (rad):  ' + _flagged(
            found.heading_offset, found.heading_offset.significant, 'none'))
        lever = f'x {found.lever_arm_x}, y {found.lever_arm_y}' \
            if found.lever_arm_x.estimated else 'none'
        lines.append(f'  lever arm (m):         {lever}'
                     + ('  SIGNIFICANT' if found.lever_arm_significant else ''))
    if result.model == 'velocity':  # the odometry's are the scales above
        for name, estimate in result.robot_estimates.items():
            label = f'{name} - 1' if name.endswith('scale') else name
            none = {'turn_slowdown': 'not identified (the robot never drives while it turns, '
                                     'or its turn rates spread too little)'}.get(
                name, 'not identified (the commands spread too little to tell it from the '
                      'scale)' if name.endswith('offset') else 'none')
            lines.append(f'  robot side, {label}: '
                         + _flagged(estimate, estimate.significant, none))
    removed = {name: value for name, value in result.robot_corrections.items()
               if name != 'rotation_center_offset'}  # a noise shape, reported with the fit
    if removed:
        lines.append('  robot side, removed from the control and written for the node: '
                     + ', '.join(f'{result.model}.{name} {value:.5g}'
                                 for name, value in sorted(removed.items())))
    applied = {k: v for k, v in result.corrections.items() if k != 'time_offset'}
    if applied:
        lines.append('  corrected before the fit: ' + ', '.join(
            f'{k} {v:.4g}' for k, v in applied.items()))
        if result.systematic_after is not None:
            after = result.systematic_after
            lines.append(f'  after correction: heading {after.heading_offset}, lever arm x '
                         f'{after.lever_arm_x}, y {after.lever_arm_y}')
    tau, corr = result.time_offset_estimate
    if math.isfinite(tau):
        estimate = (f'estimate {tau:.4f} s (correlation {corr:.2f}; resolution about one '
                    'sample period)')
    else:
        estimate = 'estimate none (control and reference never moved enough to correlate)'
    lines.append(f'  time offset (reference lags control): {estimate}; applied '
                 f'{result.corrections.get("time_offset", 0.0):.4f} s')
    rest = result.rest
    lines.append('  at rest: ' + _at_rest('control velocity while the reference stood still',
                                          rest.control_v, rest.control_omega,
                                          rest.control_count)
                 + '; ' + _at_rest('reference velocity while the control stood still',
                                   rest.reference_v, rest.reference_omega,
                                   rest.reference_count))
    return lines


def parameter_values(results: Sequence[CalibrationResult], model: Optional[str] = None,
                     write_settings: bool = False, source: str = '',
                     velocity_source: Optional[str] = None
                     ) -> Tuple[Dict[str, Any], List[str]]:
    """
    Return the node parameters a calibration sets, and the comments that go with them.

    ``model``, ``odometry.alpha1..4``, ``velocity.alpha1..6``, ``omni.alpha1..5`` for the
    models in ``results`` (the pose-space fit's alphas if it ran), and the robot-side
    corrections that were applied
    (``odometry.translation_scale``, ``odometry.rotation_scale``, ``velocity.v_scale``,
    ``velocity.v_offset``, ``velocity.omega_scale``, ``velocity.omega_offset``,
    ``velocity.turn_slowdown``);
    ``model`` defaults to the first result's. The interval settings the alphas belong to are
    in the comments, or with ``write_settings`` also parameters (a ``cmd_vel_timeout`` derived
    from the data other than the node's default always: ``update_min_d``,
    ``update_min_a``, ``update_rate``, ``cmd_vel_timeout``, ``odometry.min_translation``,
    ``odometry.fold_reverse``, ``velocity.source``, ``noise.distribution``).
    """
    if not results:
        raise CalibrationError('no calibration results to write')
    model = model or results[0].model
    comments = ['Motion model alphas fitted by motion_model_calibrate (maximum likelihood).']
    if source:
        comments.append(f'Data: {source}')
    settings: Dict[str, Any] = {}
    derived_timeout: Optional[float] = None
    extra: Dict[str, Dict[str, Any]] = {'odometry': {}, 'velocity': {}, 'omni': {}}
    for result in results:
        s = result.settings
        noise = distribution_label(result.distribution)
        if result.model == 'omni':
            comments.append(f'omni: {noise} noise, intervals cut with '
                            f'update_min_d={s.update_min_d}, update_min_a={s.update_min_a}; '
                            f'{result.intervals_used} intervals.')
            settings.update({'update_min_d': float(s.update_min_d),
                             'update_min_a': float(s.update_min_a)})
        elif result.model == 'odometry' and result.keyframes:
            comments.append(f'odometry: {noise} noise, on the keyframe '
                            f'intervals of a SLAM log ({result.intervals_used}); choose '
                            "update_min_d / update_min_a near the keyframes' spacing.")
            extra['odometry'] = {'odometry.min_translation': float(s.min_translation),
                                 'odometry.fold_reverse': bool(s.fold_reverse)}
        elif result.model == 'odometry':
            comments.append(f'odometry: {noise} noise, intervals cut with '
                            f'update_min_d={s.update_min_d}, update_min_a={s.update_min_a}, '
                            f'min_translation={s.min_translation}, '
                            f'fold_reverse={s.fold_reverse}; {result.intervals_used} intervals.')
            settings.update({'update_min_d': float(s.update_min_d),
                             'update_min_a': float(s.update_min_a)})
            extra['odometry'] = {'odometry.min_translation': float(s.min_translation),
                                 'odometry.fold_reverse': bool(s.fold_reverse)}
        else:
            comments.append(f'velocity: {noise} noise, update_rate='
                            f'{s.update_rate} Hz, cmd_vel_timeout={s.cmd_vel_timeout} s; '
                            f'{result.intervals_used} intervals.')
            settings.update({'update_rate': float(s.update_rate),
                             'cmd_vel_timeout': float(s.cmd_vel_timeout)})
            if velocity_source:
                extra['velocity'] = {'velocity.source': velocity_source}
            if 'cmd_vel_timeout' in result.derived and \
                    s.cmd_vel_timeout != NODE_CMD_VEL_TIMEOUT:
                # derived from the data (:mod:`.command_gaps`): the node must cut its intervals
                # so, or it counts the gaps the robot drove through as stops
                derived_timeout = float(s.cmd_vel_timeout)
    comments.append('The noise is not rate-invariant: use these alphas with these settings.')
    values: Dict[str, Any] = {'model': model}
    chosen = next((r for r in results if r.model == model), results[0])
    dof = student_t_dof(chosen.distribution)
    if write_settings:
        values.update(settings)
    if derived_timeout is not None:
        values['cmd_vel_timeout'] = derived_timeout
        comments.append(f'velocity: cmd_vel_timeout {derived_timeout:g} s, derived: the robot '
                        'held its commands across longer gaps of the command stream.')
    # always: the alphas hold for this distribution only, so a file loaded over another
    # configuration (an earlier student_t) must not leave the node drawing a different one
    values['noise.distribution'] = chosen.distribution if dof is None else STUDENT_T
    if dof is not None:  # the alphas are the t's: the node must draw it (one per node)
        low, high = STUDENT_T_DOF_RANGE
        values['noise.distribution'] = STUDENT_T
        values['noise.student_t_dof'] = float(min(max(dof, low), high))
        comments.append(f'{model}: the alphas are for noise.distribution student_t with '
                        f'{dof:.3g} degrees of freedom (chosen by held-out likelihood).')
    for result in results:
        for j, value in enumerate(result.alphas):
            values[f'{result.model}.alpha{j + 1}'] = float(value)
        # robot-side corrections the node applies to its input (:mod:`.robot`); the omni
        # model reads the same odometry, whose corrections are odometry.*
        prefix = 'velocity' if result.model == 'velocity' else 'odometry'
        for name, value in sorted(result.robot_corrections.items()):
            values[f'{prefix}.{name}'] = float(value)
        if write_settings:
            values.update(extra[result.model])
        if result.model == 'velocity':
            # always, like the distribution: a file loaded over an earlier fit sets them all;
            # not fitted (the noise-space fit): the alphas are the book's model's, without it
            if result.stop_noise is not None:
                values.update(result.stop_noise.parameters())
                comments.append(f'velocity: {result.stop_noise.describe()}.')
            else:
                values.update({'velocity.stop_diffusion_position': 0.0,
                               'velocity.stop_diffusion_theta': 0.0})
    return values, comments


def parameter_yaml(results: Sequence[CalibrationResult], model: Optional[str] = None,
                   write_settings: bool = False, source: str = '',
                   velocity_source: Optional[str] = None) -> str:
    """
    Return a ROS 2 parameter file the node loads directly (``--params-file``).

    The values and comments of :func:`parameter_values` for ``/**``, written and checked by
    the node's own specs (:func:`~motion_model_ros.params.parameter_file_text`).
    """
    values, comments = parameter_values(results, model, write_settings, source,
                                        velocity_source)
    return parameter_file_text(values, comments=comments)


def _judgement_dict(judged: Any, finite: Any) -> Dict[str, Any]:
    """Return a pose-space judgement's coverage and mean log density as plain values."""
    coverage = {kind: {str(level): {'fraction': finite(value[0]), 'intervals': value[1]}
                       for level, value in levels.items()}
                for kind, levels in judged.coverage.items()}
    return {'coverage': coverage,
            'mean_log_density': {kind: finite(value)
                                 for kind, value in judged.mean_log_density.items()}}


def distribution_label(distribution: str) -> str:
    """Return a short name of a noise distribution (``'student_t (nu 4.93)'`` for a t)."""
    dof = student_t_dof(distribution)
    return distribution if dof is None else f'{STUDENT_T} (nu {dof:.3g})'


def result_to_dict(result: CalibrationResult) -> Dict[str, Any]:
    """Return a JSON-serialisable summary of a calibration result."""
    fit = result.fit
    low, high = fit.interval(0.95)
    held = result.heldout

    def finite(value: float) -> Optional[float]:
        value = float(value)
        return value if math.isfinite(value) else None

    summary = {
        'model': result.model,
        'distribution': fit.distribution,
        'node_distribution': result.distribution,
        'alphas': [0.0 if b else float(a) for a, b in zip(fit.alphas, fit.at_bound)],
        'ci95_low': [finite(x) for x in low],
        'ci95_high': [finite(x) for x in high],
        'se_log': [finite(x) for x in fit.standard_errors('hessian')],
        'se_log_sandwich': [finite(x) for x in fit.standard_errors('sandwich')],
        'at_bound': [bool(b) for b in fit.at_bound],
        'intervals_cut': result.intervals_cut,
        'intervals_used': result.intervals_used,
        'dropped': result.dropped,
        'notes': result.notes,
        'kinds': result.kind_counts,
        'outlier_fraction': fit.outlier_fraction,
        'outliers': int(np.count_nonzero(fit.outliers)),
        'log_likelihood_per_interval': fit.model_log_likelihood / max(fit.n_intervals, 1),
        'nav2_log_likelihood_per_interval': result.nav2_log_likelihood /
        max(fit.n_intervals, 1),
        'fit_seconds': fit.seconds,
        'corrections': result.corrections,
        'time_offset_estimate': [finite(x) for x in result.time_offset_estimate],
        'reference_jitter': result.reference_jitter,
        'systematic': {name: {'value': finite(getattr(result.systematic, name).value),
                              'stderr': finite(getattr(result.systematic, name).stderr)}
                       for name in ('translation_scale', 'rotation_scale', 'heading_offset',
                                    'lever_arm_x', 'lever_arm_y')},
        'warnings': result.warnings,
        'settings': dict(vars(result.settings)),
        'written_alphas': [float(a) for a in result.alphas],
        'robot_corrections': result.robot_corrections,
        'robot_estimates': {name: {'value': finite(e.value), 'stderr': finite(e.stderr)}
                            for name, e in result.robot_estimates.items()},
    }
    found = result.rotation_center
    if found is not None:
        summary['rotation_center'] = {'offset': found.offset, 'best': found.best,
                                      'heldout_gain': finite(found.gain),
                                      'heldout_gain_se': finite(found.se),
                                      'profile': [[c, finite(v)] for c, v in found.profile]}
    stage = result.pose
    if stage is not None:
        summary['pose_space'] = {
            'alphas': [float(a) for a in stage.fit.alphas],
            'se_log': [finite(x) for x in stage.fit.se_log],
            'reference_noise': {'position': stage.fit.noise.position,
                                'heading': stage.fit.noise.heading,
                                'method': stage.fit.noise.method},
            'outlier_fraction': stage.fit.outlier_fraction,
            'intervals': stage.fit.n_intervals,
            'excluded': stage.excluded,
            'heldout': {name: _judgement_dict(judged, finite)
                        for name, judged in (('fitted', stage.heldout), ('nav2', stage.nav2),
                                             ('subset', stage.subset))},
        }
        if stage.heavy_tails is not None:
            summary['pose_space']['heavy_tails'] = {
                'dof': finite(stage.heavy_tails.dof), 'scale': finite(stage.heavy_tails.scale),
                **_judgement_dict(stage.heavy_tails, finite)}
    if held is not None:
        summary['heldout'] = {
            'folds': held.folds,
            'mean_log_likelihood': float(np.mean(held.log_likelihood)),
            'nav2_mean_log_likelihood': float(np.mean(held.nav2_log_likelihood)),
            'coverage': {name: {kind: {str(level): {'fraction': finite(value[0]),
                                                    'intervals': value[1]}
                                       for level, value in levels.items()}
                                for kind, levels in table.items()}
                         for name, table in held.coverage.items()},
        }
    return summary


def plot_calibration(results: Sequence[CalibrationResult], path: str) -> None:
    """
    Write the calibration plot (PNG): per result, predicted spread against observed error.

    One row per result: three panels (one per error variable) with each held-out interval's
    predicted standard deviation against its absolute error (log-log; the fitted alphas and, in
    grey, Nav2's defaults) and the RMS error in bins of predicted spread, which lies on the
    diagonal for a calibrated model; a fourth panel with the held-out coverage of the 50/90/99 %
    regions by kind of motion. Needs matplotlib.
    """
    try:
        import matplotlib
        matplotlib.use('Agg')
        from matplotlib import pyplot
    except ImportError as exc:
        raise InputError(f'the plot needs matplotlib ({exc})') from None
    figure, axes = pyplot.subplots(len(results), 4, figsize=(17, 4.2 * len(results)),
                                   squeeze=False)
    for row, result in zip(axes, results):
        held = result.heldout
        names = ERROR_NAMES[result.model]
        for k in range(3):
            ax = row[k]
            spread, error = held.spread[:, k], np.abs(held.errors[:, k])
            nav2 = held.nav2_spread[:, k]
            keep = (spread > 0) & np.isfinite(spread)
            floor = max(float(np.min(spread[keep])) if np.any(keep) else 1e-12, 1e-12)
            shown = np.maximum(error, floor * 1e-2)
            ax.loglog(nav2[keep], shown[keep], '.', color='0.75', ms=2,
                      label=f'Nav2 defaults ({NAV2_DEFAULT_ALPHA})')
            ax.loglog(spread[keep], shown[keep], '.', color='tab:blue', ms=2, alpha=0.5,
                      label='fitted (held-out)')
            if np.count_nonzero(keep) >= 20:
                edges = np.quantile(spread[keep], np.linspace(0, 1, 11))
                centres, rms = [], []
                for low, high in itertools.pairwise(edges):
                    inside = keep & (spread >= low) & (spread <= high)
                    if np.count_nonzero(inside) >= 5:
                        centres.append(float(np.sqrt(low * high)) if low > 0 else high)
                        rms.append(float(np.sqrt(np.mean(np.square(held.errors[inside, k])))))
                ax.loglog(centres, rms, 'o-', color='tab:red', label='RMS error per bin')
            span = np.array([min(floor, np.min(shown[keep])) if np.any(keep) else floor,
                             max(np.max(spread[keep]) if np.any(keep) else 1.0,
                                 np.max(shown[keep]) if np.any(keep) else 1.0)])
            ax.loglog(span, span, 'k--', lw=1, label='error = predicted sd')
            ax.set_xlabel(f'predicted sd of {names[k]}')
            ax.set_ylabel(f'|error| of {names[k]}')
            ax.set_title(f'{result.model} / {result.fit.distribution}: {names[k]}', fontsize=10)
            if k == 0:
                ax.legend(fontsize=7, loc='upper left')
        ax = row[3]
        levels = result.settings.levels
        kinds = [kind for kind in KINDS + ('all',)
                 if held.coverage['fitted'][kind][levels[0]][1] > 0]
        width = 0.8 / (2 * len(levels))
        for i, level in enumerate(levels):
            for j, (name, colour) in enumerate((('fitted', 'tab:blue'), ('nav2', '0.6'))):
                values = [held.coverage[name][kind][level][0] for kind in kinds]
                offset = (2 * i + j) * width - 0.4 + width / 2
                ax.bar(np.arange(len(kinds)) + offset, values, width, color=colour,
                       alpha=0.45 + 0.25 * i, label=f'{name} {int(100 * level)}%')
            ax.axhline(level, color='k', lw=0.8, ls=':')
        ax.set_xticks(np.arange(len(kinds)))
        ax.set_xticklabels([f'{kind}\n(n={held.coverage["fitted"][kind][levels[0]][1]})'
                            for kind in kinds])
        ax.set_ylim(0, 1.05)
        ax.set_ylabel('held-out fraction of truths inside the region')
        ax.set_title('coverage of the 50/90/99% regions (dotted: nominal)', fontsize=10)
        ax.legend(fontsize=6, ncol=3, loc='lower right')
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    pyplot.close(figure)
