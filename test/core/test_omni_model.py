"""Core omnidirectional model (Nav2's OmniMotionModel): exact kinematics, noise, density."""

import math

import numpy as np
import pytest
from scipy import stats

from density_checks import (assert_agreement, assert_zero_mean_with_variance, chi_square,
                            integral_over_poses, KURTOSIS, SUB)

from motion_model_ros.core import draw_sampler_noise, noise, reference
from motion_model_ros.core._kernels import BLOCK_SIZE
from motion_model_ros.core.alphas import OmniAlphas
from motion_model_ros.core.odometry_model import sample_motion_model_odometry
from motion_model_ros.core.omni_model import (log_motion_model_omni, motion_model_omni,
                                              omni_deltas, omni_errors,
                                              sample_motion_model_omni)

P_MIN = 1e-3
Z = stats.norm.isf(P_MIN / 2.0)  # two-sided, 3.29 standard errors
ALPHAS = (0.02, 0.01, 0.01, 0.005, 0.02)
# Sub-cells per bin axis for the chi-square quadrature: the omni triangular density's kinks
# lie across the grid's axes (a rotated box), so it needs 20, not 16, for the non-centrality
# bound of test_agreement (lambda_k falls as k^-4: 6.5 at 16 gives 2.7 at 20).
OMNI_SUB = {**SUB, 'triangular': 20}


def wrap(angle):
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def reference_step(odom_prev, odom_now, pose, alphas, standard=(0.0, 0.0, 0.0)):
    """Nav2's loop for one particle (the oracle in core.reference, conventions there)."""
    return reference.omni_step(odom_prev, odom_now, pose, alphas, standard)


def random_scene(rng):
    odom_prev = (rng.uniform(-5, 5), rng.uniform(-5, 5), rng.uniform(-math.pi, math.pi))
    direction = rng.uniform(-math.pi, math.pi)
    length = rng.uniform(0.01, 2.0)
    odom_now = (odom_prev[0] + length * math.cos(direction),
                odom_prev[1] + length * math.sin(direction),
                odom_prev[2] + rng.uniform(-2.0, 2.0))
    x_prev = (rng.uniform(-5, 5), rng.uniform(-5, 5), rng.uniform(-math.pi, math.pi))
    return (odom_prev, odom_now), x_prev


def assert_poses_close(result, expected, tolerance):
    result, expected = np.asarray(result), np.asarray(expected)
    np.testing.assert_allclose(result[..., :2], expected[..., :2], rtol=0, atol=tolerance)
    assert np.all(np.abs(wrap(result[..., 2] - expected[..., 2])) <= tolerance)
    assert np.all((-math.pi <= result[..., 2]) & (result[..., 2] < math.pi))


def test_deltas_known_geometry():
    bearing, trans, rot = omni_deltas((1.0, 1.0, math.pi / 2), (1.0, 3.0, -math.pi / 2))
    assert float(bearing) == 0.0  # straight ahead: the odometry heads +y
    assert float(trans) == 2.0
    assert float(rot) == -math.pi  # wrapped into [-pi, pi)
    bearing, trans, rot = omni_deltas((0.0, 0.0, 0.0), (0.0, -0.5, 0.25))
    assert float(bearing) == -math.pi / 2 and float(trans) == 0.5 and float(rot) == 0.25
    assert float(omni_deltas((2.0, 1.0, 1.0), (2.0, 1.0, 1.5))[0]) == 0.0  # no step: 0


def test_zero_noise_is_the_odometry_step_in_each_particle_frame():
    """The odometry's displacement, in its own frame, is applied in each particle's frame."""
    rng = np.random.default_rng(50)
    for _ in range(200):
        u_t, x_prev = random_scene(rng)
        result = sample_motion_model_omni(u_t, np.array([x_prev]), (0,) * 5,
                                          np.random.default_rng(0))[0]
        (x0, y0, t0), (x1, y1, t1) = u_t
        forward = (x1 - x0) * math.cos(t0) + (y1 - y0) * math.sin(t0)
        left = (y1 - y0) * math.cos(t0) - (x1 - x0) * math.sin(t0)
        expected = (x_prev[0] + forward * math.cos(x_prev[2]) - left * math.sin(x_prev[2]),
                    x_prev[1] + forward * math.sin(x_prev[2]) + left * math.cos(x_prev[2]),
                    wrap(x_prev[2] + t1 - t0))
        # coordinates <= 7, steps <= 2: the bearing's atan2/hypot and the half-angle
        # trigonometry round at ~1e-15 relative; 1e-12 leaves room
        assert_poses_close(result, expected, 1e-12)
        assert_poses_close(result, reference_step(*u_t, x_prev, (0,) * 5), 1e-12)


