"""How the calibration cuts intervals and runs the fit: :class:`CalibrationSettings`."""

from dataclasses import dataclass, replace
import math
from typing import Any, Optional, Tuple

import numpy as np

from ..core.noise import check_distribution
from ..core.odometry_model import DEFAULT_MIN_TRANSLATION
from ..engine.config import PredictorConfig
from .errors import CalibrationError

#: The derived reference gap: this many median sample periods of the reference, at least
#: :data:`REFERENCE_GAP_MIN` s (a 60 Hz motion capture: 0.5 s; keyframes every 2 s: 6 s).
REFERENCE_GAP_PERIODS = 3.0
REFERENCE_GAP_MIN = 0.5


def derived_reference_gap(stamps: np.ndarray) -> Tuple[float, float]:
    """Return ``(longest gap to interpolate across, median sample period)`` (s)."""
    steps = np.diff(np.asarray(stamps, dtype=np.float64))
    steps = steps[steps > 0.0]
    period = float(np.median(steps)) if steps.size else 0.0
    return max(REFERENCE_GAP_MIN, REFERENCE_GAP_PERIODS * period), period


#: The node's default ``cmd_vel_timeout`` (s): kept unless the data show the robot holding its
#: commands across longer gaps (:mod:`.command_gaps`).
NODE_CMD_VEL_TIMEOUT = PredictorConfig().cmd_vel_timeout

#: Levels of the predicted cloud's regions whose coverage is reported.
LEVELS = (0.5, 0.9, 0.99)


