"""
particles_in without ROS: reading the sets, the motion history, the engine and the handler.

With zero alphas the motion models are deterministic, so positions after a set came back late
(its motion since re-applied) are checked exactly.
"""

import math
import struct

import numpy as np
import pytest
from rosbags.rosbag2 import Reader
from test_offline import bag_messages, rewrite_bag, STORE

from motion_model_ros.bags.offline import run_offline
from motion_model_ros.bags.sample_bag import write_sample_bag
from motion_model_ros.core.alphas import OdometryAlphas, VelocityAlphas
from motion_model_ros.engine import (MotionPredictor, PARTICLES_FUTURE_TOLERANCE,
                                     PredictorConfig)
from motion_model_ros.engine.history import AppliedMotion, MotionHistory
from motion_model_ros.ros import messages
from motion_model_ros.ros.cdr import decode_pose_array, encode_pose_array, pose_array_layout
from motion_model_ros.ros.handling import MessageHandler
from motion_model_ros.ros.particles_in import InvalidParticles, particles_event

EXACT = dict(odometry_alphas=OdometryAlphas(0.0, 0.0, 0.0, 0.0),
             velocity_alphas=VelocityAlphas(0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
             update_min_d=0.0, update_min_a=0.0, initial_pose_from_odom=False,
             initial_cov=(0.0, 0.0, 0.0), num_particles=3, random_seed=1)


def pose_array_bytes(table, frame_id='odom', sec=5, nanosec=0):
    """Serialise a PoseArray with the given (N, 7) table (position xyz, quaternion xyzw)."""
    table = np.asarray(table, dtype='<f8').reshape(-1, 7)
    frame = frame_id.encode()
    count_offset, poses_offset, total = pose_array_layout(len(frame), len(table))
    data = bytearray(total)
    data[:4] = b'\x00\x01\x00\x00'
    struct.pack_into('<iII', data, 4, sec, nanosec, len(frame) + 1)
    data[16:16 + len(frame)] = frame
    struct.pack_into('<I', data, count_offset, len(table))
    data[poses_offset:] = table.tobytes()
    return bytes(data)


# --- reading a set ---------------------------------------------------------------------------

def test_particles_event_reads_yaw_of_any_quaternion_scale():
    half = 0.5 * 0.7
    table = [[1.0, 2.0, 9.0, 0.0, 0.0, math.sin(half), math.cos(half)],
             [3.0, 4.0, 0.0, 0.0, 0.0, 2.0 * math.sin(-1.0), 2.0 * math.cos(-1.0)],  # x2
             [5.0, 6.0, 0.0, 0.0, 0.0, 1.0, 0.0]]  # yaw pi: wrapped to -pi
    stamp, frame, poses = particles_event(pose_array_bytes(table, 'map', 7, 250))
    assert stamp == (7, 250) and frame == 'map'
    assert poses[:, :2].tolist() == [[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]]
    assert poses[:, 2] == pytest.approx([0.7, -2.0, -math.pi], abs=1e-15)
    assert poses[2, 2] == -math.pi
    # what the node publishes reads back as it was written
    cloud = np.array([[0.5, -0.25, 3.0], [1e6, -1e6, -3.1]])
    assert particles_event(encode_pose_array(cloud, 'odom', 1, 2))[2] == pytest.approx(
        cloud, abs=1e-12)


@pytest.mark.parametrize('row, reason', [
    ([math.nan, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0], 'pose 1 of 3 has a non-finite position'),
    ([0.0, math.inf, 0.0, 0.0, 0.0, 0.0, 1.0], 'pose 1 of 3 has a non-finite position'),
    ([2e9, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0], r'pose 1 of 3 is beyond 1e\+09 m'),
    ([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], 'pose 1 of 3 has a zero or non-finite quaternion'),
    ([0.0, 0.0, 0.0, 0.0, 0.0, math.nan, 1.0], 'pose 1 of 3 has a zero or non-finite'),
])
def test_particles_event_rejects_the_whole_set(row, reason):
    good = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]
    with pytest.raises(InvalidParticles, match=reason) as error:
        particles_event(pose_array_bytes([good, row, good]))
    assert error.value.kind == 'particles_in_invalid'


def test_particles_event_rejects_empty_and_malformed():
    with pytest.raises(InvalidParticles, match='no poses') as error:
        particles_event(pose_array_bytes(np.zeros((0, 7))))
    assert error.value.kind == 'particles_in_invalid'
    data = pose_array_bytes([[0.0] * 6 + [1.0]] * 4)
    with pytest.raises(InvalidParticles, match='truncated') as error:
        particles_event(data[:-8])
    assert error.value.kind == 'malformed_message'


# --- the history -----------------------------------------------------------------------------

