#!/usr/bin/env python3
"""
Soak test of ``motion_model_node``: odometry at a fixed rate for minutes, some of it garbage.

Starts the node as a subprocess (odometry model, every message an update:
``update_min_d = update_min_a = 0``) and, in this process, a driver that publishes
``nav_msgs/Odometry`` along a circle at ``--rate`` Hz, replaces every ``--bad-every``-th
message with bad input (a NaN pose, a zero quaternion, truncated CDR bytes, a position beyond
range; none of them resets the cloud), and subscribes to ``particlecloud`` (raw bytes: the
stamp, the pose count and the finiteness of every number are checked without building
message objects). Every ``--sample`` seconds it reads the node's resident memory and CPU
time from /proc.

Reported (printed, and written as JSON with ``--json``): messages sent, updates done by the
node, updates dropped (odometry messages the node never processed: its best-effort queue
overflowed while it was busy; odometry is cumulative, so no motion is lost, the next update
covers it), clouds received and lost, the latency from publishing an odometry message to
receiving the cloud stamped with it (percentiles), the node's VmRSS at the start (after the
warm-up) and the end and its maximum, its CPU use, its warning counts and its exit status.

DDS stays on this machine: ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and a
``ROS_DOMAIN_ID`` (``--domain-id``, default: the environment's, else 67) are set before
anything starts. The exit status is 0 when the node stayed up, published only finite clouds
of the right size, did updates and stopped cleanly, 1 otherwise.

Usage::

    scripts/soak.py                      # 10 min, 50 Hz, 100 000 particles
    scripts/soak.py --minutes 0.5        # smoke run
    scripts/soak.py --minutes 3 --json soak.json
"""

import argparse
import datetime
import json
import os
from pathlib import Path
import platform
import re
import signal
import struct
import subprocess
import sys
import tempfile
import threading
import time
from typing import Any, Dict, List, Optional, Sequence

REPO = Path(__file__).resolve().parents[1]
NAMESPACE = '/soak'
BAD_KINDS = ('nan_pose', 'zero_quaternion', 'truncated_cdr', 'out_of_range_pose')


