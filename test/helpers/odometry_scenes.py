"""Random odometry-model scenes shared by the odometry model's tests."""

import math


def random_scene(rng):
    """Return ``(odom_prev, odom_now), x_prev``: a random odometry pair and start pose."""
    odom_prev = (rng.uniform(-5, 5), rng.uniform(-5, 5), rng.uniform(-math.pi, math.pi))
    heading = odom_prev[2] + rng.uniform(-math.pi, math.pi)
    length = rng.uniform(0.05, 2.0)
    odom_now = (odom_prev[0] + length * math.cos(heading),
                odom_prev[1] + length * math.sin(heading), rng.uniform(-math.pi, math.pi))
    x_prev = (rng.uniform(-5, 5), rng.uniform(-5, 5), rng.uniform(-math.pi, math.pi))
    return (odom_prev, odom_now), x_prev
