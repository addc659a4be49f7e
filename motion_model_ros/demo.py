"""
The demo: a sample bag replayed through the node over DDS, the cloud recorded and summarised.

``motion_model_demo [--out DIR] [--model MODEL|both|all] [--storage sqlite3|mcap]``
generates the package's sample bag (a robot driving a loop of straight legs and turns, the
book's Figure 5.10), starts ``motion_model_node`` with ``use_sim_time``, replays the bag with
``/clock`` through it, records ``particlecloud`` and ``pose_estimate`` into a new bag and
prints a short summary per model.

A demo should never talk to a robot's network: unless the caller set them, this command sets
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and a ``ROS_DOMAIN_ID`` for itself and the node.
"""

import argparse
import math
import os
from pathlib import Path
import signal
import subprocess
import sys
import time
from typing import Any, Dict, List, Optional, Sequence

import numpy as np

from . import cli
from .bags.open import open_bag
from .bags.write import STORAGES
from .core.angles import wrap_angle
from .engine.config import MODELS
from .ros.cdr import decode_pose_array

PROG = 'motion_model_demo'
PACKAGE_ROOT = Path(__file__).resolve().parent


def config_file(name: str) -> Path:
    """Return the path of a shipped parameter file (source tree or installed share/)."""
    candidates = [PACKAGE_ROOT.parent / 'config' / name,
                  Path(sys.prefix) / 'share' / 'motion_model_ros' / 'config' / name]
    try:
        from ament_index_python.packages import get_package_share_directory
        candidates.append(Path(get_package_share_directory('motion_model_ros')) / 'config' /
                          name)
    except Exception:  # no ament index: not installed through colcon
        pass
    for candidate in candidates:
        if candidate.is_file():
            return candidate
    raise FileNotFoundError(f'parameter file {name} not found in {candidates}')


def localhost_environment() -> Dict[str, str]:
    """Return ``os.environ`` with DDS kept on this machine unless the caller chose otherwise."""
    env = dict(os.environ)
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    env.setdefault('ROS_DOMAIN_ID', str(1 + os.getpid() % 100))
    env.setdefault('ROS_LOG_DIR', str(Path.cwd() / 'log' / 'ros'))
    return env


def read_clouds(bag: Path) -> List[tuple]:
    """Return ``[(bag_time_ns, stamp_s, poses (N, 3))]`` of the PoseArrays in a recorded bag."""
    clouds = []
    reader = open_bag(bag)
    try:
        connections = [c for c in reader.connections if c.topic.endswith('particlecloud')]
        for _, timestamp, data in reader.messages(connections=connections):
            sec, nanosec, _, poses = decode_pose_array(data)
            clouds.append((timestamp, sec + 1e-9 * nanosec, poses))
    finally:
        reader.close()
    return clouds


def spread(poses: np.ndarray) -> tuple:
    """Return the standard deviations of x, y (m) and the circular spread of theta (rad)."""
    resultant = math.hypot(np.mean(np.cos(poses[:, 2])), np.mean(np.sin(poses[:, 2])))
    theta_sd = math.sqrt(max(0.0, -2.0 * math.log(max(resultant, 1e-300))))
    return float(np.std(poses[:, 0])), float(np.std(poses[:, 1])), theta_sd


