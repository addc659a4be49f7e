"""
The shipped parameter files and the parameter declarations.

The YAML files must list every parameter with the engine's default (motion_model.yaml), be
parsed by rclpy (the node starts with them) and use the ``/**`` form so namespaced nodes get
them. A bad value at start-up stops the node with a message and exit code 1, no traceback.
"""

import signal

import pytest
from rcl_interfaces.srv import DescribeParameters
from ros_harness import NodeProcess, REPO, RosClient

from motion_model_ros.cli import asks_for_help
from motion_model_ros.params import config_from_parameters, PARAMETERS, read_parameter_file
from motion_model_ros.core.particles import MAX_PARTICLES
from motion_model_ros.engine import PredictorConfig

CONFIG = REPO / 'config'
SHIPPED = ('motion_model.yaml', 'odometry.yaml', 'velocity.yaml', 'omni.yaml',
           'stationary.yaml')


def _parameters(name):
    """Return the values of a shipped file, read as the node reads it (rcl's rules)."""
    sections = read_parameter_file(CONFIG / name)
    assert [node for node, _ in sections] == ['/**'], f'{name}: use the /** form'
    return sections[0][1]


def test_motion_model_yaml_lists_every_parameter_with_its_default():
    values = _parameters('motion_model.yaml')
    assert set(values) == {spec.name for spec in PARAMETERS}
    for spec in PARAMETERS:
        assert values[spec.name] == spec.default, spec.name
        assert type(values[spec.name]) is spec.kind, spec.name
    assert config_from_parameters(values) == PredictorConfig()
    text = (CONFIG / 'motion_model.yaml').read_text()
    assert text.count('#') > len(PARAMETERS) // 2  # commented


@pytest.mark.parametrize('name', SHIPPED[1:])
def test_presets_are_valid(name):
    values = _parameters(name)
    assert set(values) <= {spec.name for spec in PARAMETERS}
    assert config_from_parameters(values).model == name.split('.')[0]


@pytest.mark.ros
def test_node_starts_with_every_shipped_file_and_refuses_bad_ones(tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text("/**:\n  ros__parameters:\n    model: ackermann\n")
    integer = tmp_path / 'integer.yaml'
    integer.write_text('/**:\n  ros__parameters:\n    update_min_d: 1\n    update_rate: 20\n')
    runs = {name: NodeProcess(namespace=f'/cfg{index}',
                              extra_args=['--params-file', str(CONFIG / name)])
            for index, name in enumerate(SHIPPED)}
    runs['integer'] = NodeProcess(namespace='/cfg_int', extra_args=['--params-file',
                                                                    str(integer)])
    runs['bad'] = NodeProcess(extra_args=['--params-file', str(bad)])
    runs['negative'] = NodeProcess({'velocity.alpha3': -0.5})
    for run in runs.values():
        run.start()
    client = RosClient('/cfg_int')
    try:
        for name in SHIPPED + ('integer',):
            model = name.split('.')[0] if name in SHIPPED[2:] else 'odometry'
            # seven nodes start at once: allow for a loaded machine
            assert runs[name].wait_for_output(rf'{model} model, 2000 particles', 30.0), \
                runs[name].output
        client.wait_for_node()
        assert client.get_parameters('update_min_d', 'update_rate') == [1.0, 20.0]
        descriptors = _describe(client, ['random_seed', 'cmd_vel_stamped', 'num_particles',
                                         'update_min_d', 'model'])
        assert descriptors[0].read_only and descriptors[1].read_only
        assert not descriptors[2].read_only
        assert descriptors[2].integer_range[0].to_value == MAX_PARTICLES
        assert descriptors[3].floating_point_range[0].from_value == 0.0
        assert 'm' in descriptors[3].description
        assert 'odometry' in descriptors[4].additional_constraints
        for name in ('bad', 'negative'):
            runs[name].process.wait(20)
            assert runs[name].process.returncode == 1
            assert 'invalid parameters' in runs[name].output
            assert 'Traceback' not in runs[name].output
    finally:
        client.close()
        for name, run in runs.items():
            code = run.stop(signal.SIGINT)
            if name in SHIPPED:
                assert code == 0 and 'Traceback' not in run.output, run.output
            run.close()


def _describe(client, names):
    service = client.node.create_client(DescribeParameters,
                                        f'{client.node_path}/describe_parameters')
    request = DescribeParameters.Request(names=names)
    return list(client._call(service, request).descriptors)


@pytest.mark.parametrize('module, first_line', [
    ('motion_model_ros.ros.node', 'usage: motion_model_node'),
    ('motion_model_ros.examples.position_fixes', 'usage: motion_model_example_fixes')])
def test_help_prints_the_usage_and_starts_no_node(module, first_line):
    """``--help`` before ``--ros-args`` (after it the arguments are ROS's) prints and exits 0."""
    import subprocess
    import sys
    code = (f'import sys\nfrom {module} import main\n'
            f'sys.exit(main(["prog", "--help", "--ros-args", "-p", "x:=1"]))\n')
    result = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                            timeout=60)
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith(first_line) and result.stderr == ''
    assert not asks_for_help(['prog', '--ros-args', '--help'])  # ROS's argument, not ours