@dataclass(frozen=True)
class CalibrationSettings:
    """
    How intervals are cut and the fit is run; the gates mirror the node's parameters.

    Odometry model: ``update_min_d`` (m), ``update_min_a`` (rad), ``min_translation`` (m),
    ``fold_reverse``, ``max_odom_jump_distance`` (m), ``max_odom_jump_angle`` (rad),
    ``reference_min_translation`` (m, see :func:`odometry_problem`). Velocity
    model: ``update_rate`` (Hz), ``cmd_vel_timeout`` (s; ``None``, the default, keeps the node's
    default unless the robot holds its commands across longer gaps of the command stream, see
    :mod:`.command_gaps`; a derived value is written for the node). Alignment:
    ``max_reference_gap`` (s; ``None``, the default, derives it from the reference,
    :func:`derived_reference_gap`),
    ``time_offset`` (s added to the control's stamps to query the reference; ``None``, the
    default, estimates it and applies it under ``reference_correction``).
    ``reference_correction``: the reference-side errors (time offset, heading offset, lever arm
    of the reference), for both models: ``'auto'`` (remove each when significant: a heading
    offset or lever arm beyond 3 standard errors and 2 mrad / 2 mm, a time offset with a
    correlation peak >= 0.3 beyond two control periods and 20 ms), ``'on'`` (always),
    ``'off'``.
    ``robot_correction``: the robot-side errors (odometry translation and rotation scale;
    velocity scales and offsets, the turn slowdown, :mod:`.robot`), removed from the control
    before the fit and written into the parameter file for the node to apply: ``'auto'`` (each
    when significant), ``'on'`` (each identified one), ``'off'``. ``correct_scale``: the same
    as ``robot_correction='on'`` (kept for compatibility).
    ``robust``: outlier component of weight at most ``max_outlier_fraction`` (see
    :func:`fit_alphas`). ``ill_conditioned``: ``'drop'`` or ``'floor'`` (keep; the
    outlier component floors them). ``reference_jitter`` (m, ``None`` estimates it).
    ``folds``/``block_length``: held-out evaluation in contiguous blocks.
    ``fit_space``: ``'pose'`` (normal noise: refit the alphas jointly with the reference noise on
    every interval in pose space, :mod:`.pose`; those alphas are written) or ``'noise'`` (the
    noise-space fit only).
    ``rotation_center``: the odometry model's ``rotation_center_offset`` (robot-side,
    :mod:`.rotation_center`), with ``fit_space='pose'``: ``'off'``, the default (the book's
    form: on the shared logs the offset did not predict better held out), or ``'auto'`` (fit
    it, write it if it beats the book's 0 on held-out log-likelihood by 2 standard errors).
    """

    distribution: str = 'normal'
    update_min_d: float = 0.25
    update_min_a: float = 0.2
    min_translation: float = DEFAULT_MIN_TRANSLATION
    fold_reverse: bool = True
    reference_min_translation: float = 0.0
    max_odom_jump_distance: float = 1.0
    max_odom_jump_angle: float = math.pi / 2
    update_rate: float = 10.0
    cmd_vel_timeout: Optional[float] = None
    max_reference_gap: Optional[float] = None
    time_offset: Optional[float] = None
    reference_correction: str = 'auto'
    correct_scale: bool = False
    robot_correction: str = 'auto'
    robust: bool = True
    max_outlier_fraction: float = 0.05
    ill_conditioned: str = 'drop'
    reference_jitter: Optional[float] = None
    folds: int = 5
    block_length: int = 20
    seed: int = 0
    still_speed: float = 0.01
    still_turn_rate: float = 0.01
    turn_radius: float = 0.05
    levels: Tuple[float, ...] = LEVELS
    fit_space: str = 'pose'
    rotation_center: str = 'off'

    def validate(self) -> 'CalibrationSettings':
        """Return ``self`` if consistent, else raise :class:`CalibrationError`."""
        check_distribution(self.distribution)
        if self.reference_correction not in ('auto', 'on', 'off'):
            raise CalibrationError("reference_correction must be 'auto', 'on' or 'off'")
        if self.robot_correction not in ('auto', 'on', 'off'):
            raise CalibrationError("robot_correction must be 'auto', 'on' or 'off'")
        if self.fit_space not in ('pose', 'noise'):
            raise CalibrationError("fit_space must be 'pose' or 'noise'")
        if self.rotation_center not in ('auto', 'off'):
            raise CalibrationError("rotation_center must be 'auto' or 'off'")
        if self.ill_conditioned not in ('drop', 'floor'):
            raise CalibrationError("ill_conditioned must be 'drop' or 'floor'")
        for name in ('update_min_d', 'update_min_a', 'min_translation', 'cmd_vel_timeout'):
            value = getattr(self, name)
            if name == 'cmd_vel_timeout' and value is None:
                continue
            if not value >= 0.0:
                raise CalibrationError(f'{name} must be >= 0')
        for name in ('update_rate', 'max_odom_jump_distance', 'max_odom_jump_angle'):
            if not getattr(self, name) > 0.0:
                raise CalibrationError(f'{name} must be > 0')
        if self.max_reference_gap is not None and not self.max_reference_gap > 0.0:
            raise CalibrationError('max_reference_gap must be > 0 (or None: derived)')
        if self.folds < 2 or self.block_length < 1:
            raise CalibrationError('folds must be >= 2 and block_length >= 1')
        return self

    def with_reference_gap(self, stamps: np.ndarray) -> Tuple['CalibrationSettings', str]:
        """Return the settings with ``max_reference_gap`` set, and how it was chosen."""
        if self.max_reference_gap is not None:
            return self, f'{self.max_reference_gap:g} s (set)'
        gap, period = derived_reference_gap(stamps)
        return replace(self, max_reference_gap=gap), (
            f"{gap:.3g} s (derived: {REFERENCE_GAP_PERIODS:g} x the reference's median sample "
            f'period {period:.3g} s, at least {REFERENCE_GAP_MIN:g} s)')

    @classmethod
    def from_predictor_config(cls, config: Any, **overrides: Any) -> 'CalibrationSettings':
        """Take the gates and distribution from a :class:`~..engine.config.PredictorConfig`."""
        values = dict(distribution=config.distribution, update_min_d=config.update_min_d,
                      update_min_a=config.update_min_a, min_translation=config.min_translation,
                      fold_reverse=config.fold_reverse, update_rate=config.update_rate,
                      cmd_vel_timeout=config.cmd_vel_timeout,
                      max_odom_jump_distance=config.max_odom_jump_distance,
                      max_odom_jump_angle=config.max_odom_jump_angle)
        values.update(overrides)
        return cls(**values)