def test_sideways_odometry_moves_a_turned_particle_sideways():
    """Pure strafe to the left in the odometry frame; a particle facing +y moves to -x."""
    u_t = ((3.0, -1.0, 0.0), (3.0, -0.5, 0.0))
    x_prev = np.array([[1.0, 2.0, math.pi / 2], [0.0, 0.0, math.pi]])
    result = sample_motion_model_omni(u_t, x_prev, (0,) * 5, np.random.default_rng(0))
    np.testing.assert_allclose(result, [[0.5, 2.0, math.pi / 2], [0.0, -0.5, -math.pi]],
                               rtol=0, atol=1e-15)


@pytest.mark.parametrize('alphas', [ALPHAS, ALPHAS + (0.05,)])
@pytest.mark.parametrize('count', [7, BLOCK_SIZE + 5])  # one block, and two
def test_sampler_is_the_reference_with_the_same_draws(alphas, count):
    """The sampler scales the three standard draws of each particle exactly as Nav2 does."""
    rng = np.random.default_rng(51)
    u_t, _ = random_scene(rng)
    x_prev = np.column_stack([rng.uniform(-5, 5, (count, 2)), rng.uniform(-3, 3, count)])
    result = sample_motion_model_omni(u_t, x_prev, alphas, np.random.default_rng(9))
    drawn = draw_sampler_noise(np.random.default_rng(9), 'normal', count)
    for block_start in (0, count - 1) if count > BLOCK_SIZE else range(count):
        block = block_start // BLOCK_SIZE * BLOCK_SIZE
        size = min(BLOCK_SIZE, count - block)
        standard = drawn[3 * block:3 * (block + size)].reshape(3, size)[:, block_start - block]
        assert_poses_close(result[block_start],
                           reference_step(*u_t, x_prev[block_start], alphas, standard), 1e-12)


def test_in_place_per_particle_controls_and_fast_trig():
    rng = np.random.default_rng(52)
    scenes = [random_scene(rng) for _ in range(300)]
    controls = np.array([u_t for u_t, _ in scenes])
    x_prev = np.array([x for _, x in scenes])
    separate = np.array([sample_motion_model_omni(u_t, np.array([x]), (0,) * 5,
                                                  np.random.default_rng(0))[0]
                         for u_t, x in scenes])
    together = sample_motion_model_omni(controls, x_prev, (0,) * 5, np.random.default_rng(0))
    assert_poses_close(together, separate, 1e-12)
    in_place = x_prev.copy()
    assert sample_motion_model_omni(controls, in_place, (0,) * 5, np.random.default_rng(0),
                                    out=in_place) is in_place
    np.testing.assert_array_equal(in_place, together)
    fast = sample_motion_model_omni(controls, x_prev, (0,) * 5, np.random.default_rng(0),
                                    fast_trig=True)
    step = np.hypot(*(together[:, :2] - x_prev[:, :2]).T)
    assert np.all(np.hypot(*(fast[:, :2] - together[:, :2]).T) <= 1e-6 * step)
    np.testing.assert_array_equal(fast[:, 2], together[:, 2])


def test_no_motion_leaves_particles_where_they_are():
    """No step and no turn: every variance is 0, the sampler is the identity (theta wrapped)."""
    x_prev = np.array([[1.0, 2.0, 3.0], [-1.0, 0.5, 4.0]])
    u_t = ((0.3, 0.2, 0.1), (0.3, 0.2, 0.1))
    result = sample_motion_model_omni(u_t, x_prev, (1.0,) * 5, np.random.default_rng(0))
    np.testing.assert_array_equal(result[:, :2], x_prev[:, :2])
    np.testing.assert_allclose(result[:, 2], [3.0, 4.0 - 2 * math.pi], rtol=0, atol=1e-15)
    density = motion_model_omni(result, u_t, x_prev, (1.0,) * 5)
    assert np.all(density == np.inf)  # a Dirac, evaluated on its support
    assert motion_model_omni((1.0, 2.0001, 3.0), u_t, x_prev[0], (1.0,) * 5) == 0.0


