#!/usr/bin/env python3
"""
The node's own path over DDS (issue 18): small clouds against a pass-through floor, overload.

Processes and records as in :mod:`bench_e2e` (its driver, raw cloud subscriber and analysis).

* **Small clouds**: N = 500, 2 000 and 5 000 at 50 and 100 Hz odometry, odometry model, every
  message an update (``update_min_d = update_min_a = 0``, ``max_publish_rate = 0``),
  ``particlecloud`` and ``pose_estimate`` published. The floor is a pass-through rclpy node
  (``--role floor``): the node's QoS, a raw odometry subscription (as the node's: bytes, no
  message objects), and per message a pre-encoded PoseArray of the same N and a pre-encoded
  PoseWithCovarianceStamped, each stamped with the odometry's header stamp (one copy of the
  bytes), published as bytes. So the floor is what rclpy and DDS cost for the same traffic;
  the rest is the node's (deserialisation, handler, engine, estimate, encoding). Node and
  floor runs alternate (``ROUNDS`` pairs, the median of each figure), so load affects both.
  Figures: CPU per update (process CPU s/s over the run divided by the rate, ms) and median
  odometry-to-cloud latency; target within 1.5x of the floor. A second floor in the same
  rounds, the *lifecycle floor* (``--role floor --lifecycle``): the node itself, configured
  and active with the same parameters, its odometry callback replaced by the pass-through;
  so it has the node's services, parameters, subscriptions and event handlers, and measures
  what the executor costs any lifecycle node of this shape (the node's ratio to both). Each
  process spins as the node's ``main()`` does (``rclpy.spin``, no timeout timer): the plain
  floor with rclpy's ``SingleThreadedExecutor``, the lifecycle floor with the node's
  (:mod:`motion_model_ros.ros.executor`). A reference in the same rounds, not a floor
  (``--minimal``): the lifecycle floor doing the update in
  :func:`bench_node_stages.minimal_callback` (the odometry model's sampler, estimate and
  encoding in few numpy calls, without the node's checks, gates or bookkeeping): how close a
  node can come with numpy if its own path were that short.
* **Stages**: where the node's CPU per update goes, stage by stage, in-process
  (:mod:`bench_node_stages`), at the small-cloud sizes and the first rate.
* **Overload**: N = 10^5 at 50 Hz, ``OVERLOAD_RUNS`` runs: p90 / median latency per run
  (target <= 2 in every run: the node coalesces queued odometry instead of building a
  backlog), with the odometry messages coalesced. Its floor, in alternating runs: the
  transport alone (:mod:`bench_e2e`'s "DDS alone": the same 5.6 MB clouds published at the
  same rate without a node), p90 / median of publish -> arrival per run; its spread is the
  transport's, which no node can remove; and the transport with the least CPU a node needs per
  cloud (the publisher draws a sampler update's 3 N normal numbers first, timed from before
  them: the samplers' floor beside the transport). All three with Fast DDS's default
  transports, then the node's runs again with ``config/fastdds_single_host.xml`` (large
  shared-memory segments, the package's profile for single-host stacks).
* **cmd_vel bursts**: velocity model (no noise prefetch change: the defaults), N = 10^5,
  ``update_rate`` 10 Hz, a driver (``--role cmd_driver``) publishing ``geometry_msgs/Twist``
  at 1 kHz; latency from each grid time to its cloud (the node clock is the system clock),
  p90 / median per run, commands received by the node vs sent, clouds vs grid times. That
  the integrated motion equals the commanded one is a test (``test/engine/test_coalescing``,
  exact values with zero noise); here the figures are that nothing queues up.

Usage: ``python benchmarks/bench_node_path.py [--quick] [--duration S]
[--only small|stages|overload|cmd_vel] [--sizes N ...] [--rates HZ ...]``.
"""

import argparse
import math
import os
import sys
import tempfile
import time
from typing import Dict, List, Optional, Sequence, Tuple

