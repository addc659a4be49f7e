"""The omni model's alphas (Nav2's five, or six with a strafe alpha) from reference motion."""

import math

import numpy as np
import pytest

from motion_model_ros import calibration as cal
from motion_model_ros.core.omni_model import sample_motion_model_omni

from .synthetic import random_poses, Z4

OMNI_SETTINGS = [(0.05, 0.01, 0.02, 0.01, 0.04), (0.2, 0.002, 0.005, 0.05, 0.01)]


def omni_intervals(n, alphas, distribution, rng, turn_fraction=0.3):
    """Odometry steps in every direction (a holonomic base), turns in place, sampled truth."""
    prev = random_poses(rng, n)
    trans = rng.uniform(0.05, 0.5, n)
    turn = rng.random(n) < turn_fraction
    trans[turn] = 0.0
    bearing = prev[:, 2] + rng.uniform(-math.pi, math.pi, n)
    rot = np.where(turn, rng.uniform(-1.0, 1.0, n), rng.normal(0.0, 0.3, n))
    now = np.column_stack([prev[:, 0] + trans * np.cos(bearing),
                           prev[:, 1] + trans * np.sin(bearing), prev[:, 2] + rot])
    u = np.stack([prev, now], axis=1)
    x_prev = random_poses(rng, n)
    return u, x_prev, sample_motion_model_omni(u, x_prev, alphas, rng, distribution)


@pytest.mark.parametrize('alphas', OMNI_SETTINGS + [OMNI_SETTINGS[0] + (0.003,)])
@pytest.mark.parametrize('distribution', ['normal', 'triangular'])
def test_fit_recovers_the_omni_alphas(alphas, distribution):
    """Within 4 reported standard errors (of log alpha), at n = 3000 intervals."""
    u, x_prev, x_t = omni_intervals(3000, alphas, distribution, np.random.default_rng(21))
    fit = cal.fit_omni_alphas(u, x_prev, x_t, distribution,
                              separate_strafe_alpha=len(alphas) == 6)
    assert fit.converged and not np.any(fit.at_bound)
    z = (np.log(fit.alphas) - np.log(alphas)) / fit.standard_errors()
    assert np.all(np.abs(z) < Z4), (fit.alphas, z)
    assert fit.alphas_object().as_tuple() == pytest.approx(tuple(fit.alphas))


def test_the_ros1_numbering_fits_worse():
    """The same data under alpha1 and alpha4 exchanged: a clearly lower likelihood."""
    alphas = OMNI_SETTINGS[1]
    u, x_prev, x_t = omni_intervals(2000, alphas, 'normal', np.random.default_rng(22))
    problem = cal.omni_problem(u, x_prev, x_t)
    truth = cal.interval_log_likelihood(problem, alphas).sum()
    swapped = (alphas[3], alphas[1], alphas[2], alphas[0], alphas[4])
    assert cal.interval_log_likelihood(problem, swapped).sum() < truth - 100.0
