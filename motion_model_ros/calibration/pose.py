"""
Joint maximum-likelihood fit of the alphas and the reference noise, in pose space.

The noise-space fit (:func:`~motion_model_ros.calibration.fit_alphas`) takes the reference as
exact: standing still has no noise at all, and the reference's direction of motion is undefined
when it barely moved (turning in place, small keyframe steps), so such intervals have to be
dropped and a noisy reference inflates the alphas. Here every interval is compared in pose space
(see :mod:`.judge`): the reference's relative motion ``r``
against the node's linearised prediction, convolved with the reference noise,

    r ~ N(mu, sum_j alpha_j M_j + sigma_p^2 R_p + sigma_theta^2 R_theta)

with ``M_j = G diag(F_j) G^T`` (``F_j`` the variances of the noise variables for a unit
``alpha_j``, ``G`` the motion's Jacobian with respect to them) and ``R_p``, ``R_theta`` the
reference-noise terms of :func:`.judge.reference_covariance`.
The covariance is linear in ``beta = (alphas, sigma_p^2, sigma_theta^2)``; the fit maximises the
log-likelihood (optionally mixed with a uniform outlier density of weight ``eps``) over
``log beta`` with L-BFGS-B and the analytic gradient
``d L_i / d beta_k = (w^T B_k w - tr(C^-1 B_k)) / 2``, ``w = C^-1 (r - mu)``.

The reference noise is thus estimated by maximum likelihood jointly with the alphas: the
intervals with little motion (standing still, small steps), where the model's spread vanishes,
determine it.
"""

from dataclasses import dataclass
import math
import time
from typing import Dict, List, Optional, Sequence, Tuple, Union

import numpy as np
from scipy import optimize, special, stats

from ..core.angles import wrap_angle
from ..core.noise import student_t, student_t_dof
from ..params import ALPHA_MAX, STUDENT_T_DOF_RANGE
from .errors import CalibrationError
from .fit import ALPHA_MIN, NAV2_DEFAULT_ALPHA
from .heldout import _assign_folds
from .judge import (JUDGE_KINDS, JUDGE_LEVELS, judge, Judgement, odometry_prediction,
                    reference_covariance, ReferenceNoise, RIDGE, velocity_prediction)
from .se2 import se2_relative

#: Bounds of the fitted variances (alphas in their units; sigma^2 in m^2 and rad^2).
VARIANCE_MIN = 1e-14
#: Upper bound of the reference noise variances: 1 m^2 and 1 rad^2.
REFERENCE_VARIANCE_MAX = 1.0


@dataclass
class PoseProblem:
    """
    Every interval in pose space, the sufficient data of the pose-space fit.

    ``observed`` and ``mean`` ``(n, 3)``: relative motions ``(forward m, left m, turn rad)``
    of the reference and of the control's noise-free prediction; ``basis``
    ``(n, p + 2, 3, 3)``: the covariance of each interval is ``sum_k beta_k basis[:, k]``
    (``p`` alphas, then position and heading noise).
    """

    model: str
    observed: np.ndarray
    mean: np.ndarray
    basis: np.ndarray

    def __len__(self) -> int:
        """Return the number of intervals."""
        return int(self.observed.shape[0])

    @property
    def n_alphas(self) -> int:
        """Return 4 (odometry) or 6 (velocity)."""
        return int(self.basis.shape[1]) - 2

    @property
    def residual(self) -> np.ndarray:
        """Return ``observed - mean`` with the turn wrapped, ``(n, 3)``."""
        residual = self.observed - self.mean
        residual[:, 2] = wrap_angle(residual[:, 2])
        return residual

    def subset(self, index) -> 'PoseProblem':
        """Return the intervals selected by ``index`` (mask or indices)."""
        return PoseProblem(self.model, self.observed[index], self.mean[index], self.basis[index])

    def covariance(self, alphas, noise: Optional[ReferenceNoise]) -> np.ndarray:
        """Return the ``(n, 3, 3)`` covariance for ``alphas`` and reference ``noise``."""
        beta = np.concatenate([np.asarray(alphas, dtype=np.float64),
                               [0.0, 0.0] if noise is None else
                               [noise.position ** 2, noise.heading ** 2]])
        return np.einsum('k,nkij->nij', beta, self.basis)