import _common  # noqa: F401  (environment and sys.path first)
from _common import Figure, median, print_table  # noqa: I100
import bench_e2e
from bench_e2e import Scenario

SMALL = 'node path, small clouds (vs pass-through floor)'
OVERLOAD = 'node path, overload'
SMALL_SIZES = (500, 2_000, 5_000)
SMALL_RATES = (50.0, 100.0)
RATIO_TARGET = 1.5
#: The reference of the small-cloud runs: the lifecycle floor with the update's work done by
#: bench_node_stages.minimal_callback instead of the pass-through (floor_main --minimal).
MINIMAL = 'minimal reference'
#: Small-cloud runs: the node, the pass-through floor, the lifecycle floor (floor_main) and
#: the minimal reference.
KINDS = ('node', 'floor', 'lifecycle floor', MINIMAL)
SPREAD_TARGET = 2.0  # p90 / median latency
OVERLOAD_N = 100_000
OVERLOAD_RATE = 50.0
OVERLOAD_RUNS = 10
CMD_RATE = 1000.0
GRID_RATE = 10.0
HERE = os.path.abspath(__file__)


# --- the floor and the command driver --------------------------------------------------------

def floor_main(args: argparse.Namespace) -> int:
    """
    Pass-through: each odometry message (raw) -> a pre-encoded cloud and estimate, stamped.

    ``args.lifecycle``: the node itself (``MotionModelNode``, configured and active with the
    benchmark's parameters: its services, parameters, subscriptions, publishers and event
    handlers, so the executor's work per wake-up is the node's), with the odometry
    subscription's callback replaced by the pass-through: what any lifecycle node of this
    shape pays in rclpy.
    """
    import numpy as np
    import rclpy
    from geometry_msgs.msg import PoseArray, PoseWithCovarianceStamped
    from nav_msgs.msg import Odometry
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

    from motion_model_ros.ros.executor import make_executor
    from motion_model_ros.ros.cdr import (encode_pose_array,
                                          encode_pose_with_covariance_stamped)
    from motion_model_ros.ros.interface import CLOUD, ODOM, POSE_ESTIMATE, qos_profile
    rclpy.init()
    poses = np.random.default_rng(0).standard_normal((args.particles, 3))
    cloud = encode_pose_array(poses, 'odom', 0, 0)
    estimate = encode_pose_with_covariance_stamped(np.zeros(3), np.eye(6), 'odom', 0, 0)
    count = [0]
    if args.lifecycle:
        from rclpy.parameter import Parameter

        from motion_model_ros.ros.node import MotionModelNode
        node = MotionModelNode(parameter_overrides=[
            Parameter(name, value=value) for name, value in _small_parameters(
                args.particles).items()])
        assert node.autostart_transitions(), node.configure_error
        cloud_pub, pose_pub = node._cloud_pub, node._pose_pub  # lifecycle publishers
    else:
        node = rclpy.create_node(f'bench_floor_{os.getpid()}')
        cloud_pub = node.create_publisher(PoseArray, CLOUD.name, qos_profile(CLOUD))
        pose_pub = node.create_publisher(PoseWithCovarianceStamped, POSE_ESTIMATE.name,
                                         qos_profile(POSE_ESTIMATE))

    def on_odometry(data: bytes) -> None:
        stamp = data[4:12]  # header stamp after the encapsulation, as in every header
        cloud_pub.publish(cloud[:4] + stamp + cloud[12:])
        pose_pub.publish(estimate[:4] + stamp + estimate[12:])
        count[0] += 1

    if args.minimal:  # the reference: the update's work in a minimal numpy callback
        import bench_node_stages
        update = bench_node_stages.minimal_callback(args.particles, cloud_pub.publish,
                                                    pose_pub.publish)

        def on_odometry(data: bytes) -> None:  # noqa: F811 - the reference's instead
            update(data)
            count[0] += 1

    if args.lifecycle:
        node._inputs[0].callback = on_odometry  # the raw odom subscription (node._open_inputs)
    else:
        node.create_subscription(Odometry, ODOM.name, on_odometry, qos_profile(ODOM), raw=True)
    # spun as the node's main() spins it (rclpy's SIGINT handler ends the spin): the plain
    # floor with rclpy's executor, the lifecycle floor with the node's (ros.executor)
    executor = make_executor() if args.lifecycle else SingleThreadedExecutor()
    try:
        rclpy.spin(node, executor)
    except ExternalShutdownException:
        pass
    print(f'updates={count[0]}', flush=True)
    executor.shutdown()
    if args.lifecycle:
        node.engine.close()
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def _small_parameters(particles: int) -> Dict[str, object]:
    """Return the node's parameters in the small-cloud runs (:func:`bench_e2e.run_scenario`'s)."""
    return {'num_particles': particles, 'update_min_d': 0.0, 'update_min_a': 0.0,
            'max_publish_rate': 0.0, 'max_published_poses': 0, 'random_seed': 1,
            'fast_trig': False}


