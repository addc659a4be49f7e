"""Odometry model with the rotation centre offset (issue 16, item 5): exact and statistical."""

import math

import numpy as np
from odometry_scenes import random_scene
import pytest
from scipy import stats

from motion_model_ros.core import reference
from motion_model_ros.core.odometry_model import (log_motion_model_odometry, motion_model_odometry,
                                                  sample_motion_model_odometry)

Z = stats.norm.isf(1e-3 / 2.0)  # two-sided, 3.29 standard errors
ALPHAS = (0.05, 0.02, 0.02, 0.01)
BOOK = {'min_translation': 0.0, 'fold_reverse': False}


def scenes(count, seed):
    rng = np.random.default_rng(seed)
    for _ in range(count):
        u_t, x_prev = random_scene(rng)
        x_t = (x_prev[0] + rng.normal(0, 1), x_prev[1] + rng.normal(0, 1),
               rng.uniform(-math.pi, math.pi))
        yield u_t, x_prev, x_t


def test_offset_zero_is_the_book_bit_for_bit():
    """Offset 0 is the default code path (identical bits); the oracle agrees to rounding."""
    for u_t, x_prev, x_t in scenes(20, 1):
        for variance_from in ('hypothesis', 'control'):
            default = motion_model_odometry(x_t, u_t, x_prev, ALPHAS, variance_from=variance_from,
                                            **BOOK)
            assert motion_model_odometry(x_t, u_t, x_prev, ALPHAS, rotation_center_offset=0.0,
                                         variance_from=variance_from, **BOOK) == default
        # as test_odometry_model: rounding of the deltas, rel 1e-8
        assert motion_model_odometry(x_t, u_t, x_prev, ALPHAS, rotation_center_offset=0.0,
                                     **BOOK) == pytest.approx(reference.motion_model_odometry(
                                         x_t, u_t, x_prev, ALPHAS), rel=1e-8, abs=1e-300)
    particles = np.random.default_rng(2).normal(size=(1000, 3))
    u_t = ((0.0, 0.0, 0.0), (0.4, 0.1, 0.7))
    default = sample_motion_model_odometry(u_t, particles, ALPHAS, np.random.default_rng(3))
    zero = sample_motion_model_odometry(u_t, particles, ALPHAS, np.random.default_rng(3),
                                        rotation_center_offset=0.0)
    assert np.array_equal(default, zero)


def test_density_is_the_books_at_the_pose_moved_back():
    """Known values: a turn in place by 1 rad; the hypothesis turned 1.1 and moved sideways."""
    c, phi = 0.25, 1.0
    x_prev = (0.0, 0.0, 0.0)
    u_t = (x_prev, (0.0, 0.0, phi))  # rot1 = 0, trans = 0, rot2 = 1 (min_translation)
    # the book's hypothesis: 2 cm ahead at heading 0 (rot1_hat 0), turned to 1.1 in the end;
    # the lever moves it by c (cos 1 - cos 1.1, sin 1 - sin 1.1)
    x_t = (0.02 + c * (math.cos(1.0) - math.cos(1.1)), c * (math.sin(1.0) - math.sin(1.1)), 1.1)
    a1, a2, a3, a4 = ALPHAS
    # control deltas (0, 0, 1.0); hypothesis (0, 0.02, 1.1); the book's variances from the latter
    expected = (stats.norm.pdf(0.0, scale=math.sqrt(a2 * 0.02 ** 2))
                * stats.norm.pdf(-0.02, scale=math.sqrt(a3 * 0.02 ** 2 + a4 * 1.1 ** 2))
                * stats.norm.pdf(-0.1, scale=math.sqrt(a1 * 1.1 ** 2 + a2 * 0.02 ** 2)))
    got = motion_model_odometry(x_t, u_t, x_prev, ALPHAS, rotation_center_offset=c)
    assert got == pytest.approx(expected, rel=1e-9)
    assert log_motion_model_odometry(x_t, u_t, x_prev, ALPHAS, rotation_center_offset=c) == \
        pytest.approx(math.log(expected), rel=1e-12)
    # the map's Jacobian is 1: the pose density is the noise density over |trans_hat|
    assert motion_model_odometry(x_t, u_t, x_prev, ALPHAS, rotation_center_offset=c,
                                 jacobian=True) == pytest.approx(expected / 0.02, rel=1e-9)


