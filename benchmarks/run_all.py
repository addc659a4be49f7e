#!/usr/bin/env python3
"""
Run every benchmark of issue 5 and report the figures against their baselines and targets.

One command: ``python benchmarks/run_all.py [--quick]`` (with the repository's virtual
environment, e.g. ``.venv/bin/python`` from ``scripts/test.sh``). Sections, each measured
against its baseline in the same run:

* ``samplers``: odometry and velocity samplers (float64 and ``fast_trig``) vs the normal-draw
  floor, a straightforward numpy version, a per-particle Python loop and the AMCL-like C++
  loop (compiled with g++ into a temporary directory, if g++ exists); and a sweep of controls
  (straight, small and large turns, turning in place, standing still) at N = 1e6 against one
  ``standard_normal`` call for 3N float64 numbers (PCG64) and that floor plus one float64
  heading step (``length exp(i h)``) per particle;
* ``cdr``: PoseArray CDR encoding vs Python message objects + ``serialize_message``;
* ``prefetch``: the engine's update latency with and without the noise prefetch thread;
* ``e2e``: over DDS on localhost, node + odometry driver + raw cloud subscriber processes,
  with Fast DDS's default transports and with ``config/fastdds_single_host.xml`` (large
  shared-memory segments);
* ``node_path`` (issue 18): the node's own path over DDS: small clouds (N = 500 to 5 000 at 50
  and 100 Hz) against a pass-through rclpy floor node run alternately, their CPU per update
  by stage (in-process, ``bench_node_stages``), and overload
  (N = 10^5 at 50 Hz odometry, 10 runs; 1 kHz ``cmd_vel``), p90 / median latency per run;
* ``offline``: ``motion_model_ros.bags.offline`` over the sample bag, on one core; and with
  ``--threads`` 1 and 2 at N = 1e5 and 1e6 (the speed-up against the one-thread run and against
  the normal draws' own speed-up on two threads).

Prints a table (figure, baseline, ratio, target, met or not, 1-minute load average when it
was measured) and writes it as Markdown with the machine's description
(``benchmarks/results.md``) and a log-log plot of cost per update against N
(``docs/images/benchmark_scaling.png``). A ``--quick`` run writes both into a temporary
directory unless ``--output``/``--plot`` say otherwise. Benchmarks are scripts, not tests:
the machine may be shared, so figures are best-of-N (medians for latencies) and come with
the load they were measured under.
"""

import argparse
import dataclasses
import datetime
import json
import os
import sys
import tempfile
import time
from typing import Dict, List

import _common
from _common import Figure, machine_info, markdown_table, print_table, REPO_ROOT  # noqa: I100

SECTIONS = ('samplers', 'cdr', 'prefetch', 'e2e', 'node_path', 'offline')
DEFAULT_OUTPUT = os.path.join(REPO_ROOT, 'benchmarks', 'results.md')
DEFAULT_PLOT = os.path.join(REPO_ROOT, 'docs', 'images', 'benchmark_scaling.png')
LARGE_SHM_PROFILE = os.path.join(REPO_ROOT, 'config', 'fastdds_single_host.xml')


def run_e2e(quick: bool) -> List[Figure]:
    """End-to-end scenarios, with the default DDS transports and with large SHM segments."""
    import bench_e2e
    from bench_e2e import Scenario
    target, large, decimated = bench_e2e.SCENARIOS
    # N=1000: the small-message floor and the base memory; "DDS alone": the transport's
    # share, the same clouds published without a node
    floors = [Scenario(1_000, 50.0), Scenario(100_000, 50.0, dds_only=True),
              Scenario(1_000_000, 10.0, dds_only=True)]
    runs = (
        ('Fast DDS defaults', None, floors + [target, large, decimated]),
        ('config/fastdds_single_host.xml', LARGE_SHM_PROFILE,
         floors + [target, Scenario(100_000, 50.0, fast_trig=True, target_latency=True),
                   large, decimated]),
        # the receiver's page faults: its glibc keeps freed memory (bench_e2e.RECEIVER_TUNABLES)
        ('config/fastdds_single_host.xml, subscriber keeps freed memory', LARGE_SHM_PROFILE,
         [dataclasses.replace(scenario, subscriber_keeps_memory=True) for scenario in (
             floors[1], floors[2], target,
             Scenario(100_000, 50.0, fast_trig=True, target_latency=True), large)]),
    )
    figures: List[Figure] = []
    previous = os.environ.get('FASTRTPS_DEFAULT_PROFILES_FILE')
    try:
        for label, profile, scenarios in runs:
            os.environ.pop('FASTRTPS_DEFAULT_PROFILES_FILE', None)
            if profile is not None:
                os.environ['FASTRTPS_DEFAULT_PROFILES_FILE'] = profile
            section_figures, _ = bench_e2e.run(quick, scenarios)
            for figure in section_figures:
                figure.section = f'{figure.section}, {label}'
            figures.extend(section_figures)
    finally:
        os.environ.pop('FASTRTPS_DEFAULT_PROFILES_FILE', None)
        if previous is not None:
            os.environ['FASTRTPS_DEFAULT_PROFILES_FILE'] = previous
    return figures


