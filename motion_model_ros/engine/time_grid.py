"""
The velocity and stationary models' updates on the time grid (numpy only).

Their updates fall on a fixed grid of times ``k / update_rate`` (s), whatever the inputs'
rates: the velocity model's (Table 5.3) apply the piecewise-constant command history over each
grid interval (a command older than ``cmd_vel_timeout`` counts as a stop), then the noise
after a stop over its rest parts (``velocity.stop_diffusion_*``); the stationary model's
diffuse the cloud over the time since the previous grid time. A grid time is processed once
an event at or after it arrives, so the result depends on the events, not on when a timer
fired; idle grid times are jumped over and a long settling is folded into one draw, so a
clock that jumps ahead costs bounded work.

:class:`TimeGridUpdates` is this part of :class:`~.predictor.MotionPredictor` (which mixes it
in and owns the state it uses); :mod:`.gates` has the interval arithmetic it shares with the
calibration.
"""

import abc
import math
from typing import Any, Callable, List, Optional, Tuple, TYPE_CHECKING

import numpy as np

from ..core.stationary_model import sample_motion_model_stationary
from ..core.velocity_model import sample_motion_model_velocity, velocity_variances
from .config import MAX_INPUT_MAGNITUDE, PredictorConfig
from .gates import (Command, command_pieces, first_grid_index, last_grid_index, merge_repeats,
                    motion_spans, STOP_DIFFUSION_HORIZON, stop_settling)
from .history import AppliedMotion

if TYPE_CHECKING:  # the predictor imports this module
    from .predictor import Outcome

#: A late timer or a clock jump that passes more than this many grid times of rest after a stop
#: applies them in one draw (:meth:`TimeGridUpdates._fold_settling`); fewer are stepped through.
MAX_SETTLING_STEPS = 100


