#!/usr/bin/env python3
"""
Why MRCLAM's standing-still intervals are under-covered, and what a noise at rest would give.

For each robot of MRCLAM dataset 6 the calibration runs with its defaults on the first half
(:func:`evaluate_real_logs.evaluate_mrclam`); the held-out half's intervals of kind ``still``
are split by what the robot was doing, from the commands and the fit's ``cmd_vel_timeout``:

- ``dropout``: no command row for longer than the node's 0.5 s timeout after a motion command
  (the logger lost rows; the robot drove on: :mod:`motion_model_ros.calibration.command_gaps`);
- ``slow``: a motion command below the still thresholds (``still_speed`` m/s and
  ``still_turn_rate`` rad/s), which the node applies;
- ``stopping``: a zero command, less than ``--stopping`` s after the last motion command
  stopped being in force (the robot decelerates: the latency is corrected, not the ramp);
- ``rest``: later.

It prints, per cause, the reference's motion against the fitted reference noise and against
the Vicon's own noise at rest (its poses before the first command, in the fit half), and the
held-out coverage, with the node's 0.5 s timeout and with the derived one; ``--figure`` plots
the reference's motion of every still interval against the time since the last motion
command, beside the noise levels.

Then it prototypes a noise at rest that the node would apply (not a node option): an interval
with a rest part (fraction ``f`` of the update without a command in force) gets the covariance
``f q(s) diag(1, 1, k)`` added in its start frame, ``s`` (s) the time since the last motion
command stopped being in force at the interval's middle; ``constant``: ``q`` and ``k`` fixed
(a diffusion at rest, like the stationary model's); ``decay``: ``q(s) = q0 exp(-s / T)`` (the
robot settles after a stop). Their parameters are fitted by maximum likelihood on the fit
half's intervals with a rest part, the node's distribution, alphas and reference noise fixed;
the held-out half is judged with them. A third variant replaces the fitted reference noise
(which, 17-30 times the Vicon's at rest, stands for the model's misfit while moving) by the
Vicon's at rest and gives the node that misfit as a diffusion while moving (two more variances,
per update in proportion to its moving part, fitted with the alphas on the fully moving
intervals), plus the decay at rest (:func:`diffusion_model`).

Usage: ``PYTHONPATH=$PWD python3 scripts/measure_rest.py [--data DIR] [--figure PNG]``
"""

import argparse
from dataclasses import replace
import math
from pathlib import Path
import sys

import numpy as np
from scipy import optimize

import evaluate_real_logs as er  # beside this script (sys.path[0])
from motion_model_ros import calibration as cal
from motion_model_ros.calibration import judge as ev
from motion_model_ros.calibration.pose import (
    _fit_student, _mahalanobis, _student_scale, fit_pose, PoseProblem)
from motion_model_ros.calibration.settings import NODE_CMD_VEL_TIMEOUT
from motion_model_ros.calibration.se2 import se2_relative
from motion_model_ros.params import STUDENT_T_DOF_RANGE

CAUSES = ('dropout', 'slow', 'stopping', 'rest')


def time_since_motion(commands: cal.VelocityStream, timeout: float,
                      times: np.ndarray) -> np.ndarray:
    """Time (s) since the last nonzero command stopped being in force at ``times`` (0: it is)."""
    stamps = commands.stamps
    nonzero = np.flatnonzero(np.any(commands.velocities != 0.0, axis=1))
    following = np.append(stamps[1:], np.inf)[nonzero]
    force_end = np.minimum(following, stamps[nonzero] + timeout)
    last = np.searchsorted(stamps[nonzero], times, side='right') - 1
    since = times - force_end[np.maximum(last, 0)]
    since[last < 0] = np.inf
    return np.maximum(since, 0.0)