def plot(series: Dict[str, Dict[int, float]], path: str, title: str) -> None:
    """Draw cost per update (ms) against N, log-log."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    styles = [
        ('odometry float64', 'odometry sampler, float64', '-', 'o', 'C0'),
        ('odometry float32', 'odometry sampler, fast_trig (float32)', '--', 'o', 'C0'),
        ('velocity float64', 'velocity sampler, float64', '-', 's', 'C1'),
        ('velocity float32', 'velocity sampler, fast_trig (float32)', '--', 's', 'C1'),
        ('odometry float64 noise drawn ahead',
         'odometry sampler, noise drawn ahead (main thread)', ':', 'o', 'C0'),
        ('normal floor', 'floor: 3 numpy normal draws / particle', '-', '', 'k'),
        ('odometry straightforward numpy', 'straightforward numpy odometry', '-.', 'x', 'C7'),
        ('C++ odometry_polar', 'C++ loop (AMCL-like odometryUpdate, g++ -O2)', '-', '^',
         'C3'),
        ('C++ velocity_polar', 'C++ loop (Table 5.3)', '--', '^', 'C3'),
        ('odometry Python loop', 'per-particle Python loop (odometry)', '-', 'v', 'C5'),
        ('velocity Python loop', 'per-particle Python loop (velocity)', '--', 'v', 'C5'),
        ('encode float64', 'PoseArray CDR encode, float64', '-', 'D', 'C2'),
        ('encode fast_trig', 'PoseArray CDR encode, fast_trig', '--', 'D', 'C2'),
        ('Python message objects + serialize_message',
         'PoseArray from Python message objects + serialize', '-', 'P', 'C4'),
    ]
    figure, axes = plt.subplots(figsize=(10.5, 6.2))
    for key, label, line, marker, colour in styles:
        if key not in series or not series[key]:
            continue
        sizes = sorted(series[key])
        cost_ms = [series[key][n] * n * 1e-6 for n in sizes]
        axes.plot(sizes, cost_ms, linestyle=line, marker=marker, color=colour, label=label,
                  linewidth=1.6, markersize=5)
    axes.set_xscale('log')
    axes.set_yscale('log')
    axes.set_xlabel('particles / poses per update, N')
    axes.set_ylabel('wall time per update (ms), best of N runs')
    axes.set_title(title, fontsize=10)
    axes.grid(True, which='both', alpha=0.3)
    axes.legend(fontsize=8, loc='center left', bbox_to_anchor=(1.01, 0.5))
    figure.tight_layout()
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    figure.savefig(path, dpi=120)
    plt.close(figure)


def write_markdown(path: str, figures: List[Figure], info: Dict[str, str], command: str,
                   quick: bool, duration: float, plot_path: str) -> None:
    """Write the results table with the machine's description."""
    lines = ['# Benchmark results (issue 5)', '',
             f'Command: `{command}`{" (quick)" if quick else ""}, '
             f'{datetime.datetime.now().strftime("%Y-%m-%d %H:%M")}, '
             f'{duration / 60:.1f} min.', '']
    lines += [f'- {name}: {value}' for name, value in info.items()]
    lines += ['', 'Each figure is measured against its baseline in the same run (interleaved '
              'rounds where possible); `load` is the 1-minute load average when it was '
              'measured, including the benchmark processes themselves (about 1 for in-process '
              'sections, 1.3 to 2 during the DDS runs: node, driver, subscriber), so other '
              'work on the machine is roughly load minus that. Latencies are medians; '
              'costs and throughputs best of N.', '',
              markdown_table(figures)]
    if plot_path:
        relative = os.path.relpath(plot_path, os.path.dirname(os.path.abspath(path)))
        lines += ['', f'![cost per update against N]({relative})', '']
    with open(path, 'w') as out:
        out.write('\n'.join(lines))


