"""
Maximum-likelihood alphas of a :class:`~.problem.NoiseProblem`, with their uncertainty.

L-BFGS-B in ``s = log(alpha)`` with the analytic gradient, from several starts; the
uncertainty from the inverse Hessian (numerical, from the analytic gradient) and a sandwich
estimate that stays honest when the model is wrong; profile-likelihood upper limits for
alphas at the lower bound.
"""

from dataclasses import dataclass
import math
import time
from typing import List, Optional, Sequence, Tuple, Union

import numpy as np
from numpy.typing import ArrayLike
from scipy import optimize, special, stats

from ..core.alphas import OdometryAlphas, OmniAlphas, VelocityAlphas
from ..core.noise import check_distribution, student_t_dof
from ..core.odometry_model import DEFAULT_MIN_TRANSLATION
from ..core.omni_model import DEFAULT_MIN_TRANSLATION as OMNI_MIN_TRANSLATION
from ..params import ALPHA_MAX  # the fit's bound is the node's limit: every fit loads
from .errors import CalibrationError
from .problem import (interval_log_likelihood, NoiseProblem, odometry_problem, omni_problem,
                      velocity_problem)

#: Nav2 AMCL's default for every alpha: the baseline the fit is compared against.
NAV2_DEFAULT_ALPHA = 0.2
#: Lower bound of every fitted alpha (``s = log(alpha) >= log(ALPHA_MIN)``); an alpha at the
#: bound is reported as consistent with 0.
ALPHA_MIN = 1e-9

_SQRT6 = math.sqrt(6.0)
_LOG6 = math.log(6.0)
_LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)
_TRIANGULAR_EDGE = 1e-3  # relative margin at the support's edge below which log p is linear
_ONE_SIDED_95 = 0.5 * stats.norm.ppf(0.95) ** 2  # log-likelihood drop of a 95 % upper limit


