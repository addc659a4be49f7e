"""
The fit's sufficient data: per interval the model's three errors and their variance features.

The errors do not depend on the alphas and the variances are linear in them (``var = F @
alpha``); :func:`interval_log_likelihood` and :func:`noise_statistic` score alphas on them.
"""

from dataclasses import dataclass
import math
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np
from numpy.typing import ArrayLike
from scipy import stats

from ..core.angles import wrap_angle
from ..core.noise import (check_distribution, log_prob, log_prob_student_t_joint,
                          standard_noise, student_t_dof)
from ..core.alphas import OmniAlphas
from ..core.odometry_model import DEFAULT_MIN_TRANSLATION, odometry_deltas, odometry_variances
from ..core.omni_model import DEFAULT_MIN_TRANSLATION as OMNI_MIN_TRANSLATION
from ..core.omni_model import omni_deltas, omni_errors, omni_variances
from ..core.velocity_model import velocity_inverse, velocity_variances
from .errors import CalibrationError

#: The error variables of each model (for labels).
ERROR_NAMES = {
    'odometry': ('rot1 (rad)', 'trans (m)', 'rot2 (rad)'),
    'velocity': ('v (m/s)', 'omega (rad/s)', 'gamma (rad/s)'),
    'omni': ('along (m)', 'rot (rad)', 'strafe (m)'),
}
ALPHA_UNITS = {
    'odometry': ('rad^2/rad^2', 'rad^2/m^2', 'm^2/m^2', 'm^2/rad^2'),
    'velocity': ('m^2/s^2 per (m/s)^2', 'm^2/s^2 per (rad/s)^2', 'rad^2/s^2 per (m/s)^2',
                 'rad^2/s^2 per (rad/s)^2', 'rad^2/s^2 per (m/s)^2', 'rad^2/s^2 per (rad/s)^2'),
    'omni': ('rad^2/rad^2', 'rad^2/m^2', 'm^2/m^2', 'm^2/rad^2', 'm^2/m^2', 'm^2/rad^2'),
}


@dataclass
class NoiseProblem:
    """
    Errors and variance features of intervals, the sufficient data of the alpha fit.

    ``errors``: ``(n, 3)`` the model's three error variables per interval (odometry: rot1 rad,
    trans m, rot2 rad; velocity: v m/s, omega rad/s, gamma rad/s; omni: along m, rot rad,
    strafe m), control minus the value the reference implies. ``features``: ``(n, 3, p)`` with
    ``variance = features @ alphas``.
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
        """Return 4 (odometry), 6 (velocity), 5 or 6 (omni)."""
        return int(self.features.shape[2])

    @property
    def log_outlier_density(self) -> float:
        """Log of the uniform outlier density over the error box (same units as the model)."""
        return float(-np.sum(np.log(2.0 * self.outlier_box)))

    def subset(self, index: np.ndarray) -> 'NoiseProblem':
        """Return the intervals selected by ``index`` (mask or indices), same outlier box."""
        alternative = None if self.alternative is None else self.alternative[index]
        return NoiseProblem(self.model, self.errors[index], self.features[index],
                            self.outlier_box, self.dt, alternative)

    def error_sets(self) -> List[np.ndarray]:
        """Return the error arrays of all preimages (one or two ``(n, 3)`` arrays)."""
        return [self.errors] if self.alternative is None else [self.errors, self.alternative]

    def variances(self, alphas: ArrayLike) -> np.ndarray:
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


def _outlier_box(errors: np.ndarray, minimum: Sequence[float]) -> np.ndarray:
    """Half-widths of the outlier box: the widest error plus 1 %, at least ``minimum``."""
    widest = np.max(np.abs(errors), axis=0) * 1.01 if errors.size else np.zeros(3)
    return np.maximum(np.asarray(minimum, dtype=np.float64), widest)


def odometry_problem(u: ArrayLike, x_prev: ArrayLike, x_t: ArrayLike, *,
                     min_translation: float = DEFAULT_MIN_TRANSLATION,
                     fold_reverse: bool = True,
                     reference_min_translation: float = 0.0) -> NoiseProblem:
    """
    Build the odometry model's problem from odometry pose pairs and reference poses.

    ``u`` ``(n, 2, 3)``: odometry pose pairs; ``x_prev``, ``x_t`` ``(n, 3)``: reference poses
    (m, rad) at the same instants.

    Errors are ``wrap(rot1 - rot1_hat)``, ``trans - trans_hat``, ``wrap(rot2 - rot2_hat)``
    exactly as in :func:`~motion_model_ros.core.odometry_model.log_motion_model_odometry`, and the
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


