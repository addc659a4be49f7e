"""The variance-matched Student-t noise: densities, samplers, and the models that use it."""

import math

import numpy as np
import pytest
from scipy import integrate, stats

from motion_model_ros.core import noise
from motion_model_ros.core._kernels import draw_sampler_noise
from motion_model_ros.core.odometry_model import (log_motion_model_odometry, odometry_deltas,
                                                  odometry_variances,
                                                  sample_motion_model_odometry)
from motion_model_ros.core.velocity_model import (log_motion_model_velocity,
                                                  sample_motion_model_velocity,
                                                  velocity_inverse, velocity_variances)

N = 200_000


def _closed_form(a: float, b2: float, dof: float) -> float:
    """Return the module docstring's density, computed with math only."""
    c = dof - 2.0
    return (math.gamma(0.5 * (dof + 1.0)) / (math.gamma(0.5 * dof) * math.sqrt(math.pi * c * b2))
            * (1.0 + a * a / (c * b2)) ** (-0.5 * (dof + 1.0)))


@pytest.mark.parametrize('a, b2, dof', [(0.0, 0.3, 5.0), (0.5, 0.3, 5.0), (-2.0, 0.3, 5.0),
                                        (1.0, 4.0, 2.5), (3.0, 1.0, 30.0)])
def test_density_matches_closed_form(a, b2, dof):
    name = noise.student_t(dof)
    assert noise.prob(a, b2, name) == pytest.approx(_closed_form(a, b2, dof), rel=1e-12)
    assert noise.log_prob(a, b2, name) == pytest.approx(math.log(_closed_form(a, b2, dof)),
                                                        rel=1e-12, abs=1e-12)


@pytest.mark.parametrize('dof', [2.5, 5.0, 30.0])
def test_density_integrates_to_one_with_variance_b2(dof):
    name, b2 = noise.student_t(dof), 0.7
    mass = integrate.quad(lambda a: noise.prob(a, b2, name), -np.inf, np.inf)[0]
    variance = integrate.quad(lambda a: a * a * noise.prob(a, b2, name), -np.inf, np.inf,
                              limit=200)[0]
    assert mass == pytest.approx(1.0, abs=1e-8)
    assert variance == pytest.approx(b2, rel=1e-5 if dof > 3 else 2e-3)


def test_large_dof_tends_to_normal():
    # log t_nu - log N is O(1 / nu): nu times it converges (first order in 1 / nu)
    a = np.linspace(-4.0, 4.0, 17)
    normal = noise.log_prob(a, 1.3, 'normal')
    scaled = [dof * (noise.log_prob(a, 1.3, noise.student_t(dof)) - normal)
              for dof in (1e4, 1e6)]
    np.testing.assert_allclose(scaled[0], scaled[1], rtol=0.01, atol=1e-3)
    assert np.max(np.abs(scaled[1])) < 40.0  # so the difference at nu = 1e6 is < 4e-5


def test_joint_density_closed_form_and_diracs():
    dof, errors, b2 = 6.0, (0.3, -0.1, 0.05), (0.2, 0.01, 0.004)
    c = dof - 2.0
    q = sum(e * e / (c * v) for e, v in zip(errors, b2))
    expected = (math.lgamma(0.5 * (dof + 3)) - math.lgamma(0.5 * dof)
                - 1.5 * math.log(math.pi * c) - 0.5 * sum(math.log(v) for v in b2)
                - 0.5 * (dof + 3) * math.log1p(q))
    assert noise.log_prob_student_t_joint(errors, b2, dof) == pytest.approx(expected, rel=1e-13)
    # a Dirac component on its target leaves the univariate t of the other
    assert noise.log_prob_student_t_joint((0.3, 0.0), (0.2, 0.0), dof) == pytest.approx(
        noise.log_prob(0.3, 0.2, noise.student_t(dof)), rel=1e-13)
    assert noise.log_prob_student_t_joint((0.3, 0.1), (0.2, 0.0), dof) == -np.inf
    assert noise.log_prob_student_t_joint((0.0, 0.0), (0.0, 0.0), dof) == np.inf
    assert math.isnan(noise.log_prob_student_t_joint((math.nan, 0.1), (0.2, 0.1), dof))


def test_sampler_moments_and_shape():
    dof = 8.0
    rng = np.random.default_rng(7)
    draws = noise.sample(1.0, rng, noise.student_t(dof), size=N)
    kurtosis = 3.0 * (dof - 2.0) / (dof - 4.0)  # of the standardised t, dof > 4
    assert abs(np.mean(draws)) < 5.0 / math.sqrt(N)
    assert abs(np.var(draws) - 1.0) < 5.0 * math.sqrt((kurtosis - 1.0) / N)
    scale = math.sqrt((dof - 2.0) / dof)
    assert stats.kstest(draws, stats.t(dof, scale=scale).cdf).pvalue > 1e-3
    scaled = noise.sample(np.array([0.0, 4.0]), np.random.default_rng(7),
                          noise.student_t(dof), size=(3, 2))
    assert np.all(scaled[:, 0] == 0.0) and np.all(np.isfinite(scaled))


