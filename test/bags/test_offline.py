"""
The offline mode without DDS: parameters, output bags, decimation, counts, errors, throughput.

``motion_model_offline`` must compute what the node computes (the integration tests compare
the two over DDS); here it is checked against the engine driven directly, against the gates
applied to the odometry path by hand, and for its command-line behaviour.
"""

import math
import os
from pathlib import Path
import shutil
import signal
import struct
import subprocess
import time
from types import SimpleNamespace

import numpy as np
import pytest
from rosbags.rosbag2 import Reader, Writer
from rosbags.typesys import get_types_from_msg, get_typestore, Stores
from scipy import stats as stats_module

from bag_checks import (bag_messages, broken_mcap_record_copy, engine_reference, garbage_copy,
                        gate_count, header_ns, offline_cmd, offline_env, REPO, rewrite_bag,
                        run_cli, STORE, truncated_copy, unknown_type_bag)

from motion_model_ros import params
from motion_model_ros.bags.errors import BagError
from motion_model_ros.bags.offline import run_offline, timer_fires, TimerEmulation
from motion_model_ros.bags.sample_bag import write_sample_bag
from motion_model_ros.engine import MotionPredictor
from motion_model_ros.params import (ParameterError, parameters_from_sources, resolve_parameters,
                                     scalar_value)
from motion_model_ros.ros import messages
from motion_model_ros.ros.cdr import decode_pose_array, encode_pose_array
from motion_model_ros.ros.handling import (clock_reading, encode_cloud, encode_estimate,
                                           MessageHandler)

CONFIG = REPO / 'config'
SEEDED = {'random_seed': 7, 'num_particles': 500}
VELOCITY_ODOM = {'model': 'velocity', 'velocity.source': 'odom'}


def assert_clean_error(result, out, expected):
    """Exit 2, one line on stderr naming ``expected``, no traceback, nothing at ``out``."""
    assert result.returncode == 2, (result.returncode, result.stderr)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert 'Traceback' not in result.stderr
    assert lines[0].startswith('motion_model_offline: error: '), lines[0]
    assert expected in lines[0], lines[0]
    assert_no_output(out)


def assert_no_output(out):
    out = Path(out)
    assert not out.exists()
    if not out.parent.is_dir():
        return
    leftovers = [p.name for p in out.parent.iterdir() if p.name.startswith(f'.{out.name}.')]
    assert leftovers == [], leftovers


# --------------------------------------------------------------------------------------------
# Fixtures


@pytest.fixture(scope='module')
def bags(tmp_path_factory):
    """8-s sample bags in both storages (the loop's first straight leg and a turn)."""
    root = tmp_path_factory.mktemp('offline_bags')
    return {
        'sqlite3': write_sample_bag(root / 'eight_sqlite3', duration=8.0, seed=3).path,
        'mcap': write_sample_bag(root / 'eight_mcap', storage='mcap', duration=8.0,
                                 seed=3).path,
        'long': write_sample_bag(root / 'twenty', duration=20.0, seed=4).path,
    }


# --------------------------------------------------------------------------------------------
# Parameters


@pytest.mark.parametrize('text, quoted, expected', [
    ('1', False, 1), ('-5', False, -5), ('+3', False, 3), ('0x1f', False, 31),
    ('017', False, 15), ('08', False, 8.0), ('1.0', False, 1.0), ('1e-3', False, 1e-3),
    ('.5', False, 0.5), ('5.', False, 5.0), ('0.5e+2', False, 50.0),
    ('.inf', False, math.inf), ('-.Inf', False, -math.inf), ('true', False, True),
    ('True', False, True), ('on', False, True), ('y', False, True), ('NO', False, False),
    ('off', False, False), ('odom', False, 'odom'), ('1_0', False, '1_0'),
    ('1e999', False, '1e999'), ('9223372036854775808', False, 9.223372036854775808e18),
    ('1', True, '1'), ('true', True, 'true'), ('~', False, '~'),
])
def test_scalars_are_typed_as_rcl_types_them(text, quoted, expected):
    value = scalar_value(text, quoted)
    assert type(value) is type(expected) and value == expected


def test_nan_and_empty_scalars():
    assert math.isnan(scalar_value('.nan', False))
    with pytest.raises(ParameterError, match='no value'):
        scalar_value('', False)


def test_shipped_parameter_files_resolve():
    for path in sorted(CONFIG.glob('*.yaml')):
        values = resolve_parameters(parameters_from_sources([('file', str(path))]))
        assert values['num_particles'] >= 1, path