def still_causes(half: dict, commands: cal.VelocityStream, stopping: float,
                 default_timeout: float, dt: float) -> np.ndarray:
    """Cause index into :data:`CAUSES` of each interval (meaningful for kind ``still``)."""
    start = half['start']
    any_piece = np.sum(half['durations'], axis=1) > 0.0
    # the node's default would have no command in force, yet the last row was a motion
    stamps = commands.stamps
    last = np.searchsorted(stamps, start + 0.5 * dt, side='right') - 1
    age = start + 0.5 * dt - stamps[np.maximum(last, 0)]
    moving_row = np.any(commands.velocities[np.maximum(last, 0)] != 0.0, axis=1)
    dropout = moving_row & (age > default_timeout)
    since = time_since_motion(commands, default_timeout, start + 0.5 * dt)
    return np.select([dropout, any_piece, since < stopping], [0, 1, 2], 3)


def vicon_rest_noise(commands: cal.VelocityStream, reference: cal.PoseStream,
                     dt: float) -> tuple:
    """Robust per-axis position (m), heading (rad) spread of dt-apart poses before any command."""
    before = reference.stamps < commands.stamps[0]
    t, poses = reference.stamps[before], reference.poses[before]
    ends = np.arange(t[0] + dt, t[-1], dt)
    a, _ = cal.interpolate_poses(cal.PoseStream(t, poses), ends - dt, 1.0)
    b, _ = cal.interpolate_poses(cal.PoseStream(t, poses), ends, 1.0)
    moved = se2_relative(a, b)
    scale = 1.4826 * np.median(np.abs(moved), axis=0)
    return float(np.mean(scale[:2])), float(scale[2]), float(t[-1] - t[0])


def rest_terms(half: dict, commands, timeout: float, dt: float):
    """Return ``(rest fraction f, time since motion s)`` of each interval of ``half``."""
    fraction = np.clip(1.0 - np.sum(half['durations'], axis=1) / dt, 0.0, 1.0)
    fraction[fraction < 1e-6] = 0.0  # the pieces' stamp rounding
    return fraction, time_since_motion(commands, timeout, half['start'] + 0.5 * dt)


def rest_covariance(fraction, since, form: str, x: np.ndarray) -> np.ndarray:
    """Return the prototype's added covariance ``f q(s) diag(1, 1, k)`` (``x`` log-parameters)."""
    q, k = math.exp(x[0]), math.exp(x[1])
    scale = fraction * (q if form == 'constant' else q * np.exp(-since / math.exp(x[2])))
    return scale[:, None, None] * np.diag([1.0, 1.0, k])


def judged(half, alphas, noise, dof, extra=None):
    """Judge a half with the node's alphas, reference noise and distribution."""
    problem = half['problem']
    covariance = problem.covariance(alphas, noise)
    if extra is not None:
        covariance = covariance + extra
    return ev.judge(problem.observed, problem.mean, covariance, half['kinds'], None, dof=dof)


def fit_rest(half, alphas, noise, dof, fraction, since, form: str) -> np.ndarray:
    """Maximum-likelihood log-parameters of the noise at rest on ``half`` (its rest parts)."""
    rest = fraction > 0.0
    problem = half['problem'].subset(rest)
    base = problem.covariance(alphas, noise)

    def negative(x: np.ndarray) -> float:
        covariance = base + rest_covariance(fraction[rest], since[rest], form, x)
        _, log_p = (ev.gaussian_judge(problem.observed, problem.mean, covariance) if dof is None
                    else ev.student_judge(problem.observed, problem.mean, covariance, dof))
        value = -float(np.sum(log_p))
        return value if math.isfinite(value) else 1e300

    start = [math.log(1e-6), math.log(10.0)] + ([math.log(0.3)] if form == 'decay' else [])
    return optimize.minimize(negative, start, method='Nelder-Mead',
                             options={'xatol': 1e-4, 'fatol': 1e-6, 'maxiter': 2000}).x