class _ErrorSet:
    """Per-component log-density of one preimage's errors as a function of the variance."""

    def __init__(self, errors: np.ndarray, active: np.ndarray, triangular: bool) -> None:
        self.active = active
        self.triangular = triangular
        self.e2 = np.where(active, np.square(errors), 0.0)
        if triangular:
            self.a = np.sqrt(self.e2)
            self.v0 = self.e2 * (1.0 + _TRIANGULAR_EDGE) / 6.0
            with np.errstate(divide='ignore', invalid='ignore'):
                b0 = np.sqrt(self.v0)
                g0 = self.a * (math.sqrt(1.0 + _TRIANGULAR_EDGE) - 1.0)
                self.l0 = np.where(self.a > 0, np.log(g0) - _LOG6 - np.log(self.v0), 0.0)
                self.d0 = np.where(self.a > 0, _SQRT6 / (2.0 * b0 * g0) - 1.0 / self.v0, 0.0)

    def terms(self, var: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        """
        Return ``(log p, d log p / d var)`` per component, ``(n, 3)`` each.

        Triangular noise: below ``(1 + 1e-3) e^2 / 6`` (just inside the support's edge) the
        log-density continues linearly (C1), so that the line search never meets ``-inf``;
        the optimum lies inside the support for data the model can produce.
        """
        with np.errstate(divide='ignore', invalid='ignore', over='ignore'):
            if not self.triangular:
                inv = 1.0 / var
                log_p = -0.5 * (self.e2 * inv + np.log(var)) - _LOG_SQRT_2PI
                d_log_p = 0.5 * (self.e2 * inv - 1.0) * inv
            else:
                inside = var > self.v0
                b = np.sqrt(var)
                g = _SQRT6 * b - self.a
                log_in = np.log(g) - _LOG6 - np.log(var)
                d_in = _SQRT6 / (2.0 * b * g) - 1.0 / var
                log_p = np.where(inside, log_in, self.l0 + self.d0 * (var - self.v0))
                d_log_p = np.where(inside, d_in, self.d0)
        return log_p * self.active, d_log_p * self.active


class _Objective:
    """Mean negative log-likelihood of a problem in ``theta = (log alphas[, logit eps])``."""

    def __init__(self, problem: NoiseProblem, distribution: str, robust: bool) -> None:
        self.problem = problem
        triangular = check_distribution(distribution) == 'triangular'
        self.robust = robust
        self.n = len(problem)
        self.p = problem.n_alphas
        self.features = problem.features
        active = np.any(problem.features != 0.0, axis=2)
        self.offset = (~active).astype(np.float64)  # variance 1 where none exists
        self.sets = [_ErrorSet(errors, active, triangular) for errors in problem.error_sets()]
        self.log_q = problem.log_outlier_density
        self.evaluations = 0

    def _model(self, alphas: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        """Return the model's log-density per interval and ``d/d var`` per component."""
        var = self.features @ alphas + self.offset
        log_p, d_log_p = self.sets[0].terms(var)
        model = np.sum(log_p, axis=1)
        if len(self.sets) == 2:
            log_p2, d_log_p2 = self.sets[1].terms(var)
            model2 = np.sum(log_p2, axis=1)
            both = np.logaddexp(model, model2)
            with np.errstate(invalid='ignore'):
                first = np.exp(model - both)
            first = np.where(np.isfinite(first), first, 1.0)
            d_log_p = first[:, None] * d_log_p + (1.0 - first)[:, None] * d_log_p2
            model = both
        return model, d_log_p

    def _mixture(self, theta: np.ndarray, model: np.ndarray
                 ) -> Tuple[np.ndarray, np.ndarray]:
        if not self.robust:
            return model, np.ones(self.n)
        t = theta[self.p]
        log_keep, log_eps = -np.logaddexp(0.0, t), -np.logaddexp(0.0, -t)
        total = np.logaddexp(log_keep + model, log_eps + self.log_q)
        return total, np.exp(log_keep + model - total)

    def per_interval(self, theta: np.ndarray) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return ``(L_i (n,), scores (n, len(theta)), model weight r_i (n,))``."""
        alphas = np.exp(theta[:self.p])
        model, d_log_p = self._model(alphas)
        total, weight = self._mixture(theta, model)
        scores = np.empty((self.n, theta.shape[0]))
        scores[:, :self.p] = np.einsum('nk,nkj->nj', d_log_p * weight[:, None],
                                       self.features) * alphas
        if self.robust:
            scores[:, self.p] = (1.0 - weight) - special.expit(theta[self.p])
        return total, scores, weight

    def __call__(self, theta: np.ndarray) -> Tuple[float, np.ndarray]:
        """Return the mean negative log-likelihood and its gradient."""
        self.evaluations += 1
        alphas = np.exp(theta[:self.p])
        model, d_log_p = self._model(alphas)
        total, weight = self._mixture(theta, model)
        gradient = np.empty(theta.shape[0])
        gradient[:self.p] = np.einsum('nk,nkj->j', d_log_p * weight[:, None],
                                      self.features) * alphas
        if self.robust:
            gradient[self.p] = np.sum(1.0 - weight) - self.n * special.expit(theta[self.p])
        value = -float(np.sum(total)) / self.n
        if not math.isfinite(value):
            return 1e300, np.zeros_like(theta)
        return value, -gradient / self.n


# --- the fit ----------------------------------------------------------------------------------

@dataclass
class AlphaFit:
    """
    Result of :func:`fit_alphas`.

    ``alphas``: the maximum-likelihood alphas; ``covariance``: inverse Hessian of the
    log-likelihood in ``log(alpha)`` space (rows of alphas at the bound are NaN);
    ``sandwich``: the misspecification-robust ``H^-1 J H^-1``; ``upper_limits``: one-sided
    95 % profile-likelihood upper limits of the alphas at the bound (NaN elsewhere);
    ``outlier_fraction``: the mixture weight of the outlier component; ``outliers``: mask of
    the intervals more likely outliers than not; ``log_likelihood``: of the fitted objective
    (with the outlier component if robust); ``model_log_likelihood``: of the model alone.
    """

    model: str
    distribution: str
    alphas: np.ndarray
    n_intervals: int
    log_likelihood: float
    model_log_likelihood: float
    covariance: Optional[np.ndarray]
    sandwich: Optional[np.ndarray]
    at_bound: np.ndarray
    upper_limits: np.ndarray
    outlier_fraction: float
    outliers: np.ndarray
    robust: bool
    converged: bool
    message: str
    starts: int
    agreeing_starts: int
    evaluations: int
    seconds: float

    def standard_errors(self, kind: str = 'hessian') -> np.ndarray:
        """Return the standard errors of ``log(alpha)`` (``'hessian'``/``'sandwich'``)."""
        matrix = self.covariance if kind == 'hessian' else self.sandwich
        if matrix is None:
            return np.full(self.alphas.shape, np.nan)
        with np.errstate(invalid='ignore'):
            return np.sqrt(np.diag(matrix))

    def interval(self, level: float = 0.95, kind: str = 'hessian'
                 ) -> Tuple[np.ndarray, np.ndarray]:
        """
        Two-sided ``level`` confidence interval of each alpha: ``alpha exp(+-z se_log)``.

        An alpha at the bound gets ``[0, upper limit]`` (the 95 % one-sided profile limit).
        """
        z = stats.norm.ppf(0.5 + 0.5 * level)
        se = self.standard_errors(kind)
        low = self.alphas * np.exp(-z * se)
        high = self.alphas * np.exp(z * se)
        low = np.where(self.at_bound, 0.0, low)
        high = np.where(self.at_bound, self.upper_limits, high)
        return low, high

    def alphas_object(self) -> Union[OdometryAlphas, VelocityAlphas, OmniAlphas]:
        """Return the alphas as the model's value object (omni: Nav2's five, or six)."""
        values = [0.0 if bound else float(a) for a, bound in zip(self.alphas, self.at_bound)]
        if self.model == 'omni':
            return OmniAlphas.coerce(values)
        return OdometryAlphas(*values) if self.model == 'odometry' else VelocityAlphas(*values)


def moment_alphas(problem: NoiseProblem) -> np.ndarray:
    """
    Method-of-moments alphas: non-negative least squares of ``errors^2`` on the features.

    Two passes (rows scaled by their feature norm, then by the predicted variance, errors
    clipped at 30 predicted standard deviations); a start for :func:`fit_alphas`.
    """
    rows = problem.features.reshape(-1, problem.n_alphas)
    target = np.square(problem.errors).reshape(-1)
    keep = np.any(rows != 0.0, axis=1)
    rows, target = rows[keep], target[keep]
    if rows.shape[0] == 0:
        return np.full(problem.n_alphas, NAV2_DEFAULT_ALPHA)
    scale = 1.0 / np.linalg.norm(rows, axis=1)
    alphas = _nnls(rows * scale[:, None], target * scale)
    predicted = rows @ alphas
    positive = predicted > 0.0
    if np.any(positive):
        floor = np.median(predicted[positive]) * 1e-6
        predicted = np.maximum(predicted, floor)
        scale = 1.0 / predicted
        alphas = _nnls(rows * scale[:, None], np.minimum(target, 900.0 * predicted) * scale)
    return alphas


def _nnls(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    q, r = np.linalg.qr(a)
    try:
        solution, _ = optimize.nnls(r, q.T @ b)
    except RuntimeError:
        solution = np.full(a.shape[1], NAV2_DEFAULT_ALPHA)
    return solution


def fit_alphas(problem: NoiseProblem, distribution: str = 'normal', *, robust: bool = True,
               starts: Optional[Sequence[Sequence[float]]] = None, uncertainty: bool = True,
               alpha_min: float = ALPHA_MIN, alpha_max: float = ALPHA_MAX,
               max_outlier_fraction: float = 0.05) -> AlphaFit:
    """
    Maximum-likelihood alphas of a :class:`NoiseProblem`.

    L-BFGS-B with the analytic gradient in ``s = log(alpha)``, ``alpha_min <= alpha <=
    alpha_max``, from several starts (the moment estimate, it times 10 and 1/10, the Nav2
    defaults, and any ``starts`` given); the best optimum wins and ``agreeing_starts`` counts
    the starts that reached it. With ``robust`` a uniform outlier component over the error box
    is mixed in with a fitted weight ``eps <= max_outlier_fraction`` (default 5 %: slips and
    kidnappings are rare; a larger misfit is a systematic error, and the alphas must grow to
    cover it, or the node's cloud would miss the truth that often).

    :param uncertainty: compute the Hessian, sandwich and profile limits (skip for speed).
    """
    check_distribution(distribution)
    if student_t_dof(distribution) is not None:
        raise CalibrationError('the Student-t is fitted in pose space, beside the normal '
                               "(fit_space 'pose'); the noise-space fit takes normal or "
                               'triangular')
    distribution = 'normal' if distribution == 'normal_12' else distribution
    if len(problem) < problem.n_alphas:
        raise CalibrationError(f'{len(problem)} intervals cannot determine '
                               f'{problem.n_alphas} alphas')
    began = time.perf_counter()
    objective = _Objective(problem, distribution, robust)
    p = problem.n_alphas
    s_low, s_high = math.log(alpha_min), math.log(alpha_max)
    bounds = [(s_low, s_high)] * p
    if robust:
        bounds.append((special.logit(1e-6), special.logit(max_outlier_fraction)))
    candidates: List[np.ndarray] = []
    if starts is not None:
        candidates.extend(np.asarray(start, dtype=np.float64) for start in starts)
    moment = moment_alphas(problem)
    candidates.extend([moment, moment * 10.0, moment / 10.0,
                       np.full(p, NAV2_DEFAULT_ALPHA)])
    results = []
    for start in candidates:
        theta0 = np.log(np.clip(start, alpha_min, alpha_max))
        if robust:
            theta0 = np.append(theta0, special.logit(0.01))
        result = optimize.minimize(objective, theta0, jac=True, method='L-BFGS-B',
                                   bounds=bounds,
                                   options={'maxiter': 2000, 'ftol': 1e-14, 'gtol': 1e-10,
                                            'maxls': 50})
        results.append(result)
    best = min(results, key=lambda r: r.fun)
    tolerance = 1e-7 * max(1.0, abs(best.fun))
    agreeing = sum(1 for r in results if r.fun - best.fun <= tolerance)
    theta = best.x
    totals, _, weight = objective.per_interval(theta)
    at_bound = theta[:p] <= s_low + 1e-6
    alphas = np.exp(theta[:p])
    model_ll = float(np.sum(interval_log_likelihood(problem, alphas, distribution)))
    covariance = sandwich = None
    upper = np.full(p, np.nan)
    if uncertainty:
        covariance, sandwich = _curvature(objective, theta, at_bound, bounds)
        for j in np.flatnonzero(at_bound):
            upper[j] = _profile_upper(objective, theta, int(j), bounds, best.fun)
    eps = float(special.expit(theta[p])) if robust else 0.0
    return AlphaFit(
        model=problem.model, distribution=distribution, alphas=alphas,
        n_intervals=len(problem), log_likelihood=float(np.sum(totals)),
        model_log_likelihood=model_ll, covariance=covariance, sandwich=sandwich,
        at_bound=at_bound, upper_limits=upper, outlier_fraction=eps,
        outliers=weight < 0.5, robust=robust, converged=bool(best.success),
        message=str(best.message), starts=len(results), agreeing_starts=agreeing,
        evaluations=objective.evaluations, seconds=time.perf_counter() - began)


def _curvature(objective: _Objective, theta: np.ndarray, at_bound: np.ndarray,
               bounds: Sequence[Tuple[float, float]]) -> Tuple[np.ndarray, np.ndarray]:
    """Inverse Hessian and sandwich covariance of ``log(alpha)`` (free parameters only)."""
    p = objective.p
    free = np.flatnonzero(~at_bound)
    if objective.robust:
        t_low = bounds[p][0]
        if theta[p] > t_low + 1e-6 and theta[p] < bounds[p][1] - 1e-6:
            free = np.append(free, p)  # the outlier weight is a nuisance parameter
    n = objective.n
    hessian = np.zeros((free.size, free.size))
    for column, j in enumerate(free):
        h = 1e-4
        plus, minus = theta.copy(), theta.copy()
        plus[j] += h
        minus[j] -= h
        g_plus = objective(plus)[1]
        g_minus = objective(minus)[1]
        hessian[:, column] = (g_plus[free] - g_minus[free]) * n / (2.0 * h)
    hessian = 0.5 * (hessian + hessian.T)
    covariance = np.full((p, p), np.nan)
    sandwich = np.full((p, p), np.nan)
    if free.size == 0:
        return covariance, sandwich
    try:
        inverse = np.linalg.inv(hessian)
    except np.linalg.LinAlgError:
        inverse = np.linalg.pinv(hessian)
    _, scores, _ = objective.per_interval(theta)
    meat = scores[:, free].T @ scores[:, free]
    robust_cov = inverse @ meat @ inverse
    alpha_rows = free < p
    index = free[alpha_rows]
    covariance[np.ix_(index, index)] = inverse[np.ix_(alpha_rows, alpha_rows)]
    sandwich[np.ix_(index, index)] = robust_cov[np.ix_(alpha_rows, alpha_rows)]
    return covariance, sandwich


def _profile_upper(objective: _Objective, theta: np.ndarray, j: int,
                   bounds: Sequence[Tuple[float, float]], best_value: float) -> float:
    """One-sided 95 % profile-likelihood upper limit of alpha ``j`` (at its lower bound)."""
    n = objective.n
    target = best_value + _ONE_SIDED_95 / n  # mean objective is -LL / n

    def profile(s_j: float, start: np.ndarray) -> Tuple[float, np.ndarray]:
        fixed = list(bounds)
        fixed[j] = (s_j, s_j)
        x0 = start.copy()
        x0[j] = s_j
        result = optimize.minimize(objective, x0, jac=True, method='L-BFGS-B', bounds=fixed,
                                   options={'maxiter': 500, 'ftol': 1e-13, 'gtol': 1e-9})
        return result.fun, result.x

    low, high = bounds[j][0], bounds[j][0]
    start = theta.copy()
    value = best_value
    step = 1.0
    while value <= target and high < bounds[j][1]:  # bracket: walk up in log steps
        low = high
        high = min(bounds[j][1], max(high + step, math.log(1e-6)))
        step *= 2.0
        value, start_high = profile(high, start)
        if value <= target:
            start = start_high
    if value <= target:
        return float(math.exp(bounds[j][1]))
    for _ in range(30):
        middle = 0.5 * (low + high)
        value, x = profile(middle, start)
        if value <= target:
            low, start = middle, x
        else:
            high = middle
        if high - low < 1e-3:
            break
    return float(math.exp(high))


def fit_odometry_alphas(u: ArrayLike, x_prev: ArrayLike, x_t: ArrayLike,
                        distribution: str = 'normal', *,
                        min_translation: float = DEFAULT_MIN_TRANSLATION,
                        fold_reverse: bool = True, reference_min_translation: float = 0.0,
                        robust: bool = True, uncertainty: bool = True) -> AlphaFit:
    """
    Fit the odometry model's alpha1..alpha4 to intervals (see :func:`odometry_problem`).

    ``u`` ``(n, 2, 3)``: odometry pose pairs; ``x_prev``, ``x_t`` ``(n, 3)``: reference poses.
    """
    problem = odometry_problem(u, x_prev, x_t, min_translation=min_translation,
                               fold_reverse=fold_reverse,
                               reference_min_translation=reference_min_translation)
    return fit_alphas(problem, distribution, robust=robust, uncertainty=uncertainty)


def fit_omni_alphas(u: ArrayLike, x_prev: ArrayLike, x_t: ArrayLike,
                    distribution: str = 'normal', *, separate_strafe_alpha: bool = False,
                    min_translation: float = OMNI_MIN_TRANSLATION, robust: bool = True,
                    uncertainty: bool = True) -> AlphaFit:
    """
    Fit the omni model's alpha1..alpha5 (or ..alpha6) to intervals (see :func:`omni_problem`).

    ``u`` ``(n, 2, 3)``: odometry pose pairs; ``x_prev``, ``x_t`` ``(n, 3)``: reference poses.
    """
    problem = omni_problem(u, x_prev, x_t, separate_strafe_alpha=separate_strafe_alpha,
                           min_translation=min_translation)
    return fit_alphas(problem, distribution, robust=robust, uncertainty=uncertainty)


def fit_velocity_alphas(u: ArrayLike, dt: float, x_prev: ArrayLike, x_t: ArrayLike,
                        distribution: str = 'normal', *,
                        robust: bool = True, uncertainty: bool = True) -> AlphaFit:
    """
    Fit the velocity model's alpha1..alpha6 to intervals (see :func:`velocity_problem`).

    ``u`` ``(n, 2)``: ``(v m/s, omega rad/s)`` held for ``dt`` s; ``x_prev``, ``x_t`` ``(n, 3)``.
    """
    return fit_alphas(velocity_problem(u, dt, x_prev, x_t), distribution, robust=robust,
                      uncertainty=uncertainty)
