#!/usr/bin/env python3
"""
Benchmark offline bag processing: the node's prediction over the sample bag, without DDS.

Writes the package's sample bag (``motion_model_ros.bags.sample_bag``: the Figure 5.10 loop,
odometry at 50 Hz) into a temporary directory and runs ``motion_model_ros.bags.offline`` over
it, in a child process pinned to one CPU (``os.sched_setaffinity``: the noise prefetch thread
then shares that core) and, for comparison, on all CPUs; then with ``--threads`` 1 and 2
(:mod:`motion_model_ros.engine.blocks`) at N = 1e5 and 1e6, the speed-up of two threads on 2
CPUs against the one-core run (the goal's measure) and against ``--threads 1`` on 2 CPUs, each
beside the normal draws' own two-thread speed-up; beside them the two-thread speed-ups
of the estimate alone, of a cache-resident arithmetic kernel (what the CPUs give two threads
in the same run: other processes on the machine lower it) and of cheap element-wise passes
(bound by the caches and memory the CPUs share), and the speed-up expected from them: the
one-core run's fixed cost serial, its normal draws, its estimates and the rest each at its
measured speed-up. Reports particle-updates per wall second (updates x particles / wall time), the
bag-time speed-up (bag seconds per wall second) and where the time went (engine, cloud and
estimate encoding, the rest: reading and writing bags). If ``motion_model_ros.bags.offline``
is missing, the engine is driven directly with the bag's odometry (rosbags +
``ros.messages.odometry_event``).

Usage: ``python benchmarks/bench_offline.py [--quick] [--threads-only]`` (``--threads-only``:
the ``--threads`` rows alone, with their bounds).
"""

import argparse
from dataclasses import dataclass, field
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from typing import Dict, List, Optional, Tuple

import _common  # noqa: F401  (environment and sys.path first)
from _common import best_seconds, Figure, print_table, REPO_ROOT  # noqa: I100

SECTION = 'offline bag'
TARGET = 1e8  # particle-updates per wall second on one core
TARGET_SPEEDUP = 1.8  # 2 cores against one (issue 18), N >= 1e5
#: seconds of the sample bag for the thread rows, (quick, full): N = 1e6 takes ~0.1 s per
#: update on one thread; one core, 1 and 2 threads alternate (ALTERNATIONS), best wall time each
THREAD_BAG = {100_000: (10.0, 20.0), 1_000_000: (2.0, 3.0)}
#: runs of each thread count, (quick, full): the load of a shared machine changes within
#: seconds, the best of several alternating runs is the one least disturbed
ALTERNATIONS = (2, 3)
#: particles of the run that measures the per-update cost that does not grow with N
FIXED_COST_PARTICLES = 1000


@dataclass(frozen=True)
class Case:
    """One offline configuration."""

    label: str
    particles: int
    parameters: Dict[str, object] = field(default_factory=dict)
    one_core: bool = True
    write: bool = True  # write the output bag (else only iterate the clouds)
    target: bool = False
    threads: int = 1  # run_offline(threads=...), the CLI's --threads


CASES = (
    Case('default gates, full clouds written', 100_000),
    Case('every odom message an update, 1000 poses per cloud', 100_000,
         {'update_min_d': 0.0, 'update_min_a': 0.0, 'max_published_poses': 1000},
         target=True),
    Case('every odom message an update, 1000 poses per cloud, all CPUs', 100_000,
         {'update_min_d': 0.0, 'update_min_a': 0.0, 'max_published_poses': 1000},
         one_core=False),
)


