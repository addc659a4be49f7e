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

The velocity corrections come from a robust fit (soft-L1 loss) of the node's own command map
to the reference's forward speed and turn rate over the intervals with a command: the
reference's speed is its arc length over the interval (chord over ``sinc`` of half its turn),
its turn rate its heading change over the interval. An offset is only fitted where the commands
spread enough to tell it from the scale, the slowdown only where the robot drives while it
turns and those turn rates spread (:data:`SPREAD_FOR_OFFSET`).
"""

import math
from typing import Dict, Optional, Sequence, Tuple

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
#: The corrections fitted together (:func:`_command_map`): applied all or none.
_FITTED_TOGETHER = (('v_scale', 'v_offset', 'turn_slowdown'), ('omega_scale', 'omega_offset'))


#: An offset is fitted beside a scale only if the commands spread enough (their standard
#: deviation at least this fraction of their mean magnitude); otherwise scale and offset cannot
#: be told apart (a robot always commanded 0.067 m/s) and only the scale is fitted.
SPREAD_FOR_OFFSET = 0.5


def _spreads(x: np.ndarray) -> bool:
    """Whether ``x`` spreads enough to be told from a constant (:data:`SPREAD_FOR_OFFSET`)."""
    return bool(np.ptp(x) > 0.0 and
                float(np.std(x)) >= SPREAD_FOR_OFFSET * float(np.mean(np.abs(x))))


#: The slowdown is identified only if at least this share of the turns it fits (the inliers
#: that drive while they turn) stays above the floor: floored, any larger slowdown fits as well.
MIN_TURNS_ABOVE_FLOOR = 0.5
#: A fit whose Jacobian, its columns scaled to unit length, is worse conditioned than this
#: cannot tell its parameters apart (e.g. a robot whose turn rate grows with its speed).
MAX_CONDITION = 1e8


def _fit_map(controls: np.ndarray, y: np.ndarray, component: int,
             free: Sequence[str]) -> Optional[Tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """
    Fit the corrections ``free`` of the node's map to ``y``; None where they are not identified.

    Least squares with a soft-L1 loss on ``y - f(controls)``, ``f`` the node's own map
    (:meth:`~motion_model_ros.engine.corrections.InputCorrections.velocities`, its floor at 0
    and a turn in place included). Standard errors on the inliers (within 4 robust standard
    deviations) are heteroscedasticity-consistent (sandwich, HC0 with ``n / (n - p)``: the
    velocity model's noise grows with the command), from ``f``'s Jacobian at the fit by central
    differences (for a line: its design matrix). None: fewer than 5 inliers, a Jacobian worse
    conditioned than :data:`MAX_CONDITION`, or a variance that is not positive.

    :return: the fitted values, their standard errors and the inlier mask.
    """
    def predict(beta: np.ndarray) -> np.ndarray:
        corrections = InputCorrections(**dict(zip(free, beta.tolist())))
        return corrections.velocities(controls)[:, component]
    scale = max(float(1.4826 * np.median(np.abs(y - controls[:, component]))), 1e-9)
    start = np.zeros(len(free))
    start[0] = 1.0
    fit = optimize.least_squares(lambda beta: (y - predict(beta)) / scale, start,
                                 loss='soft_l1')
    r = y - predict(fit.x)
    inlier = np.abs(r) < 4.0 * max(1.4826 * float(np.median(np.abs(r))), 1e-12)
    used = np.count_nonzero(inlier)
    if used < max(5, len(free) + 1):
        return None
    # d f / d beta: not least_squares' jac, which the robust loss has reweighted
    gradient = np.empty((used, len(free)))
    for column in range(len(free)):
        step = np.zeros(len(free))
        step[column] = 1e-6 * max(1.0, abs(float(fit.x[column])))
        gradient[:, column] = ((predict(fit.x + step) - predict(fit.x - step))[inlier]
                               / (2.0 * step[column]))
    lengths = np.linalg.norm(gradient, axis=0)
    if not np.all(lengths > 0.0) or np.linalg.cond(gradient / lengths) > MAX_CONDITION:
        return None
    bread = np.linalg.inv(gradient.T @ gradient)
    meat = (gradient * np.square(r[inlier])[:, None]).T @ gradient
    variances = np.diag(bread @ meat @ bread) * (used / (used - len(free)))
    if not np.all(variances > 0.0):  # rounding of a numerically singular fit
        return None
    return fit.x, np.sqrt(variances), inlier


def _command_map(controls: np.ndarray, y: np.ndarray, component: int) -> Dict[str, Estimate]:
    """
    Fit the node's command map to the reference's speed (``component`` 0) or turn rate (1).

    The free parameters are the corrections of that component that the data identify: the
    scale always; the offset where the commands spread (:func:`_spreads`); for the speed the
    turn slowdown where the robot drives while it turns and those turn rates spread, and at
    least 5 and :data:`MIN_TURNS_ABOVE_FLOOR` of the turning inliers stay above the floor at
    the fit (where turns are floored, any larger slowdown fits as well). A set the data cannot
    tell apart (:func:`_fit_map` None) or whose slowdown fails the rule after the fit loses
    the slowdown, then the offset. The rest are NaN (not identified).

    :return: estimates by name, a scale as its deviation from 1.
    """
    names = ('v_scale', 'v_offset', 'turn_slowdown') if component == 0 else \
        ('omega_scale', 'omega_offset')
    minima = {'v_scale': SCALE_MINIMUM, 'omega_scale': SCALE_MINIMUM, 'v_offset': OFFSET_MINIMUM,
              'omega_offset': OFFSET_MINIMUM, 'turn_slowdown': TURN_SLOWDOWN_MINIMUM}
    estimates = {name: Estimate(math.nan, math.inf) for name in names}
    x = controls[:, component]
    if x.size < 5 or np.ptp(x) == 0.0:
        return estimates
    free = [names[0]] + ([names[1]] if _spreads(x) else [])
    if component == 0 and _drives_while_turning(controls, np.ones(x.size, bool)):
        free.append('turn_slowdown')
    while free:
        fitted = _fit_map(controls, y, component, free)
        if fitted is not None and 'turn_slowdown' in free:
            corrected = InputCorrections(**dict(zip(free, fitted[0].tolist())))
            turns = fitted[2] & (controls[:, 0] != 0.0) & (controls[:, 1] != 0.0)
            above = turns & (corrected.velocities(controls)[:, 0] != 0.0)
            if np.count_nonzero(above) < max(5, MIN_TURNS_ABOVE_FLOOR * np.count_nonzero(turns)):
                fitted = None
        if fitted is not None:
            break
        free = free[:-1]  # the slowdown first, then the offset
    if not free or fitted is None:
        return estimates
    values, errors, _ = fitted
    for column, name in enumerate(free):
        value = float(values[column]) - (1.0 if name.endswith('scale') else 0.0)
        estimates[name] = Estimate(value, float(errors[column]), minima[name])
    return estimates


def _drives_while_turning(controls: np.ndarray, rows: np.ndarray) -> bool:
    """Whether at least 5 of ``rows`` drive while they turn, with turn rates that spread."""
    turning = np.abs(controls[rows & (controls[:, 0] != 0.0), 1])
    return bool(np.count_nonzero(turning) >= 5 and _spreads(turning))


def estimate_velocity_corrections(controls, reference_delta, dt: float) -> Dict[str, Estimate]:
    """
    Estimate the velocity corrections of the commands (:func:`_command_map`).

    ``v_scale - 1``, ``v_offset``, ``turn_slowdown``, ``omega_scale - 1``, ``omega_offset``. The
    slowdown is fitted on each interval's mean command (the node slows each piece by its own
    ``|omega|``: the same for an interval of one command).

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
    estimates = _command_map(controls, v_ref, 0)
    estimates.update(_command_map(controls, omega_ref, 1))
    return estimates


