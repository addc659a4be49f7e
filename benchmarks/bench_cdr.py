#!/usr/bin/env python3
"""
Benchmark cloud publication: CDR-encode a particle cloud from numpy vs. Python message objects.

Measures ns per pose of ``motion_model_ros.ros.cdr.encode_pose_array`` (float64, and
``fast_trig``: float32 quaternion trigonometry) and of the baseline: a geometry_msgs/PoseArray
built from Python message objects and serialised with ``rclpy.serialization
.serialize_message``. The encoder's steady state in a node rewrites the previous (dropped)
message in place; ``result kept`` holds every result, so each call fills fresh memory. Checks
that the encoding equals ``serialize_message`` outside the alignment padding, and measures
floors in the same run: the yaw quaternions alone (``core._kernels.unit_vectors`` of yaw/2,
and libm's ``sin`` and ``cos`` of yaw/2 for comparison), and writing 56 bytes a pose once,
into fresh memory (page faults) and into a reused buffer. Nothing is published and
rclpy.init is never called, but the environment is pinned to localhost DDS.

Usage: ``python benchmarks/bench_cdr.py [--quick]``.
"""

import math
import sys
from typing import Dict, List, Sequence, Tuple

import _common  # noqa: F401  (environment and sys.path first)
from _common import best_seconds, Figure, interleaved_best, run_sizes_main  # noqa: I100
import numpy as np

from motion_model_ros.ros import cdr  # noqa: I100
from motion_model_ros.ros.cdr import decode_pose_array, encode_pose_array

SECTION = 'cloud CDR'
TARGET_NS = 5.0
TARGET_SPEEDUP = 500.0


def baseline(poses: np.ndarray, frame_id: str, sec: int, nanosec: int,
             quaternions=None) -> bytes:
    """
    Build a PoseArray from Python message objects and serialise it, as a naive node would.

    ``quaternions``: optional ``(qz, qw)`` arrays to use instead of ``math.sin``/``math.cos``.
    """
    from geometry_msgs.msg import Pose, PoseArray
    from rclpy.serialization import serialize_message
    message = PoseArray()
    message.header.frame_id = frame_id
    message.header.stamp.sec = sec
    message.header.stamp.nanosec = nanosec
    out = []
    for index, (x, y, theta) in enumerate(poses.tolist()):
        pose = Pose()
        pose.position.x = x
        pose.position.y = y
        if quaternions is None:
            pose.orientation.z = math.sin(theta / 2.0)
            pose.orientation.w = math.cos(theta / 2.0)
        else:
            pose.orientation.z = float(quaternions[0][index])
            pose.orientation.w = float(quaternions[1][index])
        out.append(pose)
    message.poses = out
    return serialize_message(message)


def identical_outside_padding(poses: np.ndarray) -> bool:
    """
    Whether our bytes equal ``serialize_message``'s except in the alignment padding.

    The same message content: the reference's quaternions are :func:`cdr.yaw_quaternions`'s.
    """
    ours = np.frombuffer(encode_pose_array(poses, 'map', 1, 2), np.uint8)
    theirs = np.frombuffer(baseline(poses, 'map', 1, 2, cdr.yaw_quaternions(poses[:, 2])),
                           np.uint8)
    if ours.shape != theirs.shape:
        return False
    count_offset, poses_offset, _ = cdr.pose_array_layout(3, len(poses))
    mask = np.ones(ours.shape, bool)
    mask[4 + 12 + 3 + 1:count_offset] = False
    mask[count_offset + 4:poses_offset] = False
    return bool(np.array_equal(ours[mask], theirs[mask]))


def random_poses(n: int, seed: int = 0) -> np.ndarray:
    """Return ``n`` poses: x, y uniform in [-50, 50) m, yaw in [-pi, pi)."""
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(-50.0, 50.0, (n, 2)), rng.uniform(-math.pi, math.pi, n)])


