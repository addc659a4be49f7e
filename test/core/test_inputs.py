"""Core models' inputs: validation, alphas, out= / in place, broadcasting, no NaN leaks."""

import math
import warnings

import numpy as np
import pytest

from motion_model_ros import OdometryAlphas, VelocityAlphas
from motion_model_ros.core.odometry_model import (motion_model_odometry,
                                                  sample_motion_model_odometry)
from motion_model_ros.core.velocity_model import (motion_model_velocity,
                                                  sample_motion_model_velocity)

V_ALPHAS = (0.01, 0.005, 0.02, 0.01, 0.01, 0.005)
O_ALPHAS = (0.02, 0.01, 0.01, 0.005)
V_U = (1.0, 0.5)
O_U = ((0.0, 0.0, 0.0), (1.0, 0.3, 0.4))


def velocity_sampler(u_t=V_U, x_prev=None, alphas=V_ALPHAS, seed=0, **kwargs):
    x_prev = np.zeros((5, 3)) if x_prev is None else x_prev
    return sample_motion_model_velocity(u_t, x_prev, 1.0, alphas, np.random.default_rng(seed),
                                        **kwargs)


def odometry_sampler(u_t=O_U, x_prev=None, alphas=O_ALPHAS, seed=0, **kwargs):
    x_prev = np.zeros((5, 3)) if x_prev is None else x_prev
    return sample_motion_model_odometry(u_t, x_prev, alphas, np.random.default_rng(seed),
                                        **kwargs)


@pytest.mark.parametrize('bad', [math.nan, math.inf, -math.inf])
def test_nonfinite_controls_and_poses_rejected(bad):
    with pytest.raises(ValueError):
        velocity_sampler(u_t=(bad, 0.0))
    with pytest.raises(ValueError):
        velocity_sampler(u_t=(1.0, bad))
    with pytest.raises(ValueError):
        odometry_sampler(u_t=((0, 0, 0), (1, bad, 0)))
    with pytest.raises(ValueError):
        odometry_sampler(u_t=((bad, 0, 0), (1, 0, 0)))
    x_prev = np.zeros((5, 3))
    x_prev[3, 2] = bad
    with pytest.raises(ValueError):
        velocity_sampler(x_prev=x_prev)
    with pytest.raises(ValueError):
        odometry_sampler(x_prev=x_prev)


@pytest.mark.parametrize('u_t', [(1.0,), (1.0, 0.5, 0.1), np.zeros((2, 3)), 1.0])
def test_velocity_control_shape_rejected(u_t):
    with pytest.raises(ValueError):
        velocity_sampler(u_t=u_t)
    with pytest.raises(ValueError):
        motion_model_velocity((1, 0, 0), u_t, (0, 0, 0), 1.0, V_ALPHAS)


@pytest.mark.parametrize('u_t', [(0.0, 0.0, 0.0), np.zeros((3, 3)), np.zeros((2, 2)),
                                 np.zeros(6)])
def test_odometry_control_shape_rejected(u_t):
    with pytest.raises(ValueError):
        odometry_sampler(u_t=u_t)
    with pytest.raises(ValueError):
        motion_model_odometry((1, 0, 0), u_t, (0, 0, 0), O_ALPHAS)


@pytest.mark.parametrize('x_prev', [np.zeros(3), np.zeros((5, 2)), np.zeros((5, 4)),
                                    np.zeros((2, 5, 3))])
def test_particle_shape_rejected(x_prev):
    with pytest.raises(ValueError):
        velocity_sampler(x_prev=x_prev)
    with pytest.raises(ValueError):
        odometry_sampler(x_prev=x_prev)


@pytest.mark.parametrize('out', [np.zeros((4, 3)), np.zeros((5, 3), dtype=np.float32),
                                 np.zeros((3, 5))])
def test_bad_out_rejected(out):
    with pytest.raises(ValueError):
        velocity_sampler(out=out)
    with pytest.raises(ValueError):
        odometry_sampler(out=out)


