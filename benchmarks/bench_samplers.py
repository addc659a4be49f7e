#!/usr/bin/env python3
"""
Benchmark the vectorised samplers against the normal-draw floor, a Python loop and C++.

Measures ns per particle of ``sample_motion_model_odometry`` (Table 5.6),
``sample_motion_model_velocity`` (Table 5.3) and ``sample_motion_model_omni`` (Nav2's
omnidirectional model), float64 and ``fast_trig`` (float32
trigonometry), with their noise drawn inline (one core does everything) and with the noise
drawn ahead (``prepared_noise``: what the main thread still does when the engine's
NoisePrefetcher draws on a second core). Baselines measured in the same run:

* the floor: drawing the three normal numbers per particle alone, exactly as the sampler
  draws them (``draw_sampler_noise`` into a preallocated buffer), timed in the same
  interleaved rounds as the samplers;
* a straightforward whole-array numpy version (``np.cos``/``np.sin``, fresh temporaries);
* a per-particle Python loop of the same table (``random.gauss``, ``math``);
* the AMCL-like per-particle C++ loops (``cpp_baseline.py``; for omni the Nav2-like
  ``OmniMotionModel`` loop), if g++ is available.

Also checks that float32 trigonometry changes the cloud by far less than its statistical
error. Single thread; best of interleaved rounds. Usage:
``python benchmarks/bench_samplers.py [--quick] [--sizes 1000 10000 100000 1000000]``.
"""

import math
import random
import sys
from typing import Dict, List, Sequence, Tuple

import _common  # noqa: F401  (environment and sys.path first)
from _common import Figure, interleaved_best, run_sizes_main  # noqa: I100
import cpp_baseline
import numpy as np

from motion_model_ros import (draw_sampler_noise, sample_motion_model_odometry,  # noqa: I100
                              sample_motion_model_velocity)
from motion_model_ros.core._kernels import blocks, unit_steps
from motion_model_ros.core.omni_model import sample_motion_model_omni

SECTION = 'samplers'
ODOMETRY_ALPHAS = (0.2, 0.2, 0.2, 0.2)
VELOCITY_ALPHAS = (0.1, 0.05, 0.05, 0.1, 0.02, 0.02)
OMNI_ALPHAS = (0.2, 0.2, 0.2, 0.2, 0.2)  # as the C++ loop's timing mode
ODOMETRY_CONTROL = np.array([[0.0, 0.0, 0.0], [0.2, 0.05, 0.1]])
VELOCITY_CONTROL = (0.5, 0.3)
DT = 0.1
TARGET_FLOOR = 1.5
TARGET_CPP = 4.0
TARGET_N = 1_000_000
#: The control sweep (issue 18): each sampler under controls from standing still to large
#: turns, N = 10^6 into a preallocated cloud, no finiteness check, dt = DT. Odometry controls
#: are (odom_prev, odom_now) pairs; velocity controls (v m/s, omega rad/s).
ODOMETRY_SWEEP = (
    ('straight, 0.2 m', ((0.0, 0.0, 0.0), (0.2, 0.0, 0.0))),
    ('small turn, 0.2 m and 0.1 rad', ((0.0, 0.0, 0.0), (0.2, 0.05, 0.1))),
    ('large turn, 0.2 m and 1.5 rad', ((0.0, 0.0, 0.0), (0.2, 0.1, 1.5))),
    ('turn in place, 0.5 rad', ((0.0, 0.0, 0.0), (0.0, 0.0, 0.5))),
    ('standing still', ((1.0, 2.0, 0.3), (1.0, 2.0, 0.3))),
)
VELOCITY_SWEEP = (
    ('straight, v=0.5 m/s, omega=0', (0.5, 0.0)),
    ('small turn, v=0.5 m/s, omega=0.3 rad/s', (0.5, 0.3)),
    ('large turn, v=0.5 m/s, omega=2 rad/s', (0.5, 2.0)),
    ('turn in place, v=0, omega=1 rad/s', (0.0, 1.0)),
    ('standing still, v=0, omega=0', (0.0, 0.0)),
)
#: The sweep's floor: one ``Generator.standard_normal`` call (PCG64, float64) for 3 N numbers
#: into a preallocated array; float32 noise (the same call with ``dtype=np.float32``) is
#: measured beside it.
SWEEP_FLOOR = 'one standard_normal call, 3N float64 numbers, PCG64'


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


