"""
Shared helpers of the benchmark scripts: environment, timing, machine description, results.

Importing this module pins DDS to this machine (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``),
picks the benchmark's ROS domain as the tests do (``MOTION_MODEL_TEST_DOMAIN``: an id like 42
or a range like 40-49; unset, a fresh id in 1-100 that no other run holds; see
``scripts/dds_domain.py``) and a log directory, and puts the repository first on ``sys.path``
so that the working tree is measured. Benchmark processes started by a benchmark keep its
domain. It must be imported before anything that imports rclpy.
"""

import atexit
from dataclasses import asdict, dataclass, field
import math
import os
import platform
import shutil
import statistics
import sys
import tempfile
import time
from typing import Callable, Dict, List, Optional, Sequence

REPO_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(REPO_ROOT, 'scripts'))
import dds_domain  # noqa: E402

# set by the benchmark process that claimed the domain, for the benchmark processes it starts
CLAIMED_DOMAIN = '_MOTION_MODEL_BENCH_CLAIMED_DOMAIN'
_domain_lock = None  # held until the process exits


def setup_ros_environment() -> Dict[str, str]:
    """Set the DDS environment for this process and its children; return what was set."""
    global _domain_lock
    if os.environ.get(CLAIMED_DOMAIN):
        domain_id = int(os.environ[CLAIMED_DOMAIN])
    else:
        try:
            domain_id, _domain_lock = dds_domain.claim_domain_id()
        except (ValueError, RuntimeError) as error:
            sys.exit(f'benchmarks: {error}')
        os.environ[CLAIMED_DOMAIN] = str(domain_id)
    dds_domain.set_local_dds_environment(domain_id)
    if not os.environ.get('MOTION_MODEL_BENCH_LOG_DIR'):
        # made by the first benchmark process, removed when it exits (its children inherit it)
        log_dir = tempfile.mkdtemp(prefix='motion_model_bench_')
        atexit.register(shutil.rmtree, log_dir, ignore_errors=True)
        os.environ['MOTION_MODEL_BENCH_LOG_DIR'] = log_dir
    os.environ['ROS_LOG_DIR'] = os.environ['MOTION_MODEL_BENCH_LOG_DIR']
    # The project runs with field checks on; they slow the message-object baseline down.
    os.environ.setdefault('ROS_PYTHON_CHECK_FIELDS', '1')
    python_path = os.environ.get('PYTHONPATH', '')
    if REPO_ROOT not in python_path.split(os.pathsep):
        os.environ['PYTHONPATH'] = REPO_ROOT + (os.pathsep + python_path if python_path else '')
    return {name: os.environ[name] for name in (
        'ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_DOMAIN_ID', 'ROS_LOG_DIR')}


setup_ros_environment()
if REPO_ROOT not in sys.path:
    sys.path.insert(0, REPO_ROOT)


# --- timing ----------------------------------------------------------------------------------

def best_seconds(function: Callable[[], object], repeats: int,
                 setup: Optional[Callable[[], object]] = None) -> float:
    """Return the fastest of ``repeats`` timed calls (s), after one untimed warm-up call."""
    if setup is not None:
        setup()
    function()
    best = math.inf
    for _ in range(max(1, repeats)):
        if setup is not None:
            setup()
        start = time.perf_counter()
        function()
        best = min(best, time.perf_counter() - start)
    return best


def interleaved_best(functions: Dict[str, Callable[[], object]], rounds: int,
                     setups: Optional[Dict[str, Callable[[], object]]] = None
                     ) -> Dict[str, float]:
    """
    Time several functions in interleaved rounds; return the fastest call of each (s).

    Interleaving puts a baseline and the code measured against it under the same machine
    load (other processes, frequency changes), so their ratio is fair on a shared machine.
    """
    setups = setups or {}
    for name, function in functions.items():  # warm-up
        if name in setups:
            setups[name]()
        function()
    best = {name: math.inf for name in functions}
    for _ in range(max(1, rounds)):
        for name, function in functions.items():
            if name in setups:
                setups[name]()
            start = time.perf_counter()
            function()
            best[name] = min(best[name], time.perf_counter() - start)
    return best


def percentile(values: Sequence[float], fraction: float) -> float:
    """Return the ``fraction`` quantile of ``values`` (nearest rank), NaN if empty."""
    if not values:
        return math.nan
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, max(0, math.ceil(fraction * len(ordered)) - 1))]


def median(values: Sequence[float]) -> float:
    """Return the median of ``values``, NaN if empty."""
    return statistics.median(values) if values else math.nan


def load_average() -> float:
    """Return the 1-minute load average (NaN where unknown)."""
    try:
        return os.getloadavg()[0]
    except OSError:
        return math.nan


# --- machine ---------------------------------------------------------------------------------

