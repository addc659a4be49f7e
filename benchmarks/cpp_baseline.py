#!/usr/bin/env python3
"""
The C++ baseline: compile ``amcl_like_loop.cpp`` with g++ into a temporary directory and run it.

The loop is a re-creation of the per-particle odometry update of Nav2 AMCL's differential
motion model (three Gaussian draws, ``angle_diff`` normalisations, ``cos``/``sin`` per
particle), with the pf library's polar Box-Muller generator and with
``std::normal_distribution``. Compiled ``-O2`` as a ROS ``RelWithDebInfo`` build would be.

Usage: ``python benchmarks/cpp_baseline.py [--sizes 1000 100000 1000000] [--repeats 5]``.
"""

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
from typing import Dict, Optional, Sequence

SOURCE = os.path.join(os.path.dirname(os.path.abspath(__file__)), 'amcl_like_loop.cpp')
FLAGS = ['-O2', '-DNDEBUG', '-std=c++17']


def compiler() -> Optional[str]:
    """Return the path of g++ (or $CXX), None if there is none."""
    return shutil.which(os.environ.get('CXX', 'g++'))


def run(sizes: Sequence[int], repeats: int = 5) -> Dict[str, Dict[int, float]]:
    """
    Compile and run the loop; return ``{variant: {N: best ns per particle}}``.

    Variants: ``odometry_polar`` (the AMCL-like loop), ``odometry_std``, ``velocity_polar``,
    ``noise_polar`` and ``noise_std`` (three Gaussian draws per particle only). Empty if no
    compiler is available or the build fails.
    """
    cxx = compiler()
    if cxx is None:
        return {}
    results: Dict[str, Dict[int, float]] = {}
    with tempfile.TemporaryDirectory(prefix='amcl_like_loop_') as directory:
        binary = os.path.join(directory, 'amcl_like_loop')
        build = subprocess.run([cxx, *FLAGS, '-o', binary, SOURCE], capture_output=True,
                               text=True)
        if build.returncode != 0:
            print(f'C++ baseline did not compile:\n{build.stderr}', file=sys.stderr)
            return {}
        for n in sizes:
            output = subprocess.run([binary, str(n), str(repeats)], capture_output=True,
                                    text=True, check=True).stdout
            for line in output.splitlines():
                name, count, ns, _ = line.split()
                results.setdefault(name, {})[int(count)] = float(ns)
    return results


def compiler_version() -> str:
    """Return the first line of ``g++ --version`` (empty without a compiler)."""
    cxx = compiler()
    if cxx is None:
        return ''
    return subprocess.run([cxx, '--version'], capture_output=True,
                          text=True).stdout.splitlines()[0]


def main(argv=None) -> int:
    """Print the C++ loop's ns per particle."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--sizes', type=int, nargs='+', default=[1000, 100_000, 1_000_000])
    parser.add_argument('--repeats', type=int, default=5)
    args = parser.parse_args(argv)
    results = run(args.sizes, args.repeats)
    if not results:
        print('no C++ compiler (g++) found')
        return 1
    print(f'{compiler_version()}, flags {" ".join(FLAGS)}')
    for name, by_size in results.items():
        print(f'{name:<16}' + ''.join(f'  N={n}: {ns:7.1f} ns' for n, ns in by_size.items()))
    return 0


if __name__ == '__main__':
    sys.exit(main())