def _reference_basis(observed: np.ndarray) -> np.ndarray:
    return np.stack([reference_covariance(observed, ReferenceNoise(1.0, 0.0)),
                     reference_covariance(observed, ReferenceNoise(0.0, 1.0))], axis=1)


def odometry_pose_problem(u, x_prev, x_t, min_translation: float,
                          fold_reverse: bool, rotation_center_offset: float = 0.0) -> PoseProblem:
    """Build the pose-space problem of odometry intervals (``u`` ``(n, 2, 3)``)."""
    u = np.asarray(u, dtype=np.float64)
    observed = se2_relative(x_prev, x_t)
    mean, _ = odometry_prediction(u, np.zeros(4), min_translation, fold_reverse,
                                  rotation_center_offset)
    basis = [odometry_prediction(u, np.eye(4)[j], min_translation, fold_reverse,
                                 rotation_center_offset)[1] for j in range(4)]
    return PoseProblem('odometry', observed, mean,
                       np.concatenate([np.stack(basis, axis=1), _reference_basis(observed)],
                                      axis=1))


def velocity_pose_problem(piece_controls, piece_durations, dt: float, x_prev,
                          x_t) -> PoseProblem:
    """Build the pose-space problem of velocity intervals (the node's pieces, ``dt`` s)."""
    observed = se2_relative(x_prev, x_t)
    mean, _ = velocity_prediction(piece_controls, piece_durations, dt, np.zeros(6))
    basis = [velocity_prediction(piece_controls, piece_durations, dt, np.eye(6)[j])[1]
             for j in range(6)]
    return PoseProblem('velocity', observed, mean,
                       np.concatenate([np.stack(basis, axis=1), _reference_basis(observed)],
                                      axis=1))


class _PoseObjective:
    """Mean negative log-likelihood in ``theta = (log beta[, logit eps])``."""

    def __init__(self, problem: PoseProblem, robust: bool) -> None:
        self.problem = problem
        self.residual = problem.residual
        self.basis = problem.basis
        self.robust = robust
        self.n = len(problem)
        self.k = problem.basis.shape[1]
        box = np.maximum(np.max(np.abs(self.residual), axis=0) * 1.01 if self.n else
                         np.ones(3), [1e-3, 1e-3, 1e-3])
        self.log_q = float(-np.sum(np.log(2.0 * box)))
        self.evaluations = 0

    def per_interval(self, theta: np.ndarray):
        """Return ``(log-likelihood (n,), score (n, len(theta)), model weight (n,))``."""
        beta = np.exp(theta[:self.k])
        cov = np.einsum('k,nkij->nij', beta, self.basis) + RIDGE * np.eye(3)
        inverse = np.linalg.inv(cov)
        w = np.einsum('nij,nj->ni', inverse, self.residual)
        d2 = np.einsum('ni,ni->n', self.residual, w)
        _, logdet = np.linalg.slogdet(cov)
        model = -0.5 * (d2 + logdet) - 1.5 * math.log(2.0 * math.pi)
        quadratic = np.einsum('ni,nkij,nj->nk', w, self.basis, w)
        trace = np.einsum('nij,nkji->nk', inverse, self.basis)
        d_model = 0.5 * (quadratic - trace) * beta
        if self.robust:
            t = theta[self.k]
            log_keep, log_eps = -np.logaddexp(0.0, t), -np.logaddexp(0.0, -t)
            total = np.logaddexp(log_keep + model, log_eps + self.log_q)
            weight = np.exp(log_keep + model - total)
            score = np.empty((self.n, theta.shape[0]))
            score[:, :self.k] = d_model * weight[:, None]
            score[:, self.k] = (1.0 - weight) - special.expit(t)
            return total, score, weight
        return model, d_model, np.ones(self.n)

    def __call__(self, theta: np.ndarray):
        """Return the mean negative log-likelihood and its gradient."""
        self.evaluations += 1
        with np.errstate(over='ignore', invalid='ignore'):
            total, score, _ = self.per_interval(theta)
        value = -float(np.sum(total)) / self.n
        if not math.isfinite(value):
            return 1e300, np.zeros_like(theta)
        return value, -np.sum(score, axis=0) / self.n


