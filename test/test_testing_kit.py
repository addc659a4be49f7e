"""The public testing kit, motion_model_ros.testing: isolation, processes, lifecycle, measures."""

import os
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from motion_model_ros.testing import (
    claim_domain_id, drive_lifecycle, is_isolated, isolated_environment, NodeProcess,
    ros_arguments, RosProcess, tracking_error)
from motion_model_ros.testing.environment import domain_lock


def test_isolated_environment_keeps_dds_local_and_the_rest():
    base = {'ROS_DOMAIN_ID': '0', 'ROS_STATIC_PEERS': '10.0.0.2', 'ROS_LOCALHOST_ONLY': '0',
            'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET', 'MY_ROBOT': 'r2'}
    env = isolated_environment(base)
    assert env == {'ROS_DOMAIN_ID': str(claim_domain_id()), 'MY_ROBOT': 'r2',
                   'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'}
    assert base['ROS_DOMAIN_ID'] == '0'  # a copy: the caller's mapping is untouched
    assert is_isolated(env) and not is_isolated(base)
    assert claim_domain_id() == claim_domain_id()  # one claim per process
    assert os.environ['ROS_DOMAIN_ID'] == str(claim_domain_id())  # the plugin applied it


def test_claimed_domain_is_locked_against_other_processes():
    assert domain_lock().name.endswith(f'/motion_model_ros_domains/{claim_domain_id()}.lock')
    probe = textwrap.dedent(f'''
        import fcntl, sys
        handle = open({domain_lock().name!r}, 'w')
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            sys.exit(3)
        sys.exit(0)''')
    assert subprocess.run([sys.executable, '-c', probe]).returncode == 3


def test_ros_arguments_order():
    assert ros_arguments({'num_particles': 10, 'model': 'velocity', 'update_rate': 5.0,
                          'fold_reverse': False},
                         params_files=['a.yaml', 'b.yaml'], namespace='/robot1',
                         node_name='mm', remaps=['odom:=wheel/odom'], use_sim_time=True) == [
        '--ros-args', '--params-file', 'a.yaml', '--params-file', 'b.yaml',
        '-p', 'use_sim_time:=true', '-p', 'num_particles:=10', '-p', "model:='velocity'",
        '-p', 'update_rate:=5.0', '-p', 'fold_reverse:=false', '-r', '__ns:=/robot1',
        '-r', '__node:=mm', '-r', 'odom:=wheel/odom']
    assert ros_arguments() == ['--ros-args']


def test_node_process_passes_the_configuration_through():
    node = NodeProcess({'random_seed': 3}, params_files=['odometry.yaml'], namespace='/r1/')
    assert node.args == ['--ros-args', '--params-file', 'odometry.yaml',
                         '-p', 'random_seed:=3', '-r', '__ns:=/r1/']
    assert node.command[:3] == [sys.executable, '-m', 'motion_model_ros.ros.node']
    assert node.node_path == '/r1/motion_model'
    assert node.env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    assert node.env['ROS_DOMAIN_ID'] == str(claim_domain_id())
    lifecycle = NodeProcess(lifecycle_state='inactive')
    assert lifecycle.args == ['--ros-args', '-p', 'autostart:=false']
    lifecycle.close()
    with pytest.raises(ValueError, match='lifecycle_state'):
        NodeProcess(lifecycle_state='finalized')
    node.close()  # never started: nothing to stop, the temporary log is removed
    assert not node.log_path.exists()


def test_ros_process_output_and_temporary_log(tmp_path):
    script = 'import os; print(os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"], ' \
             'os.environ["ROS_DOMAIN_ID"])'
    process = RosProcess([sys.executable, '-c', script],
                         env={**os.environ, 'ROS_DOMAIN_ID': '0'}).start()
    assert process.wait_for_output('LOCALHOST', timeout=20)
    assert process.process.wait(20) == 0  # it ends by itself (a SIGINT now could race it)
    assert process.stop() == 0
    log = process.log_path
    process.close()
    assert not log.exists()
    assert process.output.split() == ['LOCALHOST', str(claim_domain_id())]
    kept = RosProcess([sys.executable, '-c', 'print("kept")'], log_path=tmp_path / 'p.log')
    with kept:
        assert kept.wait_for_output('kept', timeout=20)
        kept.process.wait(20)
    assert (tmp_path / 'p.log').read_text().strip() == 'kept'


