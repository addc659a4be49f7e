"""
The alpha fit: gradient, recovery, honest uncertainty, coverage, the bound, outliers, speed.

Every tolerance is derived from a reported standard error or a binomial standard error,
never tuned.
"""

import math
import time

import numpy as np
import pytest
from scipy import stats

from motion_model_ros import calibration as cal
from motion_model_ros.calibration.fit import _Objective

from .synthetic import (ODOMETRY_SETTINGS, odometry_intervals, problem_for, VELOCITY_SETTINGS,
                        Z4)


@pytest.mark.parametrize('distribution', ['normal', 'triangular'])
@pytest.mark.parametrize('robust', [False, True])
def test_analytic_gradient_matches_finite_differences(distribution, robust):
    problem = problem_for('odometry', 500, ODOMETRY_SETTINGS[0], distribution, seed=3)
    objective = _Objective(problem, distribution, robust)
    theta = np.log(np.array(ODOMETRY_SETTINGS[0]) * 1.3)
    if robust:
        theta = np.append(theta, -4.0)
    _, gradient = objective(theta)
    h = 1e-6
    numeric = [(objective(theta + h * e)[0] - objective(theta - h * e)[0]) / (2 * h)
               for e in np.eye(theta.size)]
    np.testing.assert_allclose(gradient, numeric, rtol=1e-4, atol=1e-7)


@pytest.mark.parametrize('model,alphas', [('odometry', a) for a in ODOMETRY_SETTINGS]
                         + [('velocity', a) for a in VELOCITY_SETTINGS])
@pytest.mark.parametrize('distribution', ['normal', 'triangular'])
def test_fit_recovers_alphas_with_error_shrinking_as_predicted(model, alphas, distribution):
    """
    Within 4 reported standard errors at n and 4n; the errors shrink as predicted.

    Normal noise is a regular model: the information grows like n, standard errors halve at
    4n. Triangular noise is not (the density vanishes linearly at the support's edge, the
    Fisher information diverges logarithmically, the estimate converges like
    1/sqrt(n log n)), so its errors shrink at least as fast; the observed information, which
    the interval uses, follows that.
    """
    errors = {}
    for n in (1500, 6000):
        fit = cal.fit_alphas(problem_for(model, n, alphas, distribution, seed=n), distribution)
        se = fit.standard_errors()
        assert not np.any(fit.at_bound)
        z = (np.log(fit.alphas) - np.log(alphas)) / se
        assert np.all(np.abs(z) < Z4), (n, fit.alphas, se, z)
        errors[n] = se
        assert fit.converged and fit.agreeing_starts >= 2
    # information grows linearly with n: standard errors halve at 4n (to within the
    # sampling variation of the observed information, well under 25 %)
    ratio = errors[1500] / errors[6000]
    if distribution == 'normal':
        assert np.all((ratio > 1.5) & (ratio < 2.5)), ratio
    else:
        assert np.all(ratio > 1.5), ratio


@pytest.mark.parametrize('model,distribution', [('odometry', 'normal'),
                                                ('velocity', 'triangular')])
def test_reported_intervals_cover_the_truth_at_the_stated_rate(model, distribution):
    """40 repetitions: 95 % and 68 % intervals contain the true alphas about that often."""
    alphas = ODOMETRY_SETTINGS[0] if model == 'odometry' else VELOCITY_SETTINGS[0]
    repetitions = 40
    inside95, inside68 = [], []
    for repetition in range(repetitions):
        fit = cal.fit_alphas(problem_for(model, 600, alphas, distribution, 100 + repetition),
                             distribution)
        low, high = fit.interval(0.95)
        inside95.append((low <= alphas) & (np.array(alphas) <= high))
        low, high = fit.interval(0.6827)
        inside68.append((low <= alphas) & (np.array(alphas) <= high))
    inside95, inside68 = np.array(inside95), np.array(inside68)
    # binomial tolerance, 3 standard errors of a rate over the 40 repetitions (the alphas of
    # one repetition are correlated, so 40 and not 40 p independent trials)
    for rate, inside in ((0.95, inside95), (0.6827, inside68)):
        tolerance = 3.0 * math.sqrt(rate * (1.0 - rate) / repetitions)
        pooled = float(np.mean(inside))
        assert abs(pooled - rate) <= tolerance, (rate, pooled, np.mean(inside, axis=0))
    per_alpha = np.sum(inside95, axis=0)
    assert np.all(per_alpha >= stats.binom.ppf(1e-4, repetitions, 0.95)), per_alpha


