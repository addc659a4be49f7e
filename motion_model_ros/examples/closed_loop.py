"""
The closed-loop demo: the motion model node and the position-fix example over the sample bag.

Two runs over the same bag, each replayed with ``/clock`` into nodes on sim time:

* **open loop**: the motion model node alone; its cloud spreads as the robot drives (the
  book's Figure 5.10), and its mean follows the odometry's drift;
* **closed loop**: the node and :mod:`.position_fixes` (``particlecloud`` -> weights and
  low-variance resampling -> ``particles_in``); the spread stays bounded and the mean tracks
  the ground truth.

For each run: the position spread of every cloud (``sqrt(var x + var y)``, m), and the
distance of its mean from the ground truth at the cloud's stamp (RMS and max, m).
:func:`draw_figure` draws both runs (the README's figure).

Run it with ``motion_model_demo --closed-loop`` (``--figure PATH`` to save the figure).
"""

import contextlib
from dataclasses import dataclass
from pathlib import Path
import re
import signal
import subprocess
import sys
from typing import Dict, List, Optional

import numpy as np

from ..testing.assertions import cloud_mean, position_spread, tracking_error
from ..testing.bags import BagCloud, read_clouds, read_path

#: What the open-loop and closed-loop runs are called in the summary and the figure.
RUNS = ('open loop', 'closed loop')


@dataclass
class RunResult:
    """One run: clouds, their spread and tracking error over time, the fixes (closed loop)."""

    name: str
    clouds: List[BagCloud]
    times: np.ndarray  # s since the bag's first message, per cloud
    spread: np.ndarray  # m, per cloud
    error: np.ndarray  # m, per cloud: |mean - truth|
    means: np.ndarray  # (M, 3) cloud means
    fixes: np.ndarray  # (K, 2) position fixes (m), closed loop only
    corrections: int
    reapplied: int = 0  # motions the node re-applied to late sets (from its statistics)

    @property
    def rms_error(self) -> float:
        """Return the RMS tracking error over the run (m)."""
        return float(np.sqrt(np.mean(self.error ** 2)))

    @property
    def max_error(self) -> float:
        """Return the largest tracking error over the run (m)."""
        return float(self.error.max())

    def summary(self) -> str:
        """Return a one-paragraph summary of the run."""
        return (f'{self.name}: {len(self.clouds)} clouds of {self.clouds[-1].poses.shape[0]} '
                f'particles; position spread max {self.spread.max():.3f} m, final '
                f'{self.spread[-1]:.3f} m; tracking error RMS {self.rms_error:.3f} m, max '
                f'{self.max_error:.3f} m, final {self.error[-1]:.3f} m'
                + (f'; {self.corrections} corrections, {self.reapplied} motions re-applied to '
                   'sets that came back late' if self.corrections else ''))


def _read_fixes(bag: Path) -> np.ndarray:
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import get_typestore, Stores
    store = get_typestore(Stores.ROS2_JAZZY)
    fixes = []
    with Reader(bag) as reader:
        connections = [c for c in reader.connections if c.topic.endswith('position_fix')]
        if not connections:  # rosbags reads every topic for an empty list
            return np.zeros((0, 2))
        for connection, _, data in reader.messages(connections=connections):
            point = store.deserialize_cdr(data, connection.msgtype).point
            fixes.append((point.x, point.y))
    return np.asarray(fixes, dtype=np.float64).reshape(-1, 2)


def evaluate(name: str, recording: Path, bag: Path) -> RunResult:
    """Return the spread and tracking error of the clouds recorded in ``recording``."""
    clouds = read_clouds(recording)
    if not clouds:
        raise RuntimeError(f'{name}: no cloud was recorded in {recording}')
    truth = read_path(bag, '/ground_truth')
    stamps = np.array([cloud.stamp_ns for cloud in clouds], dtype=np.int64)
    means = np.array([cloud_mean(cloud) for cloud in clouds])  # one O(N) pass per cloud
    error = tracking_error(stamps, means, truth.stamp_ns, truth.poses).errors
    spread = np.array([position_spread(cloud) for cloud in clouds])
    fixes = _read_fixes(recording)
    return RunResult(name, clouds, (stamps - truth.stamp_ns[0]) / 1e9, spread, error, means,
                     fixes, len(fixes))


