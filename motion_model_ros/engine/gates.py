"""
When the predictor updates: the odometry gate and the velocity time grid (numpy only).

One definition for two users. :class:`~.predictor.MotionPredictor` applies them event by event;
the calibration cuts whole recorded streams into the same intervals at once with
:func:`odometry_gate_intervals` and :func:`velocity_grid_intervals`, so that the alphas it fits
belong to the intervals the node samples over. Units: metres, radians, seconds, Hz.
"""

from dataclasses import dataclass
import math
from typing import Any, List, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

from ..core.angles import wrap_angle

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int_]
Number = Union[float, FloatArray]
#: One velocity command: ``(stamp s, v m/s, omega rad/s)``, in force from its stamp on.
Command = Tuple[float, float, float]
#: One constant-velocity piece of an update: ``((v, omega), duration s)``.
Piece = Tuple[Tuple[float, float], float]


# --- odometry gate ---------------------------------------------------------------------------

def gate_passed(moved: Number, turned: Number, update_min_d: float,
                update_min_a: float) -> Union[bool, npt.NDArray[np.bool_]]:
    """
    Whether the odometry model updates: moved or turned enough since the last update (AMCL).

    True where ``moved`` (m) exceeds ``update_min_d`` or ``turned`` (rad) ``update_min_a``.
    """
    return (moved > update_min_d) | (turned > update_min_a)


def is_odometry_jump(distance: Number, turned: Number, max_distance: float,
                     max_angle: float) -> Union[bool, npt.NDArray[np.bool_]]:
    """
    Whether one odometry step (m, rad) is an odometry reset rather than motion.

    The predictor then re-anchors the odometry without moving the particles, and the
    calibration discards the interval in progress.
    """
    return (distance > max_distance) | (turned > max_angle)


def odometry_gate_intervals(poses: npt.ArrayLike, update_min_d: float = 0.25,
                            update_min_a: float = 0.2, max_jump_distance: float = 1.0,
                            max_jump_angle: float = math.pi / 2
                            ) -> Tuple[IntArray, IntArray, int]:
    """
    Cut an odometry stream into the predictor's update intervals.

    An interval ends at the first pose that passes :func:`gate_passed` against the pose at the
    last update; a single step that :func:`is_odometry_jump` re-anchors without an update,
    discarding the interval in progress.

    :param poses: ``(n, 3)`` odometry poses ``(x, y, yaw)`` in stream order (m, rad).
    :return: ``(start index, end index, number of jumps)`` into the stream.
    """
    array = np.asarray(poses, dtype=np.float64)
    n = array.shape[0]
    starts: List[int] = []
    ends: List[int] = []
    if n < 2:
        return np.zeros(0, dtype=int), np.zeros(0, dtype=int), 0
    step = np.diff(array, axis=0)
    jump = is_odometry_jump(np.hypot(step[:, 0], step[:, 1]),
                            np.abs(np.asarray(wrap_angle(step[:, 2]))),
                            max_jump_distance, max_jump_angle)
    segment_starts = np.concatenate([[0], np.flatnonzero(jump) + 1])
    segment_ends = np.concatenate([segment_starts[1:], [n]])
    x, y, yaw = array[:, 0], array[:, 1], array[:, 2]
    window = 16  # poses searched at once, grown geometrically: no Python loop per pose
    for first, stop in zip(segment_starts, segment_ends):
        reference = int(first)
        while True:
            found = -1
            low = reference + 1
            width = window
            while low < stop:
                high = min(int(stop), low + width)
                moved = np.hypot(x[low:high] - x[reference], y[low:high] - y[reference])
                turned = np.abs(np.asarray(wrap_angle(yaw[low:high] - yaw[reference])))
                hit = np.flatnonzero(gate_passed(moved, turned, update_min_d, update_min_a))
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
    return (np.asarray(starts, dtype=int), np.asarray(ends, dtype=int),
            int(np.count_nonzero(jump)))


# --- velocity time grid ----------------------------------------------------------------------

def first_grid_index(start: float, update_rate: float) -> int:
    """
    Return ``k`` of the first grid time ``k / update_rate`` after ``start`` (s).

    The grid is absolute (an integer index, so grid times do not drift by rounding) and
    starts after the first command.
    """
    return math.floor(start * update_rate) + 1


def last_grid_index(time: float, update_rate: float) -> int:
    """Return the largest ``k`` with ``k / update_rate <= time`` (s), exact despite rounding."""
    last = math.floor(time * update_rate)
    while (last + 1) / update_rate <= time:
        last += 1
    while last / update_rate > time:
        last -= 1
    return last


