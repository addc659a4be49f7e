"""Core noise (Tables 5.2, 5.4): sampler moments, support and shape; densities; b2 edge cases."""

import math
import warnings

import numpy as np
import pytest
from scipy import integrate, stats

from motion_model_ros.core import noise
from motion_model_ros.core.noise import (log_prob_normal_distribution,
                                         log_prob_triangular_distribution,
                                         prob_normal_distribution, prob_triangular_distribution,
                                         sample_gaussian, sample_normal_distribution,
                                         sample_triangular_distribution)

# Every statistical check below is a two-sided test at this false-alarm probability; with the
# fixed seeds the outcome is deterministic, the threshold only fixes how wide a tolerance is.
P_MIN = 1e-3
Z = stats.norm.isf(P_MIN / 2.0)  # 3.29 standard errors

SQRT6 = math.sqrt(6.0)

# sampler, fourth moment over b2^2 (3 for a normal; 3 - 1.2/12 = 2.9 for the sum of 12
# uniforms; 3 - 1.2/2 = 2.4 for the sum of 2 uniforms: excess kurtosis of a uniform is -1.2 and
# cumulants add), support half-width in units of b = sqrt(b2)
SAMPLERS = [
    pytest.param(sample_gaussian, 3.0, math.inf, id='gaussian'),
    pytest.param(sample_normal_distribution, 2.9, 6.0, id='normal_12'),
    pytest.param(sample_triangular_distribution, 2.4, SQRT6, id='triangular'),
]


def irwin_hall_12_cdf(s):
    """Exact CDF of the sum of 12 U(0, 1): sum_k (-1)^k C(12, k) (s - k)^12 / 12!."""
    s = np.asarray(s, dtype=np.float64)
    lower = np.minimum(s, 12.0 - s)  # symmetric about 6: evaluate the smaller tail only
    lower = np.clip(lower, 0.0, 6.0)
    total = np.zeros_like(lower)
    for k in range(7):
        term = (-1) ** k * math.comb(12, k) * np.clip(lower - k, 0.0, None) ** 12
        total += term
    tail = total / math.factorial(12)
    return np.where(s <= 6.0, tail, 1.0 - tail)


def standardised_cdf(name):
    """CDF of the unit-variance distribution that ``name`` draws from."""
    if name == 'gaussian':
        return stats.norm.cdf
    if name == 'normal_12':
        return lambda x: irwin_hall_12_cdf(np.asarray(x) + 6.0)
    return stats.triang(c=0.5, loc=-SQRT6, scale=2.0 * SQRT6).cdf


@pytest.mark.parametrize('sampler, kurtosis, half_width', SAMPLERS)
def test_sampler_mean_variance_and_support(sampler, kurtosis, half_width):
    b2 = 0.37
    n = 1_000_000
    draws = sampler(b2, np.random.default_rng(11), size=n)
    assert draws.shape == (n,)
    # mean: standard error sqrt(b2 / n)
    assert abs(np.mean(draws)) <= Z * math.sqrt(b2 / n)
    # variance about the known mean 0: mean(x^2) has standard error sqrt((mu4 - b2^2) / n)
    # = b2 sqrt((kurtosis - 1) / n)
    assert abs(np.mean(draws * draws) - b2) <= Z * b2 * math.sqrt((kurtosis - 1.0) / n)
    b = math.sqrt(b2)
    assert np.max(np.abs(draws)) <= half_width * b
    if sampler is sample_triangular_distribution:
        # and the support is really reached: P(|x| > sqrt(6) b (1 - d)) = d^2 for the
        # triangular, so with d = 0.01 no draw beyond it has probability (1 - 1e-4)^1e6 = e^-100
        assert np.max(np.abs(draws)) >= 0.99 * half_width * b


@pytest.mark.parametrize('sampler, kurtosis, half_width', SAMPLERS)
def test_sampler_shape_kolmogorov_smirnov(sampler, kurtosis, half_width, request):
    b2 = 2.5
    draws = sampler(b2, np.random.default_rng(12), size=200_000)
    name = request.node.callspec.id
    result = stats.kstest(draws / math.sqrt(b2), standardised_cdf(name))
    assert result.pvalue >= P_MIN, result


def test_irwin_hall_reference_is_right():
    """The exact CDF used above: symmetric, F(6) = 1/2, and mean/variance 6 and 1."""
    assert irwin_hall_12_cdf(6.0) == pytest.approx(0.5, abs=1e-12)
    assert irwin_hall_12_cdf(0.0) == 0.0 and irwin_hall_12_cdf(12.0) == 1.0
    grid = np.linspace(0.0, 12.0, 24001)
    pdf = np.gradient(irwin_hall_12_cdf(grid), grid)
    assert integrate.trapezoid(grid * pdf, grid) == pytest.approx(6.0, abs=1e-6)
    assert integrate.trapezoid((grid - 6.0) ** 2 * pdf, grid) == pytest.approx(1.0, abs=1e-5)


