"""Lint: ``ruff check`` with the repository's ``ruff.toml`` passes on the whole package."""

from pathlib import Path
import shutil
import subprocess
import sys

import pytest

ROOT = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.linter


def _ruff():
    try:
        import ruff  # noqa: F401
        return [sys.executable, '-m', 'ruff']
    except ImportError:
        if shutil.which('ruff') is None:
            pytest.fail('ruff is not installed: install the test extra (pip install -e .[test])')
        return ['ruff']


def test_ruff_passes_on_the_package():
    assert (ROOT / 'ruff.toml').is_file()
    result = subprocess.run([*_ruff(), 'check', '--no-cache', 'motion_model_ros'], cwd=ROOT,
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr


def test_ruff_sees_a_problem(tmp_path):
    """Not vacuous: the configuration reports a mutable default argument (bugbear)."""
    bad = tmp_path / 'bad.py'
    bad.write_text('def f(items=[]):\n    return items\n')
    result = subprocess.run([*_ruff(), 'check', '--no-cache', '--config',
                             str(ROOT / 'ruff.toml'), str(bad)], cwd=ROOT,
                            capture_output=True, text=True, timeout=300)
    assert result.returncode != 0 and 'B006' in result.stdout
