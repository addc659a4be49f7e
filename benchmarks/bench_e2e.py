#!/usr/bin/env python3
"""
End-to-end benchmark over DDS on localhost: odometry in, particle cloud out, three processes.

* the node under test: ``python -m motion_model_ros.ros.node --ros-args -p ...`` (odometry model,
  ``update_min_d = update_min_a = 0`` so that every odometry message is an update,
  ``max_publish_rate = 0`` so that every update is published);
* a driver process publishing ``nav_msgs/Odometry`` on ``odom`` at the target rate, each
  message with a unique header stamp, recording when it published each one;
* a subscriber process taking ``particlecloud`` raw (``raw=True``: serialised bytes, no
  message objects), reading only the header stamp bytes, recording when each cloud arrived.

Per scenario: latency from an odometry message's publication to the arrival of the cloud
with its stamp (median, p90, max), odometry messages sent vs updates made vs clouds
received, how far behind the node is at the end (messages not yet answered when the last
odometry message went out, and how long after it its cloud arrived), the node process's CPU
use (user + sys seconds per second, from /proc/PID/stat) and its peak memory (VmHWM from
/proc/PID/status) per particle. The node sustains the rate if every odometry message went into
an update (its own, or the next one when it queued behind another: ``coalesce_backlog``),
at least 99% of the clouds arrived and the latency did not grow by more than two
periods from the first fifth of the run to the last. "DDS alone" scenarios publish the same
clouds without a node (each encoded with its stamp, the latency timed from after the encoding):
the transport's share of the latency. With ``draws`` the publisher first draws the 3 N normal
numbers of a sampler update (the samplers' floor) and the latency is timed from before them:
the transport with the least CPU work a node must do per cloud.

All processes run with ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and the benchmark's
``ROS_DOMAIN_ID`` (``MOTION_MODEL_TEST_DOMAIN`` or a fresh one, see ``_common.py``). Usage:
``python benchmarks/bench_e2e.py [--quick] [--scenario N:RATE[:MAX_POSES[:fast]]] ...``.
"""

import argparse
from dataclasses import dataclass
import json
import math
import os
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time
from typing import Dict, List, Optional, Sequence, Tuple

import _common  # noqa: F401  (environment and sys.path first)
from _common import Figure, median, percentile, print_table, REPO_ROOT  # noqa: I100

SECTION = 'end to end (DDS)'
HERE = os.path.dirname(os.path.abspath(__file__))
CLK_TCK = os.sysconf('SC_CLK_TCK')
STAMP_BASE_SEC = 1_000_000  # synthetic header stamps: base + k / rate
LATENCY_TARGET_MS = 15.0


@dataclass(frozen=True)
class Scenario:
    """One end-to-end configuration."""

    particles: int
    rate: float  # odometry messages per second
    max_published_poses: int = 0  # 0: all
    fast_trig: bool = False
    target_latency: bool = False  # whether the 15 ms median latency target applies
    dds_only: bool = False  # no node: clouds encoded and published raw at the rate
    # with dds_only: 3 N normal draws (the samplers' floor) before each cloud is encoded, the
    # latency timed from before them (as a node's from its odometry's receipt)
    draws: bool = False
    # the subscriber's glibc keeps freed memory (RECEIVER_TUNABLES): no page faults per cloud
    subscriber_keeps_memory: bool = False

    @property
    def label(self) -> str:
        """Short description for the table."""
        text = f'N={self.particles:.0e} @ {self.rate:g} Hz'.replace('e+0', 'e')
        if self.dds_only:
            text = 'DDS alone, ' + text.replace('N=', 'clouds of ') + (
                ' (no node; 3N normal draws before each)' if self.draws else ' (no node)')
            return text + (', subscriber keeps freed memory' if self.subscriber_keeps_memory
                           else '')
        if self.max_published_poses:
            text += f', {self.max_published_poses} poses published'
        if self.fast_trig:
            text += ', fast_trig'
        if self.subscriber_keeps_memory:
            text += ', subscriber keeps freed memory'
        return text


SCENARIOS = (
    Scenario(100_000, 50.0, target_latency=True),
    Scenario(1_000_000, 10.0),
    Scenario(1_000_000, 10.0, max_published_poses=10_000),
)


# --- the driver and subscriber processes ----------------------------------------------------

def _wait_for(condition, timeout: float, spin=None) -> bool:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            return False
        if spin is not None:
            spin(0.05)
        else:
            time.sleep(0.05)
    return True


