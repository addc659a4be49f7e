"""Drawing the figures with matplotlib (imported only here, and only when a figure is drawn)."""

from dataclasses import dataclass
import math
import os
from pathlib import Path
from typing import Any, List, Optional, Sequence, Tuple, Union

import numpy as np
from numpy.typing import ArrayLike

from ..core.alphas import OdometryAlphas, OmniAlphas, VelocityAlphas
from ..core.noise import (prob_normal_distribution, prob_triangular_distribution,
                          sample_gaussian, sample_normal_distribution,
                          sample_triangular_distribution)
from .bag import bag_belief, OdometryTrack, read_bag_figure, RecordedClouds
from .errors import FiguresError, MissingMatplotlib
from .grids import density_grid_xy, Extent
from .scenes import (FIGURE_FILES, FIGURES, FigureNoise, load_figure_noise, MODEL_FIGURES,
                     model_control, model_extent, NOISE_SAMPLES, NOISE_VARIANCE,
                     ODOMETRY_MOTION, OMNI_STEP, path_belief, sample_model, SETTING_LABELS,
                     SETTINGS, VELOCITY_CONTROL, VELOCITY_DT)

PROG = 'motion_model_figures'
INSTALL_HINT = 'pip install motion_model_ros[figures]'


def _figure_class() -> Any:
    """Return ``matplotlib.figure.Figure`` (no pyplot: no GUI backend, no global state)."""
    try:
        from matplotlib.figure import Figure
    except ImportError as error:
        raise MissingMatplotlib(f'{PROG} needs matplotlib to draw figures: {INSTALL_HINT}'
                                ) from error
    return Figure


def _save(figure: Any, path: Path, dpi: int = 100) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=dpi, format='png')
    return path


def _alpha_text(alphas: Union[OdometryAlphas, VelocityAlphas, OmniAlphas]) -> str:
    return ', '.join(f'{value:g}' for value in alphas.as_tuple())


def draw_start_pose(ax: Any, pose: ArrayLike, length: float, color: str = 'k') -> None:
    """Draw the start pose as an arrow of ``length`` m along its heading, as in the book."""
    x, y, theta = (float(value) for value in np.asarray(pose, dtype=np.float64))
    ax.annotate('', xy=(x + length * math.cos(theta), y + length * math.sin(theta)),
                xytext=(x, y), arrowprops=dict(arrowstyle='-|>', color=color, lw=1.6,
                                               shrinkA=0, shrinkB=0, mutation_scale=12))
    ax.plot([x], [y], 'o', color=color, ms=3)


def _style_axes(ax: Any, extent: Extent, ticks: bool = False) -> None:
    ax.set_xlim(extent[0], extent[1])
    ax.set_ylim(extent[2], extent[3])
    ax.set_aspect('equal')
    if not ticks:
        ax.set_xticks([])
        ax.set_yticks([])


def draw_density(ax: Any, xs: np.ndarray, ys: np.ndarray, density: np.ndarray, extent: Extent,
                 start: ArrayLike) -> None:
    """Draw a density grid in grey (darker is more likely, as in the book) and the start pose."""
    from matplotlib.colors import PowerNorm

    ax.imshow(density, origin='lower', extent=extent, cmap='Greys', interpolation='bilinear',
              norm=PowerNorm(0.6, vmin=0.0, vmax=float(density.max()) or 1.0))
    _style_axes(ax, extent)
    draw_start_pose(ax, start, 0.12 * (extent[1] - extent[0]))


def draw_samples(ax: Any, samples: np.ndarray, extent: Extent, start: ArrayLike) -> None:
    """Draw samples (N, 3) as dots on the density's axes, and the start pose."""
    ax.plot(samples[:, 0], samples[:, 1], '.', color='k', ms=2.0, alpha=0.8)
    _style_axes(ax, extent)
    draw_start_pose(ax, start, 0.12 * (extent[1] - extent[0]))


@dataclass
class ModelPanels:
    """Everything the density/sample panels of one model need (computed once, drawn twice)."""

    model: str
    noises: List[FigureNoise]
    extent: Extent
    densities: List[Tuple[np.ndarray, np.ndarray, np.ndarray]]
    samples: List[np.ndarray]