@pytest.mark.parametrize('sampler, kurtosis, half_width', SAMPLERS)
def test_sampler_is_reproducible_and_scalar_in_scalar_out(sampler, kurtosis, half_width):
    first = sampler(0.5, np.random.default_rng(3), size=10)
    second = sampler(0.5, np.random.default_rng(3), size=10)
    np.testing.assert_array_equal(first, second)
    value = sampler(0.5, np.random.default_rng(3))
    assert isinstance(value, float)


@pytest.mark.parametrize('sampler, kurtosis, half_width', SAMPLERS)
def test_sampler_vectorised_over_b2(sampler, kurtosis, half_width):
    variances = np.array([0.0, 0.25, 4.0])
    n = 200_000
    b2 = np.repeat(variances, n)  # one draw per element of b2
    draws = sampler(b2, np.random.default_rng(5))
    assert draws.shape == b2.shape
    groups = draws.reshape(3, n)
    assert np.all(groups[0] == 0.0)
    for var, group in zip(variances[1:], groups[1:]):
        assert abs(np.mean(group * group) - var) <= Z * var * math.sqrt((kurtosis - 1.0) / n)
        assert np.max(np.abs(group)) <= half_width * math.sqrt(var)
    # b2 broadcasts against size
    draws = sampler(np.array([1.0, 0.0]), np.random.default_rng(5), size=(7, 2))
    assert draws.shape == (7, 2) and np.all(draws[:, 1] == 0.0) and np.all(draws[:, 0] != 0.0)


@pytest.mark.parametrize('name', noise.DISTRIBUTIONS + ('student_t:5.0',))
def test_zero_variance_no_nan_no_warning(name):
    with warnings.catch_warnings(), np.errstate(all='raise'):
        warnings.simplefilter('error')
        rng = np.random.default_rng(0)
        assert noise.sample(0.0, rng, name) == 0.0
        assert np.all(noise.sample(0.0, rng, name, size=100) == 0.0)
        assert np.all(noise.sample(np.zeros(5), rng, name) == 0.0)
        # densities are a Dirac: +inf at 0, 0 elsewhere; log-densities +inf / -inf
        assert noise.prob(0.0, 0.0, name) == math.inf
        assert noise.prob(0.1, 0.0, name) == 0.0
        assert noise.log_prob(0.0, 0.0, name) == math.inf
        assert noise.log_prob(-0.1, 0.0, name) == -math.inf
        values = noise.prob(np.array([0.0, 1.0, -1.0]), np.array([0.0, 0.0, 1.0]), name)
        assert values[0] == math.inf and values[1] == 0.0 and 0.0 < values[2] < 1.0


@pytest.mark.parametrize('b2', [-1.0, -1e-300, math.nan, np.array([1.0, -0.5]),
                                np.array([0.0, math.nan])])
def test_negative_or_nan_variance_rejected(b2):
    rng = np.random.default_rng(0)
    functions = [
        lambda: sample_gaussian(b2, rng), lambda: sample_normal_distribution(b2, rng),
        lambda: sample_triangular_distribution(b2, rng),
        lambda: prob_normal_distribution(0.0, b2), lambda: prob_triangular_distribution(0.0, b2),
        lambda: log_prob_normal_distribution(0.0, b2),
        lambda: log_prob_triangular_distribution(0.0, b2),
    ]
    for function in functions:
        with pytest.raises(ValueError):
            function()


def test_unknown_distribution_rejected():
    with pytest.raises(ValueError, match='unknown noise distribution'):
        noise.sample(1.0, np.random.default_rng(0), 'cauchy')
    with pytest.raises(ValueError, match='unknown noise distribution'):
        noise.prob(0.0, 1.0, 'gauss')


@pytest.mark.parametrize('b2', [1e-6, 0.3, 1.0, 17.0])
def test_densities_match_scipy(b2):
    sigma = math.sqrt(b2)
    a = sigma * np.linspace(-5.0, 5.0, 201)
    np.testing.assert_allclose(prob_normal_distribution(a, b2),
                               stats.norm.pdf(a, scale=sigma), rtol=1e-12, atol=0.0)
    triangular = stats.triang(c=0.5, loc=-SQRT6 * sigma, scale=2.0 * SQRT6 * sigma)
    np.testing.assert_allclose(prob_triangular_distribution(a, b2), triangular.pdf(a),
                               rtol=1e-12, atol=1e-12 / sigma)
    # the book's formula literally: max(0, 1/(sqrt(6) b) - |a| / (6 b2))
    literal = np.maximum(0.0, 1.0 / (SQRT6 * sigma) - np.abs(a) / (6.0 * b2))
    np.testing.assert_allclose(prob_triangular_distribution(a, b2), literal, rtol=1e-12,
                               atol=1e-12 / sigma)
    # normal_12 is evaluated as the Gaussian it approximates
    np.testing.assert_array_equal(noise.prob(a, b2, 'normal_12'), prob_normal_distribution(a, b2))