def run_model(model: str, bag: Path, out: Path, env: Dict[str, str], rate: float,
              particles: int, info: Any) -> int:
    """Replay ``bag`` through a node running ``model``; print the summary. Return exit code."""
    from .bags import replay
    record = out / f'cloud_{model}'
    log_path = out / f'node_{model}.log'
    node_cmd = [sys.executable, '-m', 'motion_model_ros.ros.node', '--ros-args',
                '--params-file', str(config_file(f'{model}.yaml')),
                '-p', 'use_sim_time:=true', '-p', 'random_seed:=1',
                '-p', f'num_particles:={particles}', '-p', 'max_publish_rate:=0.0',
                # start from a known pose, so the spread shown is the model's alone
                '-p', 'initial_cov.xx:=0.0', '-p', 'initial_cov.yy:=0.0',
                '-p', 'initial_cov.aa:=0.0']
    with open(log_path, 'w') as log:
        node = subprocess.Popen(node_cmd, env=env, stdout=log, stderr=subprocess.STDOUT)
        try:
            replay_args = [str(bag), '--topics', '/odom', '/cmd_vel', '--clock',
                           '--rate', str(rate), '--record', str(record),
                           '--record-topics', 'particlecloud', 'pose_estimate',
                           '--wait-for-subscribers', '1', '--wait-timeout', '30',
                           '--settle', '1.0']
            old_env = dict(os.environ)
            os.environ.update(env)  # the in-process replay must use the same DDS domain
            try:
                code = replay.main(replay_args)
            finally:
                os.environ.clear()
                os.environ.update(old_env)
        finally:
            node.send_signal(signal.SIGINT)
            try:
                node.wait(timeout=10)
            except subprocess.TimeoutExpired:
                node.kill()
                node.wait()
    if code != 0:
        print(f'{PROG}: replay failed (exit {code}); node log: {log_path}', file=sys.stderr)
        return code
    clouds = read_clouds(record)
    if not clouds:
        print(f'{PROG}: the node published no cloud; node log: {log_path}', file=sys.stderr)
        return 1
    first, last = clouds[0][2], clouds[-1][2]
    finite = all(np.isfinite(c[2]).all() for c in clouds)
    mean = np.array([last[:, 0].mean(), last[:, 1].mean(),
                     math.atan2(np.sin(last[:, 2]).mean(), np.cos(last[:, 2]).mean())])
    from .bags.sample_bag import ground_truth_path
    truth = ground_truth_path()
    truth_end = np.array([truth.x[-1], truth.y[-1], truth.theta[-1]])
    sx0, sy0, st0 = spread(first)
    sx, sy, st = spread(last)
    print(f'\n== {model} model ==')
    print(f'  updates published : {len(clouds)} clouds of {last.shape[0]} particles '
          f'(all finite: {finite})')
    print(f'  stamps (bag time) : {clouds[0][1]:.2f} .. {clouds[-1][1]:.2f} s')
    print(f'  spread first/last : x {sx0:.3f} -> {sx:.3f} m, y {sy0:.3f} -> {sy:.3f} m, '
          f'theta {st0:.3f} -> {st:.3f} rad')
    print(f'  final mean pose   : x {mean[0]:.3f} m, y {mean[1]:.3f} m, '
          f'theta {mean[2]:.3f} rad')
    error = truth_end - mean
    covariance = np.cov(last[:, :2].T)
    mahalanobis = float(np.sqrt(error[:2] @ np.linalg.solve(covariance, error[:2])))
    print(f'  ground truth end  : x {truth_end[0]:.3f} m, y {truth_end[1]:.3f} m; the mean is '
          f'{math.hypot(error[0], error[1]):.3f} m and {abs(wrap_angle(error[2])):.3f} rad '
          f'off ({mahalanobis:.2f} standard deviations of the cloud in x-y; the odometry '
          f'drifted {info.final_drift:.3f} m)')
    print(f'  output bag        : {record}')
    print(f'  node log          : {log_path}')
    return 0


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run the demo; return the process exit code."""
    parser = argparse.ArgumentParser(prog=PROG, description=__doc__.strip().splitlines()[0])
    parser.add_argument('--out', type=Path, default=Path('demo_output'),
                        help='output folder (default ./demo_output, replaced each run)')
    parser.add_argument('--model', choices=(*MODELS, 'both', 'all'), default='both',
                        help='one model, both of the book (odometry, velocity) or all')
    parser.add_argument('--storage', choices=STORAGES, default='sqlite3')
    parser.add_argument('--rate', type=float, default=4.0,
                        help='replay rate factor (default 4: the 53 s bag in about 14 s)')
    parser.add_argument('--particles', type=int, default=5000)
    parser.add_argument('--closed-loop', action='store_true',
                        help='instead: the node with the position-fix example '
                             '(motion_model_ros.examples) against the node alone, with the '
                             "clouds' spread and the tracking error of their mean")
    parser.add_argument('--figure', type=Path, default=None,
                        help='with --closed-loop: draw both runs into this PNG')
    args = parser.parse_args(argv)

    def body() -> int:
        from .bags.sample_bag import write_sample_bag
        out = args.out.resolve()
        if out.exists():
            import shutil
            shutil.rmtree(out)
        out.mkdir(parents=True)
        env = localhost_environment()
        Path(env['ROS_LOG_DIR']).mkdir(parents=True, exist_ok=True)
        bag = out / 'sample_bag'
        started = time.monotonic()
        info = write_sample_bag(bag, storage=args.storage, seed=0)
        print(f'[{PROG}] sample bag: {bag} ({info.duration:.1f} s, '
              f'path {info.path_length:.2f} m, ROS_DOMAIN_ID={env["ROS_DOMAIN_ID"]}, '
              f'ROS_AUTOMATIC_DISCOVERY_RANGE={env["ROS_AUTOMATIC_DISCOVERY_RANGE"]})')
        if args.closed_loop:
            from .examples import closed_loop
            code = closed_loop.main(out, env, bag, args.particles, args.rate, args.figure)
            print(f'\n[{PROG}] done in {time.monotonic() - started:.1f} s')
            return code
        models = {'both': ('odometry', 'velocity'), 'all': tuple(MODELS)}.get(
            args.model, (args.model,))
        code = 0
        for model in models:
            code = run_model(model, bag, out, env, args.rate, args.particles, info) or code
        print(f'\n[{PROG}] done in {time.monotonic() - started:.1f} s')
        return code

    return cli.run_tool(PROG, body)


if __name__ == '__main__':
    sys.exit(main())
