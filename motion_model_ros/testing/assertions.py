"""
Measures and assertions on clouds and estimates (numpy only, no ROS).

Poses are ``(x, y, yaw)`` in metres and radians; clouds are ``(N, 3)`` arrays (or objects
with a ``poses`` attribute: the kit's ``Cloud`` and ``BagCloud``).
"""

from dataclasses import dataclass
import math
from typing import Any, Iterable, Sequence

import numpy as np

from ..core.angles import wrap_angle


def _poses(cloud: Any) -> np.ndarray:
    return np.asarray(getattr(cloud, 'poses', cloud), dtype=np.float64).reshape(-1, 3)


def compose(base: Sequence[float], delta: Sequence[float]) -> np.ndarray:
    """Return ``base (+) delta``: ``delta = (dx, dy, dyaw)`` expressed in ``base``'s frame."""
    bx, by, bt = base
    dx, dy, dt = delta
    return np.array([bx + dx * math.cos(bt) - dy * math.sin(bt),
                     by + dx * math.sin(bt) + dy * math.cos(bt), wrap_angle(bt + dt)])


def pose_error(poses: Any, expected: Sequence[float]) -> float:
    """Return the largest deviation (m or rad, angles wrapped) of ``poses`` from ``expected``."""
    poses = _poses(poses)
    diff = poses - np.asarray(expected, dtype=np.float64)
    diff[:, 2] = wrap_angle(diff[:, 2])
    return float(np.max(np.abs(diff))) if len(poses) else math.inf


def cloud_mean(cloud: Any) -> np.ndarray:
    """Return the mean pose ``(x, y, yaw)`` of a cloud; yaw is the circular mean."""
    poses = _poses(cloud)
    return np.array([poses[:, 0].mean(), poses[:, 1].mean(),
                     math.atan2(np.sin(poses[:, 2]).mean(), np.cos(poses[:, 2]).mean())])


def cloud_spread(cloud: Any) -> np.ndarray:
    """
    Return the spread ``(sd x, sd y, circular sd yaw)`` of a cloud (m, m, rad).

    The yaw's is ``sqrt(-2 ln R)``, ``R`` the mean resultant length: the standard deviation
    for a wrapped normal, and right across ``+-pi``.
    """
    poses = _poses(cloud)
    resultant = math.hypot(np.cos(poses[:, 2]).mean(), np.sin(poses[:, 2]).mean())
    return np.array([poses[:, 0].std(), poses[:, 1].std(),
                     math.sqrt(max(0.0, -2.0 * math.log(max(resultant, 1e-300))))])


def position_spread(cloud: Any) -> float:
    """Return ``sqrt(var x + var y)`` of a cloud (m): its RMS distance from its mean."""
    poses = _poses(cloud)
    return float(math.sqrt(poses[:, 0].var() + poses[:, 1].var()))


@dataclass
class TrackingError:
    """Position errors of estimates against a reference path: RMS, max (m), and each one."""

    rms: float
    max: float
    errors: np.ndarray

    @property
    def count(self) -> int:
        """Return the number of estimates compared."""
        return int(self.errors.size)


def tracking_error(stamps_ns: Sequence[int], positions: Any, reference_stamps_ns: Any,
                   reference_poses: Any, max_gap_ns: int = 100_000_000) -> TrackingError:
    """
    Return the position error of estimates against a reference path (e.g. ground truth).

    :param stamps_ns: the estimates' stamps (ns).
    :param positions: their positions, ``(M, 2)`` or ``(M, 3)`` (only x, y are used).
    :param reference_stamps_ns: the reference's stamps (ns, increasing).
    :param reference_poses: the reference's poses ``(K, 2 or 3)``; linearly interpolated in
        x and y at each estimate's stamp.
    :param max_gap_ns: an estimate further than this from every reference stamp, or outside
        the reference's time span, is an error (``ValueError``), not silently skipped.
    """
    stamps = np.asarray(stamps_ns, dtype=np.int64)
    positions = np.asarray(positions, dtype=np.float64).reshape(len(stamps), -1)[:, :2]
    reference_stamps = np.asarray(reference_stamps_ns, dtype=np.int64)
    reference = np.asarray(reference_poses, dtype=np.float64).reshape(len(reference_stamps),
                                                                      -1)[:, :2]
    if stamps.size == 0:
        raise ValueError('no estimates to compare')
    right = np.clip(np.searchsorted(reference_stamps, stamps), 0, len(reference_stamps) - 1)
    left = np.clip(right - 1, 0, None)
    gap = np.minimum(np.abs(reference_stamps[right] - stamps),
                     np.abs(reference_stamps[left] - stamps))
    outside = (stamps < reference_stamps[0]) | (stamps > reference_stamps[-1])
    if np.any(outside | (gap > max_gap_ns)):
        bad = int(np.argmax(outside | (gap > max_gap_ns)))
        raise ValueError(f'estimate {bad} at {stamps[bad]} ns has no reference within '
                         f'{max_gap_ns} ns')
    span = (reference_stamps[right] - reference_stamps[left]).astype(np.float64)
    fraction = np.divide((stamps - reference_stamps[left]).astype(np.float64), span,
                         out=np.zeros(len(stamps)), where=span > 0)
    truth = reference[left] + fraction[:, None] * (reference[right] - reference[left])
    errors = np.hypot(*(positions - truth).T)
    return TrackingError(float(np.sqrt(np.mean(errors ** 2))), float(errors.max()), errors)


def assert_clouds_finite(clouds: Iterable[Any]) -> None:
    """Assert that every pose of every cloud is finite."""
    for index, cloud in enumerate(clouds):
        assert np.isfinite(_poses(cloud)).all(), f'cloud {index} has non-finite poses'


def assert_spread_below(clouds: Iterable[Any], max_position_spread: float) -> float:
    """Assert :func:`position_spread` of every cloud is below the bound; return the largest."""
    largest = 0.0
    for index, cloud in enumerate(clouds):
        spread = position_spread(cloud)
        assert spread < max_position_spread, (
            f'cloud {index}: position spread {spread:.3f} m >= {max_position_spread} m')
        largest = max(largest, spread)
    return largest


def assert_tracks(stamps_ns: Sequence[int], positions: Any, reference_stamps_ns: Any,
                  reference_poses: Any, *, max_rms: float, max_error: float
                  ) -> TrackingError:
    """Assert the :func:`tracking_error`'s RMS and maximum are below the bounds (m)."""
    error = tracking_error(stamps_ns, positions, reference_stamps_ns, reference_poses)
    assert error.rms < max_rms and error.max < max_error, (
        f'tracking error RMS {error.rms:.3f} m (bound {max_rms}), max {error.max:.3f} m '
        f'(bound {max_error}) over {error.count} estimates')
    return error
