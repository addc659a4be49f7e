"""
Robot-side input corrections: what the calibration found systematic, applied before the model.

A zero-mean motion model cannot represent odometry that under-reports its distance by 3 % or a
robot that turns 6 % less than commanded; the calibration (``motion_model_ros.calibration.robot``)
estimates such errors and writes them as parameters, and the predictor applies them to its
input before the sampler:

- odometry model: the odometry increment since the last update, ``(dx, dy, dtheta)`` in the
  last update pose's frame, becomes ``(k_t dx, k_t dy, k_r dtheta)``
  (``odometry.translation_scale`` ``k_t``, ``odometry.rotation_scale`` ``k_r``); the update gates
  still see the raw odometry, as the calibration cut its intervals on it;
- velocity model: a command (or odometry twist) ``(v, omega)`` becomes
  ``(v_scale v + v_offset, omega_scale omega + omega_offset)`` (m/s, rad/s); a full stop
  ``(0, 0)`` stays a stop, so that a robot at rest is never moved by an offset.

The neutral values (scales 1, offsets 0) leave the input untouched, bit for bit.
"""

from dataclasses import dataclass
import math
from typing import Tuple

import numpy as np
import numpy.typing as npt

from ..core.angles import wrap_angle

#: Legal range of every scale (a robot whose odometry is off by more than 10x is broken).
SCALE_RANGE = (0.1, 10.0)
#: Largest velocity offset (m/s, rad/s).
OFFSET_MAX = 10.0


@dataclass(frozen=True)
class InputCorrections:
    """Scales (dimensionless) and offsets (m/s, rad/s) applied to the predictor's input."""

    translation_scale: float = 1.0
    rotation_scale: float = 1.0
    v_scale: float = 1.0
    v_offset: float = 0.0
    omega_scale: float = 1.0
    omega_offset: float = 0.0

    def validate(self) -> 'InputCorrections':
        """Return ``self`` if every value is legal, else raise ``ValueError`` naming it."""
        for name in ('translation_scale', 'rotation_scale', 'v_scale', 'omega_scale'):
            value = getattr(self, name)
            if not (math.isfinite(value) and SCALE_RANGE[0] <= value <= SCALE_RANGE[1]):
                raise ValueError(f'{name} must be in [{SCALE_RANGE[0]}, {SCALE_RANGE[1]}], '
                                 f'got {value}')
        for name in ('v_offset', 'omega_offset'):
            value = getattr(self, name)
            if not (math.isfinite(value) and abs(value) <= OFFSET_MAX):
                raise ValueError(f'{name} must be in [-{OFFSET_MAX}, {OFFSET_MAX}], got {value}')
        return self

    @property
    def odometry_neutral(self) -> bool:
        """Whether the odometry input passes unchanged."""
        return self.translation_scale == 1.0 and self.rotation_scale == 1.0

    @property
    def velocity_neutral(self) -> bool:
        """Whether velocity inputs pass unchanged."""
        return (self.v_scale == 1.0 and self.v_offset == 0.0 and self.omega_scale == 1.0
                and self.omega_offset == 0.0)

    def odometry_pose(self, reference: npt.NDArray[np.float64],
                      pose: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """Return ``pose`` with its increment from ``reference`` scaled, ``(3,)`` m and rad."""
        if self.odometry_neutral:
            return pose
        c, s = math.cos(reference[2]), math.sin(reference[2])
        dx, dy = pose[0] - reference[0], pose[1] - reference[1]
        forward, left = c * dx + s * dy, c * dy - s * dx
        turn = float(wrap_angle(pose[2] - reference[2]))
        forward *= self.translation_scale
        left *= self.translation_scale
        return np.array([reference[0] + c * forward - s * left,
                         reference[1] + s * forward + c * left,
                         float(wrap_angle(reference[2] + self.rotation_scale * turn))])

    def velocity(self, v: float, omega: float) -> Tuple[float, float]:
        """Return the corrected ``(v, omega)``; a full stop stays a stop."""
        if self.velocity_neutral or (v == 0.0 and omega == 0.0):
            return v, omega
        return (self.v_scale * v + self.v_offset, self.omega_scale * omega + self.omega_offset)


__all__ = ['InputCorrections', 'OFFSET_MAX', 'SCALE_RANGE']
