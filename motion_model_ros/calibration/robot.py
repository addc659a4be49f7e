"""
Robot-side systematic errors: corrections the node applies to its input before the model.

A zero-mean model cannot represent a robot whose odometry or velocity commands are
systematically off; the alphas would grow to cover the bias. Robot-side errors are therefore
estimated, removed from the control before the alphas are fitted (under
``robot_correction='auto'`` when significant) and written into the parameter file, so that the
node applies the same correction to its input:

- odometry model: ``odometry.translation_scale`` ``k_t`` and ``odometry.rotation_scale``
  ``k_r``: the odometry increment since the last update, ``(dx, dy, dtheta)`` in the last
  update pose's frame, becomes ``(k_t dx, k_t dy, k_r dtheta)``;
- velocity model: ``velocity.v_scale``, ``velocity.v_offset`` (m/s), ``velocity.omega_scale``,
  ``velocity.omega_offset`` (rad/s): a command ``(v, omega)`` becomes
  ``(v_scale v + v_offset, omega_scale omega + omega_offset)``; a full stop ``(0, 0)`` stays a
  stop (the node applies no update without a command).

The velocity corrections come from a robust linear regression (soft-L1 loss) of the reference's
forward speed and turn rate on the commanded ones over the intervals with a command: the
reference's speed is its arc length over the interval (chord over ``sinc`` of half its turn),
its turn rate its heading change over the interval. An offset is only fitted where the
commands spread enough to tell it from the scale (:data:`SPREAD_FOR_OFFSET`).
"""

import math
from typing import Dict, Tuple

import numpy as np
from scipy import optimize

from ..engine.corrections import OFFSET_MAX, SCALE_RANGE
from .systematic import Estimate, SCALE_MINIMUM

#: Smallest velocity offsets worth correcting: 2 mm/s and 2 mrad/s.
OFFSET_MINIMUM = 0.002
#: Neutral values of the robot-side corrections (what the node does without them).
NEUTRAL = {'translation_scale': 1.0, 'rotation_scale': 1.0, 'v_scale': 1.0, 'v_offset': 0.0,
           'omega_scale': 1.0, 'omega_offset': 0.0}


#: An offset is fitted beside a scale only if the commands spread enough (their standard
#: deviation at least this fraction of their mean magnitude); otherwise scale and offset cannot
#: be told apart (a robot always commanded 0.067 m/s) and only the scale is fitted.
SPREAD_FOR_OFFSET = 0.5


def _line(x: np.ndarray, y: np.ndarray) -> Tuple[Estimate, Estimate]:
    """
    Robust ``y = a x + b``: ``(a - 1, b)`` as estimates (OLS standard errors on inliers).

    ``b`` is fixed at 0 (reported as NaN, not identified) when ``x`` spreads too little.
    """
    nan = Estimate(math.nan, math.inf)
    if x.size < 5 or np.ptp(x) == 0.0:
        return nan, nan
    with_offset = float(np.std(x)) >= SPREAD_FOR_OFFSET * float(np.mean(np.abs(x)))
    scale = max(float(1.4826 * np.median(np.abs(y - x))), 1e-9)

    def residual(beta):
        return (y - beta[0] * x - (beta[1] if with_offset else 0.0)) / scale

    fit = optimize.least_squares(residual, [1.0, 0.0], loss='soft_l1')
    a, b = fit.x[0], (fit.x[1] if with_offset else 0.0)
    r = y - a * x - b
    spread = 1.4826 * np.median(np.abs(r))
    inlier = np.abs(r) < 4.0 * max(spread, 1e-12)
    xi, ri = x[inlier], r[inlier]
    if xi.size < 5:
        return nan, nan
    design = np.stack([xi, np.ones(xi.size)], axis=1) if with_offset else xi[:, None]
    sigma2 = float(np.sum(ri ** 2) / max(xi.size - design.shape[1], 1))
    try:
        cov = np.linalg.inv(design.T @ design) * sigma2
    except np.linalg.LinAlgError:
        cov = np.full((2, 2), np.inf)
    offset = Estimate(float(b), float(math.sqrt(abs(cov[1, 1]))), OFFSET_MINIMUM) \
        if with_offset else nan
    return Estimate(float(a - 1.0), float(math.sqrt(abs(cov[0, 0]))), SCALE_MINIMUM), offset