def test_tracking_error_exact():
    reference_stamps = [0, 1_000_000_000, 2_000_000_000]
    reference = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 2.0, 0.0]]
    # at 0.5 s the truth is (0.5, 0), at 1.5 s (1, 1); the estimates are 0.3 and 0.4 m off
    error = tracking_error([500_000_000, 1_500_000_000], [[0.5, 0.3], [1.4, 1.0]],
                           reference_stamps, reference, max_gap_ns=600_000_000)
    assert error.errors == pytest.approx([0.3, 0.4], abs=1e-15)
    assert error.rms == pytest.approx(np.sqrt((0.09 + 0.16) / 2), abs=1e-15)
    assert error.max == pytest.approx(0.4, abs=1e-15) and error.count == 2
    with pytest.raises(ValueError, match='no reference'):
        tracking_error([2_500_000_000], [[0.0, 0.0]], reference_stamps, reference)
    with pytest.raises(ValueError, match='no reference'):  # a gap of 0.5 s > 0.1 s
        tracking_error([500_000_000], [[0.0, 0.0]], reference_stamps, reference)


LIFECYCLE_NODE = textwrap.dedent('''
    import rclpy
    from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn

    class Probe(LifecycleNode):
        def on_configure(self, state):
            self.get_logger().info('configured')
            return TransitionCallbackReturn.SUCCESS

    rclpy.init()
    node = Probe('lifecycle_probe')
    node.declare_parameter('autostart', True)
    print('autostart', node.get_parameter('autostart').value, flush=True)
    try:
        rclpy.spin(node)
    except KeyboardInterrupt:
        pass
    ''')


@pytest.mark.ros
def test_node_started_in_a_lifecycle_state(tmp_path):
    script = tmp_path / 'lifecycle_probe.py'
    script.write_text(LIFECYCLE_NODE)
    with NodeProcess(command=[sys.executable, str(script)], node_name='lifecycle_probe',
                     namespace='/kit', lifecycle_state='inactive') as node:
        assert node.node_path == '/kit/lifecycle_probe'
        assert node.wait_for_output('autostart False') and node.wait_for_output('configured')
        assert drive_lifecycle(node.node_path, 'inactive') == 'inactive'
        assert drive_lifecycle(node.node_path, 'active') == 'active'
        assert drive_lifecycle(node.node_path, 'unconfigured') == 'unconfigured'
        with pytest.raises(TimeoutError):
            drive_lifecycle('/kit/no_such_node', 'active', timeout=1.0)


@pytest.mark.ros
def test_the_node_started_inactive_through_the_fixture(motion_model_node, ros_client):
    node = motion_model_node({'initial_pose_from_odom': False, 'num_particles': 10},
                             namespace='/kit_lc', lifecycle_state='inactive')
    client = ros_client('/kit_lc', lifecycle=True)
    assert client.get_state() == 'inactive'
    assert drive_lifecycle(node.node_path, 'active') == 'active'
    client.wait_for_node()
    assert client.anchor((1.0, 2.0, 0.5)).poses.shape == (10, 3)  # active: clouds flow
    assert client.get_state() == 'active' and node.alive()


@pytest.mark.ros
def test_wait_for_node_returns_once_the_node_counts_this_client(motion_model_node, ros_client):
    """The node's own side of the match, from its diagnostics, not a fixed settle."""
    from motion_model_ros.testing import status_values
    from motion_model_ros.testing.client import NODE_SIDE_WAIT
    motion_model_node({'num_particles': 10}, namespace='/kit_wait')
    client = ros_client('/kit_wait')
    client.wait_for_node()
    # the node itself counts every input and output of this client
    values = status_values(client.statuses[-1])
    assert values['lifecycle state'] == 'active', values
    assert values['odom topic'] == '/kit_wait/odom' and values['odom publishers'] == '2'
    assert values['cmd_vel publishers'] == values['initialpose publishers'] == '1', values
    assert values['particlecloud subscribers'] == values['pose_estimate subscribers'] == '1'
    # the wait itself: met on the node's counts (not the fixed settle) ...
    endpoints = ([client.odom_pub, client.odom_best_effort_pub, client.cmd_pub],
                 [client.cloud_sub, client.estimate_sub])
    assert client._node_side_matched(*endpoints, time.monotonic() + NODE_SIDE_WAIT)
    # ... and not met for a topic the node does not count (then wait_for_node settles)
    from nav_msgs.msg import Odometry
    other = client.node.create_publisher(Odometry, 'wheel/odom', 10)
    assert not client._node_side_matched([other], [], time.monotonic() + 3.0)
    # without diagnostics there is nothing to read: the fixed settle instead
    blind = ros_client('/kit_wait', diagnostics=False)
    assert not blind._node_side_matched([blind.odom_pub], [], float('inf'))