def test_motion_history_bounds_and_start():
    history = MotionHistory(span=1.0, length=4)
    assert history.since(-1e9) == [] and history.start == -math.inf
    for k in range(6):
        history.append(AppliedMotion(0.25 * k))
    # span 1 s: 0.25 .. 1.25 kept (5), length 4: 0.5 .. 1.25; the newest dropped is 0.25
    assert [m.stamp for m in history.since(0.25)] == [0.5, 0.75, 1.0, 1.25]
    assert history.start == 0.25 and history.latest == 1.25 and len(history) == 4
    assert [m.stamp for m in history.since(0.8)] == [1.0, 1.25]
    assert history.since(1.25) == []
    with pytest.raises(ValueError, match='0.010 s before the oldest motion still known'):
        history.since(0.24)
    history.append(AppliedMotion(5.0))  # 4 s later: everything else is older than the span
    assert len(history) == 1 and history.start == 1.25
    history.restart(6.0)
    assert len(history) == 0 and history.start == 6.0 and history.latest is None


# --- the engine ------------------------------------------------------------------------------

def drive_straight(engine, stamps, step=0.1):
    """Odometry moving ``step`` m along x per message, at ``stamps`` (s)."""
    for index, stamp in enumerate(stamps):
        engine.handle_odometry(stamp, step * index, 0.0, 0.0)


def test_late_set_gets_the_motion_since_its_stamp():
    engine = MotionPredictor(PredictorConfig(**EXACT))
    drive_straight(engine, [1.0, 1.1, 1.2, 1.3, 1.4])  # updates at 1.1 .. 1.4
    assert engine.particles.poses.tolist() == [[0.4, 0.0, 0.0]] * 3
    # the cloud of 1.2, weighed and resampled elsewhere, comes back after 1.4
    outcome = engine.replace_particles(1.2, np.array([[5.0, 5.0, math.pi / 2],
                                                      [-1.0, 0.0, math.pi]]), now=1.4)
    assert (outcome.rejected, outcome.replaced, outcome.reapplied) == (None, 2, 2)
    assert engine.particles.poses == pytest.approx(
        np.array([[5.0, 5.2, math.pi / 2], [-1.2, 0.0, -math.pi]]), abs=1e-12)
    # the prediction goes on from it: the next update moves the two particles
    engine.handle_odometry(1.5, 0.5, 0.0, 0.0)
    assert engine.particles.poses == pytest.approx(
        np.array([[5.0, 5.3, math.pi / 2], [-1.3, 0.0, -math.pi]]), abs=1e-12)
    # stamped between two updates: taken as the cloud of the update before (1.3)
    engine.replace_particles(1.35, np.zeros((1, 3)), now=1.5)
    assert engine.particles.poses == pytest.approx(np.array([[0.2, 0.0, 0.0]]), abs=1e-12)
    # stamped at or after the latest update: nothing to re-apply
    assert engine.replace_particles(1.5, np.zeros((1, 3)), now=1.5).reapplied == 0
    assert engine.replace_particles(1.55, np.ones((4, 3)), now=1.5).reapplied == 0
    assert engine.particles.poses.tolist() == [[1.0, 1.0, 1.0]] * 4


def test_motion_below_the_gates_stays_pending():
    engine = MotionPredictor(PredictorConfig(**{**EXACT, 'update_min_d': 0.25}))
    drive_straight(engine, [1.0, 1.1, 1.2, 1.3, 1.4])  # an update at 1.3 (0.3 m)
    assert engine.update_count == 1
    engine.replace_particles(1.3, np.zeros((1, 3)), now=1.4)
    assert engine.particles.poses.tolist() == [[0.0, 0.0, 0.0]]
    engine.handle_odometry(1.5, 0.6, 0.0, 0.0)  # 0.3 m since the update of 1.3
    assert engine.particles.poses == pytest.approx(np.array([[0.3, 0.0, 0.0]]), abs=1e-12)


def test_velocity_grid_steps_are_re_applied():
    engine = MotionPredictor(PredictorConfig(**{**EXACT, 'model': 'velocity',
                                                'update_rate': 10.0}))
    engine.handle_command(1.0, 1.0, 0.0)
    assert engine.advance(1.35).update_stamps == pytest.approx([1.1, 1.2, 1.3])
    assert engine.particles.poses == pytest.approx(np.array([[0.3, 0.0, 0.0]] * 3),
                                                   abs=1e-12)
    outcome = engine.replace_particles(1.1, np.array([[0.0, 0.0, math.pi / 2]]), now=1.35)
    assert outcome.reapplied == 2
    assert engine.particles.poses == pytest.approx(np.array([[0.0, 0.2, math.pi / 2]]),
                                                   abs=1e-12)


