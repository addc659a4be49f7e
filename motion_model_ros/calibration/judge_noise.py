"""
The judge's own reference noise: estimated once on the judged intervals, whatever is judged.

Convolving each judged model with a reference noise fitted with *that model's* alphas fixed
(:func:`.judge.estimate_reference_noise`) lets an under-dispersed model hide its deficit in the
noise. Here the judge fits its own prediction to the judged intervals -- the calibration's
pose-space fit (:func:`.pose.fit_pose`: the same model, the normal with the same outlier
component, alphas and reference noise jointly by maximum likelihood) --, keeps the reference
noise and discards its alphas. Every model is then judged with that one noise, so a model's
alphas cannot change it.

For a model judged with the node's variance-matched Student-t of ``nu`` degrees of freedom the
noise is scaled as the calibration scales its own (:class:`.pose.PoseStage`): by the variance
factor ``k = s nu / (nu - 2)``, ``s`` the t's scale fitted by maximum likelihood to the judge's
own residuals with ``nu`` that of the model judged (the t of that ``nu`` whose core matches the
judge's). ``k`` depends on the judged distribution's ``nu``, never on its alphas.
"""

from dataclasses import dataclass
import math
from typing import Optional, Sequence

import numpy as np

from .judge import ReferenceNoise
from .pose import _fit_student, _mahalanobis, _student_scale, fit_pose, PoseFit, PoseProblem


@dataclass(frozen=True)
class JudgeNoise:
    """
    The judge's reference noise on the judged intervals.

    ``normal``: the joint fit's noise (to judge a normal prediction); ``se_log``: standard
    errors of ``log sigma_p^2`` and ``log sigma_theta^2`` (NaN at a bound); ``fit``: the
    judge's joint fit (its alphas are not used); ``d2``, ``logdet``: the judge's squared
    Mahalanobis distances and log-determinants, per interval; ``dof``: the nu of the t fitted
    to them (the judge's own, reported only).
    """

    normal: ReferenceNoise
    se_log: np.ndarray
    fit: PoseFit
    d2: np.ndarray
    logdet: np.ndarray
    dof: float

    def factor(self, dof: float) -> float:
        """Return ``k = s nu / (nu - 2)``: ``s`` the ML scale of a t of ``dof`` to the judge's."""
        return _student_scale(self.d2, self.logdet, dof)[1] * dof / (dof - 2.0)

    def for_distribution(self, dof: Optional[float]) -> ReferenceNoise:
        """Return the noise to convolve a model with: ``dof`` None (normal) or the t's nu."""
        if dof is None:
            return self.normal
        root = math.sqrt(self.factor(dof))
        return ReferenceNoise(self.normal.position * root, self.normal.heading * root,
                              self.normal.method + f', x {root:.3g} for the t of nu {dof:.3g}')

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
    method = "the judge's joint fit on the judged half, its alphas discarded"
    return JudgeNoise(ReferenceNoise(fit.noise.position, fit.noise.heading, method),
                      np.asarray(fit.se_log[p:p + 2], dtype=np.float64), fit, d2, logdet,
                      _fit_student(d2, logdet)[0])


__all__ = ['JudgeNoise', 'judge_reference_noise']
