"""
The engine takes particle sets from a measurement step: the motion history, re-application.

With zero alphas the motion models are deterministic, so positions after a set came back late
(its motion since re-applied) are checked exactly.
"""

import math

import numpy as np
import pytest

from motion_model_ros.core.alphas import OdometryAlphas, VelocityAlphas
from motion_model_ros.engine import (MotionPredictor, PARTICLES_FUTURE_TOLERANCE,
                                     PredictorConfig)
from motion_model_ros.engine.history import AppliedMotion, MotionHistory

EXACT = dict(odometry_alphas=OdometryAlphas(0.0, 0.0, 0.0, 0.0),
             velocity_alphas=VelocityAlphas(0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
             update_min_d=0.0, update_min_a=0.0, initial_pose_from_odom=False,
             initial_cov=(0.0, 0.0, 0.0), num_particles=3, random_seed=1)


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