def main(argv=None) -> int:
    """Run the chosen sections; print and write the results."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--quick', action='store_true', help='fewer repeats, shorter runs')
    parser.add_argument('--sections', nargs='+', choices=SECTIONS, default=list(SECTIONS))
    parser.add_argument('--output', help=f'Markdown results (default {DEFAULT_OUTPUT}; '
                        'a temporary file with --quick)')
    parser.add_argument('--plot', help=f'scaling plot (default {DEFAULT_PLOT}; a temporary '
                        'file with --quick)')
    parser.add_argument('--no-plot', action='store_true')
    args = parser.parse_args(argv)
    scratch = tempfile.mkdtemp(prefix='motion_model_bench_results_') if args.quick else ''
    output = args.output or (os.path.join(scratch, 'results.md') if args.quick
                             else DEFAULT_OUTPUT)
    plot_path = '' if args.no_plot else (
        args.plot or (os.path.join(scratch, 'benchmark_scaling.png') if args.quick
                      else DEFAULT_PLOT))
    info = machine_info()
    try:
        import cpp_baseline
        info['C++ compiler'] = (f'{cpp_baseline.compiler_version()}, '
                                f'{" ".join(cpp_baseline.FLAGS)}' if cpp_baseline.compiler()
                                else 'none (no C++ baseline)')
    except Exception as error:  # noqa: B902 - report, do not fail the run
        info['C++ compiler'] = f'unavailable: {error}'
    info['ROS environment'] = ', '.join(f'{k}={v}' for k, v in {
        'ROS_AUTOMATIC_DISCOVERY_RANGE': os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'],
        'ROS_DOMAIN_ID': os.environ['ROS_DOMAIN_ID']}.items())
    for name, value in info.items():
        print(f'{name}: {value}')
    print(flush=True)

    started = time.monotonic()
    figures: List[Figure] = []
    series: Dict[str, Dict[int, float]] = {}
    for section in args.sections:
        print(f'--- {section} (load {_common.load_average():.2f}) ...', flush=True)
        tic = time.monotonic()
        if section == 'samplers':
            import bench_samplers
            section_figures, section_series = bench_samplers.run(args.quick)
            series.update(section_series)
        elif section == 'cdr':
            import bench_cdr
            section_figures, section_series = bench_cdr.run(args.quick)
            series.update(section_series)
        elif section == 'prefetch':
            import bench_prefetch
            section_figures, _ = bench_prefetch.run(args.quick)
        elif section == 'e2e':
            section_figures = run_e2e(args.quick)
        elif section == 'node_path':
            import bench_node_path
            section_figures, _ = bench_node_path.run(args.quick)
        else:
            import bench_offline
            section_figures, _ = bench_offline.run(args.quick)
        print_table(section_figures)
        print(f'    ({time.monotonic() - tic:.0f} s)\n', flush=True)
        figures.extend(section_figures)
    duration = time.monotonic() - started

    print('=== all figures ===')
    print_table(figures)
    command = 'python benchmarks/run_all.py' + (' --quick' if args.quick else '')
    if plot_path and series:
        plot(series, plot_path, f'{info["CPU"]}, {info["cores"]} cores, numpy '
             f'{info["numpy"]}; load {_common.load_average():.1f}')
        print(f'\nplot: {plot_path}')
    write_markdown(output, figures, info, command, args.quick, duration,
                   plot_path if series else '')
    with open(os.path.splitext(output)[0] + '.json', 'w') as raw:
        json.dump({'machine': info, 'figures': [f.as_dict() for f in figures],
                   'series': {k: {str(n): v for n, v in s.items()} for k, s in series.items()}},
                  raw, indent=1)
    print(f'results: {output}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
