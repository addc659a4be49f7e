#!/usr/bin/env python3
"""
Compare models of a SLAM reference's own noise on the CARMEN logs (issue 16; measured, not built).

The calibration convolves every interval with one reference noise (``sigma_p``, ``sigma_theta``
per pose, independent at both ends: :func:`motion_model_ros.calibration.judge.
reference_covariance`). A SLAM reference's errors at two keyframes are correlated, so its
relative error may depend on the motion between them. Forms, each fitted with the alphas by
maximum likelihood (normal) on the first half of the keyframe intervals and judged on the
second, with the keyframe calibration's corrections applied:

- ``one``: the calibration's one reference noise;
- ``growing``: plus a part proportional to the odometry's motion ``d = |trans| + 0.3 m |rot|``
  (a random walk of the scan matching's error: variance ``d k``);
- ``at rest``: a reference noise of its own for the intervals the odometry calls still (the
  judge's ``still`` kind), one for the others.

The judged half is reported under the normal and under a Student-t whose ``nu`` and factor are
fitted on the first half's in-sample residuals (the calibration fits them under cross-validation;
this is the same form, not its exact numbers): coverage of the 50/90/99 % regions and mean
log-likelihood per kind.

Usage: ``PYTHONPATH=$PWD python3 scripts/compare_reference_noise.py [--data DIR]``
"""

import argparse
import math
from pathlib import Path
import sys

import numpy as np
from scipy import optimize, stats

from motion_model_ros import calibration as cal
from motion_model_ros.calibration import judge as ev
from motion_model_ros.calibration import robot
from motion_model_ros.calibration.keyframes import calibrate_keyframes, correct_poses
from motion_model_ros.calibration.logs import read_carmen
from motion_model_ros.calibration.pose import (_fit_student, _mahalanobis,
                                               _student_log_density, odometry_pose_problem)

LOGS = (('ACES', 'carmen_corrected/aces-corrected.log.gz'),
        ('CSAIL', 'carmen_corrected/csail-corrected.log.gz'),
        ('Freiburg 079', 'carmen_corrected/freiburg-079-corrected.log.gz'))
#: Metres of motion per radian of turn in ``growing``'s motion measure.
TURN_LENGTH = 0.3


def half_problem(part, result, settings: cal.CalibrationSettings):
    """Return the pose problem, the judge's kinds and the odometry's motions of ``part``."""
    u = np.stack([part.odom_start, part.odom_end], axis=1)
    if result.robot_corrections:  # the node scales its odometry input as the fit did
        delta = robot.apply_odometry_corrections(cal.se2_relative(u[:, 0], u[:, 1]),
                                                 result.robot_corrections)
        u = np.stack([u[:, 0], cal.se2_compose(u[:, 0], delta)], axis=1)
    corrections = result.corrections
    lever = (corrections.get('lever_arm_x', 0.0), corrections.get('lever_arm_y', 0.0))
    heading = corrections.get('heading_offset', 0.0)
    problem = odometry_pose_problem(
        u, correct_poses(part.reference_start, heading, lever),
        correct_poses(part.reference_end, heading, lever), settings.min_translation,
        settings.fold_reverse, result.robot_corrections.get('rotation_center_offset', 0.0))
    durations = np.where(part.durations > 0, part.durations, 1.0)
    kinds = ev.odometry_kinds(u, durations, settings.still_speed, settings.still_turn_rate,
                              settings.turn_radius)
    return problem, kinds, cal.se2_relative(u[:, 0], u[:, 1])


def basis_of(form: str, problem, kinds: np.ndarray, motion: np.ndarray) -> np.ndarray:
    """Return the ``(n, k, 3, 3)`` covariance basis of ``form`` (alphas, then reference terms)."""
    alphas, reference = problem.basis[:, :4], problem.basis[:, 4:]
    if form == 'one':
        return problem.basis
    if form == 'growing':
        distance = np.hypot(motion[:, 0], motion[:, 1]) + TURN_LENGTH * np.abs(motion[:, 2])
        return np.concatenate([problem.basis, distance[:, None, None, None] * reference], axis=1)
    rest = (kinds == ev.JUDGE_KINDS.index('still'))[:, None, None, None]
    return np.concatenate([alphas, np.where(rest, 0.0, reference), np.where(rest, reference, 0.0)],
                          axis=1)


def negative_log_likelihood(beta: np.ndarray, basis: np.ndarray, residual: np.ndarray):
    """Return the per-interval normal negative log-likelihood and Mahalanobis distance."""
    d2, logdet = _mahalanobis(residual, np.einsum('k,nkij->nij', beta, basis))
    return 0.5 * (d2 + logdet + 3.0 * math.log(2.0 * math.pi)), d2, logdet


