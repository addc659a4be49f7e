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


def test_turning_slows_the_robot_but_never_reverses_it_nor_starts_a_turn_in_place():
    slowdown = InputCorrections(turn_slowdown=0.25)
    assert slowdown.velocity(0.5, 1.0) == (0.25, 1.0)
    assert slowdown.velocity(0.5, -1.0) == (0.25, -1.0)  # either turn direction
    assert slowdown.velocity(-0.5, 1.0) == (-0.25, 1.0)  # backwards: the speed, not v
    assert slowdown.velocity(0.1, 1.0) == (0.0, 1.0)  # clamped at 0, not reversed
    assert slowdown.velocity(0.0, 1.0) == (0.0, 1.0)  # a turn in place stays one
    assert slowdown.velocity(0.5, 0.0) == (0.5, 0.0)
    assert slowdown.velocity(0.0, 0.0) == (0.0, 0.0)
    faster = InputCorrections(v_scale=2.0, v_offset=0.25, turn_slowdown=-0.25)
    assert faster.velocity(0.5, 1.0) == (1.5, 1.0)  # u = 1.25, plus 0.25
    assert faster.velocity(-0.125, 1.0) == (0.0, 1.0)  # u = 0: nothing to speed up
    assert not slowdown.velocity_neutral


@pytest.mark.parametrize('corrections', [
    InputCorrections(),
    InputCorrections(v_scale=0.95, v_offset=0.01, omega_scale=1.1, omega_offset=-0.02),
    InputCorrections(v_scale=1.04, turn_slowdown=0.08, omega_scale=0.9),
    InputCorrections(v_offset=-0.05, turn_slowdown=-0.3),
])
def test_the_commands_of_an_array_are_corrected_as_one_by_one(corrections):
    rng = np.random.default_rng(8)
    controls = np.column_stack([rng.uniform(-0.6, 0.6, 400), rng.uniform(-2.0, 2.0, 400)])
    controls[::7, 0] = 0.0  # turns in place
    controls[::11] = 0.0  # stops
    controls[::13, 1] = 0.0  # straight
    expected = np.array([corrections.velocity(float(v), float(omega)) for v, omega in controls])
    np.testing.assert_array_equal(corrections.velocities(controls), expected)
    assert corrections.velocities(controls[None]).shape == (1, 400, 2)


@pytest.mark.parametrize('field,value,message', [
    ('translation_scale', 0.0, 'translation_scale must be in'),
    ('v_scale', math.nan, 'v_scale must be in'),
    ('omega_offset', 11.0, 'omega_offset must be in'),
    ('turn_slowdown', 1.5, 'turn_slowdown must be in'),
    ('turn_slowdown', math.inf, 'turn_slowdown must be in'),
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
    # the turn slowdown: 2 * 0.5 - 0.25 * 0.4 = 0.9 m/s while turning at 0.4 rad/s
    slowed = PredictorConfig(input_corrections=InputCorrections(v_scale=2.0, turn_slowdown=0.25),
                             **base)
    corrected, count = _cloud(slowed, feed(0.5, 0.4))
    expected, expected_count = _cloud(neutral, feed(0.9, 0.4))
    assert count == expected_count >= 2
    np.testing.assert_allclose(corrected, expected, rtol=0, atol=1e-12)


def test_parameter_files_carry_the_corrections(tmp_path):
    path = tmp_path / 'robot.yaml'
    path.write_text('/**:\n  ros__parameters:\n    model: velocity\n'
                    '    odometry:\n      translation_scale: 1.03\n'
                    '    velocity:\n      v_scale: 0.95\n      omega_offset: -0.02\n'
                    '      turn_slowdown: 0.08\n')
    values = params.resolve_parameters(params.parameters_from_sources([('file', str(path))]))
    config = params.config_from_parameters(values)
    assert config.input_corrections == InputCorrections(translation_scale=1.03, v_scale=0.95,
                                                        omega_offset=-0.02, turn_slowdown=0.08)
    for name, value in (('v_offset', 20.0), ('turn_slowdown', -1.5)):
        path.write_text(f'/**:\n  ros__parameters:\n    velocity:\n      {name}: {value}\n')
        with pytest.raises(params.ParameterError, match=f'velocity.{name} must be in'):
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
