"""Core odometry model (Tables 5.5, 5.6): the book exactly, rotation in place, reverse driving."""

import math

import numpy as np
from odometry_scenes import random_scene
import pytest
from scipy import stats

from motion_model_ros.core import reference
from motion_model_ros.core.odometry_model import (log_motion_model_odometry, motion_model_odometry,
                                                  odometry_deltas, sample_motion_model_odometry)

P_MIN = 1e-3
Z = stats.norm.isf(P_MIN / 2.0)  # two-sided, 3.29 standard errors
EPS = np.finfo(np.float64).eps
BOOK = {'min_translation': 0.0, 'fold_reverse': False}
ALPHAS = (0.02, 0.01, 0.01, 0.005)
KURTOSIS = {'normal': 3.0, 'normal_12': 2.9, 'triangular': 2.4}  # mu4 / b2^2, see noise tests


# the book's tables literally, one pose at a time (the oracle)
wrap = reference.wrap
book_deltas = reference.odometry_deltas
book_variances = reference.odometry_variances
book_table_5_5 = reference.motion_model_odometry


def test_deltas_known_geometry():
    rot1, trans, rot2 = odometry_deltas((0, 0, 0), (1, 1, math.pi / 2), 0.0)
    assert (float(rot1), float(trans), float(rot2)) == pytest.approx(
        (math.pi / 4, math.sqrt(2), math.pi / 4), abs=1e-15)
    rot1, trans, rot2 = odometry_deltas((0, 0, 0), (-1, 0, 0), 0.0)  # straight backwards
    assert (float(rot1), float(trans), float(rot2)) == pytest.approx((-math.pi, 1, -math.pi))
    # rotation in place: below min_translation rot1 = 0 and the whole turn is rot2
    rot1, trans, rot2 = odometry_deltas((0, 0, 0), (0.004, 0.003, 1.2), 0.01)
    assert float(rot1) == 0.0 and float(trans) == pytest.approx(0.005)
    assert float(rot2) == pytest.approx(1.2)
    rot1, trans, rot2 = odometry_deltas((0, 0, 0), (0.004, 0.003, 1.2), 0.0)
    assert float(rot1) == pytest.approx(math.atan2(0.003, 0.004))
    assert float(rot2) == pytest.approx(1.2 - math.atan2(0.003, 0.004))
    # broadcasting over leading axes
    rot1, trans, rot2 = odometry_deltas(np.zeros((4, 1, 3)), np.ones((1, 5, 3)))
    assert rot1.shape == trans.shape == rot2.shape == (4, 5)


def test_zero_noise_sampler_is_table_5_6_exactly():
    """Only the relative motion of the odometry counts; the particle moves by it exactly."""
    rng = np.random.default_rng(30)
    for _ in range(200):
        u_t, x_prev = random_scene(rng)
        result = sample_motion_model_odometry(u_t, np.array([x_prev]), (0, 0, 0, 0),
                                              np.random.default_rng(0), **BOOK)[0]
        rot1, trans, rot2 = book_deltas(*u_t)
        expected = (x_prev[0] + trans * math.cos(x_prev[2] + rot1),
                    x_prev[1] + trans * math.sin(x_prev[2] + rot1),
                    wrap(x_prev[2] + rot1 + rot2))
        # rounding: deltas from coordinates <= 7 (atan2 and hypot of differences: ~4 eps * 7
        # / trans in the angle, trans >= 0.05), the step of length <= 2: below 1e-12
        assert result[:2] == pytest.approx(expected[:2], abs=1e-12)
        assert abs(wrap(result[2] - expected[2])) <= 1e-12
        assert -math.pi <= result[2] < math.pi


def test_zero_noise_pose_wraps_to_minus_pi():
    result = sample_motion_model_odometry(((1, 1, 0), (2, 1, math.pi / 2)),
                                          np.array([[0.0, 0.0, math.pi / 2]]), (0, 0, 0, 0),
                                          np.random.default_rng(0), **BOOK)[0]
    np.testing.assert_allclose(result, [0.0, 1.0, -math.pi], atol=1e-15)


