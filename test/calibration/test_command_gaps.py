"""cmd_vel_timeout from the data: whether the robot holds its last command across command gaps."""

import numpy as np
import pytest

from motion_model_ros import calibration as cal, params
from motion_model_ros.calibration.command_gaps import (derive_cmd_vel_timeout, MAX_TIMEOUT,
                                                       gap_motion_ratios)
from motion_model_ros.calibration.report import parameter_values
from motion_model_ros.core.velocity_model import sample_motion_model_velocity

from .synthetic import VELOCITY_SETTINGS

#: Command gaps (s) after which the rows resume; a robot driving straight at 0.2 m/s.
GAPS = (0.8, 0.9, 1.0, 0.7)
SPEED = 0.2


def command_stamps(gaps) -> np.ndarray:
    """Return 100 Hz command stamps: 2 s of rows, then each gap (s) before the next 2 s."""
    starts = np.concatenate(([0.0], np.cumsum(1.99 + np.asarray(gaps, dtype=float))))
    return (starts[:, None] + 0.01 * np.arange(200)).ravel()


def straight_log(holds: bool, gaps=GAPS):
    """100 Hz commands with ``gaps``; a 60 Hz reference that holds the command or stops."""
    stamps = command_stamps(gaps)
    commands = cal.VelocityStream(stamps, np.tile([SPEED, 0.0], (stamps.size, 1)))
    times = np.arange(0.0, stamps[-1] + 0.5, 1.0 / 60.0)
    # exactly piecewise linear: the stops and restarts are reference samples too
    after = np.flatnonzero(np.diff(stamps) > 0.5)
    stop, restart = stamps[after] + 0.5, stamps[after + 1]
    times = np.unique(np.concatenate([times, stop, restart]))
    stopped = 0.0 if holds else np.sum(np.clip(times[:, None] - stop, 0.0, restart - stop),
                                       axis=1)
    x = SPEED * (times - stopped)
    reference = cal.PoseStream(times, np.column_stack([x, np.zeros_like(x), np.zeros_like(x)]))
    return commands, reference


def test_a_robot_that_holds_its_commands_gets_the_longest_gap_plus_one_period():
    commands, reference = straight_log(holds=True)
    gaps, rho = gap_motion_ratios(commands, reference, 0.5, 0.0, 0.5)
    np.testing.assert_allclose(gaps, GAPS, atol=1e-9)
    np.testing.assert_allclose(rho, 1.0, atol=1e-9)
    timeout, how = derive_cmd_vel_timeout(commands, reference, 0.5, 0.0, 0.5, 10.0)
    assert timeout == 1.1  # the longest gap 1 s, on the grid, plus 0.1 (exactly: it is written)
    assert 'holds its commands' in how and 'the longest such gap is 1 s' in how


def test_a_robot_that_stops_keeps_the_default():
    commands, reference = straight_log(holds=False)
    _, rho = gap_motion_ratios(commands, reference, 0.5, 0.0, 0.5)
    np.testing.assert_allclose(rho, 0.0, atol=1e-9)
    timeout, how = derive_cmd_vel_timeout(commands, reference, 0.5, 0.0, 0.5, 10.0)
    assert timeout == 0.5 and 'it stops' in how


def test_too_few_gaps_keep_the_default():
    commands, reference = straight_log(holds=True, gaps=(0.8, 0.3))
    timeout, how = derive_cmd_vel_timeout(commands, reference, 0.5, 0.0, 0.5, 10.0)
    assert timeout == 0.5 and '1 command gaps' in how


