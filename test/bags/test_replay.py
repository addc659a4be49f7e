"""
Tests of motion_model_ros.bags.replay (play, record) over DDS on localhost (see conftest.py).

The CLI runs as a subprocess so its exit codes are real; a listener node in this process
subscribes to what it publishes.
"""

import os
from pathlib import Path
import re
import shutil
import signal
import subprocess
import sys
import threading
import time

from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
import numpy as np
import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosbags.interfaces import QosReliability
from rosbags.rosbag2 import Reader, Writer
from rosbags.typesys import get_types_from_msg, get_typestore, Stores
from rosgraph_msgs.msg import Clock
import shared_data

from motion_model_ros.bags.errors import BagError
from motion_model_ros.bags.open import open_bag
from motion_model_ros.bags.play import BagPlayer, BEST_EFFORT_LINGER, plan_topics
from motion_model_ros.bags.qos import (offered_qos, parse_offered_qos, qos_from_offered,
                                       subscription_qos)
from motion_model_ros.bags.record import TopicRecorder
from motion_model_ros.bags.sample_bag import write_sample_bag

pytestmark = pytest.mark.ros

REPO = Path(__file__).resolve().parents[2]
REAL_BAG = shared_data.NEATO_BAG
BEST_EFFORT = ReliabilityPolicy.BEST_EFFORT
RELIABLE = ReliabilityPolicy.RELIABLE


def replay_cmd(*args):
    return [sys.executable, '-m', 'motion_model_ros.bags.replay', *[str(a) for a in args]]


def replay_env():
    env = dict(os.environ)  # ROS_* variables from conftest.py
    env['PYTHONPATH'] = str(REPO) + os.pathsep + env.get('PYTHONPATH', '')
    return env


def run_replay(*args, timeout=60.0):
    return subprocess.run(replay_cmd(*args), cwd=REPO, env=replay_env(), capture_output=True,
                          text=True, timeout=timeout)


def bag_messages(path):
    """Return {topic: [(bag timestamp ns, raw bytes)]} of a bag, in bag order."""
    out = {}
    with Reader(path) as reader:
        for conn, stamp, data in reader.messages():
            out.setdefault(conn.topic, []).append((stamp, bytes(data)))
    return out


def is_subsequence(part, whole):
    it = iter(whole)
    return all(any(x == y for y in it) for x in part)


@pytest.fixture(scope='module')
def bags(tmp_path_factory):
    """Short sample bags: 6 s in both storages, and a 2 s one for timing."""
    root = tmp_path_factory.mktemp('replay_bags')
    return {
        'sqlite3': write_sample_bag(root / 'six_sqlite3', storage='sqlite3', duration=6.0).path,
        'mcap': write_sample_bag(root / 'six_mcap', storage='mcap', duration=6.0).path,
        'short': write_sample_bag(root / 'two', duration=2.0, seed=5).path,
    }


class Listener:
    """Subscriptions in this process that store (monotonic receive time, raw bytes)."""

    def __init__(self, node):
        self.node = node
        self.subs = []
        self.lock = threading.Lock()

    def subscribe(self, msg_class, topic, reliability, depth=1000, raw=True):
        received = []

        def callback(msg):
            with self.lock:
                received.append((time.monotonic(), msg))

        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=reliability,
                         durability=DurabilityPolicy.VOLATILE)
        self.subs.append(self.node.create_subscription(msg_class, topic, callback, qos,
                                                       raw=raw))
        return received

    def close(self):
        for sub in self.subs:
            self.node.destroy_subscription(sub)
        self.subs = []


@pytest.fixture(scope='module')
def ros_node():
    context = Context()
    rclpy.init(context=context)
    node = rclpy.create_node('test_replay_listener', context=context,
                             start_parameter_services=False)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    stop = threading.Event()

    def spin():
        while not stop.is_set():
            executor.spin_once(timeout_sec=0.02)

    thread = threading.Thread(target=spin, daemon=True)
    thread.start()
    yield node
    stop.set()
    thread.join()
    executor.shutdown()
    node.destroy_node()
    context.try_shutdown()


