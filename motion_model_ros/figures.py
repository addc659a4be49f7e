"""
The figures of Probabilistic Robotics chapter 5, drawn from this package's own models.

Every picture is computed by the package itself, so it doubles as a visual test of the core:

* ``velocity_model.png``: Figures 5.3 and 5.4. Top row the density ``p(x_t | u_t, x_{t-1})`` of
  :func:`~motion_model_ros.velocity_model.motion_model_velocity` (``jacobian=True``) on an x-y
  grid, the heading marginalised numerically; bottom row samples of
  :func:`~motion_model_ros.velocity_model.sample_motion_model_velocity` on the same axes, for
  the noise settings (a) moderate, (b) small angular / large translational error and (c) large
  angular / small translational error.
* ``odometry_model.png``: Figures 5.8 and 5.9, the same for the odometry model (the density
  of Table 5.5 with the variances of the sampler, ``variance_from='control'``).
* ``noise_distributions.png``: Figure 5.6, the normal and triangular densities with
  histograms of the three noise samplers.
* ``path_belief.png``: Figure 5.10, the belief of a non-sensing robot along a path of straight
  legs and 90-degree turns (the odometry sampler applied repeatedly to one particle set).
* ``bag_cloud.png`` (only with ``--bag``): the cloud of
  :class:`~motion_model_ros.prediction.MotionPredictor` fed with the ``/odom`` poses of a
  rosbag2 recording, at a few update times, over the odometry path.
* ``hero.png``: one strip for the top of the README: velocity density | velocity samples |
  odometry density | odometry samples, setting (a).

The noise of every figure comes from a ROS 2 parameter file in ``config/`` (``figure_*.yaml``)
that the node can load as well, so the picture and the node agree. Command line::

    motion_model_figures OUT_DIR [--only NAME ...] [--samples N] [--grid N] [--bag BAG_DIR]
        [--seed N] [--config-dir DIR]

matplotlib is optional (``pip install motion_model_ros[figures]``): it is imported only when a
figure is drawn. The density grids (:func:`density_grid_xy`) need numpy only.
"""

import argparse
from dataclasses import dataclass
import math
import os
from pathlib import Path
import sys
from typing import Dict, List, NamedTuple, Optional, Sequence, Tuple, Union

import numpy as np

from .core.alphas import OdometryAlphas, VelocityAlphas
from .core.angles import wrap_angle, yaw_from_quaternion
from .core.noise import (prob_normal_distribution, prob_triangular_distribution, sample_gaussian,
                         sample_normal_distribution, sample_triangular_distribution)
from .core.odometry_model import (motion_model_odometry, odometry_deltas, odometry_variances,
                                  sample_motion_model_odometry)
from .core.velocity_model import (motion_model_velocity, sample_motion_model_velocity,
                                  velocity_variances)

PROG = 'motion_model_figures'
INSTALL_HINT = 'pip install motion_model_ros[figures]'

#: Figure names for ``--only``, and the file each one writes.
FIGURE_FILES = {
    'velocity': 'velocity_model.png',
    'odometry': 'odometry_model.png',
    'noise': 'noise_distributions.png',
    'path': 'path_belief.png',
    'bag': 'bag_cloud.png',
    'hero': 'hero.png',
}
FIGURES = tuple(FIGURE_FILES)

#: The three noise settings of Figures 5.3/5.4 and 5.8/5.9 (``config/figure_<model>_<s>.yaml``).
SETTINGS = ('a', 'b', 'c')
SETTING_LABELS = {
    'a': '(a) moderate error',
    'b': '(b) small angular, large translational',
    'c': '(c) large angular, small translational',
}

# --- the motions drawn (constants: only the noise is configurable) --------------------------

#: Figures 5.3/5.4: start pose (m, m, rad), control (v m/s, omega rad/s) held for dt s. A
#: quarter of a turn to the left, like the book's banana-shaped densities.
VELOCITY_START = (0.0, 0.0, 0.0)
VELOCITY_CONTROL = (1.0, 0.8)
VELOCITY_DT = 1.0  # s

#: Figures 5.8/5.9: start pose in the world, and the odometry reading ``(odom_prev, odom_now)``
#: in an odometry frame that is rotated and shifted against the world (only the relative
#: motion matters): rotate by 0.4 rad, drive 1.5 m, rotate by 0.4 rad.
ODOMETRY_START = (0.0, 0.0, 0.0)
ODOMETRY_MOTION = (0.4, 1.5, 0.4)  # (delta_rot1 rad, delta_trans m, delta_rot2 rad)
ODOMETRY_FRAME = (3.0, -2.0, 2.0)  # odom_prev in the odometry frame (m, m, rad)