def finish_driver(path: str, node, status: str, sent: list, published: int) -> None:
    """Write a driver's record (its status and what it sent) to ``path``; close its node."""
    import rclpy
    with open(path, 'w') as out:
        json.dump({'status': status, 'sent': sent, 'published': published}, out)
    node.destroy_node()
    rclpy.try_shutdown()


def _sleep_until(due: float) -> None:
    """Sleep until ``time.monotonic()`` reaches ``due``: coarse first, the last 2 ms finely."""
    while True:
        left = due - time.monotonic()
        if left <= 0.0:
            return
        time.sleep(min(left, 0.002) if left < 0.004 else left - 0.002)


def driver_main(args: argparse.Namespace) -> int:
    """Publish odometry at ``args.rate`` for ``args.duration`` s; write what was sent."""
    import rclpy
    from nav_msgs.msg import Odometry
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    rclpy.init()
    node = rclpy.create_node(f'bench_driver_{os.getpid()}')
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=20,
                     reliability=ReliabilityPolicy.BEST_EFFORT)
    publisher = node.create_publisher(Odometry, 'odom', qos)
    sent = []
    published = 0
    status = 'ok'
    try:
        if not _wait_for(lambda: publisher.get_subscription_count() >= 1, 60.0):
            status = 'the node never subscribed to odom'
        elif not _wait_for(lambda: os.path.exists(args.ready), 60.0):
            status = 'the subscriber never matched the cloud publisher'
        period = 1.0 / args.rate
        speed = 0.5  # m/s forward, turning at 0.2 rad/s: every message moves the robot
        message = Odometry()
        message.header.frame_id = 'odom'
        message.child_frame_id = 'base_link'
        total = int(round(args.duration * args.rate))
        warm_up = max(5, int(args.rate))  # one second: the first message anchors the cloud
        start = time.monotonic() + 0.2
        for k in range(warm_up + total if status == 'ok' else 0):
            _sleep_until(start + k * period)
            t = k * period
            yaw = 0.2 * t
            stamp_ns = STAMP_BASE_SEC * 1_000_000_000 + int(round(t * 1e9))
            message.header.stamp.sec, message.header.stamp.nanosec = divmod(stamp_ns,
                                                                            1_000_000_000)
            message.pose.pose.position.x = speed * t * math.cos(0.1 * t)
            message.pose.pose.position.y = speed * t * math.sin(0.1 * t)
            message.pose.pose.orientation.z = math.sin(yaw / 2.0)
            message.pose.pose.orientation.w = math.cos(yaw / 2.0)
            message.twist.twist.linear.x = speed
            message.twist.twist.angular.z = 0.2
            published_at = time.monotonic_ns()
            publisher.publish(message)
            published += 1
            if k >= warm_up:
                sent.append((stamp_ns, published_at))
        time.sleep(args.settle)
    finally:
        finish_driver(args.out, node, status, sent, published)
    return 0 if status == 'ok' else 1


def cloud_publisher_main(args: argparse.Namespace) -> int:
    """Publish a pre-encoded cloud of ``args.particles`` poses at ``args.rate``, no node."""
    import numpy as np
    import rclpy
    from geometry_msgs.msg import PoseArray
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    from motion_model_ros.ros.cdr import encode_pose_array
    rclpy.init()
    node = rclpy.create_node(f'bench_cloud_publisher_{os.getpid()}')
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5,  # as the node's cloud
                     reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.VOLATILE)
    publisher = node.create_publisher(PoseArray, 'particlecloud', qos)
    poses = np.random.default_rng(0).standard_normal((args.particles, 3))
    rng = np.random.default_rng(1)
    noise = np.empty(3 * args.particles) if args.draws else None
    sent = []
    status = 'ok'
    try:
        if not _wait_for(lambda: os.path.exists(args.ready), 60.0):
            status = 'the subscriber never matched the cloud publisher'
        total = int(round(args.duration * args.rate))
        warm_up = max(5, int(args.rate))
        start = time.monotonic() + 0.2
        for k in range(warm_up + total if status == 'ok' else 0):
            _sleep_until(start + k / args.rate)
            stamp_ns = STAMP_BASE_SEC * 1_000_000_000 + k
            if noise is not None:  # the samplers' floor, timed as a node's update
                published_at = time.monotonic_ns()
                rng.standard_normal(out=noise)
            data = encode_pose_array(poses, 'odom', *divmod(stamp_ns, 1_000_000_000))
            if noise is None:
                published_at = time.monotonic_ns()
            publisher.publish(data)
            if k >= warm_up:
                sent.append((stamp_ns, published_at))
        time.sleep(args.settle)
    finally:
        with open(args.out, 'w') as out:
            json.dump({'status': status, 'sent': sent, 'published': len(sent)}, out)
        node.destroy_node()
        rclpy.try_shutdown()
    return 0 if status == 'ok' else 1


