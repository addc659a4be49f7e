"""
The layers import only downwards: ``core`` numpy and the standard library, ``engine`` also core.

Checked twice: statically (every import statement of every module of the layer, so a rarely
run branch cannot hide one) and at run time (what importing the layer loads, in a fresh
interpreter).
"""

import ast
import os
from pathlib import Path
import subprocess
import sys

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGE = REPO / 'motion_model_ros'
#: layer -> (third-party packages it may import, package folders it may import)
ALLOWED = {'core': ({'numpy'}, {'core'}), 'engine': ({'numpy'}, {'core', 'engine'})}


def _imports(source: str, package: list):
    """Yield ``(absolute module name, line)`` of every import in ``source`` of ``package``."""
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, node.lineno
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[:len(package) - node.level + 1]
                yield '.'.join(base + ([node.module] if node.module else [])), node.lineno
            else:
                yield node.module, node.lineno


def _violations(source: str, layer: str) -> list:
    third_party, folders = ALLOWED[layer]
    bad = []
    for module, line in _imports(source, ['motion_model_ros', layer]):
        parts = module.split('.')
        if parts[0] == 'motion_model_ros':
            ok = len(parts) > 1 and parts[1] in folders
        else:
            ok = parts[0] in sys.stdlib_module_names or parts[0] in third_party
        if not ok:
            bad.append((line, module))
    return bad


@pytest.mark.parametrize('layer', sorted(ALLOWED))
def test_layer_imports_only_numpy_stdlib_and_lower_layers(layer):
    files = sorted((PACKAGE / layer).glob('*.py'))
    assert len(files) >= 4
    bad = [(path.name, line, module) for path in files
           for line, module in _violations(path.read_text(), layer)]
    assert not bad, bad


def test_the_static_check_sees_upward_and_foreign_imports():
    source = ('from ..ros import node\nimport rclpy\nfrom . import angles\n'
              'import numpy.typing\nfrom ..engine import gates\n')
    assert _violations(source, 'core') == [(1, 'motion_model_ros.ros'), (2, 'rclpy'),
                                           (5, 'motion_model_ros.engine')]
    assert _violations(source, 'engine') == [(1, 'motion_model_ros.ros'), (2, 'rclpy')]


CHECK = """
import importlib, sys
before = set(sys.modules)
importlib.import_module({module!r})
loaded = {{name.split('.')[0] for name in set(sys.modules) - before}}
# numpy's compiled parts register Cython's runtime modules: part of numpy
loaded = {{name for name in loaded
          if name != 'cython_runtime' and not name.startswith('_cython_')}}
foreign = sorted(loaded - set(sys.stdlib_module_names) - {{'numpy', 'motion_model_ros'}})
assert not foreign, foreign
print('ok')
"""


@pytest.mark.parametrize('module', ['motion_model_ros', 'motion_model_ros.core',
                                    'motion_model_ros.core.reference',
                                    'motion_model_ros.engine', 'motion_model_ros.params',
                                    'motion_model_ros.ros.handling'])
def test_importing_loads_nothing_but_numpy_and_the_stdlib(module):
    environment = dict(os.environ)
    environment['PYTHONPATH'] = os.pathsep.join(
        [str(REPO)] + [p for p in environment.get('PYTHONPATH', '').split(os.pathsep) if p])
    result = subprocess.run([sys.executable, '-c', CHECK.format(module=module)], cwd=REPO,
                            env=environment, capture_output=True, text=True, timeout=60)
    assert result.returncode == 0 and result.stdout.strip() == 'ok', result.stderr


def test_the_run_time_check_sees_rclpy():
    """The check is not vacuous: importing rclpy in the same way is detected (if installed)."""
    probe = subprocess.run([sys.executable, '-c', 'import rclpy'], capture_output=True)
    if probe.returncode != 0:
        pytest.skip('rclpy is not installed here, so the check cannot be exercised')
    result = subprocess.run([sys.executable, '-c', CHECK.format(module='rclpy')], cwd=REPO,
                            capture_output=True, text=True, timeout=60)
    assert result.returncode != 0 and 'rclpy' in result.stderr