def test_models_share_one_mixing_variable_per_particle():
    dof = 12.0  # > 8: e1^2 e2^2 has a finite variance, so its sample mean has a standard error
    block = noise.standard_noise(np.random.default_rng(3), noise.student_t(dof), (3, N))
    squares = block * block
    # Cov(e1^2, e2^2) = E[(dof - 2)^2 / w^2] - 1 = 2 / (dof - 4) with w ~ chi2(dof); 0 for
    # independent errors
    covariance = np.mean(squares[0] * squares[1]) - np.mean(squares[0]) * np.mean(squares[1])
    # the estimate's standard error by the delta method (its influence function's spread)
    influence = squares[0] * squares[1] - squares[0] * np.mean(squares[1]) \
        - squares[1] * np.mean(squares[0])
    standard_error = math.sqrt(np.var(influence) / N)
    assert abs(covariance - 2.0 / (dof - 4.0)) < 5.0 * standard_error
    assert 2.0 / (dof - 4.0) > 10.0 * standard_error  # and distinguishable from independence
    prepared = draw_sampler_noise(np.random.default_rng(4), noise.student_t(dof), 40_000)
    drawn = sample_motion_model_velocity([0.5, 0.2], np.zeros((40_000, 3)), 0.1,
                                         [0.1] * 6, np.random.default_rng(4),
                                         noise.student_t(dof))
    again = sample_motion_model_velocity([0.5, 0.2], np.zeros((40_000, 3)), 0.1,
                                         [0.1] * 6, np.random.default_rng(99),
                                         noise.student_t(dof), prepared_noise=prepared)
    np.testing.assert_array_equal(drawn, again)


def _f_statistic_ks(q: np.ndarray, dof: float) -> float:
    """p-value of q = 3 (dof - 2) / dof F(3, dof), the shared-mixing t's statistic."""
    return stats.kstest(q * dof / (3.0 * (dof - 2.0)), stats.f(3, dof).cdf).pvalue


def test_velocity_sampler_and_density_agree():
    dof, n, dt, u = 5.0, 50_000, 0.1, np.array([0.8, 0.4])
    alphas = [0.05, 0.01, 0.02, 0.05, 0.01, 0.02]
    x_prev = np.zeros((n, 3))
    x_t = sample_motion_model_velocity(u, x_prev, dt, alphas, np.random.default_rng(11),
                                       noise.student_t(dof))
    v_hat, omega_hat, gamma_hat = velocity_inverse(x_t, x_prev, dt)
    errors = (u[0] - v_hat, u[1] - omega_hat, gamma_hat)
    variances = velocity_variances(u[0], u[1], alphas)
    q = sum(np.square(e) / v for e, v in zip(errors, variances))
    assert _f_statistic_ks(q, dof) > 1e-3
    log_p = log_motion_model_velocity(x_t[:5], u, x_prev[:5], dt, alphas, noise.student_t(dof))
    np.testing.assert_allclose(log_p, noise.log_prob_student_t_joint(
        [e[:5] for e in errors], variances, dof), rtol=1e-12)


def test_odometry_sampler_and_density_agree():
    dof, n = 4.0, 50_000
    u = np.array([[0.0, 0.0, 0.0], [1.0, 0.3, 0.4]])
    alphas = [0.02, 0.01, 0.01, 0.02]
    x_prev = np.zeros((n, 3))
    x_t = sample_motion_model_odometry(u, x_prev, alphas, np.random.default_rng(12),
                                       noise.student_t(dof))
    control = odometry_deltas(u[0], u[1])
    hypothesis = odometry_deltas(x_prev, x_t, 0.0)
    variances = odometry_variances(*control, alphas)
    errors = [c - h for c, h in zip(control, hypothesis)]
    q = sum(np.square(e) / v for e, v in zip(errors, variances))
    assert _f_statistic_ks(q, dof) > 1e-3
    log_p = log_motion_model_odometry(x_t[:5], u, x_prev[:5], alphas, noise.student_t(dof),
                                      variance_from='control')
    expected = noise.log_prob_student_t_joint([e[:5] for e in errors], variances, dof)
    # the reverse preimage (rot1 + pi, -trans, rot2 - pi) adds a polynomially small term
    np.testing.assert_allclose(log_p, expected, rtol=1e-6)


@pytest.mark.parametrize('name', ['student_t', 'student_t:2', 'student_t:1.5', 'student_t:x',
                                  'student_t:inf', 'student_t:nan'])
def test_bad_student_t_names_rejected(name):
    with pytest.raises(ValueError, match='student_t|Student-t'):
        noise.check_distribution(name)
