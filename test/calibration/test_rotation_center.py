"""The rotation centre offset in the calibration: exact linearisation, recovery of the offset."""

import math

import numpy as np

from motion_model_ros.calibration import judge as ev
from motion_model_ros.calibration import pose as cp
from motion_model_ros.calibration.rotation_center import fit_rotation_center, paired_gain
from motion_model_ros.core.odometry_model import sample_motion_model_odometry

Z4 = 4.0


def test_prediction_of_a_turn_in_place_is_exact():
    """Only alpha1: the heading error e turned about c ahead moves the position by c e."""
    c, phi, a1 = 0.3, 0.8, 0.05
    u = np.array([[[1.0, 2.0, 0.4], [1.0, 2.0, 0.4 + phi]]])
    mean, cov = ev.odometry_prediction(u, (a1, 0.0, 0.0, 0.0), 0.01, True, c)
    book_mean, _ = ev.odometry_prediction(u, (a1, 0.0, 0.0, 0.0), 0.01, True)
    np.testing.assert_array_equal(mean, book_mean)  # the mean is the odometry's
    var = a1 * phi ** 2  # rot2's variance; the heading error is rot2's error
    lever = np.array([c * math.sin(phi), -c * math.cos(phi), 1.0])
    np.testing.assert_allclose(cov[0], var * np.outer(lever, lever), rtol=1e-12, atol=1e-18)


def test_paired_gain_uses_block_sums():
    new = np.array([1.0, 1.0, 2.0, 2.0])
    old = np.zeros(4)
    gain, se = paired_gain(new, old, 2)  # block sums 2 and 4: var 2, se sqrt(2 * 2) / 4
    assert gain == 1.5 and se == math.sqrt(4.0) / 4


def _data(seed, n, alphas, offset, noise):
    rng = np.random.default_rng(seed)
    prev = np.column_stack([rng.uniform(-5, 5, n), rng.uniform(-5, 5, n),
                            rng.uniform(-3, 3, n)])
    turn = rng.random(n) < 0.4
    trans = np.where(turn, 0.0, rng.uniform(0.05, 0.5, n))
    rot1 = np.where(turn, 0.0, rng.normal(0, 0.2, n))
    rot2 = np.where(turn, rng.uniform(-1.5, 1.5, n), rng.normal(0, 0.2, n))
    heading = prev[:, 2] + rot1
    now = np.column_stack([prev[:, 0] + trans * np.cos(heading),
                           prev[:, 1] + trans * np.sin(heading), heading + rot2])
    u = np.stack([prev, now], axis=1)
    x_prev = np.column_stack([rng.uniform(-5, 5, n), rng.uniform(-5, 5, n),
                              rng.uniform(-3, 3, n)])
    x_t = sample_motion_model_odometry(u, x_prev, alphas, rng, rotation_center_offset=offset)
    scale = [noise.position, noise.position, noise.heading]
    return (u, x_prev + rng.standard_normal(x_prev.shape) * scale,
            x_t + rng.standard_normal(x_t.shape) * scale)


def test_the_fit_finds_the_offset_the_data_were_drawn_with():
    """Profile likelihood: the truth is within 4 sigma (a log-likelihood drop of 8) of the best."""
    alphas = (0.05, 0.002, 0.01, 0.002)
    noise = ev.ReferenceNoise(0.005, 0.002)
    for offset, seed in ((0.2, 11), (0.0, 12)):
        u, x_prev, x_t = _data(seed, 2000, alphas, offset, noise)
        kinds = ev.odometry_kinds(u, np.ones(len(u)))
        every = np.ones(len(u), bool)
        book = cp.pose_stage(cp.odometry_pose_problem(u, x_prev, x_t, 0.01, True), kinds, every,
                             {}, robust=False, folds=3)
        found = fit_rotation_center(u, x_prev, x_t, kinds, every, {}, book,
                                    min_translation=0.01, fold_reverse=True, robust=False,
                                    folds=3)
        at_truth = cp.fit_pose(cp.odometry_pose_problem(u, x_prev, x_t, 0.01, True, offset),
                               robust=False, uncertainty=False).log_likelihood
        best = max(value for _, value in found.profile)
        assert best - at_truth <= Z4 ** 2 / 2, (offset, found.best)
        if offset:
            # 800 turns with a heading sd of ~0.2 rad: 4 cm sideways, far above the noise
            assert found.offset == found.best != 0.0
            assert found.gain > 2 * found.se
            # the stage at the offset covers the turns held out at the nominal rate
            fraction, count = found.stage.heldout.coverage['turning'][0.9]
            assert abs(fraction - 0.9) < Z4 * math.sqrt(0.09 / count) + 0.01
