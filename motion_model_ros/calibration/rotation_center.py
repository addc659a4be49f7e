"""
Fit the odometry model's rotation centre offset (robot-side) and keep it only if it predicts.

The option ``odometry.rotation_center_offset`` ``c`` (m, see
:mod:`motion_model_ros.core.odometry_model`) makes the robot turn about a point ``c`` ahead of
the odometry origin: the rotation errors then move the position sideways, so that turning in
place spreads in 2-D. Its mean motion is the odometry's, so ``c`` changes only the shape of the
cloud; it is fitted here by profile likelihood in pose space (:func:`.pose.fit_pose` with the
alphas and the reference noise refitted at each ``c`` of a grid, then refined), and written
for the node only if the held-out log-likelihood of the pose-space stage (blocked K-fold, the
node's distribution, :func:`.pose.pose_stage`) beats the book's ``c = 0``.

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

#: The profile's grid (m): a rotation centre beyond 0.5 m of the odometry origin is not a
#: wheeled robot's; the node accepts the same range.
OFFSET_GRID = tuple(round(-0.5 + 0.05 * k, 2) for k in range(21))


def node_log_likelihood(stage: PoseStage) -> float:
    """Return the held-out mean log-likelihood (all kinds) of the distribution the node uses."""
    if stage.dof is not None and stage.heavy_tails is not None:
        return float(stage.heavy_tails.mean_log_density['all'])
    return float(stage.heldout.mean_log_density['all'])


@dataclass
class RotationCenterFit:
    """
    The profile fit of the offset and the held-out comparison with the book's ``c = 0``.

    ``best``: the profile's maximum (m); ``profile``: ``(c, in-sample log-likelihood)``;
    ``gain``: held-out mean log-likelihood per interval of ``best`` minus the book's;
    ``offset``: what the node gets (``best`` if ``gain > 0``, else 0); ``stage``: the pose-space
    stage at ``best``.
    """

    best: float
    gain: float
    offset: float
    stage: PoseStage
    profile: List[Tuple[float, float]] = field(default_factory=list)

    @property
    def reason(self) -> str:
        """Return one line for the report: the figures and the decision."""
        figures = (f'profile maximum at {self.best:+.3f} m, held-out log-likelihood '
                   f'{self.gain:+.4f} per interval against the book\'s 0')
        if self.offset != 0.0:
            return f'rotation_center_offset {self.offset:+.3f} m written ({figures})'
        return f'rotation_center_offset 0 kept, the book\'s form ({figures})'


def fit_rotation_center(u, x_prev, x_t, kinds, subset_mask, excluded, book: PoseStage, *,
                        min_translation: float, fold_reverse: bool, robust: bool = True,
                        max_outlier_fraction: float = 0.05, folds: int = 5,
                        block_length: int = 20, seed: int = 0,
                        levels: Optional[Sequence[float]] = None,
                        grid: Sequence[float] = OFFSET_GRID) -> RotationCenterFit:
    """
    Fit ``c`` by profile likelihood on every interval; judge it held out against ``book``.

    ``u``, ``x_prev``, ``x_t``: the intervals of :func:`.pose.odometry_pose_problem` (the
    reference corrected already); ``book``: the stage at ``c = 0`` (its alphas start each fit).
    """
    starts = [np.asarray(book.fit.alphas)]

    def negative(offset: float) -> float:
        problem = odometry_pose_problem(u, x_prev, x_t, min_translation, fold_reverse, offset)
        try:
            found = fit_pose(problem, starts=starts, robust=robust,
                             max_outlier_fraction=max_outlier_fraction, uncertainty=False)
        except CalibrationError:
            return math.inf
        return -found.log_likelihood

    profile = [(float(c), -negative(float(c))) for c in grid]
    index = int(np.argmax([value for _, value in profile]))
    best = profile[index][0]
    if 0 < index < len(profile) - 1:
        refined = optimize.minimize_scalar(negative, bounds=(profile[index - 1][0],
                                                             profile[index + 1][0]),
                                           method='bounded', options={'xatol': 2e-3})
        if -refined.fun >= profile[index][1]:
            best = round(float(refined.x), 3)
    problem = odometry_pose_problem(u, x_prev, x_t, min_translation, fold_reverse, best)
    options = {} if levels is None else {'levels': levels}
    stage = pose_stage(problem, kinds, subset_mask, excluded, starts=starts, robust=robust,
                       max_outlier_fraction=max_outlier_fraction, folds=folds,
                       block_length=block_length, seed=seed, **options)
    gain = node_log_likelihood(stage) - node_log_likelihood(book)
    offset = best if math.isfinite(gain) and gain > 0.0 and best != 0.0 else 0.0
    return RotationCenterFit(best=best, gain=gain, offset=offset, stage=stage, profile=profile)


__all__ = ['OFFSET_GRID', 'RotationCenterFit', 'fit_rotation_center', 'node_log_likelihood']