def model_panels(model: str, samples: int, grid: int, seed: int = 0,
                 config_dir: Optional[Union[str, os.PathLike[str]]] = None,
                 settings: Sequence[str] = SETTINGS) -> ModelPanels:
    """Compute the densities and samples of ``model`` for the noise ``settings``."""
    noises = [load_figure_noise(f'{model}_{s}', config_dir) for s in settings]
    for noise in noises:
        if noise.model != model:
            raise FiguresError(f'{noise.path}: expected model {model!r}, got {noise.model!r}')
    u_t, x_prev, dt = model_control(model)
    extent = model_extent(model, noises, seed)
    densities = [density_grid_xy(model, noise.alphas, u_t, x_prev, extent, grid, dt=dt)
                 for noise in noises]
    rng = np.random.default_rng(seed + 1)
    clouds = [sample_model(model, noise.alphas, samples, rng) for noise in noises]
    return ModelPanels(model, noises, extent, densities, clouds)


def _control_text(model: str) -> str:
    if model == 'velocity':
        v, omega = VELOCITY_CONTROL
        return f'u = (v, \u03c9) = ({v:g} m/s, {omega:g} rad/s) for {VELOCITY_DT:g} s'
    if model == 'omni':
        forward, left, rotation = OMNI_STEP
        return f'a step {forward:g} m forward, {left:g} m left, turning {rotation:g} rad'
    rot1, trans, rot2 = ODOMETRY_MOTION
    return (f'odometry: rot1 = {rot1:g} rad, trans = {trans:g} m, rot2 = {rot2:g} rad')


def render_model(panels: ModelPanels, path: Path) -> Path:
    """Draw one model's densities (top row) and samples (bottom row) into ``path``."""
    Figure = _figure_class()
    figure = Figure(figsize=(9.0, 6.6))
    axes = figure.subplots(2, len(panels.noises))
    axes = np.asarray(axes).reshape(2, -1)
    _, x_prev, _ = model_control(panels.model)
    # the odometry density uses the variances the sampler uses (variance_from='control')
    if panels.model == 'velocity':
        table = ('Table 5.1', 'Table 5.3')
    elif panels.model == 'omni':
        table = ('Nav2 omni', 'Nav2 omni')
    else:
        table = ('Table 5.5, variances of 5.6', 'Table 5.6')
    for column, noise in enumerate(panels.noises):
        xs, ys, density = panels.densities[column]
        draw_density(axes[0, column], xs, ys, density, panels.extent, x_prev)
        draw_samples(axes[1, column], panels.samples[column], panels.extent, x_prev)
        setting = noise.name.rsplit('_', 1)[-1]
        axes[0, column].set_title(f'{SETTING_LABELS.get(setting, noise.name)}\n'
                                  f'\u03b1 = {_alpha_text(noise.alphas)}', fontsize=8.5)
    axes[0, 0].set_ylabel(f'density ({table[0]})')
    axes[1, 0].set_ylabel(f'{len(panels.samples[0])} samples ({table[1]})')
    figures = {'velocity': 'Figures 5.3 and 5.4', 'odometry': 'Figures 5.8 and 5.9',
               'omni': "Nav2's OmniMotionModel"}[panels.model]
    width = panels.extent[1] - panels.extent[0]
    figure.suptitle(f'{panels.model.capitalize()} motion model ({figures}): '
                    f'{_control_text(panels.model)}; panels {width:.2g} m wide', fontsize=10)
    figure.subplots_adjust(left=0.04, right=0.99, bottom=0.01, top=0.88, wspace=0.05,
                           hspace=0.16)
    return _save(figure, path)


def render_hero(velocity: ModelPanels, odometry: ModelPanels, path: Path) -> Path:
    """Draw the README strip: velocity density | samples | odometry density | samples (a)."""
    Figure = _figure_class()
    figure = Figure(figsize=(12.0, 3.3))
    axes = figure.subplots(1, 4)
    count = len(velocity.samples[0])
    titles = ('velocity model: density', f'velocity model: {count} samples',
              'odometry model: density', f'odometry model: {count} samples')
    for index, panels in enumerate((velocity, odometry)):
        _, x_prev, _ = model_control(panels.model)
        xs, ys, density = panels.densities[0]
        draw_density(axes[2 * index], xs, ys, density, panels.extent, x_prev)
        draw_samples(axes[2 * index + 1], panels.samples[0], panels.extent, x_prev)
    for ax, title in zip(axes, titles):
        ax.set_title(title, fontsize=10)
    figure.subplots_adjust(left=0.005, right=0.995, bottom=0.02, top=0.9, wspace=0.04)
    return _save(figure, path)


