"""
Core sampler/density agreement: chi-square of 3-D histograms against integrated densities.

The method, its tolerances and the quadrature's bound are in ``test/helpers/density_checks.py``
(shared with the omni and stationary models' tests): 2e5 samples on a 6^3 grid, expected
counts from the density over poses integrated per bin, p >= 1e-3.
"""

import math

import numpy as np
import pytest

from density_checks import (assert_agreement, chi_square, integral_over_poses,
                            MAX_NONCENTRALITY, P_MIN, SUB)

from motion_model_ros.core.odometry_model import (motion_model_odometry,
                                                  sample_motion_model_odometry)
from motion_model_ros.core.velocity_model import (motion_model_velocity,
                                                  sample_motion_model_velocity)

V_ALPHAS = (0.01, 0.005, 0.01, 0.01, 0.01, 0.005)
O_ALPHAS = (0.02, 0.01, 0.01, 0.005)
V_START = (0.5, -0.3, -0.4)
O_START = (2.0, -1.0, 0.5)

VELOCITY_MOTIONS = {
    'forward': ((1.0, 0.0), 1.0),
    'reverse': ((-1.0, 0.6), 1.0),
    'left': ((1.0, 0.8), 1.0),
    'right': ((1.0, -0.8), 1.0),
}
ODOMETRY_MOTIONS = {
    'forward': ((0.3, 0.2, 0.1), (0.3 + math.cos(0.15), 0.2 + math.sin(0.15), 0.2)),
    'reverse': ((0.0, 0.0, 0.0), (-1.0, -0.1, 0.1)),
    'left': ((0.0, 0.0, 0.0), (0.8, 0.5, 1.0)),
    'right': ((0.0, 0.0, 0.0), (0.8, -0.5, -1.0)),
}


def velocity_case(u_t, dt, distribution, density_distribution=None):
    start = np.array(V_START)

    def sampler(n, seed):
        return sample_motion_model_velocity(u_t, np.tile(start, (n, 1)), dt, V_ALPHAS,
                                            np.random.default_rng(seed), distribution)

    def density(poses):
        return motion_model_velocity(poses, u_t, start, dt, V_ALPHAS,
                                     density_distribution or distribution, jacobian=True)

    return sampler, density


def odometry_case(u_t, distribution, variance_from='control', density_distribution=None):
    start = np.array(O_START)

    def sampler(n, seed):
        return sample_motion_model_odometry(u_t, np.tile(start, (n, 1)), O_ALPHAS,
                                            np.random.default_rng(seed), distribution)

    def density(poses):
        return motion_model_odometry(poses, u_t, start, O_ALPHAS,
                                     density_distribution or distribution, jacobian=True,
                                     variance_from=variance_from)

    return sampler, density


@pytest.mark.parametrize('distribution', ['normal', 'triangular'])
@pytest.mark.parametrize('motion', sorted(VELOCITY_MOTIONS))
def test_velocity_sampler_matches_density(motion, distribution):
    u_t, dt = VELOCITY_MOTIONS[motion]
    sampler, density = velocity_case(u_t, dt, distribution)
    assert_agreement(chi_square(sampler, density, SUB[distribution]))


@pytest.mark.parametrize('dt', [0.5, 2.0])
def test_velocity_sampler_matches_density_for_other_dt(dt):
    """The same check with dt != 1 (the Jacobian's dependence on dt)."""
    sampler, density = velocity_case((1.0, 0.4), dt, 'normal')
    assert_agreement(chi_square(sampler, density, SUB['normal']))


@pytest.mark.parametrize('distribution', ['normal', 'triangular'])
@pytest.mark.parametrize('motion', sorted(ODOMETRY_MOTIONS))
def test_odometry_sampler_matches_density(motion, distribution):
    sampler, density = odometry_case(ODOMETRY_MOTIONS[motion], distribution)
    assert_agreement(chi_square(sampler, density, SUB[distribution]))