def test_parameter_file_sections_and_precedence(tmp_path):
    first = tmp_path / 'first.yaml'
    first.write_text(
        '/**:\n'
        '  ros__parameters:\n'
        '    model: velocity\n'
        '    num_particles: 100\n'
        '    use_sim_time: true\n'
        '    odometry:\n'
        '      alpha1: 1\n'           # an int for a float parameter
        '      alpha2: 1e-3\n'        # rcl's float, PyYAML's string
        'motion_model:\n'
        '  ros__parameters:\n'
        '    update_rate: 5.0\n'
        '    global_frame_id: "map"\n'
        'other_node:\n'
        '  ros__parameters:\n'
        '    num_particles: 7\n'
        '    not_ours: 1\n'
        'robot1:\n'
        '  motion_model:\n'
        '    ros__parameters:\n'
        '      num_particles: 9\n')
    second = tmp_path / 'second.yaml'
    second.write_text('/**:\n  ros__parameters:\n    num_particles: 300\n'
                      '/motion_model:\n  ros__parameters:\n    cmd_vel_timeout: 0.25\n')
    sources = [('file', str(first)), ('param', 'num_particles:=200'), ('file', str(second)),
               ('param', 'update_rate:=20.0'), ('param', "initial_pose.x:='1.5'")]
    values = parameters_from_sources(sources)
    # -p counts as /**: a later file's /** replaces it; the node's own section beats both
    assert values['num_particles'] == 300
    assert values['update_rate'] == 5.0
    assert values['cmd_vel_timeout'] == 0.25
    assert values['global_frame_id'] == 'map'
    assert values['odometry.alpha1'] == 1 and values['odometry.alpha2'] == 1e-3
    assert values['initial_pose.x'] == '1.5'  # quoted: a string, which the node rejects
    assert 'not_ours' not in values
    with pytest.raises(ParameterError, match='initial_pose.x must be of type float'):
        resolve_parameters(values)
    del values['initial_pose.x']
    resolved = resolve_parameters(values)
    assert resolved['odometry.alpha1'] == 1.0 and resolved['model'] == 'velocity'
    assert parameters_from_sources([('file', str(first))],
                                   node_name='/robot1/motion_model')['num_particles'] == 9


def test_unknown_parameter_rejected(tmp_path):
    with pytest.raises(ParameterError, match=r"'odometry.alpa1' \(did you mean "
                       r"'odometry.alpha1'\?\)"):
        resolve_parameters({'odometry.alpa1': 0.1})
    params = tmp_path / 'typo.yaml'
    params.write_text('/**:\n  ros__parameters:\n    num_partciles: 10\n')
    result = run_cli(tmp_path / 'no_bag_needed', tmp_path / 'out', '--params-file', params)
    assert_clean_error(result, tmp_path / 'out', "unknown parameter 'num_partciles'")


@pytest.mark.parametrize('rule, expected', [
    ('num_particles:=1.5', 'num_particles must be of type int'),
    ('model:=banana', "model must be one of ('odometry', 'velocity', 'omni', 'stationary')"),
    ('odometry.alpha1:=-1.0', 'odometry.alpha1 must be in [0.0, 1000.0]'),
    ('update_rate', 'is not of the form name:=value'),
    ('update_rate:={a: 1}', 'must be a scalar or a list'),
])
def test_bad_parameters_exit_2(bags, tmp_path, rule, expected):
    out = tmp_path / 'out'
    result = run_cli(bags['sqlite3'], out, '-p', rule)
    assert_clean_error(result, out, expected)


def test_bad_parameter_files_exit_2(bags, tmp_path):
    out = tmp_path / 'out'
    broken = tmp_path / 'broken.yaml'
    broken.write_text('/**:\n  ros__parameters:\n    model: [odometry\n')
    assert_clean_error(run_cli(bags['sqlite3'], out, '--params-file', broken), out,
                       'cannot parse parameter file')
    assert_clean_error(run_cli(bags['sqlite3'], out, '--params-file', tmp_path / 'none.yaml'),
                       out, 'cannot read parameter file')
    flat = tmp_path / 'flat.yaml'
    flat.write_text('model: odometry\n')
    assert_clean_error(run_cli(bags['sqlite3'], out, '--params-file', flat), out,
                       'neither a node name with ros__parameters')


# --------------------------------------------------------------------------------------------
# The message handling and the timer


def _header(sec, nanosec):
    return SimpleNamespace(stamp=SimpleNamespace(sec=sec, nanosec=nanosec), frame_id='odom')


def _odometry(sec, nanosec, x, y, yaw=0.0, v=0.0, omega=0.0):
    return SimpleNamespace(
        header=_header(sec, nanosec),
        pose=SimpleNamespace(pose=SimpleNamespace(
            position=SimpleNamespace(x=x, y=y, z=0.0),
            orientation=SimpleNamespace(x=0.0, y=0.0, z=math.sin(yaw / 2),
                                        w=math.cos(yaw / 2)))),
        twist=SimpleNamespace(twist=SimpleNamespace(linear=SimpleNamespace(x=v, y=0.0, z=0.0),
                                                    angular=SimpleNamespace(x=0.0, y=0.0,
                                                                            z=omega))))


def _handler(**parameters):
    config = params.config_from_parameters({'random_seed': 1, 'num_particles': 10,
                                            **parameters})
    clock = [0]
    log = {'published': [], 'warnings': [], 'info': []}
    handler = MessageHandler(
        MotionPredictor(config), 'odom', lambda: clock_reading(clock[0]),
        log['published'].append, lambda kind, detail: log['warnings'].append(kind),
        log['info'].append)
    return handler, clock, log


