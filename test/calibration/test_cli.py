"""The ``motion_model_calibrate`` command on a generated bag and a CSV file, and its errors."""

import json
import math

import numpy as np
import pytest

from motion_model_ros import params
from motion_model_ros.calibration import cli as calibration_cli
from motion_model_ros.calibration.readers import CSV_COLUMNS
from motion_model_ros.core.alphas import OdometryAlphas, OmniAlphas, VelocityAlphas
from motion_model_ros.engine import PredictorConfig

yaml = pytest.importorskip('yaml')
sample_bag = pytest.importorskip('motion_model_ros.bags.sample_bag')

PNG_MAGIC = b'\x89PNG\r\n\x1a\n'


@pytest.fixture(scope='module')
def bag(tmp_path_factory):
    path = tmp_path_factory.mktemp('calibration') / 'loop'
    sample_bag.write_sample_bag(path, seed=4, duration=100.0)
    return path


ROBOT_CORRECTIONS = {'odometry': {'translation_scale', 'rotation_scale'},
                     'velocity': {'v_scale', 'v_offset', 'omega_scale', 'omega_offset',
                                  'turn_slowdown'},
                     'omni': set()}  # the omni model's odometry corrections are odometry.*


def check_parameter_file(path, models):
    """
    Check that the YAML is what the node loads: /**: ros__parameters: model, alphas.

    Read and checked by the node's own rules (``params.resolve_parameters``: every name
    declared, every value in range), then the alphas and robot-side corrections looked at.
    """
    document = yaml.safe_load(path.read_text())
    assert list(document) == ['/**']
    parameters = document['/**']['ros__parameters']
    assert parameters['model'] in models
    resolved = params.resolve_parameters(params.parameters_from_sources([('file', str(path))]))
    params.config_from_parameters(resolved)
    for model in models:
        values = dict(parameters[model])
        settings = ({'min_translation', 'fold_reverse'} if model == 'odometry' else
                    {'source', 'stop_diffusion_position', 'stop_diffusion_theta',
                     'stop_diffusion_decay'})
        for name in (settings | ROBOT_CORRECTIONS[model]) & set(values):
            values.pop(name)
        count = {'odometry': 4, 'omni': 5}.get(model, 6)
        assert sorted(values) == [f'alpha{j}' for j in range(1, count + 1)]
        assert all(isinstance(v, float) and math.isfinite(v) and v >= 0 for v in values.values())
        kind = {'odometry': OdometryAlphas, 'omni': OmniAlphas}.get(model, VelocityAlphas)
        alphas = kind(**values)
        key = f'{model}_alphas'
        PredictorConfig(model=parameters['model'], **{key: alphas}).validate()
    return parameters


def test_cli_on_a_generated_bag_writes_yaml_png_and_json(bag, tmp_path, capsys):
    out = tmp_path / 'alphas.yaml'
    plot = tmp_path / 'calibration.png'
    summary = tmp_path / 'summary.json'
    status = calibration_cli.main(['--bag', str(bag), '--reference-topic', '/ground_truth',
                                   '--output', str(out), '--plot', str(plot),
                                   '--json', str(summary), '--folds', '3'])
    text = capsys.readouterr().out
    assert status == 0, text
    check_parameter_file(out, ('odometry', 'velocity'))
    assert plot.read_bytes()[:8] == PNG_MAGIC
    results = json.loads(summary.read_text())
    assert {(r['model'], r['distribution']) for r in results} == {
        ('odometry', 'normal'), ('odometry', 'triangular'), ('velocity', 'normal'),
        ('velocity', 'triangular')}
    # the report says which node settings the alphas belong to, and compares with Nav2
    assert 'update_min_d=0.25 m' in text and 'update_rate=10.0 Hz' in text
    assert 'Nav2' in text and 'coverage' in text
    odometry = next(r for r in results if r['model'] == 'odometry')
    assert odometry['heldout']['mean_log_likelihood'] > \
        odometry['heldout']['nav2_mean_log_likelihood']


