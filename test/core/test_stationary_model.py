"""Core stationary model (Beluga's StationaryModel as a random walk): diffusion, density."""

import math

import numpy as np
import pytest
from scipy import stats

from density_checks import (assert_agreement, assert_zero_mean_with_variance, chi_square,
                            integral_over_poses, KURTOSIS, SUB)

from motion_model_ros.core import draw_sampler_noise, noise, reference
from motion_model_ros.core.alphas import StationaryDiffusion
from motion_model_ros.core.stationary_model import (log_motion_model_stationary,
                                                    motion_model_stationary,
                                                    sample_motion_model_stationary)

P_MIN = 1e-3
Z = stats.norm.isf(P_MIN / 2.0)
ANISOTROPIC = (0.004, 0.001, 0.002)  # m^2/s, m^2/s, rad^2/s
ISOTROPIC = (0.002, 0.002, 0.001)


def wrap(angle):
    return (np.asarray(angle) + math.pi) % (2.0 * math.pi) - math.pi


def body_errors(cloud, start):
    """Return the displacement along and across each start heading, and the wrapped turn."""
    d = cloud[:, :2] - start[:, :2]
    cos_theta, sin_theta = np.cos(start[:, 2]), np.sin(start[:, 2])
    return (d[:, 0] * cos_theta + d[:, 1] * sin_theta, d[:, 1] * cos_theta - d[:, 0] * sin_theta,
            wrap(cloud[:, 2] - start[:, 2]))


def spread_start(n, seed=60):
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(-3.0, 3.0, (n, 2)), rng.uniform(-math.pi, math.pi, n)])


def test_zero_dt_and_zero_diffusion_leave_the_poses_unchanged():
    start = np.array([[1.0, 2.0, 3.0], [0.5, -0.5, 4.0]])
    rng = np.random.default_rng(61)
    result = sample_motion_model_stationary(0.0, start, ANISOTROPIC, rng)
    np.testing.assert_array_equal(result[:, :2], start[:, :2])
    np.testing.assert_allclose(result[:, 2], [3.0, 4.0 - 2 * math.pi], rtol=0, atol=1e-15)
    assert rng.standard_normal() == np.random.default_rng(61).standard_normal()  # no draws
    still = sample_motion_model_stationary(5.0, start, (0.0, 0.0, 0.0), rng)
    np.testing.assert_allclose(still, result, rtol=0, atol=1e-15)
    assert motion_model_stationary(start[0], 0.0, start[0], ANISOTROPIC) == math.inf  # Dirac
    assert motion_model_stationary(start[0] + [1e-9, 0, 0], 0.0, start[0], ANISOTROPIC) == 0.0


@pytest.mark.parametrize('diffusion', [ANISOTROPIC, ISOTROPIC])
def test_sampler_moves_by_the_standard_draws_in_the_particle_frame(diffusion):
    """Exact: the three standard draws scaled by sqrt(q dt) (rotated into the heading)."""
    start = spread_start(500)
    dt = 0.7
    result = sample_motion_model_stationary(dt, start, diffusion, np.random.default_rng(62),
                                            'triangular')
    standard = draw_sampler_noise(np.random.default_rng(62), 'triangular', 500).reshape(3, 500)
    expected = standard * np.sqrt(np.array(diffusion) * dt)[:, None]
    errors = body_errors(result, start)
    for got, want in zip(errors, expected):
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-14)
    oracle = np.array([reference.stationary_step(pose, dt, diffusion, draws)
                       for pose, draws in zip(start, standard.T)])
    np.testing.assert_allclose(result[:, :2], oracle[:, :2], rtol=0, atol=1e-14)
    assert np.max(np.abs(wrap(result[:, 2] - oracle[:, 2]))) <= 1e-14


@pytest.mark.parametrize('distribution', ['normal', 'normal_12', 'triangular'])
@pytest.mark.parametrize('diffusion', [ANISOTROPIC, ISOTROPIC])
def test_sampler_draws_variance_rate_times_dt(distribution, diffusion):
    n, dt = 200_000, 2.5
    start = spread_start(n)
    cloud = sample_motion_model_stationary(dt, start, diffusion, np.random.default_rng(63),
                                           distribution)
    errors = body_errors(cloud, start)
    # the isotropic Gaussian is drawn in the world frame: in the body frame it has the same
    # variances and is still independent (a rotation of a circular Gaussian)
    assert_zero_mean_with_variance(errors, tuple(q * dt for q in diffusion),
                                   KURTOSIS[distribution])


