"""
Judging a calibration on every interval, in pose space, against a reference with its own noise.

The fit works in the model's noise space (Tables 5.1, 5.5), where an interval without motion has
no noise at all and the reference's direction of motion is undefined when it barely moved. To
judge *every* interval -- standing still and turning in place included -- the prediction is
compared with the reference in pose space: the reference's relative motion
``r = (forward m, left m, turn rad)`` of an interval (in its start frame) against the node's
predicted relative motion, linearised: mean ``mu`` (the control's noise-free motion) and
covariance ``P = G diag(var) G^T`` (``G`` the Jacobian of the motion with respect to the noise
variables, ``var`` the model's variances), convolved with the reference noise ``R`` (position
noise ``sigma_p`` per axis and heading noise ``sigma_theta`` at both ends, independent):

    d^2 = (r - mu)^T (P + R)^-1 (r - mu),   log p = log N(r; mu, P + R)

``d^2`` is chi-square with 3 degrees of freedom for a Gaussian cloud, so the truth is inside the
``p``-region iff ``d^2 <= chi2.ppf(p, 3)``. The linearisation ignores the curvature of a cloud
with large rotation noise (the "banana"); at the levels reported this shifts a coverage by a
few points at most, the same for the fitted alphas and for Nav2's defaults.

The reference noise is estimated by maximum likelihood of this Gaussian over the intervals,
alphas fixed (:func:`estimate_reference_noise`); it is determined by the intervals with little
motion (standing still, small steps), where the model's spread vanishes.

Kinds (by the control): ``still``, ``turning`` (in place), ``driving``, ``mixed`` (a velocity
interval that starts or stops inside, or switches between turning in place and driving; an
odometry interval that both turns more than ``mixed_turn`` rad and drives more than the
turning-in-place radius allows: a corner).
"""

from dataclasses import dataclass
import math
from typing import Dict, Optional, Sequence, Tuple

import numpy as np
from scipy import optimize, stats

from ..core.angles import wrap_angle
from ..core.odometry_model import odometry_deltas, odometry_variances
from ..core.velocity_model import velocity_variances

#: Kinds of interval of the every-interval table (by the control).
JUDGE_KINDS = ('driving', 'turning', 'still', 'mixed')
#: Levels of the regions whose coverage is reported.
JUDGE_LEVELS = (0.5, 0.9, 0.99)
#: Added to the diagonal of every covariance (1 um, 1 urad): keeps an exactly predicted
#: motion with no noise finite without changing any real one.
RIDGE = 1e-12


@dataclass(frozen=True)
class ReferenceNoise:
    """Reference noise at each pose: ``position`` m per axis, ``heading`` rad; how found."""

    position: float
    heading: float
    method: str = 'given'

    def __str__(self) -> str:
        """Format as millimetres and milliradians."""
        return (f'{self.position * 1000:.3g} mm, {self.heading * 1000:.3g} mrad '
                f'({self.method})')


def odometry_prediction(u, alphas, min_translation: float, fold_reverse: bool,
                        rotation_center_offset: float = 0.0
                        ) -> Tuple[np.ndarray, np.ndarray]:
    """
    Return the odometry model's predicted relative motion: mean (n, 3), covariance (n, 3, 3).

    ``u`` ``(n, 2, 3)`` odometry pose pairs; the sampler (Table 5.6) moves
    ``(trans_hat cos rot1_hat, trans_hat sin rot1_hat, rot1_hat + rot2_hat)``. A rotation centre
    offset ``c`` (m, :mod:`motion_model_ros.core.odometry_model`) keeps the mean and adds
    ``c (cos phi - cos phi', sin phi - sin phi')`` to the position (``phi`` the turn): the
    Jacobian gains the factor ``[[1, 0, c sin phi], [0, 1, -c cos phi], [0, 0, 1]]``.
    """
    u = np.asarray(u, dtype=np.float64)
    offset = float(rotation_center_offset)
    rot1, trans, rot2 = odometry_deltas(u[:, 0], u[:, 1], min_translation)
    var = np.stack(odometry_variances(rot1, trans, rot2, alphas, fold_reverse), axis=1)
    c, s = np.cos(rot1), np.sin(rot1)
    mean = np.stack([trans * c, trans * s, wrap_angle(rot1 + rot2)], axis=1)
    jacobian = np.zeros((u.shape[0], 3, 3))
    jacobian[:, 0, 0], jacobian[:, 0, 1] = -trans * s, c
    jacobian[:, 1, 0], jacobian[:, 1, 1] = trans * c, s
    jacobian[:, 2, 0], jacobian[:, 2, 2] = 1.0, 1.0
    if offset != 0.0:
        turn = mean[:, 2]
        lever = np.zeros_like(jacobian)
        lever[:, 0, 0] = lever[:, 1, 1] = lever[:, 2, 2] = 1.0
        lever[:, 0, 2] = offset * np.sin(turn)
        lever[:, 1, 2] = -offset * np.cos(turn)
        jacobian = np.einsum('nij,njk->nik', lever, jacobian)
    return mean, _propagate(jacobian, var)