@pytest.fixture
def listener(ros_node):
    result = Listener(ros_node)
    yield result
    result.close()


# --------------------------------------------------------------------------------------------
# QoS parsing (no DDS traffic)

HUMBLE_YAML = (
    '- history: 3\n  depth: 0\n  reliability: 2\n  durability: 2\n  deadline:\n'
    '    sec: 2147483647\n    nsec: 4294967295\n  lifespan:\n    sec: 2147483647\n'
    '    nsec: 4294967295\n  liveliness: 1\n  liveliness_lease_duration:\n'
    '    sec: 2147483647\n    nsec: 4294967295\n  avoid_ros_namespace_conventions: false')


def test_qos_from_offered_forms():
    # Version 4-8 YAML string (integer enums, Humble leaves history unknown and depth 0).
    qos = qos_from_offered(HUMBLE_YAML)
    assert (qos.reliability, qos.durability, qos.history, qos.depth) == (
        BEST_EFFORT, DurabilityPolicy.VOLATILE, HistoryPolicy.KEEP_LAST, 10)
    # Version 9 list of dicts with string enums.
    qos = qos_from_offered([{'history': 'keep_last', 'depth': 1, 'reliability': 'reliable',
                             'durability': 'transient_local'}])
    assert (qos.reliability, qos.durability, qos.depth) == (
        RELIABLE, DurabilityPolicy.TRANSIENT_LOCAL, 1)
    # Absent: reliable / volatile / keep-last 10.
    for empty in ('', [], None):
        qos = qos_from_offered(empty)
        assert (qos.reliability, qos.durability, qos.depth) == (
            RELIABLE, DurabilityPolicy.VOLATILE, 10)
    # Publishers that disagree: the default, which every subscriber accepts.
    mixed = [{'reliability': 1, 'durability': 2}, {'reliability': 2, 'durability': 2}]
    assert qos_from_offered(mixed).reliability == RELIABLE
    assert qos_from_offered([{'history': 2, 'reliability': 'best_effort'}]).history == \
        HistoryPolicy.KEEP_ALL
    assert [o.reliability for o in parse_offered_qos(HUMBLE_YAML)] == ['best_effort']
    # A recorder subscription must be best effort as soon as one publisher is.
    pubs = [QoSProfile(depth=5, reliability=RELIABLE),
            QoSProfile(depth=5, reliability=BEST_EFFORT)]
    assert subscription_qos(pubs).reliability == BEST_EFFORT
    assert subscription_qos(pubs[:1]).reliability == RELIABLE


def test_plan_of_sample_bag(bags):
    reader = open_bag(bags['mcap'])
    try:
        plans = {p.topic: p for p in plan_topics(reader, remap={'/odom': 'robot/odom'})}
    finally:
        reader.close()
    assert plans['/odom'].qos.reliability == BEST_EFFORT
    assert plans['/odom'].out_topic == '/robot/odom'
    assert plans['/cmd_vel'].qos.reliability == RELIABLE
    assert plans['/odom'].msg_class is Odometry and plans['/cmd_vel'].count == 60


@pytest.mark.parametrize('storage', ['sqlite3', 'mcap'])
def test_plan_of_version_8_bag(tmp_path, storage):
    """Version 8 metadata stores offered QoS as a YAML string with integer enums."""
    from rosbags.rosbag2 import StoragePlugin
    store = get_typestore(Stores.ROS2_JAZZY)
    path = tmp_path / 'v8'
    plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
    with Writer(path, version=8, storage_plugin=plugin) as writer:
        conn = writer.add_connection('/odom', 'nav_msgs/msg/Odometry', typestore=store,
                                     offered_qos_profiles=offered_qos(7, reliable=False))
        writer.write(conn, 1_700_000_000_000_000_000, b'\x00\x01\x00\x00')  # not decoded
    text = (path / 'metadata.yaml').read_text()
    assert 'version: 8' in text and 'reliability: 2' in text
    reader = open_bag(path)
    try:
        (plan,) = plan_topics(reader)
    finally:
        reader.close()
    assert (plan.qos.reliability, plan.qos.depth) == (BEST_EFFORT, 7)