@pytest.mark.parametrize('distribution', ['normal', 'triangular'])
@pytest.mark.parametrize('variances_of', ['hypothesis', 'control'])
def test_density_is_table_5_5_exactly(distribution, variances_of):
    rng = np.random.default_rng(31)
    nonzero = 0
    for _ in range(300):
        u_t, x_prev = random_scene(rng)
        rot1, trans, rot2 = book_deltas(*u_t)
        # a hypothesis near the odometry's prediction, so that densities are not all zero
        heading = x_prev[2] + rot1 + rng.normal(0, 0.1)
        length = trans * (1 + rng.normal(0, 0.1))
        x_t = (x_prev[0] + length * math.cos(heading), x_prev[1] + length * math.sin(heading),
               wrap(x_prev[2] + rot1 + rot2 + rng.normal(0, 0.1)))
        expected = book_table_5_5(x_t, u_t, x_prev, ALPHAS, distribution, variances_of)
        got = motion_model_odometry(x_t, u_t, x_prev, ALPHAS, distribution,
                                    variance_from=variances_of, **BOOK)
        # the two evaluations differ by rounding of the deltas (~1e-14 rad) which moves a
        # Gaussian's exponent by |a| err / b2 < 1e-10 for the variances here (b2 >= 1e-5)
        assert got == pytest.approx(expected, rel=1e-8, abs=1e-300)
        nonzero += expected > 0
    assert nonzero > 100


def test_refinements_change_nothing_for_ordinary_forward_motion():
    """With |rot| < pi/2 and translation > min_translation the defaults are the book's."""
    u_t = ((1.0, 2.0, 0.3), (1.8, 2.5, 0.9))
    x_prev = np.random.default_rng(32).uniform(-2, 2, (1000, 3))
    default = sample_motion_model_odometry(u_t, x_prev, ALPHAS, np.random.default_rng(5))
    book = sample_motion_model_odometry(u_t, x_prev, ALPHAS, np.random.default_rng(5), **BOOK)
    np.testing.assert_array_equal(default, book)
    np.testing.assert_array_equal(
        motion_model_odometry(default, u_t, x_prev, ALPHAS),
        motion_model_odometry(default, u_t, x_prev, ALPHAS, **BOOK))


def recovered_errors(samples, u_t, x_prev, min_translation=0.0):
    """Return the error variables a sample drew: delta - delta_hat (wrapped), from its pose."""
    rot1, trans, rot2 = odometry_deltas(u_t[0], u_t[1], min_translation)
    rot1_hat, trans_hat, rot2_hat = odometry_deltas(x_prev, samples, 0.0)
    return np.stack([wrap(rot1 - rot1_hat), trans - trans_hat, wrap(rot2 - rot2_hat)])


def assert_zero_mean_with_variance(errors, variances, kurtosis):
    """Mean within Z sqrt(b2 / n); mean square within Z b2 sqrt((kurtosis - 1) / n)."""
    n = errors.shape[-1]
    for error, b2 in zip(errors, variances):
        assert abs(np.mean(error)) <= Z * math.sqrt(b2 / n)
        assert abs(np.mean(error * error) - b2) <= Z * b2 * math.sqrt((kurtosis - 1.0) / n)


@pytest.mark.parametrize('distribution', ['normal', 'normal_12', 'triangular'])
def test_sampler_draws_the_book_variances(distribution):
    u_t = ((0.0, 0.0, 0.0), (1.0, 0.4, 0.8))
    x_prev = np.tile([2.0, -1.0, 0.5], (200_000, 1))
    samples = sample_motion_model_odometry(u_t, x_prev, ALPHAS, np.random.default_rng(33),
                                           distribution, **BOOK)
    errors = recovered_errors(samples, u_t, x_prev)
    variances = book_variances(*book_deltas(*u_t), ALPHAS)
    assert_zero_mean_with_variance(errors, variances, KURTOSIS[distribution])
    # independent: sample correlations have standard error 1 / sqrt(n)
    correlation = np.corrcoef(errors)
    assert np.all(np.abs(correlation[np.triu_indices(3, 1)]) <= Z / math.sqrt(errors.shape[1]))


ROTATE_IN_PLACE = ((0.0, 0.0, 0.0), (0.004, 0.003, 1.2))  # 5 mm drift while turning 1.2 rad