class TimeGridUpdates(abc.ABC):
    """
    The grid-time updates of :class:`~.predictor.MotionPredictor` (module docstring).

    The state below is the predictor's (set in its ``__init__``, reset with it); it applies
    each update through :meth:`_sample` and records it with :meth:`_applied`.
    """

    config: PredictorConfig
    _cloud_anchored: bool
    _commands: List[Command]  # (stamp s, v m/s, omega rad/s), oldest first
    _motion_end: Optional[float]  # when the last nonzero command stopped being in force (s)
    _next_tick: Optional[int]  # index k of the next grid time k / update_rate
    _interval_start: float  # start (s) of the grid interval that ends at the next grid time
    _grid_from: Optional[float]  # after a reconfiguration: motion applied up to here (s)

    @abc.abstractmethod
    def _sample(self, sampler: Callable[..., Any], control: Any, *arguments: Any,
                **options: Any) -> None:
        """Move the cloud in place with ``sampler`` (``MotionPredictor._sample``)."""

    @abc.abstractmethod
    def _applied(self, stamp: float, outcome: 'Outcome', motion: AppliedMotion) -> None:
        """Count and record an applied motion (``MotionPredictor._applied``)."""

    # --- velocity model --------------------------------------------------------------------

    def _control_ok(self, v: float, omega: float) -> bool:
        """Whether ``(v, omega)`` is within range and its noise variances are finite."""
        if abs(v) > MAX_INPUT_MAGNITUDE or abs(omega) > MAX_INPUT_MAGNITUDE:
            return False
        with np.errstate(over='ignore', invalid='ignore'):  # alphas beyond the node's range
            return all(math.isfinite(float(variance)) for variance in
                       velocity_variances(v, omega, self.config.velocity_alphas))

    def _record_command(self, stamp: float, v: float, omega: float) -> None:
        self._commands.append((stamp, float(v), float(omega)))

    def _advance_velocity(self, now: float, outcome: 'Outcome') -> None:
        if not self._cloud_anchored:
            return  # no motion before the anchor: the grid starts after it
        if self.config.motion.time_only:
            self._advance_diffusion(now, outcome)
            return
        rate = self.config.update_rate
        if self._next_tick is None:
            if not self._commands:
                return
            start = self._commands[0][0]
            if self._grid_from is not None and self._grid_from > start:
                start = self._grid_from
            self._next_tick = first_grid_index(start, rate)
            self._interval_start = start
        while not self._skip_idle_ticks(now) and self._next_tick / rate <= now:
            if self._fold_settling(now, outcome):
                continue
            tick_time = self._next_tick / rate
            self._velocity_interval(self._interval_start, tick_time, outcome)
            self._interval_start = tick_time
            self._next_tick += 1

    def _skip_idle_ticks(self, now: float) -> bool:
        """
        Jump over the grid times up to ``now`` at which nothing is in force.

        Neither a command nor the noise after a stop: within
        :data:`~.gates.STOP_DIFFUSION_HORIZON` decay times of the last stop every grid time is
        stepped through (or folded, :meth:`_fold_settling`).

        They would apply nothing (and draw no random numbers), so the result is the same as
        stepping through them; but a clock that jumps ahead (a /clock that starts at a bag's
        epoch stamps, hours of standstill, a stamp in the far future) would otherwise cost one
        loop pass per grid time. The idle stretch ends at ``now`` or at the next command stamped
        after the current interval's start, whichever is first. Return whether no grid time up
        to ``now`` is left to process.
        """
        commands = self._commands
        start = self._interval_start
        timeout = self.config.cmd_vel_timeout
        if self._settles_at(start):
            return False  # the robot still settles after a stop
        upcoming = now
        for stamp, _, _ in commands:
            if stamp <= start < stamp + timeout:
                return False  # a command may be in force
            if start < stamp < upcoming:
                upcoming = stamp
        rate = self.config.update_rate
        last = last_grid_index(upcoming, rate)
        assert self._next_tick is not None  # the grid has started
        if last < self._next_tick:
            return False
        self._interval_start = last / rate
        self._next_tick = last + 1
        self._prune_commands(self._interval_start)
        return self._next_tick / rate > now

    def _prune_commands(self, until: float) -> None:
        """Drop the commands superseded at ``until`` (s), as :meth:`_velocity_interval` does."""
        keep_from = 0
        for index, (stamp, _, _) in enumerate(self._commands):
            if stamp <= until:
                keep_from = index
        del self._commands[:keep_from]

    def _fold_settling(self, now: float, outcome: 'Outcome') -> bool:
        """
        Apply more than :data:`MAX_SETTLING_STEPS` grid times of rest after a stop as one.

        A late timer or a clock jump right after a stop would otherwise step through every
        grid time of the settling (up to 14 decay times at ``update_rate``: 840 000 sampler
        calls for a 60 s decay at 1 kHz). Folded, the span up to ``now`` or the next command
        gets the same weight (:func:`~.gates.settling_weight` is additive) in one draw and
        one cloud: the same distribution for normal noise, the same variance for the others,
        as the stationary model's late grid times. Return whether it folded.
        """
        start = self._interval_start
        if not self._settles_at(start):
            return False
        timeout = self.config.cmd_vel_timeout
        upcoming = now
        for stamp, v, omega in self._commands:
            if stamp <= start < stamp + timeout and (v != 0.0 or omega != 0.0):
                return False  # a motion command may be in force
            if start < stamp < upcoming:
                upcoming = stamp
        assert self._next_tick is not None and self._motion_end is not None  # settling
        rate = self.config.update_rate
        # up to the first grid time past the horizon: later ones are idle (_skip_idle_ticks)
        settled = (self._motion_end + STOP_DIFFUSION_HORIZON * self.config.stop_diffusion_decay
                   + 1.0 / rate)
        last = last_grid_index(min(upcoming, settled), rate)
        if last - self._next_tick < MAX_SETTLING_STEPS:
            return False
        end = last / rate
        weight = stop_settling([], start, end, self._motion_end,
                               self.config.stop_diffusion_decay)
        self._interval_start = end
        self._next_tick = last + 1
        self._prune_commands(end)
        if weight > 0.0:
            self._sample_settling(weight)
            self._applied(end, outcome, AppliedMotion(end, settling=weight))
        return True

    def _settling_on(self) -> bool:
        """Whether the noise after a stop is on (a rate > 0; field reads: per grid time)."""
        rates = self.config.stop_diffusion
        return rates.x > 0.0 or rates.y > 0.0 or rates.theta > 0.0

    def _settles_at(self, start: float) -> bool:
        """Whether an interval from ``start`` (s) gets noise after the last stop."""
        config = self.config
        if self._motion_end is None or not self._settling_on():
            return False
        # the test of gates.settling_weight, term for term: no rounding apart from it
        return start - self._motion_end < STOP_DIFFUSION_HORIZON * config.stop_diffusion_decay

    def _velocity_interval(self, start: float, end: float, outcome: 'Outcome') -> None:
        """
        Apply the commands in force over ``[start, end)`` as constant-velocity pieces.

        Then, if ``stop_diffusion`` is set, the noise after a stop over the interval's rest
        parts (:func:`~.gates.stop_settling`), isotropic in position so that its frame does
        not matter, as one stationary-model diffusion.
        """
        commands = self._commands
        timeout = self.config.cmd_vel_timeout
        pieces = command_pieces(commands, start, end, timeout)
        spans = motion_spans(commands, start, end, timeout)
        settling = 0.0
        if self._settling_on():
            settling = stop_settling(spans, start, end, self._motion_end,
                                     self.config.stop_diffusion_decay)
        if spans:  # tracked with the rates at 0 too: switched on later, they know the stop
            self._motion_end = spans[-1][1]
        self._prune_commands(end)  # the commands that ended before its end (bounded memory)
        if not pieces and settling <= 0.0:
            return  # standing still: nothing moved, so there is no new cloud
        applied = []  # the corrected controls: what a set that comes back late gets too
        corrections = self.config.input_corrections
        for raw, dt in merge_repeats(pieces):
            control = corrections.velocity(*raw)
            if not self._control_ok(*control):  # recorded before an alpha change
                outcome.rejected = 'control_too_large'
                outcome.detail = f'command v={control[0]:g} m/s, omega={control[1]:g} rad/s'
                continue
            applied.append((control, dt))
            self._sample_velocity(control, dt)
        if settling > 0.0:
            self._sample_settling(settling)
        if applied or settling > 0.0:
            self._applied(end, outcome,
                          AppliedMotion(end, pieces=tuple(applied), settling=settling))

    def _sample_velocity(self, control: Tuple[float, float], dt: float) -> None:
        """Move the cloud by ``control = (v, omega)`` for ``dt`` seconds (Table 5.3)."""
        self._sample(sample_motion_model_velocity, control, dt, self.config.velocity_alphas)

    def _sample_settling(self, weight: float) -> None:
        """Diffuse the cloud by ``weight`` s of the rates at a stop (``stop_diffusion``)."""
        self._sample(sample_motion_model_stationary, weight, self.config.stop_diffusion)

    # --- stationary model ------------------------------------------------------------------

    def _advance_diffusion(self, now: float, outcome: 'Outcome') -> None:
        """Diffuse the cloud up to the last grid time at or before ``now``, in one call."""
        rate = self.config.update_rate
        if self._next_tick is None:  # the grid starts here (or where a model switch left it)
            start = now if self._grid_from is None else self._grid_from
            self._next_tick = first_grid_index(start, rate)
            self._interval_start = start
        last = last_grid_index(now, rate)
        if last < self._next_tick:
            return
        end = last / rate
        duration = end - self._interval_start
        self._sample_stationary(duration)
        self._interval_start = end
        self._next_tick = last + 1
        self._applied(end, outcome, AppliedMotion(end, diffusion=duration))

    def _sample_stationary(self, duration: float) -> None:
        """Diffuse the cloud for ``duration`` seconds (the stationary model)."""
        self._sample(sample_motion_model_stationary, duration,
                     self.config.stationary_diffusion)