@pytest.mark.parametrize('index', range(6))
@pytest.mark.parametrize('bad', [-0.1, math.nan, math.inf])
def test_bad_velocity_alpha_named(index, bad):
    values = list(V_ALPHAS)
    values[index] = bad
    name = f'alpha{index + 1}'
    with pytest.raises(ValueError, match=name):
        VelocityAlphas(*values)
    with pytest.raises(ValueError, match=name):
        velocity_sampler(alphas=values)  # a plain sequence
    with pytest.raises(ValueError, match=name):
        motion_model_velocity((1, 0, 0), V_U, (0, 0, 0), 1.0, np.array(values))


@pytest.mark.parametrize('index', range(4))
@pytest.mark.parametrize('bad', [-0.1, math.nan, math.inf])
def test_bad_odometry_alpha_named(index, bad):
    values = list(O_ALPHAS)
    values[index] = bad
    name = f'alpha{index + 1}'
    with pytest.raises(ValueError, match=name):
        OdometryAlphas(*values)
    with pytest.raises(ValueError, match=name):
        odometry_sampler(alphas=values)
    with pytest.raises(ValueError, match=name):
        motion_model_odometry((1, 0, 0), O_U, (0, 0, 0), tuple(values))


def test_alpha_count_and_type():
    for alphas in ((0.1,) * 5, (0.1,) * 7, ()):
        with pytest.raises(ValueError, match='6 alphas'):
            velocity_sampler(alphas=alphas)
    for alphas in ((0.1,) * 3, (0.1,) * 6):
        with pytest.raises(ValueError, match='4 alphas'):
            odometry_sampler(alphas=alphas)
    with pytest.raises(ValueError, match='alpha2'):
        OdometryAlphas(0.1, 'lots', 0.1, 0.1)
    # the value objects and plain sequences are interchangeable
    np.testing.assert_array_equal(velocity_sampler(alphas=VelocityAlphas(*V_ALPHAS)),
                                  velocity_sampler(alphas=list(V_ALPHAS)))
    np.testing.assert_array_equal(odometry_sampler(alphas=OdometryAlphas(*O_ALPHAS)),
                                  odometry_sampler(alphas=np.array(O_ALPHAS)))


@pytest.mark.parametrize('distribution', ['normal', 'normal_12', 'triangular'])
@pytest.mark.parametrize('n', [7, 40_000])  # one block and several (blocks of 16384)
def test_out_and_in_place_equal_allocating(distribution, n):
    x_prev = np.random.default_rng(1).uniform(-3, 3, (n, 3))
    x_prev[:, 2] = np.random.default_rng(2).uniform(-math.pi, math.pi, n)
    for sampler in (velocity_sampler, odometry_sampler):
        expected = sampler(x_prev=x_prev.copy(), distribution=distribution)
        out = np.empty_like(x_prev)
        result = sampler(x_prev=x_prev.copy(), distribution=distribution, out=out)
        assert result is out
        np.testing.assert_array_equal(out, expected)
        in_place = x_prev.copy()
        result = sampler(x_prev=in_place, distribution=distribution, out=in_place)
        assert result is in_place
        np.testing.assert_array_equal(in_place, expected)
        # and the input of the allocating call was left alone
        untouched = x_prev.copy()
        sampler(x_prev=untouched, distribution=distribution)
        np.testing.assert_array_equal(untouched, x_prev)


def test_per_particle_controls():
    """u_t of shape (N, 2) / (N, 2, 3): one control per particle."""
    rng = np.random.default_rng(3)
    x_prev = rng.uniform(-1, 1, (20, 3))
    controls = np.column_stack([rng.uniform(-1, 1, 20), rng.uniform(-1, 1, 20)])
    together = velocity_sampler(u_t=controls, x_prev=x_prev, alphas=(0,) * 6)
    for i in range(20):
        alone = velocity_sampler(u_t=controls[i], x_prev=x_prev[i:i + 1], alphas=(0,) * 6)
        np.testing.assert_allclose(together[i], alone[0], rtol=0, atol=1e-15)
    odometry = rng.uniform(-1, 1, (20, 2, 3))
    together = odometry_sampler(u_t=odometry, x_prev=x_prev, alphas=(0,) * 4)
    for i in range(20):
        alone = odometry_sampler(u_t=odometry[i], x_prev=x_prev[i:i + 1], alphas=(0,) * 4)
        np.testing.assert_allclose(together[i], alone[0], rtol=0, atol=1e-15)
    # identical rows are the same as one shared control, noise included
    shared = np.tile(V_U, (20, 1))
    np.testing.assert_array_equal(velocity_sampler(u_t=shared, x_prev=x_prev),
                                  velocity_sampler(x_prev=x_prev))
    np.testing.assert_array_equal(odometry_sampler(u_t=np.tile(O_U, (20, 1, 1)), x_prev=x_prev),
                                  odometry_sampler(x_prev=x_prev))


