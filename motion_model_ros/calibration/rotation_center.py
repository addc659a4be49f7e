"""
Fit the odometry model's rotation centre offset (robot-side) and keep it only if it predicts.

The option ``odometry.rotation_center_offset`` ``c`` (m, see
:mod:`motion_model_ros.core.odometry_model`) makes the robot turn about a point ``c`` ahead of
the odometry origin: the rotation errors then move the position sideways, so that turning in
place spreads in 2-D. Its mean motion is the odometry's, so ``c`` changes only the shape of the
cloud; it is fitted here by profile likelihood in pose space (:func:`.pose.fit_pose` with the
alphas and the reference noise refitted at each ``c`` of a grid, then refined), and written
for the node only if the held-out log-likelihood of the pose-space stage (blocked K-fold, the
node's distribution, :func:`.pose.pose_stage`) beats the book's ``c = 0`` by more than two
standard errors of the paired difference (:func:`paired_gain`).

Not to be confused with the reference's lever arm (:mod:`.systematic`): that one is where the
reference (a laser, a motion-capture marker) sits on the robot, a deterministic offset of the
reference poses that turns a rotation in place into a circular arc of the reference point. It
is removed from the reference before any fit, and changes the **mean** of the comparison. The
rotation centre offset is a robot-side property of the **noise**: it is fitted afterwards, on
the corrected reference, and leaves the mean unchanged, so the two do not count the same
effect twice (a lever arm left uncorrected would show up as a biased mean, not as spread).
"""

from dataclasses import dataclass, field
import math
from typing import List, Optional, Sequence, Tuple

import numpy as np
from scipy import optimize

from .errors import CalibrationError
from .pose import fit_pose, odometry_pose_problem, pose_stage, PoseStage

#: The profile's search interval (m): a rotation centre beyond 0.5 m of the odometry origin is
#: not a wheeled robot's (the node accepts up to 1 m).
OFFSET_BOUNDS = (-0.5, 0.5)


def node_log_density(stage: PoseStage) -> np.ndarray:
    """Return the held-out log density per interval of the distribution the node uses."""
    if stage.dof is not None and stage.heavy_tails is not None:
        return np.asarray(stage.heavy_tails.log_density)
    return np.asarray(stage.heldout.log_density)


def paired_gain(new: np.ndarray, old: np.ndarray, block_length: int) -> Tuple[float, float]:
    """
    Return the mean gain ``new - old`` per interval and its standard error, m/n.

    The intervals are correlated within the held-out scheme's contiguous blocks, so the error
    comes from the block sums: ``se = sqrt(B var(S_b)) / n`` for ``B`` blocks.
    """
    diff = np.asarray(new, dtype=np.float64) - np.asarray(old, dtype=np.float64)
    n = diff.shape[0]
    if n == 0:
        return math.nan, math.nan
    sums = np.add.reduceat(diff, np.arange(0, n, max(block_length, 1)))
    se = math.sqrt(sums.shape[0] * float(np.var(sums, ddof=1))) / n if sums.shape[0] > 1 \
        else math.inf
    return float(np.mean(diff)), se


@dataclass
class RotationCenterFit:
    """
    The profile fit of the offset and the held-out comparison with the book's ``c = 0``.

    ``best``: the profile's maximum (m); ``profile``: ``(c, in-sample log-likelihood)`` of every
    evaluation, the book's ``c = 0`` included;
    ``gain``: held-out mean log-likelihood per interval of ``best`` minus the book's, ``se`` its
    standard error (:func:`paired_gain`); ``offset``: what the node gets (``best`` if the gain
    exceeds 2 standard errors, else 0); ``stage``: the pose-space stage at ``best``.
    """

    best: float
    gain: float
    se: float
    offset: float
    stage: PoseStage
    profile: List[Tuple[float, float]] = field(default_factory=list)

    @property
    def reason(self) -> str:
        """Return one line for the report: the figures and the decision."""
        figures = (f'profile maximum at {self.best:+.3f} m, held-out log-likelihood '
                   f"{self.gain:+.4f} +- {self.se:.4f} per interval against the book's 0")
        if self.offset != 0.0:
            return f'rotation_center_offset {self.offset:+.3f} m written ({figures})'
        return f"rotation_center_offset 0 kept, the book's form ({figures})"