def measure(sizes: Sequence[int], quick: bool, baseline_max: int
            ) -> Dict[str, Dict[int, float]]:
    """Return ``{variant: {N: best ns per pose}}``."""
    series: Dict[str, Dict[int, float]] = {}
    source = np.zeros(56 * max(sizes) + 64, np.uint8)
    for n in sizes:
        poses = random_poses(n)
        encoded = encode_pose_array(poses, 'map', 1, 2)
        half = np.empty(n)
        trig = np.empty(n)
        quaternion = np.empty((2, n))
        work = np.empty((2, n))
        size = len(encoded)
        reused = np.empty(size, np.uint8)
        held = [None]

        def libm_trig():
            np.multiply(poses[:, 2], 0.5, out=half)
            np.sin(half, out=trig)
            np.cos(half, out=trig)

        def fresh_message():
            message, view = cdr._new_message(size)
            cdr._advise_huge_pages(view)  # as the encoder does, before the first touch
            view[:] = source[:size]
            del view

        def encode_kept():  # the previous result is still held: never reused
            held[0] = encode_pose_array(poses, 'map', 1, 2)

        rounds = (5 if quick else 15) if n >= 1_000_000 else (9 if quick else 41)
        best = interleaved_best({
            'encode float64': lambda: encode_pose_array(poses, 'map', 1, 2),
            'encode fast_trig': lambda: encode_pose_array(poses, 'map', 1, 2, fast_trig=True),
            'decode': lambda: decode_pose_array(encoded),
            'floor: yaw quaternions (float64 table kernel)': lambda: cdr._yaw_quaternions_into(
                poses[:, 2], quaternion[0], quaternion[1], False, work),
            'libm sin+cos of yaw/2 (for comparison)': libm_trig,
            'floor: fresh bytes, written once': fresh_message,
            'floor: reused bytes, written once': lambda: np.copyto(reused, source[:size]),
        }, rounds)
        # Not interleaved: a kept result would also stop the others from reusing theirs.
        best['encode float64, result kept'] = best_seconds(encode_kept, rounds)
        held[0] = None
        for name, seconds in best.items():
            series.setdefault(name, {})[n] = seconds * 1e9 / n
        if n <= baseline_max:
            seconds = best_seconds(lambda: baseline(poses, 'map', 1, 2),
                                   1 if n >= 100_000 else (2 if quick else 3))
            series.setdefault('Python message objects + serialize_message', {})[n] = (
                seconds * 1e9 / n)
    return series


def run(quick: bool = False, sizes: Sequence[int] = (1_000, 10_000, 100_000, 1_000_000)
        ) -> Tuple[List[Figure], Dict[str, Dict[int, float]]]:
    """Measure everything; return the table's figures and the series for the plot."""
    baseline_max = 100_000
    series = measure(sizes, quick, baseline_max)
    figures: List[Figure] = []
    identical = identical_outside_padding(random_poses(1000, 3))
    base_key = 'Python message objects + serialize_message'
    for n in [n for n in sizes if n >= 100_000]:
        at = f'N={n:.0e}'.replace('e+0', 'e')
        base_n = max(m for m in series[base_key] if m <= n)
        base = series[base_key][base_n]
        base_label = 'Python message objects' + ('' if base_n == n else f' (N={base_n:.0e})')
        for variant in ('encode float64', 'encode fast_trig'):
            value = series[variant][n]
            figures.append(Figure(
                SECTION, f'{variant}, {at}', value, 'ns/pose',
                baseline=base_label.replace('e+0', 'e'), baseline_value=base,
                ratio_label='x faster', ratio=base / value,
                target=f'<= {TARGET_NS:g} ns/pose, >= {TARGET_SPEEDUP:g}x',
                met=value <= TARGET_NS and base / value >= TARGET_SPEEDUP))
        for floor in ('encode float64, result kept',
                      'floor: yaw quaternions (float64 table kernel)',
                      'libm sin+cos of yaw/2 (for comparison)',
                      'floor: fresh bytes, written once', 'floor: reused bytes, written once'):
            figures.append(Figure(SECTION, f'{floor}, {at}', series[floor][n], 'ns/pose'))
        figures.append(Figure(SECTION, f'decode (test subscribers), {at}',
                              series['decode'][n], 'ns/pose'))
    figures.append(Figure(SECTION, 'bytes equal serialize_message outside padding (N=1000)',
                          float(identical), '', target='1 (identical)', met=identical))
    return figures, series


def main(argv=None) -> int:
    """Run the benchmark and print the table."""
    return run_sizes_main(run, __doc__.splitlines()[1], 'ns per pose', argv)


if __name__ == '__main__':
    sys.exit(main())
