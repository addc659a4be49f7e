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


# --- Nav2's OmniMotionModel and Beluga's StationaryModel (no book table) --------------------

def omni_step(odom_prev: Pose, odom_now: Pose, x_prev: Pose, alphas: Sequence[float],
              standard: Sequence[float] = (0.0, 0.0, 0.0)) -> Tuple[float, float, float]:
    """
    One particle, one update of Nav2's ``OmniMotionModel::odometryUpdate``, literally.

    ``standard`` are the three unit-variance draws ``(trans, rot, strafe)`` that the noise
    standard deviations scale: ``sqrt(a3 t^2 + a4 r^2)``, ``sqrt(a1 r^2 + a2 t^2)``,
    ``sqrt(a4 r^2 + a5 t^2)`` (a sixth alpha replaces ``a4`` in the strafe). The core's
    conventions, where Nav2 has none to copy: the strafe is added to the left (Nav2 adds it
    to the right, the same distribution), a step of length 0 has bearing 0 (Nav2's
    ``atan2(0, 0) - yaw_prev`` points anywhere, harmless with its isotropic ``a4 r^2``
    noise), and the heading is wrapped.
    """
    a1, a2, a3, a4, a5 = alphas[:5]
    a6 = alphas[5] if len(alphas) > 5 else a4
    dx, dy = odom_now[0] - odom_prev[0], odom_now[1] - odom_prev[1]
    trans = math.hypot(dx, dy)
    rot = wrap(odom_now[2] - odom_prev[2])
    bearing = wrap(math.atan2(dy, dx) - odom_prev[2]) if trans > 0.0 else 0.0
    trans_hat = trans + math.sqrt(a3 * trans ** 2 + a4 * rot ** 2) * standard[0]
    rot_hat = rot + math.sqrt(a1 * rot ** 2 + a2 * trans ** 2) * standard[1]
    strafe_hat = math.sqrt(a6 * rot ** 2 + a5 * trans ** 2) * standard[2]
    heading = x_prev[2] + bearing
    return (x_prev[0] + trans_hat * math.cos(heading) - strafe_hat * math.sin(heading),
            x_prev[1] + trans_hat * math.sin(heading) + strafe_hat * math.cos(heading),
            wrap(x_prev[2] + rot_hat))


def stationary_step(x_prev: Pose, dt: float, diffusion: Sequence[float],
                    standard: Sequence[float] = (0.0, 0.0, 0.0)) -> Tuple[float, float, float]:
    """
    One particle diffused for ``dt`` s: draws of variance ``q dt`` in its own frame.

    ``diffusion`` is ``(q_x, q_y, q_theta)`` (m^2/s, m^2/s, rad^2/s) and ``standard`` the
    three unit-variance draws.
    """
    e_x, e_y, e_theta = (math.sqrt(q * dt) * z for q, z in zip(diffusion, standard))
    x, y, theta = x_prev
    return (x + e_x * math.cos(theta) - e_y * math.sin(theta),
            y + e_x * math.sin(theta) + e_y * math.cos(theta), wrap(theta + e_theta))
