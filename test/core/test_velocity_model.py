"""Core velocity model (Tables 5.1, 5.3): exact kinematics, tiny omega, inverse, symmetry."""

import math

import numpy as np
import pytest

from motion_model_ros.core import noise, reference
from motion_model_ros.core.velocity_model import (log_motion_model_velocity, motion_model_velocity,
                                                  sample_motion_model_velocity, velocity_inverse,
                                                  velocity_jacobian)

EPS = np.finfo(np.float64).eps
ZERO = (0.0,) * 6
ALPHAS = (0.01, 0.005, 0.02, 0.01, 0.01, 0.005)


# the book's tables literally, one pose at a time (the oracle)
wrap = reference.wrap
book_end_pose = reference.velocity_end_pose


def series_end_pose(x_prev, v, omega, gamma, dt, terms=40):
    """
    Return that end pose from the Taylor series of Table 5.3 in phi = omega dt (longdouble).

    ``(v/w)(sin(theta + phi) - sin(theta)) = v dt sum_k phi^(k-1)/k! sin^(k)(theta)``: no
    division by omega, exact (to longdouble rounding) for tiny and zero omega.
    """
    ld = np.longdouble
    x, y, theta = (ld(c) for c in x_prev)
    v, omega, gamma, dt = ld(v), ld(omega), ld(gamma), ld(dt)
    phi = omega * dt
    s, c = np.sin(theta), np.cos(theta)
    sin_derivatives = (c, -s, -c, s)     # d^k/dtheta^k sin(theta), k = 1, 2, 3, 4
    minus_cos_derivatives = (s, c, -s, -c)  # -d^k/dtheta^k cos(theta)
    dx = dy = ld(0.0)
    factor = ld(1.0)  # phi^(k-1) / k!
    for k in range(1, terms + 1):
        factor = factor / k if k > 1 else ld(1.0)
        dx += factor * sin_derivatives[(k - 1) % 4]
        dy += factor * minus_cos_derivatives[(k - 1) % 4]
        factor *= phi
    return x + v * dt * dx, y + v * dt * dy, theta + phi + gamma * dt


def assert_pose_close(pose, reference, x_prev, v, omega, dt, gamma=0.0):
    """
    Compare a float64 pose with a longdouble reference, tolerance from rounding.

    The float64 evaluation adds ``x`` to a step of length ``|v dt|`` whose direction
    ``theta + phi/2`` carries an absolute rounding error ~ eps (|theta| + |phi|): the position
    error is below ``eps (|x| + |v dt| (4 + |theta| + |phi|))`` <= 15 eps (|x| + |v dt|) for
    |theta| <= pi, |phi| <= 6; we allow 32 eps (|x| + |v dt|). The heading is a sum of three
    terms: 16 eps (pi + |phi| + |gamma dt|).
    """
    scale = abs(v * dt)
    for axis in (0, 1):
        tolerance = 32 * EPS * (abs(x_prev[axis]) + scale)
        assert abs(pose[axis] - float(reference[axis])) <= tolerance, (axis, pose, reference)
    heading_error = wrap(pose[2] - float(wrap(float(reference[2]))))
    assert abs(heading_error) <= 16 * EPS * (math.pi + abs(omega * dt) + abs(gamma * dt))
    assert -math.pi <= pose[2] < math.pi


def sample_one(u_t, x_prev, dt, **kwargs):
    result = sample_motion_model_velocity(u_t, np.array([x_prev], dtype=float), dt, ZERO,
                                          np.random.default_rng(0), **kwargs)
    return result[0]


def test_straight_line_exact():
    x_prev = np.array([[1.0, -2.0, 0.3], [0.0, 0.0, -3.0], [5.0, 5.0, math.pi / 2]])
    result = sample_motion_model_velocity((1.5, 0.0), x_prev, 2.0, ZERO,
                                          np.random.default_rng(0))
    expected = x_prev.copy()
    expected[:, 0] += 3.0 * np.cos(x_prev[:, 2])
    expected[:, 1] += 3.0 * np.sin(x_prev[:, 2])
    np.testing.assert_allclose(result, expected, rtol=0.0, atol=16 * EPS * 8.0)
    # backwards in a straight line
    result = sample_motion_model_velocity((-1.5, 0.0), x_prev, 2.0, ZERO,
                                          np.random.default_rng(0))
    expected[:, :2] = x_prev[:, :2] - (expected[:, :2] - x_prev[:, :2])
    np.testing.assert_allclose(result, expected, rtol=0.0, atol=16 * EPS * 8.0)


