"""
The launch files, checked statically (``launch`` is not on PyPI, so it cannot run here).

``launch/motion_model.launch.py`` must compile and ``motion_model.launch.xml`` parse; both
declare the same documented arguments with the same defaults, start the installed
``motion_model_node`` of this package with the installed ``config/odometry.yaml`` by default,
pass every argument on (parameters, namespace, name, log level, remappings), and setup.py
installs them under ``share/motion_model_ros/launch`` next to the parameter files. They were
run for real with ``ros2 launch`` from a ROS command line built from source (ros2cli, launch
and launch_ros on the ROS 2 Jazzy wheels), outside this test suite.
"""

import ast
import os
from pathlib import Path
import re
import runpy
from typing import Any, Dict, List
from unittest import mock
import xml.etree.ElementTree as ElementTree

import pytest
import setuptools

REPO = Path(__file__).resolve().parents[1]
LAUNCH = REPO / 'launch'
PACKAGE = 'motion_model_ros'
#: The documented arguments (README, section Launch) and their defaults ('' = empty).
ARGUMENTS = {
    'params_file': None,  # the installed odometry.yaml: checked separately
    'namespace': '', 'node_name': 'motion_model', 'use_sim_time': 'false',
    'autostart': 'true', 'log_level': 'info', 'odom_topic': 'odom', 'cmd_vel_topic': 'cmd_vel',
    'initialpose_topic': 'initialpose', 'particlecloud_topic': 'particlecloud',
    'pose_estimate_topic': 'pose_estimate',
}
TOPIC_ARGUMENTS = {'odom': 'odom_topic', 'cmd_vel': 'cmd_vel_topic',
                   'initialpose': 'initialpose_topic', 'particlecloud': 'particlecloud_topic',
                   'pose_estimate': 'pose_estimate_topic'}


@pytest.fixture(scope='module')
def setup_kwargs() -> Dict[str, Any]:
    """Return what setup.py passes to setuptools.setup (run with setup() replaced)."""
    captured: Dict[str, Any] = {}
    with mock.patch.object(setuptools, 'setup', lambda **kwargs: captured.update(kwargs)):
        cwd = os.getcwd()
        os.chdir(REPO)  # its globs are relative
        try:
            runpy.run_path(str(REPO / 'setup.py'), run_name='__main__')
        finally:
            os.chdir(cwd)
    return captured


def _python_launch() -> ast.Module:
    source = (LAUNCH / 'motion_model.launch.py').read_text()
    compile(source, 'motion_model.launch.py', 'exec')
    return ast.parse(source)


def _constant(tree: ast.Module, name: str) -> Any:
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(
                isinstance(t, ast.Name) and t.id == name for t in node.targets):
            return node.value
    raise AssertionError(f'{name} not defined')


def _python_arguments(tree: ast.Module) -> Dict[str, Any]:
    """Return ``ARGUMENTS`` of the launch file: name -> default (literal or AST node)."""
    arguments = {}
    for item in _constant(tree, 'ARGUMENTS').elts:
        name, default, description = item.elts
        assert isinstance(description, (ast.Constant, ast.JoinedStr)) or description.elts
        arguments[name.value] = (default.value if isinstance(default, ast.Constant)
                                 else default)
    return arguments


def _node_call(tree: ast.Module) -> ast.Call:
    calls = [node for node in ast.walk(tree) if isinstance(node, ast.Call)
             and isinstance(node.func, ast.Name) and node.func.id == 'Node']
    assert len(calls) == 1
    return calls[0]


def _keywords(call: ast.Call) -> Dict[str, ast.AST]:
    return {keyword.arg: keyword.value for keyword in call.keywords}


def _launch_configurations(node: ast.AST) -> List[str]:
    """Names of the LaunchConfiguration('...') substitutions inside ``node``."""
    return [call.args[0].value for call in ast.walk(node) if isinstance(call, ast.Call)
            and isinstance(call.func, ast.Name) and call.func.id == 'LaunchConfiguration'
            and isinstance(call.args[0], ast.Constant)]


def _xml() -> ElementTree.Element:
    return ElementTree.parse(LAUNCH / 'motion_model.launch.xml').getroot()


def test_python_launch_declares_the_documented_arguments():
    tree = _python_launch()
    arguments = _python_arguments(tree)
    assert set(arguments) == set(ARGUMENTS)
    for name, default in ARGUMENTS.items():
        if default is not None:
            assert arguments[name] == default, name
    # the default parameter file: <share of this package>/config/odometry.yaml
    default = ast.unparse(arguments['params_file'])
    assert default == ("PathJoinSubstitution([FindPackageShare(PACKAGE), 'config', "
                       "'odometry.yaml'])"), default
    assert _constant(tree, 'PACKAGE').value == PACKAGE
    # every declared argument is turned into a DeclareLaunchArgument
    assert 'DeclareLaunchArgument(name, default_value=default, description=description)' in \
        ast.unparse(tree)