def render_noise(path: Path, seed: int = 0, variance: float = NOISE_VARIANCE,
                 count: int = NOISE_SAMPLES) -> Path:
    """Draw Figure 5.6: normal and triangular densities with histograms of the samplers."""
    Figure = _figure_class()
    rng = np.random.default_rng(seed)
    b = math.sqrt(variance)
    a = np.linspace(-4.0 * b, 4.0 * b, 801)
    bins = np.linspace(-4.0 * b, 4.0 * b, 81)
    figure = Figure(figsize=(9.0, 3.4))
    left, right = figure.subplots(1, 2)
    left.hist(sample_gaussian(variance, rng, count), bins=bins, density=True,
              color='0.8', label='sample_gaussian (exact)')
    left.hist(sample_normal_distribution(variance, rng, count), bins=bins, density=True,
              histtype='step', color='tab:blue', lw=1.2,
              label='sample_normal_distribution\n(sum of 12 uniforms)')
    left.plot(a, prob_normal_distribution(a, variance), 'k', lw=1.5,
              label='prob_normal_distribution')
    right.hist(sample_triangular_distribution(variance, rng, count), bins=bins, density=True,
               color='0.8', label='sample_triangular_distribution')
    right.plot(a, prob_triangular_distribution(a, variance), 'k', lw=1.5,
               label='prob_triangular_distribution')
    for ax, title in ((left, '(a) normal distribution'), (right, '(b) triangular distribution')):
        ax.set_title(title, fontsize=10)
        ax.set_xticks([-b, 0.0, b])
        ax.set_xticklabels(['\u2212b', '0', 'b'])
        ax.set_xlim(a[0], a[-1])
        ax.set_ylim(0.0, 0.55 / b)  # room for the legend above the peak (0.41 / b)
        ax.legend(fontsize=7, loc='upper left', frameon=False)
    support = math.sqrt(6.0) * b  # the triangular's support
    right.set_xticks([-support, -b, 0.0, b, support])
    right.set_xticklabels(['\u2212\u221a6 b', '\u2212b', '0', 'b', '\u221a6 b'])
    figure.suptitle(f'Figure 5.6: densities of variance b\u00b2 = {variance:g} and histograms '
                    f'of {count} samples of each sampler', fontsize=10)
    figure.subplots_adjust(left=0.05, right=0.99, bottom=0.1, top=0.82, wspace=0.15)
    return _save(figure, path)


def render_path(path: Path, samples: int, seed: int = 0,
                config_dir: Optional[Union[str, os.PathLike[str]]] = None) -> Path:
    """Draw Figure 5.10: sample sets of a non-sensing robot along a path of legs and turns."""
    Figure = _figure_class()
    noise = load_figure_noise('path', config_dir)
    if noise.model != 'odometry':
        raise FiguresError(f'{noise.path}: the path figure uses the odometry model')
    odometry, clouds = path_belief(noise, samples, seed)
    figure = Figure(figsize=(6.4, 5.6))
    ax = figure.subplots()
    for cloud in clouds.values():
        ax.plot(cloud[:, 0], cloud[:, 1], '.', ms=1.5, color='k', alpha=0.6)
    ax.plot(odometry[:, 0], odometry[:, 1], '-', color='tab:red', lw=1.5, label='odometry path')
    draw_start_pose(ax, odometry[0], 1.0, color='tab:red')
    ax.annotate('start', xy=odometry[0, :2], xytext=(0, -14), textcoords='offset points',
                ha='center', fontsize=9)
    ax.set_aspect('equal')
    ax.set_xlabel('x (m)')
    ax.set_ylabel('y (m)')
    ax.grid(alpha=0.3)
    ax.legend(loc='upper right', fontsize=8)
    ax.set_title(f'Figure 5.10: belief of a non-sensing robot, {samples} samples per set\n'
                 f'odometry model, \u03b1 = {_alpha_text(noise.alphas)}', fontsize=9)
    figure.subplots_adjust(left=0.1, right=0.98, bottom=0.09, top=0.91)
    return _save(figure, path)


