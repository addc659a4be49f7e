"""Intervals cut from the streams exactly like the node cuts its updates, and their kinds."""

import math
from dataclasses import dataclass
from typing import List, Optional, Tuple

import numpy as np
from numpy.typing import ArrayLike

from ..angles import wrap_angle
from .errors import CalibrationError
from .streams import PoseStream, VelocityStream

#: Kinds of motion of an interval (by its control), for the coverage tables.
KINDS = ('driving', 'turning', 'still')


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


def classify_motion(distance: ArrayLike, rotation: ArrayLike, duration: ArrayLike,
                    still_speed: float = 0.01,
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