def cmd_driver_main(args: argparse.Namespace) -> int:
    """Publish Twist at ``args.rate``; write the grid times of the run as the 'sent' records."""
    import rclpy
    from geometry_msgs.msg import Twist
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    from motion_model_ros.ros.messages import NS, seconds_to_stamp
    rclpy.init()
    node = rclpy.create_node(f'bench_cmd_driver_{os.getpid()}')
    publisher = node.create_publisher(Twist, 'cmd_vel', QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.BEST_EFFORT))
    status, sent, published = 'ok', [], 0
    try:
        if not bench_e2e._wait_for(lambda: publisher.get_subscription_count() >= 1, 60.0):
            status = 'the node never subscribed to cmd_vel'
        elif not bench_e2e._wait_for(lambda: os.path.exists(args.ready), 60.0):
            status = 'the subscriber never matched the cloud publisher'
        message = Twist()
        message.linear.x, message.angular.z = 0.5, 0.2
        offset = time.time_ns() - time.monotonic_ns()  # node clock (system) -> monotonic
        warm_up = 1.0
        start = time.monotonic() + 0.2
        total = int(round((warm_up + args.duration) * args.rate))
        for k in range(total if status == 'ok' else 0):
            bench_e2e._sleep_until(start + k / args.rate)
            publisher.publish(message)
            published += 1
        end = time.time_ns()
        # the grid times of the measured part: each should give a cloud stamped with it
        first = math.ceil((start + warm_up + offset / 1e9) * GRID_RATE)
        last = math.floor(end / 1e9 * GRID_RATE) - 1  # processed by a later command
        for tick in range(first, last + 1):
            sec, nanosec = seconds_to_stamp(tick / GRID_RATE)
            stamp_ns = sec * NS + nanosec
            sent.append((stamp_ns, stamp_ns - offset))
        time.sleep(args.settle)
    finally:
        bench_e2e.finish_driver(args.out, node, status, sent, published)
    return 0 if status == 'ok' else 1


# --- scenarios ------------------------------------------------------------------------------

def _floor_command(particles: int, kind: str) -> List[str]:
    """Return the command of a floor process: ``kind`` one of :data:`KINDS` but the node."""
    return ([sys.executable, HERE, '--role', 'floor', '--particles', str(particles)]
            + (['--lifecycle'] if kind in ('lifecycle floor', MINIMAL) else [])
            + (['--minimal'] if kind == MINIMAL else []))


def run_small(duration: float, rounds: int, directory: str,
              sizes: Sequence[int] = SMALL_SIZES, rates: Sequence[float] = SMALL_RATES
              ) -> Tuple[List[Figure], Dict[str, dict]]:
    """Node vs floor, alternating, for every N and rate; return the figures and raw runs."""
    figures: List[Figure] = []
    raw: Dict[str, dict] = {}
    for rate in rates:
        for particles in sizes:
            scenario = Scenario(particles, rate)
            runs: Dict[str, List[Dict[str, float]]] = {kind: [] for kind in KINDS}
            for round_index in range(rounds):
                for kind in KINDS:
                    runs[kind].append(bench_e2e.run_scenario(
                        scenario, duration, directory,
                        node_command=(None if kind == 'node'
                                      else _floor_command(particles, kind)),
                        name=f'small_{kind.replace(" ", "_")}_{particles}_{rate:g}_'
                             f'{round_index}'))
            raw[scenario.label] = runs
            figures.extend(_small_figures(scenario, runs))
    return figures, raw