def test_rotation_in_place_sampler():
    """
    Refinement on: rot1 = 0, the particle drifts straight ahead and turns by rot2 = 1.2.

    Off (the book): rot1 = atan2(0.003, 0.004) = 0.64 rad, so the 5 mm drift goes off at a
    random-looking angle with noise alpha1 rot1^2. alpha4 = 0 and a small alpha3 keep the
    translation noise (sigma 0.5 mm) far from the 5 mm drift, so that every sample's
    (rot1_hat, trans_hat, rot2_hat) can be recovered from its end pose.
    """
    alphas = (0.05, 0.05, 0.01, 0.0)
    n = 200_000
    x_prev = np.tile([1.0, 1.0, -0.4], (n, 1))
    for min_translation in (0.01, 0.0):
        samples = sample_motion_model_odometry(ROTATE_IN_PLACE, x_prev, alphas,
                                               np.random.default_rng(34),
                                               min_translation=min_translation)
        deltas = odometry_deltas(*ROTATE_IN_PLACE, min_translation)
        rot1, trans, rot2 = (float(d) for d in deltas)
        if min_translation > 0.0:
            assert rot1 == 0.0 and rot2 == pytest.approx(1.2)
        else:
            assert rot1 == pytest.approx(math.atan2(0.003, 0.004))
            assert rot2 == pytest.approx(1.2 - math.atan2(0.003, 0.004))
        errors = recovered_errors(samples, ROTATE_IN_PLACE, x_prev, min_translation)
        assert_zero_mean_with_variance(errors, book_variances(rot1, trans, rot2, alphas), 3.0)
        # the drift's direction relative to the start heading
        drift = np.arctan2(samples[:, 1] - 1.0, samples[:, 0] - 1.0) + 0.4
        sigma = math.sqrt(book_variances(rot1, trans, rot2, alphas)[0])
        if min_translation > 0.0:
            # straight ahead, sigma = sqrt(a2) 5 mm = 1.1 mrad; P(any of n beyond 6 sigma)
            # <= n erfc(6 / sqrt(2)) = 4e-4
            assert np.max(np.abs(drift)) < 6 * sigma
        else:
            # around 0.64 rad with sigma = 0.14 rad; the sample median's standard error is
            # sqrt(pi / 2) sigma / sqrt(n)
            assert abs(np.median(drift) - rot1) <= Z * math.sqrt(math.pi / 2 / n) * sigma


def test_rotation_in_place_density():
    """On: the book's density cannot depend on the direction of a tiny drift; off it does."""
    x_prev = (1.0, 1.0, -0.4)
    directions = np.linspace(-math.pi, math.pi, 13)
    drift = 0.005 * np.column_stack([np.cos(directions), np.sin(directions)])
    x_t = np.column_stack([1.0 + drift[:, 0], 1.0 + drift[:, 1], np.full(13, -0.4 + 1.2)])
    alphas = (0.05, 0.05, 0.05, 0.05)
    on = log_motion_model_odometry(x_t, ROTATE_IN_PLACE, x_prev, alphas)
    assert np.all(np.isfinite(on))
    assert np.ptp(on) <= 1e-12 * np.max(np.abs(on)) + 1e-12
    off = log_motion_model_odometry(x_t, ROTATE_IN_PLACE, x_prev, alphas, min_translation=0.0)
    assert np.ptp(off) > 5.0  # e^5: the garbage direction of atan2 decides


def test_rotation_in_place_exact_density_follows_the_sampler():
    """'control' is the sampler's density: with rot1 = 0 the drift goes straight ahead/back."""
    x_prev = (1.0, 1.0, -0.4)
    directions = -0.4 + np.linspace(-math.pi, math.pi, 12, endpoint=False)
    drift = 0.005 * np.column_stack([np.cos(directions), np.sin(directions)])
    x_t = np.column_stack([1.0 + drift[:, 0], 1.0 + drift[:, 1], np.full(12, -0.4 + 1.2)])
    exact = log_motion_model_odometry(x_t, ROTATE_IN_PLACE, x_prev, (0.05,) * 4,
                                      variance_from='control', jacobian=True)
    # directions[0] is straight back, directions[6] straight ahead (the heading): the sampler
    # puts the drift there (test above), backwards whenever its trans_hat comes out negative
    assert set(np.argsort(exact)[-2:]) == {0, 6}
    assert np.min(exact) < np.max(exact) - 100.0


FORWARD = ((0.0, 0.0, 0.0), (1.0, 0.0, 0.0))
BACKWARD = ((0.0, 0.0, 0.0), (-1.0, 0.0, 0.0))  # rot1 = -pi, rot2 = pi: reverse driving


