"""
The node with the odometry model, over real DDS: clouds, stamps, gates, spread, parameters.

One node process serves the whole module; each test starts from the same parameters
(``BASELINE``) and re-draws the cloud where it needs an exact start (``client.anchor``).
"""

import math
import time

import numpy as np
import pytest
from ros_harness import compose, NodeProcess, pose_error, RosClient

from motion_model_ros.core.particles import MAX_PARTICLES

pytestmark = pytest.mark.ros

N = 2000
ZERO_ALPHAS = {f'odometry__alpha{i}': 0.0 for i in range(1, 5)}
BASELINE = dict(model='odometry', **ZERO_ALPHAS, update_min_d=0.25, update_min_a=0.2,
                max_published_poses=0, max_publish_rate=0.0, num_particles=N,
                initial_pose_from_odom=True, initial_cov__xx=0.25, initial_cov__yy=0.25,
                initial_cov__aa=0.0685)


@pytest.fixture(scope='module')
def node():
    process = NodeProcess({'num_particles': N, 'random_seed': 3, 'odometry.alpha1': 0.0,
                           'odometry.alpha2': 0.0, 'odometry.alpha3': 0.0,
                           'odometry.alpha4': 0.0}).start()
    yield process
    process.close()


@pytest.fixture(scope='module')
def client(node):
    ros = RosClient()
    ros.wait_for_node()
    yield ros
    ros.close()


@pytest.fixture(autouse=True)
def baseline(request, node, client):
    if request.node.name != 'test_first_odometry_initialises_cloud':
        client.set(**BASELINE)
    yield
    assert node.alive(), node.output
    assert client.non_finite_clouds == 0


def _estimate_xyt(msg):
    q = msg.pose.pose.orientation
    cov = np.asarray(msg.pose.covariance).reshape(6, 6)[np.ix_([0, 1, 5], [0, 1, 5])]
    mean = (msg.pose.pose.position.x, msg.pose.pose.position.y, 2.0 * math.atan2(q.z, q.w))
    return np.array(mean), cov


def _cloud_stats(poses):
    theta = math.atan2(np.mean(np.sin(poses[:, 2])), np.mean(np.cos(poses[:, 2])))
    mean = np.array([poses[:, 0].mean(), poses[:, 1].mean(), theta])
    dev = poses - mean
    dev[:, 2] = (dev[:, 2] + math.pi) % (2 * math.pi) - math.pi
    return mean, dev.T @ dev / len(poses)


def test_first_odometry_initialises_cloud(client):
    mark = client.mark()
    stamp, cloud = client.odometry_until_cloud((1.5, -2.0, 0.7))
    assert cloud.frame_id == 'odom'
    assert cloud.poses.shape == (N, 3)
    mean, cov = _cloud_stats(cloud.poses)
    assert np.allclose(mean, (1.5, -2.0, 0.7), atol=0.1)
    assert np.allclose(np.diag(cov), (0.25, 0.25, 0.0685), rtol=0.15)
    estimate = client.wait_for_estimate(
        mark, lambda m: (m.header.stamp.sec, m.header.stamp.nanosec) == stamp)
    assert estimate is not None and estimate.header.frame_id == 'odom'
    est_mean, est_cov = _estimate_xyt(estimate)
    assert np.allclose(est_mean, mean, atol=1e-9)
    assert np.allclose(est_cov, cov, rtol=1e-6, atol=1e-12)


@pytest.mark.parametrize('delta', [(0.3, 0.4, 0.3), (0.0, 0.0, -0.5), (-0.3, 0.0, 0.0),
                                   (0.2, -0.2, 1.2)])
def test_zero_alphas_move_every_particle_exactly(client, delta):
    start = (1.0, 2.0, 0.5)
    client.anchor(start)
    mark = client.mark()
    stamp = client.move(delta)
    cloud = client.wait_for_stamp(mark, stamp)
    assert cloud is not None, f'no cloud stamped {stamp}'
    assert pose_error(cloud.poses, compose(start, delta)) < 1e-9
    estimate = client.wait_for_estimate(
        mark, lambda m: (m.header.stamp.sec, m.header.stamp.nanosec) == stamp)
    mean, cov = _estimate_xyt(estimate)
    assert pose_error(mean[None, :], compose(start, delta)) < 1e-9
    assert np.allclose(cov, 0.0, atol=1e-18)


