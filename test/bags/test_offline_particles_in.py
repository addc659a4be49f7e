"""The offline mode takes particle sets from a bag topic /particles_in, as the node does."""

import math

from bag_checks import bag_messages, rewrite_bag, STORE
import numpy as np
import pytest
from rosbags.rosbag2 import Reader

from motion_model_ros.bags.offline import run_offline
from motion_model_ros.bags.sample_bag import write_sample_bag
from motion_model_ros.ros import messages
from motion_model_ros.ros.cdr import decode_pose_array, encode_pose_array


def test_offline_takes_sets_from_the_bag(tmp_path):
    """A bag topic /particles_in: offline re-applies the motion since each set, as the node."""
    sample = write_sample_bag(tmp_path / 'sample', duration=4.0, seed=2).path
    with Reader(sample) as reader:
        odom = [(t, bytes(d)) for c, t, d in reader.messages()
                if c.topic == '/odom']
    start = odom[0][0]
    # a set stamped 1.0 s into the bag, recorded 1.5 s in (0.5 s late); one in another frame
    sets = np.array([[0.0, 1.0, 0.0], [0.0, -1.0, 0.0]])
    stamp = divmod(start + 1_000_000_000, 1_000_000_000)
    extra = [('/particles_in', 'geometry_msgs/msg/PoseArray', start + 1_500_000_000 + 5_000_000,
              encode_pose_array(sets, 'odom', *stamp)),
             ('/particles_in', 'geometry_msgs/msg/PoseArray', start + 2_500_000_000 + 5_000_000,
              encode_pose_array(sets, 'map', *stamp))]
    bag = rewrite_bag(sample, tmp_path / 'with_sets', extra=extra)
    parameters = {'random_seed': 4, 'num_particles': 50, 'update_min_d': 0.0,
                  'update_min_a': 0.0, 'odometry.alpha1': 0.0, 'odometry.alpha2': 0.0,
                  'odometry.alpha3': 0.0, 'odometry.alpha4': 0.0,
                  # every 5 mm step is a translation (not a turn in place): the motions then
                  # compose to the odometry's relative pose exactly
                  'odometry.min_translation': 0.0}
    stats = run_offline(bag, tmp_path / 'out', parameters)
    assert stats.warnings == {'particles_in_frame': 1}
    clouds = [decode_pose_array(d) for _, d in bag_messages(tmp_path / 'out')['/particlecloud']]
    # by hand: the odometry poses at the set's stamp and at each later cloud's stamp
    odometry = {}
    for _, data in odom:
        msg = STORE.deserialize_cdr(data, 'nav_msgs/msg/Odometry')
        event = messages.odometry_event(msg)
        odometry[msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec] = event[1:4]
    base = np.array(odometry[start + 1_000_000_000])
    after = [c for c in clouds if c[0] * 10**9 + c[1] > start + 1_500_000_000]
    assert after and all(c[3].shape == (2, 3) for c in after)
    before = [c for c in clouds if c[0] * 10**9 + c[1] <= start + 1_500_000_000]
    assert all(c[3].shape == (50, 3) for c in before)
    for sec, nanosec, _, poses in after:
        pose = np.array(odometry[sec * 10**9 + nanosec])
        # zero alphas: each particle moved by the odometry's motion since the set's stamp,
        # expressed in its own frame (all headings 0 here: the same translation and turn)
        c, s = math.cos(base[2]), math.sin(base[2])
        dx, dy = pose[0] - base[0], pose[1] - base[1]
        local = np.array([c * dx + s * dy, -s * dx + c * dy])
        turn = math.remainder(pose[2] - base[2], 2 * math.pi)
        expected = sets.copy()
        expected[:, :2] += local
        expected[:, 2] += turn
        assert poses == pytest.approx(expected, abs=1e-9)
