"""
Statistical parity with the C++ re-creation of Nav2's loops (benchmarks/amcl_like_loop.cpp).

Both sides move the same N = 1e5 start particles (random positions, headings all around the
circle) by one odometry update with the same alphas; the C++ loop draws with the pf
library's polar Box-Muller generator on drand48, we with numpy. Compared per particle, in the
particle's own start frame: the displacement forward and left, and the wrapped turn; and
in the world frame x and y (the mixture over headings).

Each motion is tested at the level P_MIN = 1e-3, split over its checks (Bonferroni), half
to each kind:

* two-sample Kolmogorov-Smirnov on each of the 5 projections (scipy.stats.ks_2samp,
  exact p-values under the null), p >= P_MIN / 2 / 5 each;
* the means and the covariance's upper triangle of (forward, left, turn), 9 numbers: the
  difference of the two clouds' estimates against Z standard errors, estimated from both
  samples (variance of a mean s^2 / n; of a covariance entry var((a - a_bar)(b - b_bar)) / n,
  which holds for any distribution with finite fourth moments), Z the two-sided normal
  quantile of P_MIN / 2 / 9 (3.45).

The seeds are fixed, so the outcome is reproducible; ``test_parity_has_power`` shows the same
checks reject the ROS 1 numbering of the alphas (alpha1 and alpha4 swapped).
"""

import importlib.util
import math
import os
import subprocess

import numpy as np
import pytest
from scipy import stats

from motion_model_ros.core.alphas import OmniAlphas
from motion_model_ros.core.odometry_model import sample_motion_model_odometry
from motion_model_ros.core.omni_model import sample_motion_model_omni

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
P_MIN = 1e-3
KS_CHECKS = 5
MOMENT_CHECKS = 3 + 6  # means of (forward, left, turn) and the covariance's upper triangle
# Bonferroni: half the level to the KS tests, half to the moments
P_KS = P_MIN / 2 / KS_CHECKS
Z_MOMENT = stats.norm.isf(P_MIN / 2 / MOMENT_CHECKS / 2)
N = 100_000
ALPHAS = (0.05, 0.02, 0.03, 0.01, 0.04)

MOTIONS = {  # (odom_prev, odom_now)
    'forward': ((0.0, 0.0, 0.0), (0.5, 0.05, 0.1)),
    'sideways': ((1.0, 2.0, 0.5), (1.0 + 0.6 * math.cos(2.1), 2.0 + 0.6 * math.sin(2.1), 0.4)),
    'backwards turning': ((0.0, 0.0, 3.0), (0.4, -0.1, -2.8)),
    'rotate in place': ((0.2, 0.3, -1.0), (0.2, 0.3, 0.2)),
}


def _load_cpp_baseline():
    path = os.path.join(REPO, 'benchmarks', 'cpp_baseline.py')
    spec = importlib.util.spec_from_file_location('cpp_baseline', path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


cpp_baseline = _load_cpp_baseline()


@pytest.fixture(scope='module')
def cpp_loop(tmp_path_factory):
    """Compile the C++ loops (g++ is part of the build environment: a missing one fails)."""
    binary = cpp_baseline.build(str(tmp_path_factory.mktemp('cpp_loop')))
    assert binary is not None, 'g++ not found: the parity tests need the C++ baseline'
    return binary


def start_particles(seed=1):
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(-3.0, 3.0, (N, 2)), rng.uniform(-math.pi, math.pi, N)])


def wrap(angle):
    return (np.asarray(angle) + math.pi) % (2.0 * math.pi) - math.pi


def projections(cloud, start):
    """Forward, left and turn in each particle's start frame; then world x and y."""
    d = cloud[:, :2] - start[:, :2]
    cos_theta, sin_theta = np.cos(start[:, 2]), np.sin(start[:, 2])
    return (d[:, 0] * cos_theta + d[:, 1] * sin_theta, d[:, 1] * cos_theta - d[:, 0] * sin_theta,
            wrap(cloud[:, 2] - start[:, 2]), cloud[:, 0], cloud[:, 1])


