"""
Bags replayed through the running node over real DDS, recorded, and compared with offline.

Each run starts ``python -m motion_model_ros.ros.node`` with ``use_sim_time``, replays a bag with
``motion_model_replay --clock --record`` and stops the node; the recorded ``particlecloud``
and ``pose_estimate`` are checked against the gates, the bag's timeline and the model, and
against ``motion_model_offline`` over the same bag with the same seed, message by message.
"""

import math
import re
from pathlib import Path
import subprocess
import sys
import time

import numpy as np
import pytest
from ros_harness import NodeProcess, REPO, replay_bag, ReplayError
from rosbags.rosbag2 import Reader
from rosbags.typesys import get_typestore, Stores
import shared_data
from bag_checks import (bag_messages, broken_mcap_record_copy, engine_reference, garbage_copy,
                        gate_count, header_ns, offline_env, rewrite_bag, truncated_copy,
                        unknown_type_bag)

from motion_model_ros.ros.cdr import decode_pose_array, encode_pose_array
from motion_model_ros.bags.offline import run_offline
from motion_model_ros.bags.sample_bag import write_sample_bag

pytestmark = pytest.mark.ros

REAL_BAG = shared_data.NEATO_BAG
STORE = get_typestore(Stores.ROS2_JAZZY)
PARTICLES = 1000
SEED = 11
VELOCITY_ODOM = {'model': 'velocity', 'velocity.source': 'odom'}
#: A narrow initial cloud, so that the spread the motion adds dominates (m^2, rad^2).
NARROW_START = {'initial_cov.xx': 0.01, 'initial_cov.yy': 0.01, 'initial_cov.aa': 0.01}
#: Replay rate (bag s per wall s): fast, yet within the node's and the timer's slack.
RATE = 4.0


def replay(bag, out, *, rate=RATE, settle=0.6, storage='sqlite3', topics=('/odom', '/cmd_vel'),
           timeout=120.0):
    """Replay ``bag`` with /clock, recording the node's output into ``out`` (the kit's)."""
    return replay_bag(bag, topics=list(topics), rate=rate, record=out, record_storage=storage,
                      wait_timeout=30.0, settle=settle, timeout=timeout)


def online(bag, out, parameters, **kwargs):
    """
    Run the node with ``parameters`` (and sim time) while ``bag`` is replayed.

    With ``coalesce_backlog`` 0: a node that falls behind on a loaded machine still makes one
    update per message, as offline, so the clouds stay byte-comparable (coalescing, the
    default, is ``test/ros/test_node_coalescing.py``'s).
    """
    started = time.monotonic()
    with NodeProcess({**parameters, 'coalesce_backlog': 0}, use_sim_time=True) as node:
        try:
            replay(bag, out, **kwargs)
        except ReplayError as error:
            pytest.fail(f'{error}\n{node.output}')
        assert node.alive(), node.output
    # the statistics line at exit: nothing taken together
    counts = re.findall(r'\b(?:odometry|commands)_coalesced=(\d+)', node.output)
    assert counts and all(count == '0' for count in counts), node.output
    return bag_messages(out), time.monotonic() - started


def clouds_of(messages):
    return [data for _, data in messages.get('/particlecloud', [])]


def position_variance(data):
    poses = decode_pose_array(data)[3]
    return float(np.var(poses[:, 0]) + np.var(poses[:, 1]))


def estimates_finite(messages):
    for _, data in messages['/pose_estimate']:
        msg = STORE.deserialize_cdr(data, 'geometry_msgs/msg/PoseWithCovarianceStamped')
        values = [msg.pose.pose.position.x, msg.pose.pose.position.y,
                  msg.pose.pose.orientation.z, msg.pose.pose.orientation.w,
                  *msg.pose.covariance]
        if not all(math.isfinite(v) for v in values):
            return False
    return True


def last_odometry_ns(bag):
    """Return the header stamp (ns) of the bag's last odometry message."""
    with Reader(bag) as reader:
        conns = [c for c in reader.connections if c.topic == '/odom']
        return max(header_ns(data) for _, _, data in reader.messages(connections=conns))


