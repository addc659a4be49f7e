#!/usr/bin/env python3
"""
Compare refinements of the odometry model for turning in place (issue 16, item 5) on CARMEN logs.

The book's odometry model moves a particle by ``trans_hat`` along ``theta + rot1_hat``: turning
in place (``trans ~ 0``, ``rot1 = 0``) spreads the cloud along the heading only. Forms:

- ``book``: Table 5.6;
- ``centre``: the node's option ``odometry.rotation_center_offset`` ``c``: the heading error
  turns about the point ``c`` ahead (:mod:`motion_model_ros.core.odometry_model`), ``c``
  fitted by profile likelihood on every interval (:mod:`motion_model_ros.calibration.
  rotation_center`; one parameter fitted on the judged intervals, the alphas refitted per
  fold);
- ``lateral`` (measured only, not a node option: its pose density has no closed form): a
  position error across the direction of travel of variance ``alpha5 (rot1^2 + rot2^2)``
  (m^2/rad^2), pose-space covariance ``alpha5 (rot1^2 + rot2^2) n n^T``,
  ``n = (-sin rot1, cos rot1, 0)``;
- ``isotropic`` (measured only, no new parameter): below ``min_translation`` the alpha4 term
  of the translation error goes in every direction, ``alpha4 (rot1^2 + rot2^2) (t t^T + n n^T)``
  (``t`` the direction of travel), as a rotation in place whose translation error has a uniform
  direction would (closed-form in 2-D, not built).

Each is fitted in pose space with the reference noise (:func:`motion_model_ros.calibration.
pose.pose_stage`, blocked 5-fold, every keyframe interval, the keyframe calibration's
corrections applied) and judged held out, normal and Student-t.

Usage: ``PYTHONPATH=$PWD python3 scripts/compare_turning.py [--data DIR]``
"""

import argparse
from pathlib import Path
import sys

import numpy as np

from motion_model_ros import calibration as cal
from motion_model_ros.calibration import judge as ev
from motion_model_ros.calibration import robot
from motion_model_ros.calibration.keyframes import calibrate_keyframes, correct_poses
from motion_model_ros.calibration.logs import read_carmen
from motion_model_ros.calibration.pose import odometry_pose_problem, pose_stage
from motion_model_ros.calibration.pose import PoseProblem
from motion_model_ros.calibration.rotation_center import (fit_rotation_center, node_log_density,
                                                          paired_gain)
from motion_model_ros.core.odometry_model import (odometry_deltas,
                                                  rotation_noise_magnitude)

LOGS = (('ACES', 'carmen_corrected/aces-corrected.log.gz'),
        ('CSAIL', 'carmen_corrected/csail-corrected.log.gz'),
        ('Freiburg 079', 'carmen_corrected/freiburg-079-corrected.log.gz'))


def lateral_basis(u: np.ndarray, settings):
    """
    Return the pose covariance of a unit lateral error per interval, and its translations.

    ``(rot1^2 + rot2^2) n n^T`` with ``n`` the unit vector across the direction of travel
    (the rotation magnitudes as the book's model folds them); the translations (m).
    """
    rot1, trans, rot2 = odometry_deltas(u[:, 0], u[:, 1], settings.min_translation)
    size = (np.square(rotation_noise_magnitude(rot1, settings.fold_reverse))
            + np.square(rotation_noise_magnitude(rot2, settings.fold_reverse)))
    normal = np.stack([-np.sin(rot1), np.cos(rot1), np.zeros_like(rot1)], axis=1)
    return size[:, None, None] * normal[:, :, None] * normal[:, None, :], trans


def lateral_problem(problem: PoseProblem, u: np.ndarray, settings) -> PoseProblem:
    """Return ``problem`` with the lateral term as a fifth alpha (before the noise terms)."""
    term, _ = lateral_basis(u, settings)
    basis = np.concatenate([problem.basis[:, :4], term[:, None], problem.basis[:, 4:]], axis=1)
    return PoseProblem('odometry', problem.observed, problem.mean, basis)


def isotropic_problem(problem: PoseProblem, u: np.ndarray, settings) -> PoseProblem:
    """Return ``problem`` with the in-place translation error of alpha4 also across (no alpha)."""
    across, trans = lateral_basis(u, settings)
    basis = problem.basis.copy()
    in_place = trans < settings.min_translation
    basis[in_place, 3] += across[in_place]
    return PoseProblem('odometry', problem.observed, problem.mean, basis)


