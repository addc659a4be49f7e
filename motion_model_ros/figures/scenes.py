"""
What the figures show: the book's motions, start poses and paths, and the noise of each figure.

The motions are constants; the noise comes from the ROS 2 parameter files ``config/figure_*.yaml``
that the node can load as well.
"""

from dataclasses import dataclass
import math
import os
from pathlib import Path
import sys
from typing import Dict, List, Optional, Sequence, Tuple, Union

import numpy as np
from numpy.typing import ArrayLike

from .. import params
from ..core.alphas import OdometryAlphas, OmniAlphas, VelocityAlphas
from ..core.angles import wrap_angle
from ..core.odometry_model import sample_motion_model_odometry
from ..core.omni_model import sample_motion_model_omni
from ..core.velocity_model import sample_motion_model_velocity
from .errors import FiguresError
from .grids import AlphasLike, Extent, mass_extent

#: Figure names for ``--only``, and the file each one writes.
FIGURE_FILES = {
    'velocity': 'velocity_model.png',
    'odometry': 'odometry_model.png',
    'omni': 'omni_model.png',
    'noise': 'noise_distributions.png',
    'path': 'path_belief.png',
    'bag': 'bag_cloud.png',
    'hero': 'hero.png',
}
FIGURES = tuple(FIGURE_FILES)

#: The models with one-step figures (the omni model's in the style of Figures 5.8/5.9).
MODEL_FIGURES = ('velocity', 'odometry', 'omni')
#: Alphas of each model's figure files.
ALPHA_COUNTS = {'velocity': 6, 'odometry': 4, 'omni': 5}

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

#: The omni model (Nav2's OmniMotionModel), in the style of Figures 5.8/5.9: a holonomic step
#: in the odometry frame of Figures 5.8/5.9, 1 m forward and 0.8 m to the left while turning
#: 0.8 rad, from the same start pose.
OMNI_START = ODOMETRY_START
OMNI_STEP = (1.0, 0.8, 0.8)  # (forward m, left m, rotation rad) in the odometry's start frame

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

#: Samples used to find the axes limits (the region holding the mass of all three settings).
EXTENT_SAMPLES = 20_000


@dataclass(frozen=True)
class FigureNoise:
    """The noise of one figure, read from a ROS 2 parameter file."""

    name: str
    model: str  # 'velocity', 'odometry' or 'omni'
    alphas: Union[VelocityAlphas, OdometryAlphas, OmniAlphas]
    path: Path


