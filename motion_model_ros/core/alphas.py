"""
Noise parameters of the two motion models as small validated value objects (numpy only).

Every model function accepts either these objects or a plain sequence of floats.
"""

from dataclasses import astuple, dataclass, fields
import math
from typing import Any, ClassVar, Sequence, Tuple, Type, TypeVar, Union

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
