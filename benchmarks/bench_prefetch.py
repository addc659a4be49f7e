#!/usr/bin/env python3
"""
Benchmark the engine's update latency with and without the noise prefetch thread.

``MotionPredictor`` draws the next update's normal numbers on a worker thread right after each
update (``prefetch_noise``, :class:`~motion_model_ros.core.prefetch.NoisePrefetcher`), so the
next update only does the arithmetic. This times ``handle_odometry`` calls that each trigger
an odometry update (``update_min_d = update_min_a = 0``) at the rate the node would see them,
idle in between as a node is, alternating an engine with the prefetcher and one without, so
both see the same machine load. ROS-free.

Usage: ``python benchmarks/bench_prefetch.py [--quick]``.
"""

import argparse
import sys
import time
from typing import Dict, List, Sequence, Tuple

import _common  # noqa: F401  (environment and sys.path first)
from _common import Figure, median, percentile, print_table  # noqa: I100

from motion_model_ros.engine import MotionPredictor, PredictorConfig  # noqa: I100

SECTION = 'engine update'
CASES = ((100_000, 50.0), (1_000_000, 10.0))


def measure(n: int, rate: float, updates: int) -> Dict[str, List[float]]:
    """Return the latencies (s) of ``updates`` odometry updates per engine, prefetch on/off."""
    engines = {}
    for prefetch in (True, False):
        config = PredictorConfig(num_particles=n, random_seed=1, update_min_d=0.0,
                                 update_min_a=0.0, prefetch_noise=prefetch)
        engine = MotionPredictor(config)
        engine.handle_odometry(0.0, 0.0, 0.0, 0.0)  # anchors the cloud
        engines['prefetch on' if prefetch else 'prefetch off'] = engine
    latencies: Dict[str, List[float]] = {name: [] for name in engines}
    period = 1.0 / rate
    try:
        for k in range(1, updates + 3):
            for name, engine in engines.items():
                start = time.perf_counter()
                outcome = engine.handle_odometry(k * period, 0.02 * k, 0.001 * k, 0.01 * k)
                elapsed = time.perf_counter() - start
                assert outcome.updated
                if k > 2:  # the first updates start the worker and fill the caches
                    latencies[name].append(elapsed)
                time.sleep(max(0.0, period / 2 - elapsed))  # idle, as between messages
    finally:
        for engine in engines.values():
            engine.close()
    return latencies


def run(quick: bool = False, cases: Sequence[Tuple[int, float]] = CASES
        ) -> Tuple[List[Figure], Dict[str, Dict[int, float]]]:
    """Measure both cases; return the table's figures and median latencies (ms) by N."""
    figures: List[Figure] = []
    series: Dict[str, Dict[int, float]] = {}
    for n, rate in cases:
        updates = (15 if quick else 40) if n >= 1_000_000 else (30 if quick else 100)
        latencies = measure(n, rate, updates)
        off = median(latencies['prefetch off']) * 1e3
        on = median(latencies['prefetch on']) * 1e3
        series.setdefault('update latency, prefetch off', {})[n] = off
        series.setdefault('update latency, prefetch on', {})[n] = on
        at = f'N={n:.0e}'.replace('e+0', 'e')
        note = f'{rate:g} Hz, median of {len(latencies["prefetch on"])}'
        p90_on = percentile(latencies['prefetch on'], 0.9) * 1e3
        p90_off = percentile(latencies['prefetch off'], 0.9) * 1e3
        figures.append(Figure(
            SECTION, f'odometry update latency, prefetch on, {at}', on, 'ms',
            baseline='prefetch off', baseline_value=off, ratio_label='x faster',
            ratio=off / on, note=f'{note}, p90 {p90_on:.1f} ms'))
        figures.append(Figure(
            SECTION, f'odometry update latency, prefetch off, {at}', off, 'ms',
            note=f'{note}, p90 {p90_off:.1f} ms'))
    return figures, series


def main(argv=None) -> int:
    """Run the benchmark and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--quick', action='store_true')
    args = parser.parse_args(argv)
    figures, _ = run(args.quick)
    print_table(figures)
    return 0


if __name__ == '__main__':
    sys.exit(main())