def command_pieces(commands: Sequence[Command], start: float, end: float,
                   timeout: float) -> List[Piece]:
    """
    Return the nonzero constant-velocity pieces in force over ``[start, end)``.

    Each command holds from its stamp until the next command or until it is older than
    ``timeout`` (s, ``cmd_vel_timeout``: then it counts as a stop), whichever is first.
    """
    pieces: List[Piece] = []
    for index, (stamp, v, omega) in enumerate(commands):
        piece_start = max(stamp, start)
        next_stamp = commands[index + 1][0] if index + 1 < len(commands) else math.inf
        piece_end = min(next_stamp, end, stamp + timeout)
        if piece_end > piece_start and (v != 0.0 or omega != 0.0):
            pieces.append(((v, omega), piece_end - piece_start))
    return pieces


#: The noise after a stop ends this many decay times after it: what is left, ``exp(-14)``
#: (8e-7) of the total, is not worth a new cloud per update of a robot at rest.
STOP_DIFFUSION_HORIZON = 14.0


def motion_spans(commands: Sequence[Command], start: float, end: float,
                 timeout: float) -> List[Tuple[float, float]]:
    """
    Return the ``[a, b)`` (s) within ``[start, end)`` where a nonzero command is in force.

    In force as for :func:`command_pieces`; adjacent spans are merged, in time order.
    """
    spans: List[Tuple[float, float]] = []
    for index, (stamp, v, omega) in enumerate(commands):
        span_start = max(stamp, start)
        next_stamp = commands[index + 1][0] if index + 1 < len(commands) else math.inf
        span_end = min(next_stamp, end, stamp + timeout)
        if span_end > span_start and (v != 0.0 or omega != 0.0):
            if spans and spans[-1][1] >= span_start:
                spans[-1] = (spans[-1][0], max(spans[-1][1], span_end))
            else:
                spans.append((span_start, span_end))
    return spans


def rest_parts(spans: Sequence[Tuple[float, float]], start: float, end: float,
               motion_end: Optional[float]) -> List[Tuple[float, float]]:
    """
    Return the rest parts of ``[start, end)`` as ``(near, far)`` times (s) since their stop.

    Rest is outside ``spans`` (:func:`motion_spans`); a part's stop is the end of the span
    before it, or ``motion_end`` (the last one before ``start``; None: no motion yet, so the
    rest before the first span has no stop and is left out).
    """
    parts: List[Tuple[float, float]] = []
    cursor = start
    last = motion_end
    for a, b in [*spans, (end, end)]:
        if a > cursor and last is not None:
            parts.append((cursor - last, a - last))
        if b > a:
            last = b
        cursor = max(cursor, b)
    return parts


def settling_weight(near: npt.ArrayLike, far: npt.ArrayLike, decay: float) -> npt.NDArray[Any]:
    """
    Return the weight (s) of the noise after a stop over rest from ``near`` to ``far`` s after it.

    After a nonzero command stops being in force the robot settles: the velocity model adds a
    diffusion whose rate decays as ``exp(-s / decay)``, ``s`` the time since the stop. Over a
    rest part this integrates to ``decay (exp(-near / decay) - exp(-far / decay))`` seconds of
    the rate at the stop, additive over any split of the rest; a variance rate ``q`` (m^2/s,
    rad^2/s) gives the variance ``q`` times it. A part that begins more than
    :data:`STOP_DIFFUSION_HORIZON` decay times after its stop weighs 0.
    """
    near = np.asarray(near, dtype=np.float64)
    far = np.asarray(far, dtype=np.float64)
    if decay <= 0.0:
        return np.zeros(np.broadcast(near, far).shape)
    weight = decay * (np.exp(-near / decay) - np.exp(-far / decay))
    return np.where(near < STOP_DIFFUSION_HORIZON * decay, weight, 0.0)


def stop_settling(spans: Sequence[Tuple[float, float]], start: float, end: float,
                  motion_end: Optional[float], decay: float) -> float:
    """Return the weight (s) of the noise after a stop over ``[start, end)`` (one update)."""
    parts = rest_parts(spans, start, end, motion_end)
    if not parts:
        return 0.0
    near, far = np.asarray(parts).T
    return float(np.sum(settling_weight(near, far, decay)))


