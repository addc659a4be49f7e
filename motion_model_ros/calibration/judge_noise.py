"""
The judge's own reference noise: estimated once on the judged intervals, whatever is judged.

Convolving each judged model with a reference noise fitted with *that model's* alphas fixed
(:func:`.judge.estimate_reference_noise`) lets an under-dispersed model hide its deficit in the
noise. Here the judge fits its own prediction to the judged intervals -- the calibration's
pose-space fit (:func:`.pose.fit_pose`: the same model, the normal with the same outlier
component, alphas and reference noise jointly by maximum likelihood) --, keeps the reference
noise and discards its alphas. Every model is then judged with that one noise, so a model's
alphas cannot change it.

For a model judged with the node's variance-matched Student-t, the noise is scaled as the
calibration scales its own (:class:`.pose.PoseStage`): by the variance factor
``k = s nu / (nu - 2)`` of the t fitted by maximum likelihood (:func:`.pose._fit_student`) to
the judge's own residuals, ``nu`` clipped into the node's range (the t's ``s`` then refitted).
"""

from dataclasses import dataclass
import math
from typing import Sequence

import numpy as np
from scipy import optimize

from ..params import STUDENT_T_DOF_RANGE
from .judge import ReferenceNoise
from .pose import _fit_student, _mahalanobis, _student_log_density, fit_pose, PoseFit, \
    PoseProblem


@dataclass(frozen=True)
class JudgeNoise:
    """
    The judge's reference noise on the judged intervals.

    ``normal``: the joint fit's noise (to judge a normal prediction); ``student``: scaled by
    the t's variance factor ``factor`` (``dof`` its degrees of freedom), to judge a Student-t
    prediction; ``se_log``: standard errors of ``log sigma_p^2`` and ``log sigma_theta^2``
    (NaN at a bound); ``fit``: the judge's joint fit (its alphas are not used).
    """

    normal: ReferenceNoise
    student: ReferenceNoise
    se_log: np.ndarray
    dof: float
    factor: float
    fit: PoseFit

    def for_distribution(self, dof) -> ReferenceNoise:
        """Return the noise to convolve a model with: ``dof`` None (normal) or the t's."""
        return self.normal if dof is None else self.student

    def standard_error(self) -> ReferenceNoise:
        """Return the standard errors of ``sigma_p`` (m) and ``sigma_theta`` (rad), normal."""
        # sigma = exp(log sigma^2 / 2): se(sigma) = sigma se(log sigma^2) / 2
        return ReferenceNoise(0.5 * self.normal.position * float(self.se_log[0]),
                              0.5 * self.normal.heading * float(self.se_log[1]),
                              'standard error')


def judge_reference_noise(problem: PoseProblem, *, robust: bool = True,
                          max_outlier_fraction: float = 0.05,
                          starts: Sequence[Sequence[float]] = ()) -> JudgeNoise:
    """
    Estimate the reference noise of ``problem`` (the judged intervals) by the judge's own fit.

    ``robust``, ``max_outlier_fraction``: as the calibration's pose-space fit (pass its
    settings); ``starts``: extra alpha vectors to start from (besides Nav2's defaults and a
    hundredth of them) -- starts only, the maximum found does not depend on them.
    """
    fit = fit_pose(problem, starts=starts, robust=robust,
                   max_outlier_fraction=max_outlier_fraction)
    p = problem.n_alphas
    d2, logdet = _mahalanobis(problem.residual, problem.covariance(fit.alphas, fit.noise))
    dof, scale = _fit_student(d2, logdet)
    low, high = STUDENT_T_DOF_RANGE
    if not low <= dof <= high:  # as the calibration: clip nu, refit the scale
        dof = min(max(dof, low), high)
        clipped = dof
        found = optimize.minimize_scalar(
            lambda log_s: -float(np.sum(_student_log_density(d2, logdet, clipped,
                                                             math.exp(log_s)))),
            bounds=(-10.0, 10.0), method='bounded')
        scale = math.exp(found.x)
    factor = scale * dof / (dof - 2.0)
    method = "the judge's joint fit on the judged half, its alphas discarded"
    normal = ReferenceNoise(fit.noise.position, fit.noise.heading, method)
    root = math.sqrt(factor)
    student = ReferenceNoise(fit.noise.position * root, fit.noise.heading * root,
                             method + f', x {root:.3g} for the t')
    return JudgeNoise(normal, student, np.asarray(fit.se_log[p:p + 2], dtype=np.float64),
                      float(dof), float(factor), fit)


__all__ = ['JudgeNoise', 'judge_reference_noise']