def estimate_velocity_corrections(controls, reference_delta, dt: float) -> Dict[str, Estimate]:
    """
    Estimate ``v_scale - 1``, ``v_offset``, ``omega_scale - 1``, ``omega_offset``.

    ``controls`` ``(n, 2)``: the mean command of each interval with a command (m/s, rad/s);
    ``reference_delta`` ``(n, 3)``: the reference's relative motion over it; ``dt`` (s).
    """
    controls = np.asarray(controls, dtype=np.float64)
    delta = np.asarray(reference_delta, dtype=np.float64)
    half = 0.5 * delta[:, 2]
    with np.errstate(invalid='ignore', divide='ignore'):
        sinc = np.where(np.abs(half) < 1e-6, 1.0, np.sin(half) / half)
    chord = np.hypot(delta[:, 0], delta[:, 1]) * np.sign(delta[:, 0])
    v_ref = chord / (sinc * dt)
    omega_ref = delta[:, 2] / dt
    v_scale, v_offset = _line(controls[:, 0], v_ref)
    omega_scale, omega_offset = _line(controls[:, 1], omega_ref)
    return {'v_scale': v_scale, 'v_offset': v_offset, 'omega_scale': omega_scale,
            'omega_offset': omega_offset}


def decide(estimates: Dict[str, Estimate], mode: str) -> Dict[str, float]:
    """
    Return the corrections to apply: the significant ones under ``'auto'``, all under ``'on'``.

    Scales are returned as factors (``1 + estimate``), offsets as they are; a value outside the
    node's range (:data:`~motion_model_ros.engine.corrections.SCALE_RANGE`, ``OFFSET_MAX``) is
    never applied.
    """
    chosen: Dict[str, float] = {}
    if mode == 'off':
        return chosen
    for name, estimate in estimates.items():
        if not np.isfinite(estimate.value):
            continue
        value = estimate.value + (1.0 if name.endswith('scale') else 0.0)
        legal = SCALE_RANGE[0] <= value <= SCALE_RANGE[1] if name.endswith('scale') \
            else abs(value) <= OFFSET_MAX
        if legal and (mode == 'on' or estimate.significant):  # the node refuses the rest
            chosen[name] = value
    return chosen


def apply_velocity_corrections(controls, corrections: Dict[str, float]) -> np.ndarray:
    """Apply the velocity corrections to commands ``(..., 2)``; a full stop stays a stop."""
    controls = np.asarray(controls, dtype=np.float64)
    out = np.empty_like(controls)
    out[..., 0] = corrections.get('v_scale', 1.0) * controls[..., 0] + \
        corrections.get('v_offset', 0.0)
    out[..., 1] = corrections.get('omega_scale', 1.0) * controls[..., 1] + \
        corrections.get('omega_offset', 0.0)
    stop = np.all(controls == 0.0, axis=-1)
    out[stop] = 0.0
    return out


def apply_odometry_corrections(delta, corrections: Dict[str, float]) -> np.ndarray:
    """Scale odometry increments ``(..., 3)`` ``(dx, dy, dtheta)`` by the corrections."""
    delta = np.asarray(delta, dtype=np.float64)
    k_t = corrections.get('translation_scale', 1.0)
    k_r = corrections.get('rotation_scale', 1.0)
    return delta * np.array([k_t, k_t, k_r])


__all__ = ['NEUTRAL', 'OFFSET_MINIMUM', 'SPREAD_FOR_OFFSET', 'apply_odometry_corrections',
           'apply_velocity_corrections', 'decide', 'estimate_velocity_corrections']