def test_cli_on_a_csv_file(tmp_path, capsys):
    trajectory = sample_bag.simulate(seed=5, duration=80.0)
    rows = ['# exported from a simulation', ','.join(CSV_COLUMNS)]
    for k, t in enumerate(trajectory.t):
        odom, truth = trajectory.odom[k], trajectory.truth[k]
        cells = [t, *odom, '', '', *truth]
        rows.append(','.join(str(c) for c in cells))
    for t, (v, omega) in zip(trajectory.cmd_t, trajectory.cmd):  # commands on their own rows
        rows.append(f'{t},,,,{v},{omega},,,')
    path = tmp_path / 'recording.csv'
    path.write_text('\n'.join(rows) + '\n')
    out = tmp_path / 'alphas.yaml'
    status = calibration_cli.main(['--csv', str(path), '--output', str(out),
                                   '--distribution', 'normal', '--write-settings',
                                   '--update-min-d', '0.2', '--folds', '3'])
    assert status == 0, capsys.readouterr()
    parameters = check_parameter_file(out, ('odometry', 'velocity'))
    assert parameters['update_min_d'] == 0.2
    assert parameters['noise']['distribution'] == 'normal'
    assert parameters['odometry']['min_translation'] == 0.01
    assert parameters['velocity']['source'] == 'cmd_vel'


def test_cli_odometry_only_from_csv_without_velocities(tmp_path, capsys):
    trajectory = sample_bag.simulate(seed=6, duration=60.0)
    lines = ['t,odom_x,odom_y,odom_yaw,ref_x,ref_y,ref_yaw']
    lines += [','.join(map(str, [t, *trajectory.odom[k], *trajectory.truth[k]]))
              for k, t in enumerate(trajectory.t)]
    path = tmp_path / 'odometry.csv'
    path.write_text('\n'.join(lines) + '\n')
    out = tmp_path / 'alphas.yaml'
    assert calibration_cli.main(['--csv', str(path), '-o', str(out), '--model', 'odometry',
                                 '--distribution', 'normal', '--folds', '2']) == 0
    assert check_parameter_file(out, ('odometry',))['model'] == 'odometry'
    capsys.readouterr()


def test_cli_omni_model_from_csv(tmp_path, capsys):
    """--model omni: Nav2's five omni alphas from the same odometry, a file the node loads."""
    trajectory = sample_bag.simulate(seed=6, duration=60.0)
    lines = ['t,odom_x,odom_y,odom_yaw,ref_x,ref_y,ref_yaw']
    lines += [','.join(map(str, [t, *trajectory.odom[k], *trajectory.truth[k]]))
              for k, t in enumerate(trajectory.t)]
    path = tmp_path / 'odometry.csv'
    path.write_text('\n'.join(lines) + '\n')
    out = tmp_path / 'omni.yaml'
    assert calibration_cli.main(['--csv', str(path), '-o', str(out), '--model', 'omni',
                                 '--distribution', 'normal', '--folds', '2']) == 0
    printed = capsys.readouterr().out
    assert '== omni model, normal noise ==' in printed
    parameters = check_parameter_file(out, ('omni',))
    assert parameters['model'] == 'omni'
    from motion_model_ros import params
    values = params.parameters_for_node(params.read_parameter_file(out))
    config = params.config_from_parameters(values)
    assert config.model == 'omni'
    assert config.omni_alphas.as_tuple() == tuple(parameters['omni'][f'alpha{j}']
                                                  for j in range(1, 6))


@pytest.mark.parametrize('arguments,message', [
    (['--bag', '/nonexistent/bag'], "bag '/nonexistent/bag' does not exist"),
    (['--csv', '/nonexistent/file.csv'], "CSV file '/nonexistent/file.csv' does not exist"),
])
def test_cli_missing_inputs_exit_2(arguments, message, capsys):
    assert calibration_cli.main(arguments) == 2
    assert message in capsys.readouterr().err


def test_cli_missing_topic_exits_2_and_lists_the_topics(bag, capsys):
    assert calibration_cli.main(['--bag', str(bag), '--reference-topic', '/mocap']) == 2
    error = capsys.readouterr().err
    assert 'reference topic /mocap not in the bag' in error and '/ground_truth' in error
    assert 'use --reference-topic' in error


def test_cli_wrong_reference_type_exits_2(bag, capsys):
    assert calibration_cli.main(['--bag', str(bag), '--reference-topic', '/cmd_vel']) == 2
    assert 'expected one of' in capsys.readouterr().err


