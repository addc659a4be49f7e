"""motion_model_ros.ros.cdr_odometry against rclpy's deserialisation, value for value."""

import math
import struct

import numpy as np
import pytest

from motion_model_ros.ros.cdr_odometry import read_odometry

serialization = pytest.importorskip('rclpy.serialization')
Odometry = pytest.importorskip('nav_msgs.msg').Odometry

#: Frame ids of every length modulo 8 (the alignment of what follows), one non-ASCII.
FRAMES = [('', 'base_link'), ('o', ''), ('od', 'b'), ('odo', 'ba'), ('odom', 'bas'),
          ('odom_', 'base'), ('odom_g', 'base_'), ('odom_gt', 'bäse_l'), ('odom_gt1', 'x' * 9)]
#: The attribute paths the node reads (MessageHandler, messages.odometry_event) and a few more.
PATHS = ['header.stamp.sec', 'header.stamp.nanosec', 'header.frame_id', 'child_frame_id'] + [
    f'pose.pose.{part}.{axis}' for part, axes in (('position', 'xyz'), ('orientation', 'xyzw'))
    for axis in axes] + [f'twist.twist.{part}.{axis}' for part in ('linear', 'angular')
                         for axis in 'xyz']


def _get(msg, path):
    for name in path.split('.'):
        msg = getattr(msg, name)
    return msg


def _message(frames, rng):
    msg = Odometry()
    msg.header.frame_id, msg.child_frame_id = frames
    msg.header.stamp.sec = int(rng.integers(-2 ** 31, 2 ** 31))
    msg.header.stamp.nanosec = int(rng.integers(0, 2 ** 32))  # also >= 1e9: as sent
    values = rng.standard_normal(13) * 10.0 ** rng.integers(-300, 300, 13)
    values[rng.integers(0, 13, 3)] = [math.nan, -math.inf, -0.0]
    for path, value in zip(PATHS[4:], values):
        parent, name = path.rsplit('.', 1)
        setattr(_get(msg, parent), name, float(value))
    msg.pose.covariance = rng.standard_normal(36).tolist()
    return msg


def _same(a, b):
    if isinstance(a, float):
        return struct.pack('<d', a) == struct.pack('<d', b)  # bits: NaN, -0.0
    return type(a) is type(b) and a == b


@pytest.mark.parametrize('frames', FRAMES)
def test_read_odometry_reads_what_rclpy_reads(frames):
    rng = np.random.default_rng(len(frames[0]))
    for _ in range(20):
        data = serialization.serialize_message(_message(frames, rng))
        want = serialization.deserialize_message(data, Odometry)
        got = read_odometry(data)
        assert got is not None
        for path in PATHS:
            assert _same(_get(got, path), _get(want, path)), path


def _with_string(size_field, content):
    """Return an Odometry whose frame_id has the given CDR length field and content."""
    data = bytearray(serialization.serialize_message(Odometry()))  # frame_id '': size 1
    body = data[:12] + struct.pack('<I', size_field) + content
    rest = data[17:]  # after the empty frame_id's NUL: child_frame_id, aligned
    pad = (-(len(body) - 4)) % 4
    return bytes(body + b'\x00' * pad + rest[(-(17 - 4)) % 4:])


@pytest.mark.parametrize('case', ['truncated', 'short', 'encapsulation', 'no_nul',
                                  'embedded_nul', 'utf8', 'zero_length'])
def test_what_it_cannot_be_sure_of_is_left_to_rclpy(case):
    control = _with_string(3, b'ab\x00')  # the helper makes well-formed messages
    assert read_odometry(control).header.frame_id == 'ab' == serialization.deserialize_message(
        control, Odometry).header.frame_id
    data = serialization.serialize_message(Odometry())
    data = {'truncated': data[:-1], 'short': data[:10],
            'encapsulation': b'\x00\x00' + data[2:],  # big endian: rclpy's to read
            'no_nul': _with_string(2, b'ab'), 'embedded_nul': _with_string(3, b'a\x00\x00'),
            'utf8': _with_string(3, b'\xff\xfe\x00'),
            'zero_length': _with_string(0, b'')}[case]
    assert read_odometry(data) is None
