"""
``particles_in``: a serialised geometry_msgs/PoseArray to a checked particle set (ROS-free).

The node and the offline mode both hand the raw CDR bytes here (the node subscribes raw, the
bag stores them), so a set of 10^5 poses is read straight into numpy, never through 10^5
Python message objects, and both modes read the same set.

A set is taken whole or not at all, as an odometry message is: any non-finite position, any
position beyond :data:`~motion_model_ros.engine.MAX_INPUT_MAGNITUDE` (m), any zero or
non-finite quaternion, no poses, or more than
:data:`~motion_model_ros.core.particles.MAX_PARTICLES` rejects the message with
a reason (:class:`InvalidParticles`). Each yaw is the rotation about z of its quaternion
(non-normalised is fine; z and the other axes' rotations are ignored, as for odometry).
"""

from typing import Tuple

import numpy as np

from ..core.particles import MAX_PARTICLES
from ..engine.config import MAX_INPUT_MAGNITUDE
from .cdr import decode_pose_array_table
from .messages import Stamp


class InvalidParticles(ValueError):
    """A ``particles_in`` message that is rejected whole; ``kind`` names the warning."""

    def __init__(self, kind: str, detail: str) -> None:
        super().__init__(detail)
        self.kind = kind
        self.detail = detail


def _first(mask: np.ndarray) -> int:
    return int(np.argmax(mask))


def particles_event(data: bytes) -> Tuple[Stamp, str, np.ndarray]:
    """
    Read a serialised PoseArray into ``((sec, nanosec), frame_id, poses)``.

    ``poses`` is a new ``(N, 3)`` float64 array of ``(x, y, yaw)`` (m, m, rad in
    ``[-pi, pi)``). The stamp is returned as sent (a zero stamp is the caller's to handle).

    :raises InvalidParticles: ``malformed_message`` (not a PoseArray in CDR) or
        ``particles_in_invalid`` (see the module docstring), with the first offending index.
    """
    try:
        sec, nanosec, frame_id, table = decode_pose_array_table(data)
    except ValueError as error:
        raise InvalidParticles('malformed_message', f"on 'particles_in', {len(data)} bytes: "
                               f'{error}') from None
    count = table.shape[0]
    if count == 0:
        raise InvalidParticles('particles_in_invalid', 'no poses')
    if count > MAX_PARTICLES:
        raise InvalidParticles('particles_in_invalid',
                               f'{count} poses, more than {MAX_PARTICLES}')
    position = table[:, :2]
    finite = np.isfinite(position).all(axis=1)
    if not finite.all():
        index = _first(~finite)
        raise InvalidParticles('particles_in_invalid',
                               f'pose {index} of {count} has a non-finite position')
    far = (np.abs(position) > MAX_INPUT_MAGNITUDE).any(axis=1)
    if far.any():
        raise InvalidParticles('particles_in_invalid', f'pose {_first(far)} of {count} is '
                               f'beyond {MAX_INPUT_MAGNITUDE:g} m')
    qx, qy, qz, qw = table[:, 3], table[:, 4], table[:, 5], table[:, 6]
    with np.errstate(over='ignore', invalid='ignore'):
        norm2 = qx * qx + qy * qy + qz * qz + qw * qw
        bad = ~np.isfinite(norm2) | (norm2 < 1e-12)  # as yaw_from_quaternion
        if bad.any():
            raise InvalidParticles('particles_in_invalid', f'pose {_first(bad)} of {count} '
                                   'has a zero or non-finite quaternion')
        poses = np.empty((count, 3), dtype=np.float64)
        poses[:, :2] = position
        np.arctan2(2.0 * (qw * qz + qx * qy), qw * qw + qx * qx - qy * qy - qz * qz,
                   out=poses[:, 2])
    # atan2 lies in [-pi, pi]: only +pi is outside [-pi, pi)
    poses[poses[:, 2] >= np.pi, 2] -= 2.0 * np.pi
    return (int(sec), int(nanosec)), frame_id, poses