def test_no_nan_for_ordinary_random_inputs():
    rng = np.random.default_rng(4)
    for trial in range(200):
        scale = 10.0 ** rng.uniform(-6, 6)
        x_prev = rng.normal(0, scale, (50, 3))
        v_alphas = rng.uniform(0, 1, 6) * (rng.uniform(size=6) < 0.7)
        o_alphas = rng.uniform(0, 1, 4) * (rng.uniform(size=4) < 0.7)
        distribution = ('normal', 'normal_12', 'triangular')[trial % 3]
        with warnings.catch_warnings(), np.errstate(all='raise'):
            warnings.simplefilter('error')
            velocity = sample_motion_model_velocity(
                rng.normal(0, scale, 2), x_prev, rng.uniform(0, 2), v_alphas, rng, distribution)
            odometry = sample_motion_model_odometry(
                rng.normal(0, scale, (2, 3)), x_prev, o_alphas, rng, distribution,
                min_translation=rng.choice([0.0, 0.01]), fold_reverse=rng.choice([True, False]))
        assert np.all(np.isfinite(velocity)) and np.all(np.isfinite(odometry))
        assert np.all(velocity[:, 2] >= -math.pi) and np.all(velocity[:, 2] < math.pi)
        assert np.all(odometry[:, 2] >= -math.pi) and np.all(odometry[:, 2] < math.pi)


def finite_or_rejected(sampler, **kwargs):
    """Check that a sampler given finite input returns finite poses or raises ValueError."""
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')  # the outcome is what counts here
        try:
            result = sampler(**kwargs)
        except ValueError:
            return
    assert np.all(np.isfinite(result)), (kwargs, result[0].tolist())


@pytest.mark.parametrize('alphas', [(0.0,) * 6, V_ALPHAS], ids=['noise-free', 'noisy'])
@pytest.mark.parametrize('v', [1e200, -1e300])
def test_huge_finite_velocity_never_gives_nan(v, alphas):
    """Finite but absurd controls: v^2 overflows. No NaN may leak into the particles."""
    finite_or_rejected(velocity_sampler, u_t=(v, 0.1), alphas=alphas)


@pytest.mark.parametrize('alphas', [(0.0,) * 4, O_ALPHAS], ids=['noise-free', 'noisy'])
@pytest.mark.parametrize('coordinate', [1e200, 1e300])
def test_huge_finite_odometry_never_gives_nan(coordinate, alphas):
    """Finite but absurd odometry (a jump): trans^2 overflows. No NaN may leak out."""
    finite_or_rejected(odometry_sampler, u_t=((-coordinate, 0, 0), (coordinate, 0, 0)),
                       alphas=alphas)


def test_huge_finite_particles_stay_finite():
    x_prev = np.full((5, 3), 1e300)
    for sampler in (velocity_sampler, odometry_sampler):
        result = sampler(x_prev=x_prev)
        assert np.all(np.isfinite(result))
        assert np.all(result[:, :2] == 1e300)  # a metre is nothing at 1e300


@pytest.mark.parametrize('jacobian', [False, True])
@pytest.mark.parametrize('distribution', ['normal', 'triangular'])
def test_densities_broadcast_over_poses(distribution, jacobian):
    rng = np.random.default_rng(5)
    x_t = (np.array([1.0, 0.3, 0.4]) + rng.normal(0, 0.1, (5, 1, 3)))
    x_prev = rng.normal(0, 0.05, (1, 4, 3))
    velocity = motion_model_velocity(x_t, V_U, x_prev, 1.0, V_ALPHAS, distribution,
                                     jacobian=jacobian)
    odometry = motion_model_odometry(x_t, O_U, x_prev, O_ALPHAS, distribution,
                                     jacobian=jacobian)
    assert velocity.shape == odometry.shape == (5, 4)
    for i in range(5):
        for j in range(4):
            assert velocity[i, j] == motion_model_velocity(x_t[i, 0], V_U, x_prev[0, j], 1.0,
                                                           V_ALPHAS, distribution,
                                                           jacobian=jacobian)
            assert odometry[i, j] == motion_model_odometry(x_t[i, 0], O_U, x_prev[0, j],
                                                           O_ALPHAS, distribution,
                                                           jacobian=jacobian)
    assert np.count_nonzero(velocity) > 5 and np.count_nonzero(odometry) > 5
    # controls broadcast too: one per hypothesis
    controls = np.tile(V_U, (5, 4, 1))
    np.testing.assert_array_equal(
        motion_model_velocity(x_t, controls, x_prev, 1.0, V_ALPHAS, distribution,
                              jacobian=jacobian), velocity)
    assert isinstance(motion_model_velocity((1, 0, 0), V_U, (0, 0, 0), 1.0, V_ALPHAS), float)
    assert isinstance(motion_model_odometry((1, 0, 0), O_U, (0, 0, 0), O_ALPHAS), float)


