"""
The ``motion_model_figures`` command: it writes PNGs, and bad input fails clearly.

matplotlib is a test dependency: it is imported directly (no importorskip), so a missing
matplotlib fails this file instead of silently skipping it.
"""

import os
import subprocess
import sys

import matplotlib
import numpy as np
import pytest

from motion_model_ros import figures

from .common import check_png, REPO, write_odometry_bag

matplotlib.use('Agg')


def test_command_renders_every_figure(tmp_path, odometry_bag, capsys):
    """All figures, small sample counts and grids: valid, non-blank PNG files, paths printed."""
    out = tmp_path / 'figures'
    rc = figures.main([str(out), '--samples', '100', '--grid', '40', '--bag',
                       str(odometry_bag)])
    printed = capsys.readouterr().out.split()
    assert rc == 0
    assert sorted(printed) == sorted(str(out / name) for name in figures.FIGURE_FILES.values())
    for name in figures.FIGURE_FILES.values():
        check_png(out / name)


def test_only_and_no_bag(tmp_path):
    """--only renders just those; without --bag the bag figure is skipped, not an error."""
    out = tmp_path / 'only'
    assert figures.main([str(out), '--only', 'noise', '--samples', '10']) == 0
    assert sorted(p.name for p in out.iterdir()) == [figures.FIGURE_FILES['noise']]
    written = figures.render_figures(tmp_path / 'all', only=['path'], samples=20)
    assert [p.name for p in written] == [figures.FIGURE_FILES['path']]


@pytest.mark.parametrize('arguments, message', [
    (['--bag', 'DOES_NOT_EXIST'], 'does not exist'),
    (['--bag', 'EMPTY_DIR'], 'is not a rosbag2 directory (no metadata.yaml)'),
    (['--bag', 'NO_ODOM_BAG'], 'odometry topic /odom not in the bag'),
    (['--only', 'bag'], '--only bag needs --bag'),
])
def test_bad_bag_fails_clearly(tmp_path, capsys, arguments, message):
    """A bad --bag exits non-zero with a message naming the problem, before drawing anything."""
    (tmp_path / 'EMPTY_DIR').mkdir()
    if 'NO_ODOM_BAG' in arguments:
        write_odometry_bag(tmp_path / 'NO_ODOM_BAG', np.zeros((3, 3)), topic='/wheel_odom')
    arguments = [str(tmp_path / a) if a.isupper() else a for a in arguments]
    out = tmp_path / 'out'
    try:
        rc = figures.main([str(out)] + arguments)
    except SystemExit as error:  # argparse usage errors
        rc = error.code
    assert rc != 0
    error = capsys.readouterr().err
    assert message in error and 'motion_model_figures' in error
    assert not out.exists() or not any(out.iterdir())


def test_bad_bag_exit_code_of_the_command(tmp_path):
    """The module run as a program (what the console script runs) exits with status 2."""
    result = subprocess.run(
        [sys.executable, '-m', 'motion_model_ros.figures', str(tmp_path / 'out'), '--bag',
         str(tmp_path / 'missing_bag')], capture_output=True, text=True, cwd=REPO,
        env=dict(os.environ, PYTHONPATH=str(REPO)), timeout=60)
    assert result.returncode == 2
    assert "missing_bag' does not exist" in result.stderr


def test_without_matplotlib_the_module_imports_and_the_command_explains(tmp_path):
    """Without matplotlib the grids still work and drawing fails with the install hint."""
    script = (
        'import sys; sys.modules["matplotlib"] = None\n'
        'from motion_model_ros import figures\n'
        'u, x0, dt = figures.model_control("velocity")\n'
        'xs, ys, d = figures.density_grid_xy("velocity", [0.01] * 6, u, x0, (-1, 2, -1, 2),'
        ' 10, dt=dt)\n'
        'assert d.shape == (10, 10)\n'
        f'sys.exit(figures.main([{str(tmp_path / "out")!r}, "--only", "noise"]))\n')
    result = subprocess.run([sys.executable, '-c', script], capture_output=True, text=True,
                            cwd=REPO, env=dict(os.environ, PYTHONPATH=str(REPO)), timeout=60)
    assert result.returncode == 1, result.stderr
    assert 'pip install motion_model_ros[figures]' in result.stderr
    assert 'Traceback' not in result.stderr
