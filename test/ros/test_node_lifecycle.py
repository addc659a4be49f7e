"""
The managed node over real DDS: every lifecycle transition through the lifecycle services.

In each state the test checks what is and is not on the wire: unconfigured (no cloud or
estimate publisher, no subscription, the node's parameters not declared), inactive
(publishers, no subscriptions, nothing published), active (clouds and estimates), inactive
again (the cloud kept, published again on activation), unconfigured after cleanup (outputs
gone, parameters kept), finalized. A bad configuration fails the configure transition with
its reason and the process stays up; with ``autostart`` the same is a FATAL under the node's
actual name and exit code 1. SIGINT, repeated as a terminal plus ``ros2 launch`` send it,
ends the process with exit code 0 and no traceback.

Zero alphas and a zero initial covariance make every particle sit exactly on the expected
pose, so the clouds are checked exactly.
"""

import signal
import time

from lifecycle_msgs.msg import Transition
import pytest
from ros_harness import compose, NodeProcess, pose_error, RosClient, status_values, wait_until

pytestmark = pytest.mark.ros

N = 300
EXACT = {'num_particles': N, 'random_seed': 4, 'update_min_d': 0.0, 'update_min_a': 0.0,
         'initial_cov.xx': 0.0, 'initial_cov.yy': 0.0, 'initial_cov.aa': 0.0,
         **{f'odometry.alpha{i}': 0.0 for i in range(1, 5)}}
QUIET = 0.5  # s to wait for something that must not come (a local message takes < 10 ms)


def _stamp(msg):
    return (msg.header.stamp.sec, msg.header.stamp.nanosec)


def _wait_for_services(client: RosClient) -> None:
    for service in (client.change_state_client, client.get_state_client):
        assert service.wait_for_service(timeout_sec=20.0), service.srv_name


def _status(client, state, timeout=5.0):
    status = client.wait_for_status(
        lambda s: status_values(s)['lifecycle state'] == state, timeout)
    assert status is not None, f'no diagnostics in state {state}'
    return status


def _outputs(client):
    """Return how many publishers of particlecloud and pose_estimate the client sees."""
    return client.cloud_sub.get_publisher_count(), client.estimate_sub.get_publisher_count()


