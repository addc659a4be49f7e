"""Tests for motion_model_ros.ros.cdr: byte equality with rclpy's serializer, round trips, DDS."""

import math
import os
import subprocess
import sys

import numpy as np
import pytest
from ros_harness import spin_until

from motion_model_ros.ros import cdr

REPO_ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
FRAME_IDS = ['', 'a', 'od', 'map', 'odom', 'base_', 'laser1', 'odom_gt', 'base_lnk', 'map_frame']
SIZES = [0, 1, 2, 7, 1000]


def random_poses(n: int, seed: int = 0) -> np.ndarray:
    """Return (n, 3) poses: x, y in [-100, 100) m, theta in [-3 pi, 3 pi) rad, some -0.0."""
    rng = np.random.default_rng(seed)
    poses = np.column_stack([rng.uniform(-100.0, 100.0, n), rng.uniform(-100.0, 100.0, n),
                             rng.uniform(-3.0 * math.pi, 3.0 * math.pi, n)])
    if n >= 2:
        poses[1] = (-0.0, 0.0, -0.0)  # signed zeros must survive bit for bit
    return poses


def wrap(theta: np.ndarray) -> np.ndarray:
    """Wrap angles (rad) to [-pi, pi)."""
    return (np.asarray(theta) + math.pi) % (2.0 * math.pi) - math.pi


def pose_array_padding(frame_length: int, n_poses: int) -> list:
    """Byte offsets of alignment padding in a serialised PoseArray, computed from scratch."""
    # 4 encapsulation bytes; body: sec (4), nanosec (4), string length (4), bytes, NUL.
    string_end = 4 + 12 + frame_length + 1
    count_at = 4 + (12 + frame_length + 1 + 3) // 4 * 4
    padding = list(range(string_end, count_at))
    if n_poses:
        poses_at = 4 + (count_at - 4 + 4 + 7) // 8 * 8
        padding += list(range(count_at + 4, poses_at))
    return padding


def pose_with_covariance_padding(frame_length: int) -> list:
    """Byte offsets of alignment padding in a serialised PoseWithCovarianceStamped."""
    string_end = 4 + 12 + frame_length + 1
    pose_at = 4 + (12 + frame_length + 1 + 7) // 8 * 8
    return list(range(string_end, pose_at))


def assert_equal_except_padding(ours: bytes, reference: bytes, padding: list) -> None:
    """Assert byte equality outside ``padding`` and zeros inside it."""
    assert len(ours) == len(reference)
    mask = np.ones(len(ours), dtype=bool)
    mask[padding] = False
    a = np.frombuffer(ours, dtype=np.uint8)
    b = np.frombuffer(reference, dtype=np.uint8)
    differ = np.flatnonzero((a != b) & mask)
    assert differ.size == 0, f'bytes differ at offsets {differ[:20].tolist()}'
    assert not a[padding].any(), f'non-zero padding: {a[padding].tolist()}'


def make_pose(x: float, y: float, theta: float, quaternion=None):
    """
    Build a geometry_msgs/Pose from Python objects, the way a node would.

    The orientation is ``quaternion`` ``(qz, qw)``, by default ``math.sin``/``math.cos`` of
    the half yaw.
    """
    from geometry_msgs.msg import Pose
    if quaternion is None:
        quaternion = (math.sin(float(theta) / 2.0), math.cos(float(theta) / 2.0))
    pose = Pose()
    pose.position.x = float(x)
    pose.position.y = float(y)
    pose.position.z = 0.0
    pose.orientation.x = 0.0
    pose.orientation.y = 0.0
    pose.orientation.z, pose.orientation.w = (float(value) for value in quaternion)
    return pose


def make_pose_array(poses: np.ndarray, frame_id: str, sec: int, nanosec: int):
    """Build a geometry_msgs/PoseArray from Python objects, quaternions from yaw_quaternions."""
    from geometry_msgs.msg import PoseArray
    message = PoseArray()
    message.header.frame_id = frame_id
    message.header.stamp.sec = sec
    message.header.stamp.nanosec = nanosec
    qz, qw = cdr.yaw_quaternions(poses[:, 2])
    message.poses = [make_pose(x, y, theta, quaternion) for (x, y, theta), quaternion
                     in zip(poses.tolist(), zip(qz.tolist(), qw.tolist()))]
    return message