def _arc(v, omega, gamma, dt: float) -> np.ndarray:
    """Relative motion of the velocity sampler (Table 5.3): the arc, then the final turn."""
    phi = omega * dt
    half = 0.5 * phi
    with np.errstate(invalid='ignore', divide='ignore'):
        ratio = np.where(np.abs(half) < 1e-6, 1.0 - half * half / 6.0, np.sin(half) / half)
    chord = v * dt * ratio
    return np.stack([chord * np.cos(half), chord * np.sin(half), phi + gamma * dt], axis=-1)


def velocity_prediction(piece_controls, piece_durations, dt: float, alphas
                        ) -> Tuple[np.ndarray, np.ndarray]:
    """
    Return the velocity model's predicted relative motion over one update of ``dt`` s.

    ``piece_controls`` ``(n, P, 2)`` and ``piece_durations`` ``(n, P)`` (s): the node's
    constant-velocity pieces (zero-padded). The mean is the arc of the duration-weighted mean
    control; the noise of each piece is independent with weight ``(duration / dt)^2`` (as in
    the fit). An interval without a nonzero piece gets no motion and no spread (the node does
    not update).
    """
    controls = np.asarray(piece_controls, dtype=np.float64)
    durations = np.asarray(piece_durations, dtype=np.float64)
    weights = np.square(durations / dt)
    mean_control = np.sum(controls * durations[..., None], axis=1) / dt
    per_piece = velocity_variances(controls[..., 0], controls[..., 1], alphas)
    var = np.stack([np.sum(weights * part, axis=1) for part in per_piece], axis=1)
    v, omega = mean_control[:, 0], mean_control[:, 1]
    zero = np.zeros_like(v)
    mean = _arc(v, omega, zero, dt)
    step_v = 1e-6 * np.maximum(np.abs(v), 1e-3)
    step_w = 1e-6 * np.maximum(np.abs(omega), 1e-3)
    jacobian = np.empty((v.shape[0], 3, 3))
    jacobian[:, :, 0] = (_arc(v + step_v, omega, zero, dt) - _arc(v - step_v, omega, zero, dt)) \
        / (2.0 * step_v[:, None])
    jacobian[:, :, 1] = (_arc(v, omega + step_w, zero, dt) - _arc(v, omega - step_w, zero, dt)) \
        / (2.0 * step_w[:, None])
    jacobian[:, :, 2] = [0.0, 0.0, dt]
    return mean, _propagate(jacobian, var)


def _propagate(jacobian: np.ndarray, variances: np.ndarray) -> np.ndarray:
    return np.einsum('nij,nj,nkj->nik', jacobian, variances, jacobian)


def reference_covariance(motion, noise: ReferenceNoise) -> np.ndarray:
    """
    Covariance ``(n, 3, 3)`` of a reference relative motion ``motion`` ``(n, 3)`` from its noise.

    Independent noise ``diag(sp^2, sp^2, st^2)`` at both poses: the end pose adds it directly,
    the start pose adds it rotated plus the start heading's error turning the displacement,
    ``d r_xy / d theta_a = (r_y, -r_x)``.
    """
    motion = np.asarray(motion, dtype=np.float64)
    sp2, st2 = noise.position ** 2, noise.heading ** 2
    lever = np.stack([motion[:, 1], -motion[:, 0]], axis=1)
    cov = np.zeros((motion.shape[0], 3, 3))
    cov[:, :2, :2] = 2.0 * sp2 * np.eye(2) + st2 * lever[:, :, None] * lever[:, None, :]
    cov[:, :2, 2] = -st2 * lever
    cov[:, 2, :2] = -st2 * lever
    cov[:, 2, 2] = 2.0 * st2
    return cov


