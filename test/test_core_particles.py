"""Core ParticleSet: Gaussian initialisation, circular mean and covariance, validation."""

import math

import numpy as np
import pytest
from scipy import stats

from motion_model_ros.particles import MAX_PARTICLES, ParticleSet

P_MIN = 1e-3
Z = stats.norm.isf(P_MIN / 2.0)  # two-sided, 3.29 standard errors

COVARIANCE = np.array([[0.04, 0.01, 0.002],
                       [0.01, 0.09, -0.003],
                       [0.002, -0.003, 0.01]])


def test_from_gaussian_mean_and_covariance():
    """
    Mean and covariance of the cloud match the requested ones.

    Sample mean within Z sqrt(S_ii / n); sample covariance within Z standard errors, where a
    normal sample covariance entry has variance (S_ii S_jj + S_ij^2) / n.
    """
    n = 200_000
    mean = np.array([1.0, -2.0, 0.5])
    particles = ParticleSet.from_gaussian(mean, COVARIANCE, n, np.random.default_rng(40))
    assert len(particles) == n and particles.poses.shape == (n, 3)
    assert particles.poses.flags['C_CONTIGUOUS'] and particles.poses.dtype == np.float64
    np.testing.assert_array_less(np.abs(particles.mean() - mean),
                                 Z * np.sqrt(np.diag(COVARIANCE) / n))
    covariance = particles.covariance()
    diagonal = np.diag(COVARIANCE)
    standard_error = np.sqrt((np.outer(diagonal, diagonal) + COVARIANCE ** 2) / n)
    assert np.all(np.abs(covariance - COVARIANCE) <= Z * standard_error)
    np.testing.assert_allclose(covariance, covariance.T, rtol=0, atol=1e-15)


def test_heading_straddling_pi():
    """A cloud around theta = pi: circular mean near pi (not 0), small wrapped variance."""
    n = 100_000
    sigma = 0.1
    covariance = np.diag([0.01, 0.01, sigma ** 2])
    particles = ParticleSet.from_gaussian([0.0, 0.0, math.pi], covariance, n,
                                          np.random.default_rng(41))
    theta = particles.poses[:, 2]
    assert np.all(theta >= -math.pi) and np.all(theta < math.pi)
    # really straddles +-pi: half on each side, a proportion with standard error 0.5 / sqrt(n)
    assert abs(np.mean(theta > 0) - 0.5) <= Z * 0.5 / math.sqrt(n)
    # the circular mean's standard error is ~ sigma / sqrt(n) for a narrow cloud
    heading = particles.mean()[2]
    assert abs((heading - math.pi + math.pi) % (2 * math.pi) - math.pi) <= Z * sigma / math.sqrt(n)
    # covariance wraps the deviations: var(theta) ~ sigma^2 with standard error
    # sigma^2 sqrt(2 / n), not ~ pi^2 as the unwrapped array would give
    variance = particles.covariance()[2, 2]
    assert abs(variance - sigma ** 2) <= Z * sigma ** 2 * math.sqrt(2.0 / n)
    assert np.var(theta) > 9.0  # what the naive computation would say


def test_headings_that_cancel_have_mean_zero():
    exact = ParticleSet(np.array([[0.0, 0.0, math.pi / 2], [0.0, 0.0, -math.pi / 2]]))
    assert exact.mean()[2] == 0.0  # documented: no preferred direction gives 0


def test_singular_covariance_allowed():
    particles = ParticleSet.from_gaussian([1.0, 2.0, 4.0], np.zeros((3, 3)), 100,
                                          np.random.default_rng(42))
    np.testing.assert_allclose(particles.poses, np.tile([1.0, 2.0, 4.0 - 2 * math.pi],
                                                        (100, 1)), atol=1e-15)
    # rank one: all particles on a line through the mean
    direction = np.array([1.0, 2.0, 0.0]) / math.sqrt(5.0)
    particles = ParticleSet.from_gaussian([0.0, 0.0, 0.0], 0.5 * np.outer(direction, direction),
                                          10_000, np.random.default_rng(43))
    cross = np.cross(particles.poses, direction)
    assert np.max(np.abs(cross)) < 1e-12


@pytest.mark.parametrize('covariance', [
    np.diag([1.0, -0.1, 1.0]),                            # negative variance
    np.array([[1.0, 2.0, 0.0], [2.0, 1.0, 0.0], [0.0, 0.0, 1.0]]),  # indefinite
    np.array([[1.0, 0.5, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]),  # asymmetric
    np.diag([1.0, math.nan, 1.0]),
    np.diag([1.0, math.inf, 1.0]),
    np.eye(2),
    np.eye(4),
], ids=['negative', 'indefinite', 'asymmetric', 'nan', 'inf', '2x2', '4x4'])
def test_bad_covariance_rejected(covariance):
    with pytest.raises(ValueError):
        ParticleSet.from_gaussian([0.0, 0.0, 0.0], covariance, 10, np.random.default_rng(0))


@pytest.mark.parametrize('mean', [(0.0, 0.0), (0.0, math.nan, 0.0), (0.0, 0.0, math.inf)])
def test_bad_mean_rejected(mean):
    with pytest.raises(ValueError):
        ParticleSet.from_gaussian(mean, np.eye(3), 10, np.random.default_rng(0))


def test_count_bounds():
    rng = np.random.default_rng(0)
    assert len(ParticleSet.from_gaussian([0, 0, 0], np.eye(3), 1, rng)) == 1
    for count in (0, -5, MAX_PARTICLES + 1):
        with pytest.raises(ValueError):
            ParticleSet.from_gaussian([0, 0, 0], np.eye(3), count, rng)
    with pytest.raises(ValueError):
        ParticleSet(np.zeros((0, 3)))


@pytest.mark.parametrize('poses', [np.zeros(3), np.zeros((4, 2)), np.zeros((2, 4, 3)),
                                   np.array([[0.0, math.nan, 0.0]]),
                                   np.array([[0.0, 0.0, math.inf]])])
def test_bad_poses_rejected(poses):
    with pytest.raises(ValueError):
        ParticleSet(poses)


def test_constructor_wraps_heading_and_copies_to_float64():
    source = np.array([[0, 0, 4], [1, 1, -4]], dtype=np.int64)
    particles = ParticleSet(source)
    assert particles.poses.dtype == np.float64
    np.testing.assert_allclose(particles.poses[:, 2], [4 - 2 * math.pi, 2 * math.pi - 4],
                               atol=1e-15)