def test_pure_rotation_exact():
    x_prev = np.array([[1.0, -2.0, 0.3], [0.0, 0.0, 3.0]])
    result = sample_motion_model_velocity((0.0, 0.7), x_prev, 3.0, ZERO,
                                          np.random.default_rng(0))
    np.testing.assert_array_equal(result[:, :2], x_prev[:, :2])  # v = 0: not a hair moved
    np.testing.assert_allclose(result[:, 2], [0.3 + 2.1, 3.0 + 2.1 - 2 * math.pi],
                               rtol=0.0, atol=1e-15)


@pytest.mark.parametrize('v_sign, omega_sign', [(1, 1), (1, -1), (-1, 1), (-1, -1)],
                         ids=['forward-ccw', 'forward-cw', 'backward-ccw', 'backward-cw'])
def test_arcs_match_the_book_formula(v_sign, omega_sign):
    rng = np.random.default_rng(100 + 10 * v_sign + omega_sign)
    for _ in range(200):
        x_prev = (rng.uniform(-10, 10), rng.uniform(-10, 10), rng.uniform(-math.pi, math.pi))
        v = v_sign * rng.uniform(0.1, 3.0)
        omega = omega_sign * rng.uniform(0.05, 3.0)
        dt = rng.uniform(0.1, 2.0)
        pose = sample_one((v, omega), x_prev, dt)
        assert_pose_close(pose, book_end_pose(x_prev, v, omega, 0.0, dt), x_prev, v, omega, dt)


def test_series_reference_agrees_with_book_formula():
    """The series reference itself: equal to the literal formula where that is well posed."""
    for omega in (0.3, -1.1, 2.5):
        book = book_end_pose((1.0, 2.0, 0.4), 1.3, omega, 0.2, 1.7)
        series = series_end_pose((1.0, 2.0, 0.4), 1.3, omega, 0.2, 1.7, terms=60)
        for a, b in zip(book, series):
            assert abs(float(a - b)) < 1e-16


@pytest.mark.parametrize('omega', [0.0, 1e-12, -1e-12, 1e-6, -1e-6, 1.9e-3, 2.1e-3])
def test_tiny_omega_no_division_by_zero_no_accuracy_loss(omega):
    """
    Tiny omega is a straight line; the result keeps full accuracy (series reference).

    ``omega = 1.9e-3, 2.1e-3`` with dt = 1 put ``phi/2`` just either side of 1e-3.
    """
    x_prev = (0.3, -0.2, 0.7)
    v, dt = 1.5, 1.0
    with np.errstate(all='raise'):
        pose = sample_one((v, omega), x_prev, dt)
    assert_pose_close(pose, series_end_pose(x_prev, v, omega, 0.0, dt), x_prev, v, omega, dt)


def test_heading_wrapped_into_range():
    x_prev = np.array([[0.0, 0.0, 3.0], [0.0, 0.0, -3.0], [0.0, 0.0, 0.0]])
    result = sample_motion_model_velocity((1.0, 0.5), x_prev, 1.0, ZERO,
                                          np.random.default_rng(0))
    np.testing.assert_allclose(result[:, 2], [3.5 - 2 * math.pi, -2.5, 0.5], atol=1e-15)
    cloud = sample_motion_model_velocity((1.0, 2.0), np.zeros((10_000, 3)), 5.0, ALPHAS,
                                         np.random.default_rng(1))
    assert np.all(cloud[:, 2] >= -math.pi) and np.all(cloud[:, 2] < math.pi)


def test_dt_zero_sampler_leaves_poses_and_rng_unchanged():
    x_prev = np.array([[1.0, 2.0, 0.5], [3.0, 4.0, 4.0]])
    rng = np.random.default_rng(7)
    state = rng.bit_generator.state
    result = sample_motion_model_velocity((1.0, 0.5), x_prev, 0.0, ALPHAS, rng)
    np.testing.assert_array_equal(result[:, :2], x_prev[:, :2])
    np.testing.assert_allclose(result[:, 2], [0.5, 4.0 - 2 * math.pi], atol=1e-15)
    assert rng.bit_generator.state == state