def parse_arguments(argv: Optional[Sequence[str]] = None) -> argparse.Namespace:
    """Return the command line options."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--minutes', type=float, default=10.0,
                        help='duration of the driven run (default 10; 0.5 for a smoke run)')
    parser.add_argument('--rate', type=float, default=50.0, help='odometry rate, Hz')
    parser.add_argument('--particles', type=int, default=100000, help='num_particles')
    parser.add_argument('--max-poses', type=int, default=0,
                        help='max_published_poses of the node (0: publish every particle); '
                        'a small value separates the update cost from moving 5.6 MB clouds')
    parser.add_argument('--bad-every', type=int, default=25,
                        help='every N-th message is bad input (0: none)')
    parser.add_argument('--warmup', type=float, default=5.0,
                        help='seconds before the start figures are taken')
    parser.add_argument('--sample', type=float, default=5.0,
                        help='seconds between memory samples and progress lines')
    parser.add_argument('--domain-id', type=int,
                        default=int(os.environ.get('ROS_DOMAIN_ID') or 67))
    parser.add_argument('--json', type=Path, help='write the figures to this file')
    parser.add_argument('--quiet', action='store_true', help='no progress lines')
    args = parser.parse_args(argv)
    if args.minutes < 0 or args.rate <= 0 or args.particles < 1:
        parser.error('--minutes >= 0, --rate > 0 and --particles >= 1 please')
    return args


def local_dds_environment(domain_id: int) -> None:
    """Keep DDS on this machine, in ``domain_id``, before rclpy or the node starts."""
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ['ROS_DOMAIN_ID'] = str(domain_id)
    os.environ.pop('ROS_STATIC_PEERS', None)
    os.environ.pop('ROS_LOCALHOST_ONLY', None)
    os.environ['ROS_PYTHON_CHECK_FIELDS'] = '1'
    os.environ.setdefault('ROS_LOG_DIR', tempfile.mkdtemp(prefix='motion_model_soak_log_'))


def process_figures(pid: int) -> Dict[str, float]:
    """Return VmRSS (MiB) and CPU time (s, user + system) of process ``pid`` from /proc."""
    figures = {}
    with open(f'/proc/{pid}/status') as handle:
        for line in handle:
            if line.startswith('VmRSS:'):
                figures['rss_mib'] = int(line.split()[1]) / 1024.0
    with open(f'/proc/{pid}/stat') as handle:
        fields = handle.read().rsplit(')', 1)[1].split()
    ticks = os.sysconf('SC_CLK_TCK')
    figures['cpu_s'] = (int(fields[11]) + int(fields[12])) / ticks
    return figures


def percentiles(values: List[float]) -> Dict[str, Optional[float]]:
    """Return p50, p90, p99, p99.9 and max of ``values`` (s) in milliseconds."""
    import numpy as np
    if not values:
        return {key: None for key in ('p50', 'p90', 'p99', 'p99_9', 'max')}
    array = np.asarray(values) * 1e3
    return {'p50': float(np.percentile(array, 50)), 'p90': float(np.percentile(array, 90)),
            'p99': float(np.percentile(array, 99)), 'p99_9': float(np.percentile(array, 99.9)),
            'max': float(array.max())}


def machine() -> Dict[str, Any]:
    """Describe the machine the figures were measured on."""
    model = ''
    try:
        with open('/proc/cpuinfo') as handle:
            model = next((line.split(':', 1)[1].strip() for line in handle
                          if line.startswith('model name')), '')
    except OSError:
        pass
    memory = ''
    try:
        with open('/proc/meminfo') as handle:
            memory = f'{int(handle.readline().split()[1]) / 2 ** 20:.1f} GiB'
    except OSError:
        pass
    return {'cpu': model, 'cores': os.cpu_count(), 'memory': memory,
            'system': platform.platform(), 'python': platform.python_version(),
            'load_average_at_start': os.getloadavg()}


class CloudMonitor:
    """Raw particlecloud subscriber: stamps, receipt times and checks, without decoding."""

    def __init__(self, particles: int) -> None:
        self.particles = particles
        self.lock = threading.Lock()
        self.received = 0
        self.bad = 0  # non-finite numbers, wrong count or truncated
        self.arrivals: Dict[tuple, float] = {}  # stamp -> monotonic time of receipt

    def __call__(self, data: bytes) -> None:
        import numpy as np

        from motion_model_ros.ros.cdr import pose_array_layout
        now = time.monotonic()
        ok = False
        stamp = None
        try:
            sec, nanosec, string_size = struct.unpack_from('<iII', data, 4)
            stamp = (sec, nanosec)
            count_offset, _, _ = pose_array_layout(string_size - 1, 0)
            (count,) = struct.unpack_from('<I', data, count_offset)
            _, poses_offset, total = pose_array_layout(string_size - 1, count)
            if count == self.particles and len(data) >= total:
                values = np.frombuffer(data, np.float64, 7 * count, poses_offset)
                ok = bool(np.isfinite(values).all())
        except (struct.error, ValueError):
            ok = False
        with self.lock:
            self.received += 1
            self.bad += not ok
            if stamp is not None:
                self.arrivals[stamp] = now


def start_node(args: argparse.Namespace, log_path: Path) -> subprocess.Popen:
    """Start the node under test; its output goes to ``log_path``."""
    parameters = {'num_particles': args.particles, 'update_min_d': 0.0, 'update_min_a': 0.0,
                  'random_seed': 1, 'max_published_poses': args.max_poses}
    command = [sys.executable, '-m', 'motion_model_ros.ros.node', '--ros-args',
               '-r', f'__ns:={NAMESPACE}']
    for name, value in parameters.items():
        command += ['-p', f'{name}:={value}']
    env = dict(os.environ, RCUTILS_LOGGING_BUFFERED_STREAM='0', RCUTILS_COLORIZED_OUTPUT='0',
               PYTHONPATH=os.pathsep.join([str(REPO)] + [p for p in [os.environ.get(
                   'PYTHONPATH')] if p]))
    log = open(log_path, 'w')
    return subprocess.Popen(command, cwd=str(REPO), env=env, stdin=subprocess.DEVNULL,
                            stdout=log, stderr=subprocess.STDOUT)


def node_statistics(output: str) -> Dict[str, Any]:
    """Parse the node's statistics line (logged at shutdown)."""
    match = re.search(r'statistics\]: (.*); warnings: (.*)', output)
    if not match:
        return {}
    stats = {k: int(v) for k, v in re.findall(r'(\w+)=(\d+)', match.group(1))}
    warnings = {} if match.group(2).strip() == 'none' else {
        k: int(v) for k, v in re.findall(r'(\w+)=(\d+)', match.group(2))}
    return {'stats': stats, 'warnings': warnings}