def test_update_gates(client):
    client.anchor((0.0, 0.0, 0.0))
    mark = client.mark()
    quiet = [client.move((0.1, 0.0, 0.0)), client.move((0.1, 0.0, 0.0))]  # 0.2 m <= 0.25
    stamp = client.move((0.1, 0.0, 0.0))  # 0.3 m: crosses update_min_d
    cloud = client.wait_for_stamp(mark, stamp)
    assert cloud is not None
    assert pose_error(cloud.poses, (0.3, 0.0, 0.0)) < 1e-9
    time.sleep(0.2)
    assert [c.stamp for c in client.clouds_since(mark)] == [stamp]
    assert not set(quiet) & {c.stamp for c in client.clouds_since(mark)}

    mark = client.mark()
    client.move((0.0, 0.0, 0.1))
    client.move((0.0, 0.0, 0.08))  # turned 0.18 rad <= 0.2
    stamp = client.move((0.0, 0.0, 0.07))  # 0.25 rad
    cloud = client.wait_for_stamp(mark, stamp)
    assert cloud is not None
    assert pose_error(cloud.poses, (0.3, 0.0, 0.25)) < 1e-9
    time.sleep(0.2)
    assert [c.stamp for c in client.clouds_since(mark)] == [stamp]


def test_alphas_spread_the_cloud(client):
    client.set(odometry__alpha3=0.1)  # translation noise from translation only
    client.anchor((0.0, 0.0, 0.0))
    variances = []
    for _ in range(2):
        mark = client.mark()
        stamp = client.move((0.5, 0.0, 0.0))
        cloud = client.wait_for_stamp(mark, stamp)
        assert cloud is not None
        assert np.max(np.abs(cloud.poses[:, 1:])) < 1e-12  # no rotation noise at all
        variances.append(float(np.var(cloud.poses[:, 0])))
    # alpha3 * trans^2 per update: 0.025 m^2, then 0.05 m^2 (N = 2000: 3 % standard error)
    assert variances[0] == pytest.approx(0.025, rel=0.15)
    assert variances[1] == pytest.approx(0.05, rel=0.15)

    client.set(**{f'odometry__alpha{i}': 0.2 for i in range(1, 5)})
    client.anchor((0.0, 0.0, 0.0))
    spreads = []
    for _ in range(3):
        mark = client.mark()
        stamp = client.move((0.4, 0.1, 0.2))
        cloud = client.wait_for_stamp(mark, stamp)
        spreads.append(np.diag(_cloud_stats(cloud.poses)[1]))
    assert np.all(spreads[0] > 1e-4)
    assert np.all(spreads[1] > spreads[0]) and np.all(spreads[2] > spreads[1])


def test_best_effort_odometry_publisher(client):
    client.anchor((0.0, 0.0, 0.0))
    mark = client.mark()
    stamp = client.move((0.5, 0.0, 0.0), best_effort=True)
    cloud = client.wait_for_stamp(mark, stamp)
    assert cloud is not None, 'a best-effort odometry publisher is not heard'
    assert pose_error(cloud.poses, (0.5, 0.0, 0.0)) < 1e-9