def test_handler_stamps_like_the_node():
    handler, clock, log = _handler(update_min_d=0.1)
    clock[0] = 5_000_000_000
    handler.start()
    assert log['published'] == []  # waits for the first odometry pose
    handler.odometry(_odometry(3, 123, 0.0, 0.0))
    assert log['published'] == [(3, 123)] and 'initialised' in log['info'][0]
    handler.odometry(_odometry(3, 500_000_123, 0.5, 0.0))
    assert log['published'][-1] == (3, 500_000_123)  # the triggering stamp, echoed exactly
    clock[0] = 7_250_000_000
    handler.odometry(_odometry(0, 0, 1.0, 0.0))  # no stamp: the receipt time
    assert log['published'][-1] == (7, 250_000_000) and log['warnings'] == ['zero_stamp']
    assert handler.updates == 2
    bad = _odometry(8, 0, 1.0, 0.0)
    bad.pose.pose.orientation.w = 0.0
    handler.odometry(bad)
    assert log['warnings'][-1] == 'invalid_quaternion'


def test_handler_commands_and_timer():
    handler, clock, log = _handler(model='velocity', initial_pose_from_odom=False,
                                   update_rate=10.0, cmd_vel_timeout=0.5)
    clock[0] = 100_000_000_000
    handler.start()  # the initial cloud, stamped with the clock
    assert log['published'] == [(100, 0)]
    twist = SimpleNamespace(linear=SimpleNamespace(x=0.5, y=0.0, z=0.0),
                            angular=SimpleNamespace(x=0.0, y=0.0, z=0.0))
    handler.twist(twist)  # holds from the clock on
    clock[0] = 100_400_000_000
    handler.timer(0.1)  # the grid up to 100.3 s: 100.1, 100.2, 100.3
    assert log['published'][-1] == messages.seconds_to_stamp(100.3)
    assert handler.updates == 3
    stamped = SimpleNamespace(header=_header(101, 0), twist=twist)
    handler.twist_stamped(stamped)
    assert handler.engine._stream_stamps['command'] == 101.0


def test_timer_emulation_fires_on_the_grid():
    fired = []
    timer = TimerEmulation(10.0, fired.append, max_fires=4)
    timer.run_until(1_234_000_000)  # the first reading only starts it
    assert fired == []
    timer.run_until(1_350_000_000)
    assert fired == [1_300_000_000]
    timer.run_until(1_399_999_999)
    assert fired == [1_300_000_000]
    timer.run_until(2_000_000_000)  # 7 multiples: the first three and the last
    assert fired[1:] == [1_400_000_000, 1_500_000_000, 1_600_000_000, 2_000_000_000]
    timer.run_until(2_100_000_000)
    assert fired[-1] == 2_100_000_000


@pytest.mark.parametrize('rates', [(0.0, 0.0), (1e-3, 1e-3)])
def test_a_gap_after_a_stop_publishes_the_clouds_of_the_node(rates):
    """A 20 s gap after one command: every cloud the node's timer would publish, also settling."""
    def clouds(max_fires):
        handler, clock, log = _handler(model='velocity', initial_pose_from_odom=False,
                                       update_rate=10.0, cmd_vel_timeout=0.5,
                                       **{'velocity.stop_diffusion_position': rates[0],
                                          'velocity.stop_diffusion_theta': rates[1],
                                          'velocity.stop_diffusion_decay': 0.5})
        timer = TimerEmulation(10.0, lambda ns: (clock.__setitem__(0, ns + 1000),
                                                 handler.timer(0.1)),
                               timer_fires(handler.engine.config) if max_fires is None
                               else max_fires)
        twist = SimpleNamespace(linear=SimpleNamespace(x=0.5, y=0.0, z=0.0),
                                angular=SimpleNamespace(x=0.0, y=0.0, z=0.0))
        for ns in (100_000_000_000, 120_000_000_000):  # the messages' record times
            timer.run_until(ns)
            clock[0] = ns
            if not log['published']:
                handler.start()
            handler.twist(twist)
        return log['published']

    every = clouds(10 ** 6)  # the node: its timer fires at every period
    # the initial cloud, 0.5 s of motion; with the rates, 7 s (14 decay times) of settling
    assert len(every) == 1 + 5 + (70 if rates[0] else 0)
    assert clouds(None) == every