def _node_command(params_file: Path, parameters: Dict[str, object]) -> List[str]:
    from ..testing.processes import ros_arguments
    return [sys.executable, '-m', 'motion_model_ros.ros.node'] + ros_arguments(
        parameters, params_files=[params_file], use_sim_time=True)


def _stop(process: subprocess.Popen) -> None:
    process.send_signal(signal.SIGINT)
    try:
        process.wait(timeout=10)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait()


def run(out: Path, env: Dict[str, str], *, bag: Optional[Path] = None,
        particles: int = 2000, rate: float = 4.0,
        fix_sigma: float = 0.2, fix_period: float = 1.0, delay: float = 0.5, seed: int = 1,
        params_file: Optional[Path] = None, stream=sys.stdout) -> Dict[str, RunResult]:
    """
    Run both loops over the sample bag, return their results.

    :param out: the output directory: recordings and logs.
    :param env: the processes' environment (DDS discovery range and domain included).
    :param bag: the sample bag (default: written into ``out``).
    :param particles: cloud size.
    :param rate: replay rate factor.
    :param fix_sigma: the fixes' noise (m), also the measurement model's sigma.
    :param fix_period: seconds of bag time between fixes.
    :param delay: seconds of bag time the example holds each set (a slow measurement step),
        so that the node re-applies the motion since the set's stamp.
    :param seed: the node's and the example's random seed.
    :param params_file: the node's parameter file (default: the shipped ``odometry.yaml``).
    """
    from ..demo import config_file
    from ..bags.sample_bag import write_sample_bag
    if bag is None:
        bag = write_sample_bag(out / 'sample_bag', seed=0).path
    params_file = params_file or config_file('odometry.yaml')
    node_parameters = {'random_seed': seed, 'num_particles': particles,
                       'max_publish_rate': 0.0, 'initial_cov.xx': 0.0,
                       'initial_cov.yy': 0.0, 'initial_cov.aa': 0.0}
    example = [sys.executable, '-m', 'motion_model_ros.examples.position_fixes',
               '--ros-args', '-p', 'use_sim_time:=true', '-p', f'random_seed:={seed}',
               '-p', f'fix_sigma:={float(fix_sigma)!r}',
               '-p', f'fix_period:={float(fix_period)!r}', '-p', f'delay:={float(delay)!r}']
    results = {}
    for name in RUNS:
        closed = name == 'closed loop'
        tag = name.replace(' ', '_')
        recording = out / f'cloud_{tag}'
        processes = []
        with contextlib.ExitStack() as logs:
            commands = [('node', _node_command(params_file, node_parameters))]
            if closed:
                commands.append(('fixes', example))
            for label, command in commands:
                log = logs.enter_context(open(out / f'{label}_{tag}.log', 'w'))
                processes.append(subprocess.Popen(command, env=env, stdout=log,
                                                  stderr=subprocess.STDOUT))
                logs.callback(_stop, processes[-1])  # stopped before its log is closed
            topics = ['/odom', '/cmd_vel'] + (['/ground_truth'] if closed else [])
            record = ['particlecloud', 'pose_estimate'] + (
                ['position_fix', 'particles_in'] if closed else [])
            replay = [sys.executable, '-m', 'motion_model_ros.bags.replay', str(bag), '--topics',
                      *topics, '--clock', '--rate', repr(float(rate)), '--record',
                      str(recording), '--record-topics', *record, '--wait-for-subscribers',
                      '1', '--wait-timeout', '30', '--settle', '1.0', '--quiet']
            result = subprocess.run(replay, env=env, capture_output=True, text=True,
                                    check=False)
            if result.returncode != 0:
                raise RuntimeError(f'{name}: replay failed: {result.stderr.strip()}')
        results[name] = evaluate(name, recording, bag)
        node_log = (out / f'node_{tag}.log').read_text(errors='replace')
        found = re.search(r'motions_reapplied=(\d+)', node_log)
        results[name].reapplied = int(found.group(1)) if found else 0
        if stream is not None:
            print(results[name].summary(), file=stream, flush=True)
    return results


