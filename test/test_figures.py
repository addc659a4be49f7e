"""
Figures (issue 6): the command writes PNGs, its density grids are normalised, bad bags fail.

matplotlib is a test dependency: it is imported directly (no importorskip), so a missing
matplotlib fails this file instead of silently skipping it.
"""

import math
import os
from pathlib import Path
import subprocess
import sys

import matplotlib
from matplotlib import image as mpimg
import numpy as np
from PIL import Image
import pytest
from rosbags.rosbag2 import Writer
from rosbags.typesys import get_typestore, Stores
import yaml

from motion_model_ros import figures
from motion_model_ros.core.velocity_model import sample_motion_model_velocity

matplotlib.use('Agg')

REPO = Path(__file__).resolve().parent.parent
CONFIG = REPO / 'config'
PNG_SIGNATURE = b'\x89PNG\r\n\x1a\n'
MODEL_SETTINGS = [(model, setting) for model in ('velocity', 'odometry')
                  for setting in figures.SETTINGS]
SETTING_IDS = [f'{model}_{setting}' for model, setting in MODEL_SETTINGS]


def _write_odometry_bag(path: Path, poses: np.ndarray, period_ns: int = 50_000_000,
                        topic: str = '/odom') -> Path:
    """Write a tiny rosbag2 with nav_msgs/Odometry ``poses`` (K, 3) on ``topic``."""
    store = get_typestore(Stores.ROS2_JAZZY)
    types = store.types
    odometry_type = 'nav_msgs/msg/Odometry'
    start_ns = 1_700_000_000_000_000_000
    with Writer(path, version=Writer.VERSION_LATEST) as bag:
        connection = bag.add_connection(topic, odometry_type, typestore=store)
        for index, (x, y, yaw) in enumerate(poses):
            stamp = start_ns + index * period_ns
            message = types[odometry_type](
                header=types['std_msgs/msg/Header'](
                    stamp=types['builtin_interfaces/msg/Time'](
                        sec=stamp // 1_000_000_000, nanosec=stamp % 1_000_000_000),
                    frame_id='odom'),
                child_frame_id='base_link',
                pose=types['geometry_msgs/msg/PoseWithCovariance'](
                    pose=types['geometry_msgs/msg/Pose'](
                        position=types['geometry_msgs/msg/Point'](x=float(x), y=float(y),
                                                                  z=0.0),
                        orientation=types['geometry_msgs/msg/Quaternion'](
                            x=0.0, y=0.0, z=math.sin(0.5 * yaw), w=math.cos(0.5 * yaw))),
                    covariance=np.zeros(36)),
                twist=types['geometry_msgs/msg/TwistWithCovariance'](
                    twist=types['geometry_msgs/msg/Twist'](
                        linear=types['geometry_msgs/msg/Vector3'](x=0.0, y=0.0, z=0.0),
                        angular=types['geometry_msgs/msg/Vector3'](x=0.0, y=0.0, z=0.0)),
                    covariance=np.zeros(36)))
            bag.write(connection, stamp, bytes(store.serialize_cdr(message, odometry_type)))
    return path


@pytest.fixture(scope='module')
def odometry_bag(tmp_path_factory) -> Path:
    """Return a short bag with /odom: the package's sample bag, or a tiny hand-made one."""
    path = tmp_path_factory.mktemp('bag') / 'sample'
    try:
        from motion_model_ros.bags.sample_bag import write_sample_bag
    except ImportError:  # the sample-bag generator is not there: drive a square by hand
        return _write_odometry_bag(path, figures.path_odometry(legs=((2.0, math.pi / 2),) * 4,
                                                               step=0.05))
    write_sample_bag(path, duration=20.0)
    return path


def _check_png(path: Path, min_size=(300, 150)) -> None:
    """Check for a valid PNG that PIL and matplotlib read back, non-trivial and not blank."""
    assert path.read_bytes()[:8] == PNG_SIGNATURE, path
    with Image.open(path) as image:
        image.verify()
    with Image.open(path) as image:
        assert image.format == 'PNG'
        assert image.size[0] >= min_size[0] and image.size[1] >= min_size[1], image.size
    pixels = mpimg.imread(path)
    assert pixels.ndim == 3 and pixels.shape[0] >= min_size[1]
    assert float(np.std(pixels[..., :3])) > 0.02, f'{path} looks blank'
    assert path.stat().st_size < 300_000, f'{path} is {path.stat().st_size} bytes'


def test_command_renders_every_figure(tmp_path, odometry_bag, capsys):
    """All figures, small sample counts and grids: valid, non-blank PNG files, paths printed."""
    out = tmp_path / 'figures'
    rc = figures.main([str(out), '--samples', '100', '--grid', '40', '--bag',
                       str(odometry_bag)])
    printed = capsys.readouterr().out.split()
    assert rc == 0
    assert sorted(printed) == sorted(str(out / name) for name in figures.FIGURE_FILES.values())
    for name in figures.FIGURE_FILES.values():
        _check_png(out / name)


def test_only_and_no_bag(tmp_path):
    """--only renders just those; without --bag the bag figure is skipped, not an error."""
    out = tmp_path / 'only'
    assert figures.main([str(out), '--only', 'noise', '--samples', '10']) == 0
    assert sorted(p.name for p in out.iterdir()) == [figures.FIGURE_FILES['noise']]
    written = figures.render_figures(tmp_path / 'all', only=['path'], samples=20)
    assert [p.name for p in written] == [figures.FIGURE_FILES['path']]


@pytest.mark.parametrize('arguments, message', [
    (['--bag', 'DOES_NOT_EXIST'], 'does not exist'),
    (['--bag', 'EMPTY_DIR'], 'cannot read bag'),
    (['--bag', 'NO_ODOM_BAG'], 'has no topic /odom'),
    (['--only', 'bag'], '--only bag needs --bag'),
])
def test_bad_bag_fails_clearly(tmp_path, capsys, arguments, message):
    """A bad --bag exits non-zero with a message naming the problem, before drawing anything."""
    (tmp_path / 'EMPTY_DIR').mkdir()
    if 'NO_ODOM_BAG' in arguments:
        _write_odometry_bag(tmp_path / 'NO_ODOM_BAG', np.zeros((3, 3)), topic='/wheel_odom')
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
    assert 'missing_bag does not exist' in result.stderr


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


# --- parameter files ---------------------------------------------------------------------------

@pytest.mark.parametrize('path', sorted(CONFIG.glob('figure_*.yaml')), ids=lambda p: p.name)
def test_parameter_files_are_node_parameter_files(path):
    """``/**: ros__parameters:`` with ``model`` and ``<model>: alpha1..`` as float parameters."""
    document = yaml.safe_load(path.read_text())
    assert list(document) == ['/**']
    parameters = document['/**']['ros__parameters']
    model = parameters['model']
    assert model in ('velocity', 'odometry')
    count = 6 if model == 'velocity' else 4
    alphas = parameters[model]
    assert sorted(alphas) == [f'alpha{i}' for i in range(1, count + 1)]
    # a double parameter rejects an integer literal: every alpha must be written as a float
    assert all(isinstance(value, float) and value >= 0.0 for value in alphas.values())
    noise = figures.load_figure_noise(path.stem[len('figure_'):], CONFIG)
    assert noise.model == model
    assert noise.alphas.as_tuple() == tuple(alphas[f'alpha{i}'] for i in range(1, count + 1))


def test_every_figure_has_its_parameter_file():
    """The model figures' settings a, b, c, the path and the bag figure: one file each."""
    names = {p.stem for p in CONFIG.glob('figure_*.yaml')}
    assert names == {f'figure_{m}_{s}' for m, s in MODEL_SETTINGS} | {'figure_path',
                                                                      'figure_bag'}


def test_settings_follow_the_book():
    """(b): small angular, large translational error; (c): the opposite (vs. the moderate a)."""
    def alphas(name):
        return figures.load_figure_noise(name, CONFIG).alphas

    a, b, c = (alphas(f'velocity_{s}') for s in 'abc')
    assert b.alpha1 > a.alpha1 and b.alpha2 > a.alpha2  # translational (v) error
    assert b.alpha3 < a.alpha3 and b.alpha4 < a.alpha4  # angular (omega) error
    assert c.alpha1 < a.alpha1 and c.alpha3 > a.alpha3 and c.alpha4 > a.alpha4
    a, b, c = (alphas(f'odometry_{s}') for s in 'abc')
    assert b.alpha3 > a.alpha3 and b.alpha1 < a.alpha1  # translation noise up, rotation down
    assert c.alpha1 > a.alpha1 and c.alpha2 > a.alpha2 and c.alpha3 < a.alpha3


def test_the_node_reads_the_same_noise():
    """The node's own parameter conversion turns each figure file into the figure's alphas."""
    try:
        from motion_model_ros.params import config_from_parameters
    except ImportError:  # written concurrently with this file
        pytest.skip('motion_model_ros.params (the node parameters) is not available')
    for path in sorted(CONFIG.glob('figure_*.yaml')):
        noise = figures.load_figure_noise(path.stem[len('figure_'):], CONFIG)
        config = config_from_parameters(figures.load_parameters(path))
        assert config.model == noise.model
        assert config.sampler_alphas == noise.alphas, path.name


def test_load_parameters_reads_dotted_and_nested_names(tmp_path):
    """Nested mappings and dotted keys both give the node's dotted parameter names."""
    path = tmp_path / 'p.yaml'
    path.write_text('/**:\n  ros__parameters:\n    model: odometry\n'
                    '    odometry.alpha1: 0.1\n    odometry:\n      alpha2: 0.2\n')
    assert figures.load_parameters(path) == {'model': 'odometry', 'odometry.alpha1': 0.1,
                                             'odometry.alpha2': 0.2}
    path.write_text('/**:\n  parameters: {}\n')
    with pytest.raises(figures.FiguresError, match='ros__parameters'):
        figures.load_parameters(path)


# --- density grids -----------------------------------------------------------------------------

def _figure_extent(model):
    """Return the axes limits of the model's figure (shared by its three settings)."""
    noises = [figures.load_figure_noise(f'{model}_{s}', CONFIG) for s in figures.SETTINGS]
    return figures.model_extent(model, noises)


def _outside_fraction_upper(samples: np.ndarray, extent) -> float:
    """
    Return an upper bound on the probability mass outside ``extent``, from samples.

    ``k`` of ``M`` samples outside: ``(k + 3 sqrt(k + 1) + 3) / M`` is above the true
    fraction except with a probability below ~1e-3 (a Poisson bound: 3 standard deviations,
    and the rule of three at ``k = 0``).
    """
    inside = ((samples[:, 0] >= extent[0]) & (samples[:, 0] <= extent[1])
              & (samples[:, 1] >= extent[2]) & (samples[:, 1] <= extent[3]))
    outside = int(np.count_nonzero(~inside))
    return (outside + 3.0 * math.sqrt(outside + 1.0) + 3.0) / samples.shape[0]


@pytest.mark.parametrize('model, setting', MODEL_SETTINGS, ids=SETTING_IDS)
@pytest.mark.parametrize('grid', [40, 100])
def test_plotted_density_grid_integrates_to_one(model, setting, grid):
    """
    The grids the figures plot hold probability 1, up to discretisation and uncovered mass.

    Tolerance: the midpoint rule's error on a cell of size ``h`` is ``O(h^2)`` for a smooth
    density, so halving the cells removes ~3/4 of it: ``|I_N - I_2N|`` estimates the error of
    ``I_N`` to within a factor ~4/3; twice it is the discretisation allowance. The heading
    sum contributes ~1e-8 (see :func:`figures.heading_grid`), hence the 1e-6 floor. Mass the
    grid misses (outside the axes) may only lower the integral: bounded from 50000 samples.
    """
    noise = figures.load_figure_noise(f'{model}_{setting}', CONFIG)
    u_t, x_prev, dt = figures.model_control(model)
    extent = _figure_extent(model)
    coarse = figures.grid_mass(*figures.density_grid_xy(model, noise.alphas, u_t, x_prev,
                                                        extent, grid, dt=dt))
    fine = figures.grid_mass(*figures.density_grid_xy(model, noise.alphas, u_t, x_prev,
                                                      extent, 2 * grid, dt=dt))
    samples = figures.sample_model(model, noise.alphas, 50_000, np.random.default_rng(7))
    outside = _outside_fraction_upper(samples, extent)
    assert outside < 2e-3, 'the figure axes do not cover the mass'
    discretisation = 2.0 * abs(coarse - fine) + 1e-6
    assert 1.0 - outside - discretisation <= coarse <= 1.0 + discretisation, (
        f'integral {coarse:.6f} (2N: {fine:.6f}), allowance {discretisation:.2e}, '
        f'uncovered <= {outside:.2e}')


@pytest.mark.parametrize('dt', [0.5, 2.0])
def test_velocity_density_grid_integrates_to_one_for_any_dt(dt):
    """
    The same path driven in ``dt`` s (``u = u_figure / dt``): still a normalised density.

    Fails while ``velocity_jacobian`` returns ``dt^3 |v| S^2 / 2``: the Jacobian of
    ``(v, omega, gamma) -> (x, y, theta)`` is ``dt^4 |v| S^2 / 2`` (``d theta / d gamma =
    dt``), so ``jacobian=True`` gives a density that integrates to ``dt``, not 1.
    """
    noise = figures.load_figure_noise('velocity_a', CONFIG)
    u_figure, x_prev, dt_figure = figures.model_control('velocity')
    u_t = u_figure * dt_figure / dt
    samples = sample_motion_model_velocity(u_t, np.tile(x_prev, (50_000, 1)), dt, noise.alphas,
                                           np.random.default_rng(8))
    extent = figures.mass_extent(samples[:, :2], margin=0.2)
    coarse = figures.grid_mass(*figures.density_grid_xy('velocity', noise.alphas, u_t, x_prev,
                                                        extent, 60, dt=dt))
    fine = figures.grid_mass(*figures.density_grid_xy('velocity', noise.alphas, u_t, x_prev,
                                                      extent, 120, dt=dt))
    discretisation = 2.0 * abs(coarse - fine) + 1e-6
    assert abs(fine - 1.0) <= discretisation + 2e-3, (
        f'dt = {dt} s: the density over poses integrates to {fine:.6f}')


@pytest.mark.parametrize('model, setting', MODEL_SETTINGS, ids=SETTING_IDS)
def test_density_grid_matches_the_samplers_histogram(model, setting):
    """
    Sampler and density agree: the grid's cell masses vs. a histogram of 20000 samples.

    On 25 x 25 bins (each 4 x 4 grid cells), the total variation between the normalised grid
    masses ``p`` and the sample frequencies has expectation ``sum_i sqrt(p_i (1 - p_i) /
    (2 pi M))`` for ``M`` samples (mean absolute deviation of a binomial); the test allows 1.5
    times that plus 0.01 for the grid's discretisation (measured below 0.005 at this size).
    """
    noise = figures.load_figure_noise(f'{model}_{setting}', CONFIG)
    u_t, x_prev, dt = figures.model_control(model)
    extent = _figure_extent(model)
    bins, count = 25, 20_000
    _, _, density = figures.density_grid_xy(model, noise.alphas, u_t, x_prev, extent,
                                            4 * bins, dt=dt)
    expected = density.reshape(bins, 4, bins, 4).sum(axis=(1, 3))
    expected /= expected.sum()
    samples = figures.sample_model(model, noise.alphas, count, np.random.default_rng(9))
    observed, _, _ = np.histogram2d(samples[:, 1], samples[:, 0], bins=bins,
                                    range=[extent[2:], extent[:2]])
    observed /= count
    distance = 0.5 * np.abs(expected - observed).sum()
    noise_level = np.sum(np.sqrt(expected * (1.0 - expected) / (2.0 * math.pi * count)))
    assert distance <= 1.5 * noise_level + 0.01, (distance, noise_level)


def test_heading_grid_resolves_the_heading():
    """Four times as many heading slices change the plotted grid by less than 1e-6."""
    for model, setting in MODEL_SETTINGS:
        noise = figures.load_figure_noise(f'{model}_{setting}', CONFIG)
        u_t, x_prev, dt = figures.model_control(model)
        sigma = figures.heading_std(model, noise.alphas, u_t, dt)
        count = figures.heading_grid(sigma).size
        assert 2.0 * math.pi / count <= sigma  # step at most one standard deviation
        extent = _figure_extent(model)
        _, _, default = figures.density_grid_xy(model, noise.alphas, u_t, x_prev, extent, 30,
                                                dt=dt)
        _, _, fine = figures.density_grid_xy(model, noise.alphas, u_t, x_prev, extent, 30,
                                             dt=dt, headings=4 * count)
        np.testing.assert_allclose(default, fine, rtol=0.0, atol=1e-6 * default.max())


def test_density_grid_api():
    """Shapes ``(nx,)``, ``(ny,)``, ``(ny, nx)`` (row = y); cell centres; zero heading noise."""
    u_t, x_prev, dt = figures.model_control('odometry')
    alphas = figures.load_figure_noise('odometry_a', CONFIG).alphas
    xs, ys, density = figures.density_grid_xy('odometry', alphas, u_t, x_prev,
                                              (0.0, 2.0, -1.0, 2.0), (8, 12))
    assert xs.shape == (8,) and ys.shape == (12,) and density.shape == (12, 8)
    np.testing.assert_allclose(xs, 0.125 + 0.25 * np.arange(8))
    np.testing.assert_allclose(ys, -0.875 + 0.25 * np.arange(12))
    assert np.all(np.isfinite(density)) and np.all(density >= 0.0)
    # the density is highest near the noise-free end pose of the odometry motion
    end = figures.compose(x_prev, figures.ODOMETRY_MOTION)
    row, column = np.unravel_index(np.argmax(density), density.shape)
    assert abs(xs[column] - end[0]) <= 0.25 and abs(ys[row] - end[1]) <= 0.25
    with pytest.raises(ValueError, match='heading noise is zero'):
        figures.density_grid_xy('velocity', (0.1, 0.1, 0.1, 0.1, 0.0, 0.0),
                                *figures.model_control('velocity')[:2], (0, 1, 0, 1), 4,
                                dt=1.0)


def test_bag_belief_follows_the_odometry(odometry_bag):
    """The bag figure's clouds: start at the first odometry pose, then spread along the path."""
    track = figures.read_odometry(odometry_bag)
    assert track.poses.shape == (len(track.stamps), 3) and np.all(np.diff(track.stamps) > 0)
    noise = figures.load_figure_noise('bag', CONFIG)
    clouds = figures.bag_belief(track, noise, 200, seed=3)
    assert len(clouds) >= 3
    stamp, count, first = clouds[0]
    assert count == 0 and stamp == track.stamps[0]
    np.testing.assert_allclose(first, np.tile(track.poses[0], (200, 1)))
    counts = [c for _, c, _ in clouds]
    assert counts == sorted(counts) and len(set(counts)) == len(counts)
    spreads = [np.trace(np.cov(cloud[:, :2].T)) for _, _, cloud in clouds]
    assert spreads[-1] > spreads[1] > 0.0  # uncertainty grows as the robot moves
    again = figures.bag_belief(track, noise, 200, seed=3)
    np.testing.assert_array_equal(again[-1][2], clouds[-1][2])  # fixed seed: reproducible