def child_main(args: argparse.Namespace) -> int:
    """Run one case in this (possibly pinned) process; write its figures as JSON."""
    if args.cpu is not None:
        os.sched_setaffinity(0, {args.cpu})
    parameters = json.loads(args.parameters)
    parameters['num_particles'] = args.particles
    parameters.setdefault('random_seed', 1)
    result: Dict[str, object] = {}
    try:
        from motion_model_ros.bags import offline
    except ImportError:
        offline = None
    started = time.monotonic()
    if offline is not None and args.write:
        stats = offline.run_offline(args.bag, args.out, parameters, overwrite=True,
                                    threads=args.threads)
        result.update(_stats(stats), mode='motion_model_ros.bags.offline.run_offline')
    elif offline is not None:
        predictor = offline.OfflinePredictor(args.bag, parameters)
        try:
            for _ in predictor.clouds():
                pass
        finally:
            predictor.close()
        predictor.stats.wall_time = time.monotonic() - started
        result.update(_stats(predictor.stats), mode='OfflinePredictor.clouds')
    else:
        result.update(_engine_only(args.bag, parameters), mode='engine over the bag odometry')
    result['cpus'] = sorted(os.sched_getaffinity(0))
    with open(args.json, 'w') as out:
        json.dump(result, out)
    return 0


def _stats(stats) -> Dict[str, float]:
    return {'updates': stats.updates, 'particles': stats.particles, 'clouds': stats.clouds,
            'wall': stats.wall_time, 'engine': stats.engine_time,
            'encode': stats.encode_time, 'bag_time': stats.bag_time,
            'messages': stats.messages}


def _engine_only(bag: str, parameters: Dict[str, object]) -> Dict[str, float]:
    """Fallback without the offline module: feed the bag's odometry to the engine."""
    from rosbags.highlevel import AnyReader
    from motion_model_ros import params
    from motion_model_ros.ros.messages import odometry_event
    from motion_model_ros.engine import MotionPredictor
    from pathlib import Path
    config = params.config_from_parameters({
        spec.name: parameters.get(spec.name, spec.default) for spec in params.PARAMETERS})
    engine = MotionPredictor(config)
    started = time.monotonic()
    engine_time = 0.0
    first = last = None
    messages = 0
    with AnyReader([Path(bag)]) as reader:
        connections = [c for c in reader.connections if c.topic == '/odom']
        for connection, timestamp, raw in reader.messages(connections=connections):
            msg = reader.deserialize(raw, connection.msgtype)
            event = odometry_event(msg)
            tic = time.perf_counter()
            engine.handle_odometry(*event)
            engine_time += time.perf_counter() - tic
            first = timestamp if first is None else first
            last = timestamp
            messages += 1
    engine.close()
    return {'updates': engine.update_count, 'particles': config.num_particles, 'clouds': 0,
            'wall': time.monotonic() - started, 'engine': engine_time, 'encode': 0.0,
            'bag_time': (last - first) / 1e9 if first is not None else 0.0,
            'messages': messages}


def run_case(case: Case, bag: str, directory: str) -> Dict[str, float]:
    """Run ``case`` in a child process; return its JSON figures."""
    out_json = os.path.join(directory, 'result.json')
    arguments = [sys.executable, os.path.abspath(__file__), '--child', '--bag', bag,
                 '--out', os.path.join(directory, 'out_bag'), '--json', out_json,
                 '--particles', str(case.particles),
                 '--parameters', json.dumps(case.parameters)]
    if case.one_core:
        arguments += ['--cpu', str(min(os.sched_getaffinity(0)))]
    if case.write:
        arguments.append('--write')
    arguments += ['--threads', str(case.threads)]
    subprocess.run(arguments, cwd=REPO_ROOT, check=True)
    with open(out_json) as result:
        return json.load(result)


def write_bag(directory: str, duration: Optional[float]) -> Tuple[str, float]:
    """Write the sample bag; return its path and the time it took (s)."""
    from motion_model_ros.bags.sample_bag import write_sample_bag
    path = os.path.join(directory, 'sample_bag')
    started = time.monotonic()
    write_sample_bag(path, duration=duration)
    return path, time.monotonic() - started


def floor_rate(n: int = 100_000, threads: int = 1, repeats: int = 15) -> float:
    """
    Return the particle-updates per second the normal draws alone allow on ``threads``.

    The draws of one sampler call (3 float64 normals per particle, numpy PCG64), split into
    contiguous blocks with a generator each, as the threaded offline mode draws them
    (:class:`~motion_model_ros.engine.blocks.BlockSampler`).
    """
    import numpy as np
    from motion_model_ros import draw_sampler_noise
    from motion_model_ros.engine.blocks import BlockSampler
    sampler = BlockSampler(np.random.SeedSequence(0), threads)
    noise = np.empty((n, 3))  # each block draws into its own (contiguous) rows

    def draw(block, rng):
        draw_sampler_noise(rng, 'normal', block.shape[0], out=block.reshape(-1))
    try:
        return n / best_seconds(lambda: sampler.run(draw, noise), repeats)
    finally:
        sampler.close()