def make_pose_with_covariance(mean, covariance, frame_id: str, sec: int, nanosec: int):
    """Build a geometry_msgs/PoseWithCovarianceStamped from Python objects."""
    from geometry_msgs.msg import PoseWithCovarianceStamped
    message = PoseWithCovarianceStamped()
    message.header.frame_id = frame_id
    message.header.stamp.sec = sec
    message.header.stamp.nanosec = nanosec
    message.pose.pose = make_pose(*mean)
    message.pose.covariance = [float(value) for value in np.ravel(covariance)]
    return message


def assert_pose_array_matches(message, poses: np.ndarray, frame_id: str, sec: int,
                              nanosec: int) -> None:
    """Assert a PoseArray message holds exactly ``poses`` (x, y exact, quaternion exact)."""
    assert message.header.frame_id == frame_id
    assert (message.header.stamp.sec, message.header.stamp.nanosec) == (sec, nanosec)
    assert len(message.poses) == len(poses)
    got = np.array([[p.position.x, p.position.y, p.position.z, p.orientation.x,
                     p.orientation.y, p.orientation.z, p.orientation.w]
                    for p in message.poses]).reshape(-1, 7)
    want = np.column_stack([poses[:, 0], poses[:, 1], np.zeros((len(poses), 3)),
                            *cdr.yaw_quaternions(poses[:, 2])]).reshape(-1, 7)
    np.testing.assert_array_equal(got, want)


@pytest.fixture(scope='module')
def serialization():
    """Return the rclpy serialisation module; it needs the C extension, not rclpy.init."""
    return pytest.importorskip('rclpy.serialization')


# --- without ROS ------------------------------------------------------------------------


