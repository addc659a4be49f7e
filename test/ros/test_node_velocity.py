"""
The node with the velocity model: cmd_vel, odometry twist, timeout, TwistStamped, sim time.

Three node processes, started together: ``/vel`` (Twist on cmd_vel, model switching at run
time), ``/stamped`` (``cmd_vel_stamped``) and ``/sim`` (``use_sim_time`` with a test /clock).
All have zero noise, so every particle must be at the exact pose of the commanded arc.
"""

import math
import time

import numpy as np
import pytest
from ros_harness import NodeProcess, now_stamp, pose_error, RosClient, stamp_seconds

from motion_model_ros.ros.messages import seconds_to_stamp

pytestmark = pytest.mark.ros

RATE = 10.0
TIMEOUT = 0.5
COMMON = {'model': 'velocity', 'num_particles': 200, 'random_seed': 1,
          'initial_pose_from_odom': False, 'update_rate': RATE, 'cmd_vel_timeout': TIMEOUT,
          **{f'velocity.alpha{i}': 0.0 for i in range(1, 7)},
          **{f'odometry.alpha{i}': 0.0 for i in range(1, 5)}}


def arc(start, v, omega, duration):
    """End pose after ``duration`` s of ``(v, omega)`` from ``start``."""
    x, y, theta = start
    if omega == 0.0:
        return np.array([x + v * duration * math.cos(theta),
                         y + v * duration * math.sin(theta), theta])
    return np.array([x + v / omega * (math.sin(theta + omega * duration) - math.sin(theta)),
                     y - v / omega * (math.cos(theta + omega * duration) - math.cos(theta)),
                     theta + omega * duration])


@pytest.fixture(scope='module')
def nodes():
    processes = {
        'vel': NodeProcess(COMMON, namespace='/vel'),
        'stamped': NodeProcess({**COMMON, 'cmd_vel_stamped': True}, namespace='/stamped'),
        'sim': NodeProcess({**COMMON, 'use_sim_time': True}, namespace='/sim'),
    }
    for process in processes.values():
        process.start()
    yield processes
    for process in processes.values():
        process.close()


@pytest.fixture(scope='module')
def vel(nodes):
    client = RosClient('/vel')
    client.wait_for_node()
    yield client
    client.close()


@pytest.fixture(autouse=True)
def alive(nodes):
    yield
    for process in nodes.values():
        assert process.alive(), process.output


