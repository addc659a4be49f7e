"""
Noise parameters of the motion models as small validated value objects (numpy only).

Every model function accepts either these objects or a plain sequence of floats.
"""

from dataclasses import astuple, dataclass, fields
import math
from typing import Any, ClassVar, Optional, Sequence, Tuple, Type, TypeVar, Union

import numpy as np

AlphasT = TypeVar('AlphasT', bound='_Alphas')


class _Alphas:
    """What both alpha sets share: validation on construction and coercion from numbers."""

    #: The model's name, for error messages.
    MODEL: ClassVar[str] = ''

    def __post_init__(self) -> None:
        for field in fields(self):  # type: ignore[arg-type]  # the subclasses are dataclasses
            value = getattr(self, field.name)
            try:
                value = float(value)
            except (TypeError, ValueError):
                raise ValueError(f'{field.name} must be a number, got {value!r}') from None
            if not math.isfinite(value) or value < 0.0:
                raise ValueError(f'{field.name} must be finite and >= 0, got {value!r}')
            object.__setattr__(self, field.name, value)

    @classmethod
    def coerce(cls: Type[AlphasT], alphas: Union[AlphasT, Sequence[float]]) -> AlphasT:
        """Return ``alphas`` as an instance of this class, from an instance or its numbers."""
        if isinstance(alphas, cls):
            return alphas
        values: Tuple[Any, ...] = tuple(np.asarray(alphas, dtype=object).ravel())
        count = len(fields(cls))  # type: ignore[arg-type]
        if len(values) != count:
            raise ValueError(f'{cls.MODEL} model needs {count} alphas, got {len(values)}')
        return cls(*values)

    def as_tuple(self) -> Tuple[float, ...]:
        """Return ``(alpha1, alpha2, ...)``."""
        return tuple(astuple(self))  # type: ignore[call-overload]


@dataclass(frozen=True)
class OdometryAlphas(_Alphas):
    """
    Noise of the odometry motion model (Tables 5.5, 5.6), all >= 0.

    ``alpha1``: rotation noise from rotation (rad^2/rad^2); ``alpha2``: rotation noise from
    translation (rad^2/m^2); ``alpha3``: translation noise from translation (m^2/m^2);
    ``alpha4``: translation noise from rotation (m^2/rad^2).
    """

    MODEL: ClassVar[str] = 'odometry'

    alpha1: float = 0.0
    alpha2: float = 0.0
    alpha3: float = 0.0
    alpha4: float = 0.0


@dataclass(frozen=True)
class VelocityAlphas(_Alphas):
    """
    Noise of the velocity motion model (Tables 5.1, 5.3), all >= 0.

    The variances are ``alpha1 v^2 + alpha2 omega^2`` for v (m^2/s^2),
    ``alpha3 v^2 + alpha4 omega^2`` for omega (rad^2/s^2) and ``alpha5 v^2 + alpha6 omega^2``
    for the final rotation rate gamma (rad^2/s^2), with v in m/s and omega in rad/s.
    """

    MODEL: ClassVar[str] = 'velocity'

    alpha1: float = 0.0
    alpha2: float = 0.0
    alpha3: float = 0.0
    alpha4: float = 0.0
    alpha5: float = 0.0
    alpha6: float = 0.0


