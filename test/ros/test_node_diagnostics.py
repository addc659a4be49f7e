"""
Diagnostics, warnings, late joiners, the velocity start and parameter names, over real DDS.

* ``/diagnostics`` at 1 Hz carries the lifecycle state, rates, counts, warnings by kind, the
  last update latency and the particle count; a repeating warning makes it WARN.
* A warning that repeats (zero-stamped odometry, as ``ros2 topic pub`` sends) logs one line
  when it starts and one when it stops (QUIET_PERIOD s later), whatever its count.
* A late subscriber of ``pose_estimate`` gets the current estimate first (the issue's case: a
  viewer subscribed at start-up and left, the robot drove 2 m); a late viewer of a standing
  robot's ``particlecloud`` gets the current cloud within 1 s.
* Under the velocity model the cloud waits for its anchor (``initial_pose_from_odom``: no
  command moves it before the first odometry pose) or starts from ``initial_pose`` at once
  (the first odometry message does not re-draw it).
* ``''`` and every undeclared name are refused by SetParameters and SetParametersAtomically
  (the atomic request whole), with a reason.
"""

import math
import signal
import time

import numpy as np
import pytest
from rcl_interfaces.srv import ListParameters
from ros_harness import (NodeProcess, now_stamp, pose_error, RosClient,
                         status_values, wait_until)

from motion_model_ros.ros.diagnostics import QUIET_PERIOD

pytestmark = pytest.mark.ros

# one update per message (coalesce_backlog 0): the counts below are exact even when a loaded
# machine delays the node by a few messages
EXACT = {'num_particles': 400, 'random_seed': 6, 'update_min_d': 0.0, 'update_min_a': 0.0,
         'coalesce_backlog': 0,
         'initial_cov.xx': 0.0, 'initial_cov.yy': 0.0, 'initial_cov.aa': 0.0,
         **{f'odometry.alpha{i}': 0.0 for i in range(1, 5)},
         **{f'velocity.alpha{i}': 0.0 for i in range(1, 7)}}


def _stamp(msg):
    return (msg.header.stamp.sec, msg.header.stamp.nanosec)


def _x_of(msg):
    return msg.pose.pose.position.x


@pytest.fixture(scope='module')
def node():
    process = NodeProcess(EXACT, namespace='/diag').start()
    yield process
    process.close()


@pytest.fixture(scope='module')
def client(node):
    ros = RosClient('/diag', particles_in=True)
    ros.wait_for_node()
    yield ros
    ros.close()


def test_diagnostics_carry_the_figures(node, client):
    mark = client.mark()
    stamps = [client.odometry((0.0, 0.0, 0.0))]
    for _ in range(20):  # 20 Hz for 1 s, every message an update
        time.sleep(0.05)
        stamps.append(client.move((0.05, 0.0, 0.0)))
    assert client.wait_for_stamp(mark, stamps[-1]) is not None
    # odom is best effort, so a loaded machine may drop a message before the node sees it: the
    # figures must be what the client observed (the cloud is reliable), one cloud and estimate
    # per message received, one update per message after the anchoring first one
    clouds = len(client.clouds_since(mark))
    status = client.wait_for_status(
        lambda s: status_values(s)['clouds published'] == str(clouds), 5.0)
    assert status is not None, [status_values(s) for s in client.statuses[-1:]]
    values = status_values(status)
    assert status.name == 'diag/motion_model: motion model'
    assert status.level == b'\x00', status.message  # OK
    assert values['lifecycle state'] == 'active' and values['model'] == 'odometry'
    assert values['particles'] == '400' and values['cloud anchored'] == 'true'
    assert clouds <= len(stamps), values
    assert values['odom received'] == str(clouds) == values['estimates published'], values
    assert values['updates'] == str(clouds - 1), values
    assert float(values['last update latency (ms)']) > 0.0
    assert values['input messages lost'] == '0' and values['input messages rejected'] == '0'
    assert values['updates coalesced'] == '0' and values['active warnings'] == 'none'
    # each input's resolved name and matched publishers: the client's reliable and
    # best-effort odometry and particles_in publishers, one for cmd_vel and initialpose
    assert values['odom topic'] == '/diag/odom' and values['odom publishers'] == '2', values
    assert values['particles_in publishers'] == '2', values
    assert values['cmd_vel publishers'] == values['initialpose publishers'] == '1', values
    # the rates cover one report period; over the next ones (no input) they fall to 0
    rates = [float(status_values(s)['odom rate (Hz)']) for s in client.statuses[-3:]]
    assert max(rates) > 5.0, rates
    idle = client.wait_for_status(lambda s: status_values(s)['odom rate (Hz)'] == '0.00')
    assert idle is not None and status_values(idle)['update rate (Hz)'] == '0.00'
    # about 1 Hz (steady clock; report times at the client jitter with the load)
    first = client.wait_for_status(lambda s: True)
    started = time.monotonic()
    second = client.wait_for_status(lambda s: True)
    assert first is not None and second is not None
    assert 0.5 < time.monotonic() - started < 1.5