def omni_problem(u: ArrayLike, x_prev: ArrayLike, x_t: ArrayLike, *,
                 separate_strafe_alpha: bool = False,
                 min_translation: float = OMNI_MIN_TRANSLATION) -> NoiseProblem:
    """
    Build the omni model's problem (Nav2's ``OmniMotionModel``) from odometry and reference.

    ``u`` ``(n, 2, 3)``: odometry pose pairs; ``x_prev``, ``x_t`` ``(n, 3)``: reference poses
    (m, rad). Errors are the sampler's own (:func:`~motion_model_ros.core.omni_model.omni_errors`,
    sign as the other models: control minus what the reference implies): along the step (m),
    rotation (rad), across it (m). The map from them to the pose is a rotation, so this is
    the sampler's exact density and one preimage is all there is. Features: 5 alphas (Nav2's,
    ``alpha4`` in both position variances) or 6 with ``separate_strafe_alpha``.
    """
    u = np.asarray(u, dtype=np.float64)
    x_prev = np.asarray(x_prev, dtype=np.float64)
    x_t = np.asarray(x_t, dtype=np.float64)
    if u.ndim != 3 or u.shape[1:] != (2, 3) or x_prev.shape != (u.shape[0], 3) or \
            x_t.shape != x_prev.shape:
        raise CalibrationError(f'omni intervals need u (n, 2, 3), x_prev and x_t (n, 3); '
                               f'got {u.shape}, {x_prev.shape}, {x_t.shape}')
    p = 6 if separate_strafe_alpha else 5
    shape = OmniAlphas(*([0.0] * 5), 0.0 if separate_strafe_alpha else None)
    errors_hat, _ = omni_errors(x_t, u, x_prev, shape, min_translation)
    errors = -np.stack(errors_hat, axis=1)
    _, trans, rot = omni_deltas(u[:, 0], u[:, 1])
    features = np.empty((u.shape[0], 3, p))
    for j in range(p):
        unit = [0.0] * p
        unit[j] = 1.0
        alphas = OmniAlphas(*unit[:5], unit[5] if separate_strafe_alpha else None)
        features[:, :, j] = np.stack(omni_variances(trans, rot, alphas), axis=1)
    return NoiseProblem('omni', errors, features, _outlier_box(errors, (1.0, math.pi, 1.0)))


def velocity_problem(u: ArrayLike, dt: float, x_prev: ArrayLike, x_t: ArrayLike, *,
                     piece_controls: Optional[ArrayLike] = None,
                     piece_weights: Optional[ArrayLike] = None) -> NoiseProblem:
    """
    Build the velocity model's problem from controls and reference poses.

    ``u`` ``(n, 2)``: controls (m/s, rad/s) held for ``dt`` seconds from ``x_prev`` to ``x_t``
    ``(n, 3)`` (reference poses, m and rad).

    Errors are ``v - v_hat``, ``omega - omega_hat`` and ``-gamma_hat`` with
    :func:`~motion_model_ros.core.velocity_model.velocity_inverse`, as in
    :func:`~motion_model_ros.core.velocity_model.log_motion_model_velocity`. An interval in which
    the node applies several constant-velocity pieces (commands changing inside the update period)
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

def interval_log_likelihood(problem: NoiseProblem, alphas: ArrayLike, distribution: str = 'normal'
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
    dof = student_t_dof(distribution)
    for errors in problem.error_sets():
        if dof is not None:  # one shared mixing variable: a dead component is a Dirac
            joint = log_prob_student_t_joint(errors.T, np.where(dead, 0.0, variances).T, dof)
            totals.append(np.asarray(joint))
            continue
        terms = log_prob(errors, safe, distribution)
        terms = np.where(dead, np.where(errors == 0.0, 0.0, -np.inf), terms)
        with np.errstate(invalid='ignore'):
            totals.append(np.sum(terms, axis=1))
    return totals[0] if len(totals) == 1 else np.logaddexp(*totals)


def noise_statistic(problem: NoiseProblem, alphas: ArrayLike) -> np.ndarray:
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
    dof = student_t_dof(distribution)
    if dof is not None:  # shared mixing: the statistic is 3 (nu - 2) / nu F(3, nu)
        return float(3.0 * (dof - 2.0) / dof * stats.f.ppf(level, 3, dof))
    if distribution != 'triangular':
        return float(stats.chi2.ppf(level, 3))
    key = (distribution, float(level))
    if key not in _THRESHOLD_CACHE:
        draws = standard_noise(np.random.default_rng(20240607), 'triangular', (3, 400_000))
        _THRESHOLD_CACHE[key] = float(np.quantile(np.sum(draws * draws, axis=0), level))
    return _THRESHOLD_CACHE[key]
