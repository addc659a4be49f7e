"""Core ParticleSet: Gaussian initialisation, circular mean and covariance, validation."""

import math

import numpy as np
import pytest
from scipy import stats

from motion_model_ros.core.angles import wrap_angle
from motion_model_ros.core.particles import block_sums, MAX_PARTICLES, ParticleSet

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


# --- mean and covariance against the straightforward formulas --------------------------------
#
# The references are the old whole-array formulas (np.sin / np.cos, deviations from the mean
# wrapped with wrap_angle), summed with math.fsum: correctly rounded sums, so the reference
# errs by one rounding (U relative) per sum. The blocked code forms bit-identical deviations
# and products, so for the covariance only the summation differs. Its worst-case first-order
# error is below SUM_BOUND times the sum of |terms|: numpy's pairwise sum of a block of up to
# 16384 terms (complex: 32768 reals) adds each term along a chain of at most 15 (one of eight
# accumulators over a 128-element leaf) + 3 (the accumulators' tree) + 7 (leftovers of a leaf)
# + 8 (halvings) + 1 (first element) = 34 roundings, the sum over at most 8 blocks 7 more, the
# final division one: 42 U, rounded up to 48 U = 5.3e-15.
U = 2.0 ** -53
SUM_BOUND = 48 * U
#: the estimate's cosine and sine (``_kernels.unit_vectors``) against the exact ones, and
#: libm's (the reference's) against the exact ones: test_unit_vectors.py derives both
UNIT_BOUND = U + 1e-17
LIBM_BOUND = U
BLOCK = 16384


def reference_mean(poses: np.ndarray) -> np.ndarray:
    """Return the old ``mean()``, summed exactly (math.fsum)."""
    count = len(poses)
    sin_mean = math.fsum(np.sin(poses[:, 2])) / count
    cos_mean = math.fsum(np.cos(poses[:, 2])) / count
    theta = math.atan2(sin_mean, cos_mean) if (sin_mean or cos_mean) else 0.0
    return np.array([math.fsum(poses[:, 0]) / count, math.fsum(poses[:, 1]) / count, theta])


def reference_covariance(poses: np.ndarray, mean: np.ndarray):
    """Return the old ``covariance(mean)`` summed exactly, and the mean |product| of each entry."""
    deviations = poses - mean
    wrap_angle(deviations[:, 2], out=deviations[:, 2])
    products = deviations[:, :, None] * deviations[:, None, :]  # (N, 3, 3), as float64 rounds
    count = len(poses)
    covariance = np.array([[math.fsum(products[:, i, j]) / count for j in range(3)]
                           for i in range(3)])
    return covariance, np.abs(products).mean(axis=0)


def assert_mean_matches_reference(particles: ParticleSet) -> None:
    """
    Check that the blocked mean is within its rounding bound of the exactly summed old one.

    x and y are ``x0 + sum(x - x0) / N``: a rounding of the result, of each offset and of the
    division, plus SUM_BOUND of the mean |offset|; the reference adds one rounding of the
    result. theta: the mean sine and cosine each err from the exact mean by UNIT_BOUND per term
    plus SUM_BOUND of the mean |term| (at most 1), the reference's by LIBM_BOUND per term plus
    two roundings (fsum's result and the division); atan2 turns an error e of both into at
    most 2 e / R (R the mean resultant length), plus one rounding of each atan2.
    """
    poses = particles.poses
    mean = particles.mean()
    expected = reference_mean(poses)
    for k in range(2):
        spread = np.mean(np.abs(poses[:, k] - poses[0, k]))
        tolerance = 3 * U * abs(expected[k]) + (SUM_BOUND + 2 * U) * spread
        assert abs(mean[k] - expected[k]) <= tolerance, (k, mean[k] - expected[k], tolerance)
    resultant = math.hypot(np.mean(np.sin(poses[:, 2])), np.mean(np.cos(poses[:, 2])))
    per_component = UNIT_BOUND + LIBM_BOUND + SUM_BOUND + 2 * U
    tolerance = 2 * per_component / resultant + 2 * U * math.pi
    assert abs(mean[2] - expected[2]) <= tolerance, (mean[2] - expected[2], tolerance)


