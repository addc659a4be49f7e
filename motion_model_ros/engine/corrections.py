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
  ``(0, 0)`` stays a stop, so that a robot at rest is never moved by an offset. A robot that
  slows down while it turns (``velocity.turn_slowdown`` ``k``, m/rad: the MRCLAM robots drive a
  command of 0.086 m/s at 0.050 m/s while turning at 0.4 rad/s, and 0.067 m/s straight at
  0.070) loses ``k |omega|`` of that speed: ``v' = sign(u) max(|u| - k |omega|, 0)`` with
  ``u = v_scale v + v_offset`` and ``omega`` the command's, so turning never reverses the
  robot and a turn in place (``u = 0``) does not start it driving.

The neutral values (scales 1, offsets 0, no slowdown) leave the input untouched, bit for bit.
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
#: Largest speed lost (or, negative, gained) per rad/s of turn rate (m/rad).
TURN_SLOWDOWN_MAX = 1.0


@dataclass(frozen=True)
class InputCorrections:
    """Scales, offsets (m/s, rad/s) and the turn slowdown (m/rad) applied to the input."""

    translation_scale: float = 1.0
    rotation_scale: float = 1.0
    v_scale: float = 1.0
    v_offset: float = 0.0
    omega_scale: float = 1.0
    omega_offset: float = 0.0
    turn_slowdown: float = 0.0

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
        value = self.turn_slowdown
        if not (math.isfinite(value) and abs(value) <= TURN_SLOWDOWN_MAX):
            raise ValueError(f'turn_slowdown must be in [-{TURN_SLOWDOWN_MAX}, '
                             f'{TURN_SLOWDOWN_MAX}], got {value}')
        return self

    @property
    def odometry_neutral(self) -> bool:
        """Whether the odometry input passes unchanged."""
        return self.translation_scale == 1.0 and self.rotation_scale == 1.0

    @property
    def velocity_neutral(self) -> bool:
        """Whether velocity inputs pass unchanged."""
        return (self.v_scale == 1.0 and self.v_offset == 0.0 and self.omega_scale == 1.0
                and self.omega_offset == 0.0 and self.turn_slowdown == 0.0)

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
        """Return the corrected ``(v, omega)`` (m/s, rad/s); a full stop stays a stop."""
        if self.velocity_neutral or (v == 0.0 and omega == 0.0):
            return v, omega
        speed = self.v_scale * v + self.v_offset
        if self.turn_slowdown != 0.0 and speed != 0.0:
            speed = math.copysign(max(abs(speed) - self.turn_slowdown * abs(omega), 0.0), speed)
        return speed, self.omega_scale * omega + self.omega_offset

    def velocities(self, controls: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """Return :meth:`velocity` of every command of ``controls`` ``(..., 2)``, bit for bit."""
        controls = np.asarray(controls, dtype=np.float64)
        if self.velocity_neutral:
            return controls.copy()
        v, omega = controls[..., 0], controls[..., 1]
        out = np.empty(controls.shape)
        speed = self.v_scale * v + self.v_offset
        if self.turn_slowdown != 0.0:
            slowed = np.maximum(np.abs(speed) - self.turn_slowdown * np.abs(omega), 0.0)
            speed = np.where(speed != 0.0, np.copysign(slowed, speed), speed)
        out[..., 0] = speed
        out[..., 1] = self.omega_scale * omega + self.omega_offset
        stop = (v == 0.0) & (omega == 0.0)
        out[stop] = controls[stop]
        return out


__all__ = ['InputCorrections', 'OFFSET_MAX', 'SCALE_RANGE', 'TURN_SLOWDOWN_MAX']