def run(args: argparse.Namespace) -> Dict[str, Any]:
    """Run the soak and return its figures."""
    import math

    from geometry_msgs.msg import PoseArray
    from nav_msgs.msg import Odometry
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from rclpy.serialization import serialize_message
    from rclpy.signals import SignalHandlerOptions

    started_at = datetime.datetime.now(datetime.timezone.utc)
    log_path = Path(tempfile.mkstemp(prefix='motion_model_soak_node_', suffix='.log')[1])
    node_process = start_node(args, log_path)
    context = Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    driver = rclpy.create_node('soak_driver', namespace=NAMESPACE, context=context)
    publisher = driver.create_publisher(
        Odometry, 'odom', QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                                     reliability=ReliabilityPolicy.BEST_EFFORT))
    published = args.particles if args.max_poses <= 0 else min(args.particles, args.max_poses)
    monitor = CloudMonitor(published)
    driver.create_subscription(
        PoseArray, 'particlecloud', monitor,
        QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                   reliability=ReliabilityPolicy.RELIABLE), raw=True)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(driver)

    def spin() -> None:
        while context.ok():
            try:
                executor.spin_once(timeout_sec=0.05)
            except Exception:  # the context was shut down while waiting
                break
    spinner = threading.Thread(target=spin, daemon=True)
    spinner.start()

    figures: Dict[str, Any] = {'started': started_at.isoformat(timespec='seconds'),
                               'machine': machine(), 'parameters': {
                                   'minutes': args.minutes, 'rate_hz': args.rate,
                                   'particles': args.particles, 'bad_every': args.bad_every,
                                   'max_published_poses': args.max_poses}}
    samples: List[Dict[str, float]] = []
    sent: Dict[tuple, float] = {}  # stamp of a good message -> monotonic time of publishing
    good = bad = 0
    bad_kinds = {kind: 0 for kind in BAD_KINDS}
    latencies: List[float] = []
    alive = True
    try:
        deadline = time.monotonic() + 30.0
        while publisher.get_subscription_count() == 0 or driver.count_publishers(
                f'{NAMESPACE}/particlecloud') == 0:
            if time.monotonic() > deadline or node_process.poll() is not None:
                raise RuntimeError('the node did not come up:\n' + log_path.read_text())
            time.sleep(0.1)
        time.sleep(1.0)

        v, omega = 0.5, 0.2  # a circle of 2.5 m radius
        pose = [0.0, 0.0, 0.0]
        period = 1.0 / args.rate
        warmup_end = time.monotonic() + args.warmup
        end = warmup_end + 60.0 * args.minutes
        next_send = next_sample = time.monotonic()
        start_figures = None
        index = 0
        while True:
            now = time.monotonic()
            if now >= end:
                break
            if node_process.poll() is not None:
                alive = False
                break
            if now >= next_sample:
                sample = process_figures(node_process.pid)
                sample['t'] = now - warmup_end
                samples.append(sample)
                if start_figures is None and now >= warmup_end:
                    start_figures = sample
                next_sample += args.sample
                if not args.quiet:
                    with monitor.lock:
                        received = monitor.received
                    print(f'[soak] t={sample["t"]:7.1f} s  sent={good:6d}  clouds={received:6d}'
                          f'  rss={sample["rss_mib"]:7.1f} MiB', flush=True)
            pose = [pose[0] + v * period * math.cos(pose[2]),
                    pose[1] + v * period * math.sin(pose[2]), pose[2] + omega * period]
            msg = Odometry()
            msg.header.frame_id = 'odom'
            msg.child_frame_id = 'base_link'
            sec, nanosec = divmod(time.time_ns(), 1_000_000_000)
            msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
            msg.pose.pose.position.x, msg.pose.pose.position.y = pose[0], pose[1]
            msg.pose.pose.orientation.z = math.sin(pose[2] / 2.0)
            msg.pose.pose.orientation.w = math.cos(pose[2] / 2.0)
            msg.twist.twist.linear.x, msg.twist.twist.angular.z = v, omega
            index += 1
            if args.bad_every and index % args.bad_every == 0:
                kind = BAD_KINDS[(index // args.bad_every) % len(BAD_KINDS)]
                bad_kinds[kind] += 1
                bad += 1
                if kind == 'nan_pose':
                    msg.pose.pose.position.x = math.nan
                elif kind == 'zero_quaternion':
                    msg.pose.pose.orientation.z = msg.pose.pose.orientation.w = 0.0
                elif kind == 'out_of_range_pose':
                    msg.pose.pose.position.y = 1e12
                if kind == 'truncated_cdr':
                    publisher.publish(serialize_message(msg)[:37])
                else:
                    publisher.publish(msg)
            else:
                sent_at = time.monotonic()
                publisher.publish(msg)
                if now >= warmup_end:
                    sent[(sec, nanosec)] = sent_at
                good += 1
            next_send += period
            delay = next_send - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            elif delay < -1.0:  # far behind (the machine is loaded): do not burst to catch up
                next_send = time.monotonic()
        time.sleep(1.0)  # clouds in flight
        end_figures = process_figures(node_process.pid) if node_process.poll() is None else {}
        if end_figures:
            end_figures['t'] = time.monotonic() - warmup_end
            samples.append(end_figures)
        with monitor.lock:
            arrivals = dict(monitor.arrivals)
            figures['clouds_received'] = monitor.received
            figures['clouds_bad'] = monitor.bad
        latencies = [arrivals[stamp] - t for stamp, t in sent.items() if stamp in arrivals]
        duration = samples[-1]['t'] if samples else 0.0
        figures.update({
            'duration_s': duration,
            'messages_good': good, 'messages_bad': bad, 'bad_kinds': bad_kinds,
            'rate_achieved_hz': (good + bad) / max(1e-9, args.warmup + duration),
            'measured_messages': len(sent), 'measured_updates': len(latencies),
            'latency_ms': percentiles(latencies),
            'rss_mib': {'first': samples[0]['rss_mib'] if samples else None,
                        'start': (start_figures or {}).get('rss_mib'),
                        'end': end_figures.get('rss_mib'),
                        'max': max(s['rss_mib'] for s in samples) if samples else None},
            'node_cpu_percent': (100.0 * (end_figures['cpu_s'] - start_figures['cpu_s'])
                                 / max(1e-9, end_figures['t'] - start_figures['t'])
                                 if end_figures and start_figures else None),
            'rss_samples': [(round(s['t'], 1), round(s['rss_mib'], 1)) for s in samples],
        })
    finally:
        if node_process.poll() is None:
            node_process.send_signal(signal.SIGINT)
            try:
                node_process.wait(30)
            except subprocess.TimeoutExpired:
                node_process.kill()
                node_process.wait()
        else:
            alive = False
        context.try_shutdown()
        spinner.join(5.0)
        executor.shutdown()
        driver.destroy_node()
    output = log_path.read_text(errors='replace')
    statistics = node_statistics(output)
    stats = statistics.get('stats', {})
    figures.update({
        'node_alive_throughout': alive, 'node_exit_code': node_process.returncode,
        'node_traceback': 'Traceback' in output, 'node_log': str(log_path),
        'updates_done': stats.get('updates'), 'node_statistics': stats,
        'node_warnings': statistics.get('warnings', {}),
    })
    if stats:  # the first good message only anchors the cloud: every later one may update
        figures['updates_dropped'] = good - 1 - stats['updates']
        figures['clouds_lost'] = stats.get('clouds_published', 0) - figures['clouds_received']
    return figures


def passed(figures: Dict[str, Any]) -> bool:
    """Whether the node stayed up, stayed finite, did work and stopped cleanly."""
    return bool(figures.get('node_alive_throughout') and figures.get('node_exit_code') == 0
                and not figures.get('node_traceback') and figures.get('clouds_bad') == 0
                and (figures.get('updates_done') or 0) > 0
                and figures.get('measured_updates', 0) > 0)


def summary(figures: Dict[str, Any]) -> str:
    """Return the figures as a few readable lines."""
    latency = figures.get('latency_ms', {})
    rss = figures.get('rss_mib', {})

    def ms(key: str) -> str:
        value = latency.get(key)
        return '-' if value is None else f'{value:.1f}'
    parameters = figures['parameters']
    return '\n'.join([
        f"soak: {figures.get('duration_s', 0.0) / 60:.2f} min at {parameters['rate_hz']:g} Hz "
        f"(achieved {figures.get('rate_achieved_hz', 0.0):.1f}), "
        f"{parameters['particles']} particles"
        + (f" ({parameters['max_published_poses']} published)"
           if parameters['max_published_poses'] else ''),
        f"messages: {figures.get('messages_good')} good, {figures.get('messages_bad')} bad "
        f"{figures.get('bad_kinds')}",
        f"updates: {figures.get('updates_done')} done, {figures.get('updates_dropped')} dropped;"
        f" clouds: {figures.get('clouds_received')} received, {figures.get('clouds_lost')} lost,"
        f" {figures.get('clouds_bad')} bad",
        f"latency (ms): p50 {ms('p50')}, p90 {ms('p90')}, p99 {ms('p99')}, "
        f"p99.9 {ms('p99_9')}, max {ms('max')}",
        f"node VmRSS (MiB): first {rss.get('first')}, start {rss.get('start')}, "
        f"end {rss.get('end')}, max {rss.get('max')}; CPU "
        f"{figures.get('node_cpu_percent') or 0.0:.0f} % of a core",
        f"node: alive {figures.get('node_alive_throughout')}, exit "
        f"{figures.get('node_exit_code')}, warnings {figures.get('node_warnings')}",
        f"result: {'PASS' if passed(figures) else 'FAIL'}",
    ])


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run the soak; print (and optionally save) the figures; return the exit status."""
    args = parse_arguments(argv)
    local_dds_environment(args.domain_id)  # before anything that may start DDS
    sys.path.insert(0, str(REPO))
    figures = run(args)
    print(summary(figures), flush=True)
    if args.json:
        args.json.write_text(json.dumps(figures, indent=2) + '\n')
    return 0 if passed(figures) else 1


if __name__ == '__main__':
    sys.exit(main())
