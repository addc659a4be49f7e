#!/usr/bin/env python3
"""
Measure how fast the MRCLAM robots drive each command: the figures behind velocity.turn_slowdown.

For each robot of ``../shared/data`` (or ``--data``) and each half of its log, every command
whose speed stays in its bin for 0.3 s (every seventh, apart in time) is compared with the
Vicon's speed over the same 0.3 s, ``--latency`` later (the command latency the calibration
finds, 0.16-0.18 s): the median command, the median executed speed and their ratio, with the
median turn rate commanded. It also counts, for the held-out half of the README's
evaluation, the intervals of the still kind with a zero command (the robot at rest) and with
a slow one.

Usage (from the repository)::

    PYTHONPATH=$PWD python3 scripts/measure_turn_slowdown.py [--data DIR] [--latency 0.17]
"""

import argparse
import os
from pathlib import Path
import sys

import numpy as np

from motion_model_ros import calibration as cal
from motion_model_ros.calibration import judge as ev
from motion_model_ros.calibration.logs import read_mrclam

#: Speed bins of the commands (m/s): slow, the straight 0.067 and the turning 0.086 commands.
BINS = ((0.005, 0.015), (0.025, 0.035), (0.035, 0.05), (0.05, 0.066), (0.066, 0.0675),
        (0.08, 0.09))
#: Seconds a command must be held to be measured.
WINDOW = 0.3


def executed_speeds(commands: cal.VelocityStream, reference: cal.PoseStream, low: float,
                    high: float, latency: float, mask: np.ndarray) -> tuple:
    """Return the commanded and executed speeds and commanded turn rates of held commands."""
    v, w, t = commands.velocities[:, 0], commands.velocities[:, 1], commands.stamps
    stamps, poses = reference.stamps, reference.poses
    inside = (v >= low) & (v < high)
    start = np.flatnonzero(mask & inside)[::7]  # every 7th: apart in time
    end = np.searchsorted(t, t[start] + WINDOW)
    start, end = start[end < v.size], end[end < v.size]
    # the speed stays in the bin from start to end: as many in the bin as samples
    counts = np.concatenate([[0], np.cumsum(inside)])
    held = counts[end] - counts[start] == end - start
    first = np.searchsorted(stamps, t[start] + latency)
    last = np.searchsorted(stamps, t[start] + latency + WINDOW)
    keep = held & (last - first >= 3)
    start, end, first, last = start[keep], end[keep], first[keep], last[keep] - 1
    executed = (np.hypot(*(poses[last, :2] - poses[first, :2]).T)
                / (stamps[last] - stamps[first]))
    sums = np.concatenate([[0.0], np.cumsum(v)])
    turns = np.concatenate([[0.0], np.cumsum(np.abs(w))])
    length = end - start
    return ((sums[end] - sums[start]) / length, executed,
            (turns[end] - turns[start]) / length)


def main(argv=None) -> int:
    """Print the table; return the exit status."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    default = Path(os.environ.get('MOTION_MODEL_SHARED_DATA',
                                  Path(__file__).resolve().parents[1].parent / 'shared' / 'data'))
    parser.add_argument('--data', type=Path, default=default, help='the shared data folder')
    parser.add_argument('--latency', type=float, default=0.17, help='command latency (s)')
    parser.add_argument('--no-still', action='store_true',
                        help="skip counting the evaluation's still intervals (a calibration run)")
    args = parser.parse_args(argv)
    print('| robot | command bin (m/s) | half | held commands | median command (m/s) | '
          'median turn rate (rad/s) | median executed (m/s) | ratio |')
    print('|---|---|---|---|---|---|---|---|')
    for robot in (1, 2):
        path = args.data / 'utias_mrclam_dataset6' / f'Robot{robot}_Odometry.dat'
        if not path.is_file():
            print(f'{path} not found', file=sys.stderr)
            return 2
        commands, reference, _ = read_mrclam(path)
        t = commands.stamps
        middle = 0.5 * (max(t[0], reference.stamps[0]) + min(t[-1], reference.stamps[-1]))
        for low, high in BINS:
            for half, mask in (('first', t < middle), ('second', t >= middle)):
                commanded, executed, turning = executed_speeds(commands, reference, low, high,
                                                               args.latency, mask)
                if commanded.size == 0:
                    continue
                ratio = np.median(executed) / np.median(commanded)
                print(f'| {robot} | [{low}, {high}) | {half} | {commanded.size} | '
                      f'{np.median(commanded):.4f} | {np.median(turning):.3f} | '
                      f'{np.median(executed):.4f} | {ratio:.2f} |')
    if not args.no_still:
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        import evaluate_real_logs  # the README's evaluation, with the CLI's defaults
        settings = cal.CalibrationSettings()
        still = ev.JUDGE_KINDS.index('still')
        for robot in (1, 2):
            path = args.data / 'utias_mrclam_dataset6' / f'Robot{robot}_Odometry.dat'
            outcome = evaluate_real_logs.evaluate_mrclam(path, settings)
            kinds, pieces, durations = outcome['kinds'], outcome['pieces'], outcome['durations']
            commanded = np.any((np.abs(pieces) > 0.0) & (durations[..., None] > 0.0),
                               axis=(1, 2))
            is_still = kinds == still
            print(f'robot {robot}: held-out still intervals {np.count_nonzero(is_still)}, of '
                  f'which {np.count_nonzero(is_still & ~commanded)} with a zero command and '
                  f'{np.count_nonzero(is_still & commanded)} with a slow one')
    return 0


if __name__ == '__main__':
    sys.exit(main())
