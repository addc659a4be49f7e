#!/usr/bin/env python3
"""
Benchmark the vectorised samplers against a per-particle Python loop and the noise floor.

Prints ns per particle of ``sample_motion_model_odometry`` (Table 5.6) and
``sample_motion_model_velocity`` (Table 5.3) at N = 10^4, 10^5, 10^6, in float64 and with
float32 trigonometry (``fast_trig``), next to two baselines measured in the same run:

* the floor: drawing the sampler's three normal numbers per particle alone
  (``Generator.standard_normal`` into a preallocated buffer);
* a per-particle Python loop of the same table (``random.gauss``, ``math``), timed at
  N = 10^4 (it is linear in N: 10^6 particles would take seconds).

Single process, single thread; best of several repeats. Usage:
``python benchmarks/bench_samplers.py [--repeats 7] [--sizes 10000 100000 1000000]``.
"""

import argparse
import math
import os
import random
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), '..'))

from motion_model_ros import (sample_motion_model_odometry,  # noqa: E402
                              sample_motion_model_velocity)

ODOMETRY_ALPHAS = (0.2, 0.2, 0.2, 0.2)
VELOCITY_ALPHAS = (0.1, 0.05, 0.05, 0.1, 0.02, 0.02)
ODOMETRY_CONTROL = np.array([[0.0, 0.0, 0.0], [0.2, 0.05, 0.1]])
VELOCITY_CONTROL = (0.5, 0.3)
DT = 0.1


def best_seconds(function, repeats: int) -> float:
    """Return the fastest of ``repeats`` calls of ``function`` (seconds), after a warm-up."""
    function()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return min(times)


def odometry_loop(poses: list, rng: random.Random) -> list:
    """Table 5.6, one particle at a time (the baseline; book-literal with AMCL's refinements)."""
    a1, a2, a3, a4 = ODOMETRY_ALPHAS
    (xb, yb, tb), (xb2, yb2, tb2) = ODOMETRY_CONTROL.tolist()
    trans = math.hypot(xb2 - xb, yb2 - yb)
    rot1 = math.atan2(yb2 - yb, xb2 - xb) - tb if trans >= 0.01 else 0.0
    rot2 = tb2 - tb - rot1
    rot1_n = min(abs(rot1), math.pi - abs(rot1))
    rot2_n = min(abs(rot2), math.pi - abs(rot2))
    out = []
    for x, y, theta in poses:
        r1 = rot1 - rng.gauss(0.0, math.sqrt(a1 * rot1_n ** 2 + a2 * trans ** 2))
        tr = trans - rng.gauss(0.0, math.sqrt(a3 * trans ** 2 + a4 * (rot1_n ** 2 + rot2_n ** 2)))
        r2 = rot2 - rng.gauss(0.0, math.sqrt(a1 * rot2_n ** 2 + a2 * trans ** 2))
        heading = theta + r1
        final = theta + r1 + r2
        out.append((x + tr * math.cos(heading), y + tr * math.sin(heading),
                    (final + math.pi) % (2.0 * math.pi) - math.pi))
    return out


def velocity_loop(poses: list, rng: random.Random) -> list:
    """Table 5.3, one particle at a time (the baseline)."""
    a1, a2, a3, a4, a5, a6 = VELOCITY_ALPHAS
    v, w = VELOCITY_CONTROL
    sd_v = math.sqrt(a1 * v * v + a2 * w * w)
    sd_w = math.sqrt(a3 * v * v + a4 * w * w)
    sd_g = math.sqrt(a5 * v * v + a6 * w * w)
    out = []
    for x, y, theta in poses:
        v_hat = v + rng.gauss(0.0, sd_v)
        w_hat = w + rng.gauss(0.0, sd_w)
        g_hat = rng.gauss(0.0, sd_g)
        if abs(w_hat) > 1e-9:
            r = v_hat / w_hat
            x2 = x - r * math.sin(theta) + r * math.sin(theta + w_hat * DT)
            y2 = y + r * math.cos(theta) - r * math.cos(theta + w_hat * DT)
        else:
            x2 = x + v_hat * DT * math.cos(theta)
            y2 = y + v_hat * DT * math.sin(theta)
        final = theta + w_hat * DT + g_hat * DT
        out.append((x2, y2, (final + math.pi) % (2.0 * math.pi) - math.pi))
    return out


def main(argv=None) -> int:
    """Run the benchmark and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--repeats', type=int, default=7)
    parser.add_argument('--sizes', type=int, nargs='+', default=[10_000, 100_000, 1_000_000])
    parser.add_argument('--loop-size', type=int, default=10_000)
    args = parser.parse_args(argv)

    rng = np.random.default_rng(1)
    loop_rng = random.Random(1)
    loop_poses = [(0.0, 0.0, 0.0)] * args.loop_size
    loop_ns = {
        'odometry': best_seconds(lambda: odometry_loop(loop_poses, loop_rng), 3)
        * 1e9 / args.loop_size,
        'velocity': best_seconds(lambda: velocity_loop(loop_poses, loop_rng), 3)
        * 1e9 / args.loop_size,
    }
    print(f'numpy {np.__version__}, Python {sys.version.split()[0]}, one thread; '
          f'Python loop timed at N = {args.loop_size}')
    header = (f'{"sampler":<10} {"N":>9} {"trig":>7} {"ns/particle":>12} {"floor ns":>9} '
              f'{"x floor":>8} {"loop ns":>9} {"x faster":>9}')
    print(header)
    print('-' * len(header))
    for n in args.sizes:
        particles = rng.standard_normal((n, 3))
        floor_buffer = np.empty((3, n))
        floor = best_seconds(lambda: rng.standard_normal(out=floor_buffer), args.repeats)
        floor_ns = floor * 1e9 / n
        for name in ('odometry', 'velocity'):
            for fast in (False, True):
                if name == 'odometry':
                    def run():
                        sample_motion_model_odometry(
                            ODOMETRY_CONTROL, particles, ODOMETRY_ALPHAS, rng, out=particles,
                            check_finite=False, fast_trig=fast)
                else:
                    def run():
                        sample_motion_model_velocity(
                            VELOCITY_CONTROL, particles, DT, VELOCITY_ALPHAS, rng,
                            out=particles, check_finite=False, fast_trig=fast)
                ns = best_seconds(run, args.repeats) * 1e9 / n
                print(f'{name:<10} {n:>9} {"float32" if fast else "float64":>7} {ns:>12.1f} '
                      f'{floor_ns:>9.1f} {ns / floor_ns:>8.2f} {loop_ns[name]:>9.0f} '
                      f'{loop_ns[name] / ns:>9.0f}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
