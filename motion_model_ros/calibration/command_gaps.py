"""
Does the robot hold its last command across gaps in the command stream? ``cmd_vel_timeout``.

The node counts a command older than ``cmd_vel_timeout`` (s) as a stop. A logged command stream
can have gaps longer than that in which the robot kept driving (rows lost by the logger, a
controller that holds the last command: MRCLAM dataset 6 has 25-32 gaps of 0.5 to 1.03 s per
robot, all after a nonzero command, and the Vicon shows the robot moving at 0.98-1.01 times the
held command's speed in their timed-out parts). Cut with the default there, such an interval
counts as standing still while the robot drives, and no noise at rest covers it.

:func:`derive_cmd_vel_timeout` measures it on the data. For each gap longer than the default
after a nonzero command, the reference's motion over the timed-out part ``[t_i + T0 + tau,
t_{i+1} + tau]`` (``tau`` the time offset) is compared with the held command's, as the ratio
``rho``: the reference's displacement projected on the one the held ``(v, omega)`` makes over
``T`` (the arc's chord), over that chord's squared length; for a command turning in place the
reference's turn (its headings unwrapped sample by sample, so a turn beyond pi counts whole)
over ``omega T``. ``rho`` is 1 for a robot that holds the command and 0 for one that stopped.
With at least :data:`MIN_GAPS` such gaps and a median ``rho`` above :data:`HOLD_RATIO`
(halfway), the robot holds its commands and the timeout becomes the longest gap across which
it moved (``rho`` above the same ratio), rounded up to the update grid, plus one update period,
at most the node's limit (:data:`MAX_TIMEOUT`); otherwise the default stays.
"""

import math
from typing import Tuple

import numpy as np

from ..core.angles import wrap_angle
from ..params import PARAMETER_SPECS
from .se2 import se2_relative, sin_over
from .streams import interpolate_poses, PoseStream, VelocityStream

#: Fewest timed-out gaps with a reference that decide whether the robot holds its commands.
MIN_GAPS = 3
#: A gap's robot "moved as commanded" when it covered more than this fraction of the held
#: command's motion (halfway between stopping, 0, and holding, 1).
HOLD_RATIO = 0.5
#: The node's largest ``cmd_vel_timeout`` (s): a longer gap is a broken log, not a held command.
MAX_TIMEOUT = float(PARAMETER_SPECS['cmd_vel_timeout'].high)


def gap_motion_ratios(commands: VelocityStream, reference: PoseStream, timeout: float,
                      time_offset: float, max_reference_gap: float,
                      still_speed: float = 0.01, still_turn_rate: float = 0.01
                      ) -> Tuple[np.ndarray, np.ndarray]:
    """
    Return ``(gap lengths (s), rho)`` of the command gaps longer than ``timeout`` s.

    Only gaps after a command with ``|v| >= still_speed`` (ratio of the forward distance) or
    ``|omega| >= still_turn_rate`` (ratio of the turn), whose timed-out part has a reference.
    """
    stamps, velocities = commands.stamps, commands.velocities
    steps = np.diff(stamps)
    index = np.flatnonzero(steps > timeout)
    v, omega = velocities[index, 0], velocities[index, 1]
    drives = np.abs(v) >= still_speed
    turns = ~drives & (np.abs(omega) >= still_turn_rate)
    index, v, omega, drives = index[drives | turns], v[drives | turns], \
        omega[drives | turns], drives[drives | turns]
    begin = stamps[index] + timeout + time_offset
    end = stamps[index + 1] + time_offset
    start_pose, code0 = interpolate_poses(reference, begin, max_reference_gap)
    end_pose, code1 = interpolate_poses(reference, end, max_reference_gap)
    ok = (code0 == 0) & (code1 == 0)
    moved = se2_relative(start_pose[ok], end_pose[ok])
    held = (end - begin)[ok]
    v, omega, drives = v[ok], omega[ok], drives[ok]
    # the held command's chord in the start frame: v T sin(phi / 2) / (phi / 2) (cos, sin)(phi / 2)
    half = 0.5 * omega * held
    chord = v * held * sin_over(half)
    expected_x, expected_y = chord * np.cos(half), chord * np.sin(half)
    turned = _unwrapped_turns(reference, begin[ok], end[ok], start_pose[ok, 2],
                              end_pose[ok, 2])
    with np.errstate(divide='ignore', invalid='ignore'):
        rho = np.where(drives, (moved[:, 0] * expected_x + moved[:, 1] * expected_y)
                       / (expected_x ** 2 + expected_y ** 2), turned / (omega * held))
    usable = np.isfinite(rho)  # a held arc of a whole turn has no chord to compare with
    return steps[index][ok][usable], rho[usable]


def _unwrapped_turns(reference: PoseStream, begin: np.ndarray, end: np.ndarray,
                     start_heading: np.ndarray, end_heading: np.ndarray) -> np.ndarray:
    """Return the reference's turn (rad) over each ``[begin, end]``, sample by sample."""
    turns = np.empty(begin.shape[0])
    for k in range(begin.shape[0]):  # one gap at a time: a few dozen per log
        inside = (reference.stamps > begin[k]) & (reference.stamps < end[k])
        headings = np.concatenate(([start_heading[k]], reference.poses[inside, 2],
                                   [end_heading[k]]))
        steps = np.diff(headings)
        turns[k] = float(np.sum(wrap_angle(steps)))
    return turns


def derive_cmd_vel_timeout(commands: VelocityStream, reference: PoseStream, default: float,
                           time_offset: float, max_reference_gap: float, update_rate: float,
                           still_speed: float = 0.01, still_turn_rate: float = 0.01
                           ) -> Tuple[float, str]:
    """
    Return ``(cmd_vel_timeout s, how it was chosen)`` from the command gaps (module docstring).

    ``default``: the node's ``cmd_vel_timeout`` (kept unless the robot holds its commands).
    """
    gaps, rho = gap_motion_ratios(commands, reference, default, time_offset, max_reference_gap,
                                  still_speed, still_turn_rate)
    if gaps.size < MIN_GAPS:
        return default, (f'{default:g} s (the default: {gaps.size} command gaps longer than it '
                         f'after a motion command, fewer than {MIN_GAPS} to tell whether the '
                         'robot holds its commands)')
    median = float(np.median(rho))
    if not median > HOLD_RATIO:
        return default, (f'{default:g} s (the default: across {gaps.size} command gaps longer '
                         f"than it the robot moved {median:.2f} times the held command's motion "
                         'in the median: it stops)')
    longest = float(np.max(gaps[rho > HOLD_RATIO]))
    # whole update periods (k / rate, not k * (1 / rate): 1.2, not 1.2000000000000002)
    timeout = (math.ceil(longest * update_rate - 1e-9) + 1) / update_rate
    capped = timeout > MAX_TIMEOUT
    timeout = min(timeout, MAX_TIMEOUT)
    return timeout, (f'{timeout:.3g} s (derived: across {gaps.size} command gaps longer than '
                     f"the default {default:g} s the robot moved {median:.2f} times the held "
                     f"command's motion in the median, so it holds its commands; the longest "
                     f'such gap is {longest:.3g} s, rounded up to the update grid plus one '
                     'period' + (f", capped at the node's limit of {MAX_TIMEOUT:g} s"
                                 if capped else '') + '; --cmd-vel-timeout sets it)')


__all__ = ['HOLD_RATIO', 'MAX_TIMEOUT', 'MIN_GAPS', 'derive_cmd_vel_timeout', 'gap_motion_ratios']
