"""
Coalescing at topic level: odometry queued while the node was busy is one update, no motion lost.

The node runs in-process on a private context and is not spun while a burst of odometry
messages goes out, so they queue in its subscription (the robot's messages while an update of
a large cloud runs); the first callback then takes them all. Zero noise and zero initial spread:
every particle must be the burst's last pose, exactly, after fewer updates than messages
(the default ``coalesce_backlog``), or after one update per message with ``coalesce_backlog``
0 (never coalesce: the offline mode's updates).
"""

import math
import os
import time

import numpy as np
import pytest
from ros_harness import compose, spin_until

pytestmark = pytest.mark.ros

BURST = 12


@pytest.mark.parametrize('model, coalesce_backlog', [('odometry', None), ('omni', None),
                                                     ('odometry', 0), ('odometry', BURST + 1),
                                                     ('odometry', 'set to 0 when active')])
def test_a_queued_odometry_burst_is_one_update_with_all_its_motion(model, coalesce_backlog):
    import rclpy
    from nav_msgs.msg import Odometry
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from motion_model_ros.ros.node import MotionModelNode

    values = {'model': model, 'num_particles': 30, 'random_seed': 2, 'update_min_d': 0.0,
              'update_min_a': 0.0, 'initial_cov.xx': 0.0, 'initial_cov.yy': 0.0,
              'initial_cov.aa': 0.0, 'max_publish_rate': 0.0,
              **{f'{model}.alpha{i}': 0.0 for i in range(1, 6 if model == 'omni' else 5)}}
    if isinstance(coalesce_backlog, int):
        values['coalesce_backlog'] = coalesce_backlog
    context = Context()
    rclpy.init(context=context)
    try:
        node = MotionModelNode(f'coalescing_{os.getpid()}', context=context,
                               parameter_overrides=[Parameter(k, value=v)
                                                    for k, v in values.items()])
        assert node.autostart_transitions(), node.configure_error
        if isinstance(coalesce_backlog, str):  # a parameter change takes effect at once
            result, = node.set_parameters([Parameter('coalesce_backlog', value=0)])
            assert result.successful, result.reason
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        driver = rclpy.create_node(f'coalescing_driver_{os.getpid()}', context=context)
        publisher = driver.create_publisher(
            Odometry, 'odom', QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE))
        assert spin_until(executor, lambda: publisher.get_subscription_count() >= 1)
        start = np.array([1.0, -0.5, 0.2])
        # the anchor alone, then a burst nobody takes until the executor spins again
        poses = [start] + [compose(start, (0.04 * k, 0.01 * k, 0.03 * k))
                           for k in range(1, BURST + 1)]

        def send(index):
            message = Odometry()
            message.header.frame_id = 'odom'
            message.header.stamp.sec, message.header.stamp.nanosec = 100, index * 10_000_000
            message.pose.pose.position.x, message.pose.pose.position.y = poses[index][:2]
            message.pose.pose.orientation.z = math.sin(poses[index][2] / 2)
            message.pose.pose.orientation.w = math.cos(poses[index][2] / 2)
            publisher.publish(message)

        send(0)
        assert spin_until(executor, lambda: node.engine.anchored)
        for index in range(1, BURST + 1):
            send(index)
        time.sleep(0.5)  # delivered into the subscription's queue (no spin meanwhile)
        handler = node._handler
        assert spin_until(executor, lambda: node._received['odom'] == BURST + 1)
        if coalesce_backlog is None:
            assert 1 <= handler.updates < BURST  # coalesced: fewer updates than messages
            assert handler.coalesced['odometry'] == BURST - handler.updates
        else:  # off, or a backlog shorter than the threshold: one update per message
            assert handler.updates == BURST and handler.coalesced['odometry'] == 0
        error = node.engine.particles.poses - poses[-1]
        error[:, 2] = (error[:, 2] + math.pi) % (2 * math.pi) - math.pi
        assert np.abs(error).max() < 1e-9  # no motion lost
        driver.destroy_node()
        executor.shutdown()
        node.close()
    finally:
        context.try_shutdown()