def assert_same_as_offline(recorded, offline_messages, what, tail_from=None):
    """
    Assert that the node's clouds and estimates equal offline's byte for byte, in order.

    ``tail_from`` (ns) is given for the velocity model, whose timer processes the grid times
    after the last message (``tail_from``): offline writes a cloud for each, the node one per
    timer callback, which covers two grid times when it runs late; so there the node may
    skip a cloud offline has. A header stamp may also differ by up to 1 us (the particles
    may not): the node echoes a message's exact stamp when that message processed the grid
    time, and else rounds the float grid time, so a grid time that coincides with a message
    stamp is stamped either way, depending on whether the message or the timer came first.
    Returns ``(stamps rounded differently, clouds skipped in the tail)``.
    """
    if tail_from is None:
        for topic in ('/particlecloud', '/pose_estimate'):
            got = [d for _, d in recorded[topic]]
            want = [d for _, d in offline_messages[topic]]
            assert len(got) == len(want), (
                f'{what} {topic}: {len(got)} messages online, {len(want)} offline (a lost '
                'best-effort odometry message?)')
            for index, (a, b) in enumerate(zip(got, want)):
                assert a == b, f'{what} {topic}: update {index} differs'
        return 0, 0
    rounded = skipped = 0
    for topic in ('/particlecloud', '/pose_estimate'):
        want = iter(d for _, d in offline_messages[topic])
        for index, (_, a) in enumerate(recorded[topic]):
            for b in want:
                if abs(header_ns(a) - header_ns(b)) <= 1000:
                    break
                assert header_ns(b) > tail_from, (
                    f'{what} {topic}: no cloud online at {header_ns(b)} ns before the tail '
                    '(a lost best-effort odometry message?)')
                skipped += 1
            else:
                raise AssertionError(f'{what} {topic}: cloud {index} online has no match')
            assert a[12:] == b[12:], f'{what} {topic}: update {index} differs'
            rounded += a[:12] != b[:12]
        skipped += sum(1 for b in want if header_ns(b) > tail_from)
    return rounded, skipped


def assert_timeline(recorded, bag, slack_s):
    """Header stamps and record times lie on the bag's timeline."""
    with Reader(bag) as reader:
        start, end = reader.start_time, reader.end_time
    for topic in ('/particlecloud', '/pose_estimate'):
        for stamp, data in recorded[topic]:
            header = header_ns(data)
            assert start - 10**9 <= header <= end + int(slack_s * 1e9), (topic, header)
            assert stamp >= header - 1_000_000  # received after the motion it shows
            assert stamp <= end + int(slack_s * 1e9)


def assert_spread_grows(clouds, slack=0.9):
    variances = [position_variance(d) for d in clouds]
    peak = 0.0
    for index, value in enumerate(variances):
        assert value >= slack * peak, (index, value, peak)
        peak = max(peak, value)
    assert variances[-1] > 2.0 * variances[0], variances
    return variances


@pytest.fixture(scope='module')
def bags(tmp_path_factory):
    """Return two 8 s sample bags, sqlite3 and MCAP: half a leg and a turn of the loop."""
    root = tmp_path_factory.mktemp('integration_bags')
    return {
        'sqlite3': write_sample_bag(root / 'eight_sqlite3', duration=8.0, seed=5).path,
        'mcap': write_sample_bag(root / 'eight_mcap', storage='mcap', duration=8.0,
                                 seed=5).path,
    }


@pytest.mark.parametrize('storage', ['sqlite3', 'mcap'])
@pytest.mark.parametrize('model', ['odometry', 'velocity_odom'])
def test_replay_through_node_matches_offline(bags, tmp_path, model, storage):
    # a 5 Hz grid: the node has one period to handle each odometry message, 200 ms of wall
    # time at rate 1 (at RATE, 50 ms proved too short for a loaded CI machine once)
    parameters = {'random_seed': SEED, 'num_particles': PARTICLES,
                  'update_min_d': 0.1, 'update_min_a': 0.1, **NARROW_START,
                  **({**VELOCITY_ODOM, 'update_rate': 5.0} if model == 'velocity_odom' else {})}
    bag = bags[storage]
    rate = 1.0 if model == 'velocity_odom' else RATE
    # the settle time covers the same bag time after the last message (the velocity tail)
    recorded, wall = online(bag, tmp_path / 'online', parameters, storage=storage, rate=rate,
                            settle=0.6 * RATE / rate)
    offline_stats = run_offline(bag, tmp_path / 'offline', parameters, storage=storage)
    offline_messages = bag_messages(tmp_path / 'offline')
    engine, expected = engine_reference(bag, parameters)
    clouds = clouds_of(recorded)
    # the count the gates (odometry) or the grid (velocity) give for this path
    if model == 'odometry':
        assert expected == gate_count(bag, 0.1, 0.1)[0] + 1
    assert expected == offline_stats.clouds and offline_stats.updates == engine.update_count
    assert len(clouds) == len(recorded['/pose_estimate'])
    assert all(np.isfinite(decode_pose_array(d)[3]).all() for d in clouds)
    assert all(decode_pose_array(d)[3].shape == (PARTICLES, 3) for d in clouds)
    assert estimates_finite(recorded)
    assert_timeline(recorded, bag, slack_s=0.6 * RATE + 2.0)
    variances = assert_spread_grows(clouds)
    rounded, skipped = assert_same_as_offline(
        recorded, offline_messages, f'{model}/{storage}',
        None if model == 'odometry' else last_odometry_ns(bag))
    assert len(clouds) == expected - skipped // 2 and skipped <= 4
    # the last cloud is where both runs end: the same particles
    assert clouds[-1][12:] == clouds_of(offline_messages)[-1][12:]
    print(f'\n[{model}/{storage}] {len(clouds)} clouds identical to offline ({rounded} stamps '
          f'rounded differently, {skipped // 2} tail clouds skipped), position variance '
          f'{variances[0]:.3f} -> {variances[-1]:.3f} m^2, online run {wall:.1f} s, offline '
          f'{offline_stats.wall_time:.2f} s')


