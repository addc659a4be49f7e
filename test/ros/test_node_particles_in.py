"""
particles_in over real DDS: the node takes a set, and its next clouds continue from it.

Zero alphas, so every cloud is exact: a set stamped before the node's latest motion must
come out moved by exactly the motion since its stamp (re-applied), then by the next one.
Uses the public testing kit's fixtures (``motion_model_node``, ``ros_client``).
"""

import math

import numpy as np
from pose_arrays import pose_array_bytes
import pytest

from motion_model_ros.testing import compose, now_stamp, pose_error

pytestmark = pytest.mark.ros

EXACT = {'num_particles': 5, 'random_seed': 1, 'update_min_d': 0.0, 'update_min_a': 0.0,
         'initial_pose_from_odom': False, 'initial_cov.xx': 0.0, 'initial_cov.yy': 0.0,
         'initial_cov.aa': 0.0, 'odometry.min_translation': 0.0,
         **{f'odometry.alpha{i}': 0.0 for i in range(1, 5)}}


def moved(poses, *motions):
    """Apply odometry motions ``(dx, dy, dyaw)`` (robot frame) to each pose, exactly."""
    out = np.array(poses, dtype=np.float64)
    for motion in motions:
        out = np.array([compose(pose, motion) for pose in out])  # a few test particles
    return out


def assert_poses(cloud, expected):
    assert cloud is not None, 'no cloud'
    assert cloud.poses.shape == np.shape(expected)
    assert max(pose_error(cloud.poses[i:i + 1], expected[i]) for i in range(len(expected))) \
        < 1e-9, (cloud.poses, expected)


def test_sets_replace_the_cloud_and_late_ones_get_their_motion(motion_model_node, ros_client):
    node = motion_model_node(EXACT, namespace='/pin')
    client = ros_client('/pin', particles_in=True)
    client.wait_for_node()
    client.anchor((0.0, 0.0, 0.0))
    step = (0.1, 0.0, 0.2)  # 0.1 m forward, then a 0.2 rad turn: in the robot's frame
    client.odometry((0.0, 0.0, 0.0))
    stamps = []
    for _ in range(3):
        mark = client.mark()
        stamps.append(client.move(step))
        assert client.wait_for_stamp(mark, stamps[-1]) is not None
    # the cloud of the first update comes back from a "measurement step" after the third:
    # the two motions since its stamp are re-applied
    late = np.array([[1.0, 2.0, 0.5], [-3.0, 0.5, -2.0]])
    client.particles(late, stamp=stamps[0])
    assert node.wait_for_output(r'the cloud has 2 particles now \(was 5', timeout=10), \
        node.output
    mark = client.mark()
    stamp = client.move(step)
    assert_poses(client.wait_for_stamp(mark, stamp), moved(late, step, step, step))

    # a best-effort publisher is accepted too; stamped now: nothing to re-apply
    current = np.array([[0.0, 0.0, 0.0], [5.0, 5.0, math.pi / 2], [1.0, -1.0, 3.0]])
    client.particles(current, stamp=stamp, best_effort=True)
    assert node.wait_for_output(r'the cloud has 3 particles now \(was 2', timeout=10)
    mark = client.mark()
    stamp = client.move(step)
    assert_poses(client.wait_for_stamp(mark, stamp), moved(current, step))

    # rejected whole, with a reason (one log line per kind: the zero quaternion's is counted
    # in the non-finite one's throttle): the cloud continues from the last good set
    good = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]
    nan = [math.nan, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]
    client.particles_pub.publish(pose_array_bytes([good, nan], 'odom', *now_stamp()))
    client.particles_pub.publish(pose_array_bytes([good, [0.0] * 7], 'odom', *now_stamp()))
    client.particles(np.zeros((4, 3)), frame_id='map')
    client.particles(np.zeros((4, 3)), stamp=(now_stamp()[0] + 5, 0))
    for pattern in (r'pose 1 of 2 has a non-finite position', r"frame 'map', expected 'odom'",
                    r'stamped in the future'):
        assert node.wait_for_output(pattern, timeout=10), (pattern, node.output)
    mark = client.mark()
    following = client.move(step)
    assert_poses(client.wait_for_stamp(mark, following), moved(current, step, step))

    # a re-drawn cloud restarts the history: a set from before it is too old
    client.anchor((0.0, 0.0, 0.0))
    client.particles(late, stamp=stamp)
    assert node.wait_for_output(r'older than the motion history', timeout=10)
    assert node.alive(), node.output
    assert client.non_finite_clouds == 0
