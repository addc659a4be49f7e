"""The engine draws the Student-t the parameters select: the core's sampler, seed for seed."""

import dataclasses
import math

import numpy as np
from scipy import stats

from motion_model_ros import params
from motion_model_ros.core.noise import student_t
from motion_model_ros.core.odometry_model import odometry_deltas, odometry_variances
from motion_model_ros.engine import MotionPredictor


def test_parameters_select_the_student_t_and_the_engine_draws_it():
    dof, n = 4.0, 20000
    alphas = (0.02, 0.01, 0.01, 0.02)
    config = params.config_from_parameters({
        'model': 'odometry', 'num_particles': n, 'random_seed': 3,
        'noise.distribution': 'student_t', 'noise.student_t_dof': dof,
        **{f'odometry.alpha{i + 1}': a for i, a in enumerate(alphas)}})
    assert config.distribution == student_t(dof)
    for prefetch in (False, True):  # the prefetched noise is the same t
        engine = MotionPredictor(dataclasses.replace(config, prefetch_noise=prefetch))
        engine.handle_odometry(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        before = engine.particles.poses.copy()
        outcome = engine.handle_odometry(1.0, 0.4, 0.1, 0.2, 0.4, 0.2)
        assert outcome.updated
        after = engine.particles.poses.copy()
        engine.close()
        control = odometry_deltas(np.zeros(3), np.array([0.4, 0.1, 0.2]))
        hypothesis = odometry_deltas(before, after, 0.0)
        variances = odometry_variances(*control, alphas)
        q = sum(np.square(c - h) / v for c, h, v in zip(control, hypothesis, variances))
        # a shared-mixing t: q dof / (3 (dof - 2)) is F(3, dof) (a normal gives chi2(3) / 3)
        f = q * dof / (3.0 * (dof - 2.0))
        assert stats.kstest(f, stats.f(3, dof).cdf).pvalue > 1e-3
        assert stats.kstest(q, stats.chi2(3).cdf).pvalue < 1e-6
        assert math.isfinite(float(np.max(q)))
