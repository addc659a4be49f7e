"""Densities of the motion models on an x-y grid, the heading marginalised (numpy only)."""

import math
from typing import Optional, Sequence, Tuple, Union

import numpy as np
from numpy.typing import ArrayLike

from ..core.alphas import OdometryAlphas, OmniAlphas, VelocityAlphas
from ..core.odometry_model import motion_model_odometry, odometry_deltas, odometry_variances
from ..core.omni_model import motion_model_omni, omni_deltas, omni_variances
from ..core.velocity_model import motion_model_velocity, velocity_variances

#: Slices of the heading grid: at least (so that the density is smooth in theta for any
#: user-supplied noise) and at most (memory and time bound, see :func:`heading_grid`).
MIN_HEADINGS = 64
MAX_HEADINGS = 4096

AlphasLike = Union[VelocityAlphas, OdometryAlphas, OmniAlphas, Sequence[float]]
Extent = Tuple[float, float, float, float]


def heading_std(model: str, alphas: AlphasLike, u_t: ArrayLike, dt: Optional[float] = None,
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
    and ``trans_hat >= trans/2``, i.e. wherever the mass is for errors below ~50 %. Omni: the
    rotation error (``sqrt(alpha1 r^2 + alpha2 t^2)``, the same for every position).
    """
    if model == 'velocity':
        if dt is None:
            raise ValueError('the velocity model needs dt')
        u_t = np.asarray(u_t, dtype=np.float64)
        var_gamma = velocity_variances(u_t[0], u_t[1], alphas)[2]
        return float(np.sqrt(var_gamma)) * float(dt)
    u_t = np.asarray(u_t, dtype=np.float64)
    if model == 'omni':
        _, step, rot = omni_deltas(u_t[0], u_t[1])
        return float(np.sqrt(omni_variances(step, rot, alphas)[1]))  # type: ignore[arg-type]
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


def cell_centres(extent: Extent,
                 grid: Union[int, Sequence[int]]) -> Tuple[np.ndarray, np.ndarray]:
    """Return the cell centres ``(xs, ys)`` (m) of an ``nx x ny`` grid over ``extent``."""
    nx, ny = _grid_shape(grid)
    xmin, xmax, ymin, ymax = (float(e) for e in extent)
    if not (xmax > xmin and ymax > ymin):
        raise ValueError(f'extent must be (xmin, xmax, ymin, ymax) with min < max, got {extent}')
    xs = xmin + (np.arange(nx) + 0.5) * ((xmax - xmin) / nx)
    ys = ymin + (np.arange(ny) + 0.5) * ((ymax - ymin) / ny)
    return xs, ys


def density_grid_xy(model: str, alphas: AlphasLike, u_t: ArrayLike, x_prev: ArrayLike,
                    extent: Extent, grid: Union[int, Sequence[int]], *,
                    dt: Optional[float] = None, headings: Optional[int] = None,
                    distribution: str = 'normal', variance_from: str = 'control',
                    chunk_points: int = 1 << 20) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """
    Return the density ``p(x_t, y_t | u_t, x_prev)`` (1/m^2) of a motion model on an x-y grid.

    The density over poses (``motion_model_velocity`` / ``motion_model_odometry`` with
    ``jacobian=True``, 1/(m^2 rad)) is evaluated at every cell centre and every heading of
    :func:`heading_grid` and summed over the headings times their spacing: the marginal over
    ``theta``, as the book's Figures 5.3 and 5.8 project the density into x-y space.

    :param model: ``'velocity'``, ``'odometry'`` or ``'omni'``.
    :param alphas: that model's noise (6, 4 or 5 numbers, or the alphas object).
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
        elif model == 'omni':
            density = motion_model_omni(poses, u_t, x_prev, alphas, distribution,
                                        jacobian=True)
        else:
            raise ValueError(f"model must be 'velocity', 'odometry' or 'omni', got {model!r}")
        total += np.sum(density, axis=0)
    return xs, ys, total * (2.0 * math.pi / thetas.size)


def grid_mass(xs: np.ndarray, ys: np.ndarray, density: np.ndarray) -> float:
    """Return the probability on the grid: the density's sum times the cell area."""
    return float(np.sum(density) * (xs[1] - xs[0]) * (ys[1] - ys[0]))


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
