"""
The judge's own reference noise: independent of the alphas judged, so under-dispersion shows.

Synthetic odometry intervals (driving, turning in place, standing still) from the package's
sampler with true alphas ``A`` and Gaussian reference noise ``R`` at both ends (the data of
``test_pose``). Tolerances: 4 reported standard errors (noise) or 4 binomial standard errors
plus 1 point for the linearised cloud (coverage), never tuned.
"""

import dataclasses
import math

import numpy as np
import pytest

from motion_model_ros.calibration import judge as ev
from motion_model_ros.calibration import pose as cp
from motion_model_ros.calibration.judge_noise import judge_reference_noise

from .test_pose import odometry_data

Z4 = 4.0
ALPHAS = np.array([0.02, 0.005, 0.01, 0.002])
NOISE = ev.ReferenceNoise(0.01, 0.005)


def _binomial(level, count):
    return Z4 * math.sqrt(level * (1.0 - level) / count) + 0.01


def test_the_judges_noise_is_the_references_and_too_small_alphas_show_as_under_coverage():
    u, x_prev, x_t = odometry_data(11, 3000, ALPHAS, NOISE)
    problem = cp.odometry_pose_problem(u, x_prev, x_t, 0.01, True)
    kinds = ev.odometry_kinds(u, np.ones(len(problem)))
    found = judge_reference_noise(problem)  # the calibration's defaults: robust
    # within 4 of its standard errors of the true R (in log variance)
    truth = np.log([NOISE.position ** 2, NOISE.heading ** 2])
    estimate = np.log([found.normal.position ** 2, found.normal.heading ** 2])
    assert np.all(np.isfinite(found.se_log))
    assert np.all(np.abs(estimate - truth) < Z4 * found.se_log), \
        (estimate - truth) / found.se_log
    # Gaussian data: the judge's own t is no better than the normal beyond chance (twice the
    # log-likelihood gain below the 99.9 % point of chi-squared with 1 degree of freedom)
    scale = cp._student_scale(found.d2, found.logdet, found.dof)[1]
    gain = (float(np.sum(cp._student_log_density(found.d2, found.logdet, found.dof, scale)))
            - float(np.sum(-0.5 * (found.d2 + found.logdet) - 1.5 * math.log(2.0 * math.pi))))
    assert 2.0 * gain < 10.83
    driving = ev.JUDGE_KINDS.index('driving')
    count = int(np.count_nonzero(kinds == driving))
    assert count > 1000
    right = ev.judge(problem.observed, problem.mean, problem.covariance(ALPHAS, found.normal),
                     kinds, None)
    narrow = ev.judge(problem.observed, problem.mean,
                      problem.covariance(0.5 * ALPHAS, found.normal), kinds, None)
    for level in (0.5, 0.9):
        fraction = right.coverage['driving'][level][0]
        assert abs(fraction - level) < _binomial(level, count), (level, fraction)
        # half the alphas, the same noise: clearly under-covered
        assert narrow.coverage['driving'][level][0] < level - _binomial(level, count)
    assert right.mean_log_density['driving'] > narrow.mean_log_density['driving']
    # the per-model diagnostic instead absorbs the missing spread into the reference noise
    absorbed = ev.estimate_reference_noise(problem.observed, problem.mean,
                                           problem.covariance(0.5 * ALPHAS, None))
    assert math.log(absorbed.position ** 2) > truth[0] + Z4 * found.se_log[0]
    diagnostic = ev.judge(problem.observed, problem.mean,
                          problem.covariance(0.5 * ALPHAS, absorbed), kinds, None)
    assert diagnostic.coverage['driving'][0.5][0] > narrow.coverage['driving'][0.5][0]


def test_the_judges_noise_does_not_depend_on_the_alphas_under_test():
    """One estimate per problem: the same for any prediction judged (exact)."""
    u, x_prev, x_t = odometry_data(12, 600, ALPHAS, NOISE)
    problem = cp.odometry_pose_problem(u, x_prev, x_t, 0.01, True)
    first = judge_reference_noise(problem)
    again = judge_reference_noise(problem, starts=[0.5 * ALPHAS])
    # a further start does not move the maximum: ftol 1e-13 on the objective bounds the
    # parameters near the optimum to about its square root, 3e-7; 1e-6 relative
    np.testing.assert_allclose([again.normal.position, again.normal.heading],
                               [first.normal.position, first.normal.heading], rtol=1e-6)


def test_the_t_factor_is_one_for_residuals_of_the_variance_matched_t():
    """d^2 of 3-D residuals drawn from the node's t (nu 4, covariance I): s nu / (nu - 2) = 1."""
    u, x_prev, x_t = odometry_data(12, 600, ALPHAS, NOISE)
    first = judge_reference_noise(cp.odometry_pose_problem(u, x_prev, x_t, 0.01, True))
    rng = np.random.default_rng(5)
    n, nu = 20_000, 4.0
    # the variance-matched t: z sqrt((nu - 2) / W), W chi-squared with nu degrees of freedom
    x = rng.standard_normal((n, 3)) * np.sqrt((nu - 2.0) / rng.chisquare(nu, n))[:, None]
    drawn = dataclasses.replace(first, d2=np.einsum('ni,ni->n', x, x), logdet=np.zeros(n))
    # the information on log s per 3-D observation is at least p nu / (2 (nu + p + 2)) = 2/3:
    # 4 standard errors of log s
    assert abs(math.log(drawn.factor(nu))) < 4.0 / math.sqrt(n * 2.0 / 3.0)
    # and the t's reference noise is the normal's scaled by it (not by nu / (nu - 2) alone)
    assert drawn.for_distribution(nu).position == pytest.approx(drawn.normal.position,
                                                                rel=2.0 / math.sqrt(n * 2.0 / 3.0))