def test_initialpose_redraws_from_mean_and_covariance(client, node):
    mean = (2.0, -1.0, 1.0)
    cov = np.array([[0.04, 0.01, 0.0], [0.01, 0.09, 0.0], [0.0, 0.0, 0.01]])
    mark = client.mark()
    client.initial_pose(mean, cov, frame_id='')  # an empty frame means global_frame_id
    cloud = client.wait_for_cloud(mark)
    assert cloud is not None and cloud.poses.shape == (N, 3)
    got_mean, got_cov = _cloud_stats(cloud.poses)
    assert np.allclose(got_mean, mean, atol=0.03)
    assert np.allclose(got_cov, cov, atol=0.15 * 0.09)
    estimate = client.wait_for_estimate(
        mark, lambda m: (m.header.stamp.sec, m.header.stamp.nanosec) == cloud.stamp)
    est_mean, est_cov = _estimate_xyt(estimate)
    assert np.allclose(est_mean, got_mean, atol=1e-9)
    assert np.allclose(est_cov, got_cov, rtol=1e-6)

    # rejected: other frame, not PSD, not finite, zero quaternion; the cloud stays
    mark = client.mark()
    client.initial_pose((5.0, 5.0, 0.0), np.eye(3) * 0.01, frame_id='map')
    client.initial_pose((5.0, 5.0, 0.0), [[1.0, 2.0, 0.0], [2.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    client.initial_pose((math.nan, 5.0, 0.0), np.eye(3) * 0.01)
    client.initial_pose((5.0, 5.0, 0.0), np.eye(3) * 0.01, quaternion=(0.0, 0.0, 0.0, 0.0))
    assert node.wait_for_output(r'initialpose in another frame.*map')
    assert node.wait_for_output(r'invalid initialpose.*positive semi-definite')
    time.sleep(0.3)
    assert client.clouds_since(mark) == []
    stamp = client.move((0.5, 0.0, 0.0))
    cloud = client.wait_for_stamp(mark, stamp)
    assert np.allclose(_cloud_stats(cloud.poses)[0][:2], compose(got_mean, (0.5, 0, 0))[:2],
                       atol=0.05)


def test_reset_service(client):
    client.set(initial_cov__xx=0.0, initial_cov__yy=0.0, initial_cov__aa=0.0)
    client.move((0.1, 0.0, 0.0))
    odom = client.odom_pose.copy()
    time.sleep(0.1)
    mark = client.mark()
    response = client.reset()
    assert response.success
    cloud = client.wait_for_cloud(mark)
    assert cloud is not None
    assert pose_error(cloud.poses, odom) < 1e-9  # initial_pose_from_odom: latest odometry

    client.set(initial_pose_from_odom=False, initial_pose__x=3.0, initial_pose__y=4.0,
               initial_pose__yaw=-2.0)
    mark = client.mark()
    assert client.reset().success
    cloud = client.wait_for_cloud(mark)
    assert pose_error(cloud.poses, (3.0, 4.0, -2.0)) < 1e-9


def test_max_published_poses_decimates(client):
    client.set(max_published_poses=300)
    client.anchor((0.0, 0.0, 0.0))
    mark = client.mark()
    stamp = client.move((0.5, 0.0, 0.0))
    cloud = client.wait_for_stamp(mark, stamp)
    assert cloud.poses.shape == (300, 3)
    assert pose_error(cloud.poses, (0.5, 0.0, 0.0)) < 1e-9
    client.set(max_published_poses=N + 1)
    mark = client.mark()
    stamp = client.move((0.5, 0.0, 0.0))
    assert client.wait_for_stamp(mark, stamp).poses.shape == (N, 3)


def test_num_particles_change(client):
    client.set(num_particles=700)
    client.anchor((0.0, 0.0, 0.0))
    mark = client.mark()
    stamp = client.move((0.5, 0.0, 0.0))
    assert client.wait_for_stamp(mark, stamp).poses.shape == (700, 3)


def test_max_publish_rate_never_drops_the_last_update(client):
    client.set(update_min_d=0.0, update_min_a=0.0, max_publish_rate=4.0)
    client.anchor((0.0, 0.0, 0.0))
    mark = client.mark()
    stamps = []
    started = time.monotonic()
    for _ in range(20):  # 40 Hz for 0.5 s, every message an update
        stamps.append(client.move((0.01, 0.0, 0.0)))
        time.sleep(0.025)
    sending = time.monotonic() - started  # longer than 0.5 s on a loaded machine
    last = client.wait_for_stamp(mark, stamps[-1], timeout=2.0)
    assert last is not None, 'the last update was never published'
    assert pose_error(last.poses, (0.2, 0.0, 0.0)) < 1e-9
    time.sleep(0.4)
    clouds = client.clouds_since(mark)
    assert clouds[-1].stamp == stamps[-1]
    assert set(c.stamp for c in clouds) <= set(stamps)
    # at most one cloud per 0.25 s window while sending, plus the deferred last one (not 20)
    assert 2 <= len(clouds) <= math.floor(sending * 4.0) + 2
    gaps = np.diff([c.received for c in clouds])
    # receipt times jitter with the load; the windows are 0.25 s apart at the node
    assert np.median(gaps) > 0.25 - 0.05, gaps


def test_parameter_changes_are_validated_as_a_whole(client):
    rejected = {
        'odometry__alpha2': -0.1,  # negative alpha
        'model': 'ackermann',  # unknown model
        'num_particles': 0,
        'update_min_d': 'far',  # wrong type
        'update_min_a': True,  # wrong type
        'noise__distribution': 'cauchy',
        'velocity__source': 'imu',
        'random_seed': 5,  # read-only
    }
    for name, value in rejected.items():
        (result,) = client.set_parameters(**{name: value})
        assert not result.successful, f'{name}={value!r} was accepted'
        assert result.reason
    (result,) = client.set_parameters(num_particles=MAX_PARTICLES + 1)
    assert not result.successful
    (result,) = client.set_parameters(num_particles=1.5)
    assert not result.successful
    # one bad value rejects the whole atomic change
    result = client.set_parameters_atomically(model='velocity', odometry__alpha1=-1.0)
    assert not result.successful
    assert client.get_parameters(
        'model', 'odometry__alpha1', 'odometry__alpha2', 'num_particles', 'update_min_d',
        'update_min_a', 'noise__distribution', 'random_seed') == [
            'odometry', 0.0, 0.0, N, 0.25, 0.2, 'normal', 3]
    # an integer for a float parameter is fine
    client.set(update_min_d=1)
    assert client.get_parameters('update_min_d') == [1.0]
    client.set(update_min_d=0.25)
    # nothing was half-applied: still the odometry model with zero noise and its gates
    client.anchor((0.0, 0.0, 0.0))
    mark = client.mark()
    client.move((0.2, 0.0, 0.0))
    stamp = client.move((0.2, 0.0, 0.0))
    cloud = client.wait_for_stamp(mark, stamp)
    assert pose_error(cloud.poses, (0.4, 0.0, 0.0)) < 1e-9
    assert len(client.clouds_since(mark)) == 1