def cpu_model() -> str:
    """Return the CPU model name from /proc/cpuinfo (or the platform's description)."""
    try:
        with open('/proc/cpuinfo') as cpuinfo:
            for line in cpuinfo:
                if line.startswith('model name'):
                    return line.split(':', 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _cpu_details() -> str:
    """Return the clock and the widest SIMD numpy uses, e.g. ``', 2600 MHz, AVX512_SKX'``."""
    details = ''
    try:
        with open('/proc/cpuinfo') as cpuinfo:
            for line in cpuinfo:
                if line.startswith('cpu MHz'):
                    details += f', {float(line.split(":", 1)[1]):.0f} MHz'
                    break
    except (OSError, ValueError):
        pass
    try:
        from numpy._core._multiarray_umath import __cpu_features__ as features
        for name in ('AVX512_SPR', 'AVX512_ICL', 'AVX512_SKX', 'AVX512F', 'AVX2', 'NEON'):
            if features.get(name):
                details += f', numpy SIMD up to {name}'
                break
    except ImportError:
        pass
    return details


def machine_info() -> Dict[str, str]:
    """Describe the machine and software the figures were measured on."""
    import numpy
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:
        cores = os.cpu_count() or 0
    info = {
        'CPU': cpu_model() + _cpu_details(),
        'cores': f'{cores} usable of {os.cpu_count()}',
        'Python': platform.python_version(),
        'numpy': numpy.__version__,
        'OS': f'{platform.system()} {platform.release()}',
        'load average at start': ' '.join(f'{value:.2f}' for value in os.getloadavg()),
    }
    try:
        from importlib.metadata import version
        info['rclpy wheel'] = version('ros-jazzy-rclpy')
    except Exception:  # noqa: B902 - any metadata problem: just not reported
        pass
    info['RMW'] = os.environ.get('RMW_IMPLEMENTATION', 'default (rmw_fastrtps_cpp)')
    return info


# --- results ---------------------------------------------------------------------------------

@dataclass
class Figure:
    """One measured figure, with the baseline it is compared with and the target."""

    section: str
    name: str
    value: float
    unit: str
    baseline: str = ''
    baseline_value: float = math.nan
    ratio_label: str = ''  # e.g. 'x floor' or 'x faster'
    ratio: float = math.nan
    target: str = ''
    met: Optional[bool] = None
    load: float = field(default_factory=load_average)
    note: str = ''

    def as_dict(self) -> dict:
        """Return the figure as a JSON-friendly dict."""
        return asdict(self)


def format_value(value: float, unit: str = '') -> str:
    """Format a figure with 3 significant digits (``-`` for NaN)."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return '-'
    if isinstance(value, int) or (abs(value) >= 1000 and float(value).is_integer()):
        text = f'{int(value):,}'
    elif abs(value) >= 100:
        text = f'{value:,.0f}'
    elif abs(value) >= 10:
        text = f'{value:.1f}'
    elif abs(value) >= 0.01 or value == 0:
        text = f'{value:.2f}'
    else:
        text = f'{value:.2e}'
    return f'{text} {unit}'.strip()


def status(met: Optional[bool]) -> str:
    """Return the target column's text."""
    return '' if met is None else ('met' if met else 'NOT met')


def table_rows(figures: List[Figure]) -> List[List[str]]:
    """Return the figures as rows of text cells (header first)."""
    rows = [['section', 'figure', 'value', 'baseline (same run)', 'ratio', 'target', '',
             'load', 'notes']]
    for fig in figures:
        baseline = ''
        if fig.baseline:
            baseline = fig.baseline
            if not math.isnan(fig.baseline_value):
                baseline += f': {format_value(fig.baseline_value, fig.unit)}'
        ratio = ''
        if not math.isnan(fig.ratio):
            ratio = f'{format_value(fig.ratio)} {fig.ratio_label}'.strip()
        rows.append([fig.section, fig.name, format_value(fig.value, fig.unit), baseline, ratio,
                     fig.target, status(fig.met), f'{fig.load:.2f}', fig.note])
    return rows


def print_table(figures: List[Figure], out=sys.stdout) -> None:
    """Print the figures as an aligned text table."""
    rows = table_rows(figures)
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
    for index, row in enumerate(rows):
        print('  '.join(cell.ljust(width) for cell, width in zip(row, widths)).rstrip(),
              file=out)
        if index == 0:
            print('  '.join('-' * width for width in widths), file=out)


def markdown_table(figures: List[Figure]) -> str:
    """Return the figures as a Markdown table."""
    rows = table_rows(figures)
    lines = ['| ' + ' | '.join(rows[0]) + ' |', '|' + '---|' * len(rows[0])]
    for row in rows[1:]:
        lines.append('| ' + ' | '.join(cell.replace('|', '\\|') for cell in row) + ' |')
    return '\n'.join(lines) + '\n'


def run_sizes_main(run: Callable[[bool, Sequence[int]], tuple], description: str,
                   unit: str, argv=None) -> int:
    """
    Command line of a benchmark measured over N: ``--quick``, ``--sizes``; print its table.

    ``run(quick, sizes)`` returns ``(figures, {variant: {N: cost}})``; the series are printed
    after the table as ``unit`` by N.
    """
    import argparse
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument('--quick', action='store_true')
    parser.add_argument('--sizes', type=int, nargs='+',
                        default=[1_000, 10_000, 100_000, 1_000_000])
    args = parser.parse_args(argv)
    figures, series = run(args.quick, args.sizes)
    print_table(figures)
    print()
    print(f'{unit} by N:')
    width = max((len(name) for name in series), default=0) + 2
    for name, by_size in series.items():
        print(f'  {name:<{width}}' + ''.join(f' {n:>8}: {cost:8.1f}'
                                             for n, cost in by_size.items()))
    return 0