def test_turn_in_place_spreads_sideways_on_the_circle_about_the_centre():
    """Only alpha1: the pose ends on the circle of radius c about the point c ahead, exactly."""
    c, phi, n = 0.3, 1.2, 20_000
    u_t = ((0.0, 0.0, 0.0), (0.0, 0.0, phi))
    x_prev = np.zeros((n, 3))
    samples = sample_motion_model_odometry(u_t, x_prev, (0.05, 0.0, 0.0, 0.0),
                                           np.random.default_rng(4), rotation_center_offset=c)
    centre = (c * math.cos(phi), c * math.sin(phi))  # c ahead of the noise-free end pose
    ahead = samples[:, :2] + c * np.column_stack([np.cos(samples[:, 2]),
                                                  np.sin(samples[:, 2])])
    assert np.max(np.abs(ahead - centre)) < 1e-12
    # x = c (cos phi - cos theta), theta ~ N(phi, s^2): Var x = c^2 (Var cos theta), with
    # Var cos = (1 + cos 2phi e^{-2s^2}) / 2 - cos^2 phi e^{-s^2}; the sample variance's
    # standard error from its own samples
    s2 = 0.05 * phi ** 2
    expected = c ** 2 * ((1 + math.cos(2 * phi) * math.exp(-2 * s2)) / 2
                         - math.cos(phi) ** 2 * math.exp(-s2))
    squares = np.square(samples[:, 0] - np.mean(samples[:, 0]))
    assert abs(float(np.mean(squares)) - expected) <= Z * float(np.std(squares)) / math.sqrt(n)
    # the book: every sample at the same point
    book = sample_motion_model_odometry(u_t, x_prev, (0.05, 0.0, 0.0, 0.0),
                                        np.random.default_rng(4))
    assert np.ptp(book[:, 0]) == 0.0 and np.ptp(book[:, 1]) == 0.0


def test_noise_free_motion_is_the_odometry():
    for u_t, x_prev, _ in scenes(10, 5):
        moved = sample_motion_model_odometry(u_t, np.array([x_prev]), (0.0,) * 4,
                                             np.random.default_rng(6),
                                             rotation_center_offset=-0.4)
        book = sample_motion_model_odometry(u_t, np.array([x_prev]), (0.0,) * 4,
                                            np.random.default_rng(6))
        np.testing.assert_allclose(moved, book, atol=1e-12)


def test_sampler_follows_the_density():
    """P(box) from the samples against the exact density integrated over the box (grid)."""
    c, n = 0.3, 400_000
    u_t = ((0.0, 0.0, 0.0), (0.5, 0.1, 0.6))
    x_prev = np.array([1.0, -1.0, 0.3])
    samples = sample_motion_model_odometry(u_t, np.tile(x_prev, (n, 1)), ALPHAS,
                                           np.random.default_rng(7), rotation_center_offset=c)
    low, high = np.array([1.3, -0.85, 0.7]), np.array([1.55, -0.65, 1.05])
    inside = np.all((samples >= low) & (samples <= high), axis=1)
    fraction = float(np.mean(inside))
    assert 0.1 < fraction < 0.9
    cells = 80
    axes = [low[k] + (np.arange(cells) + 0.5) * (high[k] - low[k]) / cells for k in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing='ij'), axis=-1).reshape(-1, 3)
    density = motion_model_odometry(grid, u_t, x_prev, ALPHAS, variance_from='control',
                                    jacobian=True, rotation_center_offset=c)
    integral = float(np.sum(density)) * float(np.prod((high - low) / cells))
    # binomial standard error; the midpoint rule's error is far below it at 80^3 cells
    assert abs(fraction - integral) <= Z * math.sqrt(fraction * (1 - fraction) / n)


def test_per_particle_controls_and_bad_offset():
    u_t = np.array([((0.0, 0.0, 0.0), (0.5, 0.1, 0.6)), ((1.0, 0.0, 1.0), (1.0, 0.0, 2.0))])
    x_prev = np.zeros((2, 3))
    one = sample_motion_model_odometry(u_t, x_prev, (0.0,) * 4, np.random.default_rng(8),
                                       rotation_center_offset=0.2)
    for k in range(2):
        alone = sample_motion_model_odometry(u_t[k], x_prev[k:k + 1], (0.0,) * 4,
                                             np.random.default_rng(8),
                                             rotation_center_offset=0.2)
        np.testing.assert_allclose(one[k], alone[0], atol=1e-12)
    with pytest.raises(ValueError, match='rotation_center_offset'):
        sample_motion_model_odometry(u_t[0], x_prev, ALPHAS, np.random.default_rng(8),
                                     rotation_center_offset=math.nan)
    with pytest.raises(ValueError, match='rotation_center_offset'):
        motion_model_odometry(x_prev[0], u_t[0], x_prev[0], ALPHAS,
                              rotation_center_offset=math.inf)