def arithmetic_rate(threads: int, repeats: int = 15) -> float:
    """
    Return the rate of a cache-resident, GIL-free kernel on ``threads`` threads (calls/s).

    ``np.exp`` over 2^16 doubles (0.5 MB, in each core's L2) in calls of ~0.4 ms, 8 calls per
    thread: the CPU time the machine gives that many threads right now, without the GIL or
    memory in the way (a bound for any threaded speed-up in the same run).
    """
    from concurrent.futures import ThreadPoolExecutor
    import numpy as np
    values = np.linspace(-1.0, 1.0, 1 << 16)
    scratch = np.empty((threads, 1 << 16))
    calls = 8

    def work(row: int) -> None:
        for _ in range(calls):
            np.exp(values, out=scratch[row])

    with ThreadPoolExecutor(max_workers=threads) as pool:
        def run() -> None:
            for future in [pool.submit(work, row) for row in range(threads)]:
                future.result()
        return threads * calls / best_seconds(run, repeats)


#: The element-wise passes of :func:`passes_rate`, what the samplers' arithmetic and the
#: estimate consist of (besides the normal draws and the heading table's lookups).
PASSES = ('add', 'multiply', 'floor', 'maximum.reduce', 'add.reduce', 'table take')


def passes_rate(threads: int, repeats: int = 15) -> float:
    """
    Return the rate of cheap element-wise numpy passes on ``threads`` threads (passes/s).

    Each thread runs :data:`PASSES` on its own arrays of 2^16 float64 (as the estimate's runs
    of blocks: with their scratch beyond each core's L2, in the shared L3), 20 rounds: unlike
    :func:`arithmetic_rate` (``np.exp``, compute-bound) these are bound by the caches and
    memory the two CPUs share, as the samplers' arithmetic and the estimate are.
    """
    from concurrent.futures import ThreadPoolExecutor
    import numpy as np
    size, rounds = 1 << 16, 20
    rng = np.random.default_rng(0)
    table = np.exp(1j * np.linspace(-16.0, 16.0, 1 << 15))
    arrays = [dict(a=rng.random(size), b=rng.random(size), out=np.empty(size),
                   index=rng.integers(0, table.size, size),
                   units=np.empty(size, dtype=np.complex128)) for _ in range(threads)]

    def work(row: int) -> None:
        a, b, out, index, units = (arrays[row][key]
                                   for key in ('a', 'b', 'out', 'index', 'units'))
        for _ in range(rounds):
            np.add(a, b, out=out)
            np.multiply(a, b, out=out)
            np.floor(a, out=out)
            np.maximum.reduce(a)
            np.add.reduce(a)
            table.take(index, out=units, mode='wrap')

    with ThreadPoolExecutor(max_workers=threads) as pool:
        def run() -> None:
            for future in [pool.submit(work, row) for row in range(threads)]:
                future.result()
        return threads * rounds * len(PASSES) / best_seconds(run, repeats)


def estimate_seconds(n: int, repeats: int) -> Dict[int, float]:
    """
    Return the best time (s) of one estimate of ``n`` particles on 1 and on 2 threads.

    The estimate is the mean and the covariance; the threads are a
    :class:`~motion_model_ros.engine.blocks.BlockSampler`'s; the two alternate.
    """
    import numpy as np
    from motion_model_ros.core.particles import each_block, ParticleSet
    from motion_model_ros.engine.blocks import BlockSampler
    cloud = ParticleSet.from_gaussian([3.0, 2.0, 0.5], np.diag([0.1, 0.1, 0.05]), n,
                                      np.random.default_rng(0))
    sampler = BlockSampler(np.random.SeedSequence(0), 2)
    visits = {1: each_block, 2: sampler.each_block}
    best = dict.fromkeys(visits, math.inf)
    try:
        for _ in range(repeats):
            for threads, visit in visits.items():
                started = time.perf_counter()
                cloud.covariance(cloud.mean(visit), visit)
                best[threads] = min(best[threads], time.perf_counter() - started)
    finally:
        sampler.close()
    return best