def straightforward_odometry(particles: np.ndarray, rng: np.random.Generator) -> None:
    """Table 5.6 as one would first write it in numpy: whole arrays, np.cos/np.sin, temporaries."""
    a1, a2, a3, a4 = ODOMETRY_ALPHAS
    (xb, yb, tb), (xb2, yb2, tb2) = ODOMETRY_CONTROL.tolist()
    trans = math.hypot(xb2 - xb, yb2 - yb)
    rot1 = math.atan2(yb2 - yb, xb2 - xb) - tb
    rot2 = tb2 - tb - rot1
    n = particles.shape[0]
    rot1_hat = rot1 - rng.normal(0.0, math.sqrt(a1 * rot1 ** 2 + a2 * trans ** 2), n)
    trans_hat = trans - rng.normal(0.0, math.sqrt(a3 * trans ** 2 + a4 * (rot1 ** 2 + rot2 ** 2)),
                                   n)
    rot2_hat = rot2 - rng.normal(0.0, math.sqrt(a1 * rot2 ** 2 + a2 * trans ** 2), n)
    heading = particles[:, 2] + rot1_hat
    particles[:, 0] += trans_hat * np.cos(heading)
    particles[:, 1] += trans_hat * np.sin(heading)
    particles[:, 2] = (heading + rot2_hat + math.pi) % (2.0 * math.pi) - math.pi


