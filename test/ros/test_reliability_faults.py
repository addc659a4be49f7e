"""
Faults over DDS: a dying odometry source, a clock that jumps back, bursts, a slow subscriber.

* The odometry publisher (its own process) is killed and a new one starts from zero, as a
  restarted driver does: the node re-anchors (``odometry_jump``) without moving the cloud and
  then follows the new odometry exactly.
* ``use_sim_time`` with a /clock that jumps back (a looped bag), for both models: the cloud is
  re-initialised once (``time_went_backwards``), follows the new loop exactly, and the velocity
  model's timer keeps advancing the grid on the rewound clock.
* 1 kHz odometry for two seconds with every message an update of 20 000 particles: the node
  sheds what it cannot do (best effort, bounded queue), its memory stays put and its update
  latency is back to normal right after the burst.
* A subscriber that cannot keep up with clouds of 50 000 particles (reliable QoS, depth 1, a
  callback that sleeps half a second, in its own process): the node keeps updating for the
  others with bounded latency and memory, and is unaffected once it goes away.

Memory is the node's VmRSS from /proc; latency is from publishing an odometry message to
receiving the cloud stamped with it.
"""

import os
import re
import signal
import subprocess
import sys
import time

from leftovers import kill_releasing_shm
import numpy as np
import pytest
from ros_harness import NodeProcess, pose_error, RosClient, stamp_seconds

pytestmark = pytest.mark.ros

EXACT = {'random_seed': 9, 'initial_cov.xx': 0.0, 'initial_cov.yy': 0.0, 'initial_cov.aa': 0.0,
         **{f'odometry.alpha{i}': 0.0 for i in range(1, 5)},
         **{f'velocity.alpha{i}': 0.0 for i in range(1, 7)}}

ODOMETRY_PUBLISHER = r'''
import sys, time
import rclpy
from nav_msgs.msg import Odometry
from rclpy.qos import QoSProfile, ReliabilityPolicy
rclpy.init()
node = rclpy.create_node('wheel_odometry')
pub = node.create_publisher(Odometry, sys.argv[1],
                            QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
deadline = time.monotonic() + 20.0
while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
    time.sleep(0.05)
time.sleep(0.5)
x, end = 0.0, float(sys.argv[2])
while True:  # drive to x = end, then stand there, until killed
    msg = Odometry()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(time.time_ns(), 10 ** 9)
    msg.header.frame_id = 'odom'
    msg.pose.pose.position.x = x
    msg.pose.pose.orientation.w = 1.0
    pub.publish(msg)
    x = min(end, round(x + 0.1, 9))
    time.sleep(0.05)
'''

SLOW_SUBSCRIBER = r'''
import sys, time
import rclpy
from geometry_msgs.msg import PoseArray
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
rclpy.init()
node = rclpy.create_node('slow_viewer')
def on_cloud(data):
    print('cloud', len(data), flush=True)
    time.sleep(float(sys.argv[2]))  # a viewer that cannot keep up
node.create_subscription(PoseArray, sys.argv[1], on_cloud,
                         QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                                    reliability=ReliabilityPolicy.RELIABLE), raw=True)
try:
    rclpy.spin(node)
except BaseException:
    pass
'''


def _script(code, *args):
    return subprocess.Popen([sys.executable, '-c', code, *map(str, args)],
                            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, env=dict(os.environ), text=True)


def _end(process):
    kill_releasing_shm(process)  # no goodbye: its DDS shared memory is removed for it


def vm_rss_mb(pid):
    """Return the resident memory of process ``pid`` in MiB (VmRSS from /proc)."""
    with open(f'/proc/{pid}/status') as handle:
        for line in handle:
            if line.startswith('VmRSS:'):
                return int(line.split()[1]) / 1024.0
    raise RuntimeError(f'no VmRSS for {pid}')


def _first_reports(node, kind):
    return len(re.findall(r'\[' + kind + '; further', node.output))


def _check_clean_stop(node):
    assert node.stop(signal.SIGTERM) == 0, node.output
    assert 'Traceback' not in node.output, node.output


class Latency:
    """Publish odometry at a rate and measure publish-to-cloud latency by stamp."""

    def __init__(self, client):
        self.client = client
        self.sent = {}  # stamp -> monotonic time of publishing

    def drive(self, seconds, rate, step=0.005):
        """Publish odometry along x at ``rate`` Hz for ``seconds``; return the stamps."""
        stamps = []
        period = 1.0 / rate
        start = time.monotonic()
        next_time = start
        while time.monotonic() - start < seconds:
            stamp = self.client.move((step, 0.0, 0.0), best_effort=True)
            self.sent[stamp] = time.monotonic()
            stamps.append(stamp)
            next_time += period
            delay = next_time - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        return stamps

    def latencies(self, stamps):
        """Return the latency in seconds of each of the ``stamps`` that got a cloud."""
        clouds = {c.stamp: c.received for c in self.client.clouds}
        return [clouds[s] - self.sent[s] for s in stamps if s in clouds]


