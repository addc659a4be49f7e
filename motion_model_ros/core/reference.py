"""
The book's tables literally, one pose at a time: the oracle the vectorised core is tested against.

Plain Python floats (``math``), no vectorisation, no refinements, no care for division by zero:
what Probabilistic Robotics prints, line by line, so that a test can compare the core's
whole-array functions with it. Not for production use (a Python loop over particles).
Table 5.3's end pose is evaluated in ``numpy.longdouble`` so that it can judge float64 results.
"""

import math
from typing import Sequence, Tuple

import numpy as np

Pose = Sequence[float]
Deltas = Tuple[float, float, float]


def wrap(angle: float) -> float:
    """Wrap an angle (rad) into ``[-pi, pi)`` by plain modular arithmetic."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


# --- Table 5.2 --------------------------------------------------------------------------------

def prob_normal_distribution(a: float, b2: float) -> float:
    """Table 5.2, line 2: ``exp(-a^2 / (2 b2)) / sqrt(2 pi b2)`` (``b2`` a variance, > 0)."""
    return math.exp(-0.5 * a * a / b2) / math.sqrt(2.0 * math.pi * b2)


def prob_triangular_distribution(a: float, b2: float) -> float:
    """Table 5.2, line 4: ``max(0, 1 / (sqrt(6) b) - |a| / (6 b2))`` with ``b = sqrt(b2)``."""
    return max(0.0, 1.0 / (math.sqrt(6.0) * math.sqrt(b2)) - abs(a) / (6.0 * b2))


def prob(a: float, b2: float, distribution: str = 'normal') -> float:
    """Table 5.2 by name: ``'triangular'``, else normal (also for the book's 12-uniform sum)."""
    if distribution == 'triangular':
        return prob_triangular_distribution(a, b2)
    return prob_normal_distribution(a, b2)


# --- Tables 5.5 and 5.6 (odometry) -------------------------------------------------------------

def odometry_deltas(pose_prev: Pose, pose_now: Pose) -> Deltas:
    """Lines 2 to 4 of Tables 5.5 / 5.6: ``(delta_rot1, delta_trans, delta_rot2)``."""
    rot1 = wrap(math.atan2(pose_now[1] - pose_prev[1], pose_now[0] - pose_prev[0])
                - pose_prev[2])
    trans = math.hypot(pose_now[0] - pose_prev[0], pose_now[1] - pose_prev[1])
    rot2 = wrap(pose_now[2] - pose_prev[2] - rot1)
    return rot1, trans, rot2


def odometry_variances(rot1: float, trans: float, rot2: float,
                       alphas: Sequence[float]) -> Deltas:
    """Return the three variances of Tables 5.5 / 5.6 (rad^2, m^2, rad^2) of the deltas."""
    a1, a2, a3, a4 = alphas
    return (a1 * rot1 ** 2 + a2 * trans ** 2,
            a3 * trans ** 2 + a4 * rot1 ** 2 + a4 * rot2 ** 2,
            a1 * rot2 ** 2 + a2 * trans ** 2)


def motion_model_odometry(x_t: Pose, u_t: Sequence[Pose], x_prev: Pose,
                          alphas: Sequence[float], distribution: str = 'normal',
                          variances_of: str = 'hypothesis') -> float:
    """
    Table 5.5: ``p(x_t | u_t, x_prev)`` over the three error variables.

    ``variances_of='control'`` takes the variances from the odometry's deltas, as Table 5.6's
    sampler does (the book takes them from the hypothesis).
    """
    rot1, trans, rot2 = odometry_deltas(u_t[0], u_t[1])
    rot1_hat, trans_hat, rot2_hat = odometry_deltas(x_prev, x_t)
    if variances_of == 'hypothesis':
        variances = odometry_variances(rot1_hat, trans_hat, rot2_hat, alphas)
    else:
        variances = odometry_variances(rot1, trans, rot2, alphas)
    return (prob(wrap(rot1 - rot1_hat), variances[0], distribution)
            * prob(trans - trans_hat, variances[1], distribution)
            * prob(wrap(rot2 - rot2_hat), variances[2], distribution))


def odometry_end_pose(x_prev: Pose, rot1_hat: float, trans_hat: float,
                      rot2_hat: float) -> Tuple[float, float, float]:
    """Table 5.6, lines 8 to 10: the pose after the (noisy) deltas; theta wrapped."""
    x, y, theta = x_prev
    return (x + trans_hat * math.cos(theta + rot1_hat),
            y + trans_hat * math.sin(theta + rot1_hat),
            wrap(theta + rot1_hat + rot2_hat))


# --- Tables 5.1 and 5.3 (velocity) -------------------------------------------------------------

def velocity_end_pose(x_prev: Pose, v: float, omega: float, gamma: float,
                      dt: float) -> Tuple[np.longdouble, np.longdouble, np.longdouble]:
    """
    Table 5.3, lines 5 to 7, in extended precision (``numpy.longdouble``); theta not wrapped.

    ``x' = x - v/w sin(theta) + v/w sin(theta + w dt)`` etc.; ``omega`` must not be tiny (the
    cancellation costs ``eps_longdouble |v / omega|`` = 1e-19 |v / omega|).
    """
    ld = np.longdouble
    x, y, theta = (ld(c) for c in x_prev)
    v_, omega_, gamma_, dt_ = ld(v), ld(omega), ld(gamma), ld(dt)
    radius = v_ / omega_
    return (x - radius * np.sin(theta) + radius * np.sin(theta + omega_ * dt_),
            y + radius * np.cos(theta) - radius * np.cos(theta + omega_ * dt_),
            theta + omega_ * dt_ + gamma_ * dt_)


def motion_model_velocity(x_t: Pose, u_t: Sequence[float], x_prev: Pose, dt: float,
                          alphas: Sequence[float]) -> float:
    """
    Table 5.1 literally, normal noise: the unsigned radius ``r*``, angle differences wrapped.

    Wrong where the book is (a forward clockwise arc gets ``v_hat < 0``), undefined for a
    straight line (``mu`` divides by zero): that is what the tests show against the core.
    """
    x, y, theta = x_prev
    xp, yp, thetap = x_t
    v, omega = u_t
    mu = 0.5 * (((x - xp) * math.cos(theta) + (y - yp) * math.sin(theta))
                / ((y - yp) * math.cos(theta) - (x - xp) * math.sin(theta)))
    xs = 0.5 * (x + xp) + mu * (y - yp)
    ys = 0.5 * (y + yp) + mu * (xp - x)
    rs = math.hypot(x - xs, y - ys)
    dtheta = wrap(math.atan2(yp - ys, xp - xs) - math.atan2(y - ys, x - xs))
    omega_hat = dtheta / dt
    v_hat = omega_hat * rs
    gamma_hat = wrap(thetap - theta) / dt - omega_hat
    a = alphas
    return (prob_normal_distribution(v - v_hat, a[0] * v * v + a[1] * omega * omega)
            * prob_normal_distribution(omega - omega_hat, a[2] * v * v + a[3] * omega * omega)
            * prob_normal_distribution(gamma_hat, a[4] * v * v + a[5] * omega * omega))
