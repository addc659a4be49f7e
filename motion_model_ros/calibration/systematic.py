"""
Systematic errors a zero-mean model cannot represent, and the reference corrected for them.

Scale errors, the reference's heading offset and lever arm, a time offset, and velocity offsets
at rest.
"""

from dataclasses import dataclass
import math
from typing import Tuple

import numpy as np
from numpy.typing import ArrayLike
from scipy import optimize, stats

from ..core.angles import wrap_angle
from .se2 import se2_relative
from .streams import PoseStream

#: Smallest systematic errors worth reporting as significant or correcting: lever arm (m),
#: heading offset (rad), relative scale error.
LEVER_ARM_MINIMUM = 0.002
HEADING_MINIMUM = 0.002
SCALE_MINIMUM = 0.002
#: Fewest intervals for any systematic estimate, and fewest turning ones for the rotation scale.
SYSTEMATIC_MIN_INTERVALS = 5
ROTATION_MIN_INTERVALS = 3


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

    @property
    def estimated(self) -> bool:
        """Whether there was data for it (an empty category has value NaN)."""
        return math.isfinite(self.value)

    def __str__(self) -> str:
        """Format as ``value +- stderr``; ``none`` without data, never ``nan +- inf``."""
        if not self.estimated:
            return 'none'
        if not math.isfinite(self.stderr):
            return f'{self.value:.4g} (standard error unknown: too few intervals)'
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


def estimate_systematic_errors(control_delta: ArrayLike,
                               reference_delta: ArrayLike) -> SystematicErrors:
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
    if n < SYSTEMATIC_MIN_INTERVALS:
        return SystematicErrors(nan, nan, nan, nan, nan, n)
    cos_t, sin_t = np.cos(r[:, 2]), np.sin(r[:, 2])
    distance = np.hypot(c[:, 0], c[:, 1])
    turn = np.abs(c[:, 2])

    rotating = turn > 1e-6
    rotation = nan
    k_r = 1.0
    if np.count_nonzero(rotating) >= ROTATION_MIN_INTERVALS:
        ct, rt = c[rotating, 2], r[rotating, 2]
        weight = np.ones(ct.size)
        for iteration in range(3):
            def rot_residual(k: np.ndarray, weight: np.ndarray = weight) -> np.ndarray:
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

    def position_residual(beta: np.ndarray, scale: np.ndarray) -> np.ndarray:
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


def estimate_time_offset(control_stamps: ArrayLike, control_velocity: ArrayLike,
                         reference: PoseStream,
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


def rest_offsets(control_delta: np.ndarray, reference_delta: np.ndarray,
                 duration: np.ndarray, control_still: np.ndarray,
                 reference_still: np.ndarray) -> RestOffsets:
    """
    Mean velocities at rest: the control's while the reference stood still, and vice versa.

    ``*_delta`` ``(n, 3)``: relative motions (m, m, rad) over intervals of ``duration`` s;
    ``*_still``: masks of the intervals in which that stream stood still.
    """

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