def _figure_of(runs: List[Dict[str, float]], key: str) -> float:
    values = [r[key] for r in runs if r.get('status_ok') == 1.0 and key in r]
    return median(values) if values else math.nan


def _small_figures(scenario: Scenario, runs: Dict[str, List[Dict[str, float]]]
                   ) -> List[Figure]:
    label = scenario.label
    cpu = {kind: _figure_of(runs[kind], 'cpu_per_s') / scenario.rate * 1e3 for kind in KINDS}
    latency = {kind: _figure_of(runs[kind], 'latency_median_ms') for kind in KINDS}
    updates = _figure_of(runs['node'], 'node_updates')
    expected = _figure_of(runs['node'], 'updates_expected')
    received = _figure_of(runs['node'], 'received')
    sent = _figure_of(runs['node'], 'sent')
    note = (f'median of {len(runs["node"])} node / floor / lifecycle-floor / reference runs '
            f'alternating; '
            f'node updates {updates:.0f} of {expected:.0f}, clouds received {received:.0f} of '
            f'{sent:.0f}')
    figures = []
    for what, values in (('CPU per update', cpu), ('odom -> cloud latency, median', latency)):
        value, floor, lifecycle = values['node'], values['floor'], values['lifecycle floor']
        ratio = value / floor if floor > 0 else math.nan
        lifecycle_ratio = value / lifecycle if lifecycle > 0 else math.nan
        figures.append(Figure(SMALL, f'{label}: node {what}', value, 'ms',
                              baseline='pass-through floor', baseline_value=floor,
                              ratio_label='x floor', ratio=ratio,
                              target=f'<= {RATIO_TARGET:g}x floor',
                              met=bool(ratio <= RATIO_TARGET),
                              note=f'{note}; lifecycle floor (the node with a pass-through '
                                   f'odometry callback) {lifecycle:.3g} ms: node '
                                   f'{lifecycle_ratio:.2f}x it, it {lifecycle / floor:.2f}x '
                                   'the floor'))
        # the floor that keeps the node from the target if it is not met: the same rounds
        figures.append(Figure(SMALL, f'{label}: node {what} vs the lifecycle floor', value,
                              'ms', baseline='lifecycle floor', baseline_value=lifecycle,
                              ratio_label='x lifecycle floor', ratio=lifecycle_ratio,
                              note=f'the lifecycle floor is {lifecycle / floor:.2f}x the '
                                   'pass-through floor (the executor and entities of a '
                                   'lifecycle node of this shape)'))
        minimal = values[MINIMAL]
        figures.append(Figure(SMALL, f'{label}: {MINIMAL} {what}', minimal, 'ms',
                              baseline='pass-through floor', baseline_value=floor,
                              ratio_label='x floor',
                              ratio=minimal / floor if floor > 0 else math.nan,
                              note=f'the lifecycle floor doing the update in '
                                   f'bench_node_stages.minimal_callback (no checks, gates or '
                                   f'bookkeeping; not a floor): the node is '
                                   f'{value / minimal:.2f}x it'))
    return figures


SINGLE_HOST_PROFILE = os.path.join(os.path.dirname(HERE), '..', 'config',
                                   'fastdds_single_host.xml')