@pytest.mark.parametrize('b2', [1e-4, 0.3, 25.0])
def test_densities_integrate_to_one_with_variance_b2(b2):
    sigma = math.sqrt(b2)
    # normal: the trapezoid rule on a uniform grid of step h is exponentially accurate for a
    # Gaussian (Poisson summation: error ~ 2 exp(-2 pi^2 sigma^2 / h^2) = 2e-137 at h = sigma/4,
    # also with the factor a^2); truncating at 12 sigma drops erfc(12 / sqrt(2)) = 3.6e-33 of
    # the mass. What remains is rounding in the sum of ~200 terms: a few 1e-16.
    a = sigma * np.linspace(-12.0, 12.0, 97)
    for power, target in ((0, 1.0), (2, b2)):
        value = integrate.trapezoid(a ** power * prob_normal_distribution(a, b2), a)
        assert abs(value - target) <= 1e-13 * target
    # triangular: piecewise linear, support (-sqrt(6) b, sqrt(6) b), kink at 0; integrate the
    # pieces separately (Gauss-Kronrod is exact for polynomials of this degree) and check that
    # nothing lies outside the support
    edge = SQRT6 * sigma
    for power, target in ((0, 1.0), (2, b2)):
        value = sum(integrate.quad(lambda a: a ** power * prob_triangular_distribution(a, b2),
                                   lo, hi)[0] for lo, hi in ((-edge, 0.0), (0.0, edge)))
        assert value == pytest.approx(target, rel=1e-12)
    outside = np.array([-edge * (1 + 1e-9), edge * (1 + 1e-9), -10 * edge, 10 * edge])
    assert np.all(prob_triangular_distribution(outside, b2) == 0.0)


def test_log_densities_agree_and_do_not_underflow():
    b2 = 0.09
    sigma = math.sqrt(b2)
    a = sigma * np.linspace(-6.0, 6.0, 97)
    np.testing.assert_allclose(log_prob_normal_distribution(a, b2),
                               np.log(prob_normal_distribution(a, b2)), rtol=1e-13, atol=1e-13)
    inside = np.abs(a) < SQRT6 * sigma
    np.testing.assert_allclose(log_prob_triangular_distribution(a[inside], b2),
                               np.log(prob_triangular_distribution(a[inside], b2)),
                               rtol=1e-13, atol=1e-13)
    assert np.all(log_prob_triangular_distribution(a[~inside], b2) == -math.inf)
    # a = 100 sigma: exp(-5000) underflows to 0, its log must not
    far = 100.0 * sigma
    expected = -5000.0 - 0.5 * math.log(2.0 * math.pi * b2)
    assert prob_normal_distribution(far, b2) == 0.0
    assert log_prob_normal_distribution(far, b2) == pytest.approx(expected, rel=1e-14)
    assert log_prob_normal_distribution(1e6 * sigma, b2) == pytest.approx(
        -5e11 - 0.5 * math.log(2.0 * math.pi * b2), rel=1e-14)
    # triangular: just inside its edge the log is finite and matches log(1/(sqrt6 b) d / ...)
    d = 1e-9
    near_edge = SQRT6 * sigma * (1.0 - d)
    assert log_prob_triangular_distribution(near_edge, b2) == pytest.approx(
        math.log(d / (SQRT6 * sigma)), rel=1e-6)
    assert log_prob_triangular_distribution(far, b2) == -math.inf
    for name in noise.DISTRIBUTIONS + ('student_t:5.0',):
        assert noise.log_prob(0.1, b2, name) == pytest.approx(
            math.log(noise.prob(0.1, b2, name)), rel=1e-13)


def test_densities_vectorised_and_broadcast():
    a = np.linspace(-2.0, 2.0, 12).reshape(3, 4)
    b2 = np.array([0.5, 1.0, 2.0, 0.0])
    for function in (prob_normal_distribution, prob_triangular_distribution,
                     log_prob_normal_distribution, log_prob_triangular_distribution):
        result = function(a, b2)
        assert result.shape == (3, 4)
        for i in range(3):
            for j in range(4):
                assert result[i, j] == function(float(a[i, j]), float(b2[j]))
        assert isinstance(function(0.5, 1.0), float)


@pytest.mark.parametrize('b2', [0.0, 1.0])
def test_nan_argument_gives_nan_for_both_densities(b2):
    """
    A NaN error variable has no density: NaN, consistently for both distributions.

    (The motion models document 'NaN inputs give NaN', which rests on this.)
    """
    with np.errstate(all='ignore'):
        for function in (log_prob_normal_distribution, log_prob_triangular_distribution,
                         prob_normal_distribution, prob_triangular_distribution):
            assert math.isnan(function(math.nan, b2)), (function.__name__, b2)
