"""
Sampler/density agreement checks shared by the models' tests: chi-square of 3-D histograms.

Method (every model): draw N = 2e5 poses from the sampler (fixed seed) for one start pose x_prev;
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
from scipy import stats

P_MIN = 1e-3
N_SAMPLES = 200_000
N_PILOT = 20_000
BINS = 6
HALF_WIDTH = 3.5  # standard deviations of the pilot cloud
# sub-cells per bin axis (the fine grid has twice as many): the triangular density has kinks
SUB = {'normal': 10, 'normal_12': 10, 'triangular': 16}
MAX_NONCENTRALITY = 4.0  # of the k-grid against the 2k-grid; see the module docstring
Z = stats.norm.isf(P_MIN / 2.0)  # two-sided, 3.29 standard errors
KURTOSIS = {'normal': 3.0, 'normal_12': 2.9, 'triangular': 2.4}  # mu4 / b2^2, see noise tests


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


def assert_agreement(result):
    p_value, statistic, dof, noncentrality, mass = result
    assert noncentrality <= MAX_NONCENTRALITY, \
        f'sub-grid too coarse: non-centrality {noncentrality:.3g}'
    assert dof >= 30, f'only {dof} degrees of freedom: bins too sparse to test anything'
    assert p_value >= P_MIN, (f'chi-square {statistic:.1f} on {dof} dof, p = {p_value:.3g}, '
                              f'mass in kept bins {mass:.4f}')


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


def assert_zero_mean_with_variance(errors, variances, kurtosis):
    """Mean within Z sqrt(b2 / n), mean square within Z b2 sqrt((kurtosis - 1) / n)."""
    n = errors[0].shape[-1]
    random = []
    for error, b2 in zip(errors, variances):
        if b2 == 0.0:  # no noise: the error is rounding only
            assert np.max(np.abs(error)) <= 1e-12
            continue
        assert abs(np.mean(error)) <= Z * math.sqrt(b2 / n)
        assert abs(np.mean(error * error) - b2) <= Z * b2 * math.sqrt((kurtosis - 1.0) / n)
        random.append(error)
    correlation = np.corrcoef(np.stack(random))  # independent: standard error 1 / sqrt(n)
    assert np.all(np.abs(correlation[np.triu_indices(len(random), 1)]) <= Z / math.sqrt(n))
