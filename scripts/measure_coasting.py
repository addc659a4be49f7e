#!/usr/bin/env python3
"""
Measure a first-order response of the executed velocity to the commands on MRCLAM (issue 16).

The robot coasts after a stop command; the hypothesis measured here (not a node option): the
executed velocity follows the command as ``u_e(t_k) = u_e(t_{k-1}) + (1 - exp(-dt_k / tau))
(u_c(t_k) - u_e(t_{k-1}))`` (``tau`` s, per component). The filtered commands replace the raw
ones in :func:`evaluate_real_logs.evaluate_mrclam` (the calibration's defaults on the first half,
its latency estimate included, every interval of the second half judged), for each ``tau``.
The kinds are those of the filtered commands, so the still and mixed counts shrink with ``tau``.

Usage: ``PYTHONPATH=$PWD python3 scripts/measure_coasting.py [--data DIR] [--tau 0 0.1 0.2]``
"""

import argparse
from pathlib import Path
import sys

import numpy as np

import evaluate_real_logs as er  # beside this script (sys.path[0])
from motion_model_ros import calibration as cal
from motion_model_ros.calibration import judge as ev


def first_order(tau: float):
    """Return a command-stream filter with time constant ``tau`` s (0: unchanged)."""
    def apply(commands):
        if tau <= 0.0:
            return commands
        stamps, raw = commands.stamps, commands.velocities
        gain = 1.0 - np.exp(-np.diff(stamps) / tau)
        out = np.empty_like(raw)
        out[0] = raw[0]
        for k in range(1, stamps.shape[0]):  # a recursion over the log's samples
            out[k] = out[k - 1] + gain[k - 1] * (raw[k] - out[k - 1])
        return cal.VelocityStream(stamps, out)
    return apply


def main() -> int:
    """Print one Markdown row per robot and ``tau``."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    parser.add_argument('--data', type=Path, default=Path(__file__).resolve().parents[1].parent
                        / 'shared' / 'data')
    parser.add_argument('--tau', type=float, nargs='+', default=[0.0, 0.1, 0.2, 0.4])
    args = parser.parse_args()
    settings = cal.CalibrationSettings()
    print('| robot | tau (s) | latency (s) | ' + ' | '.join(
        f'{kind} (n): 50/90/99, log-lik.' for kind in ('driving', 'still', 'mixed', 'all'))
        + ' |')
    print('|---' * 7 + '|')
    for robot in (1, 2):
        path = args.data / 'utias_mrclam_dataset6' / f'Robot{robot}_Odometry.dat'
        for tau in args.tau:
            outcome = er.evaluate_mrclam(path, settings, first_order(tau))
            judged = outcome['fitted']['convolved']
            cells = []
            for kind in ('driving', 'still', 'mixed', 'all'):
                count = judged.coverage[kind][0.5][1]
                cover = '/'.join(f'{100 * judged.coverage[kind][lv][0]:.0f}'
                                 for lv in ev.JUDGE_LEVELS)
                cells.append(f'({count}) {cover}, {judged.mean_log_density[kind]:.2f}')
            latency = outcome['result'].corrections.get('time_offset', 0.0)
            print(f'| {robot} | {tau:g} | {latency:.3f} | ' + ' | '.join(cells) + ' |',
                  flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
