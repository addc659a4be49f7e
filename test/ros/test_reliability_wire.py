"""
Bad input over DDS against the real node process: fuzzed messages and malformed CDR bytes.

Two nodes run as subprocesses: ``/wire_odom`` (odometry model, ``geometry_msgs/Twist`` on
cmd_vel) and ``/wire_vel`` (velocity model, ``TwistStamped``, 50 Hz grid). Each gets a few
hundred seeded adversarial messages (:class:`fuzz_messages.MessageFuzzer`) on ``odom``,
``cmd_vel`` and ``initialpose``, and a hundred and more truncated or garbage CDR payloads
published as raw bytes on the same topics. The node must stay up, publish only finite clouds
of the configured size, log each kind of rejection exactly once (the throttle's first report)
and count every occurrence, keep moving the cloud on good input afterwards and stop cleanly.

What rclpy does with bytes it cannot deserialise: with rmw_fastrtps_cpp a typed subscription
never sees them (Fast DDS drops the sample inside ``rmw_take``, silently), and
``rclpy.serialization.deserialize_message`` raises ``RMWError``. The node therefore takes its
inputs as raw bytes and deserialises them itself inside a ``try``, so each one is counted and
reported (``malformed_message``) instead of vanishing, whatever the RMW does on its own.
"""

import math
import re
import signal
import time

from fuzz_messages import MessageFuzzer, mutate_cdr
from geometry_msgs.msg import PoseWithCovarianceStamped, Twist, TwistStamped
from nav_msgs.msg import Odometry
import numpy as np
import pytest
from rclpy.impl.implementation_singleton import rclpy_implementation
from rclpy.serialization import deserialize_message, serialize_message
from ros_harness import NodeProcess, RosClient

from motion_model_ros.ros.diagnostics import QUIET_PERIOD

pytestmark = pytest.mark.ros

MESSAGES = 300  # typed messages per node
PAYLOADS = 120  # malformed byte payloads per node
PERIOD = 0.004  # s between two messages (250 Hz)
PARTICLES = 200
COMMON = {'num_particles': PARTICLES, 'random_seed': 3, 'update_min_d': 0.05,
          'update_min_a': 0.05}
NODES = {
    'odom': {**COMMON, 'model': 'odometry'},
    'vel': {**COMMON, 'model': 'velocity', 'cmd_vel_stamped': True, 'update_rate': 50.0},
}
RCLError = rclpy_implementation.RCLError
# a kind's log lines: when it starts, and when it stopped (after repeating)
REPORT = re.compile(r'\[(\w+)(?:; further ones counted in /diagnostics|\] (stopped): )')


@pytest.fixture(scope='module')
def nodes():
    processes = {name: NodeProcess(parameters, namespace=f'/wire_{name}')
                 for name, parameters in NODES.items()}
    for process in processes.values():
        process.start()
    yield processes
    for process in processes.values():
        process.close()


def _reports(output):
    """Return ``{kind: [start lines, stop lines]}`` from the node's log."""
    reports = {}
    for line in output.splitlines():
        match = REPORT.search(line)
        if match:
            counts = reports.setdefault(match.group(1), [0, 0])
            counts[0 if match.group(2) is None else 1] += 1
    return reports


def _prelude(fuzzer, stamped):
    """Yield ``(topic index, message)``: each kind of bad input for sure, three times."""
    for _ in range(3):
        fuzzer.now = time.time()
        for field, value in [('stamp', (0, 0)), ('x', math.nan), ('y', 1e300)]:
            msg = fuzzer.odometry_good()
            if field == 'stamp':
                msg.header.stamp.sec, msg.header.stamp.nanosec = value
            else:
                setattr(msg.pose.pose.position, field, value)
            yield 0, msg
        msg = fuzzer.odometry_good()
        msg.pose.pose.orientation.w = msg.pose.pose.orientation.z = 0.0
        yield 0, msg
        msg = fuzzer.odometry_good()
        msg.header.stamp.sec -= 50  # backwards
        yield 0, msg
        msg = fuzzer.odometry_good()
        msg.pose.pose.position.x += 5.0  # a jump
        yield 0, msg
        for v in (math.nan, 1e200):
            msg = fuzzer.twist_stamped_good() if stamped else fuzzer.twist_good()
            (msg.twist if stamped else msg).linear.x = v
            yield 1, msg
        for kind in ('covariance', 'frame'):
            msg = fuzzer.initial_pose_good()
            if kind == 'frame':
                msg.header.frame_id = 'map'
            else:
                msg.pose.covariance[0] = -1.0
            yield 2, msg