def subscriber_main(args: argparse.Namespace) -> int:
    """Take clouds raw until ``args.stop`` exists; write each one's stamp and arrival time."""
    import struct

    from geometry_msgs.msg import PoseArray
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    rclpy.init()
    node = rclpy.create_node(f'bench_subscriber_{os.getpid()}')
    received = []

    def on_cloud(data: bytes) -> None:
        arrived = time.monotonic_ns()
        sec, nanosec = struct.unpack_from('<iI', data, 4)  # the header stamp, after the
        received.append((sec * 1_000_000_000 + nanosec, arrived, len(data)))  # encapsulation

    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                     reliability=ReliabilityPolicy.RELIABLE)
    subscription = node.create_subscription(PoseArray, 'particlecloud', on_cloud, qos,
                                            raw=True)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        _wait_for(lambda: subscription.get_publisher_count() >= 1, 60.0,
                  spin=lambda t: executor.spin_once(timeout_sec=t))
        with open(args.ready, 'w') as ready:
            ready.write('ready\n')
        while not os.path.exists(args.stop):
            executor.spin_once(timeout_sec=0.05)
    finally:
        with open(args.out, 'w') as out:
            json.dump({'received': received}, out)
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


# --- the orchestrator -----------------------------------------------------------------------

def _proc_sample(pid: int) -> Optional[Tuple[float, float, int]]:
    """Return ``(cpu seconds, VmHWM bytes, VmRSS bytes)`` of process ``pid``, None if gone."""
    try:
        with open(f'/proc/{pid}/stat') as stat:
            fields = stat.read().rsplit(')', 1)[1].split()
        cpu = (int(fields[11]) + int(fields[12])) / CLK_TCK  # utime + stime
        hwm = rss = 0
        with open(f'/proc/{pid}/status') as status:
            for line in status:
                if line.startswith('VmHWM:'):
                    hwm = int(line.split()[1]) * 1024
                elif line.startswith('VmRSS:'):
                    rss = int(line.split()[1]) * 1024
        return cpu, hwm, rss
    except (OSError, IndexError, ValueError):
        return None


class ProcessMonitor(threading.Thread):
    """Sample a process's CPU time and memory every ``period`` seconds (monotonic ns)."""

    def __init__(self, pid: int, period: float = 0.05) -> None:
        super().__init__(daemon=True)
        self.pid = pid
        self.period = period
        self.samples: List[Tuple[int, float, int, int]] = []
        self._stop_event = threading.Event()

    def run(self) -> None:
        while not self._stop_event.is_set():
            sample = _proc_sample(self.pid)
            if sample is None:
                return
            self.samples.append((time.monotonic_ns(), *sample))
            self._stop_event.wait(self.period)

    def stop(self) -> None:
        self._stop_event.set()
        self.join(2.0)

    def cpu_between(self, start_ns: int, stop_ns: int) -> float:
        """CPU seconds per second between two monotonic times (interpolated), NaN if unknown."""
        def cpu_at(t: int) -> float:
            points = self.samples
            for (t0, c0, _, _), (t1, c1, _, _) in zip(points, points[1:]):
                if t0 <= t <= t1:
                    return c0 + (c1 - c0) * (t - t0) / max(1, t1 - t0)
            return math.nan
        seconds = (stop_ns - start_ns) / 1e9
        return (cpu_at(stop_ns) - cpu_at(start_ns)) / seconds if seconds > 0 else math.nan

    @property
    def peak_memory(self) -> int:
        """Return the peak resident memory (VmHWM, bytes) seen by the samples."""
        return max((s[2] for s in self.samples), default=0)


#: glibc malloc settings for a receiver of large clouds: never serve a request with its own
#: mmap (glibc would for any block of 32 MiB and more, whatever the threshold) and never return
#: freed heap to the kernel, so that each cloud's buffers (rmw's serialised message, Python's
#: bytes) reuse pages instead of faulting in fresh ones (about 1400 faults per 5.6 MB cloud).
RECEIVER_TUNABLES = ('glibc.malloc.mmap_max=0:glibc.malloc.trim_threshold=4294967296:'
                     'glibc.malloc.top_pad=134217728')