def test_the_calibration_derives_it_says_how_and_writes_it_for_the_node(tmp_path):
    """A log whose command rows drop out while the robot drives on, as MRCLAM's."""
    rng = np.random.default_rng(4)
    blocks, per_block = 60, 20  # commands constant for 2 s, the robot's steps of 0.1 s
    commands = np.column_stack([rng.uniform(0.1, 0.4, blocks), rng.uniform(-0.5, 0.5, blocks)])
    steps = np.repeat(commands, per_block, axis=0)
    poses = np.zeros((steps.shape[0] + 1, 3))
    for k, command in enumerate(steps):
        poses[k + 1] = sample_motion_model_velocity(command, poses[k:k + 1], 0.1,
                                                    VELOCITY_SETTINGS[0], rng)[0]
    reference = cal.PoseStream(0.1 * np.arange(poses.shape[0]), poses)
    stamps = 0.01 * np.arange(10 * steps.shape[0])
    rows = np.ones(stamps.size, bool)
    for block in range(1, blocks, 3):  # 0.8 s without rows inside a command
        rows[200 * block + 30:200 * block + 110] = False
    stream = cal.VelocityStream(stamps[rows], np.repeat(steps, 10, axis=0)[rows])
    settings = cal.CalibrationSettings(folds=2, reference_correction='off',
                                       robot_correction='off')
    result = cal.calibrate_velocity(stream, reference, settings)
    assert result.settings.cmd_vel_timeout == 1.0  # 0.81 s -> 0.9 + 0.1
    assert 'cmd_vel_timeout: 1 s (derived' in result.summary()
    values, comments = parameter_values([result])
    assert values['cmd_vel_timeout'] == pytest.approx(1.0)
    path = tmp_path / 'velocity.yaml'  # the node loads it and cuts its updates so
    params.write_parameter_file(str(path), values, comments=comments)
    resolved = params.resolve_parameters(params.parameters_from_sources([('file', str(path))]))
    assert params.config_from_parameters(resolved).cmd_vel_timeout == pytest.approx(1.0)
    fixed = cal.calibrate_velocity(stream, reference,
                                   cal.CalibrationSettings(folds=2, reference_correction='off',
                                                           robot_correction='off',
                                                           cmd_vel_timeout=0.5))
    assert fixed.settings.cmd_vel_timeout == 0.5 and 'cmd_vel_timeout' not in fixed.derived
    assert 'cmd_vel_timeout' not in parameter_values([fixed])[0]
    # the held commands are intervals in motion, not standing still
    assert fixed.dropped.get('standing_still', 0) > result.dropped.get('standing_still', 0)


def test_settings_accept_none_and_refuse_a_negative_timeout():
    assert cal.CalibrationSettings().validate().cmd_vel_timeout is None
    with pytest.raises(cal.CalibrationError, match='cmd_vel_timeout'):
        cal.CalibrationSettings(cmd_vel_timeout=-1.0).validate()


def test_a_gap_longer_than_the_node_accepts_is_capped_at_its_limit():
    """One broken stretch of the log must not give a timeout the node refuses."""
    commands, reference = straight_log(holds=True, gaps=(0.8, 0.9, 75.0))
    timeout, how = derive_cmd_vel_timeout(commands, reference, 0.5, 0.0, 0.5, 10.0)
    assert timeout == MAX_TIMEOUT == params.PARAMETER_SPECS['cmd_vel_timeout'].high
    assert "capped at the node's limit of 60 s" in how
    params.parameter_file_text({'cmd_vel_timeout': timeout})  # the node's writer takes it


def test_a_held_turn_beyond_pi_counts_whole():
    """Turning in place at 2 rad/s across 3 s gaps: 5 rad in each timed-out part, held."""
    omega, gaps = 2.0, (3.0, 3.0, 3.0)
    stamps = command_stamps(gaps)
    commands = cal.VelocityStream(stamps, np.tile([0.0, omega], (stamps.size, 1)))
    times = np.arange(0.0, stamps[-1] + 0.5, 1.0 / 60.0)
    headings = (omega * times + np.pi) % (2.0 * np.pi) - np.pi  # as a reference reports it
    reference = cal.PoseStream(times, np.column_stack([np.zeros_like(times),
                                                       np.zeros_like(times), headings]))
    gaps_found, rho = gap_motion_ratios(commands, reference, 0.5, 0.0, 0.5)
    np.testing.assert_allclose(gaps_found, gaps, atol=1e-9)
    # interpolate_poses follows the SE(2) geodesic: exact for a constant-rate turn, up to
    # float64 rounding of headings and stamps of a few units (1e-12 is thousands of ulps)
    np.testing.assert_allclose(rho, 1.0, atol=1e-12)
    timeout, _ = derive_cmd_vel_timeout(commands, reference, 0.5, 0.0, 0.5, 10.0)
    assert timeout == 3.1


def test_a_held_arc_is_judged_by_its_chord():
    """Driving a held arc (0.2 m/s, 1 rad/s) across 1.5 s gaps: rho 1, not the forward part."""
    v, omega, gaps = 0.2, 1.0, (1.5, 1.5, 1.5)
    stamps = command_stamps(gaps)
    commands = cal.VelocityStream(stamps, np.tile([v, omega], (stamps.size, 1)))
    times = np.arange(0.0, stamps[-1] + 0.5, 1.0 / 200.0)
    theta = omega * times
    poses = np.column_stack([v / omega * np.sin(theta), v / omega * (1.0 - np.cos(theta)),
                             (theta + np.pi) % (2.0 * np.pi) - np.pi])
    _, rho = gap_motion_ratios(commands, cal.PoseStream(times, poses), 0.5, 0.0, 0.5)
    np.testing.assert_allclose(rho, 1.0, atol=1e-12)  # the geodesic is the arc: rounding only