def fit_rotation_center(u, x_prev, x_t, kinds, subset_mask, excluded, book: PoseStage, *,
                        min_translation: float, fold_reverse: bool, robust: bool = True,
                        max_outlier_fraction: float = 0.05, folds: int = 5,
                        block_length: int = 20, seed: int = 0,
                        levels: Optional[Sequence[float]] = None,
                        bounds: Tuple[float, float] = OFFSET_BOUNDS) -> RotationCenterFit:
    """
    Fit ``c`` by profile likelihood on every interval; judge it held out against ``book``.

    ``u``, ``x_prev``, ``x_t``: the intervals of :func:`.pose.odometry_pose_problem` (the
    reference corrected already); ``book``: the stage at ``c = 0`` (its alphas start each fit).
    """
    starts = [np.asarray(book.fit.alphas)]
    profile: List[Tuple[float, float]] = [(0.0, book.fit.log_likelihood)]

    def negative(offset: float) -> float:
        problem = odometry_pose_problem(u, x_prev, x_t, min_translation, fold_reverse, offset)
        try:
            found = fit_pose(problem, starts=starts, robust=robust,
                             max_outlier_fraction=max_outlier_fraction, uncertainty=False)
        except CalibrationError:
            return math.inf
        profile.append((float(offset), found.log_likelihood))
        return -found.log_likelihood

    # Brent on the profile (unimodal on the shared logs); 5 mm is far below its resolution
    optimize.minimize_scalar(negative, bounds=bounds, method='bounded',
                             options={'xatol': 5e-3})
    profile.sort()
    best = round(max(profile, key=lambda entry: entry[1])[0], 3)
    problem = odometry_pose_problem(u, x_prev, x_t, min_translation, fold_reverse, best)
    options = {} if levels is None else {'levels': levels}
    stage = pose_stage(problem, kinds, subset_mask, excluded, starts=starts, robust=robust,
                       max_outlier_fraction=max_outlier_fraction, folds=folds,
                       block_length=block_length, seed=seed, **options)
    gain, se = paired_gain(node_log_density(stage), node_log_density(book), block_length)
    # kept only if it predicts better beyond the folds' noise (2 standard errors)
    offset = best if math.isfinite(gain) and gain > 2.0 * se and best != 0.0 else 0.0
    return RotationCenterFit(best=best, gain=gain, se=se, offset=offset, stage=stage,
                             profile=profile)


def apply_rotation_center(result, u, x_prev, x_t, kinds, subset_mask, excluded,
                          settings) -> RotationCenterFit:
    """
    Fit the offset for a calibration ``result`` whose pose-space stage ran at ``c = 0``.

    Stores the fit as ``result.rotation_center``; if it is kept, the result's pose stage
    becomes the one at the offset and ``rotation_center_offset`` joins the robot-side
    corrections the parameter file carries.
    """
    found = fit_rotation_center(u, x_prev, x_t, kinds, subset_mask, excluded, result.pose,
                                min_translation=settings.min_translation,
                                fold_reverse=settings.fold_reverse, robust=settings.robust,
                                max_outlier_fraction=settings.max_outlier_fraction,
                                folds=settings.folds, block_length=settings.block_length,
                                seed=settings.seed, levels=settings.levels)
    result.rotation_center = found
    if found.offset != 0.0:
        result.pose = found.stage
        result.robot_corrections['rotation_center_offset'] = found.offset
    return found


__all__ = ['OFFSET_BOUNDS', 'RotationCenterFit', 'apply_rotation_center', 'fit_rotation_center',
           'node_log_density', 'paired_gain']