#: Figure 5.10: legs of the path (length m, then turn rad; positive turns left), driven from
#: the start pose, with odometry readings every PATH_STEP metres along the legs and turns
#: as arcs of radius PATH_TURN_RADIUS sampled every PATH_TURN_STEP radians.
PATH_START = (0.0, 0.0, 0.0)
PATH_LEGS = ((10.0, math.pi / 2), (6.0, math.pi / 2), (10.0, -math.pi / 2), (4.0, 0.0))
PATH_STEP = 0.5  # m
PATH_TURN_RADIUS = 1.0  # m
PATH_TURN_STEP = math.pi / 12  # rad
PATH_SNAPSHOTS = 9  # sample sets drawn along the path (the start included)

#: Figure 5.6: variance of the noise (b = 1) and the histogram size.
NOISE_VARIANCE = 1.0
NOISE_SAMPLES = 200_000

#: The bag figure: clouds drawn (the start included); topic read.
BAG_SNAPSHOTS = 7
BAG_TOPIC = '/odom'
BAG_MESSAGE_TYPE = 'nav_msgs/msg/Odometry'

#: Samples used to find the axes limits (the region holding the mass of all three settings).
EXTENT_SAMPLES = 20_000
#: Slices of the heading grid: at least (so that the density is smooth in theta for any
#: user-supplied noise) and at most (memory and time bound, see :func:`heading_grid`).
MIN_HEADINGS = 64
MAX_HEADINGS = 4096

AlphasLike = Union[VelocityAlphas, OdometryAlphas, Sequence[float]]
Extent = Tuple[float, float, float, float]


class FiguresError(Exception):
    """A user-facing error of the figures command (bad input, missing dependency)."""


class BagError(FiguresError, ValueError):
    """The bag cannot be read or holds no usable odometry."""


class MissingMatplotlib(FiguresError, ImportError):
    """matplotlib is not installed; the message says how to install it."""


# --- parameter files --------------------------------------------------------------------------

@dataclass(frozen=True)
class FigureNoise:
    """The noise of one figure, read from a ROS 2 parameter file."""

    name: str
    model: str  # 'velocity' or 'odometry'
    alphas: Union[VelocityAlphas, OdometryAlphas]
    path: Path


def default_config_dir() -> Path:
    """
    Return the directory holding ``figure_*.yaml``.

    Looked up in the source tree (``<repo>/config``), then in the installed share directory
    (``<prefix>/share/motion_model_ros/config``, also through ``ament_index_python`` when it is
    available). Raises ``FiguresError`` if none has the files.
    """
    candidates = [Path(__file__).resolve().parent.parent / 'config',
                  Path(sys.prefix) / 'share' / 'motion_model_ros' / 'config']
    try:
        from ament_index_python.packages import get_package_share_directory
        candidates.append(Path(get_package_share_directory('motion_model_ros')) / 'config')
    except Exception:  # not a ROS install, or the package is not in the ament index
        pass
    for candidate in candidates:
        if (candidate / 'figure_velocity_a.yaml').is_file():
            return candidate
    raise FiguresError('cannot find the figure parameter files (figure_velocity_a.yaml ...) '
                       f'in any of {[str(c) for c in candidates]}; pass --config-dir')


def _flatten(prefix: str, value, out: Dict[str, object]) -> None:
    if isinstance(value, dict):
        for key, item in value.items():
            _flatten(f'{prefix}.{key}' if prefix else str(key), item, out)
    else:
        out[prefix] = value


def load_parameters(path: Union[str, os.PathLike]) -> Dict[str, object]:
    """
    Read a ROS 2 parameter file and return its parameters with dotted names.

    The file is ``<node name or /**>: {ros__parameters: {...}}``; nested mappings become
    dotted names (``velocity: {alpha1: 0.1}`` is ``velocity.alpha1``), as ``ros2 run ...
    --params-file`` reads them. The ``/**`` entry wins if several nodes are listed.
    """
    try:
        import yaml
    except ImportError as error:
        raise FiguresError('reading parameter files needs PyYAML: pip install pyyaml') from error
    path = Path(path)
    try:
        document = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as error:
        raise FiguresError(f'cannot read parameter file {path}: {error}') from error
    if not isinstance(document, dict) or not document:
        raise FiguresError(f'{path}: expected "<node>: ros__parameters: ..." at the top level')
    key = '/**' if '/**' in document else next(iter(document))
    node = document[key]
    if not isinstance(node, dict) or not isinstance(node.get('ros__parameters'), dict):
        raise FiguresError(f'{path}: entry {key!r} has no "ros__parameters" mapping')
    parameters: Dict[str, object] = {}
    _flatten('', node['ros__parameters'], parameters)
    return parameters


