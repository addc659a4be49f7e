"""
Readers of public robot logs for the calibration: corrected CARMEN logs and UTIAS MRCLAM files.

**CARMEN** (text, optionally gzip-compressed; one message per line)::

    ODOM x y theta tv rv accel ipc_timestamp hostname logger_timestamp
    FLASER n r_1 .. r_n x y theta odom_x odom_y odom_theta ipc_timestamp hostname logger_timestamp

(m, rad, m/s, rad/s, s); ``PARAM``, ``NEFF``, ``SYNC``, ... and ``#`` comment lines are skipped
and counted. In a *corrected* log (GMapping's output, as in the Radish logs) the FLASER pose is
the SLAM-corrected pose of the laser and the raw odometry is **restarted at every keyframe**: the
first ODOM line after each FLASER line sets the odometry to the corrected pose (its stamp is 0
or garbage), and the following ODOM lines integrate the wheels from there. Each
keyframe-to-keyframe interval ``k -> k+1`` therefore gives one raw odometry motion, from the reset
pose after keyframe ``k`` to the last ODOM line before keyframe ``k+1``, and one reference motion,
corrected pose ``k`` to ``k+1``: :class:`KeyframeIntervals`. A keyframe not followed by a reset
(an uncorrected log: continuous odometry) starts its interval at the last ODOM line before it.

**MRCLAM** (Leung et al., 2011): ``RobotN_Odometry.dat`` rows ``time v omega`` (s, m/s, rad/s:
the commanded velocities, about 100 Hz) and ``RobotN_Groundtruth.dat`` rows ``time x y theta``
(s, m, rad: Vicon motion capture, about 60 Hz, with gaps), ``#`` header lines.
"""

from collections import Counter
from dataclasses import dataclass, field
import gzip
import math
from pathlib import Path
import re
from typing import Dict, List, Optional, Tuple

import numpy as np

from ..core.angles import wrap_angle
from .errors import CalibrationError
from .se2 import se2_relative
from .streams import PoseStream, VelocityStream

#: A reset ODOM line repeats the keyframe's corrected pose; both are printed with the same
#: precision, so they agree to far better than this (m, rad).
RESET_TOLERANCE = 1e-6
#: File formats :func:`read_log` understands.
LOG_FORMATS = ('carmen', 'mrclam')
_MRCLAM_NAME = re.compile(r'^(?P<robot>.*?)_?(?P<kind>Odometry|Groundtruth)\.dat$', re.IGNORECASE)


@dataclass(frozen=True)
class KeyframeIntervals:
    """
    Odometry intervals cut by a SLAM log's keyframes, each with its reference motion.

    Per interval ``k -> k+1`` (``(n,)`` or ``(n, 3)`` arrays, m and rad, stamps in s):
    ``start_stamps`` / ``end_stamps`` (the keyframes' stamps), ``odom_start`` / ``odom_end``
    (raw odometry poses at the two ends, in the odometry's frame), ``reference_start`` /
    ``reference_end`` (the corrected poses of keyframes ``k`` and ``k+1``). ``keyframes``:
    the keyframes read; ``notes``: counts of what the reader skipped or found unusual.
    """

    start_stamps: np.ndarray
    end_stamps: np.ndarray
    odom_start: np.ndarray
    odom_end: np.ndarray
    reference_start: np.ndarray
    reference_end: np.ndarray
    keyframes: int
    notes: Dict[str, int] = field(default_factory=dict)

    def __len__(self) -> int:
        """Return the number of intervals."""
        return int(self.start_stamps.shape[0])

    @property
    def odometry_motion(self) -> np.ndarray:
        """Return each interval's raw odometry motion ``(forward m, left m, turn rad)``."""
        return se2_relative(self.odom_start, self.odom_end)

    @property
    def reference_motion(self) -> np.ndarray:
        """Return each interval's reference motion ``(forward m, left m, turn rad)``."""
        return se2_relative(self.reference_start, self.reference_end)

    @property
    def durations(self) -> np.ndarray:
        """Return each interval's duration (s)."""
        return self.end_stamps - self.start_stamps

    def subset(self, index) -> 'KeyframeIntervals':
        """Return the intervals selected by ``index`` (mask or indices)."""
        return KeyframeIntervals(
            self.start_stamps[index], self.end_stamps[index], self.odom_start[index],
            self.odom_end[index], self.reference_start[index], self.reference_end[index],
            self.keyframes, dict(self.notes))