def draw_figure(results: Dict[str, RunResult], bag: Path, path: Path,
                snapshots: int = 6) -> Path:
    """
    Draw both runs: x-y with clouds, truth, means and fixes; spread and error over time.

    :param snapshots: how many clouds of each run to draw in the x-y panel.
    """
    from ..figures.render import _figure_class, _save
    truth = read_path(bag, '/ground_truth')
    figure = _figure_class()(figsize=(13, 5.2))
    grid = figure.add_gridspec(2, 2, width_ratios=(1.15, 1.0))
    ax_xy = figure.add_subplot(grid[:, 0])
    ax_spread = figure.add_subplot(grid[0, 1])
    ax_error = figure.add_subplot(grid[1, 1], sharex=ax_spread)
    colours = {'open loop': 'tab:red', 'closed loop': 'tab:blue'}
    ax_xy.plot(truth.poses[:, 0], truth.poses[:, 1], 'k-', lw=1.2, label='ground truth')
    for name, result in results.items():
        colour = colours[name]
        picks = np.linspace(0, len(result.clouds) - 1, snapshots).round().astype(int)
        for index in picks[1:]:
            poses = result.clouds[index].poses
            ax_xy.scatter(poses[::2, 0], poses[::2, 1], s=1.5, color=colour, alpha=0.2,
                          linewidths=0, rasterized=True)
        ax_xy.plot(result.means[:, 0], result.means[:, 1], '-', color=colour, lw=1.0,
                   label=f'{name}: cloud mean')
        if len(result.fixes):
            ax_xy.plot(result.fixes[:, 0], result.fixes[:, 1], '.', color='0.45', ms=3,
                       label='position fixes')
        ax_spread.plot(result.times, result.spread, '-', color=colour, label=name)
        ax_error.plot(result.times, result.error, '-', color=colour,
                      label=f'{name} (RMS {result.rms_error:.2f} m, max '
                            f'{result.max_error:.2f} m)')
    low, high = truth.poses[:, :2].min(axis=0) - 2.0, truth.poses[:, :2].max(axis=0) + 2.0
    ax_xy.set_xlim(low[0], high[0])
    ax_xy.set_ylim(low[1], high[1])
    ax_xy.set_aspect('equal')
    ax_xy.set_xlabel('x (m)')
    ax_xy.set_ylabel('y (m)')
    ax_xy.set_title('Sample bag: clouds at 5 instants, means, fixes')
    ax_xy.legend(loc='upper left', fontsize=8, markerscale=3)
    ax_spread.set_ylabel('position spread (m)')
    ax_spread.set_title('The cloud: its spread, and the error of its mean')
    ax_spread.legend(fontsize=8)
    ax_error.set_xlabel('bag time (s)')
    ax_error.set_ylabel('|mean - truth| (m)')
    ax_error.legend(fontsize=8)
    for ax in (ax_spread, ax_error):
        ax.grid(alpha=0.3)
        ax.set_ylim(bottom=0.0)
    figure.tight_layout()
    return _save(figure, path)


def main(out: Path, env: Dict[str, str], bag: Path, particles: int, rate: float,
         figure: Optional[Path] = None) -> int:
    """Run both loops, print their summaries, draw the figure if asked; return exit code."""
    out.mkdir(parents=True, exist_ok=True)
    results = run(out, env, bag=bag, particles=particles, rate=rate)
    open_loop, closed_loop = results['open loop'], results['closed loop']
    print(f'closed loop vs open loop: final spread {closed_loop.spread[-1]:.3f} vs '
          f'{open_loop.spread[-1]:.3f} m, RMS tracking error {closed_loop.rms_error:.3f} vs '
          f'{open_loop.rms_error:.3f} m, max {closed_loop.max_error:.3f} vs '
          f'{open_loop.max_error:.3f} m')
    if figure is not None:
        print(f'figure: {draw_figure(results, bag, figure)}')
    if closed_loop.corrections == 0:
        print('closed loop: no position fix was made (see fixes_closed_loop.log)',
              file=sys.stderr)
        return 1
    return 0
