"""Type checking: ``mypy --strict`` passes on the layers that carry the book (core, engine)."""

from pathlib import Path
import shutil
import subprocess
import sys

import pytest

ROOT = Path(__file__).resolve().parents[1]
STRICT = ('motion_model_ros/core', 'motion_model_ros/engine')

pytestmark = pytest.mark.linter


def _mypy():
    try:
        import mypy  # noqa: F401
    except ImportError:
        if shutil.which('mypy') is None:
            pytest.fail('mypy is not installed: install the test extra (pip install -e .[test])')
    return [sys.executable, '-m', 'mypy']


def test_mypy_strict_core_and_engine(tmp_path):
    result = subprocess.run([*_mypy(), '--strict', '--cache-dir', str(tmp_path / 'cache'),
                             *STRICT], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stdout + result.stderr


def test_mypy_sees_a_type_error(tmp_path):
    """Not vacuous: the same command fails on a wrongly typed module."""
    bad = tmp_path / 'bad.py'
    bad.write_text('def half(x: float) -> float:\n    return x / 2\n\n\nhalf("one")\n')
    result = subprocess.run([*_mypy(), '--strict', '--cache-dir', str(tmp_path / 'cache'),
                             str(bad)], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert result.returncode != 0 and 'arg-type' in result.stdout