def load_figure_noise(name: str, config_dir: Optional[Union[str, os.PathLike]] = None
                      ) -> FigureNoise:
    """
    Load ``config/figure_<name>.yaml`` (e.g. ``name='velocity_a'``) as a :class:`FigureNoise`.

    The file must set ``model`` and that model's ``<model>.alpha1 ..`` (6 for velocity, 4 for
    odometry): the node's parameter names.
    """
    directory = Path(config_dir) if config_dir is not None else default_config_dir()
    path = directory / f'figure_{name}.yaml'
    parameters = load_parameters(path)
    model = parameters.get('model')
    if model not in ('velocity', 'odometry'):
        raise FiguresError(f"{path}: parameter 'model' must be 'velocity' or 'odometry', "
                           f'got {model!r}')
    count = 6 if model == 'velocity' else 4
    names = [f'{model}.alpha{i}' for i in range(1, count + 1)]
    missing = [n for n in names if n not in parameters]
    if missing:
        raise FiguresError(f'{path}: missing parameters {missing}')
    try:
        if model == 'velocity':
            alphas = VelocityAlphas(*(parameters[n] for n in names))
        else:
            alphas = OdometryAlphas(*(parameters[n] for n in names))
    except ValueError as error:
        raise FiguresError(f'{path}: {error}') from error
    return FigureNoise(name, model, alphas, path)


# --- controls ---------------------------------------------------------------------------------

def compose(pose: Sequence[float], motion: Sequence[float]) -> np.ndarray:
    """Return ``pose`` moved by ``(rot1, trans, rot2)`` (rad, m, rad): the odometry motion."""
    x, y, theta = pose
    rot1, trans, rot2 = motion
    heading = theta + rot1
    return np.array([x + trans * math.cos(heading), y + trans * math.sin(heading),
                     float(wrap_angle(heading + rot2))])


def odometry_control(motion: Sequence[float] = ODOMETRY_MOTION,
                     frame: Sequence[float] = ODOMETRY_FRAME) -> np.ndarray:
    """Return the odometry reading ``u_t = (odom_prev, odom_now)``, shape (2, 3)."""
    odom_prev = np.asarray(frame, dtype=np.float64)
    return np.stack([odom_prev, compose(odom_prev, motion)])


def model_control(model: str):
    """Return ``(u_t, x_prev, dt)`` of the one-step figures of ``model`` (dt None: odometry)."""
    if model == 'velocity':
        return np.array(VELOCITY_CONTROL), np.array(VELOCITY_START), VELOCITY_DT
    if model == 'odometry':
        return odometry_control(), np.array(ODOMETRY_START), None
    raise ValueError(f"model must be 'velocity' or 'odometry', got {model!r}")


# --- densities on an x-y grid -----------------------------------------------------------------

def heading_std(model: str, alphas: AlphasLike, u_t, dt: Optional[float] = None,
                variance_from: str = 'control') -> float:
    """
    Return a lower bound (rad) on the spread of ``theta_t`` given the position ``(x_t, y_t)``.

    Given the position, the motion model leaves one error variable free, which alone moves the
    heading: the final rotation ``gamma_hat dt`` (velocity; standard deviation
    ``sqrt(alpha5 v^2 + alpha6 omega^2) dt``, the same for every position) or ``rot2``
    (odometry; ``sqrt(alpha1 rot2^2 + alpha2 trans^2)``, the same for every position when the
    variances come from the control). With the book's variances from the hypothesis
    (``variance_from='hypothesis'``) they vary with the hypothesised ``rot2_hat, trans_hat``;
    half the control's value is returned, which bounds them where ``|rot2_hat| >= |rot2|/2``
    and ``trans_hat >= trans/2``, i.e. wherever the mass is for errors below ~50 %.
    """
    if model == 'velocity':
        if dt is None:
            raise ValueError('the velocity model needs dt')
        u_t = np.asarray(u_t, dtype=np.float64)
        var_gamma = velocity_variances(u_t[0], u_t[1], alphas)[2]
        return float(np.sqrt(var_gamma)) * float(dt)
    u_t = np.asarray(u_t, dtype=np.float64)
    rot1, trans, rot2 = odometry_deltas(u_t[0], u_t[1])
    var_rot2 = odometry_variances(rot1, trans, rot2, alphas)[2]
    scale = 1.0 if variance_from == 'control' else 0.5
    return scale * float(np.sqrt(var_rot2))