@dataclass
class PoseFit:
    """
    Result of :func:`fit_pose`: ``alphas``, the reference ``noise``, the outlier weight.

    ``se_log``: standard errors of ``log beta`` (alphas, then sigma_p^2, sigma_theta^2) from
    the inverse Hessian (NaN at a bound); ``log_likelihood`` of the fitted objective.
    """

    model: str
    alphas: np.ndarray
    noise: ReferenceNoise
    outlier_fraction: float
    se_log: np.ndarray
    at_bound: np.ndarray
    log_likelihood: float
    n_intervals: int
    converged: bool
    starts: int
    agreeing_starts: int
    seconds: float


def fit_pose(problem: PoseProblem, *, starts: Sequence[Sequence[float]] = (),
             alpha_max: float = ALPHA_MAX, robust: bool = True, max_outlier_fraction: float = 0.05,
             fixed_noise: Optional[ReferenceNoise] = None, uncertainty: bool = True) -> PoseFit:
    """
    Fit the alphas and the reference noise (or only the alphas, ``fixed_noise``) by ML.

    ``starts``: alpha vectors to start from (besides Nav2's defaults and a tenth of them); each
    start's reference noise is the residuals' scale. ``alpha_max``: the upper bound of every
    alpha (the node's limit, so that the written file is always accepted).
    """
    if len(problem) < problem.n_alphas + 2:
        raise CalibrationError(f'{len(problem)} intervals cannot determine '
                               f'{problem.n_alphas} alphas and the reference noise')
    began = time.perf_counter()
    objective = _PoseObjective(problem, robust)
    p = problem.n_alphas
    low = math.log(max(ALPHA_MIN, VARIANCE_MIN))
    bounds = [(low, math.log(alpha_max))] * p + \
        [(math.log(VARIANCE_MIN), math.log(REFERENCE_VARIANCE_MAX))] * 2
    if fixed_noise is not None:
        for k, value in ((p, fixed_noise.position ** 2), (p + 1, fixed_noise.heading ** 2)):
            fixed = math.log(max(value, VARIANCE_MIN))
            bounds[k] = (fixed, fixed)
    if robust:
        bounds.append((special.logit(1e-6), special.logit(max_outlier_fraction)))
    residual = objective.residual
    position0 = max(float(np.median(np.abs(residual[:, :2]))) ** 2, 1e-10)
    heading0 = max(float(np.median(np.abs(residual[:, 2]))) ** 2, 1e-10)
    candidates: List[np.ndarray] = [np.asarray(s, dtype=np.float64) for s in starts]
    candidates += [np.full(p, NAV2_DEFAULT_ALPHA), np.full(p, NAV2_DEFAULT_ALPHA / 100.0)]
    results = []
    for start in candidates:
        theta0 = np.log(np.clip(np.concatenate([start, [position0, heading0]]),
                                math.exp(low), None))
        theta0 = np.clip(theta0, [b[0] for b in bounds[:p + 2]], [b[1] for b in bounds[:p + 2]])
        if robust:
            theta0 = np.append(theta0, special.logit(0.01))
        results.append(optimize.minimize(objective, theta0, jac=True, method='L-BFGS-B',
                                         bounds=bounds,
                                         options={'maxiter': 3000, 'ftol': 1e-13,
                                                  'gtol': 1e-9, 'maxls': 50}))
    best = min(results, key=lambda r: r.fun)
    tolerance = 1e-6 * max(1.0, abs(best.fun))
    agreeing = sum(1 for r in results if r.fun - best.fun <= tolerance)
    theta = best.x
    beta = np.exp(theta[:p + 2])
    lower = np.array([b[0] for b in bounds[:p + 2]])
    upper = np.array([b[1] for b in bounds[:p + 2]])
    at_bound = (theta[:p + 2] <= lower + 1e-6) | ((theta[:p + 2] >= upper - 1e-6) &
                                                  (lower != upper))
    se = np.full(p + 2, np.nan)
    if uncertainty:
        free = np.flatnonzero(~at_bound & (lower != upper))
        if free.size:
            hessian = np.empty((free.size, free.size))
            for column, j in enumerate(free):
                plus, minus = theta.copy(), theta.copy()
                plus[j] += 1e-4
                minus[j] -= 1e-4
                hessian[:, column] = (objective(plus)[1][free] - objective(minus)[1][free]) \
                    * objective.n / 2e-4
            hessian = 0.5 * (hessian + hessian.T)
            # a parameter the data do not touch (no rotation: alpha1) has no curvature
            largest = max(float(np.max(np.abs(hessian))), 1e-300)
            informed = np.abs(np.diag(hessian)) > 1e-9 * largest
            keep = np.flatnonzero(informed)
            try:
                inverse = np.linalg.inv(hessian[np.ix_(keep, keep)])
                se[free[keep]] = np.sqrt(np.abs(np.diag(inverse)))
            except np.linalg.LinAlgError:
                pass
    total, _, _ = objective.per_interval(theta)
    return PoseFit(model=problem.model, alphas=beta[:p],
                   noise=ReferenceNoise(float(math.sqrt(beta[p])), float(math.sqrt(beta[p + 1])),
                                        'maximum likelihood with the alphas'
                                        if fixed_noise is None else fixed_noise.method),
                   outlier_fraction=float(special.expit(theta[p + 2])) if robust else 0.0,
                   se_log=se, at_bound=at_bound, log_likelihood=float(np.sum(total)),
                   n_intervals=len(problem), converged=bool(best.success),
                   starts=len(results), agreeing_starts=agreeing,
                   seconds=time.perf_counter() - began)