def test_module_imports_without_rclpy():
    code = ('import sys\n'
            'import motion_model_ros.ros.cdr\n'
            'assert "rclpy" not in sys.modules, "cdr imported rclpy"\n')
    env = dict(os.environ, PYTHONPATH=REPO_ROOT + os.pathsep + os.environ.get('PYTHONPATH', ''))
    result = subprocess.run([sys.executable, '-c', code], cwd=REPO_ROOT, env=env,
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr


@pytest.mark.parametrize('frame_id', FRAME_IDS)
@pytest.mark.parametrize('n', SIZES)
def test_decode_round_trip(frame_id, n):
    poses = random_poses(n, seed=n)
    data = cdr.encode_pose_array(poses, frame_id, 1234, 567)
    sec, nanosec, frame, decoded = cdr.decode_pose_array(data)
    assert (sec, nanosec, frame) == (1234, 567, frame_id)
    assert decoded.shape == (n, 3) and decoded.dtype == np.float64
    np.testing.assert_array_equal(decoded[:, :2], poses[:, :2])
    assert np.all((decoded[:, 2] >= -math.pi) & (decoded[:, 2] < math.pi))
    # Compare angles on the circle: wrap() itself is inexact near +-pi.
    error = wrap(decoded[:, 2] - poses[:, 2])
    assert np.all(np.abs(error) < 1e-14), np.abs(error).max()


def test_decode_keeps_in_range_angles_nearly_exact():
    theta = np.array([0.0, 1e-300, -1e-20, 0.5, -3.0, math.pi - 1e-12, -math.pi])
    poses = np.column_stack([np.zeros_like(theta), np.zeros_like(theta), theta])
    decoded = cdr.decode_pose_array(cdr.encode_pose_array(poses, 'map', 0, 0))[3]
    np.testing.assert_allclose(decoded[:, 2], theta, rtol=4e-16, atol=0.0)


def test_decode_wraps_pi_to_minus_pi():
    poses = np.array([[0.0, 0.0, math.pi], [0.0, 0.0, 2.0 * math.pi], [0.0, 0.0, -math.pi]])
    decoded = cdr.decode_pose_array(cdr.encode_pose_array(poses, '', 0, 0))[3]
    # On the circle: the quaternion of pi may decode one float64 spacing below pi.
    np.testing.assert_allclose(wrap(decoded[:, 2] - [-math.pi, 0.0, -math.pi] + 1.0) - 1.0,
                               0.0, atol=1e-15)
    assert np.all((decoded[:, 2] >= -math.pi) & (decoded[:, 2] < math.pi))


def test_decode_big_endian():
    poses = random_poses(3)
    little = cdr.encode_pose_array(poses, 'odom', 5, 6)
    count_at, poses_at, _ = cdr.pose_array_layout(4, 3)
    # Re-encode the same layout big endian by hand.
    big = bytearray(little)
    big[1] = 0
    for offset in (4, 8, 12, count_at):
        big[offset:offset + 4] = big[offset:offset + 4][::-1]
    table = np.frombuffer(little, '<f8', count=21, offset=poses_at)
    big[poses_at:] = table.astype('>f8').tobytes()
    assert cdr.decode_pose_array(bytes(big))[:3] == (5, 6, 'odom')
    np.testing.assert_array_equal(cdr.decode_pose_array(bytes(big))[3],
                                  cdr.decode_pose_array(little)[3])


def test_encode_accepts_float32_lists_and_numpy_ints():
    poses = random_poses(4)
    expected = cdr.encode_pose_array(poses.astype(np.float32).astype(np.float64), 'a', 1, 2)
    assert cdr.encode_pose_array(poses.astype(np.float32), 'a', 1, 2) == expected
    assert cdr.encode_pose_array(poses.tolist(), 'a', 1, 2) == cdr.encode_pose_array(
        poses, 'a', np.int64(1), np.uint32(2))
    # Non-contiguous and unaligned inputs take the same path after np.require.
    wide = np.zeros((4, 6))
    wide[:, ::2] = poses
    assert cdr.encode_pose_array(wide[:, ::2], 'a', 1, 2) == cdr.encode_pose_array(
        poses, 'a', 1, 2)
    raw = np.frombuffer(b'\x00' + poses.tobytes(), dtype=np.float64, offset=1).reshape(4, 3)
    assert not raw.flags.aligned
    assert cdr.encode_pose_array(raw, 'a', 1, 2) == cdr.encode_pose_array(poses, 'a', 1, 2)


def test_encode_does_not_alias_scratch_buffer():
    first = cdr.encode_pose_array(random_poses(50, seed=1), 'map', 1, 1)
    copy = bytes(first)
    cdr.encode_pose_array(random_poses(80, seed=2), 'odom_gt', 2, 2)
    cdr.encode_pose_array(random_poses(10, seed=3), '', 3, 3)
    assert first == copy


def test_layout_sizes():
    assert cdr.pose_array_layout(0, 0) == (20, 24, 24)
    assert cdr.pose_array_layout(3, 2) == (20, 28, 28 + 112)
    assert cdr.pose_array_layout(4, 1) == (24, 28, 28 + 56)
    assert cdr.pose_with_covariance_stamped_layout(3) == (20, 364)
    assert cdr.pose_with_covariance_stamped_layout(4) == (28, 372)


BAD_POSES = [
    (np.zeros((3, 2)), 'shape'),
    (np.zeros(3), 'shape'),
    (np.zeros((2, 3, 1)), 'shape'),
    (np.array([[0.0, 0.0, math.nan]]), 'finite'),
    (np.array([[math.inf, 0.0, 0.0]]), 'finite'),
    (np.zeros((2, 3), dtype=np.int64), 'floating'),
    (np.zeros((2, 3), dtype=bool), 'floating'),
    (np.zeros((2, 3), dtype=complex), 'floating'),
    (np.array([['a', 'b', 'c']]), 'floating'),
    ([[0.0, 1.0], [0.0]], 'float array'),
    (None, 'floating'),
]


@pytest.mark.parametrize('poses, message', BAD_POSES)
def test_invalid_poses(poses, message):
    with pytest.raises(ValueError, match=message):
        cdr.encode_pose_array(poses, 'map', 0, 0)


@pytest.mark.parametrize('frame_id', [None, b'map', 3, 'ma\x00p'])
def test_invalid_frame_id(frame_id):
    with pytest.raises(ValueError, match='frame_id'):
        cdr.encode_pose_array(np.zeros((1, 3)), frame_id, 0, 0)
    with pytest.raises(ValueError, match='frame_id'):
        cdr.encode_pose_with_covariance_stamped(np.zeros(3), np.eye(6), frame_id, 0, 0)


@pytest.mark.parametrize('sec, nanosec', [
    (2 ** 31, 0), (-2 ** 31 - 1, 0), (0, -1), (0, 2 ** 32), (1.0, 0), (0, 2.5), (True, 0),
    ('1', 0), (None, 0),
])
def test_invalid_stamp(sec, nanosec):
    with pytest.raises(ValueError, match='stamp'):
        cdr.encode_pose_array(np.zeros((1, 3)), 'map', sec, nanosec)
    with pytest.raises(ValueError, match='stamp'):
        cdr.encode_pose_with_covariance_stamped(np.zeros(3), np.eye(6), 'map', sec, nanosec)


@pytest.mark.parametrize('mean, covariance, message', [
    (np.zeros(2), np.eye(6), 'mean_xyt'),
    (np.zeros((1, 3)), np.eye(6), 'mean_xyt'),
    (np.array([0.0, math.nan, 0.0]), np.eye(6), 'mean_xyt'),
    (np.zeros(3, dtype=int), np.eye(6), 'mean_xyt'),
    (np.zeros(3), np.eye(6).ravel(), 'covariance'),
    (np.zeros(3), np.eye(5), 'covariance'),
    (np.zeros(3), np.full((6, 6), math.inf), 'covariance'),
])
def test_invalid_pose_with_covariance(mean, covariance, message):
    with pytest.raises(ValueError, match=message):
        cdr.encode_pose_with_covariance_stamped(mean, covariance, 'map', 0, 0)


@pytest.mark.parametrize('data', [
    b'',
    b'\x00\x01\x00\x00' + b'\x00' * 8,
    b'\x00\x07\x00\x00' + b'\x00' * 16,  # XCDR2 encapsulation
    'not bytes',
])
def test_decode_rejects_malformed(data):
    with pytest.raises(ValueError):
        cdr.decode_pose_array(data)


def test_decode_rejects_truncated():
    data = cdr.encode_pose_array(random_poses(5), 'map', 1, 2)
    for length in (len(data) - 1, len(data) - 56, 19):
        with pytest.raises(ValueError, match='truncated'):
            cdr.decode_pose_array(data[:length])
    with pytest.raises(ValueError, match='NUL'):
        cdr.decode_pose_array(data[:19] + b'x' + data[20:])


# --- against rclpy's serializer ---------------------------------------------------------


@pytest.mark.ros
@pytest.mark.parametrize('frame_id', FRAME_IDS)
@pytest.mark.parametrize('n', SIZES)
def test_pose_array_matches_serialize_message(serialization, frame_id, n):
    poses = random_poses(n, seed=100 + n)
    sec, nanosec = 1_700_000_000 + n, 999_999_999 - len(frame_id)
    ours = cdr.encode_pose_array(poses, frame_id, sec, nanosec)
    reference = serialization.serialize_message(make_pose_array(poses, frame_id, sec, nanosec))
    assert_equal_except_padding(ours, reference, pose_array_padding(len(frame_id), n))


@pytest.mark.ros
@pytest.mark.parametrize('frame_id, sec, nanosec', [
    ('é', 0, 0), ('карта', -1, 1), ('map', -2 ** 31, 2 ** 32 - 1), ('odom', 2 ** 31 - 1, 0),
])
def test_pose_array_header_edge_cases(serialization, frame_id, sec, nanosec):
    poses = random_poses(3)
    ours = cdr.encode_pose_array(poses, frame_id, sec, nanosec)
    reference = serialization.serialize_message(make_pose_array(poses, frame_id, sec, nanosec))
    padding = pose_array_padding(len(frame_id.encode('utf-8')), 3)
    assert_equal_except_padding(ours, reference, padding)


@pytest.mark.ros
@pytest.mark.parametrize('frame_id', FRAME_IDS)
@pytest.mark.parametrize('n', SIZES)
def test_pose_array_deserializes(serialization, frame_id, n):
    from geometry_msgs.msg import PoseArray
    poses = random_poses(n, seed=200 + n)
    ours = cdr.encode_pose_array(poses, frame_id, 42, 43)
    message = serialization.deserialize_message(ours, PoseArray)
    assert_pose_array_matches(message, poses, frame_id, 42, 43)


@pytest.mark.ros
@pytest.mark.parametrize('frame_id', FRAME_IDS)
def test_pose_with_covariance_matches_serialize_message(serialization, frame_id):
    rng = np.random.default_rng(len(frame_id))
    mean = np.array([rng.uniform(-50, 50), rng.uniform(-50, 50), rng.uniform(-7, 7)])
    root = rng.normal(size=(6, 6))
    covariance = root @ root.T
    ours = cdr.encode_pose_with_covariance_stamped(mean, covariance, frame_id, 7, 8)
    reference = serialization.serialize_message(
        make_pose_with_covariance(mean, covariance, frame_id, 7, 8))
    assert_equal_except_padding(ours, reference, pose_with_covariance_padding(len(frame_id)))


@pytest.mark.ros
def test_pose_with_covariance_deserializes(serialization):
    from geometry_msgs.msg import PoseWithCovarianceStamped
    mean = np.array([1.5, -2.25, 2.5])
    covariance = np.arange(36.0).reshape(6, 6)  # asymmetric, to catch a transposition
    ours = cdr.encode_pose_with_covariance_stamped(mean, covariance, 'map', 11, 12)
    message = serialization.deserialize_message(ours, PoseWithCovarianceStamped)
    assert message.header.frame_id == 'map'
    assert (message.header.stamp.sec, message.header.stamp.nanosec) == (11, 12)
    pose = message.pose.pose
    assert (pose.position.x, pose.position.y, pose.position.z) == (1.5, -2.25, 0.0)
    assert (pose.orientation.x, pose.orientation.y) == (0.0, 0.0)
    assert (pose.orientation.z, pose.orientation.w) == (math.sin(1.25), math.cos(1.25))
    np.testing.assert_array_equal(np.array(message.pose.covariance), covariance.ravel())


@pytest.mark.ros
@pytest.mark.parametrize('n', SIZES)
def test_decode_reads_serialize_message_output(serialization, n):
    poses = random_poses(n, seed=300 + n)
    reference = serialization.serialize_message(make_pose_array(poses, 'odom', 3, 4))
    sec, nanosec, frame_id, decoded = cdr.decode_pose_array(reference)
    assert (sec, nanosec, frame_id) == (3, 4, 'odom')
    np.testing.assert_array_equal(decoded[:, :2], poses[:, :2])
    assert np.all(np.abs(wrap(decoded[:, 2] - poses[:, 2])) < 1e-14)


# --- over DDS ---------------------------------------------------------------------------


@pytest.fixture
def ros_context():
    """Yield an initialised rclpy context of its own; shut it down afterwards."""
    rclpy = pytest.importorskip('rclpy')
    context = rclpy.context.Context()
    rclpy.init(context=context)
    try:
        yield context
    finally:
        context.try_shutdown()


@pytest.mark.ros
@pytest.mark.parametrize('n', [1000, 100_000])
def test_publish_encoded_bytes_over_dds(ros_context, n):
    import rclpy
    from geometry_msgs.msg import PoseArray
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    qos = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST,
                     reliability=ReliabilityPolicy.RELIABLE)
    node = rclpy.create_node(f'cdr_test_{os.getpid()}', context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    try:
        topic = f'cdr_test_particles_{n}'
        typed, raw = [], []
        node.create_subscription(PoseArray, topic, typed.append, qos)
        node.create_subscription(PoseArray, topic, raw.append, qos, raw=True)
        publisher = node.create_publisher(PoseArray, topic, qos)
        assert spin_until(executor, lambda: publisher.get_subscription_count() >= 2, 10.0)

        poses = random_poses(n, seed=7)
        data = cdr.encode_pose_array(poses, 'map', 1_700_000_000, 123_456_789)
        publisher.publish(data)
        assert spin_until(executor, lambda: typed and raw, 20.0), 'nothing received'

        assert_pose_array_matches(typed[0], poses, 'map', 1_700_000_000, 123_456_789)
        assert isinstance(raw[0], bytes)
        assert raw[0] == data  # DDS hands the payload through untouched, zero padding too
        sec, nanosec, frame_id, decoded = cdr.decode_pose_array(raw[0])
        assert (sec, nanosec, frame_id) == (1_700_000_000, 123_456_789, 'map')
        np.testing.assert_array_equal(decoded[:, :2], poses[:, :2])
        assert np.all(np.abs(wrap(decoded[:, 2] - poses[:, 2])) < 1e-14)
    finally:
        executor.shutdown()
        node.destroy_node()


SINGLE_HOST_PROBE = """
import sys, time
import numpy as np
import rclpy
from geometry_msgs.msg import PoseArray
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from motion_model_ros.ros import cdr

rclpy.init()
node = rclpy.create_node('single_host_probe')
executor = SingleThreadedExecutor()
executor.add_node(node)
qos = QoSProfile(depth=2, reliability=ReliabilityPolicy.RELIABLE)
received = []
node.create_subscription(PoseArray, 'probe_cloud', received.append, qos, raw=True)
publisher = node.create_publisher(PoseArray, 'probe_cloud', qos)
deadline = time.monotonic() + 20.0
while publisher.get_subscription_count() < 1 and time.monotonic() < deadline:
    executor.spin_once(timeout_sec=0.05)
poses = np.random.default_rng(1).uniform(-3.0, 3.0, (int(sys.argv[1]), 3))
data = cdr.encode_pose_array(poses, 'map', 1, 2)
expected = bytes(bytearray(data))
publisher.publish(data)
while not received and time.monotonic() < deadline:
    executor.spin_once(timeout_sec=0.05)
assert received and received[0] == expected, 'cloud lost or changed'
print('received', len(received[0]))
"""


@pytest.mark.ros
def test_single_host_profile_carries_full_clouds(tmp_path):
    """config/fastdds_single_host.xml loads and moves a 10^5-pose cloud (5.6 MB) intact."""
    profile = os.path.join(REPO_ROOT, 'config', 'fastdds_single_host.xml')
    env = dict(os.environ, FASTRTPS_DEFAULT_PROFILES_FILE=profile,
               PYTHONPATH=REPO_ROOT + os.pathsep + os.environ.get('PYTHONPATH', ''))
    assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'  # set by conftest
    result = subprocess.run([sys.executable, '-c', SINGLE_HOST_PROBE, '100000'], env=env,
                            cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr
    assert 'received 5600028' in result.stdout
    # Fast DDS reports a profile it cannot parse on stderr, and would fall back silently
    assert 'XMLPARSER' not in result.stderr and 'Error' not in result.stderr, result.stderr


# --- yaw quaternions and message reuse -------------------------------------------------


YAW_EDGES = [0.0, -0.0, 1e-300, -1e-20, math.pi, -math.pi, math.nextafter(math.pi, 0.0),
             2.0 * math.pi, -2.0 * math.pi, 3.0 * math.pi, 0.5 * math.pi, 1e12, -1e12]


@pytest.mark.parametrize('scale', [3.0 * math.pi, 1e6, 1e12])
def test_yaw_quaternions_within_documented_error(scale):
    """float64: each component within 4e-16 of the exact sin/cos of half the double yaw."""
    theta = np.concatenate([np.random.default_rng(5).uniform(-scale, scale, 200_000),
                            YAW_EDGES])
    qz, qw = cdr.yaw_quaternions(theta)
    half = theta.astype(np.longdouble) / 2  # x87 extended precision: 11 more bits
    assert np.abs(qz - np.sin(half)).max() <= 4e-16
    assert np.abs(qw - np.cos(half)).max() <= 4e-16
    assert np.all(np.isfinite(qz)) and np.all(np.isfinite(qw))
    # the signed zero of a zero yaw survives
    zero_z, zero_w = cdr.yaw_quaternions(np.array([-0.0, 0.0]))
    assert math.copysign(1.0, zero_z[0]) == -1.0 and zero_w.tolist() == [1.0, 1.0]


def test_yaw_quaternions_fast_trig_within_documented_error():
    theta = np.concatenate([np.random.default_rng(6).uniform(-math.pi, math.pi, 200_000),
                            [-math.pi, math.nextafter(math.pi, 0.0), 0.0]])
    qz, qw = cdr.yaw_quaternions(theta, fast_trig=True)
    half = theta.astype(np.longdouble) / 2
    assert np.abs(qz - np.sin(half)).max() <= 1.2e-7
    assert np.abs(qw - np.cos(half)).max() <= 1.2e-7


@pytest.mark.parametrize('layout', ['C', 'transposed', 'fortran', 'strided'])
def test_yaw_quaternions_keep_shape(layout):
    theta = np.linspace(-3.0, 3.0, 12).reshape(3, 4)
    theta = {'C': theta, 'transposed': theta.T, 'fortran': np.asfortranarray(theta),
             'strided': np.linspace(-3.0, 3.0, 24)[::2].reshape(3, 4)}[layout]
    qz, qw = cdr.yaw_quaternions(theta)
    assert qz.shape == qw.shape == theta.shape
    np.testing.assert_allclose(qz, np.sin(theta / 2), rtol=0, atol=4e-16)
    np.testing.assert_allclose(qw, np.cos(theta / 2), rtol=0, atol=4e-16)


def test_fast_trig_yaws_beyond_float32_fall_back_to_float64():
    theta = np.array([0.5, 1e39, -3e300])
    qz, qw = cdr.yaw_quaternions(theta, fast_trig=True)
    exact_z, exact_w = cdr.yaw_quaternions(theta)
    np.testing.assert_array_equal(qz, exact_z)
    np.testing.assert_array_equal(qw, exact_w)


LARGE = 600_000  # 33.6 MB of poses: above the size from which messages are reused


def test_large_message_held_by_caller_is_never_rewritten():
    first = cdr.encode_pose_array(random_poses(LARGE, seed=1), 'map', 1, 1)
    snapshot = bytearray(first)
    first_hash = hash(first)
    for seed in range(2, 5):  # same layout each time: would be reused if nobody held it
        cdr.encode_pose_array(random_poses(LARGE, seed=seed), 'map', seed, seed)
    assert first == snapshot and hash(first) == first_hash


def test_large_message_held_while_a_tracer_reads_frame_locals_is_never_rewritten():
    """Tracers and debuggers hold extra references for a while; the test must not need them."""
    held = cdr.encode_pose_array(random_poses(LARGE, seed=1), 'map', 1, 1)
    snapshot = bytearray(held)

    def tracer(frame, event, argument):
        frame.f_locals  # noqa: B018  (what debuggers' variable views do)
        return tracer

    sys.settrace(tracer)
    try:
        again = cdr.encode_pose_array(random_poses(LARGE, seed=2), 'map', 2, 2)
    finally:
        sys.settrace(None)
    assert held == snapshot and again is not held


def test_large_message_held_through_a_view_is_never_rewritten():
    view = np.frombuffer(cdr.encode_pose_array(random_poses(LARGE, seed=1), 'map', 1, 1),
                         np.uint8)
    snapshot = view.copy()
    cdr.encode_pose_array(random_poses(LARGE, seed=2), 'map', 2, 2)
    np.testing.assert_array_equal(view, snapshot)


def test_dropped_large_message_is_reused_and_rewritten_in_full():
    poses_a, poses_b = random_poses(LARGE, seed=1), random_poses(LARGE, seed=2)
    message = cdr.encode_pose_array(poses_a, 'odom_', 7, 8)  # longer frame_id, same layout
    assert cdr.pose_array_layout(5, LARGE) == cdr.pose_array_layout(4, LARGE)
    address = id(message)
    hash(message)  # cached in the object: must be forgotten when it is rewritten
    del message
    reused = cdr.encode_pose_array(poses_b, 'base', 9, 10)
    if cdr._HASH_OFFSET is not None:  # CPython with the checked layout
        assert id(reused) == address
    fresh = bytes(bytearray(reused))  # an independent copy with equal contents
    assert reused == cdr.encode_pose_array(poses_b, 'base', 9, 10)
    assert hash(reused) == hash(fresh)
    assert cdr.decode_pose_array(reused)[:3] == (9, 10, 'base')
    np.testing.assert_array_equal(cdr.decode_pose_array(reused)[3][:, :2], poses_b[:, :2])


def test_finite_check_covers_every_chunk_and_accepts_huge_finite_poses():
    poses = random_poses(3 * cdr._CHUNK_POSES + 5, seed=3)
    for row, column, value in ((2 * cdr._CHUNK_POSES + 1, 2, math.nan),
                               (3 * cdr._CHUNK_POSES + 4, 0, -math.inf)):
        bad = poses.copy()
        bad[row, column] = value
        with pytest.raises(ValueError, match='finite'):
            cdr.encode_pose_array(bad, 'map', 0, 0)
    huge = np.array([[1.7e308, 1.7e308, 0.1], [1.7e308, -1e308, 1.0]])  # the sums overflow
    np.testing.assert_array_equal(
        cdr.decode_pose_array(cdr.encode_pose_array(huge, 'map', 0, 0))[3][:, :2], huge[:, :2])
