"""
Noise parameters of the two motion models as small validated value objects (ROS-free).

Every model function accepts either these objects or a plain sequence of floats.
"""

from dataclasses import astuple, dataclass, fields
import math
from typing import Sequence, Union

import numpy as np


def _check_alphas(instance) -> None:
    for field in fields(instance):
        value = getattr(instance, field.name)
        try:
            value = float(value)
        except (TypeError, ValueError):
            raise ValueError(f'{field.name} must be a number, got {value!r}') from None
        if not math.isfinite(value) or value < 0.0:
            raise ValueError(f'{field.name} must be finite and >= 0, got {value!r}')
        object.__setattr__(instance, field.name, value)


@dataclass(frozen=True)
class OdometryAlphas:
    """
    Noise of the odometry motion model (Tables 5.5, 5.6), all >= 0.

    ``alpha1``: rotation noise from rotation (rad^2/rad^2); ``alpha2``: rotation noise from
    translation (rad^2/m^2); ``alpha3``: translation noise from translation (m^2/m^2);
    ``alpha4``: translation noise from rotation (m^2/rad^2).
    """

    alpha1: float = 0.0
    alpha2: float = 0.0
    alpha3: float = 0.0
    alpha4: float = 0.0

    def __post_init__(self) -> None:
        _check_alphas(self)

    @classmethod
    def coerce(cls, alphas: Union['OdometryAlphas', Sequence[float]]) -> 'OdometryAlphas':
        """Return ``alphas`` as an ``OdometryAlphas``, from an instance or 4 numbers."""
        if isinstance(alphas, cls):
            return alphas
        values = tuple(np.asarray(alphas, dtype=object).ravel())
        if len(values) != 4:
            raise ValueError(f'odometry model needs 4 alphas, got {len(values)}')
        return cls(*values)

    def as_tuple(self) -> tuple:
        """Return ``(alpha1, alpha2, alpha3, alpha4)``."""
        return astuple(self)


@dataclass(frozen=True)
class VelocityAlphas:
    """
    Noise of the velocity motion model (Tables 5.1, 5.3), all >= 0.

    The variances are ``alpha1 v^2 + alpha2 omega^2`` for v (m^2/s^2),
    ``alpha3 v^2 + alpha4 omega^2`` for omega (rad^2/s^2) and ``alpha5 v^2 + alpha6 omega^2``
    for the final rotation rate gamma (rad^2/s^2), with v in m/s and omega in rad/s.
    """

    alpha1: float = 0.0
    alpha2: float = 0.0
    alpha3: float = 0.0
    alpha4: float = 0.0
    alpha5: float = 0.0
    alpha6: float = 0.0

    def __post_init__(self) -> None:
        _check_alphas(self)

    @classmethod
    def coerce(cls, alphas: Union['VelocityAlphas', Sequence[float]]) -> 'VelocityAlphas':
        """Return ``alphas`` as a ``VelocityAlphas``, from an instance or 6 numbers."""
        if isinstance(alphas, cls):
            return alphas
        values = tuple(np.asarray(alphas, dtype=object).ravel())
        if len(values) != 6:
            raise ValueError(f'velocity model needs 6 alphas, got {len(values)}')
        return cls(*values)

    def as_tuple(self) -> tuple:
        """Return ``(alpha1, ..., alpha6)``."""
        return astuple(self)