@pytest.mark.parametrize('distribution', ['normal', 'normal_12', 'triangular'])
@pytest.mark.parametrize('alphas', [ALPHAS, ALPHAS + (0.05,)])
def test_sampler_draws_the_nav2_variances(distribution, alphas):
    u_t = ((0.0, 0.0, 0.3), (0.4, 0.7, 1.1))  # bearing 0.75 rad off the heading, r = 0.8
    n = 200_000
    x_prev = np.column_stack([np.full((n, 2), 0.5), np.linspace(-3.0, 3.0, n)])
    samples = sample_motion_model_omni(u_t, x_prev, alphas, np.random.default_rng(53),
                                       distribution)
    errors, variances = omni_errors(samples, u_t, x_prev, alphas)
    t, r = math.hypot(0.4, 0.7), 0.8
    a1, a2, a3, a4, a5 = alphas[:5]
    a6 = alphas[5] if len(alphas) > 5 else a4
    expected = (a3 * t * t + a4 * r * r, a1 * r * r + a2 * t * t, a6 * r * r + a5 * t * t)
    np.testing.assert_allclose(variances, expected, rtol=1e-14)
    assert_zero_mean_with_variance(errors, expected, KURTOSIS[distribution])


def test_rotation_in_place_spreads_the_cloud_sideways_unlike_the_diff_model():
    """
    Turning 1 rad in place, Nav2's omni noise is alpha4 r^2 in every direction (a disc).

    The differential model puts its alpha4 noise along the heading only (a line). Variances
    of the position in the start frame, with standard errors sqrt(2 / n) b2 (Gaussian).
    """
    n = 200_000
    u_t = ((0.0, 0.0, 0.0), (0.0, 0.0, 1.0))
    x_prev = np.tile([1.0, -2.0, 0.6], (n, 1))
    omni = sample_motion_model_omni(u_t, x_prev, (0.0, 0.0, 0.0, 0.04, 0.0),
                                    np.random.default_rng(54))
    diff = sample_motion_model_odometry(u_t, x_prev, (0.0, 0.0, 0.0, 0.04),
                                        np.random.default_rng(55))
    for cloud, across_expected in ((omni, 0.04), (diff, 0.0)):
        d = cloud[:, :2] - x_prev[:, :2]
        along = d[:, 0] * math.cos(0.6) + d[:, 1] * math.sin(0.6)
        across = d[:, 1] * math.cos(0.6) - d[:, 0] * math.sin(0.6)
        # along: omni alpha4 r^2; diff alpha4 (rot1^2 + rot2^2) with rot1 = 0 in place
        assert abs(np.var(along) - 0.04) <= Z * 0.04 * math.sqrt(2.0 / n)
        if across_expected:
            assert abs(np.var(across) - across_expected) <= Z * 0.04 * math.sqrt(2.0 / n)
        else:
            assert np.max(np.abs(across)) <= 1e-12