def _rate_figures(case: Case, r: Dict[str, float], bound: float) -> List[Figure]:
    rate = r['updates'] * r['particles'] / r['wall']
    engine_rate = r['updates'] * r['particles'] / r['engine'] if r['engine'] else 0.0
    cores = 'one core' if case.one_core else f'{len(r["cpus"])} CPUs'
    n = f'N={case.particles:.0e}'.replace('e+0', 'e')
    note = (f'{r["updates"]} updates in {r["wall"]:.2f} s over {r["bag_time"]:.1f} s '
            f'of bag: engine {r["engine"]:.2f} s, encoding clouds and estimates '
            f'{r["encode"]:.2f} s; {r["mode"]}')
    return [Figure(
        SECTION, f'{case.label}, {n}, {cores}: particle-updates per wall s', rate,
        'updates/s', baseline='normal-draw bound', baseline_value=bound,
        ratio_label='of the bound', ratio=rate / bound, note=note,
        target=f'>= {TARGET:.0e}/s' if case.target else '',
        met=rate >= TARGET if case.target else None), Figure(
        SECTION, f'{case.label}, {n}, {cores}: bag-time speed-up',
        r['bag_time'] / r['wall'], 'x real time',
        note=f'engine alone {engine_rate:.2e} particle-updates/s')]


