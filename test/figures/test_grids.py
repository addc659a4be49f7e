"""The density grids: normalised, matching the samplers' histograms, heading resolved."""

import ast
import math
from pathlib import Path

import numpy as np
import pytest

from motion_model_ros import figures
from motion_model_ros.core.velocity_model import sample_motion_model_velocity

from .common import CONFIG, MODEL_SETTINGS, SETTING_IDS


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
    u_t, x_prev, _ = figures.model_control('odometry')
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


def test_the_grids_need_numpy_only():
    """``figures/grids.py`` imports the standard library, numpy and the core, nothing else."""
    source = (Path(figures.__file__).parent / 'grids.py').read_text()
    imported = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            imported |= {alias.name.split('.')[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom):
            imported.add('.' * node.level + (node.module or '').split('.')[0])
    assert imported <= {'math', 'typing', 'numpy', '..core'}, imported