def _ros_messages():
    """Return a scripted input sequence as rclpy messages: (receipt clock ns, kind, message)."""
    from builtin_interfaces.msg import Time
    from geometry_msgs.msg import Twist, TwistStamped
    from nav_msgs.msg import Odometry

    def odometry(sec, nanosec, x, yaw=0.0, v=0.0, omega=0.0, w=None):
        msg = Odometry()
        msg.header.stamp = Time(sec=sec, nanosec=nanosec)
        msg.pose.pose.position.x = float(x)
        msg.pose.pose.orientation.z = math.sin(yaw / 2)
        msg.pose.pose.orientation.w = math.cos(yaw / 2) if w is None else w
        msg.twist.twist.linear.x = float(v)
        msg.twist.twist.angular.z = float(omega)
        return msg

    def twist(v, omega, stamp=None):
        msg = Twist() if stamp is None else TwistStamped()
        inner = msg if stamp is None else msg.twist
        inner.linear.x, inner.angular.z = float(v), float(omega)
        if stamp is not None:
            msg.header.stamp = Time(sec=stamp[0], nanosec=stamp[1])
        return msg

    s = 1_000_000_000
    return [
        (10 * s, 'odometry', odometry(10, 0, 0.0, v=0.5)),
        (10 * s + 50_000_000, 'twist', twist(0.5, 0.2)),
        (10 * s + 100_000_000, 'odometry', odometry(10, 100_000_000, 0.05, v=0.5, omega=0.2)),
        (10 * s + 230_000_000, 'odometry', odometry(0, 0, 0.3, 0.1, v=0.5, omega=0.2)),
        (11 * s + 300_000_000, 'odometry', odometry(10, 1_300_000_000, 0.7, 0.3, v=0.4)),
        (11 * s + 400_000_000, 'odometry', odometry(11, 400_000_000, 0.8, w=0.0)),
        (11 * s + 900_000_000, 'timer', None),
        (12 * s, 'twist_stamped', twist(0.3, -0.4, (11, 950_000_000))),
        (12 * s + 100_000_000, 'odometry', odometry(12, 100_000_000, 1.2, 0.2, v=0.3)),
        (12 * s + 200_000_000, 'twist', twist(0.6, 0.0)),
        (13 * s, 'timer', None),
        (13 * s + 500_000_000, 'odometry', odometry(10, 0, 0.0)),  # time went backwards
        (13 * s + 600_000_000, 'odometry', odometry(10, 500_000_000, 0.4, 0.5, v=0.5)),
        (14 * s, 'timer', None),
    ]


@pytest.mark.ros
@pytest.mark.parametrize('parameters', [
    {'update_min_d': 0.2, 'update_min_a': 0.1},
    {**VELOCITY_ODOM, 'max_published_poses': 7, 'fast_trig': True},
    {'model': 'velocity', 'update_rate': 5.0, 'noise.distribution': 'triangular'},
], ids=['odometry', 'velocity_odom', 'velocity_cmd_vel'])
def test_handler_mirrors_the_node_in_process(parameters):
    """
    The node's callbacks and :class:`MessageHandler` on the same inputs publish the same bytes.

    Until the node delegates to the handler, this keeps the two copies in step: the node is
    built in-process (no messages cross DDS), its clock and publishers replaced by the test's.
    """
    node_module = pytest.importorskip('motion_model_ros.ros.node')
    import rclpy
    from rclpy.context import Context
    from rclpy.parameter import Parameter

    values = {'random_seed': 5, 'num_particles': 40, **parameters}
    context = Context()
    rclpy.init(context=context)
    try:
        node = node_module.MotionModelNode(
            f'handler_mirror_{os.getpid()}', context=context,
            parameter_overrides=[Parameter(k, value=v) for k, v in values.items()])
        # a lifecycle node: it has an engine once configured, takes input once active
        assert node.autostart_transitions(), node.configure_error
        clock = [0]
        published = []

        class Publisher:
            def __init__(self, kind):
                self.kind = kind

            def get_subscription_count(self):
                return 1

            def publish(self, data):
                published.append((self.kind, bytes(data)))

        node._now = lambda: clock_reading(clock[0])
        node._cloud_pub, node._pose_pub = Publisher('cloud'), Publisher('estimate')
        config = params.config_from_parameters(values)
        mirrored = []
        warnings = {}

        def publish(stamp):
            mirrored.append(('cloud', encode_cloud(
                handler.engine, 'odom', values.get('max_published_poses', 0), stamp)))
            mirrored.append(('estimate', encode_estimate(handler.engine, 'odom',
                                                         stamp)))

        def warn(kind, detail):
            warnings[kind] = warnings.get(kind, 0) + 1
        handler = MessageHandler(MotionPredictor(config), 'odom',
                                 lambda: clock_reading(clock[0]), publish, warn)
        node_calls = {'odometry': node._on_odometry, 'twist': node._on_twist,
                      'twist_stamped': node._on_twist_stamped}
        for receipt, kind, msg in _ros_messages():
            clock[0] = receipt
            if kind == 'timer':
                node._on_timer()
                handler.timer(1.0 / config.update_rate)
            else:
                node_calls[kind](msg)
                getattr(handler, kind)(msg)
            assert published == mirrored, kind
        assert len(published) >= 6
        assert node._warnings.counts == warnings
        assert np.array_equal(node.engine.particles.poses, handler.engine.particles.poses)
        node.destroy_node()
    finally:
        context.try_shutdown()


# --------------------------------------------------------------------------------------------
# Runs


