"""
What shapes the prediction: the registry of motion models and :class:`PredictorConfig`.

A model is named once, here: the parameter ``model`` takes one of :data:`MODELS`' keys, and
every other place asks the :class:`MotionModel` (its alphas, whether it runs on the time grid
of velocity commands) instead of comparing the name.
"""

from dataclasses import dataclass, field
import math
from typing import Dict, Tuple, Type, Union

from ..core.alphas import OdometryAlphas, OmniAlphas, StationaryDiffusion, VelocityAlphas
from ..core.noise import check_distribution
from ..core.omni_model import DEFAULT_MIN_TRANSLATION as OMNI_MIN_TRANSLATION
from ..core.particles import MAX_PARTICLES
from .corrections import InputCorrections

Alphas = Union[OdometryAlphas, VelocityAlphas, OmniAlphas, StationaryDiffusion]


@dataclass(frozen=True)
class MotionModel:
    """
    One motion model the predictor can run.

    :param name: the value of the ``model`` parameter.
    :param alphas: the class of its noise parameters (its ``MODEL`` is ``name``).
    :param on_time_grid: updates fall on the grid ``k / update_rate`` and integrate velocity
        commands (Table 5.3); otherwise they are gated by the odometry's motion (Table 5.6).
    :param table: the book's table of its sampler (or the stack it comes from).
    :param parameters: the :class:`PredictorConfig` field that holds its noise parameters.
    :param time_only: on the time grid, but moved by time alone (no command, no odometry):
        every grid interval applies, whatever the inputs.
    """

    name: str
    alphas: Type[Alphas]
    on_time_grid: bool
    table: str
    parameters: str = ''
    time_only: bool = False


ODOMETRY = MotionModel('odometry', OdometryAlphas, on_time_grid=False, table='Table 5.6',
                       parameters='odometry_alphas')
VELOCITY = MotionModel('velocity', VelocityAlphas, on_time_grid=True, table='Table 5.3',
                       parameters='velocity_alphas')
#: Nav2 AMCL's ``OmniMotionModel`` (holonomic bases), gated by the odometry like Table 5.6.
OMNI = MotionModel('omni', OmniAlphas, on_time_grid=False, table="Nav2's OmniMotionModel",
                   parameters='omni_alphas')
#: Beluga's ``StationaryModel``: the cloud diffuses on the time grid, moved by nothing.
STATIONARY = MotionModel('stationary', StationaryDiffusion, on_time_grid=True,
                         table="Beluga's StationaryModel", parameters='stationary_diffusion',
                         time_only=True)
#: Every model by its parameter value (a new model joins here).
MODELS: Dict[str, MotionModel] = {model.name: model
                                  for model in (ODOMETRY, VELOCITY, OMNI, STATIONARY)}
#: Where the velocity model takes its velocities from: commands, or the odometry's twist.
VELOCITY_SOURCES = ('cmd_vel', 'odom')
#: Largest rotation centre offset (m): a wheeled robot turns within a metre of its odometry frame.
ROTATION_CENTER_OFFSET_MAX = 1.0
#: Inputs beyond this magnitude (m, m/s, rad/s) are nonsense for any robot (2.6 times the
#: distance to the Moon, faster than light) and are rejected like non-finite ones: they would
#: only make clouds whose numbers mean nothing (and whose covariance overflows float64).
MAX_INPUT_MAGNITUDE = 1.0e9


def motion_model(name: str) -> MotionModel:
    """Return the registered model called ``name``, else raise ``ValueError``."""
    try:
        return MODELS[name]
    except (KeyError, TypeError):
        raise ValueError(f'model must be one of {tuple(MODELS)}, got {name!r}') from None