@pytest.mark.parametrize('content,message', [
    ('t,odom_x,odom_y,odom_yaw\n0,0,0,0\n1,1,0,0\n', "missing column 'ref_x'"),
    ('t,ref_x,ref_y,ref_yaw,speed\n0,0,0,0,1\n', 'unknown column'),
    ('t,ref_x,ref_y,ref_yaw\n0,0,zero,0\n', 'not a number'),
    ('t,ref_x,ref_y,ref_yaw\n0,0,0\n', 'cells'),
    ('t,odom_x,odom_y,odom_yaw,ref_x,ref_y,ref_yaw\n0,0,0,0,0,0,0\n0.1,0.01,0,0,0.01,0,0\n',
     'never passed the update gates'),
    ('t,ref_x,ref_y,ref_yaw\n0,0,0,0\n1,1,0,0\n', 'nothing to calibrate'),
])
def test_cli_bad_csv_exits_2(tmp_path, content, message, capsys):
    path = tmp_path / 'bad.csv'
    path.write_text(content)
    assert calibration_cli.main(['--csv', str(path)]) == 2
    assert message in capsys.readouterr().err


def test_cli_bad_arguments_exit_2(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        calibration_cli.main([])  # neither --bag nor --csv
    assert exit_info.value.code == 2
    path = tmp_path / 'ok.csv'
    path.write_text('t,ref_x,ref_y,ref_yaw\n0,0,0,0\n')
    capsys.readouterr()
    assert calibration_cli.main(['--csv', str(path), '--time-offset', 'soon']) == 2
    assert '--time-offset must be a number of seconds or "auto"' in capsys.readouterr().err
    assert calibration_cli.main(['--csv', str(path), '--cmd-vel-timeout', 'long']) == 2
    assert '--cmd-vel-timeout must be a number of seconds or "auto"' in capsys.readouterr().err


def test_cli_velocity_model_from_the_odometry_twist(bag, tmp_path, capsys):
    """Velocity model only, from the odometry twist (velocity_source odom)."""
    out = tmp_path / 'velocity.yaml'
    assert calibration_cli.main(['--bag', str(bag), '--model', 'velocity',
                                 '--velocity-source', 'odom', '--distribution', 'triangular',
                                 '--yaml-distribution', 'best', '-o', str(out),
                                 '--folds', '2']) == 0
    parameters = check_parameter_file(out, ('velocity',))
    assert np.all(np.array(list(parameters['velocity'].values())) >= 0.0)
    assert 'velocity' in capsys.readouterr().out


def test_the_bag_tools_say_the_same_about_a_missing_bag(tmp_path, capsys):
    """One opener, one message: calibrate, figures and offline word a missing bag alike."""
    from motion_model_ros import figures
    from motion_model_ros.bags import offline

    missing = str(tmp_path / 'no_bag')
    messages = []
    tools = (('motion_model_calibrate', lambda: calibration_cli.main(['--bag', missing])),
             ('motion_model_figures', lambda: figures.main([str(tmp_path / 'out'), '--bag',
                                                            missing])),
             ('motion_model_offline', lambda: offline.main([missing, str(tmp_path / 'o')])))
    for prog, main in tools:
        assert main() == 2
        error = capsys.readouterr().err.strip()
        assert error.startswith(f'{prog}: error: '), error
        messages.append(error[len(f'{prog}: error: '):])
    assert messages == [f'bag {missing!r} does not exist'] * 3


def test_the_command_names_its_missing_extra_in_one_line():
    """Without scipy (the 'calibration' extra) the console script says so, no traceback."""
    import subprocess
    import sys
    code = ("import sys\nsys.modules['scipy'] = None  # as if not installed\n"
            "from motion_model_ros.cli import calibrate_main\n"
            "sys.exit(calibrate_main(['--help']))\n")
    result = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 2, result.stderr
    assert result.stdout == '' and result.stderr.count('\n') == 1, result.stderr
    assert result.stderr.startswith('motion_model_calibrate: error: the calibration needs scipy')
    assert "'calibration' extra" in result.stderr
    # with it installed, the same entry point is the calibration's own command line
    code = code.replace("sys.modules['scipy'] = None  # as if not installed\n", '')
    installed = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                               timeout=120)
    assert installed.returncode == 0 and '--reference-topic' in installed.stdout
