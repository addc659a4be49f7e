"""The position-fix example's measurement step: Gaussian weights and Table 4.4's sampler."""

import math

import numpy as np
import pytest

from motion_model_ros.examples.position_fixes import (
    gaussian_position_weights, low_variance_indices, low_variance_resample,
    PositionFixCorrector)


class FixedUniform:
    """A generator whose uniform() returns a fixed fraction of the interval."""

    def __init__(self, fraction):
        self.fraction = fraction

    def uniform(self, low, high):
        return low + self.fraction * (high - low)


def book_low_variance_indices(weights, count, r):
    """Table 4.4 literally (1-based in the book): r in [0, 1/M), while U > c: i += 1."""
    chosen = []
    c = weights[0]
    i = 0
    for m in range(count):
        u = r + m / count
        while u > c and i < len(weights) - 1:
            i += 1
            c += weights[i]
        chosen.append(i)
    return np.array(chosen)


def test_low_variance_indices_exact():
    # pointers (m + 1/2) / 4 = 0.125, 0.375, 0.625, 0.875 against cumulative 0.5, 0.75, 1
    weights = np.array([0.5, 0.25, 0.25])
    assert low_variance_indices(weights, 4, FixedUniform(0.5)).tolist() == [0, 0, 1, 2]
    # pointers 0, 0.25, 0.5, 0.75: one exactly on a boundary stays in the interval it
    # closes (the book's U > c is false there)
    assert low_variance_indices(weights, 4, FixedUniform(0.0)).tolist() == [0, 0, 0, 1]
    assert low_variance_indices(np.array([0.0, 1.0, 0.0]), 3,
                                FixedUniform(0.9)).tolist() == [1, 1, 1]


@pytest.mark.parametrize('seed', range(20))
def test_low_variance_indices_match_the_book(seed):
    rng = np.random.default_rng(seed)
    size = int(rng.integers(1, 40))
    weights = rng.random(size) ** 3
    weights /= weights.sum()
    count = int(rng.integers(1, 60))
    fraction = float(rng.random())
    got = low_variance_indices(weights, count, FixedUniform(fraction))
    want = book_low_variance_indices(weights, count, fraction / count)
    # equal except where a pointer and a cumulative sum agree to rounding (none here)
    assert got.tolist() == want.tolist()


def test_low_variance_copies_are_floor_or_ceil_of_count_times_weight():
    rng = np.random.default_rng(4)
    weights = rng.random(1000)
    weights /= weights.sum()
    copies = np.bincount(low_variance_indices(weights, 5000, rng), minlength=1000)
    expected = 5000 * weights
    assert np.all((copies >= np.floor(expected) - 1e-9) & (copies <= np.ceil(expected) + 1e-9))
    assert copies.sum() == 5000


def test_gaussian_weights_exact():
    poses = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 2.0], [0.0, 2.0, -1.0]])
    weights = gaussian_position_weights(poses, (0.0, 0.0), 1.0)
    raw = np.exp([0.0, -0.5, -2.0])
    assert weights == pytest.approx(raw / raw.sum(), rel=1e-15, abs=0)


def test_gaussian_weights_far_fix_stays_finite():
    poses = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    weights = gaussian_position_weights(poses, (1e4, 0.0), 0.01)  # exp(-5e11) underflows
    assert weights.tolist() == [0.0, 1.0]
    with pytest.raises(ValueError):
        gaussian_position_weights(poses, (0.0, 0.0), 0.0)


def test_resampling_gives_the_posterior():
    """
    Prior x ~ N(0, 1), fix z = 0.5 with sigma 0.5: posterior N(0.4, 0.2) (product of Gaussians).

    N = 200 000 particles. With w = exp(-a (x - z)^2), E[w] = exp(-a z^2 / (1 + 2a)) /
    sqrt(1 + 2a) for x ~ N(0, 1); a = 2 for w and 4 for w^2 give ESS / N = E[w]^2 / E[w^2] =
    0.549. The resampled mean's standard error is about sqrt(0.2 / ESS) = 1.35e-3 and the
    variance's about 0.2 sqrt(2 / ESS) = 8.5e-4: 5 of them bound each.
    """
    rng = np.random.default_rng(7)
    count = 200_000
    poses = np.zeros((count, 3))
    poses[:, 0] = rng.standard_normal(count)
    weights = gaussian_position_weights(poses, (0.5, 0.0), 0.5)
    ess = 1.0 / np.dot(weights, weights)
    expected_ess = 0.2 * math.exp(-0.2) / (math.exp(-1.0 / 9.0) / 3.0) * count
    # the sample ESS's relative standard error is below 3 / sqrt(N) (delta method on the
    # means of w and w^2, their positive correlation ignored): 10 / sqrt(N) is over 3 of them
    assert ess == pytest.approx(expected_ess, rel=10 / math.sqrt(count))
    resampled = low_variance_resample(poses, weights, rng)
    assert resampled.shape == poses.shape
    assert abs(resampled[:, 0].mean() - 0.4) < 5 * math.sqrt(0.2 / ess)
    assert abs(resampled[:, 0].var() - 0.2) < 5 * 0.2 * math.sqrt(2 / ess)


def test_corrector_fix_period_and_truth_gap():
    corrector = PositionFixCorrector(fix_sigma=0.0, measurement_sigma=0.1, fix_period=1.0,
                                     max_truth_gap=0.05, rng=np.random.default_rng(1))
    poses = np.array([[0.0, 0.0, 0.0], [5.0, 5.0, 1.0]])
    assert corrector.correct(10**9, poses) is None  # no truth yet
    assert corrector.skipped_no_truth == 1
    corrector.add_truth(10**9 + 40_000_000, 5.0, 5.0)
    first = corrector.correct(10**9, poses)
    assert first is not None and first.fix.tolist() == [5.0, 5.0]
    assert first.poses.tolist() == [[5.0, 5.0, 1.0]] * 2  # the other weight underflows to 0
    assert corrector.correct(10**9 + 999_999_999, poses) is None  # within the period
    corrector.add_truth(2 * 10**9 + 60_000_000, 0.0, 0.0)
    assert corrector.correct(2 * 10**9, poses) is None  # nearest truth 60 ms away
    corrector.add_truth(2 * 10**9, 0.0, 0.0)
    second = corrector.correct(2 * 10**9, poses)
    assert second.poses.tolist() == [[0.0, 0.0, 0.0]] * 2
    assert corrector.corrections == 2
    # a looped bag: time goes back, fixes resume
    assert corrector.correct(10**9, poses) is not None
