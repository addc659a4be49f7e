"""The fit's problem: its log-likelihood is the core's density (with the reversed preimage)."""

import numpy as np

from motion_model_ros import calibration as cal
from motion_model_ros.core.odometry_model import log_motion_model_odometry
from motion_model_ros.core.velocity_model import log_motion_model_velocity

from .synthetic import odometry_intervals, velocity_intervals, VELOCITY_SETTINGS, ODOMETRY_SETTINGS


def test_odometry_likelihood_is_the_core_density_and_adds_the_reversed_preimage():
    rng = np.random.default_rng(1)
    alphas = ODOMETRY_SETTINGS[0]
    for distribution in ('normal', 'triangular'):
        u, x_prev, x_t = odometry_intervals(4000, alphas, distribution, rng)
        problem = cal.odometry_problem(u, x_prev, x_t)
        ours = cal.interval_log_likelihood(problem, alphas, distribution)
        core = log_motion_model_odometry(x_t, u, x_prev, alphas, distribution,
                                         variance_from='control', min_translation=0.01)
        control_trans = np.hypot(*(u[:, 1, :2] - u[:, 0, :2]).T)
        reference_trans = np.hypot(*(x_t[:, :2] - x_prev[:, :2]).T)
        # driving: the reversed preimage is pi away in rot1 and rot2, and the core's density is
        # the sampler's (once the truth moved more than min_translation: below it the core
        # takes rot1_hat = 0, the sampler does not)
        driving = (control_trans > 0.05) & (reference_trans > 0.01)
        assert np.count_nonzero(driving) > 2000
        same = np.isclose(ours[driving], core[driving], rtol=1e-9, atol=1e-9)
        assert np.mean(same) > 0.995  # a rare draw reverses even when driving
        # turning in place, the sampler's trans_hat < 0 half the time: both the calibration's
        # likelihood and the core's exact density ('control') add the reversed preimage
        turning = control_trans < 0.01
        assert np.all(np.isfinite(ours)) and np.min(ours[turning]) > -50.0
        np.testing.assert_allclose(core[turning], ours[turning], rtol=1e-9, atol=1e-9)


def test_velocity_likelihood_is_the_core_density():
    rng = np.random.default_rng(2)
    alphas = VELOCITY_SETTINGS[0]
    for distribution in ('normal', 'triangular'):
        u, x_prev, x_t = velocity_intervals(3000, alphas, distribution, rng)
        problem = cal.velocity_problem(u, 0.1, x_prev, x_t)
        np.testing.assert_allclose(cal.interval_log_likelihood(problem, alphas, distribution),
                                   log_motion_model_velocity(x_t, u, x_prev, 0.1, alphas,
                                                             distribution), atol=1e-9)
