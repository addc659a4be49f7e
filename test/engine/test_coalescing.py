"""
Coalescing a backlog: one update from several queued inputs loses no motion.

Odometry is cumulative (the model reads two poses), so ``handle_odometry(update=False)`` on all
but the newest message and one update gives the motion of the one-by-one updates; velocity
commands are piecewise-constant controls, so repeated commands in a grid interval are one arc.
Zero noise makes the motion deterministic: the values are exact (up to float rounding of the
composed rigid motions, 1e-9).
"""

import math

import numpy as np

from motion_model_ros.core.alphas import OdometryAlphas, VelocityAlphas
from motion_model_ros.engine import MotionPredictor, PredictorConfig

ATOL = 1e-9


def _config(**overrides):
    base = dict(odometry_alphas=OdometryAlphas(0.0, 0.0, 0.0, 0.0),
                velocity_alphas=VelocityAlphas(0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
                update_min_d=0.0, update_min_a=0.0, num_particles=50, random_seed=4,
                initial_cov=(0.0, 0.0, 0.0), prefetch_noise=False)
    base.update(overrides)
    return PredictorConfig(**base)


def _path(count, start=(1.0, -2.0, 0.3)):
    """Odometry poses along a curve: 5 cm and 0.04 rad a step (stamps 0.1 s apart)."""
    x, y, yaw = start
    poses = []
    for k in range(count):
        poses.append((0.1 * k, x, y, yaw))
        x, y, yaw = x + 0.05 * math.cos(yaw), y + 0.05 * math.sin(yaw), yaw + 0.04
    return poses


def _one_by_one(config, poses):
    engine = MotionPredictor(config)
    for pose in poses:
        engine.handle_odometry(*pose)
    return engine


def _coalesced(config, poses):
    """Feed the first message alone (it anchors the cloud), then the rest as one backlog."""
    engine = MotionPredictor(config)
    engine.handle_odometry(*poses[0])
    outcomes = [engine.handle_odometry(*pose, update=False) for pose in poses[1:-1]]
    outcomes.append(engine.handle_odometry(*poses[-1]))
    engine.outcomes = outcomes
    return engine


def test_coalesced_odometry_ends_where_the_one_by_one_updates_end():
    poses = _path(12)
    config = _config()
    single, merged = _one_by_one(config, poses), _coalesced(config, poses)
    assert single.update_count == 11 and merged.update_count == 1
    assert [o.updated for o in merged.outcomes] == [False] * 10 + [True]
    np.testing.assert_allclose(merged.particles.poses, single.particles.poses, rtol=0,
                               atol=ATOL)
    # zero initial spread: every particle is the odometry's end pose
    np.testing.assert_allclose(merged.particles.poses - poses[-1][1:], 0.0, atol=ATOL)
    assert merged.last_update_stamp == poses[-1][0]


def test_a_backlog_with_an_odometry_jump_keeps_the_motion_before_it():
    # steps 0..4, then the odometry resets (jumps 5 m) and goes on from there: one-by-one
    # updates apply the motion up to the jump, re-anchor, and apply the motion after it
    before = _path(5)
    after = [(0.5 + t, x + 5.0, y, yaw) for t, x, y, yaw in _path(4, start=(0.0, 0.0, 1.0))]
    poses = before + after
    config = _config()
    single, merged = _one_by_one(config, poses), _coalesced(config, poses)
    np.testing.assert_allclose(merged.particles.poses, single.particles.poses, rtol=0,
                               atol=ATOL)
    moved_before = np.subtract(before[-1][1:], before[0][1:])
    assert np.linalg.norm(moved_before[:2]) > 0.1  # that motion was kept, not dropped
    assert merged.update_count == 2  # up to the jump, and after it
    jump = merged.outcomes[len(before) - 1]
    assert jump.reset == 'odometry_jump' and jump.update_stamps == [before[-1][0]]


def test_flush_applies_the_update_a_rejected_last_message_left_waiting():
    poses = _path(6)
    config = _config()
    engine = MotionPredictor(config)
    engine.handle_odometry(*poses[0])
    for pose in poses[1:]:
        engine.handle_odometry(*pose, update=False)
    rejected = engine.handle_odometry(poses[-1][0] + 0.1, math.nan, 0.0, 0.0)
    assert rejected.rejected == 'non_finite_odometry_pose' and not rejected.updated
    flushed = engine.flush_odometry()
    assert flushed.update_stamps == [poses[-1][0]]
    np.testing.assert_allclose(engine.particles.poses,
                               _one_by_one(config, poses).particles.poses, rtol=0, atol=ATOL)
    assert not engine.flush_odometry().updated  # nothing waits any more


def _arc(pose, v, omega, dt):
    x, y, theta = pose
    return (x - v / omega * math.sin(theta) + v / omega * math.sin(theta + omega * dt),
            y + v / omega * math.cos(theta) - v / omega * math.cos(theta + omega * dt),
            theta + omega * dt)


def test_a_1khz_command_burst_is_one_sampler_call_per_grid_interval_and_the_exact_arc():
    config = _config(model='velocity', update_rate=10.0, cmd_vel_timeout=0.5,
                     initial_pose_from_odom=False, initial_pose=(0.5, 0.25, -0.2))
    engine = MotionPredictor(config)
    calls = []
    sample = engine._sample_velocity
    engine._sample_velocity = lambda control, dt: (calls.append((control, dt)),
                                                   sample(control, dt))
    v, omega = 0.6, 0.3
    for k in range(1000):  # one second of commands at 1 kHz, from t = 2.0 s
        engine.handle_command(2.0 + k / 1000, v, omega)
    engine.advance(3.0)
    # grid times 2.1 ... 3.0: one arc each (the repeats are one piece), none dropped
    assert len(calls) == 10
    assert math.isclose(sum(dt for _, dt in calls), 1.0, rel_tol=1e-12)
    expected = _arc((0.5, 0.25, -0.2), v, omega, 1.0)
    np.testing.assert_allclose(engine.particles.poses - expected, 0.0, atol=ATOL)


def test_changing_commands_are_applied_in_order_each_over_its_span():
    config = _config(model='velocity', update_rate=10.0, cmd_vel_timeout=0.5,
                     initial_pose_from_odom=False, initial_pose=(0.0, 0.0, 0.0))
    engine = MotionPredictor(config)
    commands = [(2.0 + k / 1000, 0.5 if k < 550 else 0.2, 0.4 if k < 550 else -0.3)
                for k in range(1000)]
    for command in commands:
        engine.handle_command(*command)
    engine.advance(3.0)
    expected = _arc(_arc((0.0, 0.0, 0.0), 0.5, 0.4, 0.55), 0.2, -0.3, 0.45)
    np.testing.assert_allclose(engine.particles.poses - expected, 0.0, atol=ATOL)