def diffusion_problem(half: dict, fraction: np.ndarray) -> PoseProblem:
    """
    Return the half's pose problem with two more "alphas": a diffusion while moving.

    Covariance ``sum alpha_j M_j + (1 - f) (d_p diag(1, 1, 0) + d_theta diag(0, 0, 1)) + R``:
    a per-update noise the node would add in proportion to the update's moving part.
    """
    problem = half['problem']
    moving = (1.0 - fraction)[:, None, None]
    extra = np.stack([moving * np.diag([1.0, 1.0, 0.0]), moving * np.diag([0.0, 0.0, 1.0])],
                     axis=1)
    p = problem.n_alphas
    basis = np.concatenate([problem.basis[:, :p], extra, problem.basis[:, p:]], axis=1)
    return PoseProblem(problem.model, problem.observed, problem.mean, basis)


def diffusion_model(fit_half, held, commands, timeout, dt, vicon, alphas, t_chosen: bool):
    """
    Fit the node model "Vicon noise, diffusion while moving, decay at rest" on the fit half.

    1. alphas and the moving diffusion by maximum likelihood (normal) on the fully moving
       intervals, the reference noise fixed to the Vicon's at rest;
    2. the decay at rest (``decay`` form of :func:`rest_covariance`) on the intervals with a
       rest part, those fixed;
    3. if the calibration chose a t: its ``(nu, s)`` by ML on every interval with that
       covariance fixed, every model variance times ``s nu / (nu - 2)`` (as
       :func:`~motion_model_ros.calibration.pose.choose_distribution`).

    Returns ``(held-out half with its problem, alphas (8,), decay log-parameters, rest
    covariance factor, dof)``.
    """
    f_fit, s_fit = rest_terms(fit_half, commands, timeout, dt)
    f_held, s_held = rest_terms(held, commands, timeout, dt)
    train = dict(fit_half, problem=diffusion_problem(fit_half, f_fit))
    moving = train['problem'].subset(f_fit == 0.0)
    fit = fit_pose(moving, starts=[np.concatenate([alphas, [1e-7, 1e-5]])], fixed_noise=vicon,
                   uncertainty=False)
    values = np.asarray(fit.alphas)
    x = fit_rest(train, values, vicon, None, f_fit, s_fit, 'decay')
    factor, dof = 1.0, None
    if t_chosen:
        problem = train['problem']
        covariance = (problem.covariance(values, vicon)
                      + rest_covariance(f_fit, s_fit, 'decay', x))
        d2, logdet = _mahalanobis(problem.residual, covariance)  # the ridge added there
        dof, scale = _fit_student(d2, logdet)
        if not STUDENT_T_DOF_RANGE[0] <= dof <= STUDENT_T_DOF_RANGE[1]:  # as choose_distribution
            dof = min(max(dof, STUDENT_T_DOF_RANGE[0]), STUDENT_T_DOF_RANGE[1])
            scale = _student_scale(d2, logdet, dof)[1]
        factor = scale * dof / (dof - 2.0)
    return (dict(held, problem=diffusion_problem(held, f_held)), values * factor, x, factor,
            dof, (f_held, s_held))


def cells(judgement, kind: str) -> str:
    """Coverage of the 50/90/99 % regions and the mean log-likelihood of one kind."""
    count = judgement.coverage[kind][0.5][1]
    cover = '/'.join(f'{100 * judgement.coverage[kind][lv][0]:.0f}' for lv in ev.JUDGE_LEVELS)
    return f'({count}) {cover}, {judgement.mean_log_density[kind]:.2f}'