def test_normal_12_samples_follow_the_normal_density():
    """The book's 12-uniform sum is close enough to the Gaussian at n = 1e5 (both models)."""
    sampler, density = velocity_case((1.0, 0.8), 1.0, 'normal_12', 'normal')
    assert_agreement(chi_square(sampler, density, SUB['normal'], n=100_000))
    sampler, density = odometry_case(ODOMETRY_MOTIONS['left'], 'normal_12',
                                     density_distribution='normal')
    assert_agreement(chi_square(sampler, density, SUB['normal'], n=100_000))


def test_odometry_book_hypothesis_variances_only_approximate_the_sampler():
    """
    variance_from='hypothesis' (the book's Table 5.5) is not the sampler's density.

    Its variances alpha3 trans_hat^2 etc. vary by ~20 % across the cloud. Over poses it
    integrates to about, not exactly, 1 (here ~1.05, while 'control' gives 1 to the
    quadrature's error), and even its shape alone (normalised over the kept bins) is rejected
    at N = 2e5, on the same samples and bins on which 'control' passes.
    """
    u_t = ODOMETRY_MOTIONS['left']
    sampler, exact = odometry_case(u_t, 'normal', 'control')
    _, book = odometry_case(u_t, 'normal', 'hypothesis')
    assert_agreement(chi_square(sampler, exact, SUB['normal']))
    assert_agreement(chi_square(sampler, exact, SUB['normal'], shape_only=True))
    p_value, statistic, dof, noncentrality, mass = chi_square(sampler, book, SUB['normal'],
                                                              shape_only=True)
    assert noncentrality <= MAX_NONCENTRALITY
    assert p_value < P_MIN, f'chi-square {statistic:.1f} on {dof} dof'
    total, error = integral_over_poses(book, sampler, 'normal')
    exact_total, exact_error = integral_over_poses(exact, sampler, 'normal')
    assert abs(exact_total - 1.0) <= exact_error + 1e-6
    assert 0.01 + error <= abs(total - 1.0) <= 0.1, total  # about 1, but clearly not 1


@pytest.mark.parametrize('distribution', ['normal', 'triangular'])
@pytest.mark.parametrize('dt', [0.5, 1.0, 2.0])
def test_velocity_density_over_poses_integrates_to_one(dt, distribution):
    sampler, density = velocity_case((1.0, 0.4), dt, distribution)
    total, error = integral_over_poses(density, sampler, distribution)
    assert error <= 1e-3  # the quadrature is fine enough to tell
    assert abs(total - 1.0) <= error + 1e-6, (total, error)


@pytest.mark.parametrize('distribution', ['normal', 'triangular'])
@pytest.mark.parametrize('motion', ['left', 'reverse'])
def test_odometry_density_over_poses_integrates_to_one(motion, distribution):
    sampler, density = odometry_case(ODOMETRY_MOTIONS[motion], distribution)
    total, error = integral_over_poses(density, sampler, distribution)
    assert error <= 1e-3
    assert abs(total - 1.0) <= error + 1e-6, (total, error)


def test_the_chi_square_test_has_power():
    """Not vacuous: a density with all variances 5 % too large is rejected (both models)."""
    wider_v = tuple(1.05 * a for a in V_ALPHAS)
    sampler, _ = velocity_case((1.0, 0.8), 1.0, 'normal')
    start = np.array(V_START)
    p_value = chi_square(sampler, lambda poses: motion_model_velocity(
        poses, (1.0, 0.8), start, 1.0, wider_v, jacobian=True), SUB['normal'])[0]
    assert p_value < P_MIN
    wider_o = tuple(1.05 * a for a in O_ALPHAS)
    sampler, _ = odometry_case(ODOMETRY_MOTIONS['left'], 'normal')
    start = np.array(O_START)
    p_value = chi_square(sampler, lambda poses: motion_model_odometry(
        poses, ODOMETRY_MOTIONS['left'], start, wider_o, jacobian=True,
        variance_from='control'), SUB['normal'])[0]
    assert p_value < P_MIN