def default_config_dir() -> Path:
    """
    Return the directory holding ``figure_*.yaml``.

    Looked up in the source tree (``<repo>/config``), then in the installed share directory
    (``<prefix>/share/motion_model_ros/config``, also through ``ament_index_python`` when it is
    available). Raises ``FiguresError`` if none has the files.
    """
    candidates = [Path(__file__).resolve().parents[2] / 'config',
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


def load_figure_noise(name: str, config_dir: Optional[Union[str, os.PathLike[str]]] = None
                      ) -> FigureNoise:
    """
    Load ``config/figure_<name>.yaml`` (e.g. ``name='velocity_a'``) as a :class:`FigureNoise`.

    The file must set ``model`` and that model's ``<model>.alpha1 ..`` (6 for velocity, 4 for
    odometry, 5 for omni): the node's parameter names, read with rcl's precedence and checked
    like the node's (:mod:`~motion_model_ros.params`).
    """
    directory = Path(config_dir) if config_dir is not None else default_config_dir()
    path = directory / f'figure_{name}.yaml'
    try:  # read as the node reads its --params-file, checked by the node's specs
        given = params.parameters_for_node(params.read_parameter_file(path))
        values = params.resolve_parameters(given)
    except params.ParameterError as error:
        raise FiguresError(str(error)) from None
    model = values['model']
    if model not in ALPHA_COUNTS or 'model' not in given:
        raise FiguresError(f"{path}: parameter 'model' must be one of {MODEL_FIGURES}, "
                           f'got {given.get("model")!r}')
    count = ALPHA_COUNTS[model]
    names = [f'{model}.alpha{i}' for i in range(1, count + 1)]
    missing = [n for n in names if n not in given]
    if missing:
        raise FiguresError(f'{path}: missing parameters {missing}')
    alphas: Union[VelocityAlphas, OdometryAlphas, OmniAlphas]
    if model == 'velocity':
        alphas = VelocityAlphas(*(float(values[n]) for n in names))
    elif model == 'omni':
        alphas = OmniAlphas(*(float(values[n]) for n in names))
    else:
        alphas = OdometryAlphas(*(float(values[n]) for n in names))
    return FigureNoise(name, model, alphas, path)


# --- controls ---------------------------------------------------------------------------------

def compose(pose: ArrayLike, motion: ArrayLike) -> np.ndarray:
    """Return ``pose`` moved by ``(rot1, trans, rot2)`` (rad, m, rad): the odometry motion."""
    x, y, theta = (float(value) for value in np.asarray(pose, dtype=np.float64))
    rot1, trans, rot2 = (float(value) for value in np.asarray(motion, dtype=np.float64))
    heading = theta + rot1
    return np.array([x + trans * math.cos(heading), y + trans * math.sin(heading),
                     float(wrap_angle(heading + rot2))])


def odometry_control(motion: Sequence[float] = ODOMETRY_MOTION,
                     frame: Sequence[float] = ODOMETRY_FRAME) -> np.ndarray:
    """Return the odometry reading ``u_t = (odom_prev, odom_now)``, shape (2, 3)."""
    odom_prev = np.asarray(frame, dtype=np.float64)
    return np.stack([odom_prev, compose(odom_prev, motion)])


def omni_control(step: Sequence[float] = OMNI_STEP,
                 frame: Sequence[float] = ODOMETRY_FRAME) -> np.ndarray:
    """Return the omni figure's odometry ``(odom_prev, odom_now)``: ``step`` in ``frame``."""
    odom_prev = np.asarray(frame, dtype=np.float64)
    forward, left, rotation = (float(value) for value in step)
    c, s = math.cos(odom_prev[2]), math.sin(odom_prev[2])
    odom_now = odom_prev + [forward * c - left * s, forward * s + left * c, rotation]
    odom_now[2] = float(wrap_angle(odom_now[2]))
    return np.stack([odom_prev, odom_now])


def model_control(model: str) -> Tuple[np.ndarray, np.ndarray, Optional[float]]:
    """Return ``(u_t, x_prev, dt)`` of the one-step figures of ``model`` (dt None: odometry)."""
    if model == 'velocity':
        return np.array(VELOCITY_CONTROL), np.array(VELOCITY_START), VELOCITY_DT
    if model == 'odometry':
        return odometry_control(), np.array(ODOMETRY_START), None
    if model == 'omni':
        return omni_control(), np.array(OMNI_START), None
    raise ValueError(f'model must be one of {MODEL_FIGURES}, got {model!r}')


def sample_model(model: str, alphas: AlphasLike, count: int, rng: np.random.Generator,
                 distribution: str = 'normal') -> np.ndarray:
    """Return ``count`` samples (N, 3) of the one-step figures' motion of ``model``."""
    u_t, x_prev, dt = model_control(model)
    start = np.tile(x_prev, (int(count), 1))
    if model == 'velocity':
        return sample_motion_model_velocity(u_t, start, dt, alphas, rng, distribution)
    if model == 'omni':
        return sample_motion_model_omni(u_t, start, alphas, rng, distribution)
    return sample_motion_model_odometry(u_t, start, alphas, rng, distribution)


def model_extent(model: str, noises: Sequence[FigureNoise], seed: int = 0) -> Extent:
    """
    Return the axes limits shared by the panels of ``model``: they hold all settings' mass.

    The bounding box of :data:`EXTENT_SAMPLES` samples of every setting and the start pose,
    plus a 10 % margin: the mass outside it is below ~1/EXTENT_SAMPLES per setting.
    """
    rng = np.random.default_rng(seed)
    _, x_prev, _ = model_control(model)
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
    return sorted({round(p) for p in picks})


def path_belief(noise: FigureNoise, samples: int, seed: int = 0,
                odometry: Optional[np.ndarray] = None, snapshots: int = PATH_SNAPSHOTS
                ) -> Tuple[np.ndarray, Dict[int, np.ndarray]]:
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
