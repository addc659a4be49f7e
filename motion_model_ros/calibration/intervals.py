"""
Intervals cut from the streams exactly like the node cuts its updates, and their kinds.

The cutting is the engine's own (:mod:`~motion_model_ros.engine.gates`), applied to streams.
"""

import math
from typing import Optional, Tuple

import numpy as np
from numpy.typing import ArrayLike

from ..engine import gates
from ..engine.gates import VelocityGrid
from .errors import CalibrationError
from .streams import PoseStream, VelocityStream

#: Kinds of motion of an interval (by its control), for the coverage tables.
KINDS = ('driving', 'turning', 'still')


def odometry_gate_intervals(odom: PoseStream, update_min_d: float = 0.25,
                            update_min_a: float = 0.2, max_jump_distance: float = 1.0,
                            max_jump_angle: float = math.pi / 2
                            ) -> Tuple[np.ndarray, np.ndarray, int]:
    """
    Cut an odometry stream into the node's update intervals (:mod:`~..engine.gates`).

    :return: ``(start index, end index, number of jumps)`` into the stream.
    """
    return gates.odometry_gate_intervals(odom.poses, update_min_d, update_min_a,
                                         max_jump_distance, max_jump_angle)


def velocity_grid_intervals(commands: VelocityStream, update_rate: float = 10.0,
                            cmd_vel_timeout: float = 0.5,
                            until: Optional[float] = None) -> VelocityGrid:
    """
    Cut a command stream into the node's velocity-model intervals (:mod:`~..engine.gates`).

    :param until: last time to cover (s); default the last command plus the timeout.
    """
    try:
        return gates.velocity_grid_intervals(commands.stamps, commands.velocities, update_rate,
                                             cmd_vel_timeout, until)
    except ValueError as exc:
        raise CalibrationError(str(exc)) from None


def classify_motion(distance: ArrayLike, rotation: ArrayLike, duration: ArrayLike,
                    still_speed: float = 0.01,
                    still_turn_rate: float = 0.01, turn_radius: float = 0.05) -> np.ndarray:
    """
    Kind of each interval by its control: 0 driving, 1 turning in place, 2 standing still.

    Standing still: mean speed below ``still_speed`` m/s and turn rate below
    ``still_turn_rate`` rad/s; turning in place: otherwise, if the translation is below
    ``turn_radius`` m per radian turned; driving: the rest. ``distance`` (m), ``rotation``
    (rad, absolute), ``duration`` (s) per interval.
    """
    distance = np.abs(np.asarray(distance, dtype=np.float64))
    rotation = np.abs(np.asarray(rotation, dtype=np.float64))
    duration = np.maximum(np.asarray(duration, dtype=np.float64), 1e-9)
    still = (distance < still_speed * duration) & (rotation < still_turn_rate * duration)
    turning = ~still & (distance < turn_radius * rotation)
    return np.where(still, 2, np.where(turning, 1, 0)).astype(np.int8)