@dataclass
class PoseStage:
    """
    The pose-space fit on every interval and its held-out judgement.

    ``fit``: :class:`PoseFit` on all judged intervals; ``heldout`` / ``nav2``: every interval
    judged by the fold's fit that did not see its block (alphas and reference noise), and by
    Nav2's defaults convolved with the same noise; ``subset``: the held-out judgement of the
    intervals the noise-space fit used; ``excluded``: intervals without a reference to judge
    against, by reason; ``folds``, ``block_length``: the held-out scheme.
    """

    fit: PoseFit
    heldout: Judgement
    nav2: Judgement
    subset: Judgement
    subset_mask: np.ndarray
    excluded: Dict[str, int]
    folds: int
    block_length: int
    heavy_tails: Optional['HeavyTails'] = None
    #: the node distribution chosen by held-out likelihood: ``'normal'`` or ``'student_t:<nu>'``
    distribution: str = 'normal'
    #: the written alphas are ``fit.alphas * alpha_factor`` (the t's variance, see
    #: :func:`choose_distribution`); 1 for the normal
    alpha_factor: float = 1.0
    #: which distribution was chosen and why (one line of the report)
    choice: str = ''

    @property
    def dof(self) -> Optional[float]:
        """Return the chosen Student-t's degrees of freedom, None for the normal."""
        return student_t_dof(self.distribution)

    @property
    def alphas(self) -> np.ndarray:
        """Return the alphas for the node with :attr:`distribution` (clipped to its limit)."""
        return np.minimum(np.asarray(self.fit.alphas) * self.alpha_factor, ALPHA_MAX)

    @property
    def noise(self) -> ReferenceNoise:
        """Return the reference noise to judge :attr:`alphas` with (scaled alike)."""
        root = math.sqrt(self.alpha_factor)
        noise = self.fit.noise
        if self.alpha_factor == 1.0:
            return noise
        return ReferenceNoise(noise.position * root, noise.heading * root,
                              noise.method + ', scaled with the t')


@dataclass
class HeavyTails:
    """
    Held-out diagnostic of a heavy-tailed error: the multivariate Student-t in pose space.

    Each fold fits the t's degrees of freedom ``dof`` and a covariance factor ``scale`` by
    maximum likelihood on its training intervals, the fold's Gaussian covariance fixed, and
    judges its test intervals: ``log_density`` and ``coverage`` by kind (as :class:`Judgement`);
    ``dof`` and ``scale`` are the folds' medians. Its held-out log-likelihood against the
    normal's decides the node's distribution (:func:`choose_distribution`).
    """

    dof: float
    scale: float
    log_density: np.ndarray
    mean_log_density: Dict[str, float]
    coverage: Dict[str, Dict[float, Tuple[float, int]]]


