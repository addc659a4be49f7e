#!/usr/bin/env python3
"""
The C++ baseline: compile ``amcl_like_loop.cpp`` with g++ into a temporary directory and run it.

The loops re-create the per-particle odometry updates of Nav2 AMCL's differential and
omnidirectional motion models (three Gaussian draws, ``angle_diff`` normalisations,
``cos``/``sin`` per particle), with the pf library's polar Box-Muller generator and with
``std::normal_distribution``. Compiled ``-O2`` as a ROS ``RelWithDebInfo`` build would be.
:func:`sample` runs one update of a loop on given particles (the statistical parity tests).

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


def build(directory: str) -> Optional[str]:
    """Compile the loops into ``directory``; return the binary's path (None: no compiler)."""
    cxx = compiler()
    if cxx is None:
        return None
    binary = os.path.join(directory, 'amcl_like_loop')
    result = subprocess.run([cxx, *FLAGS, '-o', binary, SOURCE], capture_output=True, text=True)
    if result.returncode != 0:
        raise RuntimeError(f'C++ baseline did not compile:\n{result.stderr}')
    return binary


def sample(binary: str, model: str, start, odom_prev: Sequence[float],
           odom_now: Sequence[float], alphas: Sequence[float], seed: int):
    """
    Apply one update of the C++ ``model`` loop (``'omni'`` or ``'odometry'``) to ``start``.

    :param start: ``(N, 3)`` poses (x, y, yaw); they are not modified.
    :return: the ``(N, 3)`` poses after the update (yaw as the loop leaves it, not wrapped).
    """
    import numpy as np  # only this helper needs numpy

    start = np.ascontiguousarray(start, dtype=np.float64)
    arguments = [binary, 'sample', model, str(start.shape[0]), str(int(seed)),
                 *(repr(float(v)) for v in (*odom_prev, *odom_now, *alphas))]
    result = subprocess.run(arguments, input=start.tobytes(), capture_output=True, check=True)
    return np.frombuffer(result.stdout, dtype=np.float64).reshape(start.shape).copy()


def run(sizes: Sequence[int], repeats: int = 5) -> Dict[str, Dict[int, float]]:
    """
    Compile and run the loop; return ``{variant: {N: best ns per particle}}``.

    Variants: ``odometry_polar`` (the AMCL-like loop), ``odometry_std``, ``omni_polar`` and
    ``omni_std`` (the Nav2-like omnidirectional loop), ``velocity_polar``,
    ``noise_polar`` and ``noise_std`` (three Gaussian draws per particle only). Empty if no
    compiler is available or the build fails.
    """
    results: Dict[str, Dict[int, float]] = {}
    with tempfile.TemporaryDirectory(prefix='amcl_like_loop_') as directory:
        try:
            binary = build(directory)
        except RuntimeError as error:
            print(error, file=sys.stderr)
            return {}
        if binary is None:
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
