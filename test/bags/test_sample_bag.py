"""Tests of motion_model_ros.bags.sample_bag: written bags read back with rosbags (no rclpy)."""

import math
import os
from pathlib import Path
import subprocess
import sys

import numpy as np
import pytest
from rosbags.interfaces import QosDurability, QosReliability
from rosbags.rosbag2 import Reader
from rosbags.typesys import get_typestore, Stores

from motion_model_ros.bags import sample_bag
from motion_model_ros.bags.sample_bag import (default_duration, ground_truth_path, simulate,
                                              write_sample_bag)

REPO = Path(__file__).resolve().parents[2]
STORE = get_typestore(Stores.ROS2_JAZZY)
START_NS = 1_700_000_000_000_000_000


def read_bag(path):
    """Return {topic: [(bag timestamp ns, raw bytes)]} and {topic: connection}."""
    messages = {}
    with Reader(path) as reader:
        conns = {c.topic: c for c in reader.connections}
        for conn, stamp, data in reader.messages():
            messages.setdefault(conn.topic, []).append((stamp, bytes(data)))
    return messages, conns


@pytest.fixture(scope='module', params=['sqlite3', 'mcap'])
def written(request, tmp_path_factory):
    path = tmp_path_factory.mktemp('sample') / f'loop_{request.param}'
    info = write_sample_bag(path, storage=request.param, seed=0)
    messages, conns = read_bag(path)
    return info, messages, conns


def test_storage_files_and_metadata(written):
    info, _, _ = written
    suffix = '.db3' if info.storage == 'sqlite3' else '.mcap'
    assert [p.suffix for p in info.path.iterdir() if p.name != 'metadata.yaml'] == [suffix]
    text = (info.path / 'metadata.yaml').read_text()
    assert 'version: 9' in text
    assert f'storage_identifier: {info.storage}' in text


def test_counts_rates_and_stamps(written):
    info, messages, _ = written
    duration = default_duration()  # 53 s: 0.5 s idle, the loop, 0.5 s idle
    assert 40.0 <= duration <= 60.0
    n_odom = math.ceil(duration * 50.0 - 1e-9)
    n_cmd = math.ceil(duration * 10.0 - 1e-9)
    counts = {topic: len(msgs) for topic, msgs in messages.items()}
    assert counts == {'/odom': n_odom, '/cmd_vel': n_cmd, '/ground_truth': n_odom}
    assert info.message_counts == counts
    for topic, period in (('/odom', 20_000_000), ('/ground_truth', 20_000_000),
                          ('/cmd_vel', 100_000_000)):
        stamps = np.array([t for t, _ in messages[topic]])
        assert stamps[0] == START_NS
        assert np.all(np.diff(stamps) == period), topic  # exact rates, strictly monotone
    every = sorted(t for msgs in messages.values() for t, _ in msgs)
    assert info.duration == pytest.approx((every[-1] - every[0]) * 1e-9)
    # Header stamps equal bag timestamps, frames as documented.
    for topic, child in (('/odom', 'base_link'), ('/ground_truth', 'base_link_ground_truth')):
        for stamp, data in messages[topic][::97]:
            msg = STORE.deserialize_cdr(data, 'nav_msgs/msg/Odometry')
            assert msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec == stamp
            assert msg.header.frame_id == 'odom'
            assert msg.child_frame_id == child


def test_offered_qos(written):
    _, _, conns = written
    for topic, reliability in (('/odom', QosReliability.BEST_EFFORT),
                               ('/cmd_vel', QosReliability.RELIABLE),
                               ('/ground_truth', QosReliability.RELIABLE)):
        profiles = conns[topic].ext.offered_qos_profiles
        assert len(profiles) == 1
        assert profiles[0].reliability == reliability, topic
        assert profiles[0].durability == QosDurability.VOLATILE
        assert profiles[0].depth == 10


def _poses(messages, topic):
    rows = []
    for _, data in messages[topic]:
        msg = STORE.deserialize_cdr(data, 'nav_msgs/msg/Odometry')
        q = msg.pose.pose.orientation
        rows.append((msg.pose.pose.position.x, msg.pose.pose.position.y,
                     2.0 * math.atan2(q.z, q.w), msg.twist.twist.linear.x,
                     msg.twist.twist.angular.z))
    return np.array(rows)


def _wrap(a):
    return (np.asarray(a) + math.pi) % (2.0 * math.pi) - math.pi


def test_ground_truth_matches_path_function_and_closes(written):
    info, messages, _ = written
    truth = _poses(messages, '/ground_truth')
    path = ground_truth_path()
    np.testing.assert_allclose(truth[:, 0], path.x, atol=1e-12)
    np.testing.assert_allclose(truth[:, 1], path.y, atol=1e-12)
    np.testing.assert_allclose(_wrap(truth[:, 2] - path.theta), 0.0, atol=1e-9)
    np.testing.assert_allclose(truth[:, 3], path.v, atol=1e-12)
    np.testing.assert_allclose(path.t, np.arange(len(path.t)) * 0.02, atol=1e-12)
    # A closed loop of 4 legs (10 m) and 4 quarter arcs of radius 0.5 m.
    assert info.path_length == pytest.approx(10.0 + 2.0 * math.pi * 0.5, rel=0.01)
    assert info.total_rotation == pytest.approx(2.0 * math.pi, rel=0.01)
    assert math.hypot(path.x[-1], path.y[-1]) < 0.01
    assert abs(_wrap(path.theta[-1])) < 0.01
    # The bounding box of the rectangle-ish loop: 3 m + arcs by 2 m + arcs.
    assert path.x.max() == pytest.approx(3.5, abs=0.05)
    assert path.y.max() == pytest.approx(3.0, abs=0.05)