def run_overload(duration: float, runs: int, directory: str
                 ) -> Tuple[List[Figure], Dict[str, list]]:
    """
    N = 10^5 at 50 Hz, ``runs`` times: p90 / median latency of each run; its floors.

    With the default transports, node, transport-alone and transport-with-draws runs
    alternate; then the node again with the single-host profile.
    """
    scenario = Scenario(OVERLOAD_N, OVERLOAD_RATE)
    alone = Scenario(OVERLOAD_N, OVERLOAD_RATE, dds_only=True)
    with_draws = Scenario(OVERLOAD_N, OVERLOAD_RATE, dds_only=True, draws=True)
    results, floors, draw_floors, single_host = [], [], [], []
    previous = os.environ.pop('FASTRTPS_DEFAULT_PROFILES_FILE', None)
    try:
        for k in range(runs):
            results.append(bench_e2e.run_scenario(scenario, duration, directory,
                                                  name=f'overload_{k}'))
            floors.append(bench_e2e.run_scenario(alone, duration, directory,
                                                 name=f'overload_dds_{k}'))
            draw_floors.append(bench_e2e.run_scenario(with_draws, duration, directory,
                                                      name=f'overload_dds_draws_{k}'))
        os.environ['FASTRTPS_DEFAULT_PROFILES_FILE'] = os.path.abspath(SINGLE_HOST_PROFILE)
        for k in range(runs):
            single_host.append(bench_e2e.run_scenario(scenario, duration, directory,
                                                      name=f'overload_shm_{k}'))
    finally:
        os.environ.pop('FASTRTPS_DEFAULT_PROFILES_FILE', None)
        if previous is not None:
            os.environ['FASTRTPS_DEFAULT_PROFILES_FILE'] = previous
    label = f'{scenario.label}, odometry model'
    floor = _spread_figure(f'{alone.label}, Fast DDS defaults', floors, '')
    draw_floor = _spread_figure(f'{with_draws.label}, Fast DDS defaults', draw_floors, '')
    for figure in (floor, draw_floor):
        figure.target, figure.met = '', None
    worst_floor = max((floor, draw_floor), key=lambda figure: figure.value)
    node = _spread_figure(f'{label}, Fast DDS defaults', results, 'odometry messages coalesced')
    node.baseline = ('transport alone' if worst_floor is floor
                     else 'transport with the draws') + ', worst run'
    node.baseline_value = worst_floor.value
    node.ratio_label, node.ratio = 'x its spread', node.value / worst_floor.value
    if not node.met and worst_floor.value > SPREAD_TARGET:
        node.note = (f'{node.baseline} {worst_floor.value:.2f} x: above {SPREAD_TARGET:g} '
                     'without a node too; ') + node.note
    return [floor, draw_floor, node,
            _spread_figure(f'{label}, config/fastdds_single_host.xml', single_host,
                           'odometry messages coalesced')], {
        'default': results, 'dds_alone': floors, 'dds_with_draws': draw_floors,
        'single_host': single_host}


def run_cmd_vel(duration: float, runs: int, directory: str) -> Tuple[List[Figure], list]:
    """Velocity model, N = 10^5, Twist at 1 kHz: grid time -> cloud latency, per run."""
    scenario = Scenario(OVERLOAD_N, GRID_RATE)
    parameters = {'model': 'velocity', 'update_rate': GRID_RATE,
                  'initial_pose_from_odom': False}
    driver = [sys.executable, HERE, '--role', 'cmd_driver', '--rate', str(CMD_RATE),
              '--duration', str(duration), '--settle', '3.0']
    results = [bench_e2e.run_scenario(scenario, duration, directory, parameters=parameters,
                                      driver_command=driver, name=f'cmd_vel_{k}')
               for k in range(runs)]
    label = (f'velocity model, N={OVERLOAD_N:.0e}, cmd_vel at {CMD_RATE:g} Hz, grid '
             f'{GRID_RATE:g} Hz').replace('e+0', 'e')
    return [_spread_figure(label, results, 'commands coalesced')], results