def assert_covariance_matches_reference(particles: ParticleSet, mean=None) -> None:
    """Check the blocked covariance is within SUM_BOUND of the mean |product| (+ a rounding)."""
    poses = particles.poses
    mean = particles.mean() if mean is None else mean
    covariance = particles.covariance(mean)
    expected, magnitude = reference_covariance(poses, mean)
    tolerance = SUM_BOUND * magnitude + 2 * U * np.abs(expected)
    assert np.all(np.abs(covariance - expected) <= tolerance), (covariance - expected, tolerance)
    assert np.array_equal(covariance, covariance.T)  # symmetric by construction
    # the bound, relative: below SUM_BOUND + 2 U = 5.6e-15 of sqrt(C_ii C_jj) (Cauchy-Schwarz)
    scale = np.sqrt(np.outer(np.diag(expected), np.diag(expected)))
    assert np.all(np.abs(covariance - expected) <= (SUM_BOUND + 2 * U) * scale)


@pytest.mark.parametrize('count', [1, 2, 7, BLOCK - 1, BLOCK, BLOCK + 1, 3 * BLOCK + 5,
                                   100_000])
def test_mean_and_covariance_match_reference(count):
    """Any N, multiple of the block size or not (the last block is partial), N = 1 included."""
    rng = np.random.default_rng(45 + count)
    particles = ParticleSet.from_gaussian([1.5, -0.7, 2.0], COVARIANCE, count, rng)
    assert_mean_matches_reference(particles)
    assert_covariance_matches_reference(particles)
    # about a given mean, too (a pose off the cloud, heading unwrapped)
    assert_covariance_matches_reference(particles, np.array([2.0, 0.5, -5.0]))


def test_single_particle():
    pose = np.array([[12.5, -3.25, 3.0]])
    particles = ParticleSet(pose)
    mean = particles.mean()
    assert mean[0] == 12.5 and mean[1] == -3.25  # x0 + 0 / 1: exact
    assert abs(mean[2] - 3.0) <= 2 * UNIT_BOUND + 4 * U * math.pi
    covariance = particles.covariance()
    assert np.all(covariance[:2, :] == 0.0) and np.all(covariance[:, :2] == 0.0)
    assert 0.0 <= covariance[2, 2] <= (2 * UNIT_BOUND + 4 * U * math.pi) ** 2


def test_far_from_origin_keeps_covariance_accurate():
    """
    A cloud at x ~ 1e4 m, y ~ -3e5 m, spread 1e-3 m: the covariance keeps all its digits.

    The one-pass formula E[x^2] - E[x]^2 would cancel 10^8 m^2 to get 10^-6 m^2 and keep about
    nothing (checked below so the test can tell); two passes (deviations from the mean first)
    keep the float64 rounding bound. The mean is within about one ulp of 1e4 of the exact one.
    """
    count = 3 * BLOCK + 123
    covariance = np.array([[1e-6, 4e-7, 1e-7], [4e-7, 2e-6, -2e-7], [1e-7, -2e-7, 4e-6]])
    particles = ParticleSet.from_gaussian([1e4, -3e5, -math.pi + 1e-3], covariance, count,
                                          np.random.default_rng(46))
    assert_mean_matches_reference(particles)
    exact_mean = reference_mean(particles.poses)
    assert abs(particles.mean()[0] - 1e4) < 1e-3  # a sanity check of the cloud itself
    assert abs(particles.mean()[0] - exact_mean[0]) <= 2 * np.spacing(1e4)
    assert abs(particles.mean()[1] - exact_mean[1]) <= 2 * np.spacing(3e5)
    assert_covariance_matches_reference(particles)
    # about the exact mean instead of ours: the population covariance about a point m is the
    # one about the true mean plus (m - mean)(m - mean)^T, so the two differ by at most
    # delta delta^T with delta = |ours - exact| + the exact mean's own rounding (~1e-10 m at
    # 3e5 m: ~1e-20 m^2 against 1e-6 m^2), besides the rounding bound
    expected, magnitude = reference_covariance(particles.poses, exact_mean)
    result = particles.covariance()
    delta = np.abs(particles.mean() - exact_mean) + U * np.abs(exact_mean)
    tolerance = SUM_BOUND * magnitude + 2 * U * np.abs(expected) + 2 * np.outer(delta, delta)
    assert np.all(np.abs(result - expected) <= tolerance), (result - expected, tolerance)
    scale = np.sqrt(np.outer(np.diag(expected), np.diag(expected)))
    assert np.all(np.abs(result - expected) <= 1e-13 * scale)
    # what the test guards against: the one-pass formula is off by far more
    x = particles.poses[:, 0]
    one_pass = math.fsum(x * x) / count - (math.fsum(x) / count) ** 2
    assert abs(one_pass - expected[0, 0]) > 1e-6 * expected[0, 0]


