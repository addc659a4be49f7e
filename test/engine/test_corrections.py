"""Robot-side input corrections: exact mapping, the predictor applies them, parameters load."""

import math

import numpy as np
import pytest

from motion_model_ros import params
from motion_model_ros.engine import MotionPredictor, PredictorConfig
from motion_model_ros.engine.corrections import InputCorrections


def test_odometry_increment_is_scaled_in_the_reference_frame():
    corrections = InputCorrections(translation_scale=1.5, rotation_scale=0.5)
    reference = np.array([1.0, 2.0, math.pi / 2])
    pose = np.array([1.0, 3.0, math.pi / 2 + 0.4])  # 1 m forward (along +y), turned 0.4
    np.testing.assert_allclose(corrections.odometry_pose(reference, pose),
                               [1.0, 3.5, math.pi / 2 + 0.2], rtol=0, atol=1e-15)
    neutral = InputCorrections()
    assert neutral.odometry_pose(reference, pose) is pose  # untouched, bit for bit


def test_velocity_is_scaled_and_offset_but_a_stop_stays_a_stop():
    corrections = InputCorrections(v_scale=2.0, v_offset=0.01, omega_scale=0.5,
                                   omega_offset=-0.1)
    assert corrections.velocity(0.5, 0.2) == (1.01, 0.0)
    assert corrections.velocity(0.0, 0.0) == (0.0, 0.0)
    assert corrections.velocity(0.0, 1.0) == (0.01, 0.4)  # turning in place is not a stop
    assert InputCorrections().velocity(0.3, -0.2) == (0.3, -0.2)


@pytest.mark.parametrize('field,value,message', [
    ('translation_scale', 0.0, 'translation_scale must be in'),
    ('v_scale', math.nan, 'v_scale must be in'),
    ('omega_offset', 11.0, 'omega_offset must be in'),
])
def test_illegal_corrections_are_refused(field, value, message):
    with pytest.raises(ValueError, match=message):
        PredictorConfig(input_corrections=InputCorrections(**{field: value})).validate()


def _cloud(config, feed):
    engine = MotionPredictor(config)
    try:
        feed(engine)
        return engine.particles.poses.copy(), engine.update_count
    finally:
        engine.close()


def test_the_odometry_model_samples_the_corrected_increment():
    """Scaled by the node == the scaled odometry fed to a neutral node (same seed, same noise)."""
    base = dict(num_particles=500, random_seed=3, prefetch_noise=False, update_min_d=0.1)
    scaled = PredictorConfig(input_corrections=InputCorrections(1.5, 0.5), **base)
    neutral = PredictorConfig(**base)

    def feed(steps, turn):
        def run(engine):
            engine.handle_odometry(0.0, 0.0, 0.0, 0.0)
            engine.handle_odometry(0.1, steps, 0.0, turn)
        return run

    corrected, count = _cloud(scaled, feed(0.3, 0.4))
    expected, expected_count = _cloud(neutral, feed(0.45, 0.2))
    assert count == expected_count == 1
    np.testing.assert_allclose(corrected, expected, rtol=0, atol=1e-12)


def test_the_velocity_model_samples_the_corrected_command():
    # commands only: the cloud starts at initial_pose at once instead of waiting for odometry
    base = dict(model='velocity', num_particles=500, random_seed=4, prefetch_noise=False,
                update_rate=10.0, initial_pose_from_odom=False)
    corrections = InputCorrections(v_scale=2.0, omega_scale=1.0, omega_offset=0.1)
    scaled = PredictorConfig(input_corrections=corrections, **base)
    neutral = PredictorConfig(**base)

    def feed(v, omega):
        def run(engine):
            engine.handle_command(0.0, v, omega)
            engine.advance(0.3)
        return run

    corrected, count = _cloud(scaled, feed(0.5, 0.2))
    expected, expected_count = _cloud(neutral, feed(1.0, 0.3))
    assert count == expected_count >= 2
    np.testing.assert_allclose(corrected, expected, rtol=0, atol=1e-12)
    # a stop with an offset configured: no update at all
    _, stopped = _cloud(scaled, feed(0.0, 0.0))
    assert stopped == 0


def test_parameter_files_carry_the_corrections(tmp_path):
    path = tmp_path / 'robot.yaml'
    path.write_text('/**:\n  ros__parameters:\n    model: velocity\n'
                    '    odometry:\n      translation_scale: 1.03\n'
                    '    velocity:\n      v_scale: 0.95\n      omega_offset: -0.02\n')
    values = params.resolve_parameters(params.parameters_from_sources([('file', str(path))]))
    config = params.config_from_parameters(values)
    assert config.input_corrections == InputCorrections(translation_scale=1.03, v_scale=0.95,
                                                        omega_offset=-0.02)
    path.write_text('/**:\n  ros__parameters:\n    velocity:\n      v_offset: 20.0\n')
    with pytest.raises(params.ParameterError, match='velocity.v_offset must be in'):
        params.resolve_parameters(params.parameters_from_sources([('file', str(path))]))


def test_the_odometry_model_applies_the_rotation_center_offset(tmp_path):
    """A turn in place spreads sideways, on the geometry of the core's option (exact)."""
    base = dict(num_particles=500, random_seed=5, prefetch_noise=False, update_min_d=0.1,
                initial_cov=(0.0, 0.0, 0.0))
    config = PredictorConfig(rotation_center_offset=0.2, **base)

    def run(engine):
        engine.handle_odometry(0.0, 0.0, 0.0, 0.0)
        engine.handle_odometry(0.1, 0.0, 0.0, 0.5)  # a turn in place
    cloud, count = _cloud(config, run)
    assert count == 1
    book, _ = _cloud(PredictorConfig(**base), run)
    assert np.ptp(book[:, 1]) < 1e-9 < np.ptp(cloud[:, 1])  # the book: no sideways spread
    # rot1 = 0 with no variance: the book puts each particle at (trans_hat, 0); the option adds
    # 0.2 (u(0.5) - u(theta')), so the point 0.2 ahead minus 0.2 u(0.5) lies on the x axis
    ahead = cloud[:, :2] + 0.2 * np.column_stack([np.cos(cloud[:, 2]), np.sin(cloud[:, 2])])
    np.testing.assert_allclose(ahead[:, 1] - 0.2 * math.sin(0.5), 0.0, atol=1e-12)
    path = tmp_path / 'robot.yaml'
    path.write_text('/**:\n  ros__parameters:\n    odometry:\n'
                    '      rotation_center_offset: -0.15\n')
    values = params.resolve_parameters(params.parameters_from_sources([('file', str(path))]))
    assert params.config_from_parameters(values).rotation_center_offset == -0.15
    path.write_text('/**:\n  ros__parameters:\n    odometry:\n'
                    '      rotation_center_offset: 1.5\n')
    with pytest.raises(params.ParameterError, match='rotation_center_offset must be in'):
        params.resolve_parameters(params.parameters_from_sources([('file', str(path))]))
    with pytest.raises(ValueError, match='rotation_center_offset must be in'):
        PredictorConfig(rotation_center_offset=math.nan).validate()