def main() -> int:
    """Print one Markdown row per log, form and kind."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    parser.add_argument('--data', type=Path, default=Path(__file__).resolve().parents[1].parent
                        / 'shared' / 'data')
    args = parser.parse_args()
    settings = cal.CalibrationSettings()
    notes = []
    print('| log | form | c (m) or alpha5 | kind (n) | held-out 50/90/99 normal | '
          'log-lik. normal | 50/90/99 t | log-lik. t |')
    print('|---|---|---|---|---|---|---|---|')
    for name, relative in LOGS:
        log = read_carmen(args.data / relative)
        result = calibrate_keyframes(log, settings)
        u = np.stack([log.odom_start, log.odom_end], axis=1)
        if result.robot_corrections:
            delta = robot.apply_odometry_corrections(cal.se2_relative(u[:, 0], u[:, 1]),
                                                     result.robot_corrections)
            u = np.stack([u[:, 0], cal.se2_compose(u[:, 0], delta)], axis=1)
        lever = (result.corrections.get('lever_arm_x', 0.0),
                 result.corrections.get('lever_arm_y', 0.0))
        heading = result.corrections.get('heading_offset', 0.0)
        book = odometry_pose_problem(u, correct_poses(log.reference_start, heading, lever),
                                     correct_poses(log.reference_end, heading, lever),
                                     settings.min_translation, settings.fold_reverse)
        durations = np.where(log.durations > 0, log.durations, 1.0)
        kinds = ev.odometry_kinds(u, durations, settings.still_speed, settings.still_turn_rate,
                                  settings.turn_radius)
        every = np.ones(len(book), bool)
        options = dict(robust=settings.robust, folds=settings.folds,
                       block_length=settings.block_length, seed=settings.seed)
        book_stage = pose_stage(book, kinds, every, {}, **options)
        x_prev = correct_poses(log.reference_start, heading, lever)
        x_t = correct_poses(log.reference_end, heading, lever)
        centre = fit_rotation_center(u, x_prev, x_t, kinds, every, {}, book_stage,
                                     min_translation=settings.min_translation,
                                     fold_reverse=settings.fold_reverse, **options)
        turning = kinds == ev.JUDGE_KINDS.index('turning')
        gain, se = paired_gain(node_log_density(centre.stage)[turning],
                               node_log_density(book_stage)[turning], settings.block_length)
        notes.append(f"{name}: c {centre.best:+.3f} m; held-out gain (the node's "
                     f'distribution, {centre.stage.distribution}) {centre.gain:+.4f} +- '
                     f'{centre.se:.4f} per interval, {gain:+.4f} +- {se:.4f} per turning '
                     f'interval; {"kept" if centre.offset else "not kept (< 2 se)"}')
        forms = (('book', book_stage), ('centre', centre.stage),
                 ('lateral', pose_stage(lateral_problem(book, u, settings), kinds, every, {},
                                        **options)),
                 ('isotropic', pose_stage(isotropic_problem(book, u, settings), kinds, every,
                                          {}, **options)))
        for form, stage in forms:
            alpha5 = (f'{stage.fit.alphas[4]:.3g}' if stage.fit.alphas.shape[0] == 5 else
                      f'{centre.best:+.3f}' if form == 'centre' else '-')
            for kind in ev.JUDGE_KINDS + ('all',):
                count = stage.heldout.coverage[kind][0.5][1]
                if count < 5:
                    continue
                cells = '/'.join(f'{100 * stage.heldout.coverage[kind][lv][0]:.0f}'
                                 for lv in ev.JUDGE_LEVELS)
                tails = '/'.join(f'{100 * stage.heavy_tails.coverage[kind][lv][0]:.0f}'
                                 for lv in ev.JUDGE_LEVELS)
                print(f'| {name} | {form} | {alpha5} | {kind} ({count}) | {cells} | '
                      f'{stage.heldout.mean_log_density[kind]:.3f} | {tails} | '
                      f'{stage.heavy_tails.mean_log_density[kind]:.3f} |', flush=True)
    print()
    for note in notes:
        print(f'- {note}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