@pytest.mark.parametrize('dt', [0.0, -1.0, math.nan, math.inf])
def test_density_needs_positive_dt(dt):
    with pytest.raises(ValueError):
        motion_model_velocity((1, 0, 0), (1, 0), (0, 0, 0), dt, ALPHAS)
    with pytest.raises(ValueError):
        log_motion_model_velocity((1, 0, 0), (1, 0), (0, 0, 0), dt, ALPHAS)
    with pytest.raises(ValueError):
        velocity_inverse((1, 0, 0), (0, 0, 0), dt)


@pytest.mark.parametrize('dt', [-1e-9, math.nan, math.inf])
def test_sampler_rejects_negative_or_nonfinite_dt(dt):
    with pytest.raises(ValueError):
        sample_motion_model_velocity((1, 0), np.zeros((2, 3)), dt, ALPHAS,
                                     np.random.default_rng(0))


@pytest.mark.parametrize('omega', [0.0, 1e-12, 1e-6, 0.8, -0.8, 2.5])
@pytest.mark.parametrize('v', [1.2, -0.7])
def test_inverse_recovers_the_controls(v, omega):
    x_prev = (0.5, -1.5, 2.0)
    dt, gamma = 1.1, 0.07
    if abs(omega) > 0.01:
        reference = book_end_pose(x_prev, v, omega, gamma, dt)
    else:
        reference = series_end_pose(x_prev, v, omega, gamma, dt)
    x_t = [float(c) for c in reference]  # rounded to float64: |error| <= eps |x| / 2
    v_hat, omega_hat, gamma_hat = velocity_inverse(x_t, x_prev, dt)
    # Conditioning: a position error delta ~ 8 eps (|x| + |v dt|) moves the chord angle by
    # delta / |chord| and the chord length by delta, so omega_hat is off by 2 delta /
    # (|chord| dt), v_hat by (1 + |phi|) delta / (|S| dt), gamma_hat by the heading rounding
    # plus the omega error. |chord| >= 0.5 here.
    delta = 8 * EPS * (2.0 + abs(v * dt))
    chord = abs(v * dt) * (1.0 if omega == 0 else abs(math.sin(omega * dt / 2) /
                                                      (omega * dt / 2)))
    assert abs(omega_hat - omega) <= 2 * delta / (chord * dt)
    assert abs(v_hat - v) <= (1 + abs(omega * dt)) * delta / (chord / abs(v * dt) * dt)
    assert abs(gamma_hat - gamma) <= 2 * delta / (chord * dt) + 16 * EPS * 4 / dt


def test_inverse_straight_line_and_no_motion():
    """Straight motion (pitfall 2, the book's mu divides by zero) and standing still."""
    x_prev = np.array([2.0, 1.0, 0.6])
    for distance in (1.7, -1.7):
        x_t = x_prev + [distance * math.cos(0.6), distance * math.sin(0.6), 0.0]
        v_hat, omega_hat, gamma_hat = velocity_inverse(x_t, x_prev, 0.5)
        assert v_hat == pytest.approx(distance / 0.5, rel=1e-15)
        assert abs(omega_hat) <= 4 * EPS * 4 / (1.7 * 0.5)  # rounding of the lateral offset
        assert abs(gamma_hat) <= 4 * EPS * 4 / (1.7 * 0.5)
    # the robot did not move but turned: the turn is omega, no final rotation gamma
    v_hat, omega_hat, gamma_hat = velocity_inverse(x_prev + [0, 0, 0.3], x_prev, 0.5)
    assert v_hat == 0.0 and omega_hat == pytest.approx(0.6) and gamma_hat == 0.0


def exact_end_pose(u_t, x_prev, dt):
    v, omega = u_t
    if omega == 0.0:
        reference = series_end_pose(x_prev, v, omega, 0.0, dt)
    else:
        reference = book_end_pose(x_prev, v, omega, 0.0, dt)
    return np.array([float(reference[0]), float(reference[1]), wrap(float(reference[2]))])


def peak_density(u_t, alphas, distribution):
    """Return the product of the three noise densities at zero error: Table 5.1's maximum."""
    v, omega = u_t
    a = alphas
    variances = (a[0] * v * v + a[1] * omega * omega, a[2] * v * v + a[3] * omega * omega,
                 a[4] * v * v + a[5] * omega * omega)
    return math.prod(noise.prob(0.0, var, distribution) for var in variances)


@pytest.mark.parametrize('distribution', ['normal', 'triangular'])
@pytest.mark.parametrize('u_t', [(1.0, 0.5), (1.0, -0.5), (1.0, 0.0), (-1.0, 0.5),
                                 (-1.0, -0.5), (-1.0, 0.0)],
                         ids=['fwd-ccw', 'fwd-cw', 'fwd-straight', 'back-ccw', 'back-cw',
                              'back-straight'])