def test_cli_params_file_overrides_and_output(bags, tmp_path):
    out = tmp_path / 'cloud'
    result = run_cli(bags['sqlite3'], out, '--params-file', CONFIG / 'odometry.yaml',
                     '-p', 'num_particles:=300', '-p', 'random_seed:=4')
    assert result.returncode == 0, result.stderr
    assert 'particle-updates/s' in result.stderr and 'Traceback' not in result.stderr
    messages = bag_messages(out)
    assert sorted(messages) == ['/particlecloud', '/pose_estimate']
    clouds, estimates = messages['/particlecloud'], messages['/pose_estimate']
    assert len(clouds) == len(estimates) >= 3
    for (stamp, data), (estimate_stamp, estimate) in zip(clouds, estimates):
        assert stamp == header_ns(data) == estimate_stamp == header_ns(estimate)
        sec, nanosec, frame, poses = decode_pose_array(data)
        assert frame == 'odom' and poses.shape == (300, 3) and np.isfinite(poses).all()
    with Reader(out) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
    assert types == {'/particlecloud': 'geometry_msgs/msg/PoseArray',
                     '/pose_estimate': 'geometry_msgs/msg/PoseWithCovarianceStamped'}
    # the same run again is byte-identical (seeded); a different seed is not
    again = tmp_path / 'again'
    assert run_cli(bags['sqlite3'], again, '--params-file', CONFIG / 'odometry.yaml',
                   '-p', 'num_particles:=300', '-p', 'random_seed:=4', '--quiet'
                   ).returncode == 0
    assert bag_messages(again) == messages


@pytest.mark.parametrize('parameters', [{}, VELOCITY_ODOM, {'model': 'velocity'},
                                        {'model': 'omni'}],
                         ids=['odometry', 'velocity_odom', 'velocity_cmd_vel', 'omni'])
def test_counts_and_final_cloud_equal_the_engine(bags, tmp_path, parameters):
    values = {**SEEDED, **parameters}
    stats = run_offline(bags['mcap'], tmp_path / 'out', values, storage='mcap')
    engine, clouds = engine_reference(bags['mcap'], values)
    assert stats.updates == engine.update_count > 0
    assert stats.clouds == clouds
    last = bag_messages(tmp_path / 'out')['/particlecloud'][-1][1]
    sec, nanosec = struct.unpack_from('<iI', last, 4)
    assert last == encode_pose_array(engine.particles.poses, 'odom', sec, nanosec)


def test_update_count_follows_the_gates_on_the_path(bags, tmp_path):
    for d, a in ((0.25, 0.2), (0.1, 0.5), (1.0, 6.0)):
        stats = run_offline(bags['long'], tmp_path / f'out_{d}', {
            **SEEDED, 'update_min_d': d, 'update_min_a': a})
        expected, path, rotation = gate_count(bags['long'], d, a)
        assert stats.updates == expected, (d, a)
        assert stats.clouds == expected + 1  # and the initial cloud at the first pose
        assert expected <= path / d + rotation / a + 1


def test_both_storages_hold_the_same_messages(bags, tmp_path):
    values = {**SEEDED, **VELOCITY_ODOM}
    run_offline(bags['sqlite3'], tmp_path / 'a', values, storage='sqlite3')
    run_offline(bags['mcap'], tmp_path / 'b', values, storage='mcap')
    assert next((tmp_path / 'b').glob('*.mcap')) and next((tmp_path / 'a').glob('*.db3'))
    assert bag_messages(tmp_path / 'a') == bag_messages(tmp_path / 'b')


def test_decimation(bags, tmp_path):
    values = {**SEEDED, 'num_particles': 1000}
    run_offline(bags['sqlite3'], tmp_path / 'full', values)
    run_offline(bags['sqlite3'], tmp_path / 'thin', {**values, 'max_published_poses': 64})
    full, thin = bag_messages(tmp_path / 'full'), bag_messages(tmp_path / 'thin')
    assert thin['/pose_estimate'] == full['/pose_estimate']  # estimates use every particle
    assert len(thin['/particlecloud']) == len(full['/particlecloud'])
    picks = messages.decimation_indices(1000, 64)
    for (_, a), (_, b) in zip(full['/particlecloud'], thin['/particlecloud']):
        assert np.array_equal(decode_pose_array(a)[3][picks], decode_pose_array(b)[3])


def test_stamped_commands_and_missing_stamps(bags, tmp_path):
    """Stamped commands at the record time, and unstamped odometry, give the same clouds."""
    def stamped(topic, msgtype, stamp, data):
        if topic == '/cmd_vel':
            twist = STORE.deserialize_cdr(data, msgtype)
            types = STORE.types
            sec, nanosec = divmod(stamp, 1_000_000_000)
            msg = types['geometry_msgs/msg/TwistStamped'](
                header=types['std_msgs/msg/Header'](
                    stamp=types['builtin_interfaces/msg/Time'](sec=sec, nanosec=nanosec),
                    frame_id='base_link'), twist=twist)
            return [(topic, 'geometry_msgs/msg/TwistStamped', stamp,
                     bytes(STORE.serialize_cdr(msg, 'geometry_msgs/msg/TwistStamped')))]
        if topic == '/odom':
            msg = STORE.deserialize_cdr(data, msgtype)
            msg.header.stamp.sec, msg.header.stamp.nanosec = 0, 0
            return [(topic, msgtype, stamp, bytes(STORE.serialize_cdr(msg, msgtype)))]
        return []
    source = rewrite_bag(bags['sqlite3'], tmp_path / 'stamped_bag', stamped)
    values = {**SEEDED, 'model': 'velocity'}
    reference = run_offline(bags['sqlite3'], tmp_path / 'reference', values)
    stats = run_offline(source, tmp_path / 'stamped', {**values, 'cmd_vel_stamped': True})
    # the bag's first command comes before its first odometry pose, the cloud's anchor
    assert reference.warnings == {'waiting_for_anchor': 1}
    assert stats.warnings == {'zero_stamp': 400, 'waiting_for_anchor': 1}
    assert stats.clouds == reference.clouds
    assert bag_messages(tmp_path / 'stamped') == bag_messages(tmp_path / 'reference')
    with pytest.raises(BagError, match='the node subscribes geometry_msgs/msg/Twist'):
        run_offline(source, tmp_path / 'mismatch', values)
    assert_no_output(tmp_path / 'mismatch')
    # the odometry model does not need the commands: the mistyped topic is ignored
    assert run_offline(source, tmp_path / 'odometry', SEEDED).warnings['cmd_vel_type'] == 1