def parity_failures(ours, theirs, start):
    """Return the list of failed checks (empty: the clouds agree at the level P_MIN)."""
    failures = []
    ours_p, theirs_p = projections(ours, start), projections(theirs, start)
    names = ('forward', 'left', 'turn', 'x', 'y')
    for name, a, b in zip(names, ours_p, theirs_p):
        p_value = stats.ks_2samp(a, b).pvalue
        if p_value < P_KS:
            failures.append(f'KS {name}: p = {p_value:.3g} < {P_KS:.3g}')
    local_ours, local_theirs = np.stack(ours_p[:3]), np.stack(theirs_p[:3])
    for k, name in enumerate(names[:3]):
        a, b = local_ours[k], local_theirs[k]
        error = math.sqrt((np.var(a) + np.var(b)) / N)
        if abs(a.mean() - b.mean()) > Z_MOMENT * error + 1e-15:
            failures.append(f'mean {name}: {a.mean():.6g} vs {b.mean():.6g}, '
                            f'{abs(a.mean() - b.mean()) / error:.2f} standard errors')
    centred_ours = local_ours - local_ours.mean(axis=1, keepdims=True)
    centred_theirs = local_theirs - local_theirs.mean(axis=1, keepdims=True)
    for i in range(3):
        for j in range(i, 3):
            a, b = centred_ours[i] * centred_ours[j], centred_theirs[i] * centred_theirs[j]
            error = math.sqrt((np.var(a) + np.var(b)) / N)
            if abs(a.mean() - b.mean()) > Z_MOMENT * error + 1e-15:
                failures.append(f'cov {names[i]},{names[j]}: {a.mean():.6g} vs {b.mean():.6g},'
                                f' {abs(a.mean() - b.mean()) / error:.2f} standard errors')
    return failures


@pytest.mark.parametrize('motion', sorted(MOTIONS))
def test_omni_sampler_matches_nav2_loop(cpp_loop, motion):
    odom_prev, odom_now = MOTIONS[motion]
    start = start_particles()
    theirs = cpp_baseline.sample(cpp_loop, 'omni', start, odom_prev, odom_now, ALPHAS, seed=7)
    ours = sample_motion_model_omni((odom_prev, odom_now), start, ALPHAS,
                                    np.random.default_rng(11))
    assert parity_failures(ours, theirs, start) == []


def test_odometry_sampler_matches_the_amcl_loop(cpp_loop):
    """The same checks for the differential model against the AMCL-like loop."""
    odom_prev, odom_now = (0.0, 0.0, 0.3), (0.4, 0.3, 0.9)
    start = start_particles(2)
    alphas = ALPHAS[:4]
    theirs = cpp_baseline.sample(cpp_loop, 'odometry', start, odom_prev, odom_now, alphas,
                                 seed=8)
    ours = sample_motion_model_odometry((odom_prev, odom_now), start, alphas,
                                        np.random.default_rng(12))
    assert parity_failures(ours, theirs, start) == []


def test_parity_has_power(cpp_loop):
    """The ROS 1 numbering (alpha1 and alpha4 swapped) fails the same checks."""
    odom_prev, odom_now = MOTIONS['backwards turning']
    start = start_particles()
    theirs = cpp_baseline.sample(cpp_loop, 'omni', start, odom_prev, odom_now, ALPHAS, seed=7)
    swapped = sample_motion_model_omni((odom_prev, odom_now), start,
                                       OmniAlphas.from_ros1(ALPHAS), np.random.default_rng(11))
    assert parity_failures(swapped, theirs, start)


def test_cpp_sample_mode_rejects_bad_arguments(cpp_loop):
    with pytest.raises(subprocess.CalledProcessError):
        cpp_baseline.sample(cpp_loop, 'omni', start_particles()[:10], (0, 0, 0), (1, 0, 0),
                            ALPHAS[:4], seed=1)