def render_bag(path: Path, bag: Union[str, os.PathLike[str]], samples: int, seed: int = 0,
               config_dir: Optional[Union[str, os.PathLike[str]]] = None,
               track: Optional[Union[OdometryTrack, RecordedClouds]] = None) -> Path:
    """
    Draw a bag's clouds over time and the path they follow.

    From the bag's odometry (see :func:`~.bag.read_bag_figure`): the clouds of the prediction
    engine fed with it (``samples`` particles, ``seed``, the noise of ``figure_bag.yaml``) over
    the odometry path; from a recording of the node: the recorded clouds over the path of
    their means.
    """
    Figure = _figure_class()
    if track is None:
        track = read_bag_figure(bag)
    if isinstance(track, RecordedClouds):
        clouds = [(stamp, index, cloud) for stamp, index, cloud in track.snapshots]
        poses, what = track.means, 'mean of the recorded clouds'
        label = 'cloud'
        title = (f'recorded clouds on {track.topic}: {track.count} clouds, '
                 f'{len(clouds[-1][2])} particles')
    else:
        noise = load_figure_noise('bag', config_dir)
        clouds = bag_belief(track, noise, samples, seed)
        poses, what = track.poses, 'odometry path'
        label = 'update'
        title = (f'MotionPredictor (odometry model, {samples} particles, seed {seed})\n'
                 f'\u03b1 = {_alpha_text(noise.alphas)}, point start, {len(track.stamps)} '
                 'odometry messages')
    from matplotlib import colormaps

    colors = colormaps['viridis'](np.linspace(0.0, 0.9, max(1, len(clouds))))
    figure = Figure(figsize=(7.0, 5.6))
    ax = figure.subplots()
    start = clouds[0][0] if clouds else float(track.stamps[0])
    for (stamp, count, cloud), color in zip(clouds, colors):
        ax.plot(cloud[:, 0], cloud[:, 1], '.', ms=1.5, color=color, alpha=0.6)
        ax.plot([], [], 'o', ms=4, color=color,
                label=f't = {stamp - start:5.1f} s, {label} {count}')
    finite = np.isfinite(poses).all(axis=1)
    ax.plot(poses[finite, 0], poses[finite, 1], '-', color='tab:red', lw=1.2, label=what)
    first = poses[finite][0]
    span = np.ptp(poses[finite, :2], axis=0).max() if finite.sum() > 1 else 1.0
    draw_start_pose(ax, first, 0.08 * max(span, 0.5), color='tab:red')
    ax.set_aspect('equal', adjustable='datalim')
    ax.set_xlabel('x in the odometry frame (m)')
    ax.set_ylabel('y (m)')
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc='best', framealpha=0.8)
    name = Path(bag).resolve().name
    ax.set_title(f'{name}: {title}', fontsize=9)
    figure.subplots_adjust(left=0.11, right=0.98, bottom=0.09, top=0.9)
    return _save(figure, path)


def render_figures(out_dir: Union[str, os.PathLike[str]], only: Optional[Sequence[str]] = None,
                   samples: int = 500, grid: int = 200,
                   bag: Optional[Union[str, os.PathLike[str]]] = None, seed: int = 0,
                   config_dir: Optional[Union[str, os.PathLike[str]]] = None) -> List[Path]:
    """
    Render the figures named in ``only`` (default: all; ``'bag'`` only with ``bag``).

    :param out_dir: directory for the PNG files (created if missing).
    :param samples: samples per sample panel / particles per cloud.
    :param grid: cells per axis of the density grids.
    :param bag: a rosbag2 with ``nav_msgs/msg/Odometry`` on ``/odom``, or a recording of
        the node's clouds (see :func:`~.bag.read_bag_figure`).
    :return: the files written.
    """
    names = list(only) if only else [n for n in FIGURES if n != 'bag' or bag is not None]
    unknown = [n for n in names if n not in FIGURE_FILES]
    if unknown:
        raise FiguresError(f'unknown figure(s) {unknown}; choose from {list(FIGURES)}')
    if 'bag' in names and bag is None:
        raise FiguresError('the bag figure needs --bag BAG_DIR')
    if samples < 1 or grid < 2:
        raise FiguresError('--samples must be >= 1 and --grid >= 2')
    _figure_class()  # fail early, before any computing, if matplotlib is missing
    track = read_bag_figure(bag) if 'bag' in names else None  # a bad bag fails early too
    out = Path(out_dir)
    written = []
    for model in MODEL_FIGURES:
        if model in names:
            panels = model_panels(model, samples, grid, seed, config_dir)
            written.append(render_model(panels, out / FIGURE_FILES[model]))
    if 'noise' in names:
        written.append(render_noise(out / FIGURE_FILES['noise'], seed))
    if 'path' in names:
        written.append(render_path(out / FIGURE_FILES['path'], samples, seed, config_dir))
    if 'bag' in names:
        written.append(render_bag(out / FIGURE_FILES['bag'], bag, samples, seed, config_dir,
                                  track))
    if 'hero' in names:
        # setting (a) alone, on axes fitted to its own mass (the shared axes of the model
        # figures also have to hold the wider settings b and c)
        hero = [model_panels(model, samples, grid, seed, config_dir, settings=('a',))
                for model in ('velocity', 'odometry')]
        written.append(render_hero(hero[0], hero[1], out / FIGURE_FILES['hero']))
    return written
