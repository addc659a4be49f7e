"""
A worked measurement step: noisy position fixes, Gaussian weights, low-variance resampling.

The motion model node predicts; this node corrects, closing the particle filter's loop::

    ground_truth ──(fix = truth + noise)──┐
    particlecloud ──> weight by p(fix | particle) ──> resample ──> particles_in

It stands in for a real sensor (GPS, a beacon, a scan matcher's position): from the
``ground_truth`` topic of a recording (the sample bag has one) it makes a position fix every
``fix_period`` seconds of cloud time, with zero-mean Gaussian noise of ``fix_sigma`` metres on
x and y. For the first cloud at least ``fix_period`` after the previous fix, each particle
gets the weight of the fix under a Gaussian around its position (the measurement model
``p(z | x) = N(z; (x, y), measurement_sigma^2 I)``), the set is resampled with the low-variance
sampler of Probabilistic Robotics, Table 4.4, and sent back on ``particles_in`` with the
cloud's stamp, so that the motion model node re-applies any motion it applied since.

Run: ``motion_model_example_fixes --ros-args -p use_sim_time:=true`` next to the node and a
replay of a bag with ``/ground_truth`` (see ``motion_model_demo --closed-loop``).

The numerical part (:func:`gaussian_position_weights`, :func:`low_variance_resample`,
:class:`PositionFixCorrector`) is ROS-free and whole-array numpy.
"""

from collections import deque
from dataclasses import dataclass
import sys
from typing import Deque, Optional, Sequence, Tuple

import numpy as np


def gaussian_position_weights(poses: np.ndarray, fix: Sequence[float],
                              sigma: float) -> np.ndarray:
    """
    Return normalised weights ``p(fix | pose)`` of ``poses`` (N, 3) for a position fix.

    The measurement model is an isotropic Gaussian of standard deviation ``sigma`` (m) around
    each particle's ``(x, y)``. Computed in log space and shifted by the largest log weight
    before ``exp``, so that a fix far from every particle still gives finite weights that sum
    to 1 (the nearest particles win) instead of all zeros.
    """
    if not sigma > 0.0:
        raise ValueError(f'sigma must be > 0, got {sigma}')
    dx = poses[:, 0] - float(fix[0])
    dy = poses[:, 1] - float(fix[1])
    log_weights = np.square(dx)
    log_weights += np.square(dy)
    log_weights *= -0.5 / (sigma * sigma)
    log_weights -= log_weights.max()
    weights = np.exp(log_weights, out=log_weights)
    weights /= weights.sum()
    return weights


def low_variance_indices(weights: np.ndarray, count: int, rng: np.random.Generator
                         ) -> np.ndarray:
    """
    Return the indices that the low-variance sampler (Table 4.4) draws from ``weights``.

    One random number ``r`` in ``[0, 1/count)``; the pointers ``U_m = r + m / count`` for
    ``m = 0 .. count-1`` pick the particle whose cumulative weight interval contains them.
    The book's ``while U > c: i += 1; c += w[i]`` finds the first ``i`` whose cumulative
    weight ``c_i >= U``: ``np.searchsorted(c, U, side='left')`` for all pointers at once.
    A particle of weight ``w`` is drawn ``floor(count w)`` or ``ceil(count w)`` times.

    :param weights: (N,) non-negative, summing to 1 (as :func:`gaussian_position_weights`).
    :param count: the number of particles to draw.
    """
    cumulative = np.cumsum(weights)
    cumulative /= cumulative[-1]  # rounding: the last interval ends exactly at 1
    pointers = np.arange(count, dtype=np.float64)
    pointers += rng.uniform(0.0, 1.0)
    pointers /= count
    indices = np.searchsorted(cumulative, pointers, side='left')
    return np.minimum(indices, len(weights) - 1, out=indices)


def low_variance_resample(poses: np.ndarray, weights: np.ndarray, rng: np.random.Generator,
                          count: Optional[int] = None) -> np.ndarray:
    """Return ``count`` (default N) poses resampled from ``poses`` (N, 3) by Table 4.4."""
    return poses[low_variance_indices(weights, len(poses) if count is None else count, rng)]


@dataclass
class Correction:
    """One measurement step: the fix (m), its truth (m), and the resampled poses (N, 3)."""

    stamp_ns: int
    fix: np.ndarray
    truth: np.ndarray
    poses: np.ndarray
    effective_sample_size: float