@pytest.mark.shared_data
def test_plan_of_real_humble_bag():
    shared_data.require(REAL_BAG)
    reader = open_bag(REAL_BAG)
    try:
        with pytest.raises(BagError, match='tf2_msgs'):  # not in the wheels
            plan_topics(reader)
        plans = {p.topic: p for p in plan_topics(reader, skip_unknown=True)}
    finally:
        reader.close()
    assert sorted(plans) == ['/cmd_vel', '/odom', '/robot_description', '/scan']
    assert plans['/odom'].qos.reliability == BEST_EFFORT
    assert plans['/odom'].qos.depth == 10  # Humble recorded depth 0
    assert plans['/cmd_vel'].qos.reliability == RELIABLE
    assert plans['/robot_description'].qos.reliability == RELIABLE  # no profile recorded


# --------------------------------------------------------------------------------------------
# Replay over DDS


@pytest.mark.parametrize('storage', ['sqlite3', 'mcap'])
def test_fast_replay_recorded_back_byte_identical(bags, tmp_path, storage):
    """--fast playback recorded with --record: every message, in order, unchanged."""
    out = tmp_path / 'recorded'
    other = 'mcap' if storage == 'sqlite3' else 'sqlite3'
    result = run_replay(bags[storage], '--fast', '--topics', '/odom', '/cmd_vel',
                        '--record', out, '--record-topics', '/odom', 'cmd_vel',
                        '--record-storage', other, '--settle', '0.3',
                        '--record-types', 'cmd_vel:=geometry_msgs/Twist')
    assert result.returncode == 0, result.stderr
    assert 'Traceback' not in result.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ['recorded']  # no partial dir left
    source = bag_messages(bags[storage])
    recorded = bag_messages(out)
    for topic in ('/odom', '/cmd_vel'):
        assert [d for _, d in recorded[topic]] == [d for _, d in source[topic]], topic
        stamps = np.array([t for t, _ in recorded[topic]])
        # Receive times in bag time: monotone, within the bag's span plus the settle time.
        assert np.all(np.diff(stamps) >= 0)
        assert source[topic][0][0] <= stamps[0] and stamps[-1] <= source[topic][-1][0] + 1e9
    with Reader(out) as reader:
        qos = {c.topic: c.ext.offered_qos_profiles for c in reader.connections}
    assert qos['/odom'][0].reliability == QosReliability.BEST_EFFORT
    assert qos['/cmd_vel'][0].reliability == QosReliability.RELIABLE
    assert '[motion_model_replay] published 360 messages' in result.stderr


def wait_for_messages(expected, timeout: float = 5.0) -> None:
    """
    Wait until each ``(received, count)`` list holds ``count`` messages, or ``timeout`` (s).

    The last messages may still be in flight when the player exits; a lost one never comes,
    and the caller's assertions then fail or tolerate it as they should.
    """
    deadline = time.monotonic() + timeout
    while any(len(received) < count for received, count in expected) \
            and time.monotonic() < deadline:
        time.sleep(0.05)