def _student_log_density(d2: np.ndarray, logdet: np.ndarray, dof: float,
                         scale: float) -> np.ndarray:
    """Return the log density of a 3-D Student-t, covariance factor ``scale`` (Gaussian d2)."""
    return (special.gammaln(0.5 * (dof + 3.0)) - special.gammaln(0.5 * dof)
            - 1.5 * math.log(dof * math.pi) - 0.5 * (logdet + 3.0 * math.log(scale))
            - 0.5 * (dof + 3.0) * np.log1p(d2 / (scale * dof)))


def _student_scale(d2: np.ndarray, logdet: np.ndarray, dof: float) -> Tuple[float, float]:
    """
    Return ``(negative log-likelihood, scale)`` of the ML scale of a t of ``dof``.

    Bounded Brent in ``log scale`` within 12 of ``log(median(d2) / 3)``: the same fit for a
    covariance ``c`` times larger (``scale / c``).
    """
    centre = math.log(max(float(np.median(d2)) / 3.0, 1e-300))
    found = optimize.minimize_scalar(
        lambda log_s: -float(np.sum(_student_log_density(d2, logdet, dof, math.exp(log_s)))),
        bounds=(centre - 12.0, centre + 12.0), method='bounded', options={'xatol': 1e-7})
    return float(found.fun), math.exp(found.x)


def _fit_student(d2: np.ndarray, logdet: np.ndarray) -> Tuple[float, float]:
    """
    Return the ML ``(dof, scale)`` of a Student-t given the Gaussian ``d2`` and ``logdet``.

    Profile likelihood: for each ``dof`` the best ``scale`` (bounded Brent in ``log scale``
    around ``median(d2) / 3``), then the best ``dof`` (bounded Brent in ``log(dof - 2)``,
    ``dof`` in 2.01 to 10^4). Both searches are bounded and start from the data's scale, so
    the fit is the same for a covariance ``c`` times larger (``scale / c``, same ``dof``).
    """
    def profile(log_excess: float) -> float:
        value = _student_scale(d2, logdet, 2.0 + math.exp(log_excess))[0]
        return value if math.isfinite(value) else 1e300

    found = optimize.minimize_scalar(profile, bounds=(math.log(0.01), math.log(1e4)),
                                     method='bounded', options={'xatol': 1e-6})
    dof = 2.0 + math.exp(found.x)
    return dof, _student_scale(d2, logdet, dof)[1]


def _heavy_tails(problem: PoseProblem, covariance: np.ndarray, train_covariance: List,
                 assignment: np.ndarray, kinds: np.ndarray,
                 levels: Sequence[float]) -> HeavyTails:
    """Per fold: fit the t on the training intervals, judge the test intervals."""
    residual = problem.residual
    log_density = np.empty(len(problem))
    inside = {level: np.zeros(len(problem), bool) for level in levels}
    dofs, scales = [], []
    for fold, train_cov in train_covariance:
        test = assignment == fold
        train = ~test
        d2_train, logdet_train = _mahalanobis(residual[train], train_cov)
        dof, scale = _fit_student(d2_train, logdet_train)
        dofs.append(dof)
        scales.append(scale)
        d2, logdet = _mahalanobis(residual[test], covariance[test])
        log_density[test] = _student_log_density(d2, logdet, dof, scale)
        for level in levels:  # d2 / (3 scale) is F(3, dof)
            inside[level][test] = d2 / (3.0 * scale) <= stats.f.ppf(level, 3, dof)
    coverage: Dict[str, Dict[float, Tuple[float, int]]] = {}
    means: Dict[str, float] = {}
    for index, kind in enumerate(JUDGE_KINDS + ('all',)):
        selected = np.ones(kinds.shape, bool) if kind == 'all' else kinds == index
        count = int(np.count_nonzero(selected))
        coverage[kind] = {level: (float(np.mean(inside[level][selected])) if count
                                  else math.nan, count) for level in levels}
        means[kind] = float(np.mean(log_density[selected])) if count else math.nan
    return HeavyTails(float(np.median(dofs)), float(np.median(scales)), log_density, means,
                      coverage)


