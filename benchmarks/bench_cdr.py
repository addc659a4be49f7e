"""
Benchmark: CDR-encode a particle cloud from numpy vs. build PoseArray objects and serialise.

Prints ns per pose of ``motion_model_ros.cdr.encode_pose_array`` (and of ``decode_pose_array``)
and of the baseline: a geometry_msgs/PoseArray built from Python message objects followed by
``rclpy.serialization.serialize_message``.  Nothing is published and rclpy.init is never
called, but the environment is still pinned to localhost DDS in case that changes.

Usage: python benchmarks/bench_cdr.py [--quick]
"""

import os
import sys
import tempfile

# Before rclpy (or anything importing it) is loaded.
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', '61')
os.environ.setdefault('ROS_LOG_DIR', os.path.join(tempfile.gettempdir(), 'roslog_bench_cdr'))
# The project runs with field checks on; they make the baseline slower.  Override to compare.
os.environ.setdefault('ROS_PYTHON_CHECK_FIELDS', '1')

import math  # noqa: E402
import time  # noqa: E402
from typing import Callable  # noqa: E402

from geometry_msgs.msg import Pose, PoseArray  # noqa: E402
import numpy as np  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from motion_model_ros.cdr import decode_pose_array, encode_pose_array  # noqa: E402

SIZES = (1_000, 10_000, 100_000, 1_000_000)
BASELINE_MAX_N = 100_000  # the baseline takes ~1 s at 1e5 poses; 1e6 reuses that figure


def best_seconds(function: Callable[[], object], repeats: int) -> float:
    """Return the fastest of ``repeats`` wall-clock timings of ``function()`` (s)."""
    function()  # warm up allocator, caches and lazy imports
    best = math.inf
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        best = min(best, time.perf_counter() - start)
    return best


def baseline(poses: np.ndarray, frame_id: str, sec: int, nanosec: int) -> bytes:
    """Build a PoseArray from Python message objects and serialise it, as a naive node would."""
    message = PoseArray()
    message.header.frame_id = frame_id
    message.header.stamp.sec = sec
    message.header.stamp.nanosec = nanosec
    out = []
    for x, y, theta in poses.tolist():
        pose = Pose()
        pose.position.x = x
        pose.position.y = y
        pose.orientation.z = math.sin(theta / 2.0)
        pose.orientation.w = math.cos(theta / 2.0)
        out.append(pose)
    message.poses = out
    return serialize_message(message)


def main() -> None:
    """Time both encoders for each size and print a table."""
    quick = '--quick' in sys.argv[1:]
    rng = np.random.default_rng(0)
    print(f'ROS_PYTHON_CHECK_FIELDS={os.environ["ROS_PYTHON_CHECK_FIELDS"]!r}, '
          f'numpy {np.__version__}, best of several runs (time.perf_counter)')
    print(f'{"N":>9} {"encode ns/pose":>15} {"decode ns/pose":>15} '
          f'{"baseline ns/pose":>17} {"baseline/encode":>16}')
    baseline_ns = {}
    for n in SIZES:
        poses = np.column_stack([rng.uniform(-50.0, 50.0, (n, 2)),
                                 rng.uniform(-math.pi, math.pi, n)])
        repeats = 5 if quick else (25 if n <= 100_000 else 9)
        encoded = encode_pose_array(poses, 'map', 1, 2)
        encode_ns = best_seconds(lambda: encode_pose_array(poses, 'map', 1, 2), repeats) / n * 1e9
        decode_ns = best_seconds(lambda: decode_pose_array(encoded), repeats) / n * 1e9
        note = ''
        if n <= BASELINE_MAX_N:
            base_repeats = 2 if quick else (3 if n >= 100_000 else 7)
            base_seconds = best_seconds(lambda: baseline(poses, 'map', 1, 2), base_repeats)
            baseline_ns[n] = base_seconds / n * 1e9
            base = baseline_ns[n]
        else:
            base = baseline_ns[BASELINE_MAX_N]
            note = f'  (baseline measured at N={BASELINE_MAX_N})'
        print(f'{n:>9} {encode_ns:>15.1f} {decode_ns:>15.1f} {base:>17.0f} '
              f'{base / encode_ns:>15.0f}x{note}')


if __name__ == '__main__':
    main()
