"""
Maximum-likelihood calibration of the motion models' alphas from data (ROS-free: numpy, scipy).

Given intervals of (control, true relative motion) -- odometry poses or velocity commands against
reference poses from motion capture, SLAM or a simulator -- the maximum-likelihood alphas
maximise the summed log-density of the model over all intervals. The density is the one the
node's samplers draw from: Table 5.6 with the variances taken from the control
(``variance_from='control'``, the exact density of the odometry sampler) and Table 5.1 / 5.3 for
the velocity model, with normal or triangular noise.

The three error variables of an interval do not depend on the alphas, and the variances are
linear in them (``var = F @ alpha``). :class:`NoiseProblem` therefore holds, per interval, the
errors and the ``(3, p)`` matrix ``F``, both computed with the core's own
``odometry_deltas`` / ``odometry_variances`` / ``velocity_inverse`` / ``velocity_variances``
over all intervals at once; every evaluation of the log-likelihood and its analytic gradient
is a few whole-array operations (no loop over intervals). The optimiser is L-BFGS-B in
``s = log(alpha)`` with a lower bound (``alpha = 0`` is legal: an alpha at the bound is reported
with a profile-likelihood upper limit), from several starts (a moment estimate, the Nav2
defaults and two scaled starts). Uncertainty: the inverse Hessian of the log-likelihood in
``log(alpha)`` space (numerical, from the analytic gradient), plus a sandwich estimate that
stays honest when the model is wrong.

Real data is not the model. The pipeline (:func:`calibrate_odometry`,
:func:`calibrate_velocity`) aligns the streams (SE(2) interpolation of the reference to the
control's stamps, optional time offset), cuts intervals exactly like the node (update gates
``update_min_d`` / ``update_min_a``, or the velocity model's update grid), drops and counts what
cannot be used (reference gaps, odometry jumps, standing still, ill-conditioned inverses),
estimates the systematic errors a zero-mean model cannot represent (translation and rotation
scale, heading offset and lever arm of the reference, offsets at rest, time offset), optionally
corrects the reference for them, fits with an outlier component (a mixture with a broad uniform
density, so that slips and kidnappings do not drag the fit), and evaluates the fit on held-out
blocks of intervals against the Nav2 defaults: log-likelihood and coverage of the predicted
cloud's 50/90/99 % regions, split by kind of motion.

Units: metres, radians, seconds; alphas in the units of :mod:`motion_model_ros.alphas`.
"""

from collections import Counter
from dataclasses import dataclass, field
import math
import time
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np
from scipy import optimize, special, stats

from .core.alphas import OdometryAlphas, VelocityAlphas
from .core.angles import wrap_angle
from .core.noise import check_distribution, log_prob, standard_noise
from .core.odometry_model import (DEFAULT_MIN_TRANSLATION, odometry_deltas,
                                  odometry_variances)
from .core.velocity_model import velocity_inverse, velocity_variances
from .params import ALPHA_MAX  # the node's limit: every fitted file loads

#: Nav2 AMCL's default for every alpha: the baseline the fit is compared against.
NAV2_DEFAULT_ALPHA = 0.2
#: Lower bound of every fitted alpha (``s = log(alpha) >= log(ALPHA_MIN)``); an alpha at the
#: bound is reported as consistent with 0.
ALPHA_MIN = 1e-9
#: Smallest systematic errors worth reporting as significant or correcting: lever arm (m),
#: heading offset (rad), relative scale error.
LEVER_ARM_MINIMUM = 0.002
HEADING_MINIMUM = 0.002
SCALE_MINIMUM = 0.002
#: Kinds of motion of an interval (by its control), for the coverage tables.
KINDS = ('driving', 'turning', 'still')
#: Levels of the predicted cloud's regions whose coverage is reported.
LEVELS = (0.5, 0.9, 0.99)

ERROR_NAMES = {
    'odometry': ('rot1 (rad)', 'trans (m)', 'rot2 (rad)'),
    'velocity': ('v (m/s)', 'omega (rad/s)', 'gamma (rad/s)'),
}
ALPHA_UNITS = {
    'odometry': ('rad^2/rad^2', 'rad^2/m^2', 'm^2/m^2', 'm^2/rad^2'),
    'velocity': ('m^2/s^2 per (m/s)^2', 'm^2/s^2 per (rad/s)^2', 'rad^2/s^2 per (m/s)^2',
                 'rad^2/s^2 per (rad/s)^2', 'rad^2/s^2 per (m/s)^2', 'rad^2/s^2 per (rad/s)^2'),
}

_SQRT6 = math.sqrt(6.0)
_LOG6 = math.log(6.0)
_LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)
_TRIANGULAR_EDGE = 1e-3  # relative margin at the support's edge below which log p is linear
_ONE_SIDED_95 = 0.5 * stats.norm.ppf(0.95) ** 2  # log-likelihood drop of a 95 % upper limit


class CalibrationError(ValueError):
    """Input data that cannot be calibrated (too few intervals, no overlap, bad streams)."""


# --- SE(2) ------------------------------------------------------------------------------------

def se2_relative(pose_a, pose_b) -> np.ndarray:
    """
    Return ``pose_b`` in the frame of ``pose_a``: ``(forward m, left m, turn rad)``, ``(..., 3)``.

    Broadcasts over leading axes; the turn is wrapped into ``[-pi, pi)``.
    """
    pose_a = np.asarray(pose_a, dtype=np.float64)
    pose_b = np.asarray(pose_b, dtype=np.float64)
    dx = pose_b[..., 0] - pose_a[..., 0]
    dy = pose_b[..., 1] - pose_a[..., 1]
    c, s = np.cos(pose_a[..., 2]), np.sin(pose_a[..., 2])
    return np.stack([c * dx + s * dy, c * dy - s * dx,
                     wrap_angle(pose_b[..., 2] - pose_a[..., 2])], axis=-1)


def se2_compose(pose, delta) -> np.ndarray:
    """Return ``pose * delta`` (``delta`` in ``pose``'s frame), ``(..., 3)``, theta wrapped."""
    pose = np.asarray(pose, dtype=np.float64)
    delta = np.asarray(delta, dtype=np.float64)
    c, s = np.cos(pose[..., 2]), np.sin(pose[..., 2])
    return np.stack([pose[..., 0] + c * delta[..., 0] - s * delta[..., 1],
                     pose[..., 1] + s * delta[..., 0] + c * delta[..., 1],
                     wrap_angle(pose[..., 2] + delta[..., 2])], axis=-1)


def _sin_over(x: np.ndarray) -> np.ndarray:
    """Return ``sin(x) / x`` (1 at 0)."""
    with np.errstate(invalid='ignore', divide='ignore'):
        return np.where(np.abs(x) < 1e-6, 1.0 - x * x / 6.0, np.sin(x) / x)


def _one_minus_cos_over(x: np.ndarray) -> np.ndarray:
    """Return ``(1 - cos(x)) / x`` (0 at 0)."""
    with np.errstate(invalid='ignore', divide='ignore'):
        return np.where(np.abs(x) < 1e-6, 0.5 * x, (1.0 - np.cos(x)) / x)


def se2_interpolate(pose_a, pose_b, fraction) -> np.ndarray:
    """
    Interpolate along the SE(2) geodesic (constant twist) from ``pose_a`` to ``pose_b``.

    ``fraction`` 0 gives ``pose_a``, 1 gives ``pose_b``; a robot moving on a circular arc at
    constant speed is interpolated exactly. Broadcasts; ``(..., 3)``.
    """
    delta = se2_relative(pose_a, pose_b)
    w = delta[..., 2]
    half = 0.5 * w
    # twist (vx, vy) with exp(twist) = delta: V(w)^-1 (dx, dy), V^-1 = [[A, B], [-B, A]]
    with np.errstate(invalid='ignore', divide='ignore'):
        a = np.where(np.abs(half) < 1e-6, 1.0 - half * half / 3.0,
                     half * np.cos(half) / np.sin(half))
    vx = a * delta[..., 0] + half * delta[..., 1]
    vy = -half * delta[..., 0] + a * delta[..., 1]
    fraction = np.asarray(fraction, dtype=np.float64)
    ws = w * fraction
    sx, sy = vx * fraction, vy * fraction
    p, q = _sin_over(ws), _one_minus_cos_over(ws)
    step = np.stack([p * sx - q * sy, q * sx + p * sy, ws], axis=-1)
    return se2_compose(pose_a, step)


# --- streams ----------------------------------------------------------------------------------

def _clean_stream(stamps: np.ndarray, values: np.ndarray, notes: Dict[str, int],
                  keep: str) -> Tuple[np.ndarray, np.ndarray, Dict[str, int]]:
    """
    Drop non-finite rows, sort by stamp, drop duplicate stamps; count what was removed.

    :param keep: ``'first'`` or ``'last'``: which of the rows with one stamp stays.
    """
    notes = Counter(notes)
    finite = np.isfinite(stamps) & np.all(np.isfinite(values), axis=1)
    if not np.all(finite):
        notes['non_finite'] += int(np.count_nonzero(~finite))
    stamps, values = stamps[finite], values[finite]
    if np.any(np.diff(stamps) < 0.0):
        notes['out_of_order'] += int(np.count_nonzero(np.diff(stamps) < 0.0))
        order = np.argsort(stamps, kind='stable')
        stamps, values = stamps[order], values[order]
    same = np.diff(stamps) == 0.0
    duplicate = np.concatenate([[False], same] if keep == 'first' else [same, [False]])
    if np.any(duplicate):
        notes['duplicate_stamp'] += int(np.count_nonzero(duplicate))
        stamps, values = stamps[~duplicate], values[~duplicate]
    return stamps, values, dict(notes)