def heading_grid(sigma: float, count: Optional[int] = None) -> np.ndarray:
    """
    Return ``count`` headings (rad) evenly spaced over the full circle ``[-pi, pi)``.

    Why this is enough to marginalise ``theta``: the density is periodic in ``theta`` (every
    angle difference is wrapped), so the range is the whole circle and no mass is missed; and
    for a periodic integrand the rectangle rule converges exponentially, not as a power of the
    step (Poisson summation): for a Gaussian of standard deviation ``sigma`` sampled at step
    ``h`` its relative error is ``2 exp(-2 pi^2 sigma^2 / h^2)``, i.e. 5e-9 at ``h = sigma``.
    The default ``count = ceil(2 pi / sigma)`` gives ``h <= sigma``, clipped to
    ``[MIN_HEADINGS, MAX_HEADINGS]``. The wrap discontinuity at ``+-pi`` of the free error is
    harmless while its spread is far below ``pi`` (then its mass there is negligible).

    :param sigma: smallest spread (rad) of the heading given the position, see
        :func:`heading_std`; must be > 0 unless ``count`` is given.
    """
    if count is None:
        if not sigma > 0.0:
            raise ValueError('the heading noise is zero: the density over poses is a Dirac in '
                             'theta and cannot be marginalised on a grid; give the final '
                             'rotation some noise (velocity alpha5/alpha6, odometry '
                             'alpha1/alpha2)')
        count = int(min(MAX_HEADINGS, max(MIN_HEADINGS, math.ceil(2.0 * math.pi / sigma))))
    count = int(count)
    if count < 1:
        raise ValueError(f'heading count must be >= 1, got {count}')
    return -math.pi + (np.arange(count) + 0.5) * (2.0 * math.pi / count)


def _grid_shape(grid: Union[int, Sequence[int]]) -> Tuple[int, int]:
    if np.ndim(grid) == 0:
        nx = ny = int(grid)
    else:
        nx, ny = (int(g) for g in grid)
    if nx < 2 or ny < 2:
        raise ValueError(f'grid must have at least 2 cells per axis, got {grid!r}')
    return nx, ny


def cell_centres(extent: Extent, grid: Union[int, Sequence[int]]):
    """Return the cell centres ``(xs, ys)`` (m) of an ``nx x ny`` grid over ``extent``."""
    nx, ny = _grid_shape(grid)
    xmin, xmax, ymin, ymax = (float(e) for e in extent)
    if not (xmax > xmin and ymax > ymin):
        raise ValueError(f'extent must be (xmin, xmax, ymin, ymax) with min < max, got {extent}')
    xs = xmin + (np.arange(nx) + 0.5) * ((xmax - xmin) / nx)
    ys = ymin + (np.arange(ny) + 0.5) * ((ymax - ymin) / ny)
    return xs, ys