def test_python_launch_starts_the_installed_executable_with_every_argument(setup_kwargs):
    tree = _python_launch()
    keywords = _keywords(_node_call(tree))
    assert ast.unparse(keywords['package']) == 'PACKAGE'
    executable = keywords['executable'].value
    scripts = setup_kwargs['entry_points']['console_scripts']
    assert any(line.split('=')[0].strip() == executable for line in scripts), scripts
    assert _launch_configurations(keywords['name']) == ['node_name']
    assert _launch_configurations(keywords['namespace']) == ['namespace']
    assert _launch_configurations(keywords['ros_arguments']) == ['log_level']
    assert '--log-level' in ast.unparse(keywords['ros_arguments'])
    parameters = keywords['parameters']
    assert _launch_configurations(parameters) == ['params_file', 'use_sim_time', 'autostart']
    for name in ('use_sim_time', 'autostart'):  # typed, not strings
        typed = f"'{name}': ParameterValue(LaunchConfiguration('{name}'), value_type=bool)"
        assert typed in ast.unparse(parameters), name
    remapped = [tuple(pair.elts) for pair in _constant(tree, 'REMAPPED_TOPICS').elts]
    assert {a.value: b.value for a, b in remapped} == TOPIC_ARGUMENTS
    assert 'LaunchConfiguration(argument)' in ast.unparse(keywords['remappings'])
    # everything used is declared
    assert set(_launch_configurations(tree)) <= set(ARGUMENTS)


def test_xml_launch_is_the_same_launch(setup_kwargs):
    root = _xml()
    assert root.tag == 'launch'
    arguments = {arg.get('name'): arg.get('default') for arg in root.findall('arg')}
    assert set(arguments) == set(ARGUMENTS)
    assert all(arg.get('description') for arg in root.findall('arg'))
    for name, default in ARGUMENTS.items():
        if default is not None:
            assert arguments[name] == default, name
    assert arguments['params_file'] == f'$(find-pkg-share {PACKAGE})/config/odometry.yaml'
    python_arguments = _python_arguments(_python_launch())
    for name, default in arguments.items():  # the same defaults in both files
        if name != 'params_file':
            assert python_arguments[name] == default, name

    (node,) = root.findall('node')
    assert node.get('pkg') == PACKAGE
    scripts = setup_kwargs['entry_points']['console_scripts']
    assert any(line.split('=')[0].strip() == node.get('exec') for line in scripts)
    assert node.get('name') == '$(var node_name)'
    assert node.get('namespace') == '$(var namespace)'
    assert node.get('ros_args') == '--log-level $(var log_level)'
    params = node.findall('param')
    assert [p.get('from') for p in params if p.get('from')] == ['$(var params_file)']
    assert {p.get('name'): p.get('value') for p in params if p.get('name')} == {
        'use_sim_time': '$(var use_sim_time)', 'autostart': '$(var autostart)'}
    assert {r.get('from'): r.get('to') for r in node.findall('remap')} == {
        topic: f'$(var {argument})' for topic, argument in TOPIC_ARGUMENTS.items()}
    used = set(re.findall(r'\$\(var (\w+)\)', (LAUNCH / 'motion_model.launch.xml').read_text()))
    assert used == set(ARGUMENTS)


def test_setup_installs_the_launch_files_and_the_default_parameters(setup_kwargs):
    installed: Dict[str, List[str]] = {}
    for target, files in setup_kwargs['data_files']:
        installed.setdefault(target, []).extend(files)
    launch_dir = f'share/{PACKAGE}/launch'
    assert sorted(installed[launch_dir]) == ['launch/motion_model.launch.py',
                                             'launch/motion_model.launch.xml']
    assert 'config/odometry.yaml' in installed[f'share/{PACKAGE}/config']
    assert (REPO / 'config' / 'odometry.yaml').is_file()
    assert 'package.xml' in installed[f'share/{PACKAGE}']


def test_package_xml_declares_the_launch_and_lifecycle_dependencies():
    root = ElementTree.parse(REPO / 'package.xml').getroot()
    depends = {element.text for element in root.findall('exec_depend')}
    assert {'launch', 'launch_ros', 'lifecycle_msgs', 'diagnostic_msgs'} <= depends
    assert root.find('name').text == PACKAGE


def test_readme_documents_the_launch_arguments():
    readme = (REPO / 'README.md').read_text()
    assert 'ros2 launch motion_model_ros motion_model.launch.py' in readme
    assert 'motion_model.launch.xml' in readme
    for name in ARGUMENTS:
        assert f'`{name}`' in readme, name