class PositionFixCorrector:
    """
    The measurement step, ROS-free: ground truth in, clouds in, resampled sets out.

    :param fix_sigma: standard deviation of the fixes' noise on x and y (m).
    :param measurement_sigma: standard deviation of the measurement model (m; default
        ``fix_sigma``: the model matches the sensor).
    :param fix_period: at most one fix per this many seconds of cloud stamps.
    :param max_truth_gap: a cloud whose stamp is further than this (s) from every buffered
        ground-truth sample gets no fix (the truth would be a guess).
    :param rng: the generator of the fix noise and of the resampling.
    """

    #: Ground-truth samples kept (at 50 Hz, 4 s).
    TRUTH_BUFFER = 200

    def __init__(self, fix_sigma: float = 0.2, measurement_sigma: Optional[float] = None,
                 fix_period: float = 1.0, max_truth_gap: float = 0.05,
                 rng: Optional[np.random.Generator] = None) -> None:
        if not fix_sigma >= 0.0 or not fix_period >= 0.0 or not max_truth_gap >= 0.0:
            raise ValueError('fix_sigma, fix_period and max_truth_gap must be >= 0')
        self.fix_sigma = float(fix_sigma)
        self.measurement_sigma = float(fix_sigma if measurement_sigma is None
                                       else measurement_sigma)
        if not self.measurement_sigma > 0.0:
            raise ValueError('measurement_sigma must be > 0')
        self.fix_period_ns = round(fix_period * 1e9)
        self.max_truth_gap_ns = round(max_truth_gap * 1e9)
        self.rng = rng if rng is not None else np.random.default_rng()
        self._truth: Deque[Tuple[int, float, float]] = deque(maxlen=self.TRUTH_BUFFER)
        self.last_fix_ns: Optional[int] = None
        self.corrections = 0
        self.skipped_no_truth = 0

    def add_truth(self, stamp_ns: int, x: float, y: float) -> None:
        """Buffer one ground-truth position (m) at ``stamp_ns``."""
        self._truth.append((int(stamp_ns), float(x), float(y)))

    def truth_at(self, stamp_ns: int) -> Optional[np.ndarray]:
        """Return the buffered truth nearest ``stamp_ns`` within ``max_truth_gap``, or None."""
        if not self._truth:
            return None
        best = min(self._truth, key=lambda sample: abs(sample[0] - stamp_ns))
        if abs(best[0] - stamp_ns) > self.max_truth_gap_ns:
            return None
        return np.array(best[1:])

    def due(self, stamp_ns: int) -> bool:
        """Whether a cloud stamped ``stamp_ns`` gets a fix (a period after the last one)."""
        return self.last_fix_ns is None or stamp_ns - self.last_fix_ns >= self.fix_period_ns \
            or stamp_ns < self.last_fix_ns  # time went backwards: a looped bag

    def correct(self, stamp_ns: int, poses: np.ndarray) -> Optional[Correction]:
        """Return the measurement step for a cloud, or None if no fix is due or possible."""
        if not self.due(stamp_ns) or len(poses) == 0:
            return None
        truth = self.truth_at(stamp_ns)
        if truth is None:
            self.skipped_no_truth += 1
            return None
        fix = truth + self.rng.normal(0.0, self.fix_sigma, 2) if self.fix_sigma > 0 else truth
        weights = gaussian_position_weights(poses, fix, self.measurement_sigma)
        effective = 1.0 / float(np.dot(weights, weights))
        resampled = low_variance_resample(poses, weights, self.rng)
        self.last_fix_ns = stamp_ns
        self.corrections += 1
        return Correction(stamp_ns, fix, truth, resampled, effective)


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run the example measurement node until Ctrl-C; return the exit code."""
    from ..cli import asks_for_help
    if asks_for_help(sys.argv if argv is None else argv):
        print('usage: motion_model_example_fixes [--ros-args [-p NAME:=VALUE] ...]\n\n'
              + __doc__.split('The numerical part')[0].strip())
        return 0
    import rclpy
    from rclpy.executors import ExternalShutdownException

    from .fixes_node import PositionFixNode
    rclpy.init(args=argv)
    node = None
    try:
        node = PositionFixNode()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            # a child logger: at shutdown the node's rosout publisher may be gone
            rclpy.logging.get_logger(node.get_logger().name + '.statistics').info(
                f'{node.corrector.corrections} corrections, '
                f'{node.corrector.skipped_no_truth} clouds without truth')
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
