"""
Synthetic recordings for the calibration's tests, drawn from the package's own samplers.

Known alphas and known systematic errors, so that a fit must recover them.
"""

import math

import numpy as np

from motion_model_ros import calibration as cal
from motion_model_ros.core.odometry_model import sample_motion_model_odometry
from motion_model_ros.core.velocity_model import sample_motion_model_velocity


ODOMETRY_SETTINGS = [(0.05, 0.01, 0.02, 0.005), (0.2, 0.001, 0.005, 0.05)]


VELOCITY_SETTINGS = [(0.05, 0.01, 0.02, 0.1, 0.01, 0.02), (0.01, 0.05, 0.1, 0.02, 0.05, 0.005)]


Z4 = 4.0  # a 4-sigma deviation has probability 6e-5 per alpha: no flaky failures


def random_poses(rng, n):
    return np.column_stack([rng.uniform(-5, 5, n), rng.uniform(-5, 5, n),
                            rng.uniform(-math.pi, math.pi, n)])


def odometry_intervals(n, alphas, distribution, rng, turn_fraction=0.3):
    """Odometry controls (driving, reversing, turning in place) and sampled true motions."""
    prev = random_poses(rng, n)
    trans = rng.uniform(0.05, 0.5, n)
    turn = rng.random(n) < turn_fraction
    trans[turn] = rng.uniform(0.0, 0.005, np.count_nonzero(turn))
    rot1 = np.where(turn, 0.0, rng.normal(0.0, 0.2, n))
    rot1 = np.where(~turn & (rng.random(n) < 0.1), rot1 + math.pi, rot1)  # reversing
    rot2 = np.where(turn, rng.uniform(-1.0, 1.0, n), rng.normal(0.0, 0.2, n))
    heading = prev[:, 2] + rot1
    now = np.column_stack([prev[:, 0] + trans * np.cos(heading),
                           prev[:, 1] + trans * np.sin(heading), heading + rot2])
    u = np.stack([prev, now], axis=1)
    x_prev = random_poses(rng, n)
    x_t = sample_motion_model_odometry(u, x_prev, alphas, rng, distribution)
    return u, x_prev, x_t


def velocity_intervals(n, alphas, distribution, rng, dt=0.1, turn_fraction=0.2):
    v = rng.uniform(-0.2, 0.8, n)
    omega = rng.uniform(-1.0, 1.0, n)
    v[rng.random(n) < turn_fraction] = 0.0
    u = np.column_stack([v, omega])
    x_prev = random_poses(rng, n)
    x_t = sample_motion_model_velocity(u, x_prev, dt, alphas, rng, distribution)
    return u, x_prev, x_t


def problem_for(model, n, alphas, distribution, seed):
    rng = np.random.default_rng(seed)
    if model == 'odometry':
        return cal.odometry_problem(*odometry_intervals(n, alphas, distribution, rng))
    u, x_prev, x_t = velocity_intervals(n, alphas, distribution, rng)
    return cal.velocity_problem(u, 0.1, x_prev, x_t)


def wiggly_odometry(n=3000, rate=50.0, seed=5):
    rng = np.random.default_rng(seed)
    t = np.arange(n) / rate
    v = 0.3 * (np.sin(0.3 * t) > -0.3) * (1 + 0.2 * rng.standard_normal(n))
    omega = 0.8 * np.sin(0.11 * t) + 0.1 * rng.standard_normal(n)
    poses = np.zeros((n, 3))
    for k in range(1, n):
        th = poses[k - 1, 2] + 0.5 * omega[k] / rate
        poses[k] = poses[k - 1] + [v[k] / rate * math.cos(th), v[k] / rate * math.sin(th),
                                   omega[k] / rate]
    return t + 1000.0, poses


def biased_recording(seed=8, scale=1.03, rotation_scale=0.98, heading_offset=0.04,
                     lever_arm=(0.05, -0.02), jitter=2e-4, rate=20.0):
    """
    Simulate odometry and a biased reference: drives, arcs, turns in place and pauses.

    The true motion is ``scale`` x the odometry's translation and ``rotation_scale`` x its
    rotation; the reference sees a point at ``lever_arm`` (m) with a heading offset (rad) and
    position jitter (m).
    """
    rng = np.random.default_rng(seed)
    segments = []
    for _ in range(60):
        kind = rng.integers(4)
        duration = rng.uniform(2.0, 6.0)
        if kind == 0:
            segments.append((duration, rng.uniform(0.2, 0.5), 0.0))
        elif kind == 1:
            segments.append((duration, rng.uniform(0.2, 0.4), rng.uniform(-0.8, 0.8)))
        elif kind == 2:
            segments.append((duration, 0.0, rng.choice([-1, 1]) * rng.uniform(0.5, 1.0)))
        else:
            segments.append((1.0, 0.0, 0.0))
    v = np.concatenate([np.full(int(d * rate), s) for d, s, _ in segments])
    w = np.concatenate([np.full(int(d * rate), o) for d, _, o in segments])
    n = v.size
    ds = v / rate * (1 + 0.01 * rng.standard_normal(n))
    dth = w / rate + 0.002 * rng.standard_normal(n) * (np.abs(w) + 0.1 * np.abs(v) > 0)
    truth = np.zeros((n + 1, 3))
    odom = np.zeros((n + 1, 3))
    for k in range(n):
        for poses, d, a in ((truth, ds[k] * scale, dth[k] * rotation_scale),
                            (odom, ds[k], dth[k])):
            mid = poses[k, 2] + 0.5 * a
            poses[k + 1] = poses[k] + [d * math.cos(mid), d * math.sin(mid), a]
    c, s = np.cos(truth[:, 2]), np.sin(truth[:, 2])
    reference = np.column_stack([truth[:, 0] + c * lever_arm[0] - s * lever_arm[1],
                                 truth[:, 1] + s * lever_arm[0] + c * lever_arm[1],
                                 truth[:, 2] + heading_offset])
    reference[:, :2] += jitter * rng.standard_normal((n + 1, 2))
    t = 100.0 + np.arange(n + 1) / rate
    return cal.PoseStream(t, odom), cal.PoseStream(t, reference)