def test_looped_bag_restarts_the_cloud(bags, tmp_path):
    with Reader(bags['sqlite3']) as reader:
        span = reader.end_time - reader.start_time
    second_lap = []

    def twice(topic, msgtype, stamp, data):
        if topic not in ('/odom', '/cmd_vel'):
            return []
        second_lap.append((topic, msgtype, stamp + span + 10**8, data))  # stamps rewind
        return [(topic, msgtype, stamp, data)]
    rewrite_bag(bags['sqlite3'], tmp_path / 'lap_bag', twice)
    looped = rewrite_bag(tmp_path / 'lap_bag', tmp_path / 'looped', extra=second_lap)
    single = run_offline(bags['sqlite3'], tmp_path / 'single', SEEDED)
    stats = run_offline(looped, tmp_path / 'out', SEEDED)
    assert stats.warnings == {'time_went_backwards': 1}
    assert stats.clouds == 2 * single.clouds and stats.updates == 2 * single.updates
    # both laps at the same stamps (a bag is in record-time order: the laps interleave)
    stamps = [header_ns(d) for _, d in bag_messages(tmp_path / 'out')['/particlecloud']]
    once = [header_ns(d) for _, d in bag_messages(tmp_path / 'single')['/particlecloud']]
    assert stamps == sorted(once + once)


def test_overwrite(bags, tmp_path):
    out = tmp_path / 'out'
    assert run_cli(bags['sqlite3'], out, '--quiet').returncode == 0
    before = bag_messages(out)
    result = run_cli(bags['sqlite3'], out)
    assert result.returncode == 2 and 'already exists (use --overwrite)' in result.stderr
    assert bag_messages(out) == before  # untouched
    result = run_cli(bags['sqlite3'], out, '--overwrite', '-p', 'num_particles:=50',
                     '--storage', 'mcap', '--quiet')
    assert result.returncode == 0 and result.stderr == ''
    assert decode_pose_array(bag_messages(out)['/particlecloud'][0][1])[3].shape == (50, 3)
    assert not any(p.name.startswith('.out.') for p in tmp_path.iterdir())
    not_a_bag = tmp_path / 'notes'
    not_a_bag.mkdir()
    (not_a_bag / 'important.txt').write_text('keep me')
    result = run_cli(bags['sqlite3'], not_a_bag, '--overwrite')
    assert result.returncode == 2 and 'not a rosbag2 directory' in result.stderr
    assert (not_a_bag / 'important.txt').read_text() == 'keep me'


def test_throughput(bags, tmp_path, capsys):
    lines = []
    for particles, extra in ((10_000, {}), (100_000, {'max_published_poses': 1000})):
        for model in ({}, {'model': 'velocity'}):
            values = {**SEEDED, 'num_particles': particles, **model, **extra}
            out = tmp_path / f'out_{particles}_{len(model)}'
            stats = run_offline(bags['long'], out, values)
            assert stats.updates > 0
            lines.append(f'{particles:>7} particles, {model.get("model", "odometry"):8}: '
                         f'{stats.updates:3} updates in {stats.wall_time:.2f} s, '
                         f'{stats.particle_updates_per_second:.3g} particle-updates/s '
                         f'(engine {stats.engine_time:.2f} s, estimate+encode '
                         f'{stats.encode_time:.2f} s)'
                         + (', clouds thinned to 1000' if extra else ''))
            shutil.rmtree(out)
    with capsys.disabled():
        print('\n[offline throughput, 20 s sample bag] ' + '\n[offline throughput] '.join(lines))


# --------------------------------------------------------------------------------------------
# Errors: exit 2, one line, no traceback, no output bag


def _corrupt_message_bag(bag, path):
    def corrupt(topic, msgtype, stamp, data):
        corrupt.count += topic == '/odom'
        if topic == '/odom' and corrupt.count == 250:
            return [(topic, msgtype, stamp, data[:40])]
        return [(topic, msgtype, stamp, data)]
    corrupt.count = 0
    return rewrite_bag(bag, path, corrupt)


def _empty_dir(path):
    path.mkdir()
    return path


def _file(path):
    path.write_text('')
    return path