def test_noise_free_end_pose_has_the_peak_density(u_t, distribution):
    """
    Pitfall 1 (clockwise forward arc, ~0 with the unsigned radius) and 2 (straight line).

    The noise-free end pose inverts to zero error in all three variables, so its density is
    exactly the peak. The inverse's rounding (~1e-14) changes a Gaussian density by a relative
    (err / sigma)^2 < 1e-24 and a triangular one by err / (sqrt(6) sigma) < 1e-12.
    """
    x_prev = (0.4, -0.3, 1.0)
    dt = 1.5
    x_t = exact_end_pose(u_t, x_prev, dt)
    density = motion_model_velocity(x_t, u_t, x_prev, dt, ALPHAS, distribution)
    assert density == pytest.approx(peak_density(u_t, ALPHAS, distribution), rel=1e-9)


def mirror(pose):
    pose = np.asarray(pose, dtype=float)
    return np.stack([pose[..., 0], -pose[..., 1], -pose[..., 2]], axis=-1)


@pytest.mark.parametrize('jacobian', [False, True])
@pytest.mark.parametrize('distribution', ['normal', 'triangular'])
def test_mirror_symmetry(distribution, jacobian):
    """p(x_t | (v, w), x_prev) == p(M x_t | (v, -w), M x_prev), M: (x, y, th) -> (x, -y, -th)."""
    rng = np.random.default_rng(21)
    x_prev = np.array([0.0, 0.0, 0.0])
    for u_t in ((1.0, 0.6), (-0.8, 0.4), (1.0, 0.0)):
        x_t = exact_end_pose(u_t, x_prev, 1.0) + rng.normal(0, 0.05, (500, 3))
        density = motion_model_velocity(x_t, u_t, x_prev, 1.0, ALPHAS, distribution,
                                        jacobian=jacobian)
        mirrored = motion_model_velocity(mirror(x_t), (u_t[0], -u_t[1]), mirror(x_prev), 1.0,
                                         ALPHAS, distribution, jacobian=jacobian)
        assert np.count_nonzero(density) > 50  # not vacuous: many poses have a density
        # the two evaluations differ only by rounding, which moves the Gaussian's exponent
        # by |a / sigma^2| err ~ 100 * 1e-15
        np.testing.assert_allclose(mirrored, density, rtol=1e-9, atol=1e-12 * density.max())
    # the exact clockwise end pose: the same density as its counter-clockwise mirror
    cw = motion_model_velocity(exact_end_pose((1.0, -0.5), x_prev, 1.0), (1.0, -0.5), x_prev,
                               1.0, ALPHAS, distribution, jacobian=jacobian)
    ccw = motion_model_velocity(exact_end_pose((1.0, 0.5), x_prev, 1.0), (1.0, 0.5), x_prev,
                                1.0, ALPHAS, distribution, jacobian=jacobian)
    assert cw == pytest.approx(ccw, rel=1e-9) and cw > 0.0


def test_rigid_motion_invariance():
    """Moving and rotating the whole scene changes nothing."""
    rng = np.random.default_rng(22)
    x_prev = np.array([0.3, 0.2, 0.1])
    x_t = exact_end_pose((1.0, 0.7), x_prev, 1.0) + rng.normal(0, 0.05, (300, 3))
    angle, shift = 2.5, np.array([10.0, -4.0])
    rotation = np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])

    def move(pose):
        moved = np.array(pose, dtype=float)
        moved[..., :2] = moved[..., :2] @ rotation.T + shift
        moved[..., 2] = wrap(moved[..., 2] + angle)
        return moved

    for distribution in ('normal', 'triangular'):
        a = log_motion_model_velocity(x_t, (1.0, 0.7), x_prev, 1.0, ALPHAS, distribution)
        b = log_motion_model_velocity(move(x_t), (1.0, 0.7), move(x_prev), 1.0, ALPHAS,
                                      distribution)
        finite = np.isfinite(a)
        assert np.count_nonzero(finite) > 100
        np.testing.assert_array_equal(np.isfinite(b), finite)
        np.testing.assert_allclose(b[finite], a[finite], rtol=0.0, atol=1e-9)


book_table_5_1 = reference.motion_model_velocity