def _settled(client, mark, quiet=0.4, timeout=5.0):
    """Wait until no cloud arrived for ``quiet`` seconds; return the clouds since ``mark``."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        clouds = client.clouds_since(mark)
        if clouds and time.monotonic() - clouds[-1].received > quiet:
            return clouds
        time.sleep(0.05)
    raise AssertionError('the cloud did not stop moving')


def _on_grid(stamp):
    seconds = stamp_seconds(stamp)
    return abs(seconds * RATE - round(seconds * RATE)) < 1e-3


def test_cmd_vel_moves_along_the_arc_until_the_timeout(vel):
    vel.set(model='velocity', velocity__source='cmd_vel')
    vel.anchor((1.0, -1.0, 0.3))
    mark = vel.mark()
    sent = time.time()
    vel.command(0.5, 0.4)  # one command: held for cmd_vel_timeout, then a stop
    clouds = _settled(vel, mark)
    assert pose_error(clouds[-1].poses, arc((1.0, -1.0, 0.3), 0.5, 0.4, TIMEOUT)) < 1e-9
    seconds = [stamp_seconds(c.stamp) for c in clouds]
    assert all(map(_on_grid, [c.stamp for c in clouds])), seconds
    assert np.all(np.diff(seconds) > 0)
    assert seconds[0] > sent - 0.01
    assert seconds[-1] - seconds[0] <= TIMEOUT + 1e-6  # nothing moves after the timeout
    assert len(clouds) in (5, 6)  # 0.5 s over 0.1 s grid intervals
    assert vel.clouds_since(mark)[-1] is clouds[-1]


def test_velocity_from_odometry_twist(vel):
    vel.set(model='velocity', velocity__source='odom')
    vel.anchor((0.0, 0.0, 0.0))
    mark = vel.mark()
    v, omega = 0.4, -0.3
    stamps = []
    for _ in range(10):  # 20 Hz for 0.5 s
        stamps.append(vel.odometry(vel.odom_pose, twist=(v, omega)))
        vel.command(2.0, 2.0)  # ignored: the source is odom
        time.sleep(0.05)
    clouds = _settled(vel, mark)
    # each twist holds until the next message, the last for cmd_vel_timeout
    duration = stamp_seconds(stamps[-1]) - stamp_seconds(stamps[0]) + TIMEOUT
    assert pose_error(clouds[-1].poses, arc((0.0, 0.0, 0.0), v, omega, duration)) < 1e-5
    assert stamp_seconds(clouds[0].stamp) > stamp_seconds(stamps[0])


def test_model_switch_at_run_time(vel):
    vel.set(model='odometry', update_min_d=0.25)
    vel.anchor((0.0, 0.0, 0.0))
    mark = vel.mark()
    vel.command(1.0, 0.0)  # the odometry model ignores commands
    time.sleep(0.8)
    assert vel.clouds_since(mark) == []
    stamp = vel.move((0.5, 0.0, 0.0))
    cloud = vel.wait_for_stamp(mark, stamp)
    assert cloud is not None and pose_error(cloud.poses, (0.5, 0.0, 0.0)) < 1e-9

    vel.set(model='velocity', velocity__source='cmd_vel')
    mark = vel.mark()
    vel.move((0.5, 0.0, 0.0))  # the velocity model with cmd_vel ignores odometry motion
    time.sleep(0.3)
    assert vel.clouds_since(mark) == []
    vel.command(1.0, 0.0)
    clouds = _settled(vel, mark)
    assert pose_error(clouds[-1].poses, (0.5 + TIMEOUT, 0.0, 0.0)) < 1e-9


def test_non_finite_command_is_ignored(vel, nodes):
    vel.set(model='velocity', velocity__source='cmd_vel')
    vel.anchor((0.0, 0.0, 0.0))
    mark = vel.mark()
    vel.command(math.inf, 0.0)
    vel.command(0.2, math.nan)
    assert nodes['vel'].wait_for_output(r'\[non_finite_command;')
    time.sleep(0.3)
    assert vel.clouds_since(mark) == []
    vel.command(0.2, 0.0)
    clouds = _settled(vel, mark)
    assert pose_error(clouds[-1].poses, (0.2 * TIMEOUT, 0.0, 0.0)) < 1e-9
    assert vel.non_finite_clouds == 0


def test_twist_stamped_uses_the_header_stamp(nodes):
    client = RosClient('/stamped', stamped=True)
    try:
        client.wait_for_node()
        client.anchor((0.0, 0.0, 0.0))
        mark = client.mark()
        stamp = now_stamp()
        client.command(0.3, 0.5, stamp=stamp)
        clouds = _settled(client, mark)
        assert pose_error(clouds[-1].poses, arc((0.0, 0.0, 0.0), 0.3, 0.5, TIMEOUT)) < 1e-9
        first_tick = (math.floor(stamp_seconds(stamp) * RATE) + 1) / RATE
        assert clouds[0].stamp == seconds_to_stamp(first_tick)
        assert not nodes['stamped'].count(r'WARN')

        # an unset header stamp (0) means the time of receipt, with one warning
        start = clouds[-1].poses[0]
        mark = client.mark()
        for _ in range(2):
            client.command(0.3, 0.0, stamp=(0, 0))
        clouds = _settled(client, mark)
        assert stamp_seconds(clouds[0].stamp) > stamp_seconds(stamp)
        assert nodes['stamped'].count(r'\[zero_stamp;') == 1
        # the second command replaced the first: TIMEOUT s of motion from the first one on,
        # plus the (short) time between the two
        travelled = float(np.hypot(*(clouds[-1].poses[0, :2] - start[:2])))
        assert 0.3 * TIMEOUT - 1e-9 <= travelled < 0.3 * (TIMEOUT + 0.05)
    finally:
        client.close()


def test_use_sim_time_follows_clock(nodes):
    client = RosClient('/sim', clock=True)
    try:
        client.wait_for_node()
        t0 = 1000.0
        for _ in range(5):  # make sure the node's clock is at t0 before the command
            client.publish_clock(t0)
            time.sleep(0.05)
        time.sleep(0.3)
        client.anchor((0.0, 0.0, 0.0))
        mark = client.mark()
        client.command(1.0, 0.0)  # a Twist is stamped with the node clock: t0
        time.sleep(0.5)
        assert client.clouds_since(mark) == []  # sim time stands still: no grid time passed
        for step in range(1, 101):  # 1 s of sim time in 10 ms steps
            client.publish_clock(t0 + 0.01 * step)
            time.sleep(0.01)
        clouds = _settled(client, mark)
        assert pose_error(clouds[-1].poses, (TIMEOUT, 0.0, 0.0)) < 1e-9
        # grid times of sim time (one event may process two of them: one cloud, the later)
        grid = [(1000, k * 100_000_000) for k in range(1, 6)]
        stamps = [c.stamp for c in clouds]
        assert stamps[-1] == grid[-1] and set(stamps) <= set(grid), stamps
        assert stamps == sorted(stamps)
    finally:
        client.close()
