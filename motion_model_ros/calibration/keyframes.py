"""
Calibration of the odometry model from pre-cut keyframe intervals (a SLAM log).

A keyframe log (:func:`.logs.read_carmen`) gives the reference
only at its keyframes, so the intervals are the keyframe intervals, not the node's update gates:
every one is used (none is merged, split or dropped for being short; the outlier component and
the estimated reference noise take care of the ill-conditioned ones). The alphas then describe
motions of the keyframes' size (the noise is not rate-invariant: a node with much smaller gates
needs another calibration). Reference-side systematic errors (the lever arm of the laser and a
heading offset) are estimated and, under ``reference_correction='auto'``, removed from the
reference poses when significant.
"""

from collections import Counter
import math
import time
from typing import Dict, Optional, Tuple

import numpy as np

from ..core.angles import wrap_angle
from .errors import CalibrationError
from .intervals import classify_motion
from .judge import odometry_kinds
from .logs import KeyframeIntervals
from .rotation_center import apply_rotation_center
from .pipeline import (_decide_corrections, _finish, _odometry_robot_corrections, _still,
                       CalibrationResult)
from .pose import odometry_pose_problem, pose_stage
from .problem import odometry_problem
from .robot import apply_odometry_corrections
from .se2 import se2_compose, se2_relative
from .settings import CalibrationSettings
from .systematic import estimate_systematic_errors, rest_offsets

#: Odometry that moved less than this (m, rad) over an interval stood still: its reference
#: motion measures the reference's own noise.
REST_MOTION = 1e-4