def test_straddling_pi_matches_reference():
    """Headings around +-pi: wrapped deviations give the reference's small variance."""
    particles = ParticleSet.from_gaussian([0.0, 0.0, math.pi], np.diag([0.01, 0.01, 0.04]),
                                          2 * BLOCK + 77, np.random.default_rng(47))
    theta = particles.poses[:, 2]
    assert np.any(theta > 3.0) and np.any(theta < -3.0)
    assert_mean_matches_reference(particles)
    assert_covariance_matches_reference(particles)
    assert abs(particles.covariance()[2, 2] - 0.04) < 0.005  # not ~ pi^2
    # the deviations go through wrap_angle about the mean, also for a mean given as -pi
    assert_covariance_matches_reference(particles, np.array([0.0, 0.0, -math.pi]))


def test_non_finite_cloud_gives_non_finite_estimate_quietly():
    """An overflowed cloud (set by hand here) gives inf/NaN, no exception and no warning."""
    particles = ParticleSet(np.zeros((10, 3)))
    particles.poses[3, 0] = 1e300
    with np.errstate(all='raise'):
        assert not np.all(np.isfinite(particles.covariance()))
        particles.poses[3, 0] = math.nan
        assert math.isnan(particles.mean()[0])
        assert np.isnan(particles.covariance()[0, 0])


