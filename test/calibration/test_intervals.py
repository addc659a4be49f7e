"""Intervals are cut exactly like the node cuts its updates (gates and the velocity grid)."""

import math

import numpy as np
import pytest

from motion_model_ros import calibration as cal
from motion_model_ros.engine import MotionPredictor, PredictorConfig

from .synthetic import wiggly_odometry


def test_odometry_intervals_match_the_node_gates():
    stamps, poses = wiggly_odometry()
    poses[1500:, :2] += 5.0  # an odometry reset: a jump the node re-anchors on
    predictor = MotionPredictor(PredictorConfig(num_particles=1, random_seed=1))
    updates = []
    for stamp, pose in zip(stamps, poses):
        updates += predictor.handle_odometry(stamp, *pose).update_stamps
    first, last, jumps = cal.odometry_gate_intervals(cal.PoseStream(stamps, poses))
    np.testing.assert_array_equal(stamps[last], updates)
    assert jumps == 1 and np.all(first[1:] >= last[:-1])


def test_velocity_intervals_match_the_node_grid():
    rng = np.random.default_rng(6)
    stamps = 1000.0 + np.cumsum(rng.uniform(0.02, 0.3, 300))
    commands = np.column_stack([rng.uniform(0, 0.5, 300), rng.uniform(-1, 1, 300)])
    commands[100:120] = 0.0
    stamps[200:] += 2.0  # a gap longer than the command timeout
    # commands only: the cloud starts at initial_pose at once instead of waiting for odometry
    predictor = MotionPredictor(PredictorConfig(model='velocity', num_particles=1,
                                                random_seed=1, initial_pose_from_odom=False))
    updates = []
    for stamp, (v, omega) in zip(stamps, commands):
        updates += predictor.handle_command(stamp, v, omega).update_stamps
    updates += predictor.advance(stamps[-1] + 1.0).update_stamps
    grid = cal.velocity_grid_intervals(cal.VelocityStream(stamps, commands))
    # the node's first update covers the partial interval from the first command to the
    # first grid time, which the calibration leaves out (it is shorter than the period)
    assert updates[0] == pytest.approx(math.floor(stamps[0] * 10) / 10 + 0.1)
    np.testing.assert_allclose(grid.end[grid.moving], updates[1:], atol=1e-9)
