"""Core modules import without rclpy (each in a fresh interpreter)."""

import os
import subprocess
import sys

import pytest

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CORE_MODULES = [
    'motion_model_ros',
    'motion_model_ros.alphas',
    'motion_model_ros.angles',
    'motion_model_ros.noise',
    'motion_model_ros.odometry_model',
    'motion_model_ros.particles',
    'motion_model_ros.prediction',
    'motion_model_ros.velocity_model',
    'motion_model_ros._particle_arrays',
]

CHECK = """
import importlib, sys
importlib.import_module({module!r})
ros = sorted(name for name in sys.modules
             if name.split('.')[0] in ('rclpy', 'rosidl_runtime_py', 'rcl_interfaces'))
assert not ros, ros
print('ok')
"""


@pytest.mark.parametrize('module', CORE_MODULES)
def test_core_module_imports_without_rclpy(module):
    environment = dict(os.environ)
    environment['PYTHONPATH'] = os.pathsep.join(
        [REPO] + [p for p in environment.get('PYTHONPATH', '').split(os.pathsep) if p])
    result = subprocess.run([sys.executable, '-c', CHECK.format(module=module)], cwd=REPO,
                            env=environment, capture_output=True, text=True, timeout=60)
    assert result.returncode == 0 and result.stdout.strip() == 'ok', result.stderr


def test_rclpy_would_be_seen():
    """The check is not vacuous: importing rclpy in the same way is detected (if installed)."""
    probe = subprocess.run([sys.executable, '-c', 'import rclpy'], capture_output=True)
    if probe.returncode != 0:
        pytest.skip('rclpy is not installed here, so the check cannot be exercised')
    result = subprocess.run([sys.executable, '-c', CHECK.format(module='rclpy')], cwd=REPO,
                            capture_output=True, text=True, timeout=60)
    assert result.returncode != 0 and 'rclpy' in result.stderr