def test_separate_strafe_alpha_with_noise_axes_from_the_heading_for_tiny_steps():
    """
    alpha6 set, min_translation 1 cm: a 5 mm sideways step keeps its mean exactly.

    Its noise axes are then the particle's heading: along it alpha3 t^2 + alpha4 r^2, across
    it alpha6 r^2 + alpha5 t^2 (moments as above). Without min_translation the axes are the
    bearing (90 degrees here), so the two variances trade places.
    """
    n = 200_000
    alphas = (0.0, 0.0, 0.0, 0.01, 0.0, 0.09)
    u_t = ((0.0, 0.0, 0.0), (0.0, 0.005, 1.0))
    x_prev = np.tile([1.0, -2.0, 0.6], (n, 1))
    for min_translation, (var_along, var_across) in ((0.01, (0.01, 0.09)), (0.0, (0.09, 0.01))):
        cloud = sample_motion_model_omni(u_t, x_prev, alphas, np.random.default_rng(56),
                                         min_translation=min_translation)
        d = cloud[:, :2] - x_prev[:, :2]
        along = d[:, 0] * math.cos(0.6) + d[:, 1] * math.sin(0.6)
        across = d[:, 1] * math.cos(0.6) - d[:, 0] * math.sin(0.6) - 0.005
        assert_zero_mean_with_variance(
            (along, across, wrap(cloud[:, 2] - 1.6)), (var_along, var_across, 0.0), 3.0)
    # the zero-noise step is exact in both cases
    still = sample_motion_model_omni(u_t, x_prev[:1], (0.0,) * 6,
                                     np.random.default_rng(0), min_translation=0.01)
    expected = reference_step(*u_t, x_prev[0], (0,) * 5)
    assert_poses_close(still[0], expected, 1e-12)


def test_ros1_omni_corrected_alphas_swap_alpha1_and_alpha4():
    """ROS 1's omni-corrected: trans sqrt(a3 t^2 + a1 r^2), rot sqrt(a4 r^2 + a2 t^2)."""
    ros1 = (0.1, 0.2, 0.3, 0.4, 0.5)
    alphas = OmniAlphas.from_ros1(ros1)
    assert alphas.as_tuple() == (0.4, 0.2, 0.3, 0.1, 0.5)
    t, r = 0.7, 0.3
    _, variances = omni_errors((0.0, 0.0, 0.0), ((0, 0, 0), (t, 0, r)), (0, 0, 0), alphas)
    a1, a2, a3, a4, a5 = ros1
    np.testing.assert_allclose(variances, (a3 * t * t + a1 * r * r, a4 * r * r + a2 * t * t,
                                           a1 * r * r + a5 * t * t), rtol=1e-15)


def random_hypothesis(u_t, x_prev, rng):
    """Return a pose near the noise-free outcome of ``u_t`` (densities not all zero)."""
    noise_free = reference_step(*u_t, x_prev, (0,) * 5)
    return np.array(noise_free) + rng.normal(0.0, 0.05, 3)


@pytest.mark.parametrize('distribution', ['normal', 'triangular'])
@pytest.mark.parametrize('alphas', [ALPHAS, ALPHAS + (0.05,)])
def test_density_is_the_product_of_the_three_error_densities(distribution, alphas):
    """Exact: the errors of the hypothesis in the bearing frame, the control's variances."""
    rng = np.random.default_rng(57)
    nonzero = 0
    for _ in range(300):
        u_t, x_prev = random_scene(rng)
        x_t = random_hypothesis(u_t, x_prev, rng)
        (x0, y0, t0), (x1, y1, t1) = u_t
        trans, rot = math.hypot(x1 - x0, y1 - y0), wrap(t1 - t0)
        heading = x_prev[2] + math.atan2(y1 - y0, x1 - x0) - t0
        dx, dy = x_t[0] - x_prev[0], x_t[1] - x_prev[1]
        a1, a2, a3, a4, a5 = alphas[:5]
        a6 = alphas[5] if len(alphas) > 5 else a4
        expected = (noise.prob(dx * math.cos(heading) + dy * math.sin(heading) - trans,
                               a3 * trans ** 2 + a4 * rot ** 2, distribution)
                    * noise.prob(wrap(x_t[2] - x_prev[2] - rot),
                                 a1 * rot ** 2 + a2 * trans ** 2, distribution)
                    * noise.prob(dy * math.cos(heading) - dx * math.sin(heading),
                                 a6 * rot ** 2 + a5 * trans ** 2, distribution))
        got = motion_model_omni(x_t, u_t, x_prev, alphas, distribution)
        # rounding of the bearing (~1e-15 rad on coordinates <= 7) moves a Gaussian's
        # exponent by |a| err / b2 < 1e-10 for the variances here (b2 >= 1e-6)
        assert got == pytest.approx(expected, rel=1e-8, abs=1e-300)
        assert motion_model_omni(x_t, u_t, x_prev, alphas, distribution,
                                 jacobian=True) == got
        assert log_motion_model_omni(x_t, u_t, x_prev, alphas, distribution) == \
            pytest.approx(math.log(got) if got > 0 else -math.inf, rel=1e-12)
        nonzero += expected > 0
    assert nonzero > 100