def _open_text(path: Path):
    """Open a text file, gzip-compressed or not (decided by its magic bytes, not its name)."""
    with open(path, 'rb') as handle:
        magic = handle.read(2)
    if magic == b'\x1f\x8b':
        return gzip.open(path, 'rt', encoding='utf-8', errors='replace')
    return open(path, 'rt', encoding='utf-8', errors='replace')


def _floats(tokens: List[str], path: Path, number: int, what: str) -> List[float]:
    try:
        values = [float(t) for t in tokens]
    except ValueError:
        raise CalibrationError(f'{path}:{number}: {what} has a field that is not a number') \
            from None
    if not all(math.isfinite(v) for v in values):
        raise CalibrationError(f'{path}:{number}: {what} has a non-finite value')
    return values


def read_carmen(path) -> KeyframeIntervals:
    """
    Read a corrected CARMEN log into keyframe intervals (see the module docstring).

    ODOM lines before the first keyframe and after the last one belong to no interval and are
    counted in ``notes`` (``odometry_before_first_keyframe``, ``odometry_after_last_keyframe``),
    as are skipped message types (``skipped_<TYPE>``), keyframes without a reset
    (``keyframes_without_reset``), reset lines whose stamp is not 0 (``reset_stamp_not_zero``:
    the stamps that make ``freiburg-079`` non-monotonic; they are ignored) and ODOM or keyframe
    stamps that go backwards otherwise (``odometry_stamp_backwards``,
    ``keyframe_stamp_backwards``).

    :raises CalibrationError: unreadable file, malformed ODOM or FLASER line (with its line
        number), fewer than 2 keyframes.
    """
    path = Path(path)
    if not path.is_file():
        raise CalibrationError(f'{path}: no such file')
    notes: Counter = Counter()
    keyframe_stamps: List[float] = []
    keyframe_poses: List[List[float]] = []
    starts: List[List[float]] = []   # odometry pose each interval starts from (per keyframe)
    ends: List[Optional[List[float]]] = []  # last ODOM before the next keyframe (per keyframe)
    last_odom: Optional[List[float]] = None
    last_odom_stamp = -math.inf
    awaiting_reset = False
    since_keyframe = 0  # ODOM lines (resets excluded) since the last keyframe
    try:
        with _open_text(path) as handle:
            for number, line in enumerate(handle, start=1):
                tokens = line.split()
                if not tokens or tokens[0].startswith('#'):
                    continue
                kind = tokens[0]
                if kind == 'ODOM':
                    if len(tokens) < 8:
                        raise CalibrationError(f'{path}:{number}: ODOM needs x y theta tv rv '
                                               f'accel timestamp, got {len(tokens) - 1} fields')
                    x, y, theta, stamp = _floats(tokens[1:4] + tokens[7:8], path, number,
                                                 'ODOM')
                    pose = [x, y, theta]
                    if awaiting_reset:
                        awaiting_reset = False
                        if _same_pose(pose, keyframe_poses[-1]):
                            starts[-1] = pose
                            if stamp != 0.0:
                                notes['reset_stamp_not_zero'] += 1
                            last_odom = pose
                            continue
                        notes['keyframes_without_reset'] += 1
                    if stamp < last_odom_stamp:
                        notes['odometry_stamp_backwards'] += 1
                    last_odom_stamp = max(last_odom_stamp, stamp)
                    last_odom = pose
                    since_keyframe += 1
                    if keyframe_poses:
                        ends[-1] = pose
                    else:
                        notes['odometry_before_first_keyframe'] += 1
                elif kind == 'FLASER':
                    if awaiting_reset:  # two keyframes in a row: the first had no reset
                        notes['keyframes_without_reset'] += 1
                    values = _flaser_pose(tokens, path, number)
                    pose, stamp = values[:3], values[3]
                    if keyframe_stamps and stamp < keyframe_stamps[-1]:
                        notes['keyframe_stamp_backwards'] += 1
                    # the previous interval ends here; the next starts from the odometry in
                    # force now, unless a reset line follows
                    keyframe_stamps.append(stamp)
                    keyframe_poses.append(pose)
                    starts.append(last_odom if last_odom is not None else pose)
                    ends.append(None)
                    if last_odom is None:
                        notes['keyframe_before_any_odometry'] += 1
                    awaiting_reset = True
                    since_keyframe = 0
                else:
                    notes[f'skipped_{kind}'] += 1
    except OSError as exc:
        raise CalibrationError(f'{path}: cannot read: {exc}') from None
    except EOFError as exc:  # a truncated gzip stream
        raise CalibrationError(f'{path}: truncated: {exc}') from None
    if len(keyframe_stamps) < 2:
        raise CalibrationError(f'{path}: {len(keyframe_stamps)} FLASER keyframe(s); a '
                               'keyframe log needs at least 2')
    if since_keyframe:
        notes['odometry_after_last_keyframe'] = since_keyframe
    n = len(keyframe_stamps) - 1
    odom_start = np.asarray(starts[:n], dtype=np.float64)
    # no ODOM line between a keyframe's reset and the next keyframe: the odometry did not move
    odom_end = np.asarray([end if end is not None else start
                           for start, end in zip(starts[:n], ends[:n])], dtype=np.float64)
    stamps = np.asarray(keyframe_stamps, dtype=np.float64)
    poses = np.asarray(keyframe_poses, dtype=np.float64)
    poses[:, 2] = wrap_angle(poses[:, 2])
    odom_start[:, 2] = wrap_angle(odom_start[:, 2])
    odom_end[:, 2] = wrap_angle(odom_end[:, 2])
    return KeyframeIntervals(stamps[:-1], stamps[1:], odom_start, odom_end, poses[:-1],
                             poses[1:], len(keyframe_stamps), dict(notes))


