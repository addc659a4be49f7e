"""The update gates, one definition: whole-stream cuts equal what the predictor does."""

import math

import numpy as np
import pytest

from motion_model_ros.engine import (command_pieces, MotionPredictor, odometry_gate_intervals,
                                     PredictorConfig, velocity_grid_intervals)
from motion_model_ros.engine.gates import merge_repeats


def _odometry_stream(seed, n=600):
    """Return the poses of a robot wandering at 50 Hz, with two odometry resets (5 m jumps)."""
    rng = np.random.default_rng(seed)
    steps = np.column_stack([rng.normal(0.01, 0.01, n), rng.normal(0.0, 0.01, n),
                             rng.normal(0.0, 0.02, n)])
    steps[[150, 400], :2] += 5.0
    poses = np.cumsum(steps, axis=0)
    poses[:, 2] = (poses[:, 2] + math.pi) % (2 * math.pi) - math.pi
    return poses


@pytest.mark.parametrize('seed', [0, 1, 2])
def test_odometry_gate_intervals_are_the_predictors_updates(seed):
    poses = _odometry_stream(seed)
    config = PredictorConfig(update_min_d=0.1, update_min_a=0.15, num_particles=4,
                             random_seed=1, prefetch_noise=False)
    engine = MotionPredictor(config)
    updated = []
    for index, (x, y, yaw) in enumerate(poses):
        if engine.handle_odometry(0.02 * index, x, y, yaw).updated:
            updated.append(index)
    engine.close()
    starts, ends, jumps = odometry_gate_intervals(poses, 0.1, 0.15)
    assert jumps == 2
    assert ends.tolist() == updated
    assert len(updated) > 20  # the gate fired often enough to mean something
    assert np.all(starts < ends)


@pytest.mark.parametrize('repeats', [1, 7])
def test_velocity_grid_pieces_are_the_predictors(repeats):
    """Every interval's pieces, repeated commands (``repeats`` copies 10 ms apart) merged."""
    rng = np.random.default_rng(5)
    stamps = np.cumsum(rng.uniform(0.02 * repeats, 0.3, 60)) + 100.0
    commands = np.column_stack([rng.choice([0.0, 0.3, -0.2], 60), rng.normal(0.0, 0.5, 60)])
    stamps = (stamps[:, None] + 0.01 * np.arange(repeats)[None, :]).ravel()
    commands = np.repeat(commands, repeats, axis=0)
    grid = velocity_grid_intervals(stamps, commands, update_rate=10.0, cmd_vel_timeout=0.25)
    history = [(float(s), float(v), float(w)) for s, (v, w) in zip(stamps, commands)]
    assert grid.start.size > 80  # 96 grid periods: enough to cover every kind of piece
    merged = 0
    for k in range(grid.start.size):
        raw = [(c, dt) for c, dt in command_pieces(history, grid.start[k], grid.end[k], 0.25)
               if dt > 1e-6]
        pieces = merge_repeats(raw)
        merged += len(raw) - len(pieces)
        expected = sorted((round(dt, 9), v, w) for (v, w), dt in pieces)
        got = sorted((round(dt, 9), v, w) for dt, (v, w) in
                     zip(grid.piece_durations[k].tolist(), grid.piece_controls[k].tolist())
                     if dt > 0.0)
        assert got == expected, k
    assert np.all(grid.moving == (grid.piece_durations.sum(axis=1) > 0))
    assert (merged > 100) == (repeats > 1)  # repeated commands were merged, distinct ones not


def test_velocity_grid_rejects_a_bad_rate():
    with pytest.raises(ValueError, match='update_rate must be > 0'):
        velocity_grid_intervals([0.0], [[1.0, 0.0]], update_rate=0.0)