def gaussian_judge(observed, mean, covariance) -> Tuple[np.ndarray, np.ndarray]:
    """
    Return ``(d^2 (n,), log density (n,))`` of the observed motions under ``N(mean, cov)``.

    The turn's residual is wrapped; log density in log 1/(m^2 rad).
    """
    residual = np.asarray(observed, dtype=np.float64) - mean
    residual[:, 2] = wrap_angle(residual[:, 2])
    cov = covariance + RIDGE * np.eye(3)
    solved = np.linalg.solve(cov, residual[..., None])[..., 0]
    d2 = np.einsum('ni,ni->n', residual, solved)
    _, logdet = np.linalg.slogdet(cov)
    return d2, -0.5 * (d2 + logdet) - 1.5 * math.log(2.0 * math.pi)


def student_judge(observed, mean, covariance, dof: float) -> Tuple[np.ndarray, np.ndarray]:
    """
    Return ``(d^2, log density)`` under the multivariate Student-t of covariance ``covariance``.

    The node's variance-matched t (:mod:`motion_model_ros.core.noise`): scale matrix
    ``S = C (nu - 2) / nu``; ``d^2`` is the Mahalanobis distance in ``C`` (as
    :func:`gaussian_judge`), so ``d^2 / (3 (nu - 2) / nu)`` is ``F(3, nu)`` and the log density
    is ``lgamma((nu + 3) / 2) - lgamma(nu / 2) - 3/2 log(pi (nu - 2)) - 1/2 log det C
    - (nu + 3) / 2 log(1 + d^2 / (nu - 2))``. The reference noise inside ``C`` is taken as
    t-distributed with the model's noise (one mixing variable), as the pose-space t fit does.
    """
    d2, log_gauss = gaussian_judge(observed, mean, covariance)
    logdet = -2.0 * (log_gauss + 0.5 * d2 + 1.5 * math.log(2.0 * math.pi))
    spread = dof - 2.0
    log_p = (math.lgamma(0.5 * (dof + 3.0)) - math.lgamma(0.5 * dof)
             - 1.5 * math.log(math.pi * spread) - 0.5 * logdet
             - 0.5 * (dof + 3.0) * np.log1p(d2 / spread))
    return d2, log_p


def region_limit(level: float, dof: Optional[float] = None) -> float:
    """Return the ``level``-quantile of ``d^2``: chi2(3), or ``3 (nu - 2) / nu F(3, nu)``."""
    if dof is None:
        return float(stats.chi2.ppf(level, 3))
    return float(3.0 * (dof - 2.0) / dof * stats.f.ppf(level, 3, dof))


def estimate_reference_noise(observed, mean, covariance, *, floor: float = 1e-6,
                             dof: Optional[float] = None) -> ReferenceNoise:
    """
    Maximum-likelihood reference noise given the model's prediction (alphas fixed).

    Maximises ``sum log p(r; mu, P + R(sigma_p, sigma_theta))`` over ``log sigma``
    (Nelder-Mead from the residuals' scale), ``p`` the normal or, with ``dof``, the node's
    Student-t of :func:`student_judge`; ``floor`` (m, rad) bounds both from below.
    """
    observed = np.asarray(observed, dtype=np.float64)

    def negative(log_sigma: np.ndarray) -> float:
        noise = ReferenceNoise(*np.exp(log_sigma))
        total = covariance + reference_covariance(observed, noise)
        _, log_p = gaussian_judge(observed, mean, total) if dof is None else \
            student_judge(observed, mean, total, dof)
        value = -float(np.sum(log_p))
        return value if math.isfinite(value) else 1e300

    residual = observed - mean
    start = np.log([max(float(np.median(np.abs(residual[:, :2]))), floor),
                    max(float(np.median(np.abs(wrap_angle(residual[:, 2])))), floor)])
    result = optimize.minimize(negative, start, method='Nelder-Mead',
                               options={'xatol': 1e-3, 'fatol': 1e-6, 'maxiter': 400})
    position, heading = np.maximum(np.exp(result.x), floor)
    return ReferenceNoise(float(position), float(heading), 'maximum likelihood, alphas fixed')


