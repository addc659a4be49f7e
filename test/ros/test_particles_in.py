"""particles_in in the ROS layer, without DDS: reading a serialised set, and the handler."""

import math

import numpy as np
from pose_arrays import pose_array_bytes
import pytest

from motion_model_ros.core.alphas import OdometryAlphas, VelocityAlphas
from motion_model_ros.engine import MotionPredictor, PredictorConfig
from motion_model_ros.ros.cdr import encode_pose_array
from motion_model_ros.ros.handling import MessageHandler
from motion_model_ros.ros.particles_in import InvalidParticles, particles_event

EXACT = dict(odometry_alphas=OdometryAlphas(0.0, 0.0, 0.0, 0.0),
             velocity_alphas=VelocityAlphas(0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
             update_min_d=0.0, update_min_a=0.0, initial_pose_from_odom=False,
             initial_cov=(0.0, 0.0, 0.0), num_particles=3, random_seed=1)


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
