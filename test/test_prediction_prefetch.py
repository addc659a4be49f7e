"""The engine's noise prefetch thread never changes a result, only when the work is done."""

import dataclasses

import numpy as np
import pytest

from motion_model_ros.prediction import MotionPredictor, PredictorConfig


def _drive(predictor: MotionPredictor, reconfigure_at: int = -1) -> list:
    clouds = []
    for k in range(60):
        if k == reconfigure_at:  # a new count and distribution: the prefetched block is dropped
            predictor.reconfigure(dataclasses.replace(
                predictor.config, num_particles=3000, distribution='triangular'))
        t = 0.05 * k
        outcome = predictor.handle_odometry(t, 0.1 * k, 0.02 * k, 0.03 * k, 2.0, 0.6)
        predictor.handle_command(t, 0.5, 0.3)
        if outcome.updated or predictor.config.model == 'velocity':
            clouds.append(predictor.particles.poses.copy())
    predictor.close()
    return clouds


@pytest.mark.parametrize('model', ['odometry', 'velocity'])
@pytest.mark.parametrize('reconfigure_at', [-1, 30])
def test_prefetched_noise_gives_the_same_clouds(model, reconfigure_at):
    base = PredictorConfig(model=model, num_particles=20000, random_seed=5,
                           update_min_d=0.05)
    inline = _drive(MotionPredictor(dataclasses.replace(base, prefetch_noise=False)),
                    reconfigure_at)
    ahead_engine = MotionPredictor(dataclasses.replace(base, prefetch_noise=True))
    ahead = _drive(ahead_engine, reconfigure_at)
    assert len(inline) == len(ahead) > 5
    for a, b in zip(inline, ahead):
        np.testing.assert_array_equal(a, b)
    assert ahead_engine._noise.hits > 5  # the prefetch was really used


def test_fast_trig_changes_steps_by_less_than_a_micrometre_per_metre():
    base = PredictorConfig(num_particles=10000, random_seed=2, update_min_d=0.05)
    exact = _drive(MotionPredictor(base))
    fast = _drive(MotionPredictor(dataclasses.replace(base, fast_trig=True)))
    path = 0.1 * np.hypot(1.0, 0.2) * 60  # metres driven
    # the step error is below 1e-6 of the step length (float32 rounding of heading and
    # product), so after the whole path the positions differ by less than 1e-6 * path
    assert np.max(np.abs(exact[-1][:, :2] - fast[-1][:, :2])) < 1e-6 * path