def test_odometry_publisher_dies_and_restarts_from_zero():
    node = NodeProcess({**EXACT, 'num_particles': 200, 'update_min_d': 0.0},
                       namespace='/fault_restart').start()
    client = RosClient('/fault_restart')
    first = second = None
    try:
        client.wait_for_node(publishers=[client.initialpose_pub])
        mark = client.mark()
        first = _script(ODOMETRY_PUBLISHER, '/fault_restart/odom', 3.0)
        cloud = client.wait_for_cloud(mark, lambda c: pose_error(c.poses, (3.0, 0, 0)) < 1e-9,
                                      timeout=15.0)
        assert cloud is not None, node.output
        kill_releasing_shm(first)  # dies without a goodbye (its shared memory removed after)
        time.sleep(0.5)
        mark = client.mark()
        second = _script(ODOMETRY_PUBLISHER, '/fault_restart/odom', 1.0)  # reset to zero
        cloud = client.wait_for_cloud(mark, lambda c: pose_error(c.poses, (4.0, 0, 0)) < 1e-9,
                                      timeout=15.0)
        assert cloud is not None, 'the cloud did not follow the restarted odometry'
        # re-anchored: no cloud ever moved backwards towards the new zero
        assert all(np.all(c.poses[:, 0] >= 3.0 - 1e-9) for c in client.clouds_since(mark))
        assert _first_reports(node, 'odometry_jump') == 1, node.output
        assert client.non_finite_clouds == 0
    finally:
        for process in (first, second):
            if process is not None:
                _end(process)
        client.close()
        _check_clean_stop(node)
        node.close()


def _loop(client, start, seconds, rate, odometry=None, command=None, clock_only=False):
    """Publish /clock from ``start`` for ``seconds`` with odometry or commands on it."""
    stamps = []
    for k in range(int(seconds * rate)):
        t = start + k / rate
        client.publish_clock(t)
        if not clock_only:
            sec, nanosec = divmod(round(t * 1e9), 10 ** 9)
            if odometry is not None:
                stamps.append(client.odometry((odometry * k / rate, 0.0, 0.0),
                                              stamp=(sec, nanosec)))
            if command is not None:
                client.command(command, 0.0)
        time.sleep(0.6 / rate)
    return stamps


def test_clock_jumps_back_with_sim_time():
    sim = {**EXACT, 'use_sim_time': True, 'num_particles': 200}
    nodes = {'odom': NodeProcess({**sim, 'update_min_d': 0.05}, namespace='/fault_clock'),
             'vel': NodeProcess({**sim, 'model': 'velocity', 'update_rate': 10.0,
                                 'cmd_vel_timeout': 0.5, 'initial_pose_from_odom': False},
                                namespace='/fault_clock_vel')}
    for process in nodes.values():
        process.start()
    odom = RosClient('/fault_clock', clock=True)
    vel = RosClient('/fault_clock_vel', clock=True)
    try:
        odom.wait_for_node()
        vel.wait_for_node()
        # odometry model: a bag of 3 s played twice (stamps and poses repeat)
        first = _loop(odom, 1000.0, 2.0, 20.0, odometry=0.5)
        assert odom.wait_for_stamp((0, 0), first[-1]) is not None
        mark = odom.mark()
        second = _loop(odom, 1000.0, 2.0, 20.0, odometry=0.5)
        cloud = odom.wait_for_stamp(mark, second[-1])
        assert cloud is not None, nodes['odom'].output
        assert pose_error(cloud.poses, (0.5 * 1.95, 0.0, 0.0)) < 1e-9  # the second loop only
        redrawn = odom.clouds_since(mark)[0]
        assert redrawn.stamp == second[0] and pose_error(redrawn.poses, (0, 0, 0)) < 1e-9
        assert _first_reports(nodes['odom'], 'time_went_backwards') == 1

        # velocity model: commands stamped on receipt by the (sim) node clock
        _loop(vel, 2000.0, 2.5, 10.0, command=0.5)
        mark = vel.mark()
        _loop(vel, 2000.0, 2.0, 10.0, command=0.5)
        last = time.monotonic()
        _loop(vel, 2002.0, 1.0, 10.0, clock_only=True)  # no more commands: timer's turn
        clouds = vel.clouds_since(mark)
        assert clouds, nodes['vel'].output
        stamps = [stamp_seconds(c.stamp) for c in clouds]
        assert max(stamps) < 2002.5  # the new timeline, not the old one
        assert any(c.received > last for c in clouds), 'the timer stopped after the jump'
        final = clouds[-1].poses
        assert np.all(np.abs(final - final[0]) < 1e-9)  # zero noise: one pose
        assert 0.5 * 1.5 < final[0, 0] < 0.5 * 2.7  # moved since the reset, not before it
        assert _first_reports(nodes['vel'], 'time_went_backwards') == 1
        assert odom.non_finite_clouds == vel.non_finite_clouds == 0
    finally:
        odom.close()
        vel.close()
        for process in nodes.values():
            _check_clean_stop(process)
            process.close()