def thread_figures(quick: bool, directory: str) -> List[Figure]:
    """
    Return the rows of ``--threads`` at N = 1e5 and 1e6: one core; 1 and 2 threads on 2 CPUs.

    The goal's speed-up is 2 cores against one: the one-core wall time (``--threads 1``
    pinned to one CPU) over the two-thread one (all CPUs), the same bag and seed; it is set
    against its bound, the speed-up of the normal draws alone on two threads. Beside it,
    ``--threads 2`` against ``--threads 1`` on all CPUs, where the one sampler thread already
    has its noise drawn ahead on the second CPU.
    """
    figures: List[Figure] = []
    parameters = {'update_min_d': 0.0, 'update_min_a': 0.0, 'max_published_poses': 1000}
    for n, durations in THREAD_BAG.items():
        os.makedirs(os.path.join(directory, f'threads_{n}'))
        bag, _ = write_bag(os.path.join(directory, f'threads_{n}'),
                           durations[0] if quick else durations[1])
        # the per-update work that does not grow with N (reading, handling, encoding, the
        # estimate's reductions): N = 1000 runs on one thread whatever --threads says
        fixed = run_case(Case('fixed cost', FIXED_COST_PARTICLES, parameters, one_core=False,
                              threads=2), bag, directory)
        fixed_per_update = fixed['wall'] / max(1, fixed['updates'])
        at = f'N={n:.0e}'.replace('e+0', 'e')
        bounds = {k: floor_rate(n, k, 5 if n >= 1_000_000 else 15) for k in (1, 2)}
        arithmetic = {k: arithmetic_rate(k) for k in (1, 2)}  # just before the runs of this N
        passes = {k: passes_rate(k) for k in (1, 2)}
        figures.append(Figure(
            SECTION, f'bound: cache-resident arithmetic (np.exp, 0.5 MB), 2 threads, before {at}',
            arithmetic[2], 'calls/s', baseline='one thread', baseline_value=arithmetic[1],
            ratio_label='x one thread', ratio=arithmetic[2] / arithmetic[1],
            note='GIL-free, no memory traffic: what the 2 CPUs give two threads now'))
        figures.append(Figure(
            SECTION, f'bound: element-wise passes (2^16 float64, L3), 2 threads, before {at}',
            passes[2], 'passes/s', baseline='one thread', baseline_value=passes[1],
            ratio_label='x one thread', ratio=passes[2] / passes[1],
            note=f'{", ".join(PASSES)}: bound by the caches and memory the CPUs share, as the '
            'samplers\' arithmetic and the estimate are'))
        figures.append(Figure(
            SECTION, f'bound: 3 normal draws / particle-update, {at}, 2 threads', bounds[2],
            'updates/s', baseline='one thread', baseline_value=bounds[1],
            ratio_label='x one thread', ratio=bounds[2] / bounds[1],
            note='numpy PCG64, one generator per block (engine.blocks)'))
        estimates = estimate_seconds(n, 10 if n >= 1_000_000 else 100)
        figures.append(Figure(
            SECTION, f'estimate (mean and covariance), {at}: 2 threads vs 1',
            estimates[1] / estimates[2], 'x', baseline='arithmetic on 2 threads',
            baseline_value=arithmetic[2] / arithmetic[1], ratio_label='of the bound',
            ratio=estimates[1] / estimates[2] / (arithmetic[2] / arithmetic[1]),
            note=f'{estimates[1] * 1e3:.2f} ms -> {estimates[2] * 1e3:.2f} ms; the same bits '
            '(engine.blocks.BlockSampler.each_block); its per-block Python overhead holds '
            'the GIL'))
        # 0: the one-core run (--threads 1 pinned to one CPU, the noise prefetch sharing it),
        # the goal's baseline; 1 and 2: --threads 1 and 2 on all CPUs
        best: Dict[int, Tuple[Case, Dict[str, float]]] = {}
        for threads in (0, 1, 2) * ALTERNATIONS[0 if quick else 1]:  # the same load for all
            label = ('one core, --threads 1' if threads == 0 else f'--threads {threads}')
            case = Case(f'{label}, every odom message an update, 1000 poses per cloud', n,
                        parameters, one_core=threads == 0, threads=max(1, threads))
            r = run_case(case, bag, directory)
            if threads not in best or r['wall'] < best[threads][1]['wall']:
                best[threads] = (case, r)
        for threads, (case, r) in best.items():
            figures.extend(_rate_figures(case, r, bounds[max(1, threads)]))
        walls = {threads: r['wall'] for threads, (_, r) in best.items()}
        engines = {threads: r['engine'] for threads, (_, r) in best.items()}
        # Amdahl: the N-independent part F per update stays serial (Python, under the GIL),
        # the rest speeds up as the normal draws do at best
        updates = best[0][1]['updates']
        serial = min(1.0, fixed_per_update * updates / walls[0])
        amdahl = 1.0 / (serial + (1.0 - serial) / (bounds[2] / bounds[1]))
        figures.append(Figure(
            SECTION, f'bound: 2 cores vs one with the fixed per-update cost serial, {at}',
            amdahl, 'x', note=f'fixed cost {fixed_per_update * 1e3:.2f} ms per update (the same '
            f'bag at N={FIXED_COST_PARTICLES}, its start-up and close included), '
            f'{100 * serial:.0f}% of the one-core wall time; the rest at the speed-up of '
            'the normal draws'))
        # the one-core run split into the fixed cost, the normal draws (at the draw bound's
        # one-thread rate), the estimates (at their own one-thread time) and the rest
        # (element-wise passes): each part at its own speed-up measured in this run
        fixed_total = fixed_per_update * updates
        draws = updates * n / bounds[1]
        clouds = best[0][1].get('clouds', updates)
        estimating = clouds * estimates[1]
        rest = max(0.0, walls[0] - fixed_total - draws - estimating)
        expected_wall = (fixed_total + draws / (bounds[2] / bounds[1])
                         + clouds * estimates[2] + rest / (passes[2] / passes[1]))
        figures.append(Figure(
            SECTION, f'expected: 2 cores vs one, each part of the one-core run at its '
            f'measured speed-up, {at}', walls[0] / expected_wall, 'x',
            note=f'one core {walls[0]:.2f} s = fixed {fixed_total:.2f} s (serial) + normal '
            f'draws {draws:.2f} s (x {bounds[2] / bounds[1]:.2f}) + {clouds:.0f} estimates '
            f'{estimating:.2f} s (x {estimates[1] / estimates[2]:.2f}) + the rest {rest:.2f} s '
            f'(x {passes[2] / passes[1]:.2f}, the element-wise passes) -> '
            f'{expected_wall:.2f} s; an estimate from this run\'s parts, not a floor'))
        runs = ALTERNATIONS[0 if quick else 1]
        speedup = walls[0] / walls[2]
        figures.append(Figure(
            SECTION, f'--threads 2 on 2 CPUs vs one core, {at}: wall-time speed-up', speedup,
            'x', baseline='normal draws on 2 threads', baseline_value=bounds[2] / bounds[1],
            ratio_label='of the bound', ratio=speedup / (bounds[2] / bounds[1]),
            target=f'>= {TARGET_SPEEDUP}x', met=speedup >= TARGET_SPEEDUP,
            note=f'wall {walls[0]:.2f} s -> {walls[2]:.2f} s, engine {engines[0]:.2f} s -> '
            f'{engines[2]:.2f} s ({engines[0] / engines[2]:.2f} x), arithmetic '
            f'{arithmetic[2] / arithmetic[1]:.2f} x; the one-core run is --threads 1 pinned to '
            f'one CPU (the noise prefetch shares it); best of {runs} alternating runs each'))
        speedup = walls[1] / walls[2]
        figures.append(Figure(
            SECTION, f'--threads 2 vs --threads 1, both on 2 CPUs, {at}: wall-time speed-up',
            speedup, 'x', baseline='normal draws on 2 threads',
            baseline_value=bounds[2] / bounds[1], ratio_label='of the bound',
            ratio=speedup / (bounds[2] / bounds[1]),
            note=f'wall {walls[1]:.2f} s -> {walls[2]:.2f} s, engine {engines[1]:.2f} s -> '
            f'{engines[2]:.2f} s ({engines[1] / engines[2]:.2f} x); --threads 1 already uses '
            'the second CPU: the noise prefetch draws the next update\'s noise there; '
            f'best of {runs} alternating runs each'))
    return figures