def test_velocity_from_unstamped_commands_close_to_offline(bags, tmp_path):
    """cmd_vel Twist is stamped on receipt: same statistics as offline, not the same bits."""
    parameters = {'random_seed': SEED, 'num_particles': 2000, 'model': 'velocity',
                  **NARROW_START}
    recorded, _ = online(bags['sqlite3'], tmp_path / 'online', parameters)
    run_offline(bags['sqlite3'], tmp_path / 'offline', parameters)
    got, want = clouds_of(recorded), clouds_of(bag_messages(tmp_path / 'offline'))
    assert abs(len(got) - len(want)) <= max(2, len(want) // 10), (len(got), len(want))
    assert all(np.isfinite(decode_pose_array(d)[3]).all() for d in got)
    assert_spread_grows(got)
    a, b = decode_pose_array(got[-1])[3], decode_pose_array(want[-1])[3]
    assert position_variance(got[-1]) == pytest.approx(position_variance(want[-1]), rel=0.15)
    sigma = math.sqrt(position_variance(want[-1]) / 2)
    assert np.hypot(*(a[:, :2].mean(0) - b[:, :2].mean(0))) < 0.5 * sigma


# --------------------------------------------------------------------------------------------
# The real recording


def _odometry_end(bag):
    with Reader(bag) as reader:
        conns = [c for c in reader.connections if c.topic == '/odom']
        *_, (conn, _, data) = reader.messages(connections=conns)
        msg = STORE.deserialize_cdr(data, conn.msgtype)
    q = msg.pose.pose.orientation
    return np.array([msg.pose.pose.position.x, msg.pose.pose.position.y,
                     2.0 * math.atan2(q.z, q.w)])


def _summary(poses):
    mean = poses[:, :2].mean(0)
    heading = math.atan2(np.sin(poses[:, 2]).mean(), np.cos(poses[:, 2]).mean())
    return mean, heading, np.sqrt(np.var(poses[:, 0]) + np.var(poses[:, 1]))


@pytest.mark.shared_data
@pytest.mark.parametrize('model', ['odometry', 'velocity_odom'])
def test_real_recording_through_node(tmp_path, model):
    """
    The Neato recording (Humble, best-effort /odom) through the node with both models.

    The velocity model's grid runs at 1 Hz here: the recording's odometry arrives up to
    0.32 s after its stamp, and the node's timer waits one period for late messages.
    """
    shared_data.require(REAL_BAG)
    parameters = {'random_seed': SEED, 'num_particles': 2000,
                  **({**VELOCITY_ODOM, 'update_rate': 1.0} if model != 'odometry' else {})}
    # rate 4 (not faster): best-effort /odom, so a message dropped under a busy machine's
    # load would shift the gates and fail the bit-identity below for a reason not ours
    recorded, wall = online(REAL_BAG, tmp_path / 'online', parameters, rate=RATE,
                            settle=0.5)
    stats = run_offline(REAL_BAG, tmp_path / 'offline', parameters)
    clouds = clouds_of(recorded)
    count, path, rotation = gate_count(REAL_BAG, 0.25, 0.2)
    assert path == pytest.approx(8.4, abs=0.3) and rotation == pytest.approx(6.7, abs=0.3)
    _, expected = engine_reference(REAL_BAG, parameters)
    if model == 'odometry':
        assert expected == count + 1
        assert max(path / 0.25, rotation / 0.2) <= count <= path / 0.25 + rotation / 0.2
    else:
        with Reader(REAL_BAG) as reader:
            span = reader.duration / 1e9
        assert 0.5 * span <= expected <= span + 3  # 1 Hz while the odometry moves
    assert expected == stats.clouds
    assert all(np.isfinite(decode_pose_array(d)[3]).all() for d in clouds)
    assert estimates_finite(recorded)
    assert_spread_grows(clouds)
    offline_messages = bag_messages(tmp_path / 'offline')
    rounded, skipped = assert_same_as_offline(
        recorded, offline_messages, f'neato/{model}',
        None if model == 'odometry' else last_odometry_ns(REAL_BAG))
    assert len(clouds) == expected - skipped // 2 and skipped <= 4
    assert clouds[-1][12:] == clouds_of(offline_messages)[-1][12:]
    # the cloud's mean stays near the odometry's end pose, with a spread the alphas imply
    poses = decode_pose_array(clouds[-1])[3]
    mean, heading, spread = _summary(poses)
    end = _odometry_end(REAL_BAG)
    other = run_offline(REAL_BAG, tmp_path / 'other_seed', {**parameters, 'random_seed': 99})
    assert other.clouds == stats.clouds
    other_poses = decode_pose_array(clouds_of(bag_messages(tmp_path / 'other_seed'))[-1])[3]
    assert _summary(other_poses)[2] == pytest.approx(spread, rel=0.15)
    assert np.hypot(*(mean - end[:2])) < 0.5 * spread
    assert 0.5 < spread < 8.0
    print(f'\n[neato/{model}] {len(clouds)} clouds (path {path:.2f} m, {rotation:.2f} rad), '
          f'final mean ({mean[0]:.2f}, {mean[1]:.2f}) m, {heading:.2f} rad vs odometry end '
          f'({end[0]:.2f}, {end[1]:.2f}) m, {end[2]:.2f} rad; position spread '
          f'{spread:.2f} m (other seed {_summary(other_poses)[2]:.2f} m); identical to '
          f'offline ({rounded} stamps rounded differently, {skipped // 2} tail clouds '
          f'skipped); online run '
          f'{wall:.1f} s, offline {stats.wall_time:.2f} s')


@pytest.mark.shared_data
def test_real_recording_offline_from_commands(tmp_path):
    """Offline only: the velocity model from the recording's cmd_vel (stamped on receipt)."""
    shared_data.require(REAL_BAG)
    stats = run_offline(REAL_BAG, tmp_path / 'out', {'random_seed': SEED, 'model': 'velocity'})
    clouds = clouds_of(bag_messages(tmp_path / 'out'))
    assert len(clouds) == stats.clouds > 100
    assert all(np.isfinite(decode_pose_array(d)[3]).all() for d in clouds)
    mean, heading, spread = _summary(decode_pose_array(clouds[-1])[3])
    end = _odometry_end(REAL_BAG)
    print(f'\n[neato/velocity from cmd_vel, offline] {stats.clouds} clouds, final mean '
          f'({mean[0]:.2f}, {mean[1]:.2f}) m, {heading:.2f} rad vs odometry end '
          f'({end[0]:.2f}, {end[1]:.2f}) m; position spread {spread:.2f} m')
    assert 0.5 < spread < 8.0


# --------------------------------------------------------------------------------------------
# Replay errors not covered by test_replay.py: exit 2, one line, no recording left behind


def _run_replay(*args):
    return subprocess.run([sys.executable, '-m', 'motion_model_ros.bags.replay',
                           *[str(a) for a in args]], cwd=REPO, env=offline_env(),
                          capture_output=True, text=True, timeout=60)


@pytest.mark.parametrize('case, expected', [
    ('garbage_sqlite3', 'file is not a database'),
    ('truncated_mcap', 'cannot read bag'),
    ('broken_mcap_record', 'after 0 messages: Truncated record'),
    ('record_exists', 'already exists'),
    ('only_unknown_types', 'no topics to play'),
])
def test_replay_errors_leave_no_recording(bags, tmp_path, case, expected):
    out = tmp_path / 'recording'
    bag = {
        'garbage_sqlite3': lambda: garbage_copy(bags['sqlite3'], tmp_path / 'bag'),
        'truncated_mcap': lambda: truncated_copy(bags['mcap'], tmp_path / 'bag'),
        'broken_mcap_record': lambda: broken_mcap_record_copy(bags['mcap'], tmp_path / 'bag'),
        'record_exists': lambda: bags['sqlite3'],
        'only_unknown_types': lambda: unknown_type_bag(tmp_path / 'bag'),
    }[case]()
    if case == 'record_exists':
        out.mkdir()
    result = _run_replay(bag, '--fast', '--skip-unknown', '--record', out, '--record-topics',
                         'particlecloud', '--record-types',
                         'particlecloud:=geometry_msgs/msg/PoseArray', '--wait-timeout', '0.5')
    assert result.returncode == 2, result.stderr
    lines = [line for line in result.stderr.strip().splitlines()
             if not line.startswith('[motion_model_replay] warning: skipping topic')]
    assert len(lines) == 1 and 'Traceback' not in result.stderr, result.stderr
    assert lines[0].startswith('motion_model_replay: error: ') and expected in lines[0]
    assert (out.exists() and not any(out.iterdir())) if case == 'record_exists' \
        else not out.exists()
    assert not [p for p in Path(tmp_path).iterdir() if p.name.startswith('.recording.')]


# --------------------------------------------------------------------------------------------
# particles_in: sets from a measurement step, in the bag, through the node and offline


def with_particle_sets(bag, out, count=800, late_s=0.5, every_s=2.0, gap_s=0.1, seed=3):
    """
    Copy ``bag`` with ``/particles_in`` sets added; return the new bag and the set count.

    Every ``every_s`` s a set, stamped ``late_s`` before its record time (so the motion since
    is re-applied): ``count`` particles around the odometry pose of their stamp. The odometry
    within ``gap_s`` of each set is dropped, so that online too the set is handled between
    the same two odometry messages as offline on a loaded machine (with 20 ms between them a
    set overtook an odometry message once, and the two orders draw the noise differently).
    """
    rng = np.random.default_rng(seed)
    with Reader(bag) as reader:
        conns = [c for c in reader.connections if c.topic == '/odom']
        odometry = [(t, header_ns(bytes(d)), STORE.deserialize_cdr(bytes(d), c.msgtype))
                    for c, t, d in reader.messages(connections=conns)]
    start = odometry[0][0]
    extra = []
    for index, (record, _, _) in enumerate(odometry):
        if record - start < every_s * 1e9 * (len(extra) + 1):
            continue
        stamp_index = max(0, index - int(round(late_s * 50)))  # 50 Hz odometry
        _, stamp, msg = odometry[stamp_index]
        pose = msg.pose.pose
        centre = [pose.position.x, pose.position.y,
                  2.0 * math.atan2(pose.orientation.z, pose.orientation.w)]
        poses = centre + rng.normal(0.0, 0.05, (count, 3))
        extra.append(('/particles_in', 'geometry_msgs/msg/PoseArray', record + 10_000_000,
                      encode_pose_array(poses, 'odom', *divmod(stamp, 10**9))))
    set_times = [record for _, _, record, _ in extra]

    def drop_nearby_odometry(topic, msgtype, timestamp, data):
        near = any(abs(timestamp - t) < gap_s * 1e9 for t in set_times)
        return [] if topic == '/odom' and near else [(topic, msgtype, timestamp, data)]
    return rewrite_bag(bag, out, drop_nearby_odometry, extra=extra), len(extra)


@pytest.mark.parametrize('model', ['odometry', 'velocity_odom'])
def test_particle_sets_through_node_match_offline(bags, tmp_path, model):
    """The same sets in the bag: online and offline clouds are the same bytes."""
    bag, sets = with_particle_sets(bags['sqlite3'], tmp_path / 'with_sets')
    assert sets == 3
    parameters = {'random_seed': SEED, 'num_particles': PARTICLES,
                  'update_min_d': 0.1, 'update_min_a': 0.1, **NARROW_START,
                  **({**VELOCITY_ODOM, 'update_rate': 5.0} if model == 'velocity_odom' else {})}
    # rate 1: 10 ms of wall time between an odometry message and the set recorded after it
    recorded, wall = online(bag, tmp_path / 'online', parameters, rate=1.0,
                            topics=('/odom', '/cmd_vel', '/particles_in'), settle=0.6 * RATE)
    stats = run_offline(bag, tmp_path / 'offline', parameters)
    assert not stats.warnings
    offline_messages = bag_messages(tmp_path / 'offline')
    counts = [decode_pose_array(d)[3].shape[0] for d in clouds_of(offline_messages)]
    assert counts[0] == PARTICLES and counts[-1] == 800  # the sets brought their count
    rounded, skipped = assert_same_as_offline(
        recorded, offline_messages, f'{model}/particles_in',
        None if model == 'odometry' else last_odometry_ns(bag))
    clouds = clouds_of(recorded)
    assert clouds[-1][12:] == clouds_of(offline_messages)[-1][12:]
    print(f'\n[{model}/particles_in] {len(clouds)} clouds identical to offline with {sets} '
          f'sets ({rounded} stamps rounded differently, {skipped // 2} tail clouds skipped), '
          f'online run {wall:.1f} s')
