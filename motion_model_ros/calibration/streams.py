"""Timestamped pose and velocity streams, and the reference interpolated at given stamps."""

from collections import Counter
from dataclasses import dataclass, field
import math
from typing import Dict, Optional, Tuple

import numpy as np
from numpy.typing import ArrayLike

from ..core.angles import wrap_angle
from .errors import CalibrationError
from .se2 import se2_interpolate


def _clean_stream(stamps: np.ndarray, values: np.ndarray, notes: Dict[str, int],
                  keep: str) -> Tuple[np.ndarray, np.ndarray, Dict[str, int]]:
    """
    Drop non-finite rows, sort by stamp, drop duplicate stamps; count what was removed.

    :param keep: ``'first'`` or ``'last'``: which of the rows with one stamp stays.
    """
    notes = Counter(notes)
    finite = np.isfinite(stamps) & np.all(np.isfinite(values), axis=1)
    if not np.all(finite):
        notes['non_finite'] += int(np.count_nonzero(~finite))
    stamps, values = stamps[finite], values[finite]
    if np.any(np.diff(stamps) < 0.0):
        notes['out_of_order'] += int(np.count_nonzero(np.diff(stamps) < 0.0))
        order = np.argsort(stamps, kind='stable')
        stamps, values = stamps[order], values[order]
    same = np.diff(stamps) == 0.0
    duplicate = np.concatenate([[False], same] if keep == 'first' else [same, [False]])
    if np.any(duplicate):
        notes['duplicate_stamp'] += int(np.count_nonzero(duplicate))
        stamps, values = stamps[~duplicate], values[~duplicate]
    return stamps, values, dict(notes)


@dataclass(frozen=True)
class PoseStream:
    """
    Timestamped planar poses.

    ``stamps``: ``(n,)`` seconds on one clock; ``poses``: ``(n, 3)`` ``(x m, y m, yaw rad)``.
    Rows with a non-finite value are dropped, the rest sorted by stamp and duplicate stamps
    dropped; :attr:`notes` counts what was removed.
    """

    stamps: np.ndarray
    poses: np.ndarray
    notes: Dict[str, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        stamps = np.asarray(self.stamps, dtype=np.float64).reshape(-1)
        poses = np.asarray(self.poses, dtype=np.float64)
        if poses.ndim != 2 or poses.shape[1] != 3 or poses.shape[0] != stamps.shape[0]:
            raise CalibrationError(f'a pose stream needs stamps (n,) and poses (n, 3), got '
                                   f'{stamps.shape} and {poses.shape}')
        stamps, poses, notes = _clean_stream(stamps, poses, self.notes, keep='first')
        poses = poses.copy()
        poses[:, 2] = wrap_angle(poses[:, 2])
        object.__setattr__(self, 'stamps', stamps)
        object.__setattr__(self, 'poses', poses)
        object.__setattr__(self, 'notes', notes)

    def __len__(self) -> int:
        """Return the number of poses."""
        return int(self.stamps.shape[0])


@dataclass(frozen=True)
class VelocityStream:
    """
    Timestamped velocities: commands (``cmd_vel``) or measured velocities (odometry twist).

    ``stamps``: ``(n,)`` seconds; ``velocities``: ``(n, 2)`` ``(v m/s, omega rad/s)``, each in
    force from its stamp until the next one (or ``cmd_vel_timeout`` later), as in the node.
    Cleaned like :class:`PoseStream`.
    """

    stamps: np.ndarray
    velocities: np.ndarray
    notes: Dict[str, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        stamps = np.asarray(self.stamps, dtype=np.float64).reshape(-1)
        velocities = np.asarray(self.velocities, dtype=np.float64)
        if velocities.ndim != 2 or velocities.shape[1] != 2 or \
                velocities.shape[0] != stamps.shape[0]:
            raise CalibrationError(f'a velocity stream needs stamps (n,) and velocities (n, 2), '
                                   f'got {stamps.shape} and {velocities.shape}')
        # of two commands with one stamp, the newest one wins
        stamps, velocities, notes = _clean_stream(stamps, velocities, self.notes, keep='last')
        object.__setattr__(self, 'stamps', stamps)
        object.__setattr__(self, 'velocities', velocities.copy())
        object.__setattr__(self, 'notes', notes)

    def __len__(self) -> int:
        """Return the number of velocities."""
        return int(self.stamps.shape[0])


#: Why a query of :func:`interpolate_poses` failed.
INTERPOLATION_REASONS = {1: 'outside_reference', 2: 'reference_gap'}


def interpolate_poses(stream: PoseStream, query: ArrayLike,
                      max_gap: float) -> Tuple[np.ndarray, np.ndarray]:
    """
    Interpolate a pose stream at the ``query`` stamps (s) along SE(2) geodesics.

    :param max_gap: longest gap between two reference samples (s) to interpolate across.
    :return: ``(poses (m, 3), code (m,))``; ``code`` 0 is valid, otherwise a key of
        :data:`INTERPOLATION_REASONS` (the pose is then NaN).
    """
    query = np.asarray(query, dtype=np.float64).reshape(-1)
    stamps, poses = stream.stamps, stream.poses
    out = np.full((query.shape[0], 3), np.nan)
    code = np.ones(query.shape[0], dtype=np.int8)
    if len(stream) == 0:
        return out, code
    j = np.searchsorted(stamps, query, side='right') - 1
    exact_last = query == stamps[-1]
    j = np.where(exact_last, len(stream) - 2, j)
    inside = (j >= 0) & (j < len(stream) - 1)
    if len(stream) == 1:
        inside = np.zeros_like(inside)
        out[exact_last] = poses[0]
        code[exact_last] = 0
    jc = np.clip(j, 0, max(len(stream) - 2, 0))
    if len(stream) >= 2:
        gap = stamps[jc + 1] - stamps[jc]
        ok = inside & (gap <= max_gap)
        code[inside & ~ok] = 2
        fraction = (query - stamps[jc]) / gap
        values = se2_interpolate(poses[jc], poses[jc + 1], fraction)
        out[ok] = values[ok]
        code[ok] = 0
    return out, code


def estimate_reference_jitter(stream: PoseStream, rest_start: Optional[np.ndarray] = None,
                              rest_end: Optional[np.ndarray] = None) -> float:
    """
    Estimate the reference's position noise (m, per axis).

    With at least 10 rest pairs (``rest_start``, ``rest_end``: ``(m, 3)`` reference poses at
    the two ends of intervals in which the control stood still), from their displacements
    (variance ``2 sigma^2`` per axis). Otherwise from the stream's sample-to-sample roughness:
    the residual of each position from the SE(2) interpolation of its two neighbours has
    variance ``1.5 sigma^2`` plus a term from changes of velocity, negligible at mocap rates
    but not at 10 Hz. Both median based, so creeping and dropouts do not inflate them.
    """
    if rest_start is not None and rest_end is not None and len(rest_start) >= 10:
        moved = np.concatenate([rest_end[:, 0] - rest_start[:, 0],
                                rest_end[:, 1] - rest_start[:, 1]])
        return float(1.4826 * np.median(np.abs(moved)) / math.sqrt(2.0))
    if len(stream) < 3:
        return 0.0
    t, p = stream.stamps, stream.poses
    fraction = (t[1:-1] - t[:-2]) / (t[2:] - t[:-2])
    middle = se2_interpolate(p[:-2], p[2:], fraction)
    residual = np.concatenate([p[1:-1, 0] - middle[:, 0], p[1:-1, 1] - middle[:, 1]])
    return float(1.4826 * np.median(np.abs(residual)) / math.sqrt(1.5))