@dataclass(frozen=True)
class PoseStream:
    """
    Timestamped planar poses.

    ``stamps``: ``(n,)`` seconds on one clock; ``poses``: ``(n, 3)`` ``(x m, y m, yaw rad)``.
    Rows with a non-finite value are dropped, the rest sorted by stamp and duplicate stamps
    dropped; :attr:`notes` counts what was removed.
    """

    stamps: np.ndarray
    poses: np.ndarray
    notes: Dict[str, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        stamps = np.asarray(self.stamps, dtype=np.float64).reshape(-1)
        poses = np.asarray(self.poses, dtype=np.float64)
        if poses.ndim != 2 or poses.shape[1] != 3 or poses.shape[0] != stamps.shape[0]:
            raise CalibrationError(f'a pose stream needs stamps (n,) and poses (n, 3), got '
                                   f'{stamps.shape} and {poses.shape}')
        stamps, poses, notes = _clean_stream(stamps, poses, self.notes, keep='first')
        poses = poses.copy()
        poses[:, 2] = wrap_angle(poses[:, 2])
        object.__setattr__(self, 'stamps', stamps)
        object.__setattr__(self, 'poses', poses)
        object.__setattr__(self, 'notes', notes)

    def __len__(self) -> int:
        """Return the number of poses."""
        return int(self.stamps.shape[0])


@dataclass(frozen=True)
class VelocityStream:
    """
    Timestamped velocities: commands (``cmd_vel``) or measured velocities (odometry twist).

    ``stamps``: ``(n,)`` seconds; ``velocities``: ``(n, 2)`` ``(v m/s, omega rad/s)``, each in
    force from its stamp until the next one (or ``cmd_vel_timeout`` later), as in the node.
    Cleaned like :class:`PoseStream`.
    """

    stamps: np.ndarray
    velocities: np.ndarray
    notes: Dict[str, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        stamps = np.asarray(self.stamps, dtype=np.float64).reshape(-1)
        velocities = np.asarray(self.velocities, dtype=np.float64)
        if velocities.ndim != 2 or velocities.shape[1] != 2 or \
                velocities.shape[0] != stamps.shape[0]:
            raise CalibrationError(f'a velocity stream needs stamps (n,) and velocities (n, 2), '
                                   f'got {stamps.shape} and {velocities.shape}')
        # of two commands with one stamp, the newest one wins
        stamps, velocities, notes = _clean_stream(stamps, velocities, self.notes, keep='last')
        object.__setattr__(self, 'stamps', stamps)
        object.__setattr__(self, 'velocities', velocities.copy())
        object.__setattr__(self, 'notes', notes)

    def __len__(self) -> int:
        """Return the number of velocities."""
        return int(self.stamps.shape[0])


#: Why a query of :func:`interpolate_poses` failed.
INTERPOLATION_REASONS = {1: 'outside_reference', 2: 'reference_gap'}


def interpolate_poses(stream: PoseStream, query, max_gap: float) -> Tuple[np.ndarray, np.ndarray]:
    """
    Interpolate a pose stream at the ``query`` stamps (s) along SE(2) geodesics.

    :param max_gap: longest gap between two reference samples (s) to interpolate across.
    :return: ``(poses (m, 3), code (m,))``; ``code`` 0 is valid, otherwise a key of
        :data:`INTERPOLATION_REASONS` (the pose is then NaN).
    """
    query = np.asarray(query, dtype=np.float64).reshape(-1)
    stamps, poses = stream.stamps, stream.poses
    out = np.full((query.shape[0], 3), np.nan)
    code = np.ones(query.shape[0], dtype=np.int8)
    if len(stream) == 0:
        return out, code
    j = np.searchsorted(stamps, query, side='right') - 1
    exact_last = query == stamps[-1]
    j = np.where(exact_last, len(stream) - 2, j)
    inside = (j >= 0) & (j < len(stream) - 1)
    if len(stream) == 1:
        inside = np.zeros_like(inside)
        out[exact_last] = poses[0]
        code[exact_last] = 0
    jc = np.clip(j, 0, max(len(stream) - 2, 0))
    if len(stream) >= 2:
        gap = stamps[jc + 1] - stamps[jc]
        ok = inside & (gap <= max_gap)
        code[inside & ~ok] = 2
        fraction = (query - stamps[jc]) / gap
        values = se2_interpolate(poses[jc], poses[jc + 1], fraction)
        out[ok] = values[ok]
        code[ok] = 0
    return out, code


def estimate_reference_jitter(stream: PoseStream, rest_start=None, rest_end=None) -> float:
    """
    Estimate the reference's position noise (m, per axis).

    With at least 10 rest pairs (``rest_start``, ``rest_end``: ``(m, 3)`` reference poses at
    the two ends of intervals in which the control stood still), from their displacements
    (variance ``2 sigma^2`` per axis). Otherwise from the stream's sample-to-sample roughness:
    the residual of each position from the SE(2) interpolation of its two neighbours has
    variance ``1.5 sigma^2`` plus a term from changes of velocity, negligible at mocap rates
    but not at 10 Hz. Both median based, so creeping and dropouts do not inflate them.
    """
    if rest_start is not None and len(rest_start) >= 10:
        moved = np.concatenate([rest_end[:, 0] - rest_start[:, 0],
                                rest_end[:, 1] - rest_start[:, 1]])
        return float(1.4826 * np.median(np.abs(moved)) / math.sqrt(2.0))
    if len(stream) < 3:
        return 0.0
    t, p = stream.stamps, stream.poses
    fraction = (t[1:-1] - t[:-2]) / (t[2:] - t[:-2])
    middle = se2_interpolate(p[:-2], p[2:], fraction)
    residual = np.concatenate([p[1:-1, 0] - middle[:, 0], p[1:-1, 1] - middle[:, 1]])
    return float(1.4826 * np.median(np.abs(residual)) / math.sqrt(1.5))


# --- the noise-space problem ------------------------------------------------------------------

@dataclass
class NoiseProblem:
    """
    Errors and variance features of intervals, the sufficient data of the alpha fit.

    ``errors``: ``(n, 3)`` the model's three error variables per interval (odometry: rot1 rad,
    trans m, rot2 rad; velocity: v m/s, omega rad/s, gamma rad/s), control minus the value the
    reference implies. ``features``: ``(n, 3, p)`` with ``variance = features @ alphas``.
    ``outlier_box``: half-widths of the uniform outlier density over the errors (3,).
    ``dt``: the velocity model's interval (s). ``alternative``: ``(n, 3)`` errors of a second
    preimage of the same motion (odometry: the sampler maps ``(rot1, trans, rot2)`` and
    ``(rot1 + pi, -trans, rot2 - pi)`` to the same pose), whose density adds to the first.
    """

    model: str
    errors: np.ndarray
    features: np.ndarray
    outlier_box: np.ndarray
    dt: Optional[float] = None
    alternative: Optional[np.ndarray] = None

    def __len__(self) -> int:
        """Return the number of intervals."""
        return int(self.errors.shape[0])

    @property
    def n_alphas(self) -> int:
        """Return 4 (odometry) or 6 (velocity)."""
        return int(self.features.shape[2])

    @property
    def log_outlier_density(self) -> float:
        """Log of the uniform outlier density over the error box (same units as the model)."""
        return float(-np.sum(np.log(2.0 * self.outlier_box)))

    def subset(self, index) -> 'NoiseProblem':
        """Return the intervals selected by ``index`` (mask or indices), same outlier box."""
        alternative = None if self.alternative is None else self.alternative[index]
        return NoiseProblem(self.model, self.errors[index], self.features[index],
                            self.outlier_box, self.dt, alternative)

    def error_sets(self) -> List[np.ndarray]:
        """Return the error arrays of all preimages (one or two ``(n, 3)`` arrays)."""
        return [self.errors] if self.alternative is None else [self.errors, self.alternative]

    def variances(self, alphas) -> np.ndarray:
        """
        Return the ``(n, 3)`` variances of the error variables for ``alphas``.

        ``alphas`` is ``(p,)`` or one row per interval ``(n, p)``.
        """
        alphas = np.asarray(alphas, dtype=np.float64)
        if alphas.ndim == 2:
            return np.einsum('nkj,nj->nk', self.features, alphas)
        return self.features @ alphas

    def impossible(self) -> np.ndarray:
        """Intervals with an error whose variance is identically 0 (no alphas explain them)."""
        dead = ~np.any(self.features != 0.0, axis=2)
        bad = np.any(dead & (self.errors != 0.0), axis=1)
        if self.alternative is not None:
            bad &= np.any(dead & (self.alternative != 0.0), axis=1)
        return bad


def _outlier_box(errors: np.ndarray, minimum) -> np.ndarray:
    widest = np.max(np.abs(errors), axis=0) * 1.01 if errors.size else np.zeros(3)
    return np.maximum(np.asarray(minimum, dtype=np.float64), widest)


def odometry_problem(u, x_prev, x_t, *, min_translation: float = DEFAULT_MIN_TRANSLATION,
                     fold_reverse: bool = True,
                     reference_min_translation: float = 0.0) -> NoiseProblem:
    """
    Build the odometry model's problem from odometry pose pairs and reference poses.

    ``u`` ``(n, 2, 3)``: odometry pose pairs; ``x_prev``, ``x_t`` ``(n, 3)``: reference poses
    (m, rad) at the same instants.

    Errors are ``wrap(rot1 - rot1_hat)``, ``trans - trans_hat``, ``wrap(rot2 - rot2_hat)``
    exactly as in :func:`~motion_model_ros.odometry_model.log_motion_model_odometry`, and the
    variances are those of the sampler (from the control's deltas, ``variance_from='control'``).
    The sampler draws ``trans_hat = trans - noise``, which is negative whenever the noise
    exceeds the translation (rotation in place: half the time); the core's density, which
    decomposes every motion with ``trans_hat >= 0``, misses that preimage. The problem keeps it
    as :attr:`NoiseProblem.alternative` (``(rot1_hat + pi, -trans_hat, rot2_hat - pi)``, or
    ``(0, -trans_hat, rot2_hat)`` below ``min_translation``), so that the likelihood is the
    sampler's exact density; where the translation is much larger than its noise the second
    term vanishes and the density is the core's.

    :param min_translation: the node's setting (m), applied to the control as the sampler does.
    :param reference_min_translation: the same rule for the reference's motion (m). The
        sampler never applies it to what it draws, so the exact density uses 0 (the
        default): a reference that moved 5 mm sideways while the odometry turned in place is
        then, correctly, far outside the cloud. ``min_translation`` gives the core's lenient
        ``log_motion_model_odometry`` decomposition, which folds such motion into ``trans``.
    """
    u = np.asarray(u, dtype=np.float64)
    x_prev = np.asarray(x_prev, dtype=np.float64)
    x_t = np.asarray(x_t, dtype=np.float64)
    if u.ndim != 3 or u.shape[1:] != (2, 3) or x_prev.shape != (u.shape[0], 3) or \
            x_t.shape != x_prev.shape:
        raise CalibrationError(f'odometry intervals need u (n, 2, 3), x_prev and x_t (n, 3); '
                               f'got {u.shape}, {x_prev.shape}, {x_t.shape}')
    rot1, trans, rot2 = odometry_deltas(u[:, 0], u[:, 1], min_translation)
    rot1_hat, trans_hat, rot2_hat = odometry_deltas(x_prev, x_t, reference_min_translation)
    errors = np.stack([wrap_angle(rot1 - rot1_hat), trans - trans_hat,
                       wrap_angle(rot2 - rot2_hat)], axis=1)
    small = trans_hat < reference_min_translation
    alt_rot1 = np.where(small, rot1_hat, wrap_angle(rot1_hat + math.pi))
    alt_rot2 = np.where(small, rot2_hat, wrap_angle(rot2_hat - math.pi))
    alternative = np.stack([wrap_angle(rot1 - alt_rot1), trans + trans_hat,
                            wrap_angle(rot2 - alt_rot2)], axis=1)
    features = np.empty((u.shape[0], 3, 4))
    for j in range(4):
        unit = np.zeros(4)
        unit[j] = 1.0
        features[:, :, j] = np.stack(odometry_variances(rot1, trans, rot2, unit, fold_reverse),
                                     axis=1)
    return NoiseProblem('odometry', errors, features,
                        _outlier_box(errors, (math.pi, 1.0, math.pi)), None, alternative)


def velocity_problem(u, dt: float, x_prev, x_t, *, piece_controls=None,
                     piece_weights=None) -> NoiseProblem:
    """
    Build the velocity model's problem from controls and reference poses.

    ``u`` ``(n, 2)``: controls (m/s, rad/s) held for ``dt`` seconds from ``x_prev`` to ``x_t``
    ``(n, 3)`` (reference poses, m and rad).

    Errors are ``v - v_hat``, ``omega - omega_hat`` and ``-gamma_hat`` with
    :func:`~motion_model_ros.velocity_model.velocity_inverse`, as in
    :func:`~motion_model_ros.velocity_model.log_motion_model_velocity`. An interval in which the
    node applies several constant-velocity pieces (commands changing inside the update period)
    is described by ``piece_controls`` ``(n, P, 2)`` and ``piece_weights`` ``(n, P)`` =
    ``(piece duration / dt)^2``: the node draws independent noise per piece, so to first order
    the interval's errors have variance ``sum_p weight_p var(u_p)`` (and ``u`` is the
    duration-weighted mean control). Without pieces this is exactly the core's density.
    """
    u = np.asarray(u, dtype=np.float64)
    x_prev = np.asarray(x_prev, dtype=np.float64)
    x_t = np.asarray(x_t, dtype=np.float64)
    if u.ndim != 2 or u.shape[1] != 2 or x_prev.shape != (u.shape[0], 3) or \
            x_t.shape != x_prev.shape:
        raise CalibrationError(f'velocity intervals need u (n, 2), x_prev and x_t (n, 3); got '
                               f'{u.shape}, {x_prev.shape}, {x_t.shape}')
    dt = float(dt)
    if not (math.isfinite(dt) and dt > 0.0):
        raise CalibrationError(f'dt must be > 0 s, got {dt}')
    v_hat, omega_hat, gamma_hat = velocity_inverse(x_t, x_prev, dt)
    errors = np.stack([u[:, 0] - v_hat, u[:, 1] - omega_hat, -np.asarray(gamma_hat)], axis=1)
    if piece_controls is None:
        piece_controls = u[:, None, :]
        piece_weights = np.ones((u.shape[0], 1))
    piece_controls = np.asarray(piece_controls, dtype=np.float64)
    piece_weights = np.asarray(piece_weights, dtype=np.float64)
    features = np.zeros((u.shape[0], 3, 6))
    for j in range(6):
        unit = np.zeros(6)
        unit[j] = 1.0
        per_piece = velocity_variances(piece_controls[..., 0], piece_controls[..., 1], unit)
        features[:, :, j] = np.stack([np.sum(piece_weights * var, axis=1) for var in per_piece],
                                     axis=1)
    return NoiseProblem('velocity', errors, features,
                        _outlier_box(errors, (1.0, math.pi / dt, math.pi / dt)), dt)


# --- log-likelihood ---------------------------------------------------------------------------

def interval_log_likelihood(problem: NoiseProblem, alphas, distribution: str = 'normal'
                            ) -> np.ndarray:
    """
    Log-density of each interval's errors under ``alphas``, with the core's ``noise.log_prob``.

    ``alphas``: ``(p,)`` or ``(n, p)``. The densities of the preimages add (see
    :func:`odometry_problem`). Units: log of 1/(rad^2 m) (odometry) or 1/((m/s)(rad/s)^2)
    (velocity): the density over the error variables, which for the odometry model (variances
    from the control) and for the velocity model differs from the density over poses by an
    alpha-independent Jacobian. A component whose variance is identically zero contributes
    nothing if its error is zero and makes the preimage impossible otherwise.
    """
    variances = problem.variances(alphas)
    dead = ~np.any(problem.features != 0.0, axis=2)
    safe = np.where(dead, 1.0, variances)
    totals = []
    for errors in problem.error_sets():
        terms = log_prob(errors, safe, distribution)
        terms = np.where(dead, np.where(errors == 0.0, 0.0, -np.inf), terms)
        with np.errstate(invalid='ignore'):
            totals.append(np.sum(terms, axis=1))
    return totals[0] if len(totals) == 1 else np.logaddexp(*totals)


def noise_statistic(problem: NoiseProblem, alphas) -> np.ndarray:
    """
    Sum of the squared standardised errors of each interval (dimensionless, ``(n,)``).

    Chi-square with 3 degrees of freedom for normal noise; for triangular noise see
    :func:`region_threshold`. The truth is inside the cloud's ``p``-region iff it is below
    ``region_threshold(distribution, p)``. With two preimages, the smaller statistic (the
    other preimage is, but for rotation in place with enormous rotation noise, many standard
    deviations away). ``alphas``: ``(p,)`` or ``(n, p)``.
    """
    variances = problem.variances(alphas)
    result = None
    for errors in problem.error_sets():
        e2 = np.square(errors)
        with np.errstate(divide='ignore', invalid='ignore'):
            z2 = np.sum(np.where(e2 == 0.0, 0.0, e2 / variances), axis=1)
        result = z2 if result is None else np.minimum(result, z2)
    return result


_THRESHOLD_CACHE: Dict[Tuple[str, float], float] = {}


def region_threshold(distribution: str, level: float) -> float:
    """
    Return the ``level``-quantile of the noise statistic (dimensionless).

    Chi-square(3) for normal noise; for triangular noise from 400 000 draws of the core's
    standardised triangular sampler (fixed seed; the quantile's Monte Carlo error shifts a
    coverage by less than 0.02 percentage points).
    """
    check_distribution(distribution)
    if distribution != 'triangular':
        return float(stats.chi2.ppf(level, 3))
    key = (distribution, float(level))
    if key not in _THRESHOLD_CACHE:
        draws = standard_noise(np.random.default_rng(20240607), 'triangular', (3, 400_000))
        _THRESHOLD_CACHE[key] = float(np.quantile(np.sum(draws * draws, axis=0), level))
    return _THRESHOLD_CACHE[key]


class _ErrorSet:
    """Per-component log-density of one preimage's errors as a function of the variance."""

    def __init__(self, errors: np.ndarray, active: np.ndarray, triangular: bool) -> None:
        self.active = active
        self.triangular = triangular
        self.e2 = np.where(active, np.square(errors), 0.0)
        if triangular:
            self.a = np.sqrt(self.e2)
            self.v0 = self.e2 * (1.0 + _TRIANGULAR_EDGE) / 6.0
            with np.errstate(divide='ignore', invalid='ignore'):
                b0 = np.sqrt(self.v0)
                g0 = self.a * (math.sqrt(1.0 + _TRIANGULAR_EDGE) - 1.0)
                self.l0 = np.where(self.a > 0, np.log(g0) - _LOG6 - np.log(self.v0), 0.0)
                self.d0 = np.where(self.a > 0, _SQRT6 / (2.0 * b0 * g0) - 1.0 / self.v0, 0.0)

    def terms(self, var: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        """
        Return ``(log p, d log p / d var)`` per component, ``(n, 3)`` each.

        Triangular noise: below ``(1 + 1e-3) e^2 / 6`` (just inside the support's edge) the
        log-density continues linearly (C1), so that the line search never meets ``-inf``;
        the optimum lies inside the support for data the model can produce.
        """
        with np.errstate(divide='ignore', invalid='ignore', over='ignore'):
            if not self.triangular:
                inv = 1.0 / var
                log_p = -0.5 * (self.e2 * inv + np.log(var)) - _LOG_SQRT_2PI
                d_log_p = 0.5 * (self.e2 * inv - 1.0) * inv
            else:
                inside = var > self.v0
                b = np.sqrt(var)
                g = _SQRT6 * b - self.a
                log_in = np.log(g) - _LOG6 - np.log(var)
                d_in = _SQRT6 / (2.0 * b * g) - 1.0 / var
                log_p = np.where(inside, log_in, self.l0 + self.d0 * (var - self.v0))
                d_log_p = np.where(inside, d_in, self.d0)
        return log_p * self.active, d_log_p * self.active


class _Objective:
    """Mean negative log-likelihood of a problem in ``theta = (log alphas[, logit eps])``."""

    def __init__(self, problem: NoiseProblem, distribution: str, robust: bool) -> None:
        self.problem = problem
        triangular = check_distribution(distribution) == 'triangular'
        self.robust = robust
        self.n = len(problem)
        self.p = problem.n_alphas
        self.features = problem.features
        active = np.any(problem.features != 0.0, axis=2)
        self.offset = (~active).astype(np.float64)  # variance 1 where none exists
        self.sets = [_ErrorSet(errors, active, triangular) for errors in problem.error_sets()]
        self.log_q = problem.log_outlier_density
        self.evaluations = 0

    def _model(self, alphas: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        """Return the model's log-density per interval and ``d/d var`` per component."""
        var = self.features @ alphas + self.offset
        log_p, d_log_p = self.sets[0].terms(var)
        model = np.sum(log_p, axis=1)
        if len(self.sets) == 2:
            log_p2, d_log_p2 = self.sets[1].terms(var)
            model2 = np.sum(log_p2, axis=1)
            both = np.logaddexp(model, model2)
            with np.errstate(invalid='ignore'):
                first = np.exp(model - both)
            first = np.where(np.isfinite(first), first, 1.0)
            d_log_p = first[:, None] * d_log_p + (1.0 - first)[:, None] * d_log_p2
            model = both
        return model, d_log_p

    def _mixture(self, theta: np.ndarray, model: np.ndarray
                 ) -> Tuple[np.ndarray, np.ndarray]:
        if not self.robust:
            return model, np.ones(self.n)
        t = theta[self.p]
        log_keep, log_eps = -np.logaddexp(0.0, t), -np.logaddexp(0.0, -t)
        total = np.logaddexp(log_keep + model, log_eps + self.log_q)
        return total, np.exp(log_keep + model - total)

    def per_interval(self, theta: np.ndarray) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return ``(L_i (n,), scores (n, len(theta)), model weight r_i (n,))``."""
        alphas = np.exp(theta[:self.p])
        model, d_log_p = self._model(alphas)
        total, weight = self._mixture(theta, model)
        scores = np.empty((self.n, theta.shape[0]))
        scores[:, :self.p] = np.einsum('nk,nkj->nj', d_log_p * weight[:, None],
                                       self.features) * alphas
        if self.robust:
            scores[:, self.p] = (1.0 - weight) - special.expit(theta[self.p])
        return total, scores, weight

    def __call__(self, theta: np.ndarray) -> Tuple[float, np.ndarray]:
        """Return the mean negative log-likelihood and its gradient."""
        self.evaluations += 1
        alphas = np.exp(theta[:self.p])
        model, d_log_p = self._model(alphas)
        total, weight = self._mixture(theta, model)
        gradient = np.empty(theta.shape[0])
        gradient[:self.p] = np.einsum('nk,nkj->j', d_log_p * weight[:, None],
                                      self.features) * alphas
        if self.robust:
            gradient[self.p] = np.sum(1.0 - weight) - self.n * special.expit(theta[self.p])
        value = -float(np.sum(total)) / self.n
        if not math.isfinite(value):
            return 1e300, np.zeros_like(theta)
        return value, -gradient / self.n


# --- the fit ----------------------------------------------------------------------------------

@dataclass
class AlphaFit:
    """
    Result of :func:`fit_alphas`.

    ``alphas``: the maximum-likelihood alphas; ``covariance``: inverse Hessian of the
    log-likelihood in ``log(alpha)`` space (rows of alphas at the bound are NaN);
    ``sandwich``: the misspecification-robust ``H^-1 J H^-1``; ``upper_limits``: one-sided
    95 % profile-likelihood upper limits of the alphas at the bound (NaN elsewhere);
    ``outlier_fraction``: the mixture weight of the outlier component; ``outliers``: mask of
    the intervals more likely outliers than not; ``log_likelihood``: of the fitted objective
    (with the outlier component if robust); ``model_log_likelihood``: of the model alone.
    """

    model: str
    distribution: str
    alphas: np.ndarray
    n_intervals: int
    log_likelihood: float
    model_log_likelihood: float
    covariance: Optional[np.ndarray]
    sandwich: Optional[np.ndarray]
    at_bound: np.ndarray
    upper_limits: np.ndarray
    outlier_fraction: float
    outliers: np.ndarray
    robust: bool
    converged: bool
    message: str
    starts: int
    agreeing_starts: int
    evaluations: int
    seconds: float

    def standard_errors(self, kind: str = 'hessian') -> np.ndarray:
        """Return the standard errors of ``log(alpha)`` (``'hessian'``/``'sandwich'``)."""
        matrix = self.covariance if kind == 'hessian' else self.sandwich
        if matrix is None:
            return np.full(self.alphas.shape, np.nan)
        with np.errstate(invalid='ignore'):
            return np.sqrt(np.diag(matrix))

    def interval(self, level: float = 0.95, kind: str = 'hessian'
                 ) -> Tuple[np.ndarray, np.ndarray]:
        """
        Two-sided ``level`` confidence interval of each alpha: ``alpha exp(+-z se_log)``.

        An alpha at the bound gets ``[0, upper limit]`` (the 95 % one-sided profile limit).
        """
        z = stats.norm.ppf(0.5 + 0.5 * level)
        se = self.standard_errors(kind)
        low = self.alphas * np.exp(-z * se)
        high = self.alphas * np.exp(z * se)
        low = np.where(self.at_bound, 0.0, low)
        high = np.where(self.at_bound, self.upper_limits, high)
        return low, high

    def alphas_object(self):
        """Return the alphas as :class:`OdometryAlphas` or :class:`VelocityAlphas`."""
        values = [0.0 if bound else float(a) for a, bound in zip(self.alphas, self.at_bound)]
        return OdometryAlphas(*values) if self.model == 'odometry' else VelocityAlphas(*values)


def moment_alphas(problem: NoiseProblem) -> np.ndarray:
    """
    Method-of-moments alphas: non-negative least squares of ``errors^2`` on the features.

    Two passes (rows scaled by their feature norm, then by the predicted variance, errors
    clipped at 30 predicted standard deviations); a start for :func:`fit_alphas`.
    """
    rows = problem.features.reshape(-1, problem.n_alphas)
    target = np.square(problem.errors).reshape(-1)
    keep = np.any(rows != 0.0, axis=1)
    rows, target = rows[keep], target[keep]
    if rows.shape[0] == 0:
        return np.full(problem.n_alphas, NAV2_DEFAULT_ALPHA)
    scale = 1.0 / np.linalg.norm(rows, axis=1)
    alphas = _nnls(rows * scale[:, None], target * scale)
    predicted = rows @ alphas
    positive = predicted > 0.0
    if np.any(positive):
        floor = np.median(predicted[positive]) * 1e-6
        predicted = np.maximum(predicted, floor)
        scale = 1.0 / predicted
        alphas = _nnls(rows * scale[:, None], np.minimum(target, 900.0 * predicted) * scale)
    return alphas


def _nnls(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    q, r = np.linalg.qr(a)
    try:
        solution, _ = optimize.nnls(r, q.T @ b)
    except RuntimeError:
        solution = np.full(a.shape[1], NAV2_DEFAULT_ALPHA)
    return solution


def fit_alphas(problem: NoiseProblem, distribution: str = 'normal', *, robust: bool = True,
               starts: Optional[Sequence[Sequence[float]]] = None, uncertainty: bool = True,
               alpha_min: float = ALPHA_MIN, alpha_max: float = ALPHA_MAX,
               max_outlier_fraction: float = 0.05) -> AlphaFit:
    """
    Maximum-likelihood alphas of a :class:`NoiseProblem`.

    L-BFGS-B with the analytic gradient in ``s = log(alpha)``, ``alpha_min <= alpha <=
    alpha_max``, from several starts (the moment estimate, it times 10 and 1/10, the Nav2
    defaults, and any ``starts`` given); the best optimum wins and ``agreeing_starts`` counts
    the starts that reached it. With ``robust`` a uniform outlier component over the error box
    is mixed in with a fitted weight ``eps <= max_outlier_fraction`` (default 5 %: slips and
    kidnappings are rare; a larger misfit is a systematic error, and the alphas must grow to
    cover it, or the node's cloud would miss the truth that often).

    :param uncertainty: compute the Hessian, sandwich and profile limits (skip for speed).
    """
    check_distribution(distribution)
    distribution = 'normal' if distribution == 'normal_12' else distribution
    if len(problem) < problem.n_alphas:
        raise CalibrationError(f'{len(problem)} intervals cannot determine '
                               f'{problem.n_alphas} alphas')
    began = time.perf_counter()
    objective = _Objective(problem, distribution, robust)
    p = problem.n_alphas
    s_low, s_high = math.log(alpha_min), math.log(alpha_max)
    bounds = [(s_low, s_high)] * p
    if robust:
        bounds.append((special.logit(1e-6), special.logit(max_outlier_fraction)))
    candidates: List[np.ndarray] = []
    if starts is not None:
        candidates.extend(np.asarray(start, dtype=np.float64) for start in starts)
    moment = moment_alphas(problem)
    candidates.extend([moment, moment * 10.0, moment / 10.0,
                       np.full(p, NAV2_DEFAULT_ALPHA)])
    results = []
    for start in candidates:
        theta0 = np.log(np.clip(start, alpha_min, alpha_max))
        if robust:
            theta0 = np.append(theta0, special.logit(0.01))
        result = optimize.minimize(objective, theta0, jac=True, method='L-BFGS-B',
                                   bounds=bounds,
                                   options={'maxiter': 2000, 'ftol': 1e-14, 'gtol': 1e-10,
                                            'maxls': 50})
        results.append(result)
    best = min(results, key=lambda r: r.fun)
    tolerance = 1e-7 * max(1.0, abs(best.fun))
    agreeing = sum(1 for r in results if r.fun - best.fun <= tolerance)
    theta = best.x
    totals, _, weight = objective.per_interval(theta)
    at_bound = theta[:p] <= s_low + 1e-6
    alphas = np.exp(theta[:p])
    model_ll = float(np.sum(interval_log_likelihood(problem, alphas, distribution)))
    covariance = sandwich = None
    upper = np.full(p, np.nan)
    if uncertainty:
        covariance, sandwich = _curvature(objective, theta, at_bound, bounds)
        for j in np.flatnonzero(at_bound):
            upper[j] = _profile_upper(objective, theta, j, bounds, best.fun)
    eps = float(special.expit(theta[p])) if robust else 0.0
    return AlphaFit(
        model=problem.model, distribution=distribution, alphas=alphas,
        n_intervals=len(problem), log_likelihood=float(np.sum(totals)),
        model_log_likelihood=model_ll, covariance=covariance, sandwich=sandwich,
        at_bound=at_bound, upper_limits=upper, outlier_fraction=eps,
        outliers=weight < 0.5, robust=robust, converged=bool(best.success),
        message=str(best.message), starts=len(results), agreeing_starts=agreeing,
        evaluations=objective.evaluations, seconds=time.perf_counter() - began)


def _curvature(objective: _Objective, theta: np.ndarray, at_bound: np.ndarray,
               bounds) -> Tuple[np.ndarray, np.ndarray]:
    """Inverse Hessian and sandwich covariance of ``log(alpha)`` (free parameters only)."""
    p = objective.p
    free = np.flatnonzero(~at_bound)
    if objective.robust:
        t_low = bounds[p][0]
        if theta[p] > t_low + 1e-6 and theta[p] < bounds[p][1] - 1e-6:
            free = np.append(free, p)  # the outlier weight is a nuisance parameter
    n = objective.n
    hessian = np.zeros((free.size, free.size))
    for column, j in enumerate(free):
        h = 1e-4
        plus, minus = theta.copy(), theta.copy()
        plus[j] += h
        minus[j] -= h
        g_plus = objective(plus)[1]
        g_minus = objective(minus)[1]
        hessian[:, column] = (g_plus[free] - g_minus[free]) * n / (2.0 * h)
    hessian = 0.5 * (hessian + hessian.T)
    covariance = np.full((p, p), np.nan)
    sandwich = np.full((p, p), np.nan)
    if free.size == 0:
        return covariance, sandwich
    try:
        inverse = np.linalg.inv(hessian)
    except np.linalg.LinAlgError:
        inverse = np.linalg.pinv(hessian)
    _, scores, _ = objective.per_interval(theta)
    meat = scores[:, free].T @ scores[:, free]
    robust_cov = inverse @ meat @ inverse
    alpha_rows = free < p
    index = free[alpha_rows]
    covariance[np.ix_(index, index)] = inverse[np.ix_(alpha_rows, alpha_rows)]
    sandwich[np.ix_(index, index)] = robust_cov[np.ix_(alpha_rows, alpha_rows)]
    return covariance, sandwich


def _profile_upper(objective: _Objective, theta: np.ndarray, j: int, bounds,
                   best_value: float) -> float:
    """One-sided 95 % profile-likelihood upper limit of alpha ``j`` (at its lower bound)."""
    n = objective.n
    target = best_value + _ONE_SIDED_95 / n  # mean objective is -LL / n

    def profile(s_j: float, start: np.ndarray) -> Tuple[float, np.ndarray]:
        fixed = list(bounds)
        fixed[j] = (s_j, s_j)
        x0 = start.copy()
        x0[j] = s_j
        result = optimize.minimize(objective, x0, jac=True, method='L-BFGS-B', bounds=fixed,
                                   options={'maxiter': 500, 'ftol': 1e-13, 'gtol': 1e-9})
        return result.fun, result.x

    low, high = bounds[j][0], bounds[j][0]
    start = theta.copy()
    value = best_value
    step = 1.0
    while value <= target and high < bounds[j][1]:  # bracket: walk up in log steps
        low = high
        high = min(bounds[j][1], max(high + step, math.log(1e-6)))
        step *= 2.0
        value, start_high = profile(high, start)
        if value <= target:
            start = start_high
    if value <= target:
        return float(math.exp(bounds[j][1]))
    for _ in range(30):
        middle = 0.5 * (low + high)
        value, x = profile(middle, start)
        if value <= target:
            low, start = middle, x
        else:
            high = middle
        if high - low < 1e-3:
            break
    return float(math.exp(high))


def fit_odometry_alphas(u, x_prev, x_t, distribution: str = 'normal', *,
                        min_translation: float = DEFAULT_MIN_TRANSLATION,
                        fold_reverse: bool = True, reference_min_translation: float = 0.0,
                        robust: bool = True, uncertainty: bool = True) -> AlphaFit:
    """
    Fit the odometry model's alpha1..alpha4 to intervals (see :func:`odometry_problem`).

    ``u`` ``(n, 2, 3)``: odometry pose pairs; ``x_prev``, ``x_t`` ``(n, 3)``: reference poses.
    """
    problem = odometry_problem(u, x_prev, x_t, min_translation=min_translation,
                               fold_reverse=fold_reverse,
                               reference_min_translation=reference_min_translation)
    return fit_alphas(problem, distribution, robust=robust, uncertainty=uncertainty)


def fit_velocity_alphas(u, dt: float, x_prev, x_t, distribution: str = 'normal', *,
                        robust: bool = True, uncertainty: bool = True) -> AlphaFit:
    """
    Fit the velocity model's alpha1..alpha6 to intervals (see :func:`velocity_problem`).

    ``u`` ``(n, 2)``: ``(v m/s, omega rad/s)`` held for ``dt`` s; ``x_prev``, ``x_t`` ``(n, 3)``.
    """
    return fit_alphas(velocity_problem(u, dt, x_prev, x_t), distribution, robust=robust,
                      uncertainty=uncertainty)


# --- cutting intervals like the node ----------------------------------------------------------

def odometry_gate_intervals(odom: PoseStream, update_min_d: float = 0.25,
                            update_min_a: float = 0.2, max_jump_distance: float = 1.0,
                            max_jump_angle: float = math.pi / 2
                            ) -> Tuple[np.ndarray, np.ndarray, int]:
    """
    Cut an odometry stream into the node's update intervals (``MotionPredictor``'s gates).

    An interval ends at the first message that moved more than ``update_min_d`` m or turned
    more than ``update_min_a`` rad since the last update; a single-message step larger than
    ``max_jump_distance`` / ``max_jump_angle`` (an odometry reset) re-anchors without an update,
    discarding the interval in progress.

    :return: ``(start index, end index, number of jumps)`` into the stream.
    """
    poses = odom.poses
    n = len(odom)
    starts: List[int] = []
    ends: List[int] = []
    if n < 2:
        return np.zeros(0, dtype=int), np.zeros(0, dtype=int), 0
    step = np.diff(poses, axis=0)
    jump = (np.hypot(step[:, 0], step[:, 1]) > max_jump_distance) | \
        (np.abs(wrap_angle(step[:, 2])) > max_jump_angle)
    segment_starts = np.concatenate([[0], np.flatnonzero(jump) + 1])
    segment_ends = np.concatenate([segment_starts[1:], [n]])
    x, y, yaw = poses[:, 0], poses[:, 1], poses[:, 2]
    window = 16
    for first, stop in zip(segment_starts, segment_ends):
        reference = int(first)
        while True:
            found = -1
            low = reference + 1
            width = window
            while low < stop:
                high = min(stop, low + width)
                moved = np.hypot(x[low:high] - x[reference], y[low:high] - y[reference])
                turned = np.abs(wrap_angle(yaw[low:high] - yaw[reference]))
                hit = np.flatnonzero((moved > update_min_d) | (turned > update_min_a))
                if hit.size:
                    found = low + int(hit[0])
                    break
                low = high
                width = min(4 * width, 65536)
            if found < 0:
                break
            starts.append(reference)
            ends.append(found)
            window = max(16, 2 * (found - reference))
            reference = found
    return np.asarray(starts, dtype=int), np.asarray(ends, dtype=int), int(np.count_nonzero(jump))


@dataclass
class VelocityGrid:
    """
    The velocity model's update intervals ``[start, end)`` on the node's grid ``k / rate``.

    ``mean_control`` ``(n, 2)``: duration-weighted mean command over the interval (m/s, rad/s);
    ``piece_controls`` ``(n, P, 2)`` and ``piece_durations`` ``(n, P)`` (s): the nonzero
    constant-velocity pieces the node applies (zero-padded).
    """

    start: np.ndarray
    end: np.ndarray
    mean_control: np.ndarray
    piece_controls: np.ndarray
    piece_durations: np.ndarray

    @property
    def dt(self) -> float:
        """Return the update period (s)."""
        return float(np.median(self.end - self.start)) if self.start.size else 0.0

    @property
    def moving(self) -> np.ndarray:
        """Intervals in which the node applies a motion update (some nonzero piece)."""
        return np.sum(self.piece_durations, axis=1) > 0.0


def velocity_grid_intervals(commands: VelocityStream, update_rate: float = 10.0,
                            cmd_vel_timeout: float = 0.5,
                            until: Optional[float] = None) -> VelocityGrid:
    """
    Cut a command stream into the node's velocity-model update intervals.

    The grid is ``k / update_rate`` (absolute time), starting after the first command; each
    interval applies the commands in force, piecewise constant, a command older than
    ``cmd_vel_timeout`` counting as a stop (``MotionPredictor._velocity_interval``). The node's
    partial first interval (from the first command to the first grid time) is left out. Pieces
    shorter than 1e-6 s (stamp rounding) are ignored.

    :param until: last time to cover (s); default the last command plus the timeout.
    """
    if not update_rate > 0.0:
        raise CalibrationError(f'update_rate must be > 0 Hz, got {update_rate}')
    s, vel = commands.stamps, commands.velocities
    empty = VelocityGrid(np.zeros(0), np.zeros(0), np.zeros((0, 2)), np.zeros((0, 1, 2)),
                         np.zeros((0, 1)))
    if s.size == 0:
        return empty
    until = s[-1] + cmd_vel_timeout if until is None else float(until)
    k_first = math.floor(s[0] * update_rate) + 1
    k_last = math.ceil(until * update_rate)  # the interval holding ``until`` still counts
    if k_last <= k_first:
        return empty
    ticks = np.arange(k_first, k_last + 1, dtype=np.float64) / update_rate
    a, b = ticks[:-1], ticks[1:]
    j0 = np.searchsorted(s, a, side='right') - 1
    j1 = np.searchsorted(s, b, side='left') - 1
    count = j1 - j0 + 1
    width = max(1, int(np.max(count)))
    index = j0[:, None] + np.arange(width)[None, :]
    valid = index <= j1[:, None]
    index = np.clip(index, 0, s.size - 1)
    following = np.where(index + 1 < s.size, s[np.minimum(index + 1, s.size - 1)], np.inf)
    piece_start = np.maximum(s[index], a[:, None])
    piece_end = np.minimum(np.minimum(following, b[:, None]), s[index] + cmd_vel_timeout)
    duration = np.where(valid, np.maximum(piece_end - piece_start, 0.0), 0.0)
    controls = vel[index]
    nonzero = np.any(controls != 0.0, axis=2)
    duration = np.where(nonzero & (duration > 1e-6), duration, 0.0)
    controls = np.where(duration[..., None] > 0.0, controls, 0.0)
    dt = b - a
    mean = np.sum(controls * duration[..., None], axis=1) / dt[:, None]
    return VelocityGrid(a, b, mean, controls, duration)


# --- systematic errors ------------------------------------------------------------------------

@dataclass
class Estimate:
    """
    A scalar estimate with its standard error (same units).

    ``significant``: more than 3 standard errors from 0 and at least ``minimum`` (the size that
    matters in practice), so that a 10 micrometre lever arm measured to 1 micrometre is not
    flagged.
    """

    value: float
    stderr: float
    minimum: float = 0.0

    @property
    def significant(self) -> bool:
        """Whether the estimate differs from 0 by > 3 standard errors and >= ``minimum``."""
        return bool(np.isfinite(self.stderr) and abs(self.value) > 3.0 * self.stderr
                    and abs(self.value) >= self.minimum)

    def __str__(self) -> str:
        """Format as ``value +- stderr``."""
        return f'{self.value:.4g} +- {self.stderr:.2g}'


@dataclass
class SystematicErrors:
    """
    Biases a zero-mean model cannot represent, from the intervals' relative motions.

    Model: the reference measures a point at ``lever_arm`` (m, robot frame) with heading
    ``robot heading + heading_offset`` (rad); the true motion is the control's with its
    translation scaled by ``translation_scale`` and its rotation by ``rotation_scale``.
    ``translation_scale`` and ``rotation_scale`` are reported as deviations from 1 (e.g.
    ``+0.03``: the reference moved 3 % farther than the control says). Fitted by robust
    weighted least squares (soft-L1 loss, noise growing with translation and rotation).
    """

    translation_scale: Estimate
    rotation_scale: Estimate
    heading_offset: Estimate
    lever_arm_x: Estimate
    lever_arm_y: Estimate
    n_intervals: int
    lever_arm_chi2: float = 0.0

    @property
    def lever_arm_significant(self) -> bool:
        """Whether the lever arm differs from 0 at the 3-sigma level (2 dof) and is >= 2 mm."""
        length = math.hypot(self.lever_arm_x.value, self.lever_arm_y.value)
        return bool(self.lever_arm_chi2 > stats.chi2.ppf(stats.chi2.cdf(9.0, 1), 2)
                    and length >= LEVER_ARM_MINIMUM)


def estimate_systematic_errors(control_delta, reference_delta) -> SystematicErrors:
    """
    Estimate scale errors, heading offset and lever arm from relative motions ``(n, 3)``.

    ``control_delta``: the motion the control predicts in the robot's start frame
    ``(forward m, left m, turn rad)``; ``reference_delta``: the reference's motion in its own
    start frame. The rotation model is ``turn_ref = k_r turn_ctrl``; the position model
    ``d_ref = R(-phi) (k_t R((k_r - 1) turn_ctrl / 2) d_ctrl + (R(turn_ref) - I) l)`` (the
    scaled turn also turns an arc's chord).
    """
    c = np.asarray(control_delta, dtype=np.float64)
    r = np.asarray(reference_delta, dtype=np.float64)
    n = c.shape[0]
    nan = Estimate(math.nan, math.inf)
    if n < 5:
        return SystematicErrors(nan, nan, nan, nan, nan, n)
    cos_t, sin_t = np.cos(r[:, 2]), np.sin(r[:, 2])
    distance = np.hypot(c[:, 0], c[:, 1])
    turn = np.abs(c[:, 2])

    rotating = turn > 1e-6
    rotation = nan
    k_r = 1.0
    if np.count_nonzero(rotating) >= 3:
        ct, rt = c[rotating, 2], r[rotating, 2]
        weight = np.ones(ct.size)
        for iteration in range(3):
            def rot_residual(k):
                return (rt - k[0] * ct) * weight
            fit = optimize.least_squares(rot_residual, [k_r], loss='soft_l1',
                                         f_scale=1.0 if iteration else 0.01)
            k_r = float(fit.x[0])
            squared = (rt - k_r * ct) ** 2
            design = np.stack([np.ones(ct.size), ct ** 2, distance[rotating] ** 2], axis=1)
            coefficients, _ = optimize.nnls(design, np.minimum(squared, 25 * np.median(squared)))
            floor = max(float(np.median(squared)) * 1e-3, 1e-14)
            weight = 1.0 / np.sqrt(np.maximum(design @ coefficients, floor))
        standardized = (rt - k_r * ct) * weight
        inl = np.abs(standardized) < 4.0
        s2 = float(np.sum(standardized[inl] ** 2) / max(int(np.count_nonzero(inl)) - 1, 1))
        denominator = float(np.sum((ct[inl] * weight[inl]) ** 2))
        rotation = Estimate(k_r - 1.0, math.sqrt(s2 / denominator) if denominator > 0
                            else math.inf, SCALE_MINIMUM)
    # a rotation scale error also turns the chord of an arc by (k_r - 1) turn / 2
    chord_turn = (k_r - 1.0) * 0.5 * c[:, 2]
    cx = np.cos(chord_turn) * c[:, 0] - np.sin(chord_turn) * c[:, 1]
    cy = np.sin(chord_turn) * c[:, 0] + np.cos(chord_turn) * c[:, 1]

    def position_residual(beta, scale):
        k, phi, lx, ly = beta
        px = k * cx + (cos_t - 1.0) * lx - sin_t * ly
        py = k * cy + sin_t * lx + (cos_t - 1.0) * ly
        cp, sp = math.cos(phi), math.sin(phi)
        rx = r[:, 0] - (cp * px + sp * py)
        ry = r[:, 1] - (-sp * px + cp * py)
        return np.concatenate([rx / scale, ry / scale])

    scale = np.full(n, 1.0)
    beta = np.array([1.0, 0.0, 0.0, 0.0])
    result = None
    for iteration in range(3):
        result = optimize.least_squares(position_residual, beta, args=(scale,), loss='soft_l1',
                                        f_scale=1.0 if iteration else 0.01)
        beta = result.x
        raw = position_residual(beta, np.ones(n))
        squared = raw[:n] ** 2 + raw[n:] ** 2
        design = np.stack([np.ones(n), distance ** 2, turn ** 2], axis=1)
        floor = max(float(np.median(squared)) * 1e-3, 1e-12)
        coefficients, _ = optimize.nnls(design, np.minimum(squared, 25 * np.median(squared)))
        scale = np.sqrt(np.maximum(0.5 * design @ coefficients, floor))
    jacobian = result.jac
    residual = position_residual(beta, scale)
    inlier = np.abs(residual) < 4.0
    dof = max(int(np.count_nonzero(inlier)) - 4, 1)
    sigma2 = float(np.sum(residual[inlier] ** 2) / dof)
    try:
        cov = np.linalg.inv(jacobian[inlier].T @ jacobian[inlier]) * sigma2
    except np.linalg.LinAlgError:
        cov = np.full((4, 4), np.inf)
    se = np.sqrt(np.abs(np.diag(cov)))
    lever = beta[2:]
    try:
        chi2 = float(lever @ np.linalg.solve(cov[2:, 2:], lever))
    except np.linalg.LinAlgError:
        chi2 = 0.0
    return SystematicErrors(
        translation_scale=Estimate(float(beta[0] - 1.0), float(se[0]), SCALE_MINIMUM),
        rotation_scale=rotation,
        heading_offset=Estimate(float(wrap_angle(beta[1])), float(se[1]), HEADING_MINIMUM),
        lever_arm_x=Estimate(float(lever[0]), float(se[2])),
        lever_arm_y=Estimate(float(lever[1]), float(se[3])),
        n_intervals=n, lever_arm_chi2=chi2)


def correct_reference(reference: PoseStream, heading_offset: float = 0.0,
                      lever_arm: Tuple[float, float] = (0.0, 0.0)) -> PoseStream:
    """
    Map reference poses back to the robot's frame.

    The reference measures a point at ``lever_arm`` (m, robot frame) with heading
    ``robot + heading_offset`` (rad): ``theta = theta_ref - phi``,
    ``p = p_ref - R(theta) lever_arm``.
    """
    poses = reference.poses.copy()
    theta = wrap_angle(poses[:, 2] - heading_offset)
    c, s = np.cos(theta), np.sin(theta)
    poses[:, 0] -= c * lever_arm[0] - s * lever_arm[1]
    poses[:, 1] -= s * lever_arm[0] + c * lever_arm[1]
    poses[:, 2] = theta
    return PoseStream(reference.stamps, poses, dict(reference.notes))


def estimate_time_offset(control_stamps, control_velocity, reference: PoseStream,
                         max_lag: float = 1.0, step: float = 0.005,
                         hold: bool = False) -> Tuple[float, float]:
    """
    Estimate the time offset ``tau`` (s) between a control and the reference.

    ``tau`` maximises the correlation of the reference's forward speed and turn rate at
    ``t + tau`` with the control's at ``t`` (positive: the reference lags the control, e.g.
    command latency). ``control_velocity`` ``(n, 2)`` is ``(v, omega)`` at ``control_stamps``,
    interpolated linearly (``hold=False``, measured velocities) or held (``hold=True``,
    commands). Grid search over ``[-max_lag, max_lag]`` in ``step`` with a parabolic refinement.

    :return: ``(tau s, peak correlation)``; ``(nan, nan)`` if nothing moves.
    """
    t_c = np.asarray(control_stamps, dtype=np.float64)
    vel = np.asarray(control_velocity, dtype=np.float64)
    if len(reference) < 10 or t_c.size < 2:
        return math.nan, math.nan
    delta = se2_relative(reference.poses[:-1], reference.poses[1:])
    dt = np.diff(reference.stamps)
    middle = 0.5 * (reference.stamps[:-1] + reference.stamps[1:])
    ref_vel = np.stack([delta[:, 0] / dt, delta[:, 2] / dt], axis=1)
    stride = max(1, middle.size // 20000)
    middle, ref_vel = middle[::stride], ref_vel[::stride]
    lags = np.arange(-max_lag, max_lag + 0.5 * step, step)
    scores = np.full(lags.size, np.nan)
    usable = [i for i in range(2) if np.std(ref_vel[:, i]) > 0 and np.std(vel[:, i]) > 0]
    if not usable:
        return math.nan, math.nan
    for index, lag in enumerate(lags):
        query = middle - lag
        inside = (query >= t_c[0]) & (query <= t_c[-1])
        if np.count_nonzero(inside) < 10:
            continue
        total = 0.0
        for i in usable:
            if hold:
                k = np.clip(np.searchsorted(t_c, query[inside], side='right') - 1, 0, None)
                control = vel[k, i]
            else:
                control = np.interp(query[inside], t_c, vel[:, i])
            a = ref_vel[inside, i]
            if np.std(a) == 0 or np.std(control) == 0:
                continue
            total += float(np.corrcoef(a, control)[0, 1])
        scores[index] = total / len(usable)
    if np.all(np.isnan(scores)):
        return math.nan, math.nan
    best = int(np.nanargmax(scores))
    tau = float(lags[best])
    if 0 < best < lags.size - 1 and np.all(np.isfinite(scores[best - 1:best + 2])):
        y0, y1, y2 = scores[best - 1:best + 2]
        curvature = y0 - 2 * y1 + y2
        if curvature < 0:
            tau += step * 0.5 * (y0 - y2) / curvature
    return tau, float(scores[best])


# --- kinds of motion --------------------------------------------------------------------------

def classify_motion(distance, rotation, duration, still_speed: float = 0.01,
                    still_turn_rate: float = 0.01, turn_radius: float = 0.05) -> np.ndarray:
    """
    Kind of each interval by its control: 0 driving, 1 turning in place, 2 standing still.

    Standing still: mean speed below ``still_speed`` m/s and turn rate below
    ``still_turn_rate`` rad/s; turning in place: otherwise, if the translation is below
    ``turn_radius`` m per radian turned; driving: the rest. ``distance`` (m), ``rotation``
    (rad, absolute), ``duration`` (s) per interval.
    """
    distance = np.abs(np.asarray(distance, dtype=np.float64))
    rotation = np.abs(np.asarray(rotation, dtype=np.float64))
    duration = np.maximum(np.asarray(duration, dtype=np.float64), 1e-9)
    still = (distance < still_speed * duration) & (rotation < still_turn_rate * duration)
    turning = ~still & (distance < turn_radius * rotation)
    return np.where(still, 2, np.where(turning, 1, 0)).astype(np.int8)


# --- the pipeline -----------------------------------------------------------------------------

@dataclass(frozen=True)
class CalibrationSettings:
    """
    How intervals are cut and the fit is run; the gates mirror the node's parameters.

    Odometry model: ``update_min_d`` (m), ``update_min_a`` (rad), ``min_translation`` (m),
    ``fold_reverse``, ``max_odom_jump_distance`` (m), ``max_odom_jump_angle`` (rad),
    ``reference_min_translation`` (m, see :func:`odometry_problem`). Velocity
    model: ``update_rate`` (Hz), ``cmd_vel_timeout`` (s). Alignment: ``max_reference_gap`` (s),
    ``time_offset`` (s added to the control's stamps to query the reference; ``None`` estimates
    and applies it). ``reference_correction``: ``'auto'`` (correct a significant heading offset
    / lever arm of the reference, estimated against the odometry; against velocity commands,
    whose latency and scale errors confound them, only report), ``'on'``, ``'off'``.
    ``correct_scale``: also rescale the control by the estimated scale errors (then the
    alphas suit a recalibrated odometry).
    ``robust``: outlier component of weight at most ``max_outlier_fraction`` (see
    :func:`fit_alphas`). ``ill_conditioned``: ``'drop'`` or ``'floor'`` (keep; the
    outlier component floors them). ``reference_jitter`` (m, ``None`` estimates it).
    ``folds``/``block_length``: held-out evaluation in contiguous blocks.
    """

    distribution: str = 'normal'
    update_min_d: float = 0.25
    update_min_a: float = 0.2
    min_translation: float = DEFAULT_MIN_TRANSLATION
    fold_reverse: bool = True
    reference_min_translation: float = 0.0
    max_odom_jump_distance: float = 1.0
    max_odom_jump_angle: float = math.pi / 2
    update_rate: float = 10.0
    cmd_vel_timeout: float = 0.5
    max_reference_gap: float = 0.5
    time_offset: Optional[float] = 0.0
    reference_correction: str = 'auto'
    correct_scale: bool = False
    robust: bool = True
    max_outlier_fraction: float = 0.05
    ill_conditioned: str = 'drop'
    reference_jitter: Optional[float] = None
    folds: int = 5
    block_length: int = 20
    seed: int = 0
    still_speed: float = 0.01
    still_turn_rate: float = 0.01
    turn_radius: float = 0.05
    levels: Tuple[float, ...] = LEVELS

    def validate(self) -> 'CalibrationSettings':
        """Return ``self`` if consistent, else raise :class:`CalibrationError`."""
        check_distribution(self.distribution)
        if self.reference_correction not in ('auto', 'on', 'off'):
            raise CalibrationError("reference_correction must be 'auto', 'on' or 'off'")
        if self.ill_conditioned not in ('drop', 'floor'):
            raise CalibrationError("ill_conditioned must be 'drop' or 'floor'")
        for name in ('update_min_d', 'update_min_a', 'min_translation', 'cmd_vel_timeout'):
            if not getattr(self, name) >= 0.0:
                raise CalibrationError(f'{name} must be >= 0')
        for name in ('update_rate', 'max_reference_gap', 'max_odom_jump_distance',
                     'max_odom_jump_angle'):
            if not getattr(self, name) > 0.0:
                raise CalibrationError(f'{name} must be > 0')
        if self.folds < 2 or self.block_length < 1:
            raise CalibrationError('folds must be >= 2 and block_length >= 1')
        return self

    @classmethod
    def from_predictor_config(cls, config, **overrides) -> 'CalibrationSettings':
        """Take the gates and distribution from a :class:`~.prediction.PredictorConfig`."""
        values = dict(distribution=config.distribution, update_min_d=config.update_min_d,
                      update_min_a=config.update_min_a, min_translation=config.min_translation,
                      fold_reverse=config.fold_reverse, update_rate=config.update_rate,
                      cmd_vel_timeout=config.cmd_vel_timeout,
                      max_odom_jump_distance=config.max_odom_jump_distance,
                      max_odom_jump_angle=config.max_odom_jump_angle)
        values.update(overrides)
        return cls(**values)


@dataclass
class HeldOut:
    """
    Cross-validated evaluation: each interval scored by a fit that did not see its block.

    Per interval: ``log_likelihood`` (fitted) and ``nav2_log_likelihood`` (all alphas 0.2),
    ``statistic`` / ``nav2_statistic`` (see :func:`noise_statistic`), ``errors`` and predicted
    standard deviations ``spread`` ``(n, 3)`` (fitted), ``kinds`` (see :func:`classify_motion`).
    ``coverage[name][kind][level] = (fraction inside, intervals)`` for ``name`` in
    ``('fitted', 'nav2')``, ``kind`` in :data:`KINDS` + ``'all'``.
    """

    log_likelihood: np.ndarray
    nav2_log_likelihood: np.ndarray
    statistic: np.ndarray
    nav2_statistic: np.ndarray
    errors: np.ndarray
    spread: np.ndarray
    nav2_spread: np.ndarray
    kinds: np.ndarray
    coverage: Dict[str, Dict[str, Dict[float, Tuple[float, int]]]]
    folds: int


@dataclass
class RestOffsets:
    """
    Velocity offsets at rest.

    ``control_*``: the control's mean velocity while the reference stood still (odometry
    drift, a command dead band), ``reference_*``: the reference's mean velocity while the
    control stood still (creep, reference drift). ``(v m/s, omega rad/s)``.
    """

    control_v: Estimate
    control_omega: Estimate
    control_count: int
    reference_v: Estimate
    reference_omega: Estimate
    reference_count: int


@dataclass
class CalibrationResult:
    """Everything :func:`calibrate_odometry` / :func:`calibrate_velocity` found."""

    model: str
    settings: CalibrationSettings
    fit: AlphaFit
    nav2_log_likelihood: float
    intervals_cut: int
    intervals_used: int
    dropped: Dict[str, int]
    notes: Dict[str, int]
    systematic: SystematicErrors
    systematic_after: Optional[SystematicErrors]
    corrections: Dict[str, float]
    time_offset_estimate: Tuple[float, float]
    reference_jitter: float
    rest: RestOffsets
    heldout: Optional[HeldOut]
    kind_counts: Dict[str, int]
    timing: Dict[str, float]
    dt: Optional[float] = None
    warnings: List[str] = field(default_factory=list)

    def summary(self) -> str:
        """Return a human-readable report (see :func:`format_report`)."""
        return format_report(self)


def _assign_folds(n: int, folds: int, block_length: int, seed: int) -> np.ndarray:
    block_length = max(1, min(block_length, n // (2 * folds) if n >= 2 * folds else 1))
    blocks = np.arange(n) // block_length
    n_blocks = int(blocks[-1]) + 1 if n else 0
    order = np.random.default_rng(seed).permutation(n_blocks)
    return (order % folds)[blocks]


def _coverage_table(statistic: np.ndarray, kinds: np.ndarray, distribution: str,
                    levels: Sequence[float]) -> Dict[str, Dict[float, Tuple[float, int]]]:
    table: Dict[str, Dict[float, Tuple[float, int]]] = {}
    for kind_index, kind in enumerate(KINDS + ('all',)):
        mask = np.ones(kinds.shape, bool) if kind == 'all' else kinds == kind_index
        count = int(np.count_nonzero(mask))
        table[kind] = {}
        for level in levels:
            inside = statistic[mask] <= region_threshold(distribution, level)
            table[kind][level] = (float(np.mean(inside)) if count else math.nan, count)
    return table


def cross_validate(problem: NoiseProblem, fit: AlphaFit, kinds: np.ndarray,
                   settings: CalibrationSettings) -> HeldOut:
    """
    Held-out evaluation of ``fit``'s procedure: refit on all but one fold of contiguous blocks.

    Each fold's fit starts from the full fit's alphas (one start, no uncertainty); the held-out
    intervals get that fold's alphas.
    """
    n = len(problem)
    folds = min(settings.folds, max(2, n // max(problem.n_alphas, 1)))
    assignment = _assign_folds(n, folds, settings.block_length, settings.seed)
    distribution = fit.distribution
    alphas_per_interval = np.empty((n, problem.n_alphas))
    for fold in range(folds):
        test = assignment == fold
        train = ~test
        if not np.any(test):
            continue
        part = fit_alphas(problem.subset(train), distribution, robust=settings.robust,
                          starts=[np.maximum(fit.alphas, ALPHA_MIN)], uncertainty=False,
                          max_outlier_fraction=settings.max_outlier_fraction)
        alphas_per_interval[test] = part.alphas
    variances = problem.variances(alphas_per_interval)
    log_likelihood = interval_log_likelihood(problem, alphas_per_interval, distribution)
    statistic = noise_statistic(problem, alphas_per_interval)
    nav2 = np.full(problem.n_alphas, NAV2_DEFAULT_ALPHA)
    nav2_statistic = noise_statistic(problem, nav2)
    coverage = {
        'fitted': _coverage_table(statistic, kinds, distribution, settings.levels),
        'nav2': _coverage_table(nav2_statistic, kinds, distribution, settings.levels),
    }
    return HeldOut(
        log_likelihood=log_likelihood,
        nav2_log_likelihood=interval_log_likelihood(problem, nav2, distribution),
        statistic=statistic, nav2_statistic=nav2_statistic, errors=problem.errors.copy(),
        spread=np.sqrt(variances), nav2_spread=np.sqrt(problem.variances(nav2)),
        kinds=kinds.copy(), coverage=coverage, folds=folds)


def _rest_offsets(control_delta: np.ndarray, reference_delta: np.ndarray,
                  duration: np.ndarray, control_still: np.ndarray,
                  reference_still: np.ndarray) -> RestOffsets:
    def mean(values: np.ndarray) -> Estimate:
        if values.size == 0:
            return Estimate(math.nan, math.inf)
        stderr = float(np.std(values, ddof=1) / math.sqrt(values.size)) if values.size > 1 \
            else math.inf
        return Estimate(float(np.mean(values)), stderr)

    duration = np.maximum(duration, 1e-9)
    control_v = control_delta[:, 0] / duration
    control_w = control_delta[:, 2] / duration
    reference_v = reference_delta[:, 0] / duration
    reference_w = reference_delta[:, 2] / duration
    return RestOffsets(mean(control_v[reference_still]), mean(control_w[reference_still]),
                       int(np.count_nonzero(reference_still)),
                       mean(reference_v[control_still]), mean(reference_w[control_still]),
                       int(np.count_nonzero(control_still)))


def _still(delta: np.ndarray, duration: np.ndarray, settings: CalibrationSettings,
           jitter: float) -> np.ndarray:
    distance = np.hypot(delta[:, 0], delta[:, 1])
    return (distance < settings.still_speed * duration + 3.0 * jitter) & \
        (np.abs(delta[:, 2]) < settings.still_turn_rate * duration)


def _kind_counts(kinds: np.ndarray) -> Dict[str, int]:
    return {kind: int(np.count_nonzero(kinds == index)) for index, kind in enumerate(KINDS)}


def _decide_corrections(systematic: SystematicErrors, settings: CalibrationSettings,
                        measured_control: bool = True) -> Dict[str, float]:
    corrections: Dict[str, float] = {}
    if settings.reference_correction == 'off' or \
            (settings.reference_correction == 'auto' and not measured_control):
        return corrections
    force = settings.reference_correction == 'on'
    if np.isfinite(systematic.heading_offset.value) and \
            (force or systematic.heading_offset.significant):
        corrections['heading_offset'] = systematic.heading_offset.value
    if np.isfinite(systematic.lever_arm_x.value) and \
            (force or systematic.lever_arm_significant):
        corrections['lever_arm_x'] = systematic.lever_arm_x.value
        corrections['lever_arm_y'] = systematic.lever_arm_y.value
    return corrections


def _apply_corrections(reference: PoseStream, corrections: Dict[str, float]) -> PoseStream:
    if not corrections:
        return reference
    return correct_reference(reference, corrections.get('heading_offset', 0.0),
                             (corrections.get('lever_arm_x', 0.0),
                              corrections.get('lever_arm_y', 0.0)))


def _finish(model: str, problem: NoiseProblem, kinds: np.ndarray, settings: CalibrationSettings,
            drops: Counter, **fields_) -> CalibrationResult:
    timing = fields_.pop('timing')
    began = time.perf_counter()
    impossible = problem.impossible()
    if np.any(impossible):
        drops['impossible_under_model'] += int(np.count_nonzero(impossible))
        problem = problem.subset(~impossible)
        kinds = kinds[~impossible]
    if len(problem) < 3 * problem.n_alphas:
        raise CalibrationError(f'only {len(problem)} usable intervals for the {model} model '
                               f'(dropped: {dict(drops)}); need at least '
                               f'{3 * problem.n_alphas}')
    fit = fit_alphas(problem, settings.distribution, robust=settings.robust,
                     max_outlier_fraction=settings.max_outlier_fraction)
    timing['fit'] = time.perf_counter() - began
    began = time.perf_counter()
    heldout = cross_validate(problem, fit, kinds, settings)
    timing['cross_validation'] = time.perf_counter() - began
    nav2 = np.full(problem.n_alphas, NAV2_DEFAULT_ALPHA)
    nav2_ll = float(np.sum(interval_log_likelihood(problem, nav2, fit.distribution)))
    warnings = []
    se_h, se_s = fit.standard_errors('hessian'), fit.standard_errors('sandwich')
    ratio = se_s / se_h
    if np.any(ratio[np.isfinite(ratio)] > 1.5):
        warnings.append('sandwich standard errors exceed the Hessian ones by up to '
                        f'{np.nanmax(ratio):.1f}x: the model does not describe these data '
                        'exactly (quote the sandwich errors)')
    if fit.robust and fit.outlier_fraction > 0.99 * settings.max_outlier_fraction:
        warnings.append(f'the outlier component is at its limit ({fit.outlier_fraction:.1%}): '
                        'more intervals than rare slips disagree with the model, a systematic '
                        'error (see below); the alphas are inflated to cover the rest')
    if fit.agreeing_starts < 2:
        warnings.append('only one start reached the best optimum: the likelihood may have '
                        'several local maxima')
    unidentified = np.isfinite(se_h) & (se_h > 3.0)
    for j in np.flatnonzero(unidentified):
        warnings.append(f'alpha{j + 1} is barely determined by these data (log-scale error '
                        f'{se_h[j]:.1f}): the motions that would excite it are missing')
    return CalibrationResult(
        model=model, settings=settings, fit=fit, nav2_log_likelihood=nav2_ll,
        intervals_used=len(problem), dropped=dict(drops), heldout=heldout,
        kind_counts=_kind_counts(kinds), timing=timing, warnings=warnings,
        dt=problem.dt, **fields_)


def _time_offset_warning(result: CalibrationResult, period: float) -> None:
    tau, correlation = result.time_offset_estimate
    applied = result.corrections.get('time_offset', 0.0)
    if np.isfinite(tau) and abs(tau - applied) > max(2.0 * period, 0.02) and correlation > 0.5:
        what = 'latency from command to motion' if result.model == 'velocity' else \
            'misaligned stamps'
        result.warnings.append(f'the reference lags the control by {tau:.3f} s ({what}); the '
                               'model has no delay, so this inflates the alphas; rerun with '
                               'time_offset=auto (--time-offset auto) if the node will see '
                               'aligned data')


def calibrate_odometry(odom: PoseStream, reference: PoseStream,
                       settings: Optional[CalibrationSettings] = None) -> CalibrationResult:
    """
    Calibrate the odometry model's alpha1..alpha4 from an odometry and a reference stream.

    Intervals are cut with the node's update gates (``update_min_d`` / ``update_min_a``) on the
    odometry stream; the reference is interpolated (SE(2)) at the intervals' end stamps plus the
    time offset. The alphas thus describe the node's updates as configured; other gates need
    another calibration (the noise is not rate-invariant).
    """
    settings = (settings or CalibrationSettings()).validate()
    timing: Dict[str, float] = {}
    began = time.perf_counter()
    notes = {f'odometry_{k}': v for k, v in odom.notes.items()}
    notes.update({f'reference_{k}': v for k, v in reference.notes.items()})
    if len(odom) < 2 or len(reference) < 2:
        raise CalibrationError('need at least 2 odometry and 2 reference poses')
    odom_delta = se2_relative(odom.poses[:-1], odom.poses[1:])
    odom_dt = np.diff(odom.stamps)
    odom_velocity = np.stack([odom_delta[:, 0] / odom_dt, odom_delta[:, 2] / odom_dt], axis=1)
    tau_estimate = estimate_time_offset(0.5 * (odom.stamps[:-1] + odom.stamps[1:]),
                                        odom_velocity, reference)
    tau = settings.time_offset
    if tau is None:
        tau = tau_estimate[0] if np.isfinite(tau_estimate[0]) else 0.0
    jitter = settings.reference_jitter
    if jitter is None:
        still = np.flatnonzero(np.all(odom_delta == 0.0, axis=1))
        rest_start, _ = interpolate_poses(reference, odom.stamps[still] + (tau or 0.0),
                                          settings.max_reference_gap)
        rest_end, _ = interpolate_poses(reference, odom.stamps[still + 1] + (tau or 0.0),
                                        settings.max_reference_gap)
        valid = np.all(np.isfinite(rest_start), axis=1) & np.all(np.isfinite(rest_end), axis=1)
        jitter = min(estimate_reference_jitter(reference, rest_start[valid], rest_end[valid]),
                     estimate_reference_jitter(reference))
    first, last, jumps = odometry_gate_intervals(
        odom, settings.update_min_d, settings.update_min_a, settings.max_odom_jump_distance,
        settings.max_odom_jump_angle)
    drops: Counter = Counter()
    if jumps:
        drops['odometry_jump'] = jumps
    if first.size == 0:
        raise CalibrationError('the odometry never passed the update gates '
                               f'(update_min_d={settings.update_min_d} m, '
                               f'update_min_a={settings.update_min_a} rad): no intervals')
    t0, t1 = odom.stamps[first], odom.stamps[last]

    def intervals(ref: PoseStream):
        x_prev, code0 = interpolate_poses(ref, t0 + tau, settings.max_reference_gap)
        x_t, code1 = interpolate_poses(ref, t1 + tau, settings.max_reference_gap)
        return x_prev, x_t, np.maximum(code0, code1)

    x_prev, x_t, code = intervals(reference)
    for value, reason in INTERPOLATION_REASONS.items():
        if np.any(code == value):
            drops[reason] = int(np.count_nonzero(code == value))
    ok = code == 0
    u = np.stack([odom.poses[first], odom.poses[last]], axis=1)[ok]
    duration = (t1 - t0)[ok]
    control_delta = se2_relative(u[:, 0], u[:, 1])
    systematic = estimate_systematic_errors(control_delta, se2_relative(x_prev[ok], x_t[ok]))
    corrections = _decide_corrections(systematic, settings)
    systematic_after = None
    if corrections:
        reference = _apply_corrections(reference, corrections)
        x_prev, x_t, code = intervals(reference)
        x_prev, x_t = x_prev[ok], x_t[ok]
        systematic_after = estimate_systematic_errors(control_delta,
                                                      se2_relative(x_prev, x_t))
    else:
        x_prev, x_t = x_prev[ok], x_t[ok]
    corrections['time_offset'] = float(tau)
    if settings.correct_scale:
        k_t = 1.0 + systematic.translation_scale.value
        k_r = 1.0 + (systematic.rotation_scale.value
                     if np.isfinite(systematic.rotation_scale.value) else 0.0)
        scaled = control_delta * np.array([k_t, k_t, k_r])
        u = np.stack([u[:, 0], se2_compose(u[:, 0], scaled)], axis=1)
        corrections['translation_scale'] = k_t
        corrections['rotation_scale'] = k_r
        control_delta = scaled
    reference_delta = se2_relative(x_prev, x_t)
    rest = _rest_offsets(control_delta, reference_delta, duration,
                         _still(control_delta, duration, settings, 0.0),
                         _still(reference_delta, duration, settings, jitter))
    problem = odometry_problem(u, x_prev, x_t, min_translation=settings.min_translation,
                               fold_reverse=settings.fold_reverse,
                               reference_min_translation=settings.reference_min_translation)
    reference_trans = np.hypot(reference_delta[:, 0], reference_delta[:, 1])
    control_trans = np.hypot(control_delta[:, 0], control_delta[:, 1])
    # the reference's direction of motion (rot1_hat) is noise when it moved little more than
    # its jitter: sqrt(2) jitter / trans > 0.1 rad
    ill = (reference_trans >= settings.reference_min_translation) & (reference_trans > 0.0) & \
        (reference_trans < 10.0 * math.sqrt(2.0) * jitter)
    straddle = (control_trans < settings.min_translation) & \
        (reference_trans >= settings.min_translation)
    if np.any(straddle):
        notes['rotation_in_place_reference_translated'] = int(np.count_nonzero(straddle))
    kinds = classify_motion(control_trans, control_delta[:, 2], duration, settings.still_speed,
                            settings.still_turn_rate, settings.turn_radius)
    if np.any(ill):
        notes['ill_conditioned'] = int(np.count_nonzero(ill))
        if settings.ill_conditioned == 'drop':
            drops['ill_conditioned'] = int(np.count_nonzero(ill))
            problem, kinds = problem.subset(~ill), kinds[~ill]
    timing['prepare'] = time.perf_counter() - began
    result = _finish('odometry', problem, kinds, settings, drops, intervals_cut=int(first.size),
                     notes=notes, systematic=systematic, systematic_after=systematic_after,
                     corrections=corrections, time_offset_estimate=tau_estimate,
                     reference_jitter=float(jitter), rest=rest, timing=timing)
    _time_offset_warning(result, float(np.median(odom_dt)))
    return result


def calibrate_velocity(commands: VelocityStream, reference: PoseStream,
                       settings: Optional[CalibrationSettings] = None) -> CalibrationResult:
    """
    Calibrate the velocity model's alpha1..alpha6 from velocities and a reference stream.

    ``commands`` are ``cmd_vel`` commands or measured velocities (the node's
    ``velocity_source``). Intervals are the node's update grid ``k / update_rate`` with the
    commands in force (``cmd_vel_timeout``); the reference is interpolated at the grid times
    plus the time offset. Intervals without a nonzero command (the node applies no update) are
    not fitted; they measure the reference's motion at rest.
    """
    settings = (settings or CalibrationSettings()).validate()
    timing: Dict[str, float] = {}
    began = time.perf_counter()
    notes = {f'velocity_{k}': v for k, v in commands.notes.items()}
    notes.update({f'reference_{k}': v for k, v in reference.notes.items()})
    if len(commands) < 1 or len(reference) < 2:
        raise CalibrationError('need at least 1 velocity and 2 reference poses')
    tau_estimate = estimate_time_offset(commands.stamps, commands.velocities, reference,
                                        hold=True)
    tau = settings.time_offset
    if tau is None:
        tau = tau_estimate[0] if np.isfinite(tau_estimate[0]) else 0.0
    grid = velocity_grid_intervals(commands, settings.update_rate, settings.cmd_vel_timeout,
                                   until=min(reference.stamps[-1] - tau,
                                             commands.stamps[-1] + settings.cmd_vel_timeout))
    if grid.start.size == 0:
        raise CalibrationError('the velocity stream and the reference do not overlap on the '
                               'update grid: no intervals')
    dt = 1.0 / settings.update_rate
    drops: Counter = Counter()

    def intervals(ref: PoseStream):
        x_prev, code0 = interpolate_poses(ref, grid.start + tau, settings.max_reference_gap)
        x_t, code1 = interpolate_poses(ref, grid.end + tau, settings.max_reference_gap)
        return x_prev, x_t, np.maximum(code0, code1)

    x_prev, x_t, code = intervals(reference)
    for value, reason in INTERPOLATION_REASONS.items():
        if np.any(code == value):
            drops[reason] = int(np.count_nonzero(code == value))
    ok = code == 0
    moving = grid.moving & ok
    standing = ~grid.moving & ok
    if np.any(standing):
        drops['standing_still'] = int(np.count_nonzero(standing))
    jitter = settings.reference_jitter
    if jitter is None:
        # deep rest: no motion command for a second (the robot may coast after a stop)
        window = max(1, int(round(settings.update_rate)))
        moving_count = np.convolve(grid.moving.astype(float), np.ones(window), 'full')
        recent = moving_count[:grid.moving.size]
        deep = standing & (recent == 0.0)
        jitter = min(estimate_reference_jitter(reference, x_prev[deep], x_t[deep]),
                     estimate_reference_jitter(reference))
    v, w = grid.mean_control[:, 0], grid.mean_control[:, 1]
    half = 0.5 * w * dt
    chord = v * dt * _sin_over(half)
    control_delta = np.stack([chord * np.cos(half), chord * np.sin(half), w * dt], axis=1)
    systematic = estimate_systematic_errors(control_delta[moving],
                                            se2_relative(x_prev[moving], x_t[moving]))
    # commands predict the motion poorly (latency, scale): their lever arm and heading offset
    # estimates are confounded, so 'auto' only reports them
    corrections = _decide_corrections(systematic, settings, measured_control=False)
    systematic_after = None
    if corrections:
        reference = _apply_corrections(reference, corrections)
        x_prev, x_t, _ = intervals(reference)
        systematic_after = estimate_systematic_errors(
            control_delta[moving], se2_relative(x_prev[moving], x_t[moving]))
    corrections['time_offset'] = float(tau)
    reference_delta = se2_relative(x_prev, x_t)
    duration = np.full(grid.start.size, dt)
    rest = _rest_offsets(control_delta[ok], reference_delta[ok], duration[ok],
                         standing[ok],
                         _still(reference_delta[ok], duration[ok], settings, jitter))
    pieces = grid.piece_controls[moving]
    weights = np.square(grid.piece_durations[moving] / dt)
    mean = grid.mean_control[moving]
    if settings.correct_scale:
        k_t = 1.0 + systematic.translation_scale.value
        k_r = 1.0 + (systematic.rotation_scale.value
                     if np.isfinite(systematic.rotation_scale.value) else 0.0)
        factor = np.array([k_t, k_r])
        pieces, mean = pieces * factor, mean * factor
        corrections['translation_scale'] = k_t
        corrections['rotation_scale'] = k_r
    notes['multi_piece_intervals'] = int(np.count_nonzero(
        np.count_nonzero(grid.piece_durations[moving], axis=1) > 1))
    problem = velocity_problem(mean, dt, x_prev[moving], x_t[moving], piece_controls=pieces,
                               piece_weights=weights)
    moved = reference_delta[moving]
    chord_ref = np.hypot(moved[:, 0], moved[:, 1])
    ill = (chord_ref > 0.0) & (chord_ref < 10.0 * math.sqrt(2.0) * jitter)
    kinds = classify_motion(np.abs(mean[:, 0]) * dt, mean[:, 1] * dt, np.full(mean.shape[0], dt),
                            settings.still_speed, settings.still_turn_rate, settings.turn_radius)
    if np.any(ill):
        notes['ill_conditioned'] = int(np.count_nonzero(ill))
        if settings.ill_conditioned == 'drop':
            drops['ill_conditioned'] = int(np.count_nonzero(ill))
            problem, kinds = problem.subset(~ill), kinds[~ill]
    timing['prepare'] = time.perf_counter() - began
    result = _finish('velocity', problem, kinds, settings, drops,
                     intervals_cut=int(np.count_nonzero(grid.moving)), notes=notes,
                     systematic=systematic, systematic_after=systematic_after,
                     corrections=corrections, time_offset_estimate=tau_estimate,
                     reference_jitter=float(jitter), rest=rest, timing=timing)
    _time_offset_warning(result, dt)
    return result


# --- output -----------------------------------------------------------------------------------

def _interval_text(fit: AlphaFit) -> List[str]:
    low, high = fit.interval(0.95)
    se = fit.standard_errors('hessian')
    se_sandwich = fit.standard_errors('sandwich')
    units = ALPHA_UNITS[fit.model]
    lines = []
    for j, alpha in enumerate(fit.alphas):
        name = f'alpha{j + 1}'
        if fit.at_bound[j]:
            lines.append(f'  {name} = 0 (at the lower bound {ALPHA_MIN:g}; 95% upper limit '
                         f'{high[j]:.3g})  [{units[j]}]')
        else:
            lines.append(f'  {name} = {alpha:.4g}  95% [{low[j]:.3g}, {high[j]:.3g}]  '
                         f'se(log) {se[j]:.3f} (sandwich {se_sandwich[j]:.3f})  [{units[j]}]')
    return lines


def format_report(result: CalibrationResult) -> str:
    """Format a :class:`CalibrationResult` as the text report the command prints."""
    s = result.settings
    fit = result.fit
    lines = [f'== {result.model} model, {fit.distribution} noise ==']
    if result.model == 'odometry':
        lines.append(f'intervals cut like the node: update_min_d={s.update_min_d} m, '
                     f'update_min_a={s.update_min_a} rad, min_translation={s.min_translation}'
                     f' m, fold_reverse={s.fold_reverse}; these alphas suit the node only '
                     'with these settings')
    else:
        lines.append(f'intervals cut like the node: update_rate={s.update_rate} Hz '
                     f'(dt={1.0 / s.update_rate:.3f} s), cmd_vel_timeout={s.cmd_vel_timeout} s;'
                     ' these alphas suit the node only with these settings')
    dropped = ', '.join(f'{k} {v}' for k, v in sorted(result.dropped.items())) or 'none'
    lines.append(f'intervals: {result.intervals_cut} cut, {result.intervals_used} fitted; '
                 f'dropped: {dropped}')
    if result.notes:
        lines.append('notes: ' + ', '.join(f'{k} {v}' for k, v in sorted(result.notes.items())))
    lines.append('kinds (fitted intervals): ' + ', '.join(
        f'{k} {v}' for k, v in result.kind_counts.items()))
    lines.append(f'fit: {fit.seconds:.2f} s, {fit.evaluations} evaluations, '
                 f'{fit.agreeing_starts}/{fit.starts} starts agree, converged={fit.converged}')
    lines.extend(_interval_text(fit))
    if fit.robust:
        lines.append(f'outliers: mixture weight {fit.outlier_fraction:.2%}, '
                     f'{int(np.count_nonzero(fit.outliers))} intervals more likely outliers '
                     'than not (wheel slip, kidnapping, reference glitches)')
    n = max(fit.n_intervals, 1)
    lines.append('log-likelihood per interval (all data, robust objective): fitted '
                 f'{fit.log_likelihood / n:.3f}; model alone: fitted '
                 f'{fit.model_log_likelihood / n:.3f}, Nav2 defaults (0.2) '
                 f'{result.nav2_log_likelihood / n:.3f}')
    held = result.heldout
    if held is not None:
        fitted, nav2 = held.log_likelihood, held.nav2_log_likelihood
        finite = np.isfinite(fitted) & np.isfinite(nav2)
        lines.append(f'held-out ({held.folds}-fold, blocks of {s.block_length}): mean '
                     f'log-likelihood fitted {np.mean(fitted[finite]):.3f} vs Nav2 '
                     f'{np.mean(nav2[finite]):.3f} (median {np.median(fitted):.3f} vs '
                     f'{np.median(nav2):.3f}); fitted better on {np.mean(fitted > nav2):.0%} '
                     'of intervals')
        impossible = np.count_nonzero(~np.isfinite(fitted)), np.count_nonzero(~np.isfinite(nav2))
        if any(impossible):
            lines.append(f'  impossible under the model (outside the noise support, left out of '
                         f'the means): fitted {impossible[0]}, Nav2 {impossible[1]} intervals')
        lines.append('held-out coverage of the predicted cloud (fraction of truths inside the '
                     'p-region):')
        header = '  kind        n     ' + '  '.join(
            f'fit {int(round(100 * lv))}% / nav2' for lv in s.levels)
        lines.append(header)
        for kind in KINDS + ('all',):
            count = held.coverage['fitted'][kind][s.levels[0]][1]
            cells = []
            for level in s.levels:
                f_cov = held.coverage['fitted'][kind][level][0]
                n_cov = held.coverage['nav2'][kind][level][0]
                cells.append(f'{f_cov:8.1%} / {n_cov:6.1%}' if count else '       n/a       ')
            lines.append(f'  {kind:9s} {count:6d}  ' + '  '.join(cells))
    sys_ = result.systematic
    lines.append('systematic errors (zero-mean model cannot represent them):')
    lines.append(f'  translation scale - 1: {sys_.translation_scale}'
                 + ('  SIGNIFICANT' if sys_.translation_scale.significant else ''))
    lines.append(f'  rotation scale - 1:    {sys_.rotation_scale}'
                 + ('  SIGNIFICANT' if sys_.rotation_scale.significant else ''))
    lines.append(f'  heading offset (rad):  {sys_.heading_offset}'
                 + ('  SIGNIFICANT' if sys_.heading_offset.significant else ''))
    lines.append(f'  lever arm (m):         x {sys_.lever_arm_x}, y {sys_.lever_arm_y}'
                 + ('  SIGNIFICANT' if sys_.lever_arm_significant else ''))
    applied = {k: v for k, v in result.corrections.items() if k != 'time_offset'}
    if applied:
        lines.append('  corrected before the fit: ' + ', '.join(
            f'{k} {v:.4g}' for k, v in applied.items()))
        if result.systematic_after is not None:
            after = result.systematic_after
            lines.append(f'  after correction: heading {after.heading_offset}, lever arm x '
                         f'{after.lever_arm_x}, y {after.lever_arm_y}')
    tau, corr = result.time_offset_estimate
    lines.append(f'  time offset (reference lags control): estimate {tau:.4f} s (correlation '
                 f'{corr:.2f}; resolution about one sample period); applied '
                 f'{result.corrections.get("time_offset", 0.0):.4f} s')
    rest = result.rest
    lines.append(f'  at rest: control velocity while the reference stood still: v '
                 f'{rest.control_v} m/s, omega {rest.control_omega} rad/s '
                 f'({rest.control_count} intervals); reference velocity while the control '
                 f'stood still: v {rest.reference_v} m/s, omega {rest.reference_omega} rad/s '
                 f'({rest.reference_count} intervals)')
    lines.append(f'  reference jitter: {result.reference_jitter * 1000:.3f} mm')
    for warning in result.warnings:
        lines.append(f'warning: {warning}')
    return '\n'.join(lines)


def parameter_yaml(results: Sequence[CalibrationResult], model: Optional[str] = None,
                   write_settings: bool = False, source: str = '',
                   velocity_source: Optional[str] = None) -> str:
    """
    Return a ROS 2 parameter file the node loads directly (``--params-file``).

    ``/**: ros__parameters: model, odometry.alpha1..4, velocity.alpha1..6`` for the models in
    ``results``; ``model`` defaults to the first result's. The interval settings the alphas
    belong to are written as comments, or with ``write_settings`` as the node's parameters
    (``update_min_d``, ``update_min_a``, ``update_rate``, ``cmd_vel_timeout``,
    ``odometry.min_translation``, ``odometry.fold_reverse``, ``velocity.source``,
    ``noise.distribution``).
    """
    if not results:
        raise CalibrationError('no calibration results to write')
    model = model or results[0].model
    lines = ['# Motion model alphas fitted by motion_model_calibrate (maximum likelihood).']
    if source:
        lines.append(f'# Data: {source}')
    top: List[str] = []
    extra: Dict[str, List[str]] = {'odometry': [], 'velocity': []}
    for result in results:
        s = result.settings
        if result.model == 'odometry':
            lines.append(f'# odometry: {result.fit.distribution} noise, intervals cut with '
                         f'update_min_d={s.update_min_d}, update_min_a={s.update_min_a}, '
                         f'min_translation={s.min_translation}, fold_reverse={s.fold_reverse}; '
                         f'{result.intervals_used} intervals.')
            top += [f'    update_min_d: {float(s.update_min_d)!r}',
                    f'    update_min_a: {float(s.update_min_a)!r}']
            extra['odometry'] += [f'      min_translation: {float(s.min_translation)!r}',
                                  f'      fold_reverse: {"true" if s.fold_reverse else "false"}']
        else:
            lines.append(f'# velocity: {result.fit.distribution} noise, update_rate='
                         f'{s.update_rate} Hz, cmd_vel_timeout={s.cmd_vel_timeout} s; '
                         f'{result.intervals_used} intervals.')
            top += [f'    update_rate: {float(s.update_rate)!r}',
                    f'    cmd_vel_timeout: {float(s.cmd_vel_timeout)!r}']
            if velocity_source:
                extra['velocity'].append(f'      source: {velocity_source}')
    lines.append('# The noise is not rate-invariant: use these alphas with these settings.')
    lines += ['/**:', '  ros__parameters:', f'    model: {model}']
    if write_settings:
        lines += top
        chosen = next((r for r in results if r.model == model), results[0])
        lines += ['    noise:', f'      distribution: {chosen.fit.distribution}']
    for result in results:
        lines.append(f'    {result.model}:')
        for j, value in enumerate(result.fit.alphas_object().as_tuple()):
            lines.append(f'      alpha{j + 1}: {float(value)!r}')
        if write_settings:
            lines += extra[result.model]
    return '\n'.join(lines) + '\n'


__all__ = [
    'ALPHA_MAX', 'ALPHA_MIN', 'AlphaFit', 'CalibrationError', 'CalibrationResult',
    'CalibrationSettings', 'Estimate', 'HeldOut', 'KINDS', 'LEVELS', 'NAV2_DEFAULT_ALPHA',
    'NoiseProblem', 'PoseStream', 'RestOffsets', 'SystematicErrors', 'VelocityGrid',
    'VelocityStream', 'calibrate_odometry', 'calibrate_velocity', 'classify_motion',
    'correct_reference', 'cross_validate', 'estimate_reference_jitter',
    'estimate_systematic_errors', 'estimate_time_offset', 'fit_alphas', 'fit_odometry_alphas',
    'fit_velocity_alphas', 'format_report', 'interpolate_poses', 'interval_log_likelihood',
    'moment_alphas', 'noise_statistic', 'odometry_gate_intervals', 'odometry_problem',
    'parameter_yaml', 'region_threshold', 'se2_compose', 'se2_interpolate', 'se2_relative',
    'velocity_grid_intervals', 'velocity_problem',
]