def test_variance_grows_linearly_with_time_whatever_the_rate():
    """Ten updates of 0.1 s spread the cloud as one of 1 s (isotropic Gaussian: exactly)."""
    n = 200_000
    start = spread_start(n)
    once = sample_motion_model_stationary(1.0, start, ISOTROPIC, np.random.default_rng(64))
    often = start.copy()
    rng = np.random.default_rng(65)
    for _ in range(10):
        sample_motion_model_stationary(0.1, often, ISOTROPIC, rng, out=often)
    for a, b in zip(body_errors(once, start), body_errors(often, start)):
        # independent clouds: the sample variances differ by < Z sqrt(2 (s1^4 + s2^4) / n)
        tolerance = Z * math.sqrt(2.0 * (np.var(a) ** 2 + np.var(b) ** 2) / n)
        assert abs(np.var(a) - np.var(b)) <= tolerance
    # while Beluga's fixed 0.02 per update would differ by the factor 10 in variance


def test_prepared_noise_and_in_place_are_identical():
    start = spread_start(40_000)  # three blocks
    inline = sample_motion_model_stationary(0.3, start, ANISOTROPIC, np.random.default_rng(66))
    rng = np.random.default_rng(66)
    prepared = draw_sampler_noise(rng, 'normal', start.shape[0])
    in_place = start.copy()
    sample_motion_model_stationary(0.3, in_place, ANISOTROPIC, rng, out=in_place,
                                   prepared_noise=prepared)
    np.testing.assert_array_equal(in_place, inline)


@pytest.mark.parametrize('distribution', ['normal', 'triangular'])
def test_density_is_the_product_of_the_body_frame_error_densities(distribution):
    rng = np.random.default_rng(67)
    x_prev = spread_start(300, 68)
    dt = 1.5
    x_t = x_prev + rng.normal(0.0, 0.05, x_prev.shape)
    got = motion_model_stationary(x_t, dt, x_prev, ANISOTROPIC, distribution, jacobian=True)
    expected = np.ones(300)
    for error, q in zip(body_errors(x_t, x_prev), ANISOTROPIC):
        expected *= noise.prob(error, q * dt, distribution)
    np.testing.assert_allclose(got, expected, rtol=1e-12)
    assert np.count_nonzero(expected) > 100
    np.testing.assert_allclose(log_motion_model_stationary(x_t, dt, x_prev, ANISOTROPIC,
                                                           distribution)[expected > 0],
                               np.log(expected[expected > 0]), rtol=1e-12)


def stationary_case(dt, diffusion, distribution, start=(2.0, -1.0, 0.5)):
    start = np.array(start)

    def sampler(n, seed):
        return sample_motion_model_stationary(dt, np.tile(start, (n, 1)), diffusion,
                                              np.random.default_rng(seed), distribution)

    def density(poses):
        return motion_model_stationary(poses, dt, start, diffusion, distribution,
                                       jacobian=True)

    return sampler, density


@pytest.mark.parametrize('distribution', ['normal', 'triangular'])
@pytest.mark.parametrize('diffusion', [ANISOTROPIC, ISOTROPIC])
def test_density_over_poses_integrates_to_one(diffusion, distribution):
    sampler, density = stationary_case(2.0, diffusion, distribution)
    total, error = integral_over_poses(density, sampler, distribution)
    assert error <= 1e-3
    assert abs(total - 1.0) <= error + 1e-6, (total, error)


@pytest.mark.parametrize('distribution', ['normal', 'triangular'])
def test_sampler_matches_density(distribution):
    """Chi-square (test_agreement's method); the anisotropic case needs the rotation."""
    sampler, density = stationary_case(2.0, ANISOTROPIC, distribution)
    assert_agreement(chi_square(sampler, density, 20 if distribution == 'triangular'
                                else SUB[distribution]))


def test_the_chi_square_test_has_power():
    """Not vacuous: the density with x and y exchanged (heading 0.5 rad) is rejected."""
    sampler, _ = stationary_case(2.0, ANISOTROPIC, 'normal')
    swapped = (ANISOTROPIC[1], ANISOTROPIC[0], ANISOTROPIC[2])
    _, density = stationary_case(2.0, swapped, 'normal')
    assert chi_square(sampler, density, SUB['normal'])[0] < P_MIN


@pytest.mark.parametrize('dt, diffusion, message', [
    (-0.1, ANISOTROPIC, 'dt must be finite and >= 0'),
    (math.nan, ANISOTROPIC, 'dt must be finite'),
    ('soon', ANISOTROPIC, 'dt must be a number'),
    (1.0, (0.1, 0.1), 'needs 3 diffusion rates'),
    (1.0, (0.1, -0.1, 0.1), 'diffusion y must be finite and >= 0'),
    (1e308, (1e10, 0.1, 0.1), 'noise variance overflows'),
])
def test_bad_input_is_rejected(dt, diffusion, message):
    with pytest.raises(ValueError, match=message):
        sample_motion_model_stationary(dt, np.zeros((3, 3)), diffusion,
                                       np.random.default_rng(0))


def test_diffusion_value_object():
    diffusion = StationaryDiffusion(0.01, 0.02, 0.03)
    assert StationaryDiffusion.coerce((0.01, 0.02, 0.03)) == diffusion
    assert diffusion.as_tuple() == (0.01, 0.02, 0.03)
