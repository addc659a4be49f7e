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
  ``velocity.omega_offset`` (rad/s), ``velocity.turn_slowdown`` (m/rad): a command
  ``(v, omega)`` becomes ``(v_scale v + v_offset, omega_scale omega + omega_offset)`` with
  ``k |omega|`` taken off the speed
  (:class:`~motion_model_ros.engine.corrections.InputCorrections`, which the node applies too);
  a full stop ``(0, 0)`` stays a stop (the node applies no update without a command).

The velocity corrections come from a robust linear regression (soft-L1 loss) of the reference's
forward speed and turn rate on the commanded ones over the intervals with a command: the
reference's speed is its arc length over the interval (chord over ``sinc`` of half its turn),
its turn rate its heading change over the interval; the speed's regressors are ``v``, ``1`` and
``-|omega| sign(v)`` (whose coefficient is the slowdown ``k``). An offset is only fitted where
the commands spread enough to tell it from the scale, the slowdown only where the robot drives
while it turns and the turn rates spread (:data:`SPREAD_FOR_OFFSET`).
"""

import math
from typing import Dict, Optional, Tuple

import numpy as np
from scipy import optimize

from ..engine.corrections import InputCorrections, OFFSET_MAX, SCALE_RANGE, TURN_SLOWDOWN_MAX
from .systematic import Estimate, SCALE_MINIMUM

#: Smallest velocity offsets worth correcting: 2 mm/s and 2 mrad/s.
OFFSET_MINIMUM = 0.002
#: Smallest turn slowdown worth correcting (m/rad): 2 mm/s at 0.4 rad/s.
TURN_SLOWDOWN_MINIMUM = 0.005
#: Neutral values of the robot-side corrections (what the node does without them).
NEUTRAL = {'translation_scale': 1.0, 'rotation_scale': 1.0, 'v_scale': 1.0, 'v_offset': 0.0,
           'omega_scale': 1.0, 'omega_offset': 0.0, 'turn_slowdown': 0.0}
#: The corrections of the velocity model's commands.
VELOCITY_CORRECTIONS = ('v_scale', 'v_offset', 'omega_scale', 'omega_offset', 'turn_slowdown')


#: An offset is fitted beside a scale only if the commands spread enough (their standard
#: deviation at least this fraction of their mean magnitude); otherwise scale and offset cannot
#: be told apart (a robot always commanded 0.067 m/s) and only the scale is fitted.
SPREAD_FOR_OFFSET = 0.5


def _spreads(x: np.ndarray) -> bool:
    """Whether ``x`` spreads enough to be told from a constant (:data:`SPREAD_FOR_OFFSET`)."""
    return bool(np.ptp(x) > 0.0 and
                float(np.std(x)) >= SPREAD_FOR_OFFSET * float(np.mean(np.abs(x))))


def _line(x: np.ndarray, y: np.ndarray,
          slowdown: Optional[np.ndarray] = None) -> Tuple[Estimate, Estimate, Estimate]:
    """
    Robust ``y = a x + b + k s``: ``(a - 1, b, k)`` as estimates (OLS standard errors on inliers).

    ``b`` is fixed at 0 (reported as NaN, not identified) when ``x`` spreads too little, ``k``
    when ``s`` (the slowdown regressor ``-|omega| sign(v)``, or None) does.
    """
    nan = Estimate(math.nan, math.inf)
    if x.size < 5 or np.ptp(x) == 0.0:
        return nan, nan, nan
    columns = [x]
    with_offset = _spreads(x)
    if with_offset:
        columns.append(np.ones(x.size))
    with_slowdown = slowdown is not None and np.count_nonzero(slowdown) >= 5 and \
        _spreads(slowdown)
    if with_slowdown:
        assert slowdown is not None
        columns.append(slowdown)
    design = np.stack(columns, axis=1)
    scale = max(float(1.4826 * np.median(np.abs(y - x))), 1e-9)
    start = np.zeros(design.shape[1])
    start[0] = 1.0
    fit = optimize.least_squares(lambda beta: (y - design @ beta) / scale, start,
                                 loss='soft_l1')
    r = y - design @ fit.x
    spread = 1.4826 * np.median(np.abs(r))
    inlier = np.abs(r) < 4.0 * max(spread, 1e-12)
    if np.count_nonzero(inlier) < 5:
        return nan, nan, nan
    used, ri = design[inlier], r[inlier]
    sigma2 = float(np.sum(ri ** 2) / max(ri.size - design.shape[1], 1))
    try:
        cov = np.linalg.inv(used.T @ used) * sigma2
    except np.linalg.LinAlgError:
        cov = np.full((design.shape[1],) * 2, np.inf)
    errors = np.sqrt(np.abs(np.diag(cov)))

    def estimate(column: int, minimum: float) -> Estimate:
        return Estimate(float(fit.x[column]), float(errors[column]), minimum)
    estimates = [estimate(0, SCALE_MINIMUM)]
    estimates[0].value -= 1.0
    column = 1
    for included, minimum in ((with_offset, OFFSET_MINIMUM),
                              (with_slowdown, TURN_SLOWDOWN_MINIMUM)):
        estimates.append(estimate(column, minimum) if included else nan)
        column += included
    return estimates[0], estimates[1], estimates[2]


def estimate_velocity_corrections(controls, reference_delta, dt: float) -> Dict[str, Estimate]:
    """
    Estimate the velocity corrections of the commands (:func:`_line`).

    ``v_scale - 1``, ``v_offset``, ``omega_scale - 1``, ``omega_offset``, ``turn_slowdown``.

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
    v_scale, v_offset, turn_slowdown = _line(
        controls[:, 0], v_ref, -np.abs(controls[:, 1]) * np.sign(controls[:, 0]))
    omega_scale, omega_offset, _ = _line(controls[:, 1], omega_ref)
    return {'v_scale': v_scale, 'v_offset': v_offset, 'omega_scale': omega_scale,
            'omega_offset': omega_offset, 'turn_slowdown': turn_slowdown}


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
        if name.endswith('scale'):
            legal = SCALE_RANGE[0] <= value <= SCALE_RANGE[1]
        else:
            legal = abs(value) <= (TURN_SLOWDOWN_MAX if name == 'turn_slowdown' else OFFSET_MAX)
        if legal and (mode == 'on' or estimate.significant):  # the node refuses the rest
            chosen[name] = value
    return chosen


def apply_velocity_corrections(controls, corrections: Dict[str, float]) -> np.ndarray:
    """Apply the velocity corrections to commands ``(..., 2)`` as the node does (a new array)."""
    chosen = {name: value for name, value in corrections.items()
              if name in VELOCITY_CORRECTIONS}
    return InputCorrections(**chosen).velocities(controls)


def apply_odometry_corrections(delta, corrections: Dict[str, float]) -> np.ndarray:
    """Scale odometry increments ``(..., 3)`` ``(dx, dy, dtheta)`` by the corrections."""
    delta = np.asarray(delta, dtype=np.float64)
    k_t = corrections.get('translation_scale', 1.0)
    k_r = corrections.get('rotation_scale', 1.0)
    return delta * np.array([k_t, k_t, k_r])


__all__ = ['NEUTRAL', 'OFFSET_MINIMUM', 'SPREAD_FOR_OFFSET', 'TURN_SLOWDOWN_MINIMUM',
           'VELOCITY_CORRECTIONS', 'apply_odometry_corrections', 'apply_velocity_corrections',
           'decide', 'estimate_velocity_corrections']