def density_grid_xy(model: str, alphas: AlphasLike, u_t, x_prev, extent: Extent,
                    grid: Union[int, Sequence[int]], *, dt: Optional[float] = None,
                    headings: Optional[int] = None, distribution: str = 'normal',
                    variance_from: str = 'control', chunk_points: int = 1 << 20):
    """
    Return the density ``p(x_t, y_t | u_t, x_prev)`` (1/m^2) of a motion model on an x-y grid.

    The density over poses (``motion_model_velocity`` / ``motion_model_odometry`` with
    ``jacobian=True``, 1/(m^2 rad)) is evaluated at every cell centre and every heading of
    :func:`heading_grid` and summed over the headings times their spacing: the marginal over
    ``theta``, as the book's Figures 5.3 and 5.8 project the density into x-y space.

    :param model: ``'velocity'`` or ``'odometry'``.
    :param alphas: that model's noise (6 or 4 numbers, or the alphas object).
    :param u_t: the control: ``(v, omega)`` (m/s, rad/s) or ``(odom_prev, odom_now)`` (2, 3).
    :param x_prev: start pose ``(x, y, theta)`` (m, m, rad).
    :param extent: ``(xmin, xmax, ymin, ymax)`` in metres.
    :param grid: cells per axis, one number or ``(nx, ny)``.
    :param dt: seconds the velocity control is held (velocity model only).
    :param headings: number of heading slices; default from :func:`heading_std`.
    :param distribution: ``'normal'`` or ``'triangular'``.
    :param variance_from: odometry only: ``'control'`` (the variances the sampler of Table 5.6
        uses: the density of the samples drawn beside it, normalised) or ``'hypothesis'``
        (Table 5.5 literally: variances from the hypothesised deltas, which is not a
        normalised density: it integrates to 1.06 .. 1.31 for the figures' settings, and its
        shape differs from the samples' by a total variation of 0.10 .. 0.17).
    :param chunk_points: poses evaluated per call (bounds the memory).
    :return: ``(xs, ys, density)``: cell centres (m) of shape ``(nx,)`` and ``(ny,)`` and the
        density of shape ``(ny, nx)`` (row = y), 1/m^2. Its sum times the cell area is the
        probability that the pose lies inside ``extent``.
    """
    u_t = np.asarray(u_t, dtype=np.float64)
    x_prev = np.asarray(x_prev, dtype=np.float64)
    xs, ys = cell_centres(extent, grid)
    sigma = heading_std(model, alphas, u_t, dt, variance_from) if headings is None else 0.0
    thetas = heading_grid(sigma, headings)
    grid_x, grid_y = np.meshgrid(xs, ys)
    total = np.zeros_like(grid_x)
    per_chunk = max(1, int(chunk_points) // grid_x.size)
    for start in range(0, thetas.size, per_chunk):
        chunk = thetas[start:start + per_chunk]
        poses = np.empty((chunk.size,) + grid_x.shape + (3,))
        poses[..., 0] = grid_x
        poses[..., 1] = grid_y
        poses[..., 2] = chunk[:, None, None]
        if model == 'velocity':
            density = motion_model_velocity(poses, u_t, x_prev, dt, alphas, distribution,
                                            jacobian=True)
        elif model == 'odometry':
            density = motion_model_odometry(poses, u_t, x_prev, alphas, distribution,
                                            variance_from=variance_from, jacobian=True)
        else:
            raise ValueError(f"model must be 'velocity' or 'odometry', got {model!r}")
        total += np.sum(density, axis=0)
    return xs, ys, total * (2.0 * math.pi / thetas.size)


def grid_mass(xs: np.ndarray, ys: np.ndarray, density: np.ndarray) -> float:
    """Return the probability on the grid: the density's sum times the cell area."""
    return float(np.sum(density) * (xs[1] - xs[0]) * (ys[1] - ys[0]))


def sample_model(model: str, alphas: AlphasLike, count: int, rng: np.random.Generator,
                 distribution: str = 'normal') -> np.ndarray:
    """Return ``count`` samples (N, 3) of the one-step figures' motion of ``model``."""
    u_t, x_prev, dt = model_control(model)
    start = np.tile(x_prev, (int(count), 1))
    if model == 'velocity':
        return sample_motion_model_velocity(u_t, start, dt, alphas, rng, distribution)
    return sample_motion_model_odometry(u_t, start, alphas, rng, distribution)


def mass_extent(points: np.ndarray, margin: float = 0.1, aspect: float = 1.0) -> Extent:
    """
    Return axes limits around ``points`` (N, 2) m: their bounding box plus ``margin``.

    The box is widened so that its width over height is ``aspect`` (equal scales on the axes
    for panels of that shape).
    """
    points = np.asarray(points, dtype=np.float64)
    low, high = points.min(axis=0), points.max(axis=0)
    centre = 0.5 * (low + high)
    half = 0.5 * (high - low) * (1.0 + 2.0 * margin)
    half = np.maximum(half, 1e-3)
    if half[0] < aspect * half[1]:
        half[0] = aspect * half[1]
    else:
        half[1] = half[0] / aspect
    return (centre[0] - half[0], centre[0] + half[0], centre[1] - half[1], centre[1] + half[1])


def model_extent(model: str, noises: Sequence[FigureNoise], seed: int = 0) -> Extent:
    """
    Return the axes limits shared by the panels of ``model``: they hold all settings' mass.

    The bounding box of :data:`EXTENT_SAMPLES` samples of every setting and the start pose,
    plus a 10 % margin: the mass outside it is below ~1/EXTENT_SAMPLES per setting.
    """
    rng = np.random.default_rng(seed)
    u_t, x_prev, dt = model_control(model)
    points = [x_prev[None, :2]]
    for noise in noises:
        points.append(sample_model(model, noise.alphas, EXTENT_SAMPLES, rng)[:, :2])
    return mass_extent(np.concatenate(points))


# --- Figure 5.10: a path of legs and turns ------------------------------------------------------

def path_odometry(start: Sequence[float] = PATH_START,
                  legs: Sequence[Tuple[float, float]] = PATH_LEGS,
                  step: float = PATH_STEP, turn_radius: float = PATH_TURN_RADIUS,
                  turn_step: float = PATH_TURN_STEP) -> np.ndarray:
    """
    Return the noise-free odometry poses (K, 3) of a path of straight legs and turns.

    Each leg drives ``length`` metres straight in steps of at most ``step`` m, then turns by
    ``turn`` radians on an arc of ``turn_radius`` m, in steps of at most ``turn_step`` rad.
    """
    poses = [np.asarray(start, dtype=np.float64)]
    for length, turn in legs:
        pieces = max(1, math.ceil(length / step))
        for _ in range(pieces):
            poses.append(compose(poses[-1], (0.0, length / pieces, 0.0)))
        pieces = math.ceil(abs(turn) / turn_step)
        for _ in range(pieces):
            angle = turn / pieces
            chord = 2.0 * turn_radius * math.sin(0.5 * abs(angle))
            poses.append(compose(poses[-1], (0.5 * angle, chord, 0.5 * angle)))
    return np.array(poses)


def snapshot_indices(count: int, snapshots: int) -> List[int]:
    """Return ``snapshots`` indices spread evenly over ``range(count)``, first and last kept."""
    if count <= 0:
        return []
    picks = np.linspace(0, count - 1, max(1, min(snapshots, count)))
    return sorted(set(int(round(p)) for p in picks))


def path_belief(noise: FigureNoise, samples: int, seed: int = 0,
                odometry: Optional[np.ndarray] = None, snapshots: int = PATH_SNAPSHOTS):
    """
    Return ``(odometry, clouds)``: the path's odometry poses and the belief along it.

    One particle set of ``samples`` poses starts at the first odometry pose (a known start)
    and is moved by :func:`sample_motion_model_odometry` with every consecutive pair of
    odometry poses; ``clouds`` maps a pose index to a copy of the set at that time.
    """
    if odometry is None:
        odometry = path_odometry()
    rng = np.random.default_rng(seed)
    particles = np.tile(odometry[0], (int(samples), 1))
    wanted = set(snapshot_indices(len(odometry), snapshots))
    clouds = {0: particles.copy()} if 0 in wanted else {}
    for index in range(1, len(odometry)):
        sample_motion_model_odometry(odometry[index - 1:index + 1], particles, noise.alphas,
                                     rng, out=particles)
        if index in wanted:
            clouds[index] = particles.copy()
    return odometry, clouds


# --- bags ---------------------------------------------------------------------------------------

class OdometryTrack(NamedTuple):
    """Odometry read from a bag: stamps (s), poses (N, 3) m/rad, twists (N, 2) m/s, rad/s."""

    stamps: np.ndarray
    poses: np.ndarray
    twists: np.ndarray


def read_odometry(bag: Union[str, os.PathLike], topic: str = BAG_TOPIC) -> OdometryTrack:
    """
    Read the ``nav_msgs/msg/Odometry`` messages on ``topic`` of a rosbag2 directory.

    Uses ``rosbags`` (sqlite3 or MCAP storage, no ROS install needed). Stamps are the header
    stamps, or the bag's receive time where a header stamp is zero. Raises :class:`BagError`
    with a clear message for a missing path, a directory that is not a bag, or a bag without
    odometry on ``topic``.
    """
    path = Path(bag)
    if not path.exists():
        raise BagError(f'bag {path} does not exist')
    if not path.is_dir():
        raise BagError(f'bag {path} is not a directory (a rosbag2 bag is a directory with '
                       'metadata.yaml)')
    try:
        from rosbags.rosbag2 import Reader
        from rosbags.typesys import get_typestore, Stores
    except ImportError as error:
        raise BagError('reading bags needs rosbags: pip install motion_model_ros[bags]'
                       ) from error
    typestore = get_typestore(Stores.ROS2_JAZZY)
    stamps, poses, twists = [], [], []
    try:
        with Reader(path) as reader:
            connections = [c for c in reader.connections if c.topic == topic]
            if not connections:
                topics = sorted({c.topic for c in reader.connections})
                raise BagError(f'bag {path} has no topic {topic} (topics: {topics})')
            wrong = [c.msgtype for c in connections if c.msgtype != BAG_MESSAGE_TYPE]
            if wrong:
                raise BagError(f'bag {path}: {topic} has type {wrong[0]}, expected '
                               f'{BAG_MESSAGE_TYPE}')
            for connection, receive_ns, raw in reader.messages(connections=connections):
                message = typestore.deserialize_cdr(raw, connection.msgtype)
                header = message.header.stamp
                stamp = header.sec + header.nanosec * 1e-9
                if stamp == 0.0:
                    stamp = receive_ns * 1e-9
                pose = message.pose.pose
                q = pose.orientation
                try:
                    yaw = yaw_from_quaternion(q.x, q.y, q.z, q.w)
                except ValueError:
                    yaw = math.nan  # the predictor rejects it as non-finite
                stamps.append(stamp)
                poses.append((pose.position.x, pose.position.y, yaw))
                twist = message.twist.twist
                twists.append((twist.linear.x, twist.angular.z))
    except BagError:
        raise
    except Exception as error:  # rosbags' ReaderError, a corrupt file, a bad message
        raise BagError(f'cannot read bag {path}: {error}') from error
    if not stamps:
        raise BagError(f'bag {path} has no messages on {topic}')
    return OdometryTrack(np.array(stamps), np.array(poses), np.array(twists))


def bag_belief(track: OdometryTrack, noise: FigureNoise, samples: int, seed: int = 0,
               snapshots: int = BAG_SNAPSHOTS):
    """
    Feed a bag's odometry into :class:`~motion_model_ros.prediction.MotionPredictor`.

    Odometry model with ``noise``, the node's default update gates, a point start at the
    first odometry pose (zero initial covariance) and a fixed seed. Returns a list of
    ``(stamp s, update count, particles (N, 3))`` at ``snapshots`` update times spread
    evenly over the updates (the start included).
    """
    from .engine import MotionPredictor, PredictorConfig

    if noise.model != 'odometry':
        raise FiguresError(f'{noise.path}: the bag figure uses the odometry model, '
                           f'got model {noise.model!r}')
    config = PredictorConfig(model='odometry', odometry_alphas=noise.alphas,
                             num_particles=int(samples), initial_cov=(0.0, 0.0, 0.0),
                             random_seed=int(seed))

    def run(predictor, on_update=None):
        for stamp, (x, y, yaw), (v, omega) in zip(track.stamps, track.poses, track.twists):
            outcome = predictor.handle_odometry(float(stamp), float(x), float(y), float(yaw),
                                                float(v), float(omega))
            if outcome.updated and on_update is not None:
                on_update(float(stamp), predictor)

    # the gates do not depend on the particles: a one-particle dry run counts the updates
    counter = MotionPredictor(PredictorConfig(model='odometry', odometry_alphas=noise.alphas,
                                              num_particles=1, random_seed=int(seed)))
    run(counter)
    wanted = set(snapshot_indices(counter.update_count + 1, snapshots))
    predictor = MotionPredictor(config)
    clouds = []
    first = np.isfinite(track.poses).all(axis=1).nonzero()[0]
    if first.size == 0:
        raise BagError('the bag has no finite odometry pose')
    if 0 in wanted:
        start = track.poses[first[0]]
        clouds.append((float(track.stamps[first[0]]), 0, np.tile(start, (int(samples), 1))))

    def record(stamp: float, state) -> None:
        if state.update_count in wanted:
            clouds.append((stamp, state.update_count, state.particles.poses.copy()))

    run(predictor, record)
    return clouds


# --- drawing ------------------------------------------------------------------------------------

def _figure_class():
    """Return ``matplotlib.figure.Figure`` (no pyplot: no GUI backend, no global state)."""
    try:
        from matplotlib.figure import Figure
    except ImportError as error:
        raise MissingMatplotlib(f'{PROG} needs matplotlib to draw figures: {INSTALL_HINT}'
                                ) from error
    return Figure


def _save(figure, path: Path, dpi: int = 100) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=dpi, format='png')
    return path