def _spawn(arguments: List[str], log_path: str, extra_env=None) -> subprocess.Popen:
    log = open(log_path, 'w')
    process = subprocess.Popen(arguments, cwd=REPO_ROOT, stdout=log, stderr=subprocess.STDOUT,
                               env=dict(os.environ, PYTHONUNBUFFERED='1', **(extra_env or {})))
    log.close()
    return process


def _stop(process: subprocess.Popen, timeout: float = 20.0) -> None:
    if process.poll() is None:
        process.send_signal(signal.SIGINT)
        try:
            process.wait(timeout)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


def run_scenario(scenario: Scenario, duration: float, directory: str,
                 node_command: Optional[List[str]] = None,
                 parameters: Optional[Dict[str, object]] = None,
                 driver_command: Optional[List[str]] = None,
                 name: str = '') -> Dict[str, float]:
    """
    Run one scenario; return its measured figures (see the module docstring).

    For other benchmarks (``bench_node_path``): ``node_command`` runs instead of the node (it
    writes ``updates=K`` to its log at exit), ``parameters`` override the node's, and
    ``driver_command`` replaces the odometry driver (``--ready``, ``--out`` are appended).
    """
    name = name or (
        f'n{scenario.particles}_r{scenario.rate:g}_p{scenario.max_published_poses}'
        + ('_fast' if scenario.fast_trig else '') + ('_dds' if scenario.dds_only else '')
        + ('_draws' if scenario.draws else '')
        + ('_keep' if scenario.subscriber_keeps_memory else ''))
    paths = {key: os.path.join(directory, f'{name}_{key}') for key in (
        'ready', 'stop', 'sent.json', 'received.json', 'node.log', 'driver.log',
        'subscriber.log')}
    for path in paths.values():  # a scenario may run twice (another DDS profile)
        if os.path.exists(path):
            os.remove(path)
    parameters = {
        'num_particles': scenario.particles, 'update_min_d': 0.0, 'update_min_a': 0.0,
        'max_publish_rate': 0.0, 'max_published_poses': scenario.max_published_poses,
        'random_seed': 1, 'fast_trig': scenario.fast_trig, **(parameters or {}),
    }
    node_arguments = [sys.executable, '-m', 'motion_model_ros.ros.node', '--ros-args']
    for key, value in parameters.items():
        text = str(value).lower() if isinstance(value, bool) else str(value)
        node_arguments += ['-p', f'{key}:={text}']
    script = os.path.abspath(__file__)
    if scenario.dds_only:  # the cloud publisher stands in for the node
        node = _spawn([sys.executable, script, '--role', 'cloud_publisher', '--particles',
                       str(scenario.particles), '--rate', str(scenario.rate), '--duration',
                       str(duration), '--settle', '3.0', '--ready', paths['ready'], '--out',
                       paths['sent.json']] + (['--draws'] if scenario.draws else []),
                      paths['node.log'])
    else:
        node = _spawn(node_command or node_arguments, paths['node.log'])
    monitor = ProcessMonitor(node.pid)
    monitor.start()
    subscriber = _spawn([sys.executable, script, '--role', 'subscriber', '--ready',
                         paths['ready'], '--stop', paths['stop'], '--out',
                         paths['received.json']], paths['subscriber.log'],
                        {'GLIBC_TUNABLES': RECEIVER_TUNABLES}
                        if scenario.subscriber_keeps_memory else None)
    driver = node if scenario.dds_only else _spawn(
        (driver_command or [sys.executable, script, '--role', 'driver', '--rate',
                            str(scenario.rate), '--duration', str(duration), '--settle', '3.0'])
        + ['--ready', paths['ready'], '--out', paths['sent.json']], paths['driver.log'])
    try:
        driver.wait(duration + 180.0)
    except subprocess.TimeoutExpired:
        driver.kill()
    with open(paths['stop'], 'w'):
        pass
    try:
        subscriber.wait(30.0)
    except subprocess.TimeoutExpired:
        subscriber.kill()
    peak = monitor.peak_memory
    monitor.stop()
    _stop(node)
    with open(paths['sent.json']) as sent_file:
        sent_data = json.load(sent_file)
    received = []
    if os.path.exists(paths['received.json']):
        with open(paths['received.json']) as received_file:
            received = json.load(received_file)['received']
    with open(paths['node.log']) as log:
        node_log = log.read()
    return analyse(scenario, sent_data, received, node_log, monitor, peak)