def _spread_figure(label: str, results: List[Dict[str, float]], coalesced: str) -> Figure:
    ok = [r for r in results if r.get('status_ok') == 1.0 and 'latency_median_ms' in r]
    spreads = [r['latency_p90_ms'] / r['latency_median_ms'] for r in ok]
    per_run = ', '.join(f'{s:.2f}' for s in spreads)
    medians = ', '.join(f'{r["latency_median_ms"]:.1f}' for r in ok)
    extra = ', '.join(f'{r.get("coalesced", math.nan):.0f}' for r in ok)
    received = sum(r['received'] for r in ok)
    sent = sum(r['sent'] for r in ok)
    note = f'p90/median per run: {per_run}; medians (ms): {medians}; '
    if coalesced:
        note += f'{coalesced} per run: {extra}; '
    note += f'clouds received {received:.0f} of {sent:.0f}'
    if coalesced and ok and 'inputs_received' in ok[0]:  # a node's runs
        note += '; input messages received / sent: ' + ', '.join(
            f'{r["inputs_received"]:.0f}/{r["inputs_sent"]:.0f}' for r in ok)
    worst = max(spreads) if spreads else math.nan
    return Figure(OVERLOAD, f'{label}: latency p90 / median, worst of {len(results)} runs',
                  worst, 'x', target=f'<= {SPREAD_TARGET:g} in every run',
                  met=bool(len(ok) == len(results) and worst <= SPREAD_TARGET), note=note)


def run(quick: bool = False, duration: Optional[float] = None,
        only: Sequence[str] = ('small', 'stages', 'overload', 'cmd_vel'),
        sizes: Sequence[int] = SMALL_SIZES, rates: Sequence[float] = SMALL_RATES
        ) -> Tuple[List[Figure], Dict[str, object]]:
    """Run the chosen parts; return the table's figures and the raw results."""
    duration = duration or (3.0 if quick else 8.0)
    figures: List[Figure] = []
    raw: Dict[str, object] = {}
    with tempfile.TemporaryDirectory(prefix='motion_model_node_path_') as directory:
        if 'small' in only:
            part, raw['small'] = run_small(duration, 1 if quick else 2, directory, sizes, rates)
            figures += part
        if 'stages' in only:  # where the CPU per update goes (bench_node_stages)
            import bench_node_stages
            figures += bench_node_stages.run(sizes, rates[0], 100 if quick else 200)
        if 'overload' in only:
            part, raw['overload'] = run_overload(duration, 3 if quick else OVERLOAD_RUNS,
                                                 directory)
            figures += part
        if 'cmd_vel' in only:
            part, raw['cmd_vel'] = run_cmd_vel(duration, 2 if quick else 5, directory)
            figures += part
    return figures, raw


def main(argv=None) -> int:
    """Run the benchmark (or one of its helper processes)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--quick', action='store_true')
    parser.add_argument('--duration', type=float, default=None)
    parser.add_argument('--only', action='append',
                        choices=('small', 'stages', 'overload', 'cmd_vel'))
    parser.add_argument('--sizes', type=int, nargs='+', default=list(SMALL_SIZES),
                        help='small clouds: the particle counts')
    parser.add_argument('--rates', type=float, nargs='+', default=list(SMALL_RATES),
                        help='small clouds: the odometry rates (Hz)')
    parser.add_argument('--role', choices=('floor', 'cmd_driver'), help=argparse.SUPPRESS)
    parser.add_argument('--particles', type=int, help=argparse.SUPPRESS)
    parser.add_argument('--lifecycle', action='store_true', help=argparse.SUPPRESS)
    parser.add_argument('--minimal', action='store_true', help=argparse.SUPPRESS)
    parser.add_argument('--rate', type=float, help=argparse.SUPPRESS)
    parser.add_argument('--settle', type=float, default=3.0, help=argparse.SUPPRESS)
    parser.add_argument('--ready', help=argparse.SUPPRESS)
    parser.add_argument('--out', help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.role == 'floor':
        return floor_main(args)
    if args.role == 'cmd_driver':
        return cmd_driver_main(args)
    figures, _ = run(args.quick, args.duration,
                     args.only or ('small', 'stages', 'overload', 'cmd_vel'),
                     args.sizes, args.rates)
    print_table(figures)
    return 0


if __name__ == '__main__':
    sys.exit(main())