def _alpha_text(alphas) -> str:
    return ', '.join(f'{value:g}' for value in alphas.as_tuple())


def draw_start_pose(ax, pose: Sequence[float], length: float, color: str = 'k') -> None:
    """Draw the start pose as an arrow of ``length`` m along its heading, as in the book."""
    x, y, theta = pose
    ax.annotate('', xy=(x + length * math.cos(theta), y + length * math.sin(theta)),
                xytext=(x, y), arrowprops=dict(arrowstyle='-|>', color=color, lw=1.6,
                                               shrinkA=0, shrinkB=0, mutation_scale=12))
    ax.plot([x], [y], 'o', color=color, ms=3)


def _style_axes(ax, extent: Extent, ticks: bool = False) -> None:
    ax.set_xlim(extent[0], extent[1])
    ax.set_ylim(extent[2], extent[3])
    ax.set_aspect('equal')
    if not ticks:
        ax.set_xticks([])
        ax.set_yticks([])


def draw_density(ax, xs: np.ndarray, ys: np.ndarray, density: np.ndarray, extent: Extent,
                 start: Sequence[float]) -> None:
    """Draw a density grid in grey (darker is more likely, as in the book) and the start pose."""
    from matplotlib.colors import PowerNorm

    ax.imshow(density, origin='lower', extent=extent, cmap='Greys', interpolation='bilinear',
              norm=PowerNorm(0.6, vmin=0.0, vmax=float(density.max()) or 1.0))
    _style_axes(ax, extent)
    draw_start_pose(ax, start, 0.12 * (extent[1] - extent[0]))