def analyse(scenario: Scenario, sent_data: dict, received: list, node_log: str,
            monitor: ProcessMonitor, peak: int) -> Dict[str, float]:
    """Turn the raw records into the scenario's figures."""
    sent = sent_data['sent']
    result: Dict[str, float] = {'status_ok': float(sent_data['status'] == 'ok'),
                                'sent': float(len(sent))}
    if not sent:
        return result
    arrival: Dict[int, int] = {}
    for stamp, arrived, _ in received:
        arrival.setdefault(stamp, arrived)
    latencies = [(arrival[stamp] - published) / 1e6 for stamp, published in sent
                 if stamp in arrival]
    result['received'] = float(len(latencies))
    result['latency_median_ms'] = median(latencies)
    result['latency_p90_ms'] = percentile(latencies, 0.9)
    result['latency_max_ms'] = max(latencies) if latencies else math.nan
    fifth = max(1, len(latencies) // 5)  # a growing latency is a node falling behind
    result['latency_drift_ms'] = (median(latencies[-fifth:]) - median(latencies[:fifth])
                                  if latencies else math.nan)
    last_stamp, last_published = sent[-1]
    index = {stamp: k for k, (stamp, _) in enumerate(sent)}
    answered = [index[stamp] for stamp, arrived, _ in received
                if stamp in index and arrived <= last_published]
    result['behind_at_end_msgs'] = float(len(sent) - 1 - max(answered)) if answered else math.nan
    result['last_cloud_after_ms'] = ((arrival[last_stamp] - last_published) / 1e6
                                     if last_stamp in arrival else math.nan)
    match = re.search(r'\bupdates=(\d+)', node_log)
    # every message is an update except the first, which anchors the cloud
    result['node_updates'] = float(int(match.group(1))) if match else math.nan
    result['updates_expected'] = float(sent_data['published'] - 1)
    result['inputs_sent'] = float(sent_data['published'])
    for key, value in re.findall(r'\b(\w+_coalesced|received_\w+)=(\d+)', node_log):
        result[key] = float(value)  # the node's statistics line at exit
    result['coalesced'] = (result.get('odometry_coalesced', 0.0)
                           + result.get('commands_coalesced', 0.0))
    result['inputs_received'] = sum(v for k, v in result.items() if k.startswith('received_'))
    result['cpu_per_s'] = monitor.cpu_between(sent[0][1], last_published)
    result['peak_bytes'] = float(peak)
    result['peak_bytes_per_particle'] = peak / scenario.particles
    sizes = [size for _, _, size in received]
    result['cloud_bytes'] = float(max(sizes)) if sizes else math.nan
    return result


def run(quick: bool = False, scenarios: Sequence[Scenario] = SCENARIOS,
        duration: Optional[float] = None) -> Tuple[List[Figure], Dict[str, Dict[str, float]]]:
    """Run every scenario; return the table's figures and the raw results by label."""
    duration = duration or (4.0 if quick else 10.0)
    figures: List[Figure] = []
    raw: Dict[str, Dict[str, float]] = {}
    base: Optional[Tuple[int, float]] = None  # (N, VmHWM) of the smallest cloud so far
    with tempfile.TemporaryDirectory(prefix='motion_model_e2e_') as directory:
        for scenario in scenarios:
            result = run_scenario(scenario, duration, directory)
            raw[scenario.label] = result
            figures.extend(scenario_figures(scenario, result, base))
            if result.get('peak_bytes') and (base is None or scenario.particles < base[0]):
                base = (scenario.particles, result['peak_bytes'])
    return figures, raw


def scenario_figures(scenario: Scenario, r: Dict[str, float],
                     base: Optional[Tuple[int, float]] = None) -> List[Figure]:
    """Return the table rows of one scenario (``base``: (N, VmHWM) of a smaller cloud)."""
    label = scenario.label
    if r.get('status_ok') != 1.0 or 'received' not in r:
        return [Figure(SECTION, f'{label}: did not run', math.nan, '', met=False,
                       note='see the driver log')]
    sent, received = r['sent'], r['received']
    if scenario.dds_only:
        return [Figure(SECTION, f'{label}: publish -> arrival latency, median',
                       r['latency_median_ms'], 'ms',
                       note=f'p90 {r["latency_p90_ms"]:.1f} ms, received {received:.0f} of '
                            f'{sent:.0f}, publisher CPU {r["cpu_per_s"]:.2f} s/s')]
    updates, expected = r['node_updates'], r['updates_expected']
    coalesced = r.get('odometry_coalesced', 0.0)
    # the node keeps up if every odometry message went into an update (its own, or one it
    # was coalesced into after a hiccup: no motion is lost, but it gets no cloud of its own,
    # so the next condition bounds how often), (nearly) every cloud arrived, and the latency
    # did not grow by more than two periods from the first fifth of the run to the last (a
    # constant backlog of a message or two is latency, not lag)
    period_ms = 1e3 / scenario.rate
    keeps_up = (updates + coalesced == expected and received >= 0.99 * sent
                and r['latency_drift_ms'] <= 2 * period_ms)
    figures = [
        Figure(SECTION, f'{label}: odom -> cloud latency, median', r['latency_median_ms'],
               'ms', note=f'p90 {r["latency_p90_ms"]:.1f} ms, max {r["latency_max_ms"]:.1f} ms',
               target=f'<= {LATENCY_TARGET_MS:g} ms' if scenario.target_latency else '',
               met=(r['latency_median_ms'] <= LATENCY_TARGET_MS
                    if scenario.target_latency else None)),
        Figure(SECTION, f'{label}: node updates / odom messages', updates, 'updates',
               baseline='odom messages - 1', baseline_value=expected, ratio_label='of them',
               ratio=updates / expected if expected else math.nan,
               note=f'{coalesced:.0f} coalesced into the next update; clouds received '
                    f'{received:.0f} of {sent:.0f} measured; latency grew '
                    f'{r["latency_drift_ms"]:.0f} ms from the first fifth to the last; behind '
                    f'at the end {r["behind_at_end_msgs"]:.0f} msgs, last cloud '
                    f'{r["last_cloud_after_ms"]:.0f} ms after the last odom',
               target=f'sustains {scenario.rate:g} Hz', met=keeps_up),
        Figure(SECTION, f'{label}: node CPU', r['cpu_per_s'], 'CPU s/s',
               note=f'cloud {r["cloud_bytes"] / 1e6:.2f} MB'),
    ]
    note = f'VmHWM {r["peak_bytes"] / 2 ** 20:.0f} MiB'
    if base is not None and scenario.particles > base[0]:
        marginal = (r['peak_bytes'] - base[1]) / (scenario.particles - base[0])
        note += f'; {marginal:.0f} B/particle above the N={base[0]} node'
    figures.append(Figure(SECTION, f'{label}: node peak memory (VmHWM) per particle',
                          r['peak_bytes_per_particle'], 'B/particle', note=note))
    return figures


def _parse_scenario(text: str) -> Scenario:
    parts = text.split(':')
    return Scenario(int(float(parts[0])), float(parts[1]),
                    int(parts[2]) if len(parts) > 2 and parts[2] else 0,
                    'fast' in parts[3:], target_latency=False, dds_only='dds' in parts[3:],
                    subscriber_keeps_memory='keep' in parts[3:])


def main(argv=None) -> int:
    """Run the benchmark (or one of its helper processes)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--quick', action='store_true')
    parser.add_argument('--duration', type=float, default=None,
                        help='seconds of measured odometry per scenario')
    parser.add_argument('--scenario', action='append', type=_parse_scenario,
                        help='N:RATE[:MAX_POSES[:fast][:dds][:keep]], repeatable (default: the '
                        'targets)')
    parser.add_argument('--role', choices=('driver', 'subscriber', 'cloud_publisher'),
                        help=argparse.SUPPRESS)
    parser.add_argument('--particles', type=int, help=argparse.SUPPRESS)
    parser.add_argument('--rate', type=float, help=argparse.SUPPRESS)
    parser.add_argument('--settle', type=float, default=3.0, help=argparse.SUPPRESS)
    parser.add_argument('--ready', help=argparse.SUPPRESS)
    parser.add_argument('--stop', help=argparse.SUPPRESS)
    parser.add_argument('--out', help=argparse.SUPPRESS)
    parser.add_argument('--draws', action='store_true', help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.role == 'driver':
        return driver_main(args)
    if args.role == 'subscriber':
        return subscriber_main(args)
    if args.role == 'cloud_publisher':
        return cloud_publisher_main(args)
    figures, _ = run(args.quick, args.scenario or SCENARIOS, args.duration)
    print_table(figures)
    return 0


if __name__ == '__main__':
    sys.exit(main())