def diagnose(robot: int, path: Path, stopping: float, plot_axes=None) -> None:
    """Print one robot's tables (and draw its panels)."""
    settings = cal.CalibrationSettings()
    dt = 1.0 / settings.update_rate
    default = NODE_CMD_VEL_TIMEOUT
    old = er.evaluate_mrclam(path, replace(settings, cmd_vel_timeout=default))
    new = er.evaluate_mrclam(path, settings)
    commands, reference = old['commands'], old['reference']
    timeout = new['result'].settings.cmd_vel_timeout
    sp, sh, span = vicon_rest_noise(commands, reference, dt)
    noise = old['noise']
    print(f'\n### MRCLAM robot {robot}\n')
    print(f'- fitted reference noise (0.5 s timeout) {noise}; per interval (relative motion of '
          f'two poses) {math.sqrt(2) * noise.position * 1000:.2f} mm per axis, '
          f'{math.sqrt(2) * noise.heading * 1000:.2f} mrad')
    print(f'- Vicon at rest ({span:.1f} s before the first command, {dt:g} s apart): '
          f'{sp * 1000:.3f} mm per axis, {sh * 1000:.3f} mrad per interval (robust spread)')
    print(f"- derived cmd_vel_timeout {timeout:g} s: {new['result'].derived['cmd_vel_timeout']}")
    print('\n| timeout | cause | n | chord median / p90 (mm) | turn median / p90 (mrad) | '
          '50/90/99 % covered | log-lik. fitted / Nav2 |')
    print('|---|---|---|---|---|---|---|')
    for label, outcome in (('0.5 s', old), (f'{timeout:g} s', new)):
        cause = still_causes(outcome, commands, stopping, default, dt)
        d2 = outcome['fitted']['convolved'].d2
        log_fitted = outcome['fitted']['convolved'].log_density
        log_nav2 = outcome['nav2']['convolved'].log_density
        limits = [ev.region_limit(lv, outcome['dof']) for lv in ev.JUDGE_LEVELS]
        observed = outcome['problem'].observed
        chord = np.hypot(observed[:, 0], observed[:, 1]) * 1000
        turn = np.abs(observed[:, 2]) * 1000
        still = outcome['kinds'] == ev.JUDGE_KINDS.index('still')
        for index, name in enumerate(CAUSES):
            chosen = still & (cause == index)
            if not np.any(chosen):
                continue
            covered = '/'.join(f'{100 * np.mean(d2[chosen] <= lim):.0f}' for lim in limits)
            print(f'| {label} | {name} | {np.count_nonzero(chosen)} | '
                  f'{np.median(chord[chosen]):.2f} / {np.percentile(chord[chosen], 90):.2f} | '
                  f'{np.median(turn[chosen]):.2f} / {np.percentile(turn[chosen], 90):.2f} | '
                  f'{covered} | {np.mean(log_fitted[chosen]):.2f} / '
                  f'{np.mean(log_nav2[chosen]):.2f} |')
        if plot_axes is not None and label == '0.5 s':
            since = time_since_motion(commands, default, outcome['start'] + 0.5 * dt)
            for ax, values, level, vicon, unit in (
                    (plot_axes[0], chord, math.sqrt(2) * noise.position * 1177.4, sp * 1177.4,
                     'chord (mm)'),
                    (plot_axes[1], turn, math.sqrt(2) * noise.heading * 674.5, sh * 674.5,
                     '|turn| (mrad)')):
                for index, name in enumerate(CAUSES):
                    chosen = still & (cause == index)
                    shown = np.where(cause[chosen] == 0, 1.2, since[chosen])
                    ax.scatter(np.minimum(shown, 1.2), np.maximum(values[chosen], 1e-3),
                               s=12, label=f'{name} ({np.count_nonzero(chosen)})')
                ax.axhline(level, color='k', linestyle='--',
                           label='median under the fitted reference noise')
                ax.axhline(vicon, color='grey', linestyle=':',
                           label='median of the Vicon at rest')
                ax.set_yscale('log')
                ax.set_xlabel('time since the last motion command (s; dropouts at 1.2)')
                ax.set_ylabel(unit)
                ax.set_title(f'robot {robot}: held-out still intervals, 0.5 s timeout')
            plot_axes[0].legend(fontsize=7)
    # the prototype noise at rest, on the derived timeout
    result = new['result']
    alphas, ref_noise, dof = result.alphas, new['noise'], new['dof']
    fit_half = new['fit_half']()
    f_fit, s_fit = rest_terms(fit_half, commands, timeout, dt)
    f_held, s_held = rest_terms(new, commands, timeout, dt)
    rows = [('none (the node today)', judged(new, alphas, ref_noise, dof), '')]
    for form in ('constant', 'decay'):
        x = fit_rest(fit_half, alphas, ref_noise, dof, f_fit, s_fit, form)
        extra = rest_covariance(f_held, s_held, form, x)
        q, k = math.exp(x[0]), math.exp(x[1])
        text = (f'sqrt(q) {math.sqrt(q) * 1000:.2f} mm, sqrt(k q) {math.sqrt(k * q) * 1000:.2f}'
                f' mrad' + (f', T {math.exp(x[2]):.2f} s' if form == 'decay' else ''))
        rows.append((form, judged(new, alphas, ref_noise, dof, extra), text))
    vicon = ev.ReferenceNoise(sp / math.sqrt(2.0), sh / math.sqrt(2.0), 'the Vicon at rest')
    honest, values, x, factor, t_dof, (f_h, s_h) = diffusion_model(
        fit_half, new, commands, timeout, dt, vicon, alphas, dof is not None)
    extra = factor * rest_covariance(f_h, s_h, 'decay', x)
    rows.append(('Vicon noise + moving diffusion + decay at rest',
                 judged(honest, values, vicon, t_dof, extra),
                 f'alphas {", ".join(f"{a:.3g}" for a in values[:6])}; moving diffusion '
                 f'{math.sqrt(values[6]) * 1000:.2f} mm, {math.sqrt(values[7]) * 1000:.2f} mrad;'
                 f' at a stop {math.sqrt(factor) * math.exp(x[0] / 2) * 1000:.2f} mm, '
                 f'{math.sqrt(factor) * math.exp((x[0] + x[1]) / 2) * 1000:.2f} mrad, T '
                 f'{math.exp(x[2]):.2f} s' + (f'; nu {t_dof:.3g}' if t_dof else '')))
    rows.append(('the same, without the decay', judged(honest, values, vicon, t_dof), ''))
    print(f"\nNoise at rest (prototype; fitted on the fit half's {np.count_nonzero(f_fit > 0)} "
          f'intervals with a rest part; judged on the held-out half, timeout {timeout:g} s):\n')
    print('| form | fitted | still (n): 50/90/99, log-lik. | mixed | driving | all |')
    print('|---|---|---|---|---|---|')
    for name, judgement, text in rows:
        print(f'| {name} | {text} | ' + ' | '.join(cells(judgement, kind) for kind in
                                                   ('still', 'mixed', 'driving', 'all')) + ' |',
              flush=True)


def main() -> int:
    """Diagnose both robots; optionally save the figure."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    parser.add_argument('--data', type=Path, default=Path(__file__).resolve().parents[1].parent
                        / 'shared' / 'data')
    parser.add_argument('--stopping', type=float, default=0.4,
                        help='s after the last motion command that count as stopping')
    parser.add_argument('--figure', help='PNG of the still intervals (needs matplotlib)')
    parser.add_argument('--robots', type=int, nargs='+', default=[1, 2], choices=(1, 2))
    args = parser.parse_args()
    axes = None
    if args.figure:
        import matplotlib
        matplotlib.use('Agg')
        import matplotlib.pyplot as plt
        figure, axes = plt.subplots(2, 2, figsize=(12, 9), squeeze=False)
    for robot in args.robots:
        path = args.data / 'utias_mrclam_dataset6' / f'Robot{robot}_Odometry.dat'
        diagnose(robot, path, args.stopping, None if axes is None else axes[robot - 1])
    if args.figure:
        figure.tight_layout()
        figure.savefig(args.figure, dpi=110)
        print(f'\nwrote {args.figure}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