def draw_samples(ax, samples: np.ndarray, extent: Extent, start: Sequence[float]) -> None:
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
                 config_dir=None, settings: Sequence[str] = SETTINGS) -> ModelPanels:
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
        table = ('5.1', '5.3')
    else:
        table = ('5.5, variances of 5.6', '5.6')
    for column, noise in enumerate(panels.noises):
        xs, ys, density = panels.densities[column]
        draw_density(axes[0, column], xs, ys, density, panels.extent, x_prev)
        draw_samples(axes[1, column], panels.samples[column], panels.extent, x_prev)
        setting = noise.name.rsplit('_', 1)[-1]
        axes[0, column].set_title(f'{SETTING_LABELS.get(setting, noise.name)}\n'
                                  f'\u03b1 = {_alpha_text(noise.alphas)}', fontsize=8.5)
    axes[0, 0].set_ylabel(f'density (Table {table[0]})')
    axes[1, 0].set_ylabel(f'{len(panels.samples[0])} samples (Table {table[1]})')
    figures = 'Figures 5.3 and 5.4' if panels.model == 'velocity' else 'Figures 5.8 and 5.9'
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


def render_path(path: Path, samples: int, seed: int = 0, config_dir=None) -> Path:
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


def render_bag(path: Path, bag: Union[str, os.PathLike], samples: int, seed: int = 0,
               config_dir=None, track: Optional[OdometryTrack] = None) -> Path:
    """Draw the cloud of the prediction engine fed with a bag's odometry, and the path."""
    Figure = _figure_class()
    noise = load_figure_noise('bag', config_dir)
    if track is None:
        track = read_odometry(bag)
    clouds = bag_belief(track, noise, samples, seed)
    from matplotlib import colormaps

    colors = colormaps['viridis'](np.linspace(0.0, 0.9, max(1, len(clouds))))
    figure = Figure(figsize=(7.0, 5.6))
    ax = figure.subplots()
    start = clouds[0][0] if clouds else float(track.stamps[0])
    for (stamp, count, cloud), color in zip(clouds, colors):
        ax.plot(cloud[:, 0], cloud[:, 1], '.', ms=1.5, color=color, alpha=0.6)
        ax.plot([], [], 'o', ms=4, color=color,
                label=f't = {stamp - start:5.1f} s, update {count}')
    finite = np.isfinite(track.poses).all(axis=1)
    ax.plot(track.poses[finite, 0], track.poses[finite, 1], '-', color='tab:red', lw=1.2,
            label='odometry path')
    first = track.poses[finite][0]
    span = np.ptp(track.poses[finite, :2], axis=0).max() if finite.sum() > 1 else 1.0
    draw_start_pose(ax, first, 0.08 * max(span, 0.5), color='tab:red')
    ax.set_aspect('equal', adjustable='datalim')
    ax.set_xlabel('x in the odometry frame (m)')
    ax.set_ylabel('y (m)')
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc='best', framealpha=0.8)
    name = Path(bag).resolve().name
    ax.set_title(f'{name}: MotionPredictor (odometry model, {samples} particles, seed {seed})\n'
                 f'\u03b1 = {_alpha_text(noise.alphas)}, point start, {len(track.stamps)} '
                 'odometry messages', fontsize=9)
    figure.subplots_adjust(left=0.11, right=0.98, bottom=0.09, top=0.9)
    return _save(figure, path)