def decide(estimates: Dict[str, Estimate], mode: str) -> Dict[str, float]:
    """
    Return the corrections to apply: the significant ones under ``'auto'``, all under ``'on'``.

    Scales are returned as factors (``1 + estimate``), offsets and the turn slowdown as they are;
    a value outside the node's range (:data:`~motion_model_ros.engine.corrections.SCALE_RANGE`,
    ``OFFSET_MAX``, ``TURN_SLOWDOWN_MAX``) is never applied, nor are the others fitted with it
    (:data:`_FITTED_TOGETHER`). ``'on'`` applies every identified one, even at noise level.
    """
    chosen: Dict[str, float] = {}
    if mode == 'off':
        return chosen
    legal: Dict[str, bool] = {}
    for name, estimate in estimates.items():
        if not (np.isfinite(estimate.value) and np.isfinite(estimate.stderr)):
            continue  # not identified: never applied, not even under 'on'
        value = estimate.value + (1.0 if name.endswith('scale') else 0.0)
        if name.endswith('scale'):
            legal[name] = SCALE_RANGE[0] <= value <= SCALE_RANGE[1]
        else:
            legal[name] = abs(value) <= (TURN_SLOWDOWN_MAX if name == 'turn_slowdown'
                                         else OFFSET_MAX)
        if legal[name] and (mode == 'on' or estimate.significant):  # the node refuses the rest
            chosen[name] = value
    for group in _FITTED_TOGETHER:  # one refused: the others were fitted to make up for it
        if not all(legal.get(name, True) for name in group):
            for name in group:
                chosen.pop(name, None)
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