def _fuzz(client, stamped, seed):
    """Send the fuzzed messages and payloads; return the payloads that cannot deserialise."""
    rng = np.random.default_rng(seed)
    fuzzer = MessageFuzzer(rng, bad=0.5, now=time.time(), step=PERIOD)
    topics = [(client.odom_pub, Odometry, fuzzer.odometry),
              (client.cmd_pub, TwistStamped if stamped else Twist,
               fuzzer.twist_stamped if stamped else fuzzer.twist),
              (client.initialpose_pub, PoseWithCovarianceStamped, fuzzer.initial_pose)]
    for index, msg in _prelude(fuzzer, stamped):
        topics[index][0].publish(msg)
        time.sleep(0.01)
    schedule = ['message'] * MESSAGES + ['payload'] * PAYLOADS
    rng.shuffle(schedule)
    undecodable = unsendable = 0
    for item in schedule:
        fuzzer.advance()
        fuzzer.now = time.time()
        publisher, msg_type, make = topics[int(rng.choice(3, p=[0.5, 0.35, 0.15]))]
        if item == 'message':
            before = fuzzer.kinds.get('spoiled_fields', 0)
            publisher.publish(make())
            spoiled = fuzzer.kinds.get('spoiled_fields', 0) > before
            fuzzer.kinds['spoiled'] = fuzzer.kinds.get('spoiled', 0) + spoiled
        else:
            _, data = mutate_cdr(rng, serialize_message(make()))
            try:
                publisher.publish(data)
            except RCLError:  # Fast DDS refuses a payload beyond a bounded type's size
                unsendable += 1
                continue
            try:
                deserialize_message(data, msg_type)
            except Exception:
                undecodable += 1
        time.sleep(PERIOD)
    fuzzer.kinds['unsendable'] = unsendable
    return undecodable, fuzzer


@pytest.mark.parametrize('name', sorted(NODES))
def test_fuzzed_wire_input(nodes, name):
    node = nodes[name]
    stamped = name == 'vel'
    client = RosClient(f'/wire_{name}', stamped=stamped)
    try:
        client.wait_for_node()
        started = time.monotonic()
        undecodable, fuzzer = _fuzz(client, stamped, seed=len(name) * 7)
        assert undecodable >= PAYLOADS // 3
        time.sleep(0.5)
        elapsed = time.monotonic() - started
        assert node.alive(), node.output
        assert client.clouds, 'nothing published during the fuzz'

        # good input afterwards still moves the cloud
        mark = client.mark()
        good = MessageFuzzer(np.random.default_rng(1), bad=0.0, now=time.time(), step=0.05)
        for _ in range(20):
            good.advance()
            good.now = time.time()
            client.odom_pub.publish(good.odometry())
            client.cmd_pub.publish(good.twist_stamped() if stamped else good.twist())
            time.sleep(0.05)
        cloud = client.wait_for_cloud(mark, timeout=5.0)
        assert cloud is not None, 'the node stopped updating after the fuzz'

        assert client.non_finite_clouds == 0
        assert all(c.poses.shape == (PARTICLES, 3) and np.isfinite(c.poses).all()
                   for c in client.clouds)
        reports = _reports(node.output)
        expected = {'malformed_message', 'invalid_quaternion', 'non_finite_odometry_pose',
                    'odometry_pose_out_of_range', 'zero_stamp', 'time_went_backwards',
                    'initialpose_invalid', 'initialpose_frame', 'non_finite_command'}
        if name == 'vel':
            expected.add('control_too_large')
        assert expected <= set(reports), (sorted(reports), node.output[-3000:])
        for kind, (starts, stops) in reports.items():
            # one line when a kind starts, one when it stops: a new start only after a stop
            assert 1 <= starts <= stops + 1 and stops <= starts, (kind, node.output)
            assert starts <= elapsed // QUIET_PERIOD + 1, (kind, node.output)
        assert 'Traceback' not in node.output
    finally:
        client.close()
    # every occurrence counted: the statistics line at SIGTERM
    assert node.stop(signal.SIGTERM) == 0, node.output
    match = re.search(r'statistics\]: .*; warnings: (.*)', node.output)
    assert match, node.output
    counts = {k: int(v) for k, v in (item.split('=') for item in match.group(1).split(', '))}
    # best effort on localhost loses next to nothing at this rate
    assert 0.8 * undecodable <= counts['malformed_message'] <= undecodable, counts
    assert 'Traceback' not in node.output
    print(f'\n{name}: {MESSAGES} messages ({fuzzer.kinds["spoiled"]} spoiled), '
          f'{PAYLOADS} payloads '
          f'({undecodable} undecodable, {fuzzer.kinds["unsendable"]} refused by the sender); '
          f'node counted {sum(counts.values())} rejections in {len(counts)} kinds')
