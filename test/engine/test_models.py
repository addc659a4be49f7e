"""The engine runs every registered model: omni gated by odometry, stationary on the time grid."""

import dataclasses
import math

import numpy as np
import pytest
from scipy import stats

from motion_model_ros.core.alphas import OmniAlphas, StationaryDiffusion
from motion_model_ros.engine import MODELS, MotionPredictor, OMNI, PredictorConfig, STATIONARY

P_MIN = 1e-3
Z = stats.norm.isf(P_MIN / 2.0)
N = 50_000
#: every particle starts at heading 0.5 rad, exactly at the origin (no initial spread)
START = dict(num_particles=N, random_seed=4, initial_pose=(0.0, 0.0, 0.5),
             initial_cov=(0.0, 0.0, 0.0), initial_pose_from_odom=False, prefetch_noise=False)


def body_frame(poses, heading=0.5):
    """Positions along and across ``heading``."""
    c, s = math.cos(heading), math.sin(heading)
    return poses[:, 0] * c + poses[:, 1] * s, poses[:, 1] * c - poses[:, 0] * s


def test_registry_names_every_model_with_its_parameters():
    assert set(MODELS) == {'odometry', 'velocity', 'omni', 'stationary'}
    config = PredictorConfig()
    for name, model in MODELS.items():
        alphas = dataclasses.replace(config, model=name).sampler_alphas
        assert isinstance(alphas, model.alphas)
    assert not OMNI.on_time_grid and STATIONARY.on_time_grid and STATIONARY.time_only
    stationary = dataclasses.replace(config, model='stationary', velocity_source='odom')
    assert not stationary.uses_commands and not stationary.uses_odometry_twist


def test_omni_strafe_moves_every_particle_sideways_in_its_frame():
    """Zero noise: odometry strafing 0.3 m to its left moves each particle 0.3 m to its left."""
    config = PredictorConfig(model='omni', omni_alphas=OmniAlphas(0, 0, 0, 0, 0), **START)
    engine = MotionPredictor(config)
    assert not engine.handle_odometry(0.0, 5.0, 5.0, -1.0).updated  # the reference
    assert not engine.handle_odometry(0.1, 5.0 + 0.2 * math.sin(1.0),
                                      5.0 + 0.2 * math.cos(1.0), -1.0).updated  # 0.2 m: gated
    outcome = engine.handle_odometry(0.2, 5.0 + 0.3 * math.sin(1.0),
                                     5.0 + 0.3 * math.cos(1.0), -1.0)
    assert outcome.update_stamps == [0.2]
    along, across = body_frame(engine.particles.poses)
    np.testing.assert_allclose(along, 0.0, atol=1e-12)
    np.testing.assert_allclose(across, 0.3, atol=1e-12)
    np.testing.assert_allclose(engine.particles.poses[:, 2], 0.5, atol=1e-12)
    engine.close()


def test_omni_rotation_in_place_spreads_a_disc_the_odometry_model_a_line():
    """alpha4 only, a turn of 0.3 rad in place: variance alpha4 r^2 along and across (omni)."""
    clouds = {}
    for model in ('omni', 'odometry'):
        config = PredictorConfig(model=model, omni_alphas=OmniAlphas(0, 0, 0, 0.5, 0),
                                 odometry_alphas=(0, 0, 0, 0.5), **START)
        engine = MotionPredictor(config)
        engine.handle_odometry(0.0, 1.0, 1.0, 0.0)
        assert engine.handle_odometry(0.1, 1.0, 1.0, 0.3).updated
        clouds[model] = body_frame(engine.particles.poses)
        engine.close()
    variance = 0.5 * 0.3 ** 2
    tolerance = Z * variance * math.sqrt(2.0 / N)  # Gaussian sample variance
    along, across = clouds['omni']
    assert abs(np.var(along) - variance) <= tolerance
    assert abs(np.var(across) - variance) <= tolerance
    along, across = clouds['odometry']
    assert abs(np.var(along) - variance) <= tolerance
    assert np.max(np.abs(across)) <= 1e-12


