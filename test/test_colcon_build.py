"""
``colcon build`` of a copy of the repository, and the installed node starts and stops.

The sources are copied to a temporary directory first (no build, install or log folders appear
in the work tree): the files git knows, tracked or new but not ignored, so neither outputs like
``demo_output/`` nor a virtual environment are copied. The installed executable runs with the
installed package only (not the repository) on its Python path and the installed parameter
file. colcon comes with the ``test`` extra (``colcon-common-extensions``).
"""

import os
from pathlib import Path
import shutil
import signal
import subprocess
import sys
import time
from typing import List

import pytest
from ros_harness import NodeProcess, REPO, RosClient

pytestmark = [pytest.mark.ros, pytest.mark.slow]

PACKAGE = 'motion_model_ros'


def source_files(root: Path) -> List[str]:
    """Return the files of the package's sources under ``root``, relative: what git knows."""
    listed = subprocess.run(
        ['git', 'ls-files', '-z', '--cached', '--others', '--exclude-standard'],
        cwd=root, capture_output=True, check=True).stdout.decode()
    return sorted(name for name in listed.split('\0') if name and (root / name).is_file())


def copy_sources(root: Path, target: Path) -> int:
    """Copy :func:`source_files` of ``root`` to ``target``; return the bytes copied."""
    size = 0
    for name in source_files(root):
        (target / name).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(root / name, target / name)
        size += (target / name).stat().st_size
    return size


def _tool_path() -> str:
    # colcon and the Python it builds with come from the interpreter's environment
    return os.pathsep.join([str(Path(sys.executable).parent), os.environ.get('PATH', '')])


def test_the_copy_is_the_sources_only():
    files = source_files(REPO)
    assert {'setup.py', 'package.xml', 'resource/motion_model_ros',
            'motion_model_ros/ros/node.py', 'motion_model_ros/py.typed'} <= set(files)
    ignored = ('.git/', '.venv/', 'build/', 'install/', 'log/', 'demo_output/')
    assert not [name for name in files if name.startswith(ignored) or '__pycache__' in name]


def test_colcon_build_installs_a_working_node(tmp_path):
    source = tmp_path / 'src' / PACKAGE
    copied = copy_sources(REPO, source)
    assert copied < 20e6, f'{copied} bytes copied: more than the sources'
    build, install = tmp_path / 'build', tmp_path / 'install'
    env = dict(os.environ, PATH=_tool_path())
    result = subprocess.run(
        ['colcon', 'build', '--base-paths', str(tmp_path / 'src'), '--build-base', str(build),
         '--install-base', str(install), '--event-handlers', 'console_direct-'],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr

    prefix = install / PACKAGE  # colcon's default isolated layout
    executable = prefix / 'lib' / PACKAGE / 'motion_model_node'
    assert executable.is_file() and os.access(executable, os.X_OK)
    assert (prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' / PACKAGE).is_file()
    configs = sorted(p.name for p in (prefix / 'share' / PACKAGE / 'config').glob('*.yaml'))
    assert {'motion_model.yaml', 'odometry.yaml', 'velocity.yaml'} <= set(configs)
    assert (prefix / 'share' / PACKAGE / 'config' / 'fastdds_single_host.xml').is_file()
    (site,) = (prefix / 'lib').glob('python3*/site-packages')

    # the installed package, not the repository, is what runs
    probe = subprocess.run(
        [sys.executable, '-c', 'import motion_model_ros.ros.node as n; print(n.__file__)'],
        cwd=tmp_path, env=dict(env, PYTHONPATH=str(site)), capture_output=True, text=True)
    assert probe.returncode == 0, probe.stderr
    assert probe.stdout.strip().startswith(str(site))

    node = NodeProcess(
        command=[str(executable)], namespace='/colcon', cwd=str(tmp_path),
        pythonpath=[str(site)], env=dict(env, AMENT_PREFIX_PATH=str(prefix)),
        extra_args=['--params-file', str(prefix / 'share' / PACKAGE / 'config' /
                                         'motion_model.yaml')])
    client = None
    try:
        node.start()
        client = RosClient('/colcon')
        deadline = time.monotonic() + 20.0
        while '/colcon/motion_model' not in client.node_names():
            assert time.monotonic() < deadline, node.output
            assert node.alive(), node.output
            time.sleep(0.1)
        client.wait_for_node()
        assert client.get_parameters('model', 'num_particles') == ['odometry', 2000]
    finally:
        if client is not None:
            client.close()
        code = node.stop(signal.SIGINT)
        output = node.output
        node.close()
    assert code == 0, output
    assert 'Traceback' not in output, output