def _runs_of(blocks_per_run):
    """Return a BlockMap visiting runs of ``blocks_per_run`` consecutive blocks, last first."""
    def visit(body, count):
        block_count = -(-count // BLOCK)
        for index in reversed(range(0, block_count, blocks_per_run)):
            body(index, slice(index * BLOCK, min((index + blocks_per_run) * BLOCK, count)))
    return visit


@pytest.mark.parametrize('count', [1, BLOCK, BLOCK + 1, 4 * BLOCK, 9 * BLOCK + 5])
def test_runs_of_blocks_give_the_bits_of_one_block_at_a_time(count):
    """The estimate sums per block whatever the run a visit hands its bodies (BlockMap)."""
    rng = np.random.default_rng(47 + count)
    particles = ParticleSet(np.column_stack([rng.normal(100.0, 1.0, (count, 2)),
                                             rng.uniform(-math.pi, math.pi, count)]))
    mean, covariance = particles.mean(), particles.covariance()
    for blocks_per_run in (1, 2, 3, 4, 10):
        visit = _runs_of(blocks_per_run)
        assert np.array_equal(particles.mean(visit), mean)
        assert np.array_equal(particles.covariance(visit=visit), covariance)


def test_a_run_with_a_heading_beyond_the_table_gives_the_bits_of_one_block_at_a_time():
    """A run takes the unit vectors in one pass only if every block would take the table."""
    rng = np.random.default_rng(49)
    count = 4 * BLOCK + 3
    particles = ParticleSet(np.column_stack([rng.normal(100.0, 1.0, (count, 2)),
                                             rng.uniform(-math.pi, math.pi, count)]))
    particles.poses[BLOCK + 7, 2] = 20.0  # unwrapped (set directly): libm for its block only
    mean, covariance = particles.mean(), particles.covariance()
    for blocks_per_run in (2, 3, 5):
        visit = _runs_of(blocks_per_run)
        assert np.array_equal(particles.mean(visit), mean)
        assert np.array_equal(particles.covariance(visit=visit), covariance)


def test_block_sums_are_one_reduce_per_block():
    rng = np.random.default_rng(48)
    for size in (1, BLOCK - 1, BLOCK, 2 * BLOCK, 3 * BLOCK + 7):
        values = rng.normal(1e3, 1.0, size)
        expected = [np.add.reduce(values[start:start + BLOCK])
                    for start in range(0, size, BLOCK)]
        assert block_sums(values).tolist() == expected
        complex_values = values * (1.0 - 0.5j)
        assert block_sums(complex_values).tolist() == [
            np.add.reduce(complex_values[start:start + BLOCK]) for start in range(0, size, BLOCK)]


@pytest.mark.parametrize('count', [1, 2, 7, 500, 4095, 4096, 4097, BLOCK])
def test_small_blocks_covariance_has_the_bits_of_the_products_one_by_one(count):
    """Up to 4096 particles the nine products go in one call: each sum is still its row's."""
    rng = np.random.default_rng(49 + count)
    particles = ParticleSet(np.column_stack([rng.normal(-3.0, 2.0, (count, 2)),
                                             rng.uniform(-math.pi, math.pi, count)]))
    mean = particles.mean()
    deviations = particles.poses.T - mean.reshape(3, 1)
    deviations[2] = wrap_angle(deviations[2])
    dx, dy, dtheta = deviations
    sums = [np.add.reduce(a * b) / count for a, b in
            ((dx, dx), (dx, dy), (dx, dtheta), (dy, dy), (dy, dtheta), (dtheta, dtheta))]
    xx, xy, xt, yy, yt, tt = sums
    expected = np.array([[xx, xy, xt], [xy, yy, yt], [xt, yt, tt]])
    assert np.array_equal(particles.covariance(mean), expected)


def _bits(array):
    return np.asarray(array, dtype=np.float64).view(np.int64)


@pytest.mark.parametrize('count', [1, 2, 500, 4096, 4097, BLOCK, BLOCK + 1, 3 * BLOCK + 2])
def test_estimate_is_mean_and_covariance_bit_for_bit(count):
    """ParticleSet.estimate (one errstate for a one-block cloud) is the two methods' bits."""
    rng = np.random.default_rng(50 + count)
    particles = ParticleSet(np.column_stack([rng.normal(7.0, 3.0, (count, 2)),
                                             rng.uniform(-math.pi, math.pi, count)]))
    mean, covariance = particles.estimate()
    assert np.array_equal(_bits(mean), _bits(particles.mean()))
    assert np.array_equal(_bits(covariance), _bits(particles.covariance(particles.mean())))


def test_estimate_of_a_line_has_no_negative_zero():
    """All x the same: the x products are -0 or 0; their sum over the blocks is 0 + sum."""
    rng = np.random.default_rng(51)
    for count in (5, BLOCK + 5):  # one block, and the blocks' reduction
        poses = np.column_stack([np.full(count, 2.5), rng.normal(0.0, 1.0, count),
                                 rng.uniform(-1.0, 1.0, count)])
        mean, covariance = ParticleSet(poses).estimate()
        assert mean[0] == 2.5
        assert np.all(covariance[0] == 0.0) and not np.any(np.signbit(covariance[0]))