def choose_distribution(problem: PoseProblem, heldout_covariance: np.ndarray,
                        heldout: Judgement, tails: HeavyTails) -> Tuple[str, float, str]:
    """
    Choose the node's distribution, normal or Student-t, by held-out log-likelihood.

    The t's ``(nu, s)`` are fitted by maximum likelihood on the **held-out** residuals: each
    interval's Gaussian ``d2`` and ``log det`` in ``heldout_covariance``, the covariance of the
    fold that did not see it (scale matrix ``s C``, ``nu`` clipped into the node's
    :data:`~motion_model_ros.params.STUDENT_T_DOF_RANGE`, ``s`` refitted if clipped). The
    residuals of the intervals a covariance was fitted on are smaller than those of new
    intervals (the fit adapts to them, by about the parameters per interval); fitted on them,
    ``s`` would be too small for the data the node will see, while on the held-out residuals
    ``(nu, s)`` describe how the fit's procedure predicts intervals it did not see. The node's
    t is variance-matched (:mod:`motion_model_ros.core.noise`): its covariance
    ``s nu / (nu - 2) C`` is linear in the alphas, so the alphas written are the full Gaussian
    fit's times ``k = s nu / (nu - 2)`` (and the reference noise is judged scaled alike). The
    t is chosen iff its held-out log-likelihood (per fold, :class:`HeavyTails`) beats the
    normal's.

    :return: ``(distribution, k, reason)``.
    """
    low, high = STUDENT_T_DOF_RANGE
    gain = tails.mean_log_density['all'] - heldout.mean_log_density['all']
    d2, logdet = _mahalanobis(problem.residual, heldout_covariance)
    dof, scale = _fit_student(d2, logdet)
    if not low <= dof <= high:
        dof = min(max(dof, low), high)
        scale = _student_scale(d2, logdet, dof)[1]
    factor = scale * dof / (dof - 2.0)
    figures = (f'held-out log-likelihood {gain:+.3f} per interval against the normal; '
               f'nu {dof:.3g} fitted on the held-out residuals')
    if math.isfinite(gain) and gain > 0.0 and dof < high:
        reason = (f'student_t chosen ({figures}; alphas x {factor:.3g}, the t of the same '
                  'variance)')
        return student_t(dof), factor, reason
    return 'normal', 1.0, f'normal chosen ({figures})'