def _same_pose(a: List[float], b: List[float]) -> bool:
    return abs(a[0] - b[0]) <= RESET_TOLERANCE and abs(a[1] - b[1]) <= RESET_TOLERANCE and \
        abs(float(wrap_angle(a[2] - b[2]))) <= RESET_TOLERANCE


def _flaser_pose(tokens: List[str], path: Path, number: int) -> List[float]:
    """Return ``[x, y, theta, ipc_timestamp]`` of a FLASER line."""
    try:
        count = int(tokens[1])
    except (IndexError, ValueError):
        raise CalibrationError(f'{path}:{number}: FLASER needs its number of readings') \
            from None
    if count < 0 or len(tokens) < count + 9:
        raise CalibrationError(f'{path}:{number}: FLASER with {count} readings needs at least '
                               f'{count + 9} fields, got {len(tokens)}')
    return _floats(tokens[2 + count:5 + count] + tokens[8 + count:9 + count], path, number,
                   'FLASER')


def read_mrclam(path) -> Tuple[VelocityStream, PoseStream, Dict[str, str]]:
    """
    Read one MRCLAM robot: commanded velocities and Vicon ground truth.

    :param path: ``RobotN_Odometry.dat`` or ``RobotN_Groundtruth.dat``; the other file is the
        one with the other name in the same folder.
    :return: ``(commands (v m/s, omega rad/s), reference poses, {'odometry': path,
        'groundtruth': path})``.
    :raises CalibrationError: a name that is not an MRCLAM one, a missing partner file, a row
        with the wrong number of columns or a value that is not a number.
    """
    odometry, groundtruth = mrclam_paths(path)
    rows = _numeric_rows(odometry, 3)
    truth = _numeric_rows(groundtruth, 4)
    commands = VelocityStream(rows[:, 0], rows[:, 1:3])
    reference = PoseStream(truth[:, 0], truth[:, 1:4])
    return commands, reference, {'odometry': str(odometry), 'groundtruth': str(groundtruth)}


def mrclam_paths(path) -> Tuple[Path, Path]:
    """Return ``(odometry file, groundtruth file)`` of the MRCLAM robot ``path`` names."""
    path = Path(path)
    match = _MRCLAM_NAME.match(path.name)
    if match is None:
        raise CalibrationError(f'{path}: not an MRCLAM file name (RobotN_Odometry.dat or '
                               'RobotN_Groundtruth.dat)')
    stem = path.name[:match.start('kind')]
    suffix = path.name[match.end('kind'):]
    odometry = path.with_name(f'{stem}Odometry{suffix}')
    groundtruth = path.with_name(f'{stem}Groundtruth{suffix}')
    for file in (odometry, groundtruth):
        if not file.is_file():
            raise CalibrationError(f'{file}: no such file (an MRCLAM robot needs both its '
                                   'Odometry.dat and Groundtruth.dat)')
    return odometry, groundtruth