@pytest.mark.parametrize('alphas', ['zero', 'noisy'])
@pytest.mark.parametrize('distribution', ['normal', 'triangular'])
def test_nan_hypothesis_gives_nan_density(distribution, alphas):
    """Documented: 'NaN inputs give NaN' (motion_model_velocity, motion_model_odometry)."""
    v_alphas = (0.0,) * 6 if alphas == 'zero' else V_ALPHAS
    o_alphas = (0.0,) * 4 if alphas == 'zero' else O_ALPHAS
    for x_t in ((math.nan, 0.0, 0.0), (1.0, 0.0, math.nan)):
        with warnings.catch_warnings():
            warnings.simplefilter('ignore')
            velocity = motion_model_velocity(x_t, V_U, (0, 0, 0), 1.0, v_alphas, distribution)
            assert math.isnan(velocity), ('velocity', x_t, velocity)
            for variance_from in ('control', 'hypothesis'):
                odometry = motion_model_odometry(x_t, O_U, (0, 0, 0), o_alphas, distribution,
                                                 variance_from=variance_from)
                assert math.isnan(odometry), ('odometry', variance_from, x_t, odometry)


@pytest.mark.parametrize('jacobian', [False, True])
def test_zero_noise_densities_have_no_nan_and_no_warning(jacobian):
    """Zero alphas: a Dirac at the noise-free pose, 0 elsewhere; no NaN, no warning."""
    rng = np.random.default_rng(6)
    x_t = rng.normal(0, 1, (500, 3))
    x_t[0] = (0.0, 0.0, 0.0)  # the start pose itself: zero Jacobian
    with warnings.catch_warnings(), np.errstate(all='raise'):
        warnings.simplefilter('error')
        velocity = motion_model_velocity(x_t, V_U, (0, 0, 0), 1.0, (0,) * 6, jacobian=jacobian)
        odometry = motion_model_odometry(x_t, O_U, (0, 0, 0), (0,) * 4, jacobian=jacobian)
    assert not np.any(np.isnan(velocity)) and not np.any(np.isnan(odometry))
    assert np.all(velocity[1:] == 0.0) and np.all(odometry[1:] == 0.0)


@pytest.mark.parametrize('distribution', ['normal', 'triangular'])
def test_impossible_pose_at_zero_jacobian_has_zero_density(distribution):
    """
    jacobian=True at the start position (Jacobian 0) of a pose the noise cannot reach.

    Driving 1 m straight with 10 % noise, ending where one started is impossible under the
    triangular noise (support +-sqrt(6) sigma) and for zero alphas: density 0, not 0/0 = NaN.
    """
    start = (0.0, 0.0, 0.0)
    cases = [(V_ALPHAS if distribution == 'triangular' else (0.0,) * 6,
              O_ALPHAS if distribution == 'triangular' else (0.0,) * 4)]
    for v_alphas, o_alphas in cases:
        with warnings.catch_warnings(), np.errstate(all='raise'):
            warnings.simplefilter('error')
            velocity = motion_model_velocity(start, (1.0, 0.0), start, 1.0, v_alphas,
                                             distribution, jacobian=True)
            odometry = motion_model_odometry(start, ((0, 0, 0), (1, 0, 0)), start, o_alphas,
                                             distribution, jacobian=True,
                                             variance_from='control')
        assert velocity == 0.0 and odometry == 0.0
