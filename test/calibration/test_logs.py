"""Readers of corrected CARMEN logs and UTIAS MRCLAM files: exact values on small files."""

import gzip

import numpy as np
import pytest
import shared_data

from motion_model_ros.calibration import CalibrationError
from motion_model_ros.engine.corrections import InputCorrections
from motion_model_ros.calibration.logs import (detect_format, mrclam_paths, read_carmen,
                                               read_mrclam)

SHARED = shared_data.SHARED


def flaser(x, y, theta, stamp, readings=3):
    ranges = ' '.join(['1.5'] * readings)
    return f'FLASER {readings} {ranges} {x} {y} {theta} {x} {y} {theta} {stamp} host {stamp}'


def odom(x, y, theta, stamp):
    return f'ODOM {x} {y} {theta} 0 0 0 {stamp} host {stamp}'


# Three keyframes, the restart rule after each, a second interval without any wheel motion,
# a reset stamp that is not 0 (as in freiburg-079) and odometry before/after the keyframes.
CARMEN_LINES = [
    '# CARMEN log', 'PARAM robot_use_laser on nohost 0',
    odom(0, 0, 0, 1.0), odom(0.5, 0, 0, 1.5),
    flaser(0.4, 0.1, 0.05, 1.5), odom(0.4, 0.1, 0.05, 0), 'NEFF 30',
    odom(0.9, 0.1, 0.05, 2.0), odom(1.4, 0.2, 0.3, 2.5),
    flaser(1.3, 0.3, 0.25, 2.5), odom(1.3, 0.3, 0.25, 5.36), 'NEFF 29.9',
    flaser(1.31, 0.29, 0.26, 3.0), odom(1.31, 0.29, 0.26, 0), 'NEFF 29.8',
    odom(1.31, 0.29, 1.26, 3.5),
]


def write(path, lines, compress=False):
    text = '\n'.join(lines) + '\n'
    if compress:
        with gzip.open(path, 'wt') as handle:
            handle.write(text)
    else:
        path.write_text(text)
    return path


@pytest.mark.parametrize('compress', [False, True])
def test_carmen_keyframe_intervals_follow_the_restart_rule(tmp_path, compress):
    log = read_carmen(write(tmp_path / 'robot.log', CARMEN_LINES, compress))
    assert log.keyframes == 3 and len(log) == 2
    np.testing.assert_array_equal(log.start_stamps, [1.5, 2.5])
    np.testing.assert_array_equal(log.end_stamps, [2.5, 3.0])
    # interval 0: from the reset pose after keyframe 0 to the last ODOM before keyframe 1
    np.testing.assert_array_equal(log.odom_start, [[0.4, 0.1, 0.05], [1.3, 0.3, 0.25]])
    # interval 1: no ODOM between the reset and the next keyframe: no wheel motion
    np.testing.assert_array_equal(log.odom_end, [[1.4, 0.2, 0.3], [1.3, 0.3, 0.25]])
    np.testing.assert_array_equal(log.reference_start, [[0.4, 0.1, 0.05], [1.3, 0.3, 0.25]])
    np.testing.assert_array_equal(log.reference_end, [[1.3, 0.3, 0.25], [1.31, 0.29, 0.26]])
    assert log.notes == {'skipped_PARAM': 1, 'skipped_NEFF': 3,
                         'odometry_before_first_keyframe': 2, 'reset_stamp_not_zero': 1,
                         'odometry_after_last_keyframe': 1}
    # the motions in the start frame: odometry (1.0, 0.1) in frame rotated by 0.05
    c, s = np.cos(0.05), np.sin(0.05)
    np.testing.assert_allclose(log.odometry_motion[0], [c * 1.0 + s * 0.1, c * 0.1 - s * 1.0,
                                                        0.25], rtol=0, atol=1e-15)
    np.testing.assert_array_equal(log.odometry_motion[1], [0.0, 0.0, 0.0])


def test_carmen_without_reset_uses_continuous_odometry(tmp_path):
    lines = [odom(0, 0, 0, 1.0), flaser(5, 5, 1, 1.0), odom(1, 0, 0, 2.0),
             flaser(6, 5, 1, 2.0), odom(2, 0, 0.5, 3.0), flaser(7, 5, 1.5, 3.0)]
    log = read_carmen(write(tmp_path / 'plain.log', lines))
    np.testing.assert_array_equal(log.odom_start, [[0, 0, 0], [1, 0, 0]])
    np.testing.assert_array_equal(log.odom_end, [[1, 0, 0], [2, 0, 0.5]])
    assert log.notes['keyframes_without_reset'] == 2