def _empty_odom_bag(path):
    with Writer(path, version=Writer.VERSION_LATEST) as writer:
        writer.add_connection('/odom', 'nav_msgs/msg/Odometry', typestore=STORE)
        conn = writer.add_connection('/cmd_vel', 'geometry_msgs/msg/Twist', typestore=STORE)
        twist = STORE.types['geometry_msgs/msg/Twist']
        vector = STORE.types['geometry_msgs/msg/Vector3']
        data = STORE.serialize_cdr(twist(linear=vector(x=0.0, y=0.0, z=0.0),
                                         angular=vector(x=0.0, y=0.0, z=0.0)),
                                   'geometry_msgs/msg/Twist')
        writer.write(conn, 1, bytes(data))
    return Path(path)


@pytest.mark.parametrize('case, expected', [
    ('nonexistent', 'does not exist'),
    ('not_a_bag', 'is not a rosbag2 directory'),
    ('truncated_sqlite3', 'database disk image is malformed'),
    ('garbage_sqlite3', 'file is not a database'),
    ('truncated_mcap', 'cannot read bag'),
    ('broken_mcap_record', 'after 0 messages: Truncated record'),
    ('missing_odom_topic', 'odometry topic /no_odom not in the bag'),
    ('odom_without_messages', 'odometry topic /odom has no messages'),
    ('unknown_type', "odometry topic /odom has type mystery_msgs/msg/Widget"),
    ('missing_cmd_vel', 'needs /no_cmd, which is not in the bag'),
    ('output_parent_not_a_directory', 'is not a directory'),
    ('output_is_input', 'is the input bag'),
])
def test_errors_exit_2_with_one_line(bags, tmp_path, case, expected):
    out = tmp_path / 'out'
    args = {
        'nonexistent': lambda: [tmp_path / 'no_such_bag', out],
        'not_a_bag': lambda: [_empty_dir(tmp_path / 'b'), out],
        'truncated_sqlite3': lambda: [truncated_copy(bags['sqlite3'], tmp_path / 'b'), out],
        'garbage_sqlite3': lambda: [garbage_copy(bags['sqlite3'], tmp_path / 'b'), out],
        'truncated_mcap': lambda: [truncated_copy(bags['mcap'], tmp_path / 'b'), out],
        'broken_mcap_record': lambda: [broken_mcap_record_copy(bags['mcap'], tmp_path / 'b'),
                                       out],
        'missing_odom_topic': lambda: [bags['sqlite3'], out, '--odom-topic', 'no_odom'],
        'odom_without_messages': lambda: [_empty_odom_bag(tmp_path / 'b'), out],
        'unknown_type': lambda: [unknown_type_bag(tmp_path / 'b'), out],
        'missing_cmd_vel': lambda: [bags['sqlite3'], out, '-p', 'model:=velocity',
                                    '--cmd-vel-topic', '/no_cmd'],
        'output_parent_not_a_directory': lambda: [bags['sqlite3'], _file(tmp_path / 'f') / 'out'],
        'output_is_input': lambda: [bags['sqlite3'], bags['sqlite3'], '--overwrite'],
    }[case]()
    result = run_cli(*args)
    assert_clean_error(result, args[1] if case != 'output_is_input' else out, expected)
    if case == 'output_is_input':
        assert bag_messages(bags['sqlite3'])['/odom']


def test_malformed_message_skipped_as_the_node_does(bags, tmp_path):
    bag = _corrupt_message_bag(bags['sqlite3'], tmp_path / 'b')
    result = run_cli(bag, tmp_path / 'out', '-p', 'random_seed:=3')
    assert result.returncode == 0, result.stderr
    assert 'warning: malformed_message' in result.stderr and 'malformed_message=1' in \
        result.stderr
    assert 'Traceback' not in result.stderr
    assert bag_messages(tmp_path / 'out')['/particlecloud']


def test_unknown_types_elsewhere_in_the_bag_are_fine(bags, tmp_path):
    store = get_typestore(Stores.ROS2_JAZZY)
    store.register(get_types_from_msg('int32 value', 'mystery_msgs/msg/Gadget'))
    gadget = bytes(store.serialize_cdr(store.types['mystery_msgs/msg/Gadget'](value=1),
                                       'mystery_msgs/msg/Gadget'))
    with Reader(bags['sqlite3']) as reader:
        start = reader.start_time
    rewrite_bag(bags['sqlite3'], tmp_path / 'plain')
    src = tmp_path / 'with_gadget'
    with Writer(src, version=Writer.VERSION_LATEST) as writer:
        conns = {}
        with Reader(tmp_path / 'plain') as reader:
            for conn in reader.connections:
                conns[conn.topic] = writer.add_connection(conn.topic, conn.msgtype,
                                                          typestore=STORE)
            gadgets = writer.add_connection('/gadget', 'mystery_msgs/msg/Gadget',
                                            typestore=store)
            writer.write(gadgets, start, gadget)
            for conn, stamp, data in reader.messages():
                writer.write(conns[conn.topic], stamp, data)
    assert run_offline(src, tmp_path / 'a', SEEDED).clouds == run_offline(
        bags['sqlite3'], tmp_path / 'b', SEEDED).clouds
    assert bag_messages(tmp_path / 'a') == bag_messages(tmp_path / 'b')


