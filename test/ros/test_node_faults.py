"""
Bad input: the node rejects or re-initialises, warns once per kind, and never publishes NaN.

Each kind is sent several times in a burst; the node must log it exactly once (the throttle
allows one report per 10 s), keep running and keep every published particle finite. The last
test stops the node with SIGTERM and reads the per-kind counts from its statistics line.
"""

import math
import re
import signal
import time

import numpy as np
import pytest
from ros_harness import compose, NodeProcess, now_stamp, pose_error, RosClient

from motion_model_ros.core.angles import quaternion_from_yaw

pytestmark = pytest.mark.ros

ZERO_ALPHAS = {f'odometry__alpha{i}': 0.0 for i in range(1, 5)}
NOISY_ALPHAS = {f'odometry__alpha{i}': 0.2 for i in range(1, 5)}


@pytest.fixture(scope='module')
def node():
    process = NodeProcess({'num_particles': 300, 'random_seed': 11, 'initial_cov.xx': 0.0,
                           'initial_cov.yy': 0.0, 'initial_cov.aa': 0.0}).start()
    yield process
    process.close()


@pytest.fixture(scope='module')
def client(node):
    ros = RosClient()
    ros.wait_for_node()
    ros.odometry_until_cloud((0.0, 0.0, 0.0))  # the first pose anchors the cloud
    yield ros
    ros.close()


@pytest.fixture(autouse=True)
def checks(node, client):
    client.set(model='odometry', **ZERO_ALPHAS)
    yield
    assert node.alive() or node.returncode == 0, node.output
    assert client.non_finite_clouds == 0


def _reported_once(node, kind, timeout=5.0):
    pattern = r'\[' + kind + ';'
    assert node.wait_for_output(pattern, timeout), f'no warning of kind {kind}'
    time.sleep(0.3)  # the rest of the burst has been processed by now
    assert node.count(pattern) == 1, node.output


def _moves_exactly(client, start=(0.0, 0.0, 0.0), delta=(0.4, 0.0, 0.1)):
    client.anchor(start)
    mark = client.mark()
    stamp = client.move(delta)
    cloud = client.wait_for_stamp(mark, stamp)
    assert cloud is not None, 'the node stopped updating after bad input'
    assert pose_error(cloud.poses, compose(start, delta)) < 1e-9


def test_non_finite_pose(node, client):
    mark = client.mark()
    x, y, _ = client.odom_pose
    for bad in [(math.nan, y, 0.0), (x, math.inf, 0.0), (x, y, math.nan), (-math.inf, y, 0.0),
                (math.nan, math.nan, math.nan)]:
        client.odometry(bad)
    _reported_once(node, 'non_finite_odometry_pose')
    assert client.clouds_since(mark) == []
    _moves_exactly(client)


def test_non_finite_twist(node, client):
    client.set(model='velocity', velocity__source='odom')
    mark = client.mark()
    for bad in [(math.inf, 0.0), (0.1, -math.inf), (math.nan, 0.0)]:
        client.odometry(client.odom_pose, twist=bad)
    _reported_once(node, 'non_finite_odometry_twist')
    time.sleep(0.3)
    assert client.clouds_since(mark) == []
    client.set(model='odometry')
    _moves_exactly(client)


def test_zero_and_non_finite_quaternion(node, client):
    mark = client.mark()
    for q in [(0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0), (0.0, 0.0, math.nan, 1.0)]:
        client.odometry(compose(client.odom_pose, (0.5, 0.0, 0.0)), quaternion=q)
    _reported_once(node, 'invalid_quaternion')
    assert client.clouds_since(mark) == []
    _moves_exactly(client)


def test_non_normalised_quaternion_is_fine(node, client):
    client.anchor((1.0, 1.0, 0.0))
    mark = client.mark()
    target = compose(client.odom_pose, (0.3, 0.1, 0.4))
    stamp = client.odometry(target, quaternion=3.0 * np.array(quaternion_from_yaw(target[2])))
    cloud = client.wait_for_stamp(mark, stamp)
    assert cloud is not None
    assert pose_error(cloud.poses, compose((1.0, 1.0, 0.0), (0.3, 0.1, 0.4))) < 1e-9
    assert not node.count(r'\[invalid_quaternion; \d+ more')


def test_stamps_going_backwards_reinitialise_the_cloud(node, client):
    client.set(**NOISY_ALPHAS)
    client.move((0.5, 0.0, 0.0))
    for _ in range(3):
        mark = client.mark()
        sec, nanosec = now_stamp()
        stamp = (sec - 30, nanosec)  # a looped bag, a restarted simulation
        target = compose(client.odom_pose, (0.05, 0.0, 0.0))
        client.odometry(target, stamp=stamp)
        cloud = client.wait_for_stamp(mark, stamp)
        assert cloud is not None, 'no re-initialised cloud'
        # initial_pose_from_odom with zero initial covariance: every particle at the pose
        assert pose_error(cloud.poses, target) < 1e-9
        client.move((0.05, 0.0, 0.0))  # forward again (stamp now)
        time.sleep(0.05)
    _reported_once(node, 'time_went_backwards')
    client.set(**ZERO_ALPHAS)
    _moves_exactly(client)


def test_odometry_jump_reanchors_without_moving(node, client):
    client.anchor((0.0, 0.0, 0.0))
    mark = client.mark()
    client.move((5.0, 0.0, 0.0))  # a teleport of the odometry
    client.move((0.0, 0.0, 2.0))  # a heading reset
    _reported_once(node, 'odometry_jump')
    assert client.clouds_since(mark) == []
    stamp = client.move((0.3, 0.0, 0.0))
    cloud = client.wait_for_stamp(mark, stamp)
    assert pose_error(cloud.poses, (0.3, 0.0, 0.0)) < 1e-9  # only the motion after the jump


def test_mixed_bad_input_never_yields_nan(node, client):
    client.set(**NOISY_ALPHAS)
    client.reset()
    rng = np.random.default_rng(5)
    mark = client.mark()
    specials = [math.nan, math.inf, -math.inf, 1e300, -1e300, 0.0]
    for _ in range(60):
        kind = rng.integers(4)
        if kind == 0:
            client.move(rng.normal(0.0, 0.3, 3))
        elif kind == 1:
            pose = client.odom_pose.copy()
            pose[rng.integers(3)] = specials[rng.integers(len(specials))]
            client.odometry(pose, stamp=None)
        elif kind == 2:
            client.odometry(client.odom_pose, quaternion=rng.choice(specials, 4))
        else:
            client.initial_pose(rng.normal(0.0, 1.0, 3), np.diag(rng.choice(specials, 3)))
        time.sleep(0.005)
    client.move((0.5, 0.0, 0.0))
    time.sleep(0.5)
    clouds = client.clouds_since(mark)
    assert clouds, 'nothing published'
    assert all(np.all(np.isfinite(c.poses)) for c in clouds)
    assert client.non_finite_clouds == 0
    assert node.alive()


def test_sigterm_stops_cleanly_and_counts_every_warning(node, client):
    assert node.stop(signal.SIGTERM) == 0
    output = node.output
    assert 'Traceback' not in output
    match = re.search(r'statistics\]: (.*); warnings: (.*)', output)
    assert match, output
    counts = dict(item.split('=') for item in match.group(2).split(', '))
    assert int(counts['non_finite_odometry_pose']) >= 5  # logged once, every one counted
    assert int(counts['invalid_quaternion']) >= 3
    assert int(counts['non_finite_odometry_twist']) == 3
    assert int(counts['time_went_backwards']) == 3
    assert int(counts['odometry_jump']) >= 2