@dataclass(frozen=True)
class OmniAlphas(_Alphas):
    """
    Noise of the omnidirectional model (Nav2's ``OmniMotionModel``), all >= 0.

    Variances ``alpha1 r^2 + alpha2 t^2`` of the rotation (rad^2), ``alpha3 t^2 + alpha4 r^2``
    along the step and ``alpha6 r^2 + alpha5 t^2`` across it (strafe, m^2), with ``t`` the
    step's length (m) and ``r`` its rotation (rad): ``alpha1`` rad^2/rad^2, ``alpha2``
    rad^2/m^2, ``alpha3`` and ``alpha5`` m^2/m^2, ``alpha4`` and ``alpha6`` m^2/rad^2.
    ``alpha6=None`` (the default) is Nav2's form, which reuses ``alpha4`` for the strafe
    (see :mod:`~.omni_model`).
    """

    MODEL: ClassVar[str] = 'omni'

    alpha1: float = 0.0
    alpha2: float = 0.0
    alpha3: float = 0.0
    alpha4: float = 0.0
    alpha5: float = 0.0
    alpha6: Optional[float] = None

    def __post_init__(self) -> None:
        if self.alpha6 is not None:
            super().__post_init__()
            return
        object.__setattr__(self, 'alpha6', 0.0)  # Nav2's form: check the five, keep None
        try:
            super().__post_init__()
        finally:
            object.__setattr__(self, 'alpha6', None)

    @property
    def strafe_from_rotation(self) -> float:
        """``alpha6``, or ``alpha4`` where it is None (Nav2)."""
        return self.alpha4 if self.alpha6 is None else self.alpha6

    @classmethod
    def coerce(cls: Type['OmniAlphas'], alphas: Union['OmniAlphas', Sequence[Optional[float]]]
               ) -> 'OmniAlphas':
        """Return ``alphas`` as ``OmniAlphas``, from an instance or 5 (Nav2) or 6 numbers."""
        if isinstance(alphas, cls):
            return alphas
        values: Tuple[Any, ...] = tuple(np.asarray(alphas, dtype=object).ravel())
        if len(values) not in (5, 6):
            raise ValueError('omni model needs 5 alphas (6 with a separate strafe alpha), '
                             f'got {len(values)}')
        return cls(*values)

    @classmethod
    def from_ros1(cls, odom_alphas: Sequence[float]) -> 'OmniAlphas':
        """
        Return the alphas of ROS 1 amcl's ``omni-corrected`` model in this (Nav2) numbering.

        ROS 1's omni code uses its ``odom_alpha1`` for the translation and strafe noise from
        rotation and ``odom_alpha4`` for the rotation noise from rotation: the two swap.
        """
        values: Tuple[Any, ...] = tuple(np.asarray(odom_alphas, dtype=object).ravel())
        if len(values) != 5:
            raise ValueError(f'ROS 1 omni model has 5 alphas, got {len(values)}')
        alpha1, alpha2, alpha3, alpha4, alpha5 = values
        return cls(alpha4, alpha2, alpha3, alpha1, alpha5)

    def as_tuple(self) -> Tuple[float, ...]:
        """Return ``(alpha1, ..., alpha5)``, and ``alpha6`` after them where it is set."""
        values = (self.alpha1, self.alpha2, self.alpha3, self.alpha4, self.alpha5)
        return values if self.alpha6 is None else values + (self.alpha6,)


@dataclass(frozen=True)
class StationaryDiffusion(_Alphas):
    """
    Diffusion rates of the stationary model: variance added per second (all >= 0).

    ``x`` and ``y`` (m^2/s) are along and across each particle's heading, ``theta``
    (rad^2/s). After ``dt`` seconds the displacement has variance ``x dt`` etc.; ``sqrt(x)``
    is the standard deviation after one second (m). This is the spectral density ``q`` of
    continuous white noise (a Kalman filter's process noise), not the physicists' diffusion
    coefficient ``D`` (variance ``2 D t``).
    """

    MODEL: ClassVar[str] = 'stationary'

    x: float = 0.0
    y: float = 0.0
    theta: float = 0.0

    def __post_init__(self) -> None:
        try:
            super().__post_init__()
        except ValueError as error:
            raise ValueError(f'diffusion {error}') from None

    @classmethod
    def coerce(cls: Type['StationaryDiffusion'],
               diffusion: Union['StationaryDiffusion', Sequence[float]]
               ) -> 'StationaryDiffusion':
        """Return ``diffusion`` as ``StationaryDiffusion``, from an instance or 3 numbers."""
        if isinstance(diffusion, cls):
            return diffusion
        values: Tuple[Any, ...] = tuple(np.asarray(diffusion, dtype=object).ravel())
        if len(values) != 3:
            raise ValueError('stationary model needs 3 diffusion rates (x, y, theta), '
                             f'got {len(values)}')
        return cls(*values)