def test_every_transition_over_the_lifecycle_services():
    node = NodeProcess({'autostart': False, **EXACT}, namespace='/lifecycle').start()
    client = RosClient('/lifecycle', lifecycle=True, diagnostics=True)
    try:
        _wait_for_services(client)
        assert client.get_state() == 'unconfigured'
        # unconfigured: no outputs, no inputs, only autostart and use_sim_time declared
        status = _status(client, 'unconfigured')
        assert status.level == b'\x01' and 'nothing published' in status.message
        assert _outputs(client) == (0, 0)
        assert client.odom_pub.get_subscription_count() == 0
        assert client.get_parameters('num_particles') == []  # not declared (yet)
        assert client.get_parameters('autostart') == [False]

        # configure: publishers and ~/reset, no subscriptions yet, nothing published
        assert client.change_state(Transition.TRANSITION_CONFIGURE)
        assert client.get_state() == 'inactive'
        assert wait_until(lambda: _outputs(client) == (1, 1))
        assert client.reset_client.wait_for_service(timeout_sec=10.0)
        assert client.get_parameters('num_particles', 'update_min_d') == [N, 0.0]
        time.sleep(0.3)
        assert client.odom_pub.get_subscription_count() == 0
        client.odometry((1.0, 2.0, 0.5))
        time.sleep(QUIET)
        assert client.clouds == [] and client.estimates == []
        inactive = status_values(_status(client, 'inactive'))
        assert inactive['model'] == 'odometry'
        assert not [key for key in inactive if key.endswith((' topic', ' publishers'))]

        # activate: subscribed, the first odometry pose anchors the cloud, motion moves it
        assert client.change_state(Transition.TRANSITION_ACTIVATE)
        assert client.get_state() == 'active'
        assert wait_until(lambda: client.odom_pub.get_subscription_count() > 0)
        mark = client.mark()
        start, first = client.odometry_until_cloud((1.0, 2.0, 0.5))
        assert pose_error(first.poses, (1.0, 2.0, 0.5)) < 1e-12
        moved = client.move((0.5, 0.0, 0.1))
        cloud = client.wait_for_stamp(mark, moved)
        assert cloud is not None and pose_error(cloud.poses, client.odom_pose) < 1e-9
        assert client.wait_for_estimate(mark, lambda m: _stamp(m) == moved) is not None
        status = _status(client, 'active')
        assert status.level == b'\x00', status.message
        active = status_values(status)  # each input's resolved name and matched publishers
        assert active['odom topic'] == '/lifecycle/odom' and active['odom publishers'] == '2'
        assert active['particlecloud subscribers'] == '1'

        # deactivate: unsubscribed, nothing published, the cloud kept
        assert client.change_state(Transition.TRANSITION_DEACTIVATE)
        assert client.get_state() == 'inactive'
        assert wait_until(lambda: client.odom_pub.get_subscription_count() == 0)
        assert _outputs(client) == (1, 1)  # the publishers stay, silent
        mark = client.mark()
        for _ in range(3):
            client.move((0.2, 0.0, 0.0))  # 0.6 m while inactive: nobody takes it
        time.sleep(QUIET)
        assert client.clouds_since(mark) == [] and client.estimates_since(mark) == []
        assert _status(client, 'inactive').level == b'\x01'

        # activate again: the kept cloud first (same stamp, same poses), then the motion
        # made while inactive arrives with the next message (0.7 m: one step, no jump)
        assert client.change_state(Transition.TRANSITION_ACTIVATE)
        kept = client.wait_for_cloud(mark)
        assert kept is not None and kept.stamp == moved
        assert (kept.poses == cloud.poses).all()
        assert wait_until(lambda: client.odom_pub.get_subscription_count() > 0)
        resumed, cloud = client.odometry_until_cloud(compose(client.odom_pose, (0.1, 0.0, 0.0)))
        assert pose_error(cloud.poses, client.odom_pose) < 1e-9

        # deactivate, cleanup: outputs and ~/reset gone, parameters keep their values
        assert client.change_state(Transition.TRANSITION_DEACTIVATE)
        assert client.change_state(Transition.TRANSITION_CLEANUP)
        assert client.get_state() == 'unconfigured'
        assert wait_until(lambda: _outputs(client) == (0, 0))
        assert wait_until(lambda: not client.reset_client.service_is_ready())
        assert client.get_parameters('num_particles') == [N]

        # configure and activate again: a fresh cloud that waits for its first odometry pose
        assert client.change_state(Transition.TRANSITION_CONFIGURE)
        assert client.change_state(Transition.TRANSITION_ACTIVATE)
        assert wait_until(lambda: client.odom_pub.get_subscription_count() > 0)
        status = _status(client, 'active')
        assert status_values(status)['cloud anchored'] == 'false'
        assert status.level == b'\x01' and 'waiting' in status.message
        fresh, cloud = client.odometry_until_cloud((5.0, -5.0, 1.0))
        assert pose_error(cloud.poses, (5.0, -5.0, 1.0)) < 1e-12

        # shutdown from active: finalized, outputs gone, the process still up
        assert client.change_state(Transition.TRANSITION_ACTIVE_SHUTDOWN)
        assert client.get_state() == 'finalized'
        assert wait_until(lambda: _outputs(client) == (0, 0))
        assert _status(client, 'finalized').level == b'\x01'
        assert node.alive()

        # the transition events: two per transition (into the transition state and out)
        expected = ['configuring', 'inactive', 'activating', 'active', 'deactivating',
                    'inactive', 'activating', 'active', 'deactivating', 'inactive',
                    'cleaningup', 'unconfigured', 'configuring', 'inactive', 'activating',
                    'active', 'shuttingdown', 'finalized']
        assert wait_until(lambda: len(client.transitions) >= len(expected), 5.0)
        assert [goal for _, goal in client.transitions] == expected, client.transitions
    finally:
        client.close()
        code = node.stop(signal.SIGINT)
        node.close()
    output = node.output
    assert code == 0 and 'Traceback' not in output, output
    assert output.count('configured: odometry model, 300 particles') == 2, output
    # autostart is the node's own: never reported as an unknown parameter
    assert 'unknown parameters' not in output, output