def test_future_and_too_old_sets_are_rejected():
    engine = MotionPredictor(PredictorConfig(**EXACT))
    drive_straight(engine, [10.0 + 0.05 * k for k in range(401)])  # 20 s, span 10 s kept
    before = engine.particles.poses.copy()
    late = engine.replace_particles(5.0, np.zeros((2, 3)), now=30.0)
    assert late.rejected == 'particles_in_too_old' and 'before the oldest motion' in late.detail
    future = engine.replace_particles(30.0 + PARTICLES_FUTURE_TOLERANCE * 1.5,
                                      np.zeros((2, 3)), now=30.0)
    assert future.rejected == 'particles_in_future' and 'after the clock' in future.detail
    assert engine.replace_particles(math.nan, np.zeros((2, 3))).rejected == 'non_finite_stamp'
    assert engine.particles.poses.tolist() == before.tolist()
    # within the tolerance, and within the history (the last 10 s: 200 motions after 20.0)
    assert engine.replace_particles(30.0 + PARTICLES_FUTURE_TOLERANCE / 2, np.zeros((2, 3)),
                                    now=30.0).rejected is None
    assert engine.replace_particles(20.0, np.zeros((2, 3)), now=30.0).reapplied == 200


def test_a_redraw_restarts_the_history():
    engine = MotionPredictor(PredictorConfig(**EXACT))
    drive_straight(engine, [1.0, 1.1, 1.2])
    engine.initialize([0.0, 0.0, 0.0], np.zeros((3, 3)))  # initialpose or ~/reset at 1.2
    assert engine.replace_particles(1.1, np.zeros((1, 3)), now=1.2).rejected == \
        'particles_in_too_old'
    assert engine.replace_particles(1.2, np.zeros((1, 3)), now=1.2).replaced == 1


def test_the_count_of_a_set_stays_until_num_particles_changes():
    engine = MotionPredictor(PredictorConfig(**EXACT))
    engine.replace_particles(0.0, np.zeros((7, 3)))
    engine.reconfigure(PredictorConfig(**{**EXACT, 'update_min_d': 0.5}))
    assert len(engine.particles) == 7
    engine.reconfigure(PredictorConfig(**{**EXACT, 'update_min_d': 0.5, 'num_particles': 5}))
    assert len(engine.particles) == 5
    engine.reset()  # re-drawn clouds have num_particles
    assert len(engine.particles) == 5


def test_a_set_anchors_a_cloud_waiting_for_odometry():
    engine = MotionPredictor(PredictorConfig(**{**EXACT, 'initial_pose_from_odom': True}))
    engine.replace_particles(0.0, np.array([[1.0, 2.0, 0.0]]))
    outcome = engine.handle_odometry(1.0, 10.0, 10.0, 0.0)
    assert outcome.reset is None  # not re-drawn at the first odometry pose
    assert engine.particles.poses.tolist() == [[1.0, 2.0, 0.0]]
    engine.handle_odometry(1.1, 10.5, 10.0, 0.0)
    assert engine.particles.poses == pytest.approx(np.array([[1.5, 2.0, 0.0]]), abs=1e-12)


# --- the handler -----------------------------------------------------------------------------

def test_handler_frames_stamps_and_count_logging():
    engine = MotionPredictor(PredictorConfig(**EXACT))
    warnings, infos, published = [], [], []
    clock = [2.0]
    handler = MessageHandler(engine, 'odom', lambda: (clock[0], (int(clock[0]), 0)),
                             published.append, warn=lambda k, d: warnings.append((k, d)),
                             info=infos.append)
    cloud = np.array([[1.0, 1.0, 0.0], [2.0, 2.0, 0.0]])
    handler.particles(encode_pose_array(cloud, 'map', 1, 0))
    assert warnings == [('particles_in_frame', "frame 'map', expected 'odom'")]
    assert len(engine.particles) == 3
    handler.particles(encode_pose_array(cloud, 'odom', 1, 0))
    handler.particles(encode_pose_array(cloud + 1.0, '', 1, 0))  # empty frame: the global one
    assert engine.particles.poses == pytest.approx(cloud + 1.0, abs=1e-15)
    assert infos == ['particles_in: the cloud has 2 particles now (was 3; num_particles '
                     'sizes re-drawn clouds)']  # once per change
    handler.particles(encode_pose_array(cloud, 'odom', 9, 0))
    assert warnings[-1][0] == 'particles_in_future'
    handler.particles(encode_pose_array(cloud[:1], 'odom', 0, 0))  # no stamp: now
    assert warnings[-1] == ('zero_stamp', '') and len(engine.particles) == 1
    handler.particles(b'\x00\x01\x00\x00garbage')
    assert warnings[-1][0] == 'malformed_message'
    assert published == []  # the next update publishes the cloud that continues from a set
    assert (handler.particle_sets, handler.motions_reapplied) == (3, 0)


# --- offline ---------------------------------------------------------------------------------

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