def _rounds(n: int, quick: bool) -> int:
    work = max(1, n // 10_000)
    rounds = int(400 / work) if n < 1_000_000 else 15
    rounds = max(5, min(200, rounds))
    return max(3, rounds // 3) if quick else rounds


def measure_numpy(sizes: Sequence[int], quick: bool) -> Dict[str, Dict[int, float]]:
    """Return ``{variant: {N: best ns per particle}}`` of the numpy code, interleaved rounds."""
    rng = np.random.default_rng(1)
    series: Dict[str, Dict[int, float]] = {}
    for n in sizes:
        start = np.column_stack([rng.uniform(-5.0, 5.0, (n, 2)), rng.uniform(-3.0, 3.0, n)])
        particles = start.copy()
        noise = np.empty(3 * n)
        fresh = rng.standard_normal(3 * n)

        def restore():
            np.copyto(particles, start)

        def restore_noise():
            np.copyto(particles, start)
            np.copyto(noise, fresh)

        functions = {'normal floor': lambda: draw_sampler_noise(rng, 'normal', n, out=noise)}
        setups = {}
        for fast in (False, True):
            label = 'float32' if fast else 'float64'

            def odometry(fast=fast, prepared=False):
                sample_motion_model_odometry(
                    ODOMETRY_CONTROL, particles, ODOMETRY_ALPHAS, rng, out=particles,
                    check_finite=False, fast_trig=fast,
                    prepared_noise=noise if prepared else None)

            def velocity(fast=fast, prepared=False):
                sample_motion_model_velocity(
                    VELOCITY_CONTROL, particles, DT, VELOCITY_ALPHAS, rng, out=particles,
                    check_finite=False, fast_trig=fast,
                    prepared_noise=noise if prepared else None)

            def omni(fast=fast, prepared=False):
                sample_motion_model_omni(
                    ODOMETRY_CONTROL, particles, OMNI_ALPHAS, rng, out=particles,
                    check_finite=False, fast_trig=fast,
                    prepared_noise=noise if prepared else None)

            for model, function in (('odometry', odometry), ('velocity', velocity),
                                    ('omni', omni)):
                functions[f'{model} {label}'] = function
                setups[f'{model} {label}'] = restore
                functions[f'{model} {label} noise drawn ahead'] = (
                    lambda function=function: function(prepared=True))
                setups[f'{model} {label} noise drawn ahead'] = restore_noise
        functions['odometry straightforward numpy'] = lambda: straightforward_odometry(
            particles, rng)
        setups['odometry straightforward numpy'] = restore
        best = interleaved_best(functions, _rounds(n, quick), setups)
        for name, seconds in best.items():
            series.setdefault(name, {})[n] = seconds * 1e9 / n
    return series


def measure_python_loop(sizes: Sequence[int]) -> Dict[str, Dict[int, float]]:
    """Return the per-particle Python loops' ns per particle (best of 3, 2 for N >= 1e5)."""
    rng = random.Random(1)
    series: Dict[str, Dict[int, float]] = {}
    for n in sizes:
        poses = [(0.1 * (i % 7), 0.2 * (i % 5), 0.3 * (i % 11) - 1.5) for i in range(n)]
        best = interleaved_best({'odometry Python loop': lambda: odometry_loop(poses, rng),
                                 'velocity Python loop': lambda: velocity_loop(poses, rng)},
                                2 if n >= 100_000 else 3)
        for name, seconds in best.items():
            series.setdefault(name, {})[n] = seconds * 1e9 / n
    return series


def float32_agreement(n: int = 1_000_000, updates: int = 10) -> Dict[str, float]:
    """
    Compare ``fast_trig`` with float64 on the same noise, against the statistical error.

    Both clouds start equal and take ``updates`` odometry and velocity updates from the same
    seed. Returns the largest position difference relative to the distance driven, and the
    difference of the cloud means in units of their standard error (std / sqrt(N)).
    """
    result = {}
    for model in ('odometry', 'velocity'):
        clouds = []
        for fast in (False, True):
            rng = np.random.default_rng(7)
            particles = np.zeros((n, 3))
            for _ in range(updates):
                if model == 'odometry':
                    sample_motion_model_odometry(ODOMETRY_CONTROL, particles, ODOMETRY_ALPHAS,
                                                 rng, out=particles, fast_trig=fast)
                else:
                    sample_motion_model_velocity(VELOCITY_CONTROL, particles, DT,
                                                 VELOCITY_ALPHAS, rng, out=particles,
                                                 fast_trig=fast)
            clouds.append(particles)
        exact, fast = clouds
        path = np.hypot(*exact[:, :2].T).max()
        error = np.hypot(*(fast[:, :2] - exact[:, :2]).T).max()
        standard_error = exact[:, :2].std(axis=0) / math.sqrt(n)
        mean_shift = np.abs(fast[:, :2].mean(axis=0) - exact[:, :2].mean(axis=0))
        result[f'{model} max position difference / distance'] = error / path
        result[f'{model} mean shift / standard error'] = float(
            np.max(mean_shift / standard_error))
    return result


def measure_sweep(n: int, quick: bool) -> Dict[str, float]:
    """
    Return best s per call of each sweep control and of the floors, interleaved rounds.

    Keys: ``'floor'`` (:data:`SWEEP_FLOOR`), ``'floor float32'`` (the same call drawing
    float32), ``'odometry <control>'`` and ``'velocity <control>'``.
    """
    rng = np.random.default_rng(3)
    start = np.column_stack([rng.uniform(-5.0, 5.0, (n, 2)), rng.uniform(-3.0, 3.0, n)])
    particles = start.copy()
    noise = np.empty(3 * n)
    noise32 = np.empty(3 * n, dtype=np.float32)

    def restore():
        np.copyto(particles, start)

    headings = start[:, 2] + rng.uniform(-0.5, 0.5, n)  # theta + a turn
    lengths = rng.uniform(0.1, 0.3, n)

    def trigonometry():  # the samplers' one heading step per particle, block by block
        for block in blocks(n):
            unit_steps(headings[block], lengths[block])

    functions = {'floor': lambda: rng.standard_normal(out=noise),
                 'floor float32': lambda: rng.standard_normal(dtype=np.float32, out=noise32),
                 'trigonometry': trigonometry}
    setups = {}
    for label, control in ODOMETRY_SWEEP:
        functions[f'odometry {label}'] = lambda control=np.array(control): (
            sample_motion_model_odometry(control, particles, ODOMETRY_ALPHAS, rng,
                                         out=particles, check_finite=False))
        setups[f'odometry {label}'] = restore
    for label, control in VELOCITY_SWEEP:
        functions[f'velocity {label}'] = lambda control=control: (
            sample_motion_model_velocity(control, particles, DT, VELOCITY_ALPHAS, rng,
                                         out=particles, check_finite=False))
        setups[f'velocity {label}'] = restore
    return interleaved_best(functions, 5 if quick else 15, setups)


def sweep_figures(n: int, quick: bool) -> List[Figure]:
    """Return the control sweep's figures: each control against the one-call floor."""
    best = measure_sweep(n, quick)
    at = f'N={n:.0e}'.replace('e+0', 'e')
    floor = best['floor'] * 1e9 / n
    figures = [Figure(SECTION, f'sweep floor: 3 normal draws / particle, {at}', floor,
                      'ns/particle', note=SWEEP_FLOOR),
               Figure(SECTION, f'sweep floor drawn as float32, {at}',
                      best['floor float32'] * 1e9 / n, 'ns/particle', baseline='floor',
                      baseline_value=floor, ratio_label='x floor',
                      ratio=best['floor float32'] / best['floor'],
                      note='PCG64 standard_normal(dtype=float32); not used by the samplers')]
    trigonometry = best['trigonometry'] * 1e9 / n
    bound = floor + trigonometry
    figures.append(Figure(
        SECTION, f'sweep bound: floor + one float64 heading step per particle, {at}', bound,
        'ns/particle', baseline='sweep floor', baseline_value=floor, ratio_label='x floor',
        ratio=bound / floor, note=f'_kernels.unit_steps (length exp(i h)) of N headings in '
        f'[-3.5, 3.5), in blocks: {trigonometry:.1f} ns{_common._cpu_details()}; every '
        f'sampler takes one per particle'))
    for model, sweep in (('odometry', ODOMETRY_SWEEP), ('velocity', VELOCITY_SWEEP)):
        for label, control in sweep:
            value = best[f'{model} {label}'] * 1e9 / n
            figures.append(Figure(
                SECTION, f'{model} sweep, {label}, {at}, float64', value, 'ns/particle',
                baseline='sweep floor', baseline_value=floor, ratio_label='x floor',
                ratio=value / floor, target=f'<= {TARGET_FLOOR} x floor',
                met=value <= TARGET_FLOOR * floor,
                note=(f'u_t={np.asarray(control).tolist()}' +
                      (f', dt={DT} s' if model == 'velocity' else '') +
                      f'; {value / bound:.2f} x the floor + heading step bound')))
    return figures


def run(quick: bool = False, sizes: Sequence[int] = (1_000, 10_000, 100_000, 1_000_000)
        ) -> Tuple[List[Figure], Dict[str, Dict[int, float]]]:
    """Measure everything; return the table's figures and the series for the plot."""
    series = measure_numpy(sizes, quick)
    loop_sizes = [n for n in sizes if n <= (10_000 if quick else 100_000)]
    series.update(measure_python_loop(loop_sizes))
    cpp = cpp_baseline.run(sizes, repeats=3 if quick else 7)
    for name, by_size in cpp.items():
        series[f'C++ {name}'] = by_size
    agreement = float32_agreement(200_000 if quick else 1_000_000)

    figures: List[Figure] = []
    n = max(sizes) if TARGET_N not in sizes else TARGET_N
    at = f'N={n:.0e}'.replace('e+0', 'e')
    floor = series['normal floor'][n]
    figures.append(Figure(SECTION, f'floor: 3 normal draws / particle, {at}', floor,
                          'ns/particle', note='numpy PCG64, draw_sampler_noise'))
    loop_n = max(loop_sizes, default=None)  # none with --sizes 1000000 alone
    for model in ('odometry', 'velocity'):
        cpp_key = f'C++ {model}_polar'
        for label in ('float64', 'float32'):
            value = series[f'{model} {label}'][n]
            figures.append(Figure(
                SECTION, f'{model} {label}, {at}, one core', value, 'ns/particle',
                baseline='floor', baseline_value=floor, ratio_label='x floor',
                ratio=value / floor, target=f'<= {TARGET_FLOOR} x floor',
                met=value <= TARGET_FLOOR * floor))
            if cpp_key in series and n in series[cpp_key]:
                base = series[cpp_key][n]
                target = f'>= {TARGET_CPP:g}x faster' if model == 'odometry' else ''
                figures.append(Figure(
                    SECTION, f'{model} {label} vs C++ loop, {at}', value, 'ns/particle',
                    baseline='C++ AMCL-like loop' if model == 'odometry' else
                    'C++ Table 5.3 loop', baseline_value=base, ratio_label='x faster',
                    ratio=base / value, target=target,
                    met=base / value >= TARGET_CPP if target else None))
        value = series[f'{model} float64'][n]
        if loop_n is not None:
            base = series[f'{model} Python loop'][loop_n]
            figures.append(Figure(
                SECTION, f'{model} float64 vs Python loop', value, 'ns/particle',
                baseline=f'per-particle Python loop (N={loop_n})', baseline_value=base,
                ratio_label='x faster', ratio=base / value))
        for label in ('float64', 'float32'):
            value = series[f'{model} {label} noise drawn ahead'][n]
            figures.append(Figure(
                SECTION, f'{model} {label}, noise drawn ahead (main thread), {at}', value,
                'ns/particle', baseline='floor', baseline_value=floor,
                ratio_label='x floor', ratio=value / floor,
                note='the NoisePrefetcher draws on another core'))
    for label in ('float64', 'float32'):
        value = series[f'omni {label}'][n]
        figures.append(Figure(
            SECTION, f'omni {label}, {at}, one core', value, 'ns/particle', baseline='floor',
            baseline_value=floor, ratio_label='x floor', ratio=value / floor))
        if 'C++ omni_polar' in series and n in series['C++ omni_polar']:
            base = series['C++ omni_polar'][n]
            figures.append(Figure(
                SECTION, f'omni {label} vs C++ loop, {at}', value, 'ns/particle',
                baseline='C++ Nav2-like omni loop', baseline_value=base,
                ratio_label='x faster', ratio=base / value, target='faster',
                met=base > value))
        value = series[f'omni {label} noise drawn ahead'][n]
        figures.append(Figure(
            SECTION, f'omni {label}, noise drawn ahead (main thread), {at}', value,
            'ns/particle', baseline='floor', baseline_value=floor, ratio_label='x floor',
            ratio=value / floor, note='the NoisePrefetcher draws on another core'))
    value = series['odometry straightforward numpy'][n]
    figures.append(Figure(
        SECTION, f'straightforward numpy odometry, {at}', value, 'ns/particle',
        baseline='floor', baseline_value=floor, ratio_label='x floor', ratio=value / floor))
    if 'C++ noise_polar' in series:
        figures.append(Figure(
            SECTION, f'C++: 3 polar Box-Muller draws / particle, {at}',
            series['C++ noise_polar'][n], 'ns/particle', note='drand48, as pf_ran_gaussian'))
    for name, value in agreement.items():
        figures.append(Figure(SECTION, f'float32 vs float64: {name}', value, '',
                              target='<< 1' if 'standard error' in name else '',
                              met=value < 0.1 if 'standard error' in name else None))
    figures.extend(sweep_figures(n, quick))
    return figures, series


def main(argv=None) -> int:
    """Run the benchmark and print the table."""
    return run_sizes_main(run, __doc__.splitlines()[1], 'ns per particle', argv)


if __name__ == '__main__':
    sys.exit(main())