def test_ctrl_c_leaves_no_output(bags, tmp_path):
    out = tmp_path / 'out'
    proc = subprocess.Popen(offline_cmd(bags['long'], out, '-p', 'num_particles:=200000',
                                        *sum((['-p', f'{k}:={v}'] for k, v in
                                              VELOCITY_ODOM.items()), [])),
                            cwd=REPO, env=offline_env(), stderr=subprocess.PIPE, text=True)
    try:
        first = proc.stderr.readline()  # the first progress line: running for 1 s
        assert first.startswith('[motion_model_offline]'), first
        assert '%' in first and 'ETA' in first and 'particle-updates/s' in first
        proc.send_signal(signal.SIGINT)
        stderr = first + proc.stderr.read()
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, stderr
    assert 'Traceback' not in stderr and 'interrupted' in stderr
    time.sleep(0.1)
    assert_no_output(out)


def test_stationary_model_offline_diffuses_in_place(bags, tmp_path):
    """
    Model stationary over a driving bag: the clouds stay where they started and spread.

    One update per grid time (10 Hz) from the first odometry message to the end of the
    emulated clock; the last cloud's variance along x is q T (T its age), within Z standard
    errors of a Gaussian sample variance (sqrt(2 / N) q T), although the odometry drove metres.
    """
    q = 0.01
    values = {**SEEDED, 'num_particles': 4000, 'model': 'stationary',
              'stationary.diffusion_x': q, 'stationary.diffusion_y': q,
              'stationary.diffusion_theta': 0.0, 'initial_pose_from_odom': False,
              'initial_cov.xx': 0.0, 'initial_cov.yy': 0.0, 'initial_cov.aa': 0.0}
    stats = run_offline(bags['sqlite3'], tmp_path / 'out', values)
    clouds = bag_messages(tmp_path / 'out')['/particlecloud']
    first_update, last_update = clouds[1][0] / 1e9, clouds[-1][0] / 1e9
    assert stats.updates == len(clouds) - 1  # and the initial cloud
    assert stats.updates == round((last_update - first_update) * 10.0) + 1 >= 70
    _, _, _, poses = decode_pose_array(clouds[-1][1])
    np.testing.assert_array_equal(poses[:, 2], 0.0)  # no heading diffusion, no turning
    age = last_update - (first_update - 0.1)  # the grid started within the first period
    z = stats_module.norm.isf(5e-4)
    for column in (poses[:, 0], poses[:, 1]):
        assert abs(np.mean(column)) <= z * math.sqrt(q * age / poses.shape[0])
    spread = np.var(poses[:, 0])
    # the grid's start lies within one period before the first update: T in [age - 0.1, age]
    assert q * (age - 0.1) * (1 - z * math.sqrt(2.0 / poses.shape[0])) <= spread <= \
        q * age * (1 + z * math.sqrt(2.0 / poses.shape[0]))


def test_a_nav2_amcl_file_runs_offline_as_the_node_runs_it(bags, tmp_path):
    """``--node-name amcl`` with a Nav2 file: the omni model, its alphas, the same clouds."""
    nav2 = tmp_path / 'nav2_params.yaml'
    nav2.write_text('amcl:\n  ros__parameters:\n'
                    '    robot_model_type: "nav2_amcl::OmniMotionModel"\n'
                    '    alpha1: 0.1\n    alpha2: 0.1\n    alpha3: 0.1\n    alpha4: 0.1\n'
                    '    alpha5: 0.3\n    max_particles: 300\n    laser_max_range: 12.0\n'
                    '    z_hit: 0.5\n    random_seed: 4\n'
                    'bt_navigator:\n  ros__parameters:\n    global_frame: map\n')
    out = tmp_path / 'nav2_out'
    result = run_cli(bags['sqlite3'], out, '--params-file', nav2, '--node-name', 'amcl')
    assert result.returncode == 0, result.stderr
    assert 'AMCL parameters mapped: robot_model_type -> model' in result.stderr
    assert 'AMCL parameters ignored (not motion-model parameters): laser_max_range, z_hit' \
        in result.stderr
    ours = tmp_path / 'ours.yaml'
    ours.write_text('/**:\n  ros__parameters:\n    model: omni\n    num_particles: 300\n'
                    '    random_seed: 4\n    omni:\n      alpha1: 0.1\n      alpha2: 0.1\n'
                    '      alpha3: 0.1\n      alpha4: 0.1\n      alpha5: 0.3\n')
    same = tmp_path / 'ours_out'
    assert run_cli(bags['sqlite3'], same, '--params-file', ours).returncode == 0
    assert bag_messages(out) == bag_messages(same)
    # an unknown name stays an error offline, AMCL section or not
    nav2.write_text(nav2.read_text().replace('z_hit', 'num_partcles'))
    result = run_cli(bags['sqlite3'], tmp_path / 'bad', '--params-file', nav2,
                     '--node-name', 'amcl')
    assert result.returncode == 2 and "unknown parameter 'num_partcles'" in result.stderr