@pytest.mark.parametrize('lines,message', [
    ([odom(0, 0, 0, 1)], '0 FLASER keyframe'),
    ([flaser(0, 0, 0, 1), 'ODOM 1 2 3'], 'ODOM needs'),
    ([flaser(0, 0, 0, 1), odom('a', 0, 0, 1)], 'not a number'),
    ([flaser(0, 0, 0, 1), odom('nan', 0, 0, 1)], 'non-finite'),
    (['FLASER 180 1 2 3'], 'needs at least 189 fields'),
    (['FLASER x'], 'number of readings'),
])
def test_carmen_bad_lines_name_file_and_line(tmp_path, lines, message):
    path = write(tmp_path / 'bad.log', lines)
    with pytest.raises(CalibrationError, match=message) as info:
        read_carmen(path)
    if 'keyframe' not in message:
        assert f'{path}:' in str(info.value)


def test_carmen_missing_and_truncated_files(tmp_path):
    with pytest.raises(CalibrationError, match='no such file'):
        read_carmen(tmp_path / 'missing.log')
    whole = gzip.compress(('\n'.join(CARMEN_LINES * 50) + '\n').encode())
    path = tmp_path / 'cut.log.gz'
    path.write_bytes(whole[:len(whole) // 2])
    with pytest.raises(CalibrationError, match='truncated|cannot read'):
        read_carmen(path)


def test_mrclam_reads_both_files_from_either_name(tmp_path):
    header = ['# UTIAS MRCLAM', '# Time [s] ...']
    write(tmp_path / 'Robot3_Odometry.dat', header + ['10.0 \t 0.1 \t -0.2', '10.01 0.1 0.0',
                                                      '10.02 0 0'])
    write(tmp_path / 'Robot3_Groundtruth.dat', header + ['9.9 1.0 2.0 3.0',
                                                         '10.05 1.1 2.0 -3.2'])
    for name in ('Robot3_Odometry.dat', 'Robot3_Groundtruth.dat'):
        commands, reference, paths = read_mrclam(tmp_path / name)
        np.testing.assert_array_equal(commands.stamps, [10.0, 10.01, 10.02])
        np.testing.assert_array_equal(commands.velocities, [[0.1, -0.2], [0.1, 0.0], [0, 0]])
        np.testing.assert_array_equal(reference.stamps, [9.9, 10.05])
        # yaw wrapped into [-pi, pi)
        np.testing.assert_allclose(reference.poses, [[1.0, 2.0, 3.0],
                                                     [1.1, 2.0, -3.2 + 2 * np.pi]], atol=1e-15)
        assert paths['odometry'].endswith('Robot3_Odometry.dat')


def test_mrclam_errors(tmp_path):
    write(tmp_path / 'Robot1_Odometry.dat', ['1 2 3'])
    with pytest.raises(CalibrationError, match='Groundtruth.dat: no such file'):
        read_mrclam(tmp_path / 'Robot1_Odometry.dat')
    write(tmp_path / 'Robot1_Groundtruth.dat', ['1 2 3'])
    with pytest.raises(CalibrationError, match='Groundtruth.dat:1: expected 4 columns, got 3'):
        read_mrclam(tmp_path / 'Robot1_Odometry.dat')
    write(tmp_path / 'Robot1_Groundtruth.dat', ['# only a header'])
    with pytest.raises(CalibrationError, match='no data rows'):
        read_mrclam(tmp_path / 'Robot1_Odometry.dat')
    write(tmp_path / 'Robot1_Groundtruth.dat', ['1 2 3 x'])
    with pytest.raises(CalibrationError, match=':1: a value is not a number'):
        read_mrclam(tmp_path / 'Robot1_Odometry.dat')
    with pytest.raises(CalibrationError, match='not an MRCLAM file name'):
        mrclam_paths(tmp_path / 'odometry.txt')


def test_format_detection(tmp_path):
    assert detect_format('x/Robot2_Groundtruth.dat') == 'mrclam'
    assert detect_format('x/aces-corrected.log.gz') == 'carmen'
    assert detect_format(write(tmp_path / 'recording', CARMEN_LINES)) == 'carmen'
    with pytest.raises(CalibrationError, match='--format'):
        detect_format(write(tmp_path / 'other.txt', ['1 2 3']))


@pytest.mark.shared_data
@pytest.mark.parametrize('name,keyframes,odom_lines', [
    ('aces-corrected.log.gz', 440, 7814),
    ('csail-corrected.log.gz', 406, 2394),
    ('freiburg-079-corrected.log.gz', 4791, 9725),
])
def test_real_carmen_logs_match_the_data_readme(name, keyframes, odom_lines):
    path = SHARED / 'carmen_corrected' / name
    shared_data.require(path)
    log = read_carmen(path)
    assert log.keyframes == keyframes and len(log) == keyframes - 1
    # every keyframe is followed by its reset line, and every ODOM line is accounted for:
    # resets + lines inside intervals + before the first / after the last keyframe
    assert 'keyframes_without_reset' not in log.notes
    assert log.notes['skipped_NEFF'] == keyframes
    inside = odom_lines - keyframes - log.notes['odometry_before_first_keyframe'] - \
        log.notes.get('odometry_after_last_keyframe', 0)
    assert inside > 0
    # the reference starts where the odometry was reset
    np.testing.assert_array_equal(log.odom_start, log.reference_start)
    if name.startswith('freiburg'):
        assert log.notes['reset_stamp_not_zero'] == 19  # the non-monotonic stamps


@pytest.mark.shared_data
@pytest.mark.parametrize('robot,commands,poses', [(1, 61785, 49241), (2, 65005, 59705)])
def test_real_mrclam_robots_match_the_data_readme(robot, commands, poses):
    path = SHARED / 'utias_mrclam_dataset6' / f'Robot{robot}_Odometry.dat'
    shared_data.require(path)
    velocity, reference, _ = read_mrclam(path)
    duplicates = velocity.notes.get('duplicate_stamp', 0)
    assert len(velocity) + duplicates == commands and len(reference) == poses
    assert np.all(velocity.velocities[:, 0] >= 0.0) and np.max(velocity.velocities[:, 0]) <= 0.09
    assert np.all(np.abs(velocity.velocities[:, 1]) <= 0.57)


def synthetic_keyframe_log(path, seed=7, keyframes=600, lever=(0.1, 0.0), scale=1.03,
                           reference_sd=0.005):
    """
    Write a corrected CARMEN log of a robot with a laser ``lever`` m ahead of its centre.

    Odometry under-reports translation by ``scale``; the corrected (laser) poses carry
    ``reference_sd`` m / rad of noise. Turning in place in a quarter of the intervals.
    """
    from motion_model_ros.calibration.se2 import se2_compose, se2_relative
    rng = np.random.default_rng(seed)
    robot = np.zeros(3)
    lines = []
    stamp = 10.0
    previous_corrected = None
    odometry_end = np.zeros(3)
    for k in range(keyframes):
        laser = se2_compose(robot, [lever[0], lever[1], 0.0])
        corrected = laser + rng.normal(0, reference_sd, 3) * [1, 1, 0.5]
        if previous_corrected is not None:
            lines.append(odom(*np.round(odometry_end, 9), stamp))
        lines.append(flaser(*np.round(corrected, 9), stamp))
        lines.append(odom(*np.round(corrected, 9), 0))
        previous_corrected = corrected
        if rng.random() < 0.25:
            motion = np.array([0.0, 0.0, rng.uniform(-1.5, 1.5)])
        else:
            motion = np.array([rng.uniform(0.2, 1.5), rng.normal(0, 0.02), rng.normal(0, 0.2)])
        robot = se2_compose(robot, motion)
        measured = motion * [1 / scale, 1 / scale, 1.0] + rng.normal(0, 1, 3) * \
            [0.01 * abs(motion[0]) + 1e-4, 0.005 * abs(motion[0]) + 1e-4,
             0.02 * abs(motion[2]) + 1e-4]
        odometry_end = se2_compose(corrected, measured)
        stamp += 1.0
        assert np.all(np.isfinite(se2_relative(corrected, odometry_end)))
    return write(path, lines)


def test_cli_on_a_keyframe_log_uses_every_interval_and_writes_corrections(tmp_path, capsys):
    import json
    yaml = pytest.importorskip('yaml')
    from motion_model_ros.calibration import cli as calibration_cli
    log = synthetic_keyframe_log(tmp_path / 'robot.log')
    out, summary = tmp_path / 'alphas.yaml', tmp_path / 'summary.json'
    status = calibration_cli.main(['--log', str(log), '--distribution', 'normal', '-o', str(out),
                                   '--json', str(summary), '--folds', '3'])
    text = capsys.readouterr().out
    assert status == 0, text
    (result,) = json.loads(summary.read_text())
    assert result['intervals_used'] == result['intervals_cut'] == 599
    systematic = result['systematic']
    for name, truth in (('lever_arm_x', 0.1), ('lever_arm_y', 0.0),
                        ('translation_scale', 0.03)):
        estimate = systematic[name]
        assert abs(estimate['value'] - truth) < 4 * estimate['stderr'], (name, estimate)
    assert result['corrections']['lever_arm_x'] == systematic['lever_arm_x']['value']
    parameters = yaml.safe_load(out.read_text())['/**']['ros__parameters']
    assert parameters['model'] == 'odometry'
    assert abs(parameters['odometry']['translation_scale'] - 1.03) < \
        4 * systematic['translation_scale']['stderr']
    assert 'every interval, held out' in text and 'turning' in text


def synthetic_mrclam(folder, seed=9, duration=240.0, delay=0.15, omega_scale=0.9,
                     lever=(-0.04, 0.0), heading_offset=0.02, vicon_sd=3e-4, turn_slowdown=0.0):
    """
    Write an MRCLAM robot with known reference- and robot-side errors.

    Commands at 100 Hz; the robot turns ``omega_scale`` x as commanded, ``delay`` s later, and
    drives ``turn_slowdown |omega|`` (m/s) slower than commanded while it turns (the node's map,
    ``engine.corrections``); Vicon at 60 Hz on a marker at ``lever`` m with a heading offset (rad).
    """
    rng = np.random.default_rng(seed)
    step = 0.001
    t = np.arange(0.0, duration, step)
    hold = (t // 2.0).astype(int)  # a new command every 2 s, a stop in one of five
    v_levels = rng.uniform(0.05, 0.3, hold[-1] + 1) * (rng.random(hold[-1] + 1) > 0.2)
    w_levels = rng.uniform(-0.6, 0.6, hold[-1] + 1) * (v_levels > 0)
    v, w = v_levels[hold], w_levels[hold]
    lag = int(round(delay / step))
    driven = InputCorrections(turn_slowdown=turn_slowdown).velocities(
        np.column_stack([v, w]))[:, 0]  # v itself without a slowdown
    v_true = np.concatenate([np.zeros(lag), driven[:-lag]])
    w_true = omega_scale * np.concatenate([np.zeros(lag), w[:-lag]])
    heading = np.cumsum(w_true) * step
    x = np.cumsum(v_true * np.cos(heading)) * step
    y = np.cumsum(v_true * np.sin(heading)) * step
    c, s = np.cos(heading), np.sin(heading)
    marker = np.column_stack([x + c * lever[0] - s * lever[1], y + s * lever[0] + c * lever[1],
                              heading + heading_offset])
    stamp0 = 1248444000.0
    command_rows = np.arange(0, t.size, 10)
    vicon_rows = np.round(np.arange(0.0, duration - 0.01, 1 / 60) / step).astype(int)
    noisy = marker[vicon_rows] + rng.normal(0.0, vicon_sd, (vicon_rows.size, 3)) * [1, 1, 3]
    write(folder / 'Robot1_Odometry.dat', ['# Time [s] v [m/s] omega [rad/s]'] + [
        f'{stamp0 + t[k]:.3f} {v[k]:.3f} {w[k]:.3f}' for k in command_rows])
    write(folder / 'Robot1_Groundtruth.dat', ['# Time [s] x [m] y [m] theta [rad]'] + [
        f'{stamp0 + t[k]:.3f} {p[0]:.7f} {p[1]:.7f} {p[2]:.5f}'
        for k, p in zip(vicon_rows, noisy)])
    return folder / 'Robot1_Odometry.dat'


def test_a_robot_that_slows_while_turning_gets_the_slowdown_written_and_loaded(tmp_path):
    """The CLI's defaults find 0.08 m/rad and write it; the node loads and applies it."""
    import json
    from motion_model_ros import params
    from motion_model_ros.calibration import cli as calibration_cli
    path = synthetic_mrclam(tmp_path, turn_slowdown=0.08)
    out, summary = tmp_path / 'velocity.yaml', tmp_path / 'summary.json'
    status = calibration_cli.main(['--log', str(path), '-o', str(out), '--json', str(summary),
                                   '--folds', '3'])
    assert status == 0
    result = json.loads(summary.read_text())[0]  # one per distribution tried: the same control
    slowdown = result['robot_estimates']['turn_slowdown']
    assert abs(slowdown['value'] - 0.08) < 4 * slowdown['stderr'], slowdown
    assert result['robot_corrections']['turn_slowdown'] == slowdown['value']
    values = params.resolve_parameters(params.parameters_from_sources([('file', str(out))]))
    corrections = params.config_from_parameters(values).input_corrections
    assert corrections.turn_slowdown == pytest.approx(slowdown['value'])
    v, omega = corrections.velocity(0.2, 0.5)
    assert v == pytest.approx(corrections.v_scale * 0.2 + corrections.v_offset
                              - slowdown['value'] * 0.5)
    # without the slowdown in the robot: none is found significant, none written
    (tmp_path / 'plain').mkdir()
    plain = synthetic_mrclam(tmp_path / 'plain', turn_slowdown=0.0)
    status = calibration_cli.main(['--log', str(plain), '-o', str(tmp_path / 'plain.yaml'),
                                   '--json', str(summary), '--folds', '3'])
    assert status == 0
    assert all('turn_slowdown' not in result['robot_corrections']
               for result in json.loads(summary.read_text()))


def test_cli_on_an_mrclam_robot_removes_the_reference_errors_and_writes_omega_scale(tmp_path,
                                                                                    capsys):
    import json
    from motion_model_ros import params
    from motion_model_ros.calibration import cli as calibration_cli
    path = synthetic_mrclam(tmp_path)
    out, summary = tmp_path / 'velocity.yaml', tmp_path / 'summary.json'
    status = calibration_cli.main(['--log', str(path), '--distribution', 'normal', '-o', str(out),
                                   '--json', str(summary), '--folds', '3'])
    text = capsys.readouterr().out
    assert status == 0, text
    (result,) = json.loads(summary.read_text())
    corrections = result['corrections']
    # the estimate's resolution is about one command period (10 ms) on a 5 ms grid search
    assert abs(corrections['time_offset'] - 0.15) < 0.02, corrections
    systematic = result['systematic']
    for name, truth in (('lever_arm_x', -0.04), ('heading_offset', 0.02)):
        assert abs(corrections[name] - truth) < 4 * systematic[name]['stderr'] + 0.002, name
    omega = result['robot_estimates']['omega_scale']
    assert abs(omega['value'] - (0.9 - 1.0)) < 4 * omega['stderr'] + 0.01, omega
    values = params.resolve_parameters(params.parameters_from_sources([('file', str(out))]))
    config = params.config_from_parameters(values)
    assert config.model == 'velocity'
    assert config.input_corrections.omega_scale == pytest.approx(1.0 + omega['value'])


def test_rotation_center_fit_on_a_keyframe_log_does_not_absorb_the_lever_arm(tmp_path, capsys):
    """
    The laser's lever arm is not taken for a rotation centre.

    The laser's 0.1 m lever arm is reference-side: removed from the reference (the mean) first,
    so the robot-side rotation centre, fitted afterwards on the noise, is consistent with the
    truth 0 (a profile log-likelihood drop of at most 8, 4 sigma). A kept offset is written
    for the node and the node loads it.
    """
    import json
    yaml = pytest.importorskip('yaml')
    from motion_model_ros import params
    from motion_model_ros.calibration import cli as calibration_cli
    from motion_model_ros.calibration.keyframes import calibrate_keyframes
    from motion_model_ros.calibration.report import parameter_yaml
    from motion_model_ros.calibration.settings import CalibrationSettings
    log = synthetic_keyframe_log(tmp_path / 'robot.log')
    out, summary = tmp_path / 'alphas.yaml', tmp_path / 'summary.json'
    status = calibration_cli.main(['--log', str(log), '--distribution', 'normal', '-o', str(out),
                                   '--json', str(summary), '--folds', '3',
                                   '--rotation-center', 'auto'])
    text = capsys.readouterr().out
    assert status == 0, text
    (result,) = json.loads(summary.read_text())
    lever = result['systematic']['lever_arm_x']
    assert abs(lever['value'] - 0.1) < 4 * lever['stderr']
    found = result['rotation_center']
    at_zero = next(value for c, value in found['profile'] if c == 0.0)
    assert max(value for _, value in found['profile']) - at_zero <= 8.0
    assert 'rotation centre for the node' in text
    parameters = yaml.safe_load(out.read_text())['/**']['ros__parameters']
    assert parameters['odometry'].get('rotation_center_offset', 0.0) == found['offset']
    # a kept offset goes through the node's validated writer and back
    calibrated = calibrate_keyframes(read_carmen(log), CalibrationSettings(folds=3))
    assert calibrated.rotation_center is None  # off by default: the book's form
    calibrated.robot_corrections['rotation_center_offset'] = 0.2
    written = tmp_path / 'offset.yaml'
    written.write_text(parameter_yaml([calibrated]))
    values = params.resolve_parameters(params.parameters_from_sources([('file', str(written))]))
    assert params.config_from_parameters(values).rotation_center_offset == 0.2