def _mahalanobis(residual: np.ndarray,
                 covariance: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    cov = covariance + RIDGE * np.eye(3)
    solved = np.linalg.solve(cov, residual[..., None])[..., 0]
    return np.einsum('ni,ni->n', residual, solved), np.linalg.slogdet(cov)[1]


def pose_stage(problem: PoseProblem, kinds: np.ndarray, subset_mask: np.ndarray,
               excluded: Dict[str, int], *, starts: Sequence[Sequence[float]] = (),
               robust: bool = True, max_outlier_fraction: float = 0.05, folds: int = 5,
               block_length: int = 20, seed: int = 0,
               levels: Sequence[float] = JUDGE_LEVELS) -> PoseStage:
    """
    Fit in pose space on every interval, then judge every interval held out (blocked K-fold).

    Each fold refits (alphas and reference noise, from the full fit) on the other folds'
    contiguous blocks of ``block_length`` intervals; Nav2's defaults are judged with the same
    fold's reference noise, so that both are convolved alike.
    """
    fit = fit_pose(problem, starts=starts, robust=robust,
                   max_outlier_fraction=max_outlier_fraction)
    n = len(problem)
    folds = min(folds, max(2, n // max(problem.n_alphas + 2, 1)))
    assignment = _assign_folds(n, folds, block_length, seed)
    covariance = np.empty((n, 3, 3))
    nav2_covariance = np.empty((n, 3, 3))
    nav2 = np.full(problem.n_alphas, NAV2_DEFAULT_ALPHA)
    train_covariance = []
    for fold in range(folds):
        test = assignment == fold
        if not np.any(test):
            continue
        training = problem.subset(~test)
        part = fit_pose(training, starts=[fit.alphas], robust=robust,
                        max_outlier_fraction=max_outlier_fraction, uncertainty=False)
        held = problem.subset(test)
        covariance[test] = held.covariance(part.alphas, part.noise)
        nav2_covariance[test] = held.covariance(nav2, part.noise)
        train_covariance.append((fold, training.covariance(part.alphas, part.noise)))
    observed, mean = problem.observed, problem.mean
    heldout = judge(observed, mean, covariance, kinds, None, levels)
    tails = _heavy_tails(problem, covariance, train_covariance, assignment, np.asarray(kinds),
                         levels)
    distribution, factor, choice = choose_distribution(problem, covariance, heldout, tails)
    return PoseStage(fit=fit, heldout=heldout,
                     nav2=judge(observed, mean, nav2_covariance, kinds, None, levels),
                     subset=judge(observed, mean, covariance, kinds, None, levels,
                                  mask=subset_mask),
                     subset_mask=np.asarray(subset_mask, bool), excluded=dict(excluded),
                     folds=folds, block_length=block_length, heavy_tails=tails,
                     distribution=distribution, alpha_factor=factor, choice=choice)


def format_pose_stage(stage: PoseStage, units: Sequence[str]) -> List[str]:
    """Return the report's lines: the pose-space alphas and the every-interval table."""
    fit = stage.fit
    lines = [(f'pose-space fit on every interval ({fit.n_intervals}; the model convolved with '
              f'the reference noise, fitted jointly): {fit.seconds:.2f} s, '
              f'{fit.agreeing_starts}/{fit.starts} starts agree, converged={fit.converged}')]
    for j, alpha in enumerate(fit.alphas):
        se = fit.se_log[j]
        if fit.at_bound[j]:
            error = 'at its bound'
        elif math.isfinite(se):
            error = f'se(log) {se:.3f}'
        else:
            error = 'not determined by these data (the motions that excite it are missing)'
        lines.append(f'  alpha{j + 1} = {alpha:.4g}  {error}  [{units[j]}]')
    lines.append(f'  reference noise: {fit.noise}; outlier weight {fit.outlier_fraction:.2%}')
    excluded = ', '.join(f'{k} {v}' for k, v in sorted(stage.excluded.items())) or 'none'
    lines.append(f'every interval, held out ({stage.folds}-fold, blocks of '
                 f'{stage.block_length}); excluded (no reference to judge against): {excluded}')
    levels = list(stage.heldout.coverage['all'])
    head = '/'.join(f'{round(100 * lv)}' for lv in levels)
    lines.append(f'  kind          n  fitted {head}   Nav2 {head}   log-lik fitted / Nav2   '
                 f"noise-space fit's subset: n, fitted {head}")

    def cells(judgement: Union[Judgement, HeavyTails], kind: str) -> str:
        return '/'.join(f'{100 * judgement.coverage[kind][lv][0]:.0f}' for lv in levels)

    for kind in JUDGE_KINDS + ('all',):
        count = stage.heldout.coverage[kind][levels[0]][1]
        if count == 0:
            continue

        sub = stage.subset.coverage[kind][levels[0]][1]
        fitted_ll = stage.heldout.mean_log_density[kind]
        nav2_ll = stage.nav2.mean_log_density[kind]
        lines.append(f'  {kind:9s} {count:6d}  {cells(stage.heldout, kind):>14s}  '
                     f'{cells(stage.nav2, kind):>12s}   {fitted_ll:8.3f} / '
                     f'{nav2_ll:8.3f}   {sub:6d}  '
                     + (cells(stage.subset, kind) if sub else 'n/a'))
    tails = stage.heavy_tails
    if tails is not None:
        gain = tails.mean_log_density['all'] - stage.heldout.mean_log_density['all']
        lines.append(f'heavy tails: a Student-t in pose space (dof {tails.dof:.3g}, covariance x '
                     f'{tails.scale:.3g}, fitted per fold) changes the held-out log-likelihood '
                     f'by {gain:+.3f} per interval; coverage ' + ', '.join(
                         f'{kind} {cells(tails, kind)}' for kind in JUDGE_KINDS + ('all',)
                         if tails.coverage[kind][levels[0]][1]))
    if stage.choice:
        lines.append(f'noise distribution for the node: {stage.choice}')
    return lines


def region_inside(d2: np.ndarray, level: float) -> np.ndarray:
    """Whether each squared Mahalanobis distance is inside the Gaussian ``level``-region."""
    return d2 <= stats.chi2.ppf(level, 3)


__all__ = ['HeavyTails', 'PoseFit', 'PoseProblem', 'PoseStage', 'REFERENCE_VARIANCE_MAX',
           'VARIANCE_MIN', 'choose_distribution',
           'fit_pose', 'format_pose_stage', 'pose_stage',
           'odometry_pose_problem', 'region_inside', 'velocity_pose_problem']