def test_alpha_of_zero_hits_the_bound_with_an_upper_limit():
    alphas = (0.05, 0.0, 0.02, 0.005)
    problem = problem_for('odometry', 3000, alphas, 'normal', seed=7)
    fit = cal.fit_alphas(problem, 'normal')
    assert fit.at_bound[1] and not np.any(fit.at_bound[[0, 2, 3]])
    low, high = fit.interval(0.95)
    assert low[1] == 0.0 and cal.ALPHA_MIN < high[1] < 1e-3
    assert fit.alphas_object().alpha2 == 0.0


@pytest.mark.parametrize('model,distribution', [('odometry', 'normal'),
                                                ('odometry', 'triangular'),
                                                ('velocity', 'normal')])
def test_fitted_clouds_cover_held_out_truths(model, distribution):
    """90 % regions contain 90 +- 3 % of held-out truths; 3 points >= 3 binomial SE at n=1000."""
    held_out = 1000
    assert 3.0 * math.sqrt(0.9 * 0.1 / held_out) <= 0.03
    alphas = ODOMETRY_SETTINGS[0] if model == 'odometry' else VELOCITY_SETTINGS[0]
    train = problem_for(model, 4000, alphas, distribution, seed=11)
    test = problem_for(model, held_out, alphas, distribution, seed=12)
    fit = cal.fit_alphas(train, distribution, uncertainty=False)
    statistic = cal.noise_statistic(test, fit.alphas)
    for level in (0.5, 0.9, 0.99):
        inside = float(np.mean(statistic <= cal.region_threshold(distribution, level)))
        tolerance = max(3.0 * math.sqrt(level * (1 - level) / held_out), 0.01)
        assert abs(inside - level) <= max(tolerance, 0.03 if level == 0.9 else 0), \
            (level, inside)


def test_outliers_are_detected_and_do_not_drag_the_fit():
    alphas = ODOMETRY_SETTINGS[0]
    rng = np.random.default_rng(21)
    u, x_prev, x_t = odometry_intervals(3000, alphas, 'normal', rng)
    kidnapped = rng.choice(3000, 30, replace=False)
    x_t = x_t.copy()
    x_t[kidnapped, :2] += rng.uniform(-2.0, 2.0, (30, 2))  # wheel slip / kidnapping
    x_t[kidnapped, 2] = rng.uniform(-math.pi, math.pi, 30)
    problem = cal.odometry_problem(u, x_prev, x_t)
    robust = cal.fit_alphas(problem, 'normal', robust=True)
    plain = cal.fit_alphas(problem, 'normal', robust=False)
    z = (np.log(robust.alphas) - np.log(alphas)) / robust.standard_errors()
    assert np.all(np.abs(z) < Z4), z
    assert set(kidnapped) <= set(np.flatnonzero(robust.outliers))
    assert np.count_nonzero(robust.outliers) <= 30 + 10
    z_plain = (np.log(plain.alphas) - np.log(alphas)) / plain.standard_errors()
    assert np.max(np.abs(z_plain)) > Z4  # without the outlier component the fit is dragged


def test_fit_is_fast_for_1e5_intervals():
    problem = problem_for('odometry', 100_000, ODOMETRY_SETTINGS[0], 'normal', seed=31)
    began = time.perf_counter()
    fit = cal.fit_alphas(problem, 'normal')
    seconds = time.perf_counter() - began
    print(f'fit of 1e5 odometry intervals: {seconds:.2f} s, {fit.evaluations} evaluations')
    assert seconds < 30.0  # typically 2 to 5 s on a shared core
    z = (np.log(fit.alphas) - np.log(ODOMETRY_SETTINGS[0])) / fit.standard_errors()
    assert np.all(np.abs(z) < Z4)