def cloud_moments(samples, x_prev):
    """Variances of the end pose in the start frame: along, across, heading."""
    d = samples[:, :2] - x_prev[:2]
    along = d[:, 0] * math.cos(x_prev[2]) + d[:, 1] * math.sin(x_prev[2])
    across = d[:, 1] * math.cos(x_prev[2]) - d[:, 0] * math.sin(x_prev[2])
    turn = wrap(samples[:, 2] - x_prev[2])
    return [np.abs(along), across, turn]


def test_reverse_driving_sampler_fold_on_and_off():
    """
    fold_reverse: backwards is as noisy as forwards; without it, alpha1 pi^2 explodes.

    Compared variances come from independent clouds; the standard error of a sample variance
    is estimated from the cloud's own fourth moment: sqrt((m4 - s^4) / n), distribution-free.
    """
    alphas = (0.002, 0.002, 0.01, 0.001)
    n = 200_000
    x_prev = np.array([2.0, 1.0, 0.4])
    start = np.tile(x_prev, (n, 1))
    forward = cloud_moments(sample_motion_model_odometry(
        FORWARD, start, alphas, np.random.default_rng(35)), x_prev)
    backward = cloud_moments(sample_motion_model_odometry(
        BACKWARD, start, alphas, np.random.default_rng(36)), x_prev)
    for f, b in zip(forward, backward):
        error = math.sqrt((np.mean((f - f.mean()) ** 4) - np.var(f) ** 2
                           + np.mean((b - b.mean()) ** 4) - np.var(b) ** 2) / n)
        assert abs(np.var(f) - np.var(b)) <= Z * error
        assert abs(np.mean(f) - np.mean(b)) <= Z * math.sqrt((np.var(f) + np.var(b)) / n)
    # the heading's variance is var_rot1 + var_rot2 = 2 a2 trans^2 with the fold
    a1, a2 = alphas[:2]
    folded = 2 * a2
    assert abs(np.var(backward[2]) - folded) <= Z * folded * math.sqrt(2.0 / n)
    # and 2 (a1 pi^2 + a2) without it: 10.9 times larger
    unfolded_samples = sample_motion_model_odometry(BACKWARD, start, alphas,
                                                    np.random.default_rng(37),
                                                    fold_reverse=False)
    unfolded = 2 * (a1 * math.pi ** 2 + a2)
    turn = cloud_moments(unfolded_samples, x_prev)[2]
    assert abs(np.var(turn) - unfolded) <= Z * unfolded * math.sqrt(2.0 / n)


@pytest.mark.parametrize('variance_from', ['hypothesis', 'control'])
@pytest.mark.parametrize('distribution', ['normal', 'triangular'])
def test_reverse_driving_density_fold_on_and_off(distribution, variance_from):
    """With the fold, p(x_t | backward) = p(point reflection of x_t | forward), exactly."""
    alphas = (0.002, 0.002, 0.01, 0.001)
    x_prev = np.array([2.0, 1.0, 0.4])
    rng = np.random.default_rng(38)
    ahead = x_prev + [math.cos(0.4), math.sin(0.4), 0.0]
    x_t = ahead + rng.normal(0, 0.05, (400, 3))
    reflected = x_t.copy()
    reflected[:, :2] = 2 * x_prev[:2] - x_t[:, :2]
    options = {'variance_from': variance_from, 'jacobian': False}
    forward = motion_model_odometry(x_t, FORWARD, x_prev, alphas, distribution, **options)
    backward = motion_model_odometry(reflected, BACKWARD, x_prev, alphas, distribution,
                                     **options)
    assert np.count_nonzero(forward) > 100
    np.testing.assert_allclose(backward, forward, rtol=1e-8, atol=1e-10 * forward.max())
    # without the fold the reverse peak is far lower: the rotation variances grow from a2 to
    # a1 pi^2 + a2 (10.9 times), the translation's from a3 to a3 + 2 a4 pi^2 (3 times), so the
    # peak drops by a factor ~ 1 / (10.9 sqrt(3)) = 0.05; 0.5 leaves room for the
    # hypothesis-dependent variances
    book_backward = motion_model_odometry(reflected, BACKWARD, x_prev, alphas, distribution,
                                          fold_reverse=False, **options)
    assert book_backward.max() < 0.5 * forward.max()