def merge_repeats(pieces: List[Piece]) -> List[Piece]:
    """
    Merge consecutive pieces of one control into one piece of their summed duration (s).

    A command repeated at a high rate (a 1 kHz teleop burst) is one constant-velocity arc over
    the interval, not one sampling step per message: arcs of one ``(v, omega)`` compose into
    the arc of their summed duration exactly (also across a timeout gap, where the robot
    stands), so the noise-free motion is unchanged and the interval costs one sampler call per
    change of command. The noise is one draw per merged piece, so the spread of a constant
    command does not depend on how often it is repeated; the calibration cuts its intervals
    the same way (:func:`merge_repeated_pieces`, on whole streams).
    """
    merged: List[Piece] = []
    for control, dt in pieces:
        if merged and merged[-1][0] == control:
            merged[-1] = (control, merged[-1][1] + dt)
        else:
            merged.append((control, dt))
    return merged


@dataclass
class VelocityGrid:
    """
    The velocity model's update intervals ``[start, end)`` on the grid ``k / rate``.

    ``mean_control`` ``(n, 2)``: duration-weighted mean command over the interval (m/s, rad/s);
    ``piece_controls`` ``(n, P, 2)`` and ``piece_durations`` ``(n, P)`` (s): the nonzero
    constant-velocity pieces (:func:`command_pieces`) the predictor applies (zero-padded).
    """

    start: FloatArray
    end: FloatArray
    mean_control: FloatArray
    piece_controls: FloatArray
    piece_durations: FloatArray

    @property
    def dt(self) -> float:
        """Return the update period (s)."""
        return float(np.median(self.end - self.start)) if self.start.size else 0.0

    @property
    def moving(self) -> npt.NDArray[np.bool_]:
        """Intervals in which the predictor applies a motion update (some nonzero piece)."""
        return np.asarray(np.sum(self.piece_durations, axis=1) > 0.0)


def velocity_grid_intervals(stamps: npt.ArrayLike, velocities: npt.ArrayLike,
                            update_rate: float = 10.0, cmd_vel_timeout: float = 0.5,
                            until: Optional[float] = None) -> VelocityGrid:
    """
    Cut a command stream into the velocity model's update intervals, all at once.

    The grid starts at :func:`first_grid_index` of the first command; each interval holds
    the :func:`command_pieces` in force. The predictor's partial first interval (from the
    first command to the first grid time) is left out. Pieces shorter than 1e-6 s (stamp
    rounding) are ignored.

    :param stamps: ``(n,)`` command stamps (s), increasing.
    :param velocities: ``(n, 2)`` commands ``(v, omega)`` (m/s, rad/s).
    :param until: last time to cover (s); default the last command plus the timeout.
    :raises ValueError: ``update_rate`` is not > 0.
    """
    if not update_rate > 0.0:
        raise ValueError(f'update_rate must be > 0 Hz, got {update_rate}')
    s = np.asarray(stamps, dtype=np.float64)
    vel = np.asarray(velocities, dtype=np.float64).reshape(-1, 2)
    empty = VelocityGrid(np.zeros(0), np.zeros(0), np.zeros((0, 2)), np.zeros((0, 1, 2)),
                         np.zeros((0, 1)))
    if s.size == 0:
        return empty
    last = float(s[-1]) + cmd_vel_timeout if until is None else float(until)
    k_first = first_grid_index(float(s[0]), update_rate)
    k_last = math.ceil(last * update_rate)  # the interval holding ``until`` still counts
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
    controls, duration = merge_repeated_pieces(controls, duration)
    return VelocityGrid(a, b, mean, controls, duration)


def merge_repeated_pieces(controls: npt.NDArray[np.float64], durations: npt.NDArray[np.float64]
                          ) -> Tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """
    Merge each interval's consecutive pieces of one control, as the predictor samples them.

    ``controls`` ``(n, P, 2)`` and ``durations`` ``(n, P)`` (s; 0: no piece). A piece whose
    control equals the interval's previous nonzero piece is added to that piece's duration
    (summed in order, as :func:`merge_repeats`) and zeroed: arcs of one
    ``(v, omega)`` compose exactly, and the predictor draws one noise sample for them. Loops
    over the ``P`` piece columns, each step over all intervals at once.
    """
    count, width = durations.shape
    if width < 2:
        return controls, durations
    controls = controls.copy()
    durations = durations.copy()
    rows = np.arange(count)
    last = np.full(count, -1)  # column of each interval's last kept piece
    for column in range(width):
        present = durations[:, column] > 0.0
        previous = controls[rows, np.maximum(last, 0)]
        repeat = present & (last >= 0) & np.all(previous == controls[:, column], axis=1)
        durations[rows[repeat], last[repeat]] += durations[repeat, column]
        durations[repeat, column] = 0.0
        controls[repeat, column] = 0.0
        last = np.where(present & ~repeat, column, last)
    return controls, durations