def odometry_kinds(u, duration, still_speed: float = 0.01, still_turn_rate: float = 0.01,
                   turn_radius: float = 0.05, mixed_turn: float = 0.5) -> np.ndarray:
    """Kind index into :data:`JUDGE_KINDS` of each odometry interval ``u`` ``(n, 2, 3)``."""
    u = np.asarray(u, dtype=np.float64)
    delta_xy = u[:, 1, :2] - u[:, 0, :2]
    distance = np.hypot(delta_xy[:, 0], delta_xy[:, 1])
    rotation = np.abs(wrap_angle(u[:, 1, 2] - u[:, 0, 2]))
    duration = np.maximum(np.asarray(duration, dtype=np.float64), 1e-9)
    still = (distance < still_speed * duration) & (rotation < still_turn_rate * duration)
    turning = ~still & (distance < turn_radius * rotation)
    mixed = ~still & ~turning & (rotation > mixed_turn)
    return np.select([still, turning, mixed], [2, 1, 3], 0).astype(np.int8)


def velocity_kinds(piece_controls, piece_durations, dt: float, still_speed: float = 0.01,
                   still_turn_rate: float = 0.01, turn_radius: float = 0.05) -> np.ndarray:
    """Kind index into :data:`JUDGE_KINDS` of each velocity interval (from its pieces)."""
    controls = np.asarray(piece_controls, dtype=np.float64)
    durations = np.asarray(piece_durations, dtype=np.float64)
    v, omega = np.abs(controls[..., 0]), np.abs(controls[..., 1])
    present = durations > 0.0
    piece_still = (v < still_speed) & (omega < still_turn_rate)
    piece_turning = ~piece_still & (v < turn_radius * omega)
    moving_time = np.sum(np.where(present, durations, 0.0), axis=1)
    kinds = np.zeros(controls.shape[0], dtype=np.int8)
    none = ~np.any(present & ~piece_still, axis=1)
    kinds[none] = 2
    turning_all = np.all(~present | piece_turning, axis=1) & ~none
    driving_all = np.all(~present | (~piece_turning & ~piece_still), axis=1) & ~none
    partial = moving_time < dt * (1.0 - 1e-6)  # starts or stops inside the interval
    kinds[turning_all] = 1
    kinds[~none & (partial | ~(turning_all | driving_all))] = 3
    return kinds


@dataclass
class Judgement:
    """
    Every judged interval of one prediction: ``d2``, ``log_density`` ``(n,)`` and ``kinds``.

    ``coverage[kind][level] = (fraction inside, intervals)`` and ``mean_log_density[kind]``
    for ``kind`` in :data:`JUDGE_KINDS` + ``'all'``.
    """

    d2: np.ndarray
    log_density: np.ndarray
    kinds: np.ndarray
    coverage: Dict[str, Dict[float, Tuple[float, int]]]
    mean_log_density: Dict[str, float]


def judge(observed, mean, covariance, kinds, noise: Optional[ReferenceNoise],
          levels: Sequence[float] = JUDGE_LEVELS, mask=None,
          dof: Optional[float] = None) -> Judgement:
    """
    Judge a prediction on intervals (``mask`` selects a subset), convolved with ``noise``.

    ``noise=None`` judges the model alone (the reference taken as exact). ``dof``: judge the
    node's Student-t of that many degrees of freedom (:func:`student_judge`), else the normal.
    """
    observed = np.asarray(observed, dtype=np.float64)
    if mask is not None:
        observed, mean, covariance, kinds = observed[mask], mean[mask], covariance[mask], \
            np.asarray(kinds)[mask]
    total = covariance if noise is None else covariance + reference_covariance(observed, noise)
    d2, log_p = gaussian_judge(observed, mean, total) if dof is None else \
        student_judge(observed, mean, total, dof)
    kinds = np.asarray(kinds)
    coverage: Dict[str, Dict[float, Tuple[float, int]]] = {}
    means: Dict[str, float] = {}
    for index, kind in enumerate(JUDGE_KINDS + ('all',)):
        selected = np.ones(kinds.shape, bool) if kind == 'all' else kinds == index
        count = int(np.count_nonzero(selected))
        coverage[kind] = {level: (float(np.mean(d2[selected] <= region_limit(level, dof)))
                                  if count else math.nan, count) for level in levels}
        means[kind] = float(np.mean(log_p[selected])) if count else math.nan
    return Judgement(d2, log_p, kinds, coverage, means)


__all__ = ['JUDGE_KINDS', 'JUDGE_LEVELS', 'Judgement', 'RIDGE', 'ReferenceNoise',
           'estimate_reference_noise', 'gaussian_judge', 'judge', 'odometry_kinds',
           'odometry_prediction', 'reference_covariance', 'region_limit', 'student_judge',
           'velocity_kinds',
           'velocity_prediction']