def test_jacobian_is_the_translation():
    """jacobian=True divides by |det d(x, y, theta) / d(rot1, trans, rot2)| = trans_hat."""
    x_prev = np.array([0.5, -0.2, 0.3])
    u_t = ((0, 0, 0), (1.0, 0.3, 0.2))
    rng = np.random.default_rng(39)
    x_t = x_prev + [0.9, 0.5, 0.2] + rng.normal(0, 0.05, (50, 3))
    trans_hat = np.hypot(x_t[:, 0] - x_prev[0], x_t[:, 1] - x_prev[1])
    for variance_from in ('hypothesis', 'control'):
        plain = log_motion_model_odometry(x_t, u_t, x_prev, ALPHAS, variance_from=variance_from)
        density = log_motion_model_odometry(x_t, u_t, x_prev, ALPHAS, jacobian=True,
                                            variance_from=variance_from)
        np.testing.assert_allclose(plain - density, np.log(trans_hat), rtol=0, atol=1e-12)
    # and that determinant, by central differences (step 1e-6: error ~ 1e-10)
    h = 1e-6
    for rot1, trans, rot2 in ((0.3, 1.2, -0.4), (-2.9, 0.4, 2.0)):
        def pose(p):
            return np.array([p[1] * math.cos(0.3 + p[0]), p[1] * math.sin(0.3 + p[0]),
                             0.3 + p[0] + p[2]])

        columns = [(pose(np.array([rot1, trans, rot2]) + step) -
                    pose(np.array([rot1, trans, rot2]) - step)) / (2 * h)
                   for step in h * np.eye(3)]
        assert abs(np.linalg.det(np.column_stack(columns))) == pytest.approx(trans, rel=1e-8)


def test_fast_trig_error_below_documented_bound():
    """fast_trig: the step's error is documented as below 1e-6 of its length."""
    x_prev = np.random.default_rng(40).uniform(-3, 3, (2000, 3))
    u_t = ((0.0, 0.0, 0.0), (1.3, -0.8, 0.9))
    exact = sample_motion_model_odometry(u_t, x_prev, (0, 0, 0, 0), np.random.default_rng(0))
    fast = sample_motion_model_odometry(u_t, x_prev, (0, 0, 0, 0), np.random.default_rng(0),
                                        fast_trig=True)
    step = np.hypot(*(exact[:, :2] - x_prev[:, :2]).T)
    error = np.hypot(*(fast[:, :2] - exact[:, :2]).T)
    assert np.all(error <= 1e-6 * step)
    np.testing.assert_array_equal(fast[:, 2], exact[:, 2])  # headings stay float64


@pytest.mark.parametrize('n', [1, 700, 16384, 16385, 40000])
def test_one_control_has_the_bits_of_the_same_control_per_particle(n):
    """One control's rows scaled and shifted in one call each: the per-particle path's bits."""
    rng = np.random.default_rng(n)
    x_prev = rng.normal(0.0, 2.0, (n, 3))
    u_t = np.array([[0.1, -0.2, 0.3], [0.35, -0.1, -0.2]])
    alphas = (0.1, 0.05, 0.2, 0.01)
    one = sample_motion_model_odometry(u_t, x_prev, alphas, np.random.default_rng(2))
    each = sample_motion_model_odometry(np.broadcast_to(u_t, (n, 2, 3)), x_prev, alphas,
                                        np.random.default_rng(2))
    assert np.array_equal(one.view(np.int64), each.view(np.int64))
    in_place = x_prev.copy()
    sample_motion_model_odometry(u_t, in_place, alphas, np.random.default_rng(2), out=in_place)
    assert np.array_equal(in_place.view(np.int64), one.view(np.int64))


def test_one_controls_deltas_are_the_arrays_bit_for_bit():
    """The scalar path of one control (_deltas_of_one) against odometry_deltas, exactly."""
    from motion_model_ros.core.odometry_model import _deltas_of_one, odometry_deltas
    rng = np.random.default_rng(61)
    n = 2000
    start = np.column_stack([rng.uniform(-50, 50, (n, 2)), rng.uniform(-np.pi, np.pi, n)])
    step = np.column_stack([rng.normal(0.0, 0.5, (n, 2)), rng.uniform(-4.0, 4.0, n)])
    step[:200, :2] *= 1e-3  # translations below min_translation: rotation in place
    step[200:300, :2] = 0.0
    step[300:400, 2] = np.pi - start[300:400, 2]  # headings landing on +-pi
    end = start + step
    arrays = odometry_deltas(start, end, 0.01)
    for k in range(n):  # one control at a time: the scalar path's own calls
        assert _deltas_of_one(start[k].tolist(), end[k].tolist(), 0.01) == tuple(
            float(values[k]) for values in arrays), k