def test_a_repeating_warning_logs_when_it_starts_and_when_it_stops(node, client):
    sent = 0
    for _ in range(30):  # zero stamps, as `ros2 topic pub` sends: for 3 s at 10 Hz
        client.odometry(client.odom_pose, stamp=(0, 0))
        sent += 1
        time.sleep(0.1)
    status = client.wait_for_status(
        lambda s: int(status_values(s).get('warning zero_stamp', 0)) == sent, 3.0)
    assert status is not None, client.statuses[-1:]
    assert status.level == b'\x01' and 'zero_stamp' in status.message  # WARN while it repeats
    assert status_values(status)['active warnings'] == 'zero_stamp'
    assert node.count(r'\[zero_stamp;') == 1, node.output  # one line at the start
    # it stops: one line with the count, the status is OK again
    assert node.wait_for_output(r'\[zero_stamp\] stopped: ' + str(sent) + ' in',
                                QUIET_PERIOD + 3.0), node.output
    assert node.count(r'zero_stamp') == 2, node.output
    status = client.wait_for_status(lambda s: s.level == b'\x00', 3.0)
    assert status is not None and status_values(status)['warning zero_stamp'] == str(sent)


def test_a_late_pose_estimate_subscriber_gets_the_current_pose_first(node, client):
    client.anchor(client.odom_pose)  # the cloud on the odometry pose: it follows it exactly
    # a viewer subscribes at start-up and leaves
    viewer = RosClient('/diag', cloud=False)
    viewer.wait_for_node(publishers=[viewer.odom_pub])
    viewer.close()
    # the robot drives 2 m with nobody listening to the estimate (client listens to clouds)
    mark = client.mark()
    for _ in range(20):
        last = client.move((0.1, 0.0, 0.0))
        time.sleep(0.02)
    assert client.wait_for_stamp(mark, last) is not None
    late = RosClient('/diag', cloud=False)
    try:
        first = late.wait_for_estimate((0, 0), timeout=5.0)
        assert first is not None
        assert _stamp(first) == last  # the current one, not the start-up pose
        assert _x_of(first) == pytest.approx(client.odom_pose[0], abs=1e-9)
    finally:
        late.close()


def test_a_late_cloud_viewer_of_a_standing_robot_gets_the_current_cloud(node, client):
    client.anchor(client.odom_pose)
    mark = client.mark()
    last = client.move((0.3, 0.0, 0.2))
    assert client.wait_for_stamp(mark, last) is not None
    time.sleep(0.5)  # standing: nothing more is published
    for attempt in range(3):  # every late viewer, not just a lucky one
        viewer = RosClient('/diag', estimate=False)
        try:
            subscription = viewer.cloud_sub
            assert wait_until(lambda: subscription.get_publisher_count() > 0, 10.0)  # noqa: B023
            # a standing robot publishes nothing else: a cloud is the node's answer to the
            # match, whose side of it may come later than the viewer's on a loaded machine
            cloud = viewer.wait_for_cloud((0, 0), timeout=3.0)
            assert cloud is not None, f'viewer {attempt}: no cloud within 3 s of matching'
            assert cloud.stamp == last and pose_error(cloud.poses, client.odom_pose) < 1e-9
            time.sleep(0.3)
            assert len(viewer.clouds) == 1  # the current cloud once, no history
        finally:
            viewer.close()