def omni_case(u_t, alphas, distribution, start=(2.0, -1.0, 0.5), density_distribution=None):
    start = np.array(start)

    def sampler(n, seed):
        return sample_motion_model_omni(u_t, np.tile(start, (n, 1)), alphas,
                                        np.random.default_rng(seed), distribution)

    def density(poses):
        return motion_model_omni(poses, u_t, start, alphas,
                                 density_distribution or distribution, jacobian=True)

    return sampler, density


OMNI_MOTIONS = {
    'forward': ((0.3, 0.2, 0.1), (1.2, 0.3, 0.2)),
    'sideways': ((0.0, 0.0, 0.0), (0.1, -0.8, 0.1)),
    'turning': ((0.0, 0.0, 1.0), (-0.5, 0.4, 2.0)),
}


@pytest.mark.parametrize('distribution', ['normal', 'triangular'])
@pytest.mark.parametrize('motion', sorted(OMNI_MOTIONS))
def test_sampler_matches_density(motion, distribution):
    """Chi-square of a 6^3 histogram of 2e5 samples (method: test_agreement)."""
    sampler, density = omni_case(OMNI_MOTIONS[motion], ALPHAS, distribution)
    assert_agreement(chi_square(sampler, density, OMNI_SUB[distribution]))


def test_sampler_matches_density_with_separate_strafe_alpha():
    sampler, density = omni_case(OMNI_MOTIONS['turning'], ALPHAS + (0.002,), 'normal')
    assert_agreement(chi_square(sampler, density, SUB['normal']))


def test_normal_12_samples_follow_the_normal_density():
    sampler, density = omni_case(OMNI_MOTIONS['turning'], ALPHAS, 'normal_12',
                                 density_distribution='normal')
    assert_agreement(chi_square(sampler, density, SUB['normal'], n=100_000))


def test_the_chi_square_test_has_power():
    """Not vacuous: the ROS 1 numbering (alpha1 and alpha4 swapped) is rejected."""
    u_t = OMNI_MOTIONS['turning']
    sampler, _ = omni_case(u_t, ALPHAS, 'normal')
    _, swapped = omni_case(u_t, OmniAlphas.from_ros1(ALPHAS), 'normal')
    assert chi_square(sampler, swapped, SUB['normal'])[0] < P_MIN


@pytest.mark.parametrize('distribution', ['normal', 'triangular'])
@pytest.mark.parametrize('alphas', [ALPHAS, ALPHAS + (0.002,)])
@pytest.mark.parametrize('motion', ['sideways', 'turning'])
def test_density_over_poses_integrates_to_one(motion, alphas, distribution):
    sampler, density = omni_case(OMNI_MOTIONS[motion], alphas, distribution)
    total, error = integral_over_poses(density, sampler, distribution)
    assert error <= 1e-3  # the quadrature is fine enough to tell
    assert abs(total - 1.0) <= error + 1e-6, (total, error)


@pytest.mark.parametrize('bad, message', [
    ({'alphas': (0.1,) * 4}, 'omni model needs 5 alphas'),
    ({'alphas': (0.1, 0.1, -0.1, 0.1, 0.1)}, 'alpha3 must be finite and >= 0'),
    ({'alphas': (0.1, 0.1, 0.1, 0.1, math.nan)}, 'alpha5 must be finite'),
    ({'u_t': ((0, 0, 0), (1, 1, 1), (2, 2, 2))}, 'u_t must have shape'),
    ({'u_t': ((0, 0, 0), (1, math.nan, 1))}, 'u_t .* must be finite'),
    ({'x_prev': np.zeros((3, 2))}, 'x_prev must have shape'),
    ({'x_prev': np.full((3, 3), math.inf)}, 'x_prev contains NaN'),
    ({'distribution': 'uniform'}, 'unknown noise distribution'),
    ({'min_translation': -0.01}, 'min_translation must be finite'),
    ({'u_t': ((0, 0, 0), (1e200, 0, 0))}, 'noise variance overflows'),
])
def test_bad_input_is_rejected(bad, message):
    arguments = {'u_t': ((0, 0, 0), (1, 0, 0)), 'x_prev': np.zeros((3, 3)), 'alphas': ALPHAS,
                 'distribution': 'normal'}
    options = {'min_translation': bad.pop('min_translation')} if 'min_translation' in bad \
        else {}
    arguments.update(bad)
    with pytest.raises(ValueError, match=message):
        sample_motion_model_omni(arguments['u_t'], arguments['x_prev'], arguments['alphas'],
                                 np.random.default_rng(0), arguments['distribution'],
                                 **options)


