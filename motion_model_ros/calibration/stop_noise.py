"""
The velocity model's noise after a stop, fitted on the data (``velocity.stop_diffusion_*``).

A robot does not stand still the instant its command stops: it decelerates, rocks and settles,
while the book's velocity model leaves the cloud where the last command took it, with no spread
of its own. The node can add a diffusion after each stop whose rates (``q_p`` m^2/s along and
across the heading, ``q_theta`` rad^2/s) decay as ``exp(-s / T)``, ``s`` the time since the
stop (:func:`~motion_model_ros.engine.gates.settling_weight`): an update with rest parts gets
the covariance ``W(T) diag(q_p, q_p, q_theta)``, ``W`` the integrated decay over its rest (s).

The rest parts of each interval, and the time since their stop, come from the commands in force
exactly as the node cuts them (:func:`~motion_model_ros.engine.gates.motion_spans` over the
whole stream, :func:`~motion_model_ros.engine.gates.rest_parts` per interval). The three
parameters are fitted by maximum likelihood on the intervals with a rest part, the written
alphas, reference noise and distribution fixed (the node's covariance of every interval, plus
this term), and kept only if they raise the log-likelihood by more than
:data:`MIN_GAIN` (Akaike's criterion for three parameters); else the rates are 0 (the book's
model).
"""

import bisect
from dataclasses import dataclass
import math
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np
from scipy import optimize

from ..engine.gates import motion_spans, rest_parts, settling_weight
from ..params import PARAMETER_SPECS
from .judge import gaussian_judge, ReferenceNoise, student_judge
from .pose import PoseProblem
from .streams import VelocityStream

#: Log-likelihood gain (nats over the fitted intervals) the term must bring to be written: 3
#: parameters, Akaike's 2 k / 2.
MIN_GAIN = 3.0
#: Starting decays (s) of the fit; the best of the three fits is kept.
START_DECAYS = (0.1, 1.0, 10.0)
#: the node's ranges of the rates (position, theta) and of the decay: what is written loads
_RATE_MAX = np.array([float(PARAMETER_SPECS[f'velocity.stop_diffusion_{name}'].high)
                      for name in ('position', 'theta')])
_DECAY_RANGE = (float(PARAMETER_SPECS['velocity.stop_diffusion_decay'].low),
                float(PARAMETER_SPECS['velocity.stop_diffusion_decay'].high))


@dataclass
class RestSegments:
    """Every interval's rest parts: ``index`` (interval), ``near``, ``far`` (s since the stop)."""

    index: np.ndarray
    near: np.ndarray
    far: np.ndarray
    count: int

    def weights(self, decay: float) -> np.ndarray:
        """Return each interval's integrated decay ``W(decay)`` (s), ``(count,)``."""
        return np.bincount(self.index, settling_weight(self.near, self.far, decay),
                           minlength=self.count)


def rest_segments(commands: VelocityStream, starts: np.ndarray, ends: np.ndarray,
                  timeout: float) -> RestSegments:
    """Return the rest parts of the intervals ``[starts, ends)`` (s) under ``commands``."""
    stream = [(float(t), float(v), float(w))
              for t, (v, w) in zip(commands.stamps, commands.velocities)]
    spans = motion_spans(stream, -math.inf, math.inf, timeout)
    span_ends = [b for _, b in spans]
    index: List[int] = []
    near: List[float] = []
    far: List[float] = []
    for i, (start, end) in enumerate(zip(starts.tolist(), ends.tolist())):
        first = bisect.bisect_right(span_ends, start)  # spans ending after start
        inside = []
        for a, b in spans[first:]:
            if a >= end:
                break
            inside.append((max(a, start), min(b, end)))
        motion_end = span_ends[first - 1] if first > 0 else None
        for part_near, part_far in rest_parts(inside, start, end, motion_end):
            index.append(i)
            near.append(part_near)
            far.append(part_far)
    return RestSegments(np.asarray(index, dtype=np.intp), np.asarray(near), np.asarray(far),
                        int(starts.size))