@dataclass(frozen=True)
class PredictorConfig:
    """
    Everything that shapes the prediction; validated as a whole by :meth:`validate`.

    Units: metres, radians, seconds, Hz. Defaults follow Nav2 AMCL where it has the setting.
    """

    model: str = ODOMETRY.name
    odometry_alphas: OdometryAlphas = field(
        default_factory=lambda: OdometryAlphas(0.2, 0.2, 0.2, 0.2))
    velocity_alphas: VelocityAlphas = field(
        default_factory=lambda: VelocityAlphas(0.1, 0.05, 0.05, 0.1, 0.02, 0.02))
    omni_alphas: OmniAlphas = field(
        default_factory=lambda: OmniAlphas(0.2, 0.2, 0.2, 0.2, 0.2))
    omni_min_translation: float = OMNI_MIN_TRANSLATION
    stationary_diffusion: StationaryDiffusion = field(
        default_factory=lambda: StationaryDiffusion(1e-4, 1e-4, 1e-4))
    distribution: str = 'normal'
    #: velocity model: the diffusion after a stop, rates at the stop (m^2/s along and across
    #: the heading, rad^2/s), decaying with time constant ``stop_diffusion_decay`` (s;
    #: :func:`~.gates.stop_settling`); zero rates (the default): the book's model
    stop_diffusion: StationaryDiffusion = field(
        default_factory=lambda: StationaryDiffusion(0.0, 0.0, 0.0))
    stop_diffusion_decay: float = 0.5
    min_translation: float = 0.01
    fold_reverse: bool = True
    #: odometry model: the heading error turns about this point ahead (m; 0 = the book's form,
    #: :mod:`motion_model_ros.core.odometry_model`)
    rotation_center_offset: float = 0.0
    update_min_d: float = 0.25
    update_min_a: float = 0.2
    velocity_source: str = 'cmd_vel'
    update_rate: float = 10.0
    cmd_vel_timeout: float = 0.5
    num_particles: int = 2000
    initial_pose: Tuple[float, float, float] = (0.0, 0.0, 0.0)
    initial_cov: Tuple[float, float, float] = (0.25, 0.25, 0.0685)
    initial_pose_from_odom: bool = True
    random_seed: int = -1
    max_odom_jump_distance: float = 1.0
    max_odom_jump_angle: float = math.pi / 2
    fast_trig: bool = False
    prefetch_noise: bool = True
    #: threads a sampler call runs on (:mod:`.blocks`); not a node parameter: the offline
    #: mode's ``--threads``. More than 1 replaces the noise prefetch.
    sampler_threads: int = 1
    #: robot-side corrections applied to the input before the model (:mod:`.corrections`)
    input_corrections: InputCorrections = field(default_factory=InputCorrections)

    def validate(self) -> 'PredictorConfig':
        """Return ``self`` if every field is legal, else raise ``ValueError`` naming it."""
        motion_model(self.model)
        if self.velocity_source not in VELOCITY_SOURCES:
            raise ValueError(f'velocity source must be one of {VELOCITY_SOURCES}, '
                             f'got {self.velocity_source!r}')
        check_distribution(self.distribution)
        OdometryAlphas.coerce(self.odometry_alphas)
        VelocityAlphas.coerce(self.velocity_alphas)
        OmniAlphas.coerce(self.omni_alphas)
        StationaryDiffusion.coerce(self.stationary_diffusion)
        StationaryDiffusion.coerce(self.stop_diffusion)
        nonnegative = ('min_translation', 'update_min_d', 'update_min_a', 'cmd_vel_timeout',
                       'omni_min_translation')
        for name in nonnegative:
            value = getattr(self, name)
            if not math.isfinite(value) or value < 0.0:
                raise ValueError(f'{name} must be finite and >= 0, got {value}')
        for name in ('update_rate', 'max_odom_jump_distance', 'max_odom_jump_angle',
                     'stop_diffusion_decay'):
            value = getattr(self, name)
            if not math.isfinite(value) or value <= 0.0:
                raise ValueError(f'{name} must be finite and > 0, got {value}')
        if not 1 <= self.num_particles <= MAX_PARTICLES:
            raise ValueError(f'num_particles must be in [1, {MAX_PARTICLES}], '
                             f'got {self.num_particles}')
        if len(self.initial_pose) != 3 or not all(map(math.isfinite, self.initial_pose)):
            raise ValueError('initial_pose must be 3 finite numbers (x, y, yaw)')
        if len(self.initial_cov) != 3 or not all(
                math.isfinite(c) and c >= 0.0 for c in self.initial_cov):
            raise ValueError('initial_cov must be 3 finite numbers >= 0 (xx, yy, aa)')
        if (isinstance(self.sampler_threads, bool) or not isinstance(self.sampler_threads, int)
                or self.sampler_threads < 1):
            raise ValueError(f'sampler_threads must be an integer >= 1, '
                             f'got {self.sampler_threads!r}')
        if not (math.isfinite(self.rotation_center_offset)
                and abs(self.rotation_center_offset) <= ROTATION_CENTER_OFFSET_MAX):
            raise ValueError(f'rotation_center_offset must be in [-{ROTATION_CENTER_OFFSET_MAX}, '
                             f'{ROTATION_CENTER_OFFSET_MAX}] m, got {self.rotation_center_offset}')
        self.input_corrections.validate()
        return self

    @property
    def motion(self) -> MotionModel:
        """Return the active model (raises ``ValueError`` for an unknown name)."""
        return motion_model(self.model)

    @property
    def sampler_alphas(self) -> Alphas:
        """Alphas (noise parameters) of the active model."""
        alphas: Alphas = getattr(self, self.motion.parameters)
        return alphas

    @property
    def uses_commands(self) -> bool:
        """Whether velocity commands (``cmd_vel``) move the cloud."""
        motion = self.motion
        return motion.on_time_grid and not motion.time_only and self.velocity_source == 'cmd_vel'

    @property
    def uses_odometry_twist(self) -> bool:
        """Whether the odometry's twist is the velocity model's input."""
        motion = self.motion
        return motion.on_time_grid and not motion.time_only and self.velocity_source == 'odom'
