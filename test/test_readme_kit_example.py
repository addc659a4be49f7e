import sys

from motion_model_ros.testing import assert_spread_below, assert_tracks, read_clouds, read_path
from motion_model_ros.testing import replay_bag, wait_for_graph

pytest_plugins = ['motion_model_ros.testing']
MY_MEASUREMENT_NODE = [sys.executable, '-m', 'motion_model_ros.examples.position_fixes']


def test_my_stack_tracks_the_ground_truth(motion_model_node, ros_process, sample_bag, tmp_path):
    motion_model_node({'initial_cov.xx': 0.0, 'initial_cov.yy': 0.0}, use_sim_time=True)
    ros_process(MY_MEASUREMENT_NODE + ['--ros-args', '-p', 'use_sim_time:=true'])
    wait_for_graph({'particlecloud': 1, 'particles_in': 1})  # the loop is connected
    replay_bag(sample_bag, topics=['/odom', '/ground_truth'], rate=4.0, record=tmp_path / 'out')
    clouds, truth = read_clouds(tmp_path / 'out'), read_path(sample_bag, '/ground_truth')
    assert_spread_below(clouds, 0.8)  # metres: the open-loop cloud spreads to 2.9 m
    assert_tracks([c.stamp_ns for c in clouds], [c.poses.mean(axis=0) for c in clouds],
                  truth.stamp_ns, truth.poses, max_rms=0.4, max_error=1.0)