def test_book_table_5_1_agrees_where_it_is_right_and_fails_on_clockwise_forward():
    """
    Where the centre is on the robot's left (v omega > 0) the book is right: equal values.

    On a forward clockwise arc the book's v_hat = omega_hat r* < 0: its density of the exact
    noise-free end pose is ~0, the core's is the peak (pitfall 1).
    """
    rng = np.random.default_rng(23)
    for _ in range(300):
        sign = rng.choice([-1.0, 1.0])
        v_hat, omega_hat = sign * rng.uniform(0.3, 2.0), sign * rng.uniform(0.2, 1.5)
        gamma_hat, dt = rng.normal(0, 0.1), rng.uniform(0.5, 1.5)
        x_prev = (rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(-math.pi, math.pi))
        x_t = [float(c) for c in book_end_pose(x_prev, v_hat, omega_hat, gamma_hat, dt)]
        u_t = (v_hat * (1 + rng.normal(0, 0.1)), omega_hat + rng.normal(0, 0.1))
        expected = book_table_5_1(x_t, u_t, x_prev, dt, ALPHAS)
        assert motion_model_velocity(x_t, u_t, x_prev, dt, ALPHAS) == pytest.approx(
            expected, rel=1e-8)
    x_prev = (0.0, 0.0, 0.0)
    x_t = exact_end_pose((1.0, -0.5), x_prev, 1.0)
    core = motion_model_velocity(x_t, (1.0, -0.5), x_prev, 1.0, ALPHAS)
    book = book_table_5_1(x_t, (1.0, -0.5), x_prev, 1.0, ALPHAS)
    assert core == pytest.approx(peak_density((1.0, -0.5), ALPHAS, 'normal'), rel=1e-9)
    assert book < 1e-10 * core


def forward_map(params, x_prev, dt):
    v, omega, gamma = params
    return np.array([float(c) for c in book_end_pose(x_prev, v, omega, gamma, dt)])


def test_jacobian_matches_finite_differences():
    """
    jacobian=True divides by |det d(x, y, theta) / d(v, omega, gamma)| of Table 5.3.

    Central differences with step h = 1e-5 have truncation error ~ h^2 |f'''| / 6 ~ 1e-10 and
    rounding ~ eps / h ~ 1e-11 per entry, so the determinant is good to ~1e-8 relative.
    """
    rng = np.random.default_rng(24)
    h = 1e-5
    for _ in range(50):
        params = np.array([rng.choice([-1, 1]) * rng.uniform(0.3, 2.0),
                           rng.choice([-1, 1]) * rng.uniform(0.2, 2.0), rng.normal(0, 0.2)])
        dt = rng.uniform(0.5, 1.5)
        x_prev = (rng.uniform(-2, 2), rng.uniform(-2, 2), rng.uniform(-3, 3))
        columns = []
        for k in range(3):
            step = np.zeros(3)
            step[k] = h
            difference = forward_map(params + step, x_prev, dt) - forward_map(params - step,
                                                                              x_prev, dt)
            difference[2] = wrap(difference[2])
            columns.append(difference / (2 * h))
        determinant = abs(np.linalg.det(np.column_stack(columns)))
        assert velocity_jacobian(params[0], params[1], dt) == pytest.approx(determinant,
                                                                            rel=1e-7)
        x_t = forward_map(params, x_prev, dt)
        u_t = (params[0] * 1.05, params[1] - 0.05)
        ratio = (log_motion_model_velocity(x_t, u_t, x_prev, dt, ALPHAS)
                 - log_motion_model_velocity(x_t, u_t, x_prev, dt, ALPHAS, jacobian=True))
        assert ratio == pytest.approx(math.log(determinant), abs=1e-7)


def test_fast_trig_error_below_documented_bound():
    """fast_trig: the step's error is documented as below 1e-6 of its length."""
    x_prev = np.random.default_rng(25).uniform(-3, 3, (2000, 3))
    exact = sample_motion_model_velocity((1.3, 0.9), x_prev, 1.5, ZERO,
                                         np.random.default_rng(0))
    fast = sample_motion_model_velocity((1.3, 0.9), x_prev, 1.5, ZERO,
                                        np.random.default_rng(0), fast_trig=True)
    step = np.hypot(*(exact[:, :2] - x_prev[:, :2]).T)
    error = np.hypot(*(fast[:, :2] - exact[:, :2]).T)
    assert np.all(error <= 1e-6 * step)
    np.testing.assert_allclose(fast[:, 2], exact[:, 2], rtol=0.0, atol=1e-6)