def fit_beta(basis: np.ndarray, residual: np.ndarray, start: np.ndarray) -> np.ndarray:
    """Maximum-likelihood variances (L-BFGS-B in their logs, three starts)."""
    def objective(x: np.ndarray) -> float:
        return float(np.sum(negative_log_likelihood(np.exp(x), basis, residual)[0]))
    best = min((optimize.minimize(objective, np.log(start) + shift, method='L-BFGS-B',
                                  bounds=[(-32.0, 5.0)] * len(start))
                for shift in (0.0, -2.0, 2.0)), key=lambda found: found.fun)
    return np.exp(best.x)


def cells(d2: np.ndarray, log_density: np.ndarray, kinds: np.ndarray, inside) -> str:
    """Return ``kind (n) 50/90/99, log-lik.`` for every kind present."""
    parts = []
    for index, kind in enumerate(ev.JUDGE_KINDS):
        chosen = kinds == index
        if np.any(chosen):
            covered = '/'.join(f'{100 * np.mean(inside(d2[chosen], level)):.0f}'
                               for level in (0.5, 0.9, 0.99))
            parts.append(f'{kind} ({np.count_nonzero(chosen)}) {covered}, '
                         f'{np.mean(log_density[chosen]):.2f}')
    return '; '.join(parts)


def compare(name: str, path: Path, settings: cal.CalibrationSettings) -> None:
    """Print one log's rows."""
    log = read_carmen(path)
    half = len(log) // 2
    fit_part, judged_part = log.subset(np.arange(half)), log.subset(np.arange(half, len(log)))
    result = calibrate_keyframes(fit_part, settings)
    fit_problem, fit_kinds, fit_motion = half_problem(fit_part, result, settings)
    problem, kinds, motion = half_problem(judged_part, result, settings)
    alphas = np.maximum(np.asarray(result.pose.fit.alphas), 1e-6)
    one = fit_beta(fit_problem.basis, fit_problem.residual, np.append(alphas, [1e-4, 1e-4]))
    for form in ('one', 'growing', 'at rest'):
        fit_basis = basis_of(form, fit_problem, fit_kinds, fit_motion)
        start = {'one': one, 'growing': np.append(one, [1e-6, 1e-6]),
                 'at rest': np.append(one, 0.5 * one[4:])}[form]
        beta = one if form == 'one' else fit_beta(fit_basis, fit_problem.residual, start)
        train, fit_d2, fit_logdet = negative_log_likelihood(beta, fit_basis,
                                                            fit_problem.residual)
        nll, d2, logdet = negative_log_likelihood(beta, basis_of(form, problem, kinds, motion),
                                                  problem.residual)
        noise = [f'{v:.3g}' for v in np.sqrt(beta[4:]) * 1000.0]
        if form == 'at rest' and not np.any(fit_kinds == ev.JUDGE_KINDS.index('still')):
            noise[2:] = ['-', '-']  # no still interval to fit them: the start, not a fit
        print(f'| {name} | {form} | {", ".join(noise)} | '
              f'{-np.mean(train):.4f} | {-np.mean(nll):.3f} | '
              f'{cells(d2, -nll, kinds, lambda x, level: x <= stats.chi2.ppf(level, 3))} |')
        dof, scale = _fit_student(fit_d2, fit_logdet)
        t_density = _student_log_density(d2, logdet, dof, scale)

        def inside_t(x: np.ndarray, level: float, dof: float = dof,
                     scale: float = scale) -> np.ndarray:
            return x / (3.0 * scale) <= stats.f.ppf(level, 3, dof)  # d2 / (3 s) is F(3, nu)
        print(f'| {name} | {form}, t (nu {dof:.1f}) |  |  | {np.mean(t_density):.3f} | '
              f'{cells(d2, t_density, kinds, inside_t)} |')


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--data', type=Path, default=Path(__file__).resolve().parents[1].parent
                        / 'shared' / 'data')
    args = parser.parse_args()
    settings = cal.CalibrationSettings()
    print('| log | reference noise | fitted (mm, mrad: one / + growing per sqrt(m) / at rest) | '
          'fit half log-lik. | judged log-lik. | judged: kind (n) 50/90/99, log-lik. |')
    print('|---|---|---|---|---|---|')
    for name, relative in LOGS:
        compare(name, args.data / relative, settings)
    return 0


if __name__ == '__main__':
    sys.exit(main())