def correct_poses(poses: np.ndarray, heading_offset: float = 0.0,
                  lever_arm: Tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """
    Map reference poses ``(n, 3)`` back to the robot's frame (as ``correct_reference``).

    The reference measures a point at ``lever_arm`` (m, robot frame) with heading
    ``robot + heading_offset`` (rad): ``theta = theta_ref - phi``, ``p = p_ref - R(theta) l``.
    """
    poses = np.array(poses, dtype=np.float64)
    theta = wrap_angle(poses[:, 2] - heading_offset)
    c, s = np.cos(theta), np.sin(theta)
    poses[:, 0] -= c * lever_arm[0] - s * lever_arm[1]
    poses[:, 1] -= s * lever_arm[0] + c * lever_arm[1]
    poses[:, 2] = theta
    return poses


def keyframe_rest_noise(intervals: KeyframeIntervals) -> Tuple[float, float, int]:
    """
    Estimate the reference noise from the intervals in which the odometry stood still.

    :return: ``(position sd m per axis, heading sd rad, intervals used)``; each end carries
        independent noise, so a displacement has variance ``2 sd^2`` (median based, NaN with
        fewer than 10 such intervals).
    """
    motion = intervals.odometry_motion
    rest = np.all(np.abs(motion) < REST_MOTION, axis=1)
    count = int(np.count_nonzero(rest))
    if count < 10:
        return math.nan, math.nan, count
    moved = intervals.reference_motion[rest]
    position = np.concatenate([moved[:, 0], moved[:, 1]])
    return (float(1.4826 * np.median(np.abs(position)) / math.sqrt(2.0)),
            float(1.4826 * np.median(np.abs(moved[:, 2])) / math.sqrt(2.0)), count)


def keyframe_durations(intervals: KeyframeIntervals) -> Tuple[np.ndarray, Dict[str, int]]:
    """
    Return each interval's duration (s) for classifying its kind, and notes.

    Stamps printed too coarsely to resolve a keyframe interval (``1.13486e+09`` in the CSAIL
    log: a resolution of 10^4 s) or going backwards are useless; such intervals get 1 s, which
    turns the kinds' speed thresholds into distances (``still_speed`` m, ``still_turn_rate``
    rad).
    """
    durations = intervals.durations.astype(np.float64)
    notes: Dict[str, int] = {}
    bad = ~np.isfinite(durations) | (durations <= 0.0) | (durations > 3600.0)
    if np.any(bad):
        notes['keyframe_stamps_unresolved'] = int(np.count_nonzero(bad))
    return np.where(bad, 1.0, durations), notes


def calibrate_keyframes(intervals: KeyframeIntervals,
                        settings: Optional[CalibrationSettings] = None) -> CalibrationResult:
    """
    Calibrate the odometry model's alpha1..alpha4 on every keyframe interval of a SLAM log.

    ``settings``: ``distribution``, ``min_translation``, ``fold_reverse``,
    ``reference_min_translation``, ``reference_correction``, ``correct_scale``, ``robust``,
    ``max_outlier_fraction``, ``reference_jitter``, ``folds``, ``block_length`` and the kinds'
    thresholds apply; the gates, jump limits, reference gap and time offset do not (the log
    is cut already, and odometry and reference share the keyframes' stamps). An interval is
    never dropped: ``ill_conditioned`` is ignored.
    """
    settings = (settings or CalibrationSettings()).validate()
    began = time.perf_counter()
    timing: Dict[str, float] = {}
    n = len(intervals)
    if n == 0:
        raise CalibrationError('the keyframe log has no intervals')
    notes = {f'log_{k}': v for k, v in intervals.notes.items()}
    durations, duration_notes = keyframe_durations(intervals)
    notes.update(duration_notes)
    finite = np.all(np.isfinite(intervals.odom_start), axis=1) & \
        np.all(np.isfinite(intervals.odom_end), axis=1) & \
        np.all(np.isfinite(intervals.reference_start), axis=1) & \
        np.all(np.isfinite(intervals.reference_end), axis=1)
    drops: Counter = Counter()
    if not np.all(finite):
        drops['non_finite'] = int(np.count_nonzero(~finite))
        intervals = intervals.subset(finite)
        durations = durations[finite]
    u = np.stack([intervals.odom_start, intervals.odom_end], axis=1)
    control_delta = se2_relative(u[:, 0], u[:, 1])
    x_prev, x_t = intervals.reference_start, intervals.reference_end
    systematic = estimate_systematic_errors(control_delta, se2_relative(x_prev, x_t))
    corrections = _decide_corrections(systematic, settings)
    systematic_after = None
    if corrections:
        lever = (corrections.get('lever_arm_x', 0.0), corrections.get('lever_arm_y', 0.0))
        x_prev = correct_poses(x_prev, corrections.get('heading_offset', 0.0), lever)
        x_t = correct_poses(x_t, corrections.get('heading_offset', 0.0), lever)
        systematic_after = estimate_systematic_errors(control_delta, se2_relative(x_prev, x_t))
    corrections['time_offset'] = 0.0
    robot_estimates, robot = _odometry_robot_corrections(systematic, settings)
    if robot:
        control_delta = apply_odometry_corrections(control_delta, robot)
        u = np.stack([u[:, 0], se2_compose(u[:, 0], control_delta)], axis=1)
    jitter = settings.reference_jitter
    if jitter is None:
        position_sd, _, rest_count = keyframe_rest_noise(intervals)
        jitter = position_sd if np.isfinite(position_sd) else 0.0
        notes['reference_noise_rest_intervals'] = rest_count
    reference_delta = se2_relative(x_prev, x_t)
    rest = rest_offsets(control_delta, reference_delta, durations,
                        _still(control_delta, durations, settings, 0.0),
                        _still(reference_delta, durations, settings, jitter))
    problem = odometry_problem(u, x_prev, x_t, min_translation=settings.min_translation,
                               fold_reverse=settings.fold_reverse,
                               reference_min_translation=settings.reference_min_translation)
    control_trans = np.hypot(control_delta[:, 0], control_delta[:, 1])
    kinds = classify_motion(control_trans, control_delta[:, 2], durations, settings.still_speed,
                            settings.still_turn_rate, settings.turn_radius)
    timing['prepare'] = time.perf_counter() - began
    result = _finish('odometry', problem, kinds, settings, drops, intervals_cut=n, notes=notes,
                     systematic=systematic, systematic_after=systematic_after,
                     corrections=corrections, time_offset_estimate=(math.nan, math.nan),
                     reference_jitter=float(jitter), rest=rest, timing=timing)
    result.robot_corrections, result.robot_estimates = robot, robot_estimates
    result.keyframes = True
    if settings.fit_space == 'pose' and result.fit.distribution == 'normal':
        began = time.perf_counter()
        pose_problem = odometry_pose_problem(u, x_prev, x_t, settings.min_translation,
                                             settings.fold_reverse)
        judge_kinds = odometry_kinds(u, durations, settings.still_speed,
                                     settings.still_turn_rate, settings.turn_radius)
        result.pose = pose_stage(pose_problem, judge_kinds, ~problem.impossible(), {},
                                 starts=[result.fit.alphas], robust=settings.robust,
                                 max_outlier_fraction=settings.max_outlier_fraction,
                                 folds=settings.folds, block_length=settings.block_length,
                                 seed=settings.seed, levels=settings.levels)
        result.timing['pose_space'] = time.perf_counter() - began
        if settings.rotation_center == 'auto':
            began = time.perf_counter()
            apply_rotation_center(result, u, x_prev, x_t, judge_kinds, ~problem.impossible(),
                                  {}, settings)
            result.timing['rotation_center'] = time.perf_counter() - began
    return result


__all__ = ['calibrate_keyframes', 'correct_poses', 'keyframe_durations', 'keyframe_rest_noise']