def run(quick: bool = False, threads_only: bool = False
        ) -> Tuple[List[Figure], Dict[str, Dict[str, float]]]:
    """Run every case (or the thread rows alone); return the figures and raw results by label."""
    if threads_only:
        with tempfile.TemporaryDirectory(prefix='motion_model_offline_bench_') as directory:
            return thread_figures(quick, directory), {}
    bound = floor_rate()
    figures: List[Figure] = [Figure(
        SECTION, 'bound: 3 normal draws / particle-update, one core', bound, 'updates/s',
        note='numpy PCG64; the sampler cannot be faster on one core')]
    raw: Dict[str, Dict[str, float]] = {}
    with tempfile.TemporaryDirectory(prefix='motion_model_offline_bench_') as directory:
        bag, _ = write_bag(directory, 15.0 if quick else None)
        for case in CASES:
            r = run_case(case, bag, directory)
            raw[case.label] = r
            figures.extend(_rate_figures(case, r, bound))
        figures.extend(thread_figures(quick, directory))
    return figures, raw


def main(argv=None) -> int:
    """Run the benchmark (or one case, as the child process)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--quick', action='store_true')
    parser.add_argument('--threads-only', action='store_true',
                        help='only the --threads rows (1 and 2 threads, N = 1e5 and 1e6)')
    parser.add_argument('--child', action='store_true', help=argparse.SUPPRESS)
    parser.add_argument('--bag', help=argparse.SUPPRESS)
    parser.add_argument('--out', help=argparse.SUPPRESS)
    parser.add_argument('--json', help=argparse.SUPPRESS)
    parser.add_argument('--particles', type=int, help=argparse.SUPPRESS)
    parser.add_argument('--parameters', default='{}', help=argparse.SUPPRESS)
    parser.add_argument('--cpu', type=int, help=argparse.SUPPRESS)
    parser.add_argument('--write', action='store_true', help=argparse.SUPPRESS)
    parser.add_argument('--threads', type=int, default=1, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        return child_main(args)
    figures, _ = run(args.quick, args.threads_only)
    print_table(figures)
    return 0


if __name__ == '__main__':
    sys.exit(main())