def test_undeclared_and_empty_parameter_names_are_refused(node, client):
    client.set(update_min_d=0.0)
    results = client.set_parameters(**{'': 1.0, 'no_such_parameter': 2, 'update_min_d': 0.5})
    assert [r.successful for r in results] == [False, False, True]
    assert "''" in results[0].reason and 'not declared' in results[0].reason
    assert 'no_such_parameter' in results[1].reason
    assert client.get_parameters('update_min_d') == [0.5]
    # atomically: one undeclared name refuses the whole request, nothing is applied
    for bad in ('', 'no_such_parameter'):
        result = client.set_parameters_atomically(**{'update_min_d': 0.7, bad: 1.0})
        assert not result.successful and 'not declared' in result.reason, bad
        assert client.get_parameters('update_min_d') == [0.5]
    # no parameter named '' came into being
    service = client.node.create_client(ListParameters, f'{client.node_path}/list_parameters')
    names = list(client._call(service, ListParameters.Request()).result.names)
    assert '' not in names and 'update_min_d' in names
    client.set(update_min_d=0.0)


def _velocity_node(namespace, **parameters):
    values = {**EXACT, 'model': 'velocity', 'update_rate': 20.0, 'cmd_vel_timeout': 2.0,
              **parameters}
    return NodeProcess(values, namespace=namespace).start()


def test_velocity_model_waits_for_its_anchor():
    node = _velocity_node('/vel_anchor', initial_pose_from_odom=True)
    client = RosClient('/vel_anchor')
    try:
        client.wait_for_node()
        assert node.wait_for_output('the cloud waits for the first odometry pose')
        for _ in range(5):  # driving before the anchor: nothing moves, nothing is published
            client.command(1.0, 0.0)
            time.sleep(0.1)
        time.sleep(0.3)
        assert client.clouds == [] and client.estimates == []
        assert node.count(r'\[waiting_for_anchor;') == 1, node.output
        # the first odometry pose anchors the cloud there exactly (no motion applied before)
        anchor, cloud = client.odometry_until_cloud((2.0, 3.0, 0.5))
        assert pose_error(cloud.poses, (2.0, 3.0, 0.5)) < 1e-12
        # from then on the commands move it: 0.5 m/s straight on
        mark = client.mark()
        client.command(0.5, 0.0)
        time.sleep(0.5)
        client.command(0.0, 0.0)
        moved = client.wait_for_cloud(mark, lambda c: pose_error(c.poses, (2.0, 3.0, 0.5)) > 0.1,
                                      timeout=3.0)
        assert moved is not None
        heading = np.arctan2(moved.poses[:, 1] - 3.0, moved.poses[:, 0] - 2.0)
        assert np.allclose(heading, 0.5, atol=1e-9)  # along the anchor's yaw
    finally:
        client.close()
        code = node.stop(signal.SIGINT)
        node.close()
    assert code == 0 and 'Traceback' not in node.output


def test_velocity_model_starts_at_initial_pose_at_once():
    node = _velocity_node('/vel_start', initial_pose_from_odom=False,
                          **{'initial_pose.x': 1.0, 'initial_pose.y': -1.0,
                             'initial_pose.yaw': math.pi / 2})
    client = RosClient('/vel_start')
    try:
        client.wait_for_node()
        # the initial cloud is there at once (the estimate is transient local)
        estimate = client.wait_for_estimate((0, 0), timeout=5.0)
        assert estimate is not None and _x_of(estimate) == pytest.approx(1.0, abs=1e-12)
        mark = client.mark()
        client.command(0.5, 0.0)
        time.sleep(0.4)
        client.command(0.0, 0.0)
        moved = client.wait_for_cloud(mark, lambda c: c.poses[0, 1] > -0.9, timeout=3.0)
        assert moved is not None
        assert np.allclose(moved.poses[:, 0], 1.0, atol=1e-9)  # straight along +y
        time.sleep(0.5)
        # odometry does not re-draw it (the velocity model takes no pose from it)
        before = client.clouds[-1]
        mark = client.mark()
        client.odometry((9.0, 9.0, 0.0), stamp=now_stamp())
        time.sleep(0.5)
        assert all(pose_error(c.poses, before.poses[0]) < 1e-9
                   for c in client.clouds_since(mark))
        assert node.count('cloud initialised at the first odometry pose') == 0
    finally:
        client.close()
        code = node.stop(signal.SIGINT)
        node.close()
    assert code == 0 and 'Traceback' not in node.output