def test_a_bad_configuration_fails_configure_and_the_process_stays_up():
    node = NodeProcess({'autostart': False, 'num_particles': 0, 'update_min_d': -1.0},
                       namespace='/bad_config').start()
    client = RosClient('/bad_config', lifecycle=True, diagnostics=True)
    try:
        _wait_for_services(client)
        for _ in range(2):  # the same answer each time, the process stays up
            assert not client.change_state(Transition.TRANSITION_CONFIGURE)
            assert client.get_state() == 'unconfigured'
            assert node.alive()
        status = _status(client, 'unconfigured')
        assert status.level == b'\x02'  # ERROR, with the reason
        assert 'num_particles' in status.message and 'update_min_d' in status.message
        assert 'num_particles' in status_values(status)['configure error']
        assert node.count(r'ERROR.*configure failed: invalid parameters:'
                          r'(?=.*num_particles)(?=.*update_min_d)') == 2, node.output
        assert _outputs(client) == (0, 0)
        assert client.change_state(Transition.TRANSITION_UNCONFIGURED_SHUTDOWN)
        assert client.get_state() == 'finalized'
    finally:
        client.close()
        code = node.stop(signal.SIGINT)
        node.close()
    assert code == 0 and 'Traceback' not in node.output, node.output


def test_autostart_failure_is_fatal_under_the_actual_node_name():
    node = NodeProcess({'num_particles': 0}, namespace='/renamed_ns',
                       remaps=['__node:=renamed']).start()
    try:
        node.process.wait(30)
        output = node.output
        assert node.process.returncode == 1, output
        assert node.count(r'\[FATAL\] .*\[renamed_ns\.renamed\]: invalid parameters: '
                          r'num_particles') == 1, output
        assert '[motion_model]' not in output and 'Traceback' not in output, output
    finally:
        node.close()


@pytest.mark.parametrize('delays', [(0.0,), (0.0, 0.0), (0.002, 0.01), (0.05, 0.05),
                                    (0.3,)],
                         ids=['one', 'twice_at_once', 'within_2ms_and_10ms',
                              'within_50ms', 'after_300ms'])
def test_repeated_sigint_exits_cleanly(delays):
    # a larger cloud: its release takes a moment, so later signals land during shutdown
    node = NodeProcess({'num_particles': 200_000, 'random_seed': 1}).start()
    try:
        assert node.wait_for_output(r'\]: active', 30.0), node.output
        node.process.send_signal(signal.SIGINT)
        for delay in delays:
            time.sleep(delay)
            if node.process.poll() is None:
                node.process.send_signal(signal.SIGINT)
        node.process.wait(30)
        output = node.output
        assert node.process.returncode == 0, output
        assert 'Traceback' not in output and 'KeyboardInterrupt' not in output, output
        assert node.count(r'statistics\]: updates=') == 1, output
    finally:
        node.close()


def test_sigterm_then_sigint_exits_cleanly():
    node = NodeProcess({'num_particles': 200_000}).start()
    try:
        assert node.wait_for_output(r'\]: active', 30.0), node.output
        node.process.send_signal(signal.SIGTERM)
        time.sleep(0.005)
        if node.process.poll() is None:
            node.process.send_signal(signal.SIGINT)
        node.process.wait(30)
        assert node.process.returncode == 0, node.output
        assert 'Traceback' not in node.output, node.output
    finally:
        node.close()