@pytest.mark.parametrize('distribution', ['normal', 'normal_12', 'triangular'])
def test_prepared_noise_is_bit_identical(distribution):
    """Noise drawn ahead (the engine's prefetch) gives the same cloud; 40000 spans 3 blocks."""
    rng = np.random.default_rng(58)
    u_t, _ = random_scene(rng)
    x_prev = rng.standard_normal((40_000, 3))
    inline = sample_motion_model_omni(u_t, x_prev, ALPHAS, np.random.default_rng(3),
                                      distribution)
    generator = np.random.default_rng(3)
    prepared = draw_sampler_noise(generator, distribution, x_prev.shape[0])
    ahead = sample_motion_model_omni(u_t, x_prev, ALPHAS, generator, distribution,
                                     prepared_noise=prepared)
    np.testing.assert_array_equal(ahead, inline)


def test_alphas_value_object():
    nav2 = OmniAlphas(0.1, 0.2, 0.3, 0.4, 0.5)
    assert nav2.alpha6 is None and nav2.strafe_from_rotation == 0.4
    assert nav2.as_tuple() == (0.1, 0.2, 0.3, 0.4, 0.5)
    assert OmniAlphas.coerce((0.1, 0.2, 0.3, 0.4, 0.5)) == nav2
    separate = OmniAlphas.coerce([1, 2, 3, 4, 5, 6])
    assert separate.alpha6 == 6.0 and separate.strafe_from_rotation == 6.0
    assert separate.as_tuple() == (1.0, 2.0, 3.0, 4.0, 5.0, 6.0)
    assert all(type(value) is float for value in separate.as_tuple())
    with pytest.raises(ValueError, match='alpha6 must be finite and >= 0'):
        OmniAlphas(0, 0, 0, 0, 0, -1.0)
    with pytest.raises(ValueError, match='alpha2 must be a number'):
        OmniAlphas(0, 'x', 0, 0, 0)
    with pytest.raises(ValueError, match='ROS 1 omni model has 5 alphas'):
        OmniAlphas.from_ros1((0.1,) * 6)


def test_no_nan_or_warning_for_ordinary_random_inputs():
    """Random scales from 1e-6 to 1e6, some alphas zero, every distribution (both models)."""
    import warnings

    from motion_model_ros.core.stationary_model import sample_motion_model_stationary

    rng = np.random.default_rng(59)
    for trial in range(200):
        scale = 10.0 ** rng.uniform(-6, 6)
        x_prev = rng.normal(0, scale, (50, 3))
        alphas = tuple(rng.uniform(0, 1, 6) * (rng.uniform(size=6) < 0.7))
        alphas = alphas if trial % 2 else alphas[:5]
        distribution = ('normal', 'normal_12', 'triangular')[trial % 3]
        with warnings.catch_warnings(), np.errstate(all='raise'):
            warnings.simplefilter('error')
            omni = sample_motion_model_omni(rng.normal(0, scale, (2, 3)), x_prev, alphas, rng,
                                            distribution, min_translation=rng.choice([0, 0.01]))
            stationary = sample_motion_model_stationary(rng.uniform(0, 10) * scale, x_prev,
                                                        alphas[:3], rng, distribution)
        for cloud in (omni, stationary):
            assert np.all(np.isfinite(cloud))
            assert np.all((cloud[:, 2] >= -math.pi) & (cloud[:, 2] < math.pi))
