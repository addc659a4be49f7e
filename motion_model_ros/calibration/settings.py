"""How the calibration cuts intervals and runs the fit: :class:`CalibrationSettings`."""

from dataclasses import dataclass
import math
from typing import Any, Optional, Tuple

from ..core.noise import check_distribution
from ..core.odometry_model import DEFAULT_MIN_TRANSLATION
from .errors import CalibrationError

#: Levels of the predicted cloud's regions whose coverage is reported.
LEVELS = (0.5, 0.9, 0.99)


@dataclass(frozen=True)
class CalibrationSettings:
    """
    How intervals are cut and the fit is run; the gates mirror the node's parameters.

    Odometry model: ``update_min_d`` (m), ``update_min_a`` (rad), ``min_translation`` (m),
    ``fold_reverse``, ``max_odom_jump_distance`` (m), ``max_odom_jump_angle`` (rad),
    ``reference_min_translation`` (m, see :func:`odometry_problem`). Velocity
    model: ``update_rate`` (Hz), ``cmd_vel_timeout`` (s). Alignment: ``max_reference_gap`` (s),
    ``time_offset`` (s added to the control's stamps to query the reference; ``None`` estimates
    and applies it). ``reference_correction``: ``'auto'`` (correct a significant heading offset
    / lever arm of the reference, estimated against the odometry; against velocity commands,
    whose latency and scale errors confound them, only report), ``'on'``, ``'off'``.
    ``correct_scale``: also rescale the control by the estimated scale errors (then the
    alphas suit a recalibrated odometry).
    ``robust``: outlier component of weight at most ``max_outlier_fraction`` (see
    :func:`fit_alphas`). ``ill_conditioned``: ``'drop'`` or ``'floor'`` (keep; the
    outlier component floors them). ``reference_jitter`` (m, ``None`` estimates it).
    ``folds``/``block_length``: held-out evaluation in contiguous blocks.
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
    cmd_vel_timeout: float = 0.5
    max_reference_gap: float = 0.5
    time_offset: Optional[float] = 0.0
    reference_correction: str = 'auto'
    correct_scale: bool = False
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

    def validate(self) -> 'CalibrationSettings':
        """Return ``self`` if consistent, else raise :class:`CalibrationError`."""
        check_distribution(self.distribution)
        if self.reference_correction not in ('auto', 'on', 'off'):
            raise CalibrationError("reference_correction must be 'auto', 'on' or 'off'")
        if self.ill_conditioned not in ('drop', 'floor'):
            raise CalibrationError("ill_conditioned must be 'drop' or 'floor'")
        for name in ('update_min_d', 'update_min_a', 'min_translation', 'cmd_vel_timeout'):
            if not getattr(self, name) >= 0.0:
                raise CalibrationError(f'{name} must be >= 0')
        for name in ('update_rate', 'max_reference_gap', 'max_odom_jump_distance',
                     'max_odom_jump_angle'):
            if not getattr(self, name) > 0.0:
                raise CalibrationError(f'{name} must be > 0')
        if self.folds < 2 or self.block_length < 1:
            raise CalibrationError('folds must be >= 2 and block_length >= 1')
        return self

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
