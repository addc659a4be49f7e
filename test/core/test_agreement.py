"""
Core sampler/density agreement: chi-square of 3-D histograms against integrated densities.

Method (both models): draw N = 2e5 poses from the sampler (fixed seed) for one start pose x_prev;
bin them on a 6 x 6 x 6 grid in (x, y, theta) over +-3.5 standard deviations of a pilot cloud
(an independent seed, so the bins do not depend on the tested sample). The expected count of
a bin is N times the integral of the density over poses (``jacobian=True``) over the bin,
computed with the midpoint rule on a sub-grid of k^3 cells per bin. Bins expecting fewer than 5
are merged with everything outside the grid into one remainder bin whose expectation is
N (1 - sum of the kept integrals), so a density that does not integrate to 1 fails too. The
statistic sum (O - E)^2 / E has (kept bins + 1 - 1) degrees of freedom; the test asks for a
p-value >= 1e-3 (scipy.stats.chi2).

Discretisation: the integrals are computed with k and 2k sub-cells per bin axis, and we use
the 2k values. Their difference gives the quadrature's effect on the statistic, a
non-centrality lambda_k = sum (E_k - E_2k)^2 / E_2k. The midpoint rule converges at second
order here, also for the triangular noise's kinks: measured, lambda_k falls as k^-4 (velocity
model, triangular, forward: 15.6, 2.28, 0.49, 0.074 at k = 6, 10, 16, 24; normal: 32.5, 6.4,
2.0, 0.40 at k = 4, 6, 8, 12). So the 2k error is a third of the difference and its
non-centrality about lambda_k / 9. We require lambda_k <= 4, i.e. the quadrature shifts the
statistic's mean by <= 0.45, against its standard deviation sqrt(2 dof) >= 8 (dof >= 30
enforced): the p-value cannot be moved noticeably.
"""

import math

import numpy as np
import pytest
from scipy import stats

from motion_model_ros.core.odometry_model import (motion_model_odometry,
                                                  sample_motion_model_odometry)
from motion_model_ros.core.velocity_model import (motion_model_velocity,
                                                  sample_motion_model_velocity)

P_MIN = 1e-3
N_SAMPLES = 200_000
N_PILOT = 20_000
BINS = 6
HALF_WIDTH = 3.5  # standard deviations of the pilot cloud
# sub-cells per bin axis (the fine grid has twice as many): the triangular density has kinks
SUB = {'normal': 10, 'normal_12': 10, 'triangular': 16}
MAX_NONCENTRALITY = 4.0  # of the k-grid against the 2k-grid; see the module docstring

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


def bin_integrals(density, lo, hi, sub):
    """
    Midpoint-rule integral of ``density`` over every bin of the BINS^3 grid on [lo, hi].

    ``density`` maps an (M, 3) array of poses to M densities.
    """
    cells = BINS * sub
    h = (np.asarray(hi) - np.asarray(lo)) / cells
    mids = [lo[k] + (np.arange(cells) + 0.5) * h[k] for k in range(3)]
    result = np.empty((BINS, BINS, BINS))
    for i in range(BINS):  # one slab of bins in x at a time, to bound the memory
        x = mids[0][i * sub:(i + 1) * sub]
        grid = np.stack(np.meshgrid(x, mids[1], mids[2], indexing='ij'), axis=-1)
        values = density(grid.reshape(-1, 3)).reshape(sub, BINS, sub, BINS, sub)
        result[i] = values.sum(axis=(0, 2, 4))
    return result * np.prod(h)


def pilot_box(sampler):
    pilot = sampler(N_PILOT, 987)
    centre, spread = pilot.mean(axis=0), pilot.std(axis=0)
    assert np.all(np.abs(centre[2]) + HALF_WIDTH * spread[2] < math.pi)  # no +-pi seam inside
    return centre - HALF_WIDTH * spread, centre + HALF_WIDTH * spread


def chi_square(sampler, density, sub, n=N_SAMPLES, seed=2024, shape_only=False):
    """
    Return (p-value, statistic, dof, non-centrality of the quadrature, kept mass).

    ``shape_only``: compare only the kept bins, with the expected counts scaled to the observed
    total in them (dof one fewer): tests the shape of a density that is not normalised.
    """
    lo, hi = pilot_box(sampler)
    samples = sampler(n, seed)
    edges = [np.linspace(lo[k], hi[k], BINS + 1) for k in range(3)]
    observed = np.histogramdd(samples, bins=edges)[0]
    coarse = n * bin_integrals(density, lo, hi, sub)
    fine = n * bin_integrals(density, lo, hi, 2 * sub)
    keep = fine >= 5.0
    mass = fine[keep].sum() / n
    if shape_only:
        scale = observed[keep].sum() / fine[keep].sum()
        expected, counts = scale * fine[keep], observed[keep]
        coarse_expected = scale * coarse[keep]
    else:
        expected = np.append(fine[keep], n - fine[keep].sum())
        counts = np.append(observed[keep], n - observed[keep].sum())
        coarse_expected = np.append(coarse[keep], n - coarse[keep].sum())
        assert expected[-1] >= 5.0, f'remainder expects {expected[-1]:.3g}: mass > 1 inside?'
    noncentrality = float(np.sum((coarse_expected - expected) ** 2 / expected))
    statistic = float(np.sum((counts - expected) ** 2 / expected))
    dof = expected.size - 1
    return stats.chi2.sf(statistic, dof), statistic, dof, noncentrality, mass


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


def assert_agreement(result):
    p_value, statistic, dof, noncentrality, mass = result
    assert noncentrality <= MAX_NONCENTRALITY, \
        f'sub-grid too coarse: non-centrality {noncentrality:.3g}'
    assert dof >= 30, f'only {dof} degrees of freedom: bins too sparse to test anything'
    assert p_value >= P_MIN, (f'chi-square {statistic:.1f} on {dof} dof, p = {p_value:.3g}, '
                              f'mass in kept bins {mass:.4f}')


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


def integral_over_poses(density, sampler, distribution):
    """
    Integral of a pose density over +-7 pilot standard deviations, with an error bound.

    Midpoint rule with M and 2M cells per axis: for the smooth Gaussian case the rule is
    spectrally accurate and the two agree to rounding; for the triangular (kinks) the error
    of the finer one is at most their difference (first order or better).
    """
    pilot = sampler(N_PILOT, 987)
    centre, spread = pilot.mean(axis=0), pilot.std(axis=0)
    lo, hi = centre - 7 * spread, centre + 7 * spread
    assert -math.pi < lo[2] and hi[2] < math.pi  # each heading counted once
    sub = 8 if distribution == 'normal' else 12
    coarse = bin_integrals(density, lo, hi, sub).sum()
    fine = bin_integrals(density, lo, hi, 2 * sub).sum()
    return fine, abs(fine - coarse)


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