@dataclass
class StopNoise:
    """The fitted noise after a stop: rates at the stop, decay, and what it brought."""

    position: float
    theta: float
    decay: float
    #: log-likelihood gain over the intervals with a rest part (nats), and their number
    gain: float
    intervals: int
    adopted: bool

    def parameters(self) -> Dict[str, float]:
        """Return the three node parameters; the rates are zero unless adopted."""
        return {'velocity.stop_diffusion_position': self.position if self.adopted else 0.0,
                'velocity.stop_diffusion_theta': self.theta if self.adopted else 0.0,
                'velocity.stop_diffusion_decay': self.decay}

    def describe(self) -> str:
        """Return one line for the report."""
        fitted = (f'sqrt(q) {math.sqrt(self.position) * 1000:.3g} mm/sqrt(s), '
                  f'{math.sqrt(self.theta) * 1000:.3g} mrad/sqrt(s), decay {self.decay:.3g} s; '
                  f'log-likelihood {self.gain:+.1f} over {self.intervals} intervals with rest')
        if self.adopted:
            return f'noise after a stop: {fitted}: written'
        return (f'noise after a stop: {fitted}: not written (gain <= {MIN_GAIN:g}; the rates '
                'stay 0)')

    def covariance(self, weights: np.ndarray) -> np.ndarray:
        """Return the ``(n, 3, 3)`` covariance it adds for interval weights ``W`` (s)."""
        if not self.adopted:
            return np.zeros((weights.size, 3, 3))
        return weights[:, None, None] * np.diag([self.position, self.position, self.theta])


def _parameters(x: np.ndarray) -> Tuple[np.ndarray, float]:
    """Return the rates (m^2/s, rad^2/s) and the decay (s) of the log-parameters ``x``."""
    # clipped after exp: exp(log(100)) is 100.00000000000004, which the node would refuse
    rates = np.clip(np.exp(np.clip(x[:2], -60.0, np.log(_RATE_MAX))), 0.0, _RATE_MAX)
    decay = float(np.clip(np.exp(np.clip(x[2], *np.log(_DECAY_RANGE))), *_DECAY_RANGE))
    return rates, decay


def fit_stop_noise(problem: PoseProblem, segments: RestSegments, alphas: Sequence[float],
                   noise: Optional[ReferenceNoise], dof: Optional[float]) -> StopNoise:
    """
    Fit ``(q_p, q_theta, T)`` by maximum likelihood on the intervals with a rest part.

    ``problem`` holds the same intervals as ``segments``; ``alphas``, ``noise`` and ``dof``
    (None: the normal) are the node's, fixed.
    """
    rested = np.zeros(len(problem), bool)
    rested[segments.index] = True
    count = int(np.count_nonzero(rested))
    if count == 0:
        return StopNoise(0.0, 0.0, 0.5, 0.0, 0, False)
    chosen = problem.subset(rested)
    base = chosen.covariance(alphas, noise)
    keep = np.flatnonzero(rested)
    lookup = np.full(len(problem), -1)
    lookup[keep] = np.arange(count)
    local = RestSegments(lookup[segments.index], segments.near, segments.far, count)
    position_axes = np.diag([1.0, 1.0, 0.0])
    heading_axis = np.diag([0.0, 0.0, 1.0])

    def log_likelihood(rates: Sequence[float], decay: float) -> float:
        weights = local.weights(decay)[:, None, None]
        covariance = base + weights * (rates[0] * position_axes + rates[1] * heading_axis)
        _, log_p = (gaussian_judge(chosen.observed, chosen.mean, covariance) if dof is None
                    else student_judge(chosen.observed, chosen.mean, covariance, dof))
        return float(np.sum(log_p))

    def negative(x: np.ndarray) -> float:
        rates, decay = _parameters(x)
        value = -log_likelihood(rates, decay)
        return value if math.isfinite(value) else 1e300

    residual = chosen.residual
    best = None
    for start_decay in START_DECAYS:  # a decay far from the start leaves a flat objective
        weights = local.weights(start_decay)
        weighted = weights > 0.0
        if not np.any(weighted):
            continue
        # rates that would explain the residuals of the weighted intervals alone
        mean_weight = float(np.mean(weights[weighted]))
        start = [math.log(max(float(np.mean(residual[weighted, :2] ** 2)) / mean_weight, 1e-14)),
                 math.log(max(float(np.mean(residual[weighted, 2] ** 2)) / mean_weight, 1e-14)),
                 math.log(start_decay)]
        found = optimize.minimize(negative, start, method='Nelder-Mead',
                                  options={'xatol': 1e-4, 'fatol': 1e-6, 'maxiter': 3000})
        if best is None or found.fun < best.fun:
            best = found
    if best is None:
        return StopNoise(0.0, 0.0, 0.5, 0.0, count, False)
    rates, decay = _parameters(best.x)
    gain = log_likelihood(rates, decay) - log_likelihood((0.0, 0.0), decay)
    return StopNoise(float(rates[0]), float(rates[1]), decay, float(gain), count,
                     bool(gain > MIN_GAIN))


__all__ = ['MIN_GAIN', 'RestSegments', 'StopNoise', 'fit_stop_noise', 'rest_segments']