def test_1khz_odometry_burst():
    node = NodeProcess({'num_particles': 20000, 'random_seed': 4, 'update_min_d': 0.0,
                        'update_min_a': 0.0}, namespace='/fault_burst').start()
    client = RosClient('/fault_burst', estimate=False)
    try:
        client.wait_for_node()
        probe = Latency(client)
        probe.drive(0.5, 10.0)  # warm-up
        time.sleep(0.3)
        rss_before = vm_rss_mb(node.process.pid)
        baseline = probe.latencies(probe.drive(1.5, 10.0))
        burst = probe.drive(2.0, 1000.0)
        burst_done = len(probe.latencies(burst))
        time.sleep(0.3)
        after = probe.drive(2.5, 10.0)
        time.sleep(0.3)
        rss_after = vm_rss_mb(node.process.pid)
        recovered = probe.latencies(after[len(after) // 3:])  # from 1 s after the burst on
        assert len(baseline) >= 12 and len(recovered) >= 12
        base, late = np.median(baseline), np.median(recovered)
        print(f'\nburst: {len(burst)} odometry messages in 2 s, {burst_done} updates published; '
              f'latency median {1e3 * base:.1f} ms before, {1e3 * late:.1f} ms after; '
              f'VmRSS {rss_before:.1f} -> {rss_after:.1f} MiB')
        # Recovered: a node still working off a backlog at 10 Hz is a period (100 ms) or more
        # late. Not tighter: for these 1.1 MB clouds the transport alone switches between
        # medians of about 6 and 30 ms from one run to the next here (6.7 before, 26.9 after
        # in one CI run, with no backlog).
        assert late < 2.0 * base + 0.040, (baseline, recovered)
        assert rss_after - rss_before < 30.0
        assert node.alive() and client.non_finite_clouds == 0
    finally:
        client.close()
        _check_clean_stop(node)
        node.close()


def test_slow_subscriber_of_large_clouds():
    node = NodeProcess({'num_particles': 50000, 'random_seed': 6, 'update_min_d': 0.0,
                        'update_min_a': 0.0}, namespace='/fault_slow').start()
    client = RosClient('/fault_slow', estimate=False)
    slow = None
    try:
        client.wait_for_node()
        probe = Latency(client)
        probe.drive(0.5, 10.0)  # warm-up
        alone = probe.latencies(probe.drive(1.5, 10.0))
        rss_before = vm_rss_mb(node.process.pid)
        slow = _script(SLOW_SUBSCRIBER, '/fault_slow/particlecloud', 0.5)
        deadline = time.monotonic() + 10.0
        while (client.node.count_subscribers('/fault_slow/particlecloud') < 2
               and time.monotonic() < deadline):
            time.sleep(0.05)
        time.sleep(0.5)
        loaded = probe.latencies(probe.drive(4.0, 10.0))
        rss_loaded = vm_rss_mb(node.process.pid)
        _end(slow)
        slow_output = slow.stdout.read()
        time.sleep(0.5)
        after = probe.latencies(probe.drive(1.5, 10.0))
        rss_after = vm_rss_mb(node.process.pid)
        received = slow_output.count('cloud ')
        print(f'\nslow subscriber: took {received} clouds in 4 s (0.5 s each); fast one got '
              f'{len(loaded)}/40, latency median {1e3 * np.median(alone):.1f} ms alone, '
              f'{1e3 * np.median(loaded):.1f} ms with it, {1e3 * np.median(after):.1f} ms '
              f'after; VmRSS {rss_before:.1f} -> {rss_loaded:.1f} -> {rss_after:.1f} MiB')
        assert 2 <= received <= 10, slow_output  # it really was slow, and really subscribed
        assert len(loaded) >= 30  # the node kept publishing for the others
        assert np.percentile(loaded, 90) < 0.25
        assert np.median(after) < 2.0 * np.median(alone) + 0.010
        assert rss_loaded - rss_before < 60.0 and rss_after - rss_before < 60.0
        assert node.alive() and client.non_finite_clouds == 0
    finally:
        if slow is not None:
            _end(slow)
        client.close()
        _check_clean_stop(node)
        node.close()