def test_rate_timing_clock_and_remap(bags, listener):
    """A 2 s bag at --rate 2 takes 1 s; /clock runs monotone in bag time."""
    odom = listener.subscribe(Odometry, '/odom', BEST_EFFORT)
    cmd = listener.subscribe(Twist, '/robot/cmd_vel', RELIABLE)
    clock = listener.subscribe(Clock, '/clock', BEST_EFFORT, raw=False)
    result = run_replay(bags['short'], '--rate', '2', '--clock', '--topics', '/odom',
                        '/cmd_vel', '--remap', '/cmd_vel:=/robot/cmd_vel',
                        '--wait-for-subscribers', '1', '--wait-timeout', '20')
    assert result.returncode == 0, result.stderr
    source = bag_messages(bags['short'])
    wait_for_messages([(odom, len(source['/odom'])), (cmd, len(source['/cmd_vel']))])
    assert [d for _, d in odom] == [d for _, d in source['/odom']]
    assert [d for _, d in cmd] == [d for _, d in source['/cmd_vel']]

    # The schedule is absolute (no accumulated drift), so each message's error is its own
    # wake-up jitter plus localhost DDS latency (< 1 ms).  Measured on this shared 2-core VM:
    # median 0.1 ms, p95 1-10 ms, rare spikes up to ~150 ms when other jobs run.  Hence the
    # slope of receive time over bag time must be 1/2 within 2 %, the typical error small,
    # and the 0.99 s span (1.98 s / 2) right within 0.15 s. The slope is the median of the
    # slopes between messages at least a quarter of the bag apart (Theil-Sen): a least-squares
    # fit was tilted to 0.489 once by a few late deliveries on a loaded machine.
    recv = np.array([t for t, _ in odom])
    recv -= recv[0]
    stamps = np.array([t for t, _ in source['/odom']]) * 1e-9
    stamps -= stamps[0]
    first_index, second_index = np.triu_indices(len(stamps), k=len(stamps) // 4)
    slope = float(np.median((recv[second_index] - recv[first_index])
                            / (stamps[second_index] - stamps[first_index])))
    offset = float(np.median(recv - slope * stamps))
    assert slope == pytest.approx(0.5, rel=0.02)
    assert np.median(np.abs(recv - (offset + slope * stamps))) < 0.005
    assert recv[-1] == pytest.approx(stamps[-1] / 2.0, abs=0.15)
    # the achieved rate it reports agrees with the slope measured above (within its 2 %)
    reported = re.search(r'published .* rate ([0-9.]+)x', result.stderr)
    assert reported and float(reported.group(1)) == pytest.approx(2.0, rel=0.02)

    values = np.array([m.clock.sec * 10**9 + m.clock.nanosec for _, m in clock])
    assert len(values) > 100  # one before each message, plus ticks
    assert np.all(np.diff(values) >= 0)
    first, last = source['/cmd_vel'][0][0], source['/odom'][-1][0]
    assert values[0] >= first and values[-1] <= last
    assert values[-1] >= last - 50_000_000


@pytest.mark.shared_data
def test_real_humble_recording_odom_best_effort(listener):
    shared_data.require(REAL_BAG)
    best_effort = listener.subscribe(Odometry, '/odom', BEST_EFFORT)
    reliable = listener.subscribe(Odometry, '/odom', RELIABLE)
    result = run_replay(REAL_BAG, '--topics', '/odom', '--rate', '10', '--quiet',
                        '--wait-for-subscribers', '1', '--wait-timeout', '20')
    assert result.returncode == 0, result.stderr
    source = [d for _, d in bag_messages(REAL_BAG)['/odom']]
    wait_for_messages([(best_effort, len(source))])
    got = [d for _, d in best_effort]
    # Best effort may lose a sample under load; what arrives is unchanged and in order.
    assert len(source) == 920
    assert len(got) >= 0.98 * len(source)
    assert is_subsequence(got, source)
    assert reliable == []  # a reliable subscription never matches the best-effort /odom


def test_in_process_player_and_recorder(bags, ros_node, tmp_path):
    """The classes work in-process on a caller's (spun) node, as the demo uses them."""
    out = tmp_path / 'in_process'
    player = BagPlayer(bags['short'], topics=['/odom', 'cmd_vel'], fast=True, clock=True,
                       remap={'/odom': '/in_process/odom', '/cmd_vel': '/in_process/cmd_vel'})
    try:
        player.create_publishers(ros_node)
        recorder = TopicRecorder(ros_node, out, ['/in_process/odom', '/in_process/cmd_vel'],
                                 storage='mcap', time_source=player.now_ns)
        recorder.discover(timeout=5.0)
        recorder.start()
        player.wait_for_subscribers(1, timeout=10.0)
        stats = player.play()
        player.settle(0.3)
        assert recorder.stop() == stats.published == 120
    finally:
        player.close()
    assert stats.clock_published >= 120 and not stats.interrupted
    source = bag_messages(bags['short'])
    recorded = bag_messages(out)
    assert [d for _, d in recorded['/in_process/odom']] == [d for _, d in source['/odom']]
    assert [d for _, d in recorded['/in_process/cmd_vel']] == [d for _, d in source['/cmd_vel']]


def test_ctrl_c_keeps_a_complete_recording(bags, tmp_path):
    out = tmp_path / 'interrupted'
    proc = subprocess.Popen(replay_cmd(bags['sqlite3'], '--topics', '/odom',
                                       '--record', out, '--record-topics', '/odom'),
                            cwd=REPO, env=replay_env(), stderr=subprocess.PIPE, text=True)
    watchdog = threading.Timer(30.0, proc.kill)
    watchdog.start()
    try:
        first = proc.stderr.readline()  # the first progress line: playing for 1 s
        assert first.startswith('[motion_model_replay]'), first
        proc.send_signal(signal.SIGINT)
        stderr = first + proc.stderr.read()
        proc.wait(timeout=20)
    finally:
        watchdog.cancel()
    assert proc.returncode == 130, stderr
    assert 'Traceback' not in stderr and 'interrupted' in stderr
    with Reader(out) as reader:
        count = reader.message_count
    assert 0 < count < 300


# --------------------------------------------------------------------------------------------
# Errors: exit code 2 and one line, never a traceback


def _truncated_copy(bag, tmp_path):
    copy = tmp_path / 'truncated'
    shutil.copytree(bag, copy)
    db3 = next(copy.glob('*.db3'))
    size = db3.stat().st_size
    with open(db3, 'r+b') as handle:
        handle.truncate(size // 2)
    return copy


def _unknown_type_bag(tmp_path):
    store = get_typestore(Stores.ROS2_JAZZY)
    store.register(get_types_from_msg('int32 value\nstring label', 'mystery_msgs/msg/Widget'))
    widget = store.types['mystery_msgs/msg/Widget']
    path = tmp_path / 'unknown_type'
    with Writer(path, version=Writer.VERSION_LATEST) as writer:
        conn = writer.add_connection('/widget', 'mystery_msgs/msg/Widget', typestore=store)
        for i in range(3):
            data = store.serialize_cdr(widget(value=i, label='w'), 'mystery_msgs/msg/Widget')
            writer.write(conn, 1_700_000_000_000_000_000 + i * 10**8, bytes(data))
    return path


@pytest.mark.parametrize('case, expected', [
    ('nonexistent', 'does not exist'),
    ('truncated', 'malformed'),
    ('unknown_type', "unknown message type 'mystery_msgs/msg/Widget'"),
    ('missing_topic', 'topic(s) /no_such_topic not in the bag'),
])
def test_errors_exit_2_with_one_line(bags, tmp_path, case, expected):
    args = {
        'nonexistent': lambda: [tmp_path / 'no_such_bag'],
        'truncated': lambda: [_truncated_copy(bags['sqlite3'], tmp_path)],
        'unknown_type': lambda: [_unknown_type_bag(tmp_path)],
        'missing_topic': lambda: [bags['mcap'], '--topics', '/odom', '/no_such_topic'],
    }[case]()
    result = run_replay(*args)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert 'Traceback' not in result.stderr
    assert lines[0].startswith('motion_model_replay: error: ')
    assert expected in lines[0]


@pytest.mark.parametrize('topic, lingers', [('/odom', True), ('/cmd_vel', False)])
def test_best_effort_publishers_linger_after_the_last_message(bags, ros_node, topic, lingers):
    """Best-effort /odom: the publishers stay BEST_EFFORT_LINGER s; reliable: acks suffice."""
    player = BagPlayer(bags['short'], topics=[topic], fast=True,
                       remap={topic: f'/linger{topic}'})
    try:
        player.create_publishers(ros_node)
        player.play()
        started = time.monotonic()
        player.linger()
        waited = time.monotonic() - started
        if lingers:  # play() itself took part of the linger (its ack wait found no reliable)
            assert 0.5 * BEST_EFFORT_LINGER <= waited <= BEST_EFFORT_LINGER + 0.05
        else:
            assert waited < 0.01
        started = time.monotonic()
        player.linger()  # the grace period has passed: nothing more to wait
        assert time.monotonic() - started < 0.01
    finally:
        player.close()