def test_odometry_drifts_but_stays_close(written):
    info, messages, _ = written
    odom = _poses(messages, '/odom')
    truth = _poses(messages, '/ground_truth')
    err = np.hypot(odom[:, 0] - truth[:, 0], odom[:, 1] - truth[:, 1])
    assert err[0] == 0.0
    assert 1e-3 < err[-1] < 0.3  # seed 0: about 4 cm after 13 m
    assert err[-1] == pytest.approx(info.final_drift, abs=1e-9)
    assert np.max(np.abs(_wrap(odom[:, 2] - truth[:, 2]))) < 0.1
    # Twist is the measured velocity: close to the true one, but noisy.
    dv = odom[1:, 3] - truth[1:, 3]
    assert 0.0 < np.std(dv) < 0.02
    assert np.max(np.abs(odom[1:, 4] - truth[1:, 4])) < 0.2


@pytest.mark.parametrize('seed', [1, 2, 3, 4])
def test_drift_bounded_for_other_seeds(seed):
    traj = simulate(seed=seed)
    err = np.hypot(*(traj.odom[:, :2] - traj.truth[:, :2]).T)
    assert 1e-3 < err.max() < 0.6  # 0.3 % to 4 % of the 13 m path
    assert np.max(np.abs(traj.odom[:, 2] - traj.truth[:, 2])) < 0.35


def test_cmd_vel_is_the_commanded_loop(written):
    _, messages, _ = written
    cmds = np.array([(m.linear.x, m.angular.z) for m in (
        STORE.deserialize_cdr(d, 'geometry_msgs/msg/Twist') for _, d in messages['/cmd_vel'])])
    distinct = {(round(v, 6), round(w, 6)) for v, w in cmds}
    turn = (round(sample_bag.TURN_SPEED, 6), round(sample_bag.TURN_RATE, 6))
    assert distinct == {(0.0, 0.0), (sample_bag.STRAIGHT_SPEED, 0.0), turn}
    assert np.all(cmds[:5] == 0.0) and np.all(cmds[-5:] == 0.0)  # idle at both ends
    assert np.sum(cmds[:, 1] != 0.0) == 4 * 30  # four 3 s turns at 10 Hz


def test_deterministic_for_a_seed(tmp_path):
    a = write_sample_bag(tmp_path / 'a', seed=7, duration=8.0)
    b = write_sample_bag(tmp_path / 'b', seed=7, duration=8.0)
    c = write_sample_bag(tmp_path / 'c', seed=8, duration=8.0, storage='mcap')
    ma, _ = read_bag(a.path)
    mb, _ = read_bag(b.path)
    mc, _ = read_bag(c.path)
    assert ma == mb
    assert ma['/ground_truth'] == mc['/ground_truth']  # the truth does not depend on the seed
    assert ma['/cmd_vel'] == mc['/cmd_vel']
    assert ma['/odom'] != mc['/odom']
    assert a.message_counts == {'/cmd_vel': 80, '/odom': 400, '/ground_truth': 400}


def test_options_rates_and_errors(tmp_path):
    info = write_sample_bag(tmp_path / 'r', duration=2.0, odom_rate=20.0, cmd_rate=5.0,
                            ground_truth=False, start_time=1.6e9)
    messages, _ = read_bag(info.path)
    assert sorted(messages) == ['/cmd_vel', '/odom']
    assert len(messages['/odom']) == 40 and len(messages['/cmd_vel']) == 10
    assert messages['/odom'][0][0] == 1_600_000_000_000_000_000
    with pytest.raises(FileExistsError):
        write_sample_bag(info.path)
    with pytest.raises(ValueError):
        write_sample_bag(tmp_path / 'x', storage='rosbag1')
    with pytest.raises(ValueError):
        write_sample_bag(tmp_path / 'y', odom_rate=0.0)
    (tmp_path / 'notabag').mkdir()
    (tmp_path / 'notabag' / 'precious.txt').write_text('keep me')
    with pytest.raises(FileExistsError):
        write_sample_bag(tmp_path / 'notabag', overwrite=True)
    assert (tmp_path / 'notabag' / 'precious.txt').exists()


def test_cli(tmp_path, capsys):
    out = tmp_path / 'cli_bag'
    assert sample_bag.main([str(out), '--storage', 'mcap', '--seed', '3',
                            '--duration', '3']) == 0
    assert 'wrote' in capsys.readouterr().out
    assert sorted(p.name for p in out.iterdir()) == ['cli_bag_0.mcap', 'metadata.yaml']
    assert sample_bag.main([str(out)]) == 2
    err = capsys.readouterr().err
    assert 'already exists' in err and len(err.strip().splitlines()) == 1
    assert sample_bag.main([str(out), '--overwrite', '--duration', '2']) == 0
    assert sorted(p.name for p in out.iterdir()) == ['cli_bag_0.db3', 'metadata.yaml']


def test_module_does_not_import_rclpy():
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get('PYTHONPATH', ''))
    code = ('import sys; import motion_model_ros.bags.sample_bag; '
            'assert "rclpy" not in sys.modules, "rclpy imported"')
    result = subprocess.run([sys.executable, '-c', code], cwd=REPO, env=env,
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