def render_figures(out_dir: Union[str, os.PathLike], only: Optional[Sequence[str]] = None,
                   samples: int = 500, grid: int = 200,
                   bag: Optional[Union[str, os.PathLike]] = None, seed: int = 0,
                   config_dir=None) -> List[Path]:
    """
    Render the figures named in ``only`` (default: all; ``'bag'`` only with ``bag``).

    :param out_dir: directory for the PNG files (created if missing).
    :param samples: samples per sample panel / particles per cloud.
    :param grid: cells per axis of the density grids.
    :param bag: a rosbag2 directory with ``nav_msgs/msg/Odometry`` on ``/odom``.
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
    track = read_odometry(bag) if 'bag' in names else None  # a bad bag fails early too
    out = Path(out_dir)
    written = []
    for model in ('velocity', 'odometry'):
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


def build_parser() -> argparse.ArgumentParser:
    """Return the command-line parser of ``motion_model_figures``."""
    parser = argparse.ArgumentParser(
        prog=PROG, description='Render the figures of Probabilistic Robotics chapter 5 from '
        "this package's own samplers and densities (PNG files).")
    parser.add_argument('out_dir', metavar='OUT_DIR', help='directory for the PNG files')
    parser.add_argument('--only', nargs='+', metavar='NAME', choices=FIGURES,
                        help=f'render only these figures: {", ".join(FIGURES)}')
    parser.add_argument('--samples', type=int, default=500,
                        help='samples per sample panel and per cloud (default 500, as the book)')
    parser.add_argument('--grid', type=int, default=200,
                        help='cells per axis of the density grids (default 200)')
    parser.add_argument('--bag', metavar='BAG_DIR',
                        help='rosbag2 directory with nav_msgs/Odometry on /odom: adds the '
                        'bag figure')
    parser.add_argument('--seed', type=int, default=0, help='random seed (default 0)')
    parser.add_argument('--config-dir', metavar='DIR',
                        help='directory with figure_*.yaml (default: the package config)')
    return parser


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run the command line; return 0 on success, 1 without matplotlib, 2 on bad input."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.samples < 1:
        parser.error('--samples must be >= 1')
    if args.grid < 2:
        parser.error('--grid must be >= 2')
    if args.only and 'bag' in args.only and args.bag is None:
        parser.error('--only bag needs --bag BAG_DIR')
    try:
        written = render_figures(args.out_dir, args.only, args.samples, args.grid, args.bag,
                                 args.seed, args.config_dir)
    except MissingMatplotlib as error:
        print(f'{PROG}: error: {error}', file=sys.stderr)
        return 1
    except FiguresError as error:
        print(f'{PROG}: error: {error}', file=sys.stderr)
        return 2
    for path in written:
        print(path)
    return 0


if __name__ == '__main__':
    sys.exit(main())
