"""The pipeline drops and counts what it cannot fit."""

import numpy as np

from motion_model_ros import calibration as cal
from motion_model_ros.core.velocity_model import sample_motion_model_velocity

from .synthetic import VELOCITY_SETTINGS


def test_near_standstill_velocity_intervals_are_dropped_and_counted():
    """Sub-mm jitter on tiny motions gives log-densities near -1e6; they must not be fitted."""
    rng = np.random.default_rng(9)
    alphas = VELOCITY_SETTINGS[0]
    dt, n = 0.1, 3000
    commands = np.column_stack([rng.uniform(0.1, 0.6, n), rng.uniform(-0.8, 0.8, n)])
    creeping = np.zeros(n, bool)
    creeping[1000:1300] = True  # a creeping command: almost no motion
    commands[creeping] = [1e-4, 0.0]
    commands[2000:2200] = 0.0  # standing still: the node applies no update
    stamps = 50.0 + np.arange(n) * dt
    poses = np.zeros((n + 1, 3))
    for k in range(n):
        poses[k + 1] = sample_motion_model_velocity(commands[k], poses[k:k + 1], dt, alphas,
                                                    rng)[0]
    jittered = poses.copy()
    jittered[:, :2] += 3e-4 * rng.standard_normal((n + 1, 2))
    reference = cal.PoseStream(np.append(stamps, stamps[-1] + dt), jittered)
    settings = cal.CalibrationSettings(folds=2, reference_correction='off')
    result = cal.calibrate_velocity(cal.VelocityStream(stamps, commands), reference, settings)
    assert result.dropped['standing_still'] >= 195
    assert result.dropped['ill_conditioned'] >= 290
    assert 0.1e-3 < result.reference_jitter < 0.6e-3
    assert result.fit.model_log_likelihood / result.fit.n_intervals > -100.0
    floored = cal.calibrate_velocity(cal.VelocityStream(stamps, commands), reference,
                                     cal.CalibrationSettings(folds=2, ill_conditioned='floor',
                                                             reference_correction='off'))
    assert 'ill_conditioned' not in floored.dropped
    assert floored.notes['ill_conditioned'] >= 290
    assert np.count_nonzero(floored.fit.outliers) >= 250  # floored by the outlier component