def _numeric_rows(path: Path, columns: int) -> np.ndarray:
    """Read whitespace-separated numeric rows (``#`` lines skipped); exactly ``columns`` each."""
    rows: List[List[float]] = []
    try:
        with _open_text(path) as handle:
            for number, line in enumerate(handle, start=1):
                tokens = line.split()
                if not tokens or tokens[0].startswith('#'):
                    continue
                if len(tokens) != columns:
                    raise CalibrationError(f'{path}:{number}: expected {columns} columns, got '
                                           f'{len(tokens)}')
                try:
                    rows.append([float(t) for t in tokens])
                except ValueError:
                    raise CalibrationError(f'{path}:{number}: a value is not a number') \
                        from None
    except OSError as exc:
        raise CalibrationError(f'{path}: cannot read: {exc}') from None
    if not rows:
        raise CalibrationError(f'{path}: no data rows')
    return np.asarray(rows, dtype=np.float64)


def detect_format(path) -> str:
    """
    Return ``'carmen'`` or ``'mrclam'`` for a log file, from its name, else its first line.

    :raises CalibrationError: neither.
    """
    path = Path(path)
    if _MRCLAM_NAME.match(path.name):
        return 'mrclam'
    name = path.name.lower()
    if name.endswith(('.log', '.log.gz')):
        return 'carmen'
    if not path.is_file():
        raise CalibrationError(f'{path}: no such file')
    try:
        with _open_text(path) as handle:
            for line in handle:
                tokens = line.split()
                if not tokens or tokens[0].startswith('#'):
                    continue
                if tokens[0] in ('ODOM', 'FLASER', 'PARAM', 'SYNC', 'NEFF', 'RLASER',
                                 'TRUEPOS', 'ROBOTLASER1'):
                    return 'carmen'
                break
    except (OSError, EOFError):
        pass
    raise CalibrationError(f'{path}: cannot tell its format; give --format '
                           f'{"|".join(LOG_FORMATS)} (CARMEN logs are *.log[.gz], MRCLAM files '
                           'RobotN_Odometry.dat / RobotN_Groundtruth.dat)')


def read_log(path: str, log_format: str = 'auto', requested: str = 'both'
             ) -> Tuple[Dict[str, object], str]:
    """
    Read a public log for ``motion_model_calibrate --log``.

    :param log_format: ``'auto'`` (:func:`detect_format`), ``'carmen'`` or ``'mrclam'``.
    :param requested: the ``--model`` asked for; a model the log cannot give is an error.
    :return: ``(streams, description)``: ``{'keyframes': KeyframeIntervals}`` for a CARMEN log
        (odometry model), ``{'cmd': VelocityStream, 'reference': PoseStream}`` for MRCLAM
        (velocity model).
    """
    from .errors import InputError
    if log_format == 'auto':
        log_format = detect_format(path)
    if log_format == 'carmen':
        if requested == 'velocity':
            raise InputError(f'{path}: a CARMEN log has no velocity commands; use '
                             '--model odometry')
        keyframes = read_carmen(path)
        return {'keyframes': keyframes}, (f'CARMEN log {path}: {keyframes.keyframes} '
                                          f'keyframes, {len(keyframes)} intervals')
    if requested == 'odometry':
        raise InputError(f'{path}: MRCLAM has commanded velocities, no odometry poses; use '
                         '--model velocity')
    commands, reference, paths = read_mrclam(path)
    return {'cmd': commands, 'reference': reference}, \
        f'MRCLAM {paths["odometry"]} (commands), {paths["groundtruth"]} (Vicon)'


__all__ = ['KeyframeIntervals', 'LOG_FORMATS', 'RESET_TOLERANCE', 'detect_format',
           'mrclam_paths', 'read_carmen', 'read_log', 'read_mrclam']