def test_stationary_diffuses_on_the_grid_whatever_the_inputs():
    """Variance q T after T seconds of timer calls; odometry and commands move nothing."""
    diffusion = StationaryDiffusion(0.01, 0.01, 0.02)
    config = PredictorConfig(model='stationary', stationary_diffusion=diffusion,
                             update_rate=10.0, **START)
    engine = MotionPredictor(config)
    assert not engine.advance(0.0).updated  # the grid starts here
    updates = 0
    for k in range(1, 51):
        updates += len(engine.advance(0.1 * k).update_stamps)
        engine.handle_command(0.1 * k, 1.0, 0.5)  # ignored
        engine.handle_odometry(0.1 * k, 3.0 * k, 0.0, 0.1 * k)  # ignored, but time passes
    assert updates == engine.update_count == 50  # one per grid time, none from the messages
    poses = engine.particles.poses
    for values, q in zip((poses[:, 0], poses[:, 1], poses[:, 2] - 0.5), diffusion.as_tuple()):
        variance = q * 5.0
        assert abs(np.mean(values)) <= Z * math.sqrt(variance / N)
        assert abs(np.var(values) - variance) <= Z * variance * math.sqrt(2.0 / N)
    engine.close()


def test_stationary_clock_jump_is_one_update():
    """A day without timer calls is one diffusion of a day (not 864000 grid steps)."""
    config = PredictorConfig(model='stationary',
                             stationary_diffusion=StationaryDiffusion(1e-6, 1e-6, 0.0),
                             **START)
    engine = MotionPredictor(config)
    engine.advance(0.0)
    outcome = engine.advance(86_400.0)
    assert outcome.update_stamps == [86_400.0]
    variance = 1e-6 * 86_400.0
    assert abs(np.var(engine.particles.poses[:, 0]) - variance) <= \
        Z * variance * math.sqrt(2.0 / N)
    np.testing.assert_array_equal(engine.particles.poses[:, 2], 0.5)
    engine.close()


@pytest.mark.parametrize('model', ['omni', 'stationary'])
def test_switching_models_at_run_time(model):
    """From the odometry model to each new one and back, without losing the cloud."""
    config = PredictorConfig(model='odometry', odometry_alphas=(0, 0, 0, 0),
                             omni_alphas=OmniAlphas(0, 0, 0, 0, 0),
                             stationary_diffusion=StationaryDiffusion(0, 0, 0), **START)
    engine = MotionPredictor(config)
    engine.handle_odometry(0.0, 0.0, 0.0, 0.0)
    engine.handle_odometry(0.1, 0.5, 0.0, 0.0)
    engine.reconfigure(dataclasses.replace(config, model=model))
    before = engine.particles.poses.copy()
    engine.handle_odometry(0.2, 0.5, 0.5, 0.0)  # a 0.5 m strafe of the odometry
    engine.advance(1.0)
    if model == 'omni':
        step = [0.5 * math.cos(0.5), 0.5 * math.sin(0.5), 0.0]  # the odometry update's
        along, across = body_frame(engine.particles.poses - step)
        np.testing.assert_allclose(across, 0.5, atol=1e-12)
    else:  # zero diffusion: nothing moves however much time passes
        assert engine.update_count >= 2
        np.testing.assert_allclose(engine.particles.poses, before, atol=1e-15)
    engine.reconfigure(dataclasses.replace(config, model='odometry'))
    assert engine.config.model == 'odometry'
    engine.close()


@pytest.mark.parametrize('model', ['omni', 'stationary'])
def test_noise_prefetch_changes_nothing(model):
    """The prefetch thread draws the same numbers: bit-identical clouds with it on and off."""
    clouds = []
    for prefetch in (False, True):
        config = PredictorConfig(model=model, **{**START, 'prefetch_noise': prefetch})
        engine = MotionPredictor(config)
        for k in range(30):
            t = 0.05 * k
            engine.handle_odometry(t, 0.1 * k, 0.05 * k, 0.04 * k)
            engine.advance(t)
        clouds.append(engine.particles.poses.copy())
        assert engine.update_count >= 5
        engine.close()
    np.testing.assert_array_equal(clouds[0], clouds[1])
