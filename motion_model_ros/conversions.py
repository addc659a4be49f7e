"""
ROS messages to engine events, and node parameters to a :class:`PredictorConfig` (ROS-free).

Everything here reads messages by attribute only (``msg.header.stamp.sec``, ...), so it works on
rclpy messages and on the message objects of the ``rosbags`` library alike: the live node and the
offline bag mode turn the same messages into the same events. No rclpy import.

Stamps: ``builtin_interfaces/Time`` (``sec``, ``nanosec``) becomes float seconds for the engine.
A float keeps about 0.24 microseconds of resolution at today's epoch times, so a stamp that must
be echoed exactly (the odometry stamp that triggered an update) should be kept as the original
``(sec, nanosec)`` pair rather than rebuilt from the float.
"""

from dataclasses import dataclass
import math
from typing import Any, Dict, Mapping, Optional, Sequence, Tuple

import numpy as np

from .alphas import OdometryAlphas, VelocityAlphas
from .angles import yaw_from_quaternion
from .particles import MAX_PARTICLES
from .prediction import MAX_INPUT_MAGNITUDE, MODELS, PredictorConfig, VELOCITY_SOURCES

#: Indices of x, y and yaw (rotation about Z) in a ROS 6x6 pose covariance.
POSE_COVARIANCE_XYT = (0, 1, 5)


class InvalidOrientation(ValueError):
    """A quaternion that has no yaw: zero or not finite."""


# --- stamps ----------------------------------------------------------------------------------

def stamp_to_seconds(stamp: Any) -> float:
    """
    Return a ``builtin_interfaces/Time``-like ``stamp`` (``sec``, ``nanosec``) in seconds.

    Computed from the exact integer nanosecond count, so the result is the float nearest to the
    true time.
    """
    return (int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)) / 1e9


def seconds_to_stamp(seconds: float) -> Tuple[int, int]:
    """
    Return float ``seconds`` as ``(sec, nanosec)``, rounded to the nearest nanosecond.

    ``nanosec`` is in ``[0, 10^9)``; negative times have a negative ``sec``. Raises
    ``ValueError`` for non-finite input.
    """
    if not math.isfinite(seconds):
        raise ValueError(f'time must be finite, got {seconds}')
    sec = math.floor(seconds)
    nanosec = round((seconds - sec) * 1e9)  # seconds - sec is exact in floating point
    if nanosec >= 1_000_000_000:
        sec, nanosec = sec + 1, nanosec - 1_000_000_000
    return int(sec), int(nanosec)


# --- messages --------------------------------------------------------------------------------

def _yaw(orientation: Any) -> float:
    try:
        return yaw_from_quaternion(float(orientation.x), float(orientation.y),
                                   float(orientation.z), float(orientation.w))
    except ValueError as error:
        raise InvalidOrientation(str(error)) from None


def odometry_event(msg: Any) -> Tuple[float, float, float, float, float, float]:
    """
    Turn a ``nav_msgs/Odometry`` into ``(stamp_s, x, y, yaw, v, omega)``.

    ``stamp_s`` from the header (s); pose ``x, y`` (m) and ``yaw`` (rad) from the quaternion
    (non-normalised is fine, the yaw formula is scale-invariant); ``v = twist.linear.x`` (m/s),
    ``omega = twist.angular.z`` (rad/s) in the child (base) frame. Values are not checked for
    finiteness (the engine rejects that, by kind); a zero or non-finite quaternion raises
    :class:`InvalidOrientation`.
    """
    pose = msg.pose.pose
    twist = msg.twist.twist
    return (stamp_to_seconds(msg.header.stamp), float(pose.position.x),
            float(pose.position.y), _yaw(pose.orientation), float(twist.linear.x),
            float(twist.angular.z))


def twist_command(msg: Any) -> Tuple[float, float]:
    """Turn a ``geometry_msgs/Twist`` into ``(v, omega)`` (m/s, rad/s); it has no stamp."""
    return float(msg.linear.x), float(msg.angular.z)


def twist_stamped_command(msg: Any) -> Tuple[float, float, float]:
    """Turn a ``geometry_msgs/TwistStamped`` into ``(stamp_s, v, omega)`` (s, m/s, rad/s)."""
    v, omega = twist_command(msg.twist)
    return stamp_to_seconds(msg.header.stamp), v, omega


def initial_pose_event(msg: Any) -> Tuple[str, np.ndarray, np.ndarray]:
    """
    Turn a ``geometry_msgs/PoseWithCovarianceStamped`` into ``(frame_id, mean, cov)``.

    ``mean = (x, y, yaw)`` (m, m, rad), ``cov`` the 3x3 block of x, y and rotation about Z of
    the row-major 6x6 covariance (m^2, m rad, rad^2), as RViz's "2D Pose Estimate" sends it.
    Not checked for finiteness or positive semi-definiteness (the engine's
    ``initialize`` rejects those); a zero quaternion raises :class:`InvalidOrientation`, a
    position beyond :data:`~.prediction.MAX_INPUT_MAGNITUDE` (m) or a covariance entry beyond
    its square ``ValueError``.
    """
    pose = msg.pose.pose
    mean = np.array([float(pose.position.x), float(pose.position.y), _yaw(pose.orientation)])
    full = np.asarray(msg.pose.covariance, dtype=np.float64)
    if full.size != 36:
        raise ValueError(f'pose covariance must have 36 entries, got {full.size}')
    index = np.array(POSE_COVARIANCE_XYT)
    cov = full.reshape(6, 6)[np.ix_(index, index)].copy()
    if np.any(np.abs(mean[:2]) > MAX_INPUT_MAGNITUDE):
        raise ValueError(f'initial pose position beyond {MAX_INPUT_MAGNITUDE:g} m')
    if np.any(np.abs(cov) > MAX_INPUT_MAGNITUDE ** 2):
        raise ValueError(f'initial pose covariance beyond {MAX_INPUT_MAGNITUDE ** 2:g}')
    return str(msg.header.frame_id), mean, cov


def pose_covariance_6x6(cov_xyt: np.ndarray) -> np.ndarray:
    """Embed a 3x3 covariance of ``(x, y, yaw)`` in a ROS 6x6 pose covariance (zeros elsewhere)."""
    full = np.zeros((6, 6))
    index = np.array(POSE_COVARIANCE_XYT)
    full[np.ix_(index, index)] = cov_xyt
    return full


def decimation_indices(count: int, limit: int) -> Optional[np.ndarray]:
    """
    Return the indices of at most ``limit`` of ``count`` particles, spread evenly (or None).

    ``limit <= 0`` or ``limit >= count`` means all (None). Otherwise exactly ``limit``
    distinct, increasing indices ``floor(i * count / limit)``; the particles are exchangeable,
    so an even spread is an unbiased thinning of the cloud.
    """
    if limit <= 0 or limit >= count:
        return None
    return np.arange(limit, dtype=np.int64) * count // limit


# --- parameters ------------------------------------------------------------------------------

@dataclass(frozen=True)
class ParameterSpec:
    """One node parameter: its default, meaning (with units), legal range and mutability."""

    name: str
    default: Any
    description: str
    low: Optional[float] = None  # inclusive bounds of numbers
    high: Optional[float] = None
    choices: Tuple[str, ...] = ()
    read_only: bool = False

    @property
    def kind(self) -> type:
        """Return the Python type of the value: bool, int, float or str."""
        return type(self.default)


_DEFAULT = PredictorConfig()
_ODOM_ALPHA_UNITS = ('rad^2/rad^2: rotation noise from rotation',
                     'rad^2/m^2: rotation noise from translation',
                     'm^2/m^2: translation noise from translation',
                     'm^2/rad^2: translation noise from rotation')
_VEL_ALPHA_UNITS = ('(m/s)^2 per (m/s)^2: noise of v from v',
                    '(m/s)^2 per (rad/s)^2: noise of v from omega',
                    '(rad/s)^2 per (m/s)^2: noise of omega from v',
                    '(rad/s)^2 per (rad/s)^2: noise of omega from omega',
                    '(rad/s)^2 per (m/s)^2: final-rotation noise gamma from v',
                    '(rad/s)^2 per (rad/s)^2: final-rotation noise gamma from omega')
#: The book's name of the exact sampler and of the 12-uniform sum (Table 5.4).
NORMAL_SAMPLERS = {'exact': 'normal', 'book_12': 'normal_12'}
NOISE_DISTRIBUTIONS = ('normal', 'triangular')
#: (noise.distribution, noise.normal_sampler) of each engine distribution
_NOISE_PARAMETERS = {'normal': ('normal', 'exact'), 'normal_12': ('normal', 'book_12'),
                     'triangular': ('triangular', 'exact')}
_NOISE_DEFAULTS = _NOISE_PARAMETERS[_DEFAULT.distribution]
ALPHA_MAX = 10.0

PARAMETERS: Tuple[ParameterSpec, ...] = (
    ParameterSpec('model', _DEFAULT.model,
                  'Motion model: odometry (Table 5.6, from nav_msgs/Odometry poses) or '
                  'velocity (Table 5.3, from velocity commands or the odometry twist).',
                  choices=MODELS),
    *(ParameterSpec(f'odometry.alpha{i + 1}', value,
                    f'Odometry model alpha{i + 1} ({_ODOM_ALPHA_UNITS[i]}), >= 0.',
                    0.0, ALPHA_MAX)
      for i, value in enumerate(_DEFAULT.odometry_alphas.as_tuple())),
    *(ParameterSpec(f'velocity.alpha{i + 1}', value,
                    f'Velocity model alpha{i + 1} ({_VEL_ALPHA_UNITS[i]}), >= 0.',
                    0.0, ALPHA_MAX)
      for i, value in enumerate(_DEFAULT.velocity_alphas.as_tuple())),
    ParameterSpec('noise.distribution', _NOISE_DEFAULTS[0],
                  'Error distribution of both models: normal or triangular (Table 5.4).',
                  choices=NOISE_DISTRIBUTIONS),
    ParameterSpec('noise.normal_sampler', _NOISE_DEFAULTS[1],
                  'Sampler of the normal distribution: exact (numpy Gaussian) or book_12 '
                  "(the book's sum of 12 uniforms). Ignored for triangular.",
                  choices=tuple(NORMAL_SAMPLERS)),
    ParameterSpec('odometry.min_translation', _DEFAULT.min_translation,
                  'Odometry model: below this translation (m) a motion counts as rotation in '
                  'place (delta_rot1 = 0).', 0.0, 1.0),
    ParameterSpec('odometry.fold_reverse', _DEFAULT.fold_reverse,
                  'Odometry model: take rotation noise from min(|rot|, pi - |rot|) so that '
                  'driving backwards is as noisy as forwards (AMCL).'),
    ParameterSpec('update_min_d', _DEFAULT.update_min_d,
                  'Odometry model: update once the robot moved more than this (m) since the '
                  'last update; 0 = on every motion.', 0.0, 100.0),
    ParameterSpec('update_min_a', _DEFAULT.update_min_a,
                  'Odometry model: update once the robot turned more than this (rad) since '
                  'the last update; >= pi means never by rotation alone.', 0.0, 2.0 * math.pi),
    ParameterSpec('velocity.source', _DEFAULT.velocity_source,
                  'Velocity model input: cmd_vel (commanded) or odom (measured twist of the '
                  'odometry message).', choices=VELOCITY_SOURCES),
    ParameterSpec('update_rate', _DEFAULT.update_rate,
                  'Velocity model: updates on the time grid k / update_rate (Hz); also the '
                  'rate of the timer that advances the grid when no message arrives.',
                  0.01, 1000.0),
    ParameterSpec('cmd_vel_timeout', _DEFAULT.cmd_vel_timeout,
                  'Velocity model: a command older than this (s) counts as a stop.',
                  0.0, 60.0),
    ParameterSpec('cmd_vel_stamped', False,
                  'Subscribe to cmd_vel as geometry_msgs/TwistStamped (header stamp) instead '
                  'of geometry_msgs/Twist (stamped on receipt with the node clock).',
                  read_only=True),
    ParameterSpec('num_particles', _DEFAULT.num_particles,
                  'Number of particles; a change resamples the current cloud uniformly.',
                  1, MAX_PARTICLES),
    ParameterSpec('initial_pose.x', float(_DEFAULT.initial_pose[0]),
                  'Mean x of the initial cloud (m, global_frame_id).'),
    ParameterSpec('initial_pose.y', float(_DEFAULT.initial_pose[1]),
                  'Mean y of the initial cloud (m, global_frame_id).'),
    ParameterSpec('initial_pose.yaw', float(_DEFAULT.initial_pose[2]),
                  'Mean yaw of the initial cloud (rad, wrapped into [-pi, pi)).'),
    ParameterSpec('initial_cov.xx', float(_DEFAULT.initial_cov[0]),
                  'Variance of x of the initial cloud (m^2).', 0.0, 1.0e4),
    ParameterSpec('initial_cov.yy', float(_DEFAULT.initial_cov[1]),
                  'Variance of y of the initial cloud (m^2).', 0.0, 1.0e4),
    ParameterSpec('initial_cov.aa', float(_DEFAULT.initial_cov[2]),
                  'Variance of yaw of the initial cloud (rad^2).', 0.0, 100.0),
    ParameterSpec('initial_pose_from_odom', _DEFAULT.initial_pose_from_odom,
                  'Centre the initial cloud (and ~/reset) on the latest odometry pose instead '
                  'of initial_pose.'),
    ParameterSpec('random_seed', _DEFAULT.random_seed,
                  'Seed of the random generator; negative = fresh entropy on every start.',
                  read_only=True),
    ParameterSpec('global_frame_id', 'odom',
                  'Frame of the cloud and of accepted initialpose messages.', read_only=True),
    ParameterSpec('max_published_poses', 0,
                  'Upper bound on the poses in one particlecloud message, thinned evenly '
                  '(0 = all). pose_estimate always uses every particle.', 0, MAX_PARTICLES),
    ParameterSpec('max_publish_rate', 0.0,
                  'Upper bound on the publishing rate (Hz, 0 = every update); an update inside '
                  'the window is published when the window ends, never dropped.', 0.0, 1000.0),
    ParameterSpec('fast_trig', _DEFAULT.fast_trig,
                  'Evaluate the cloud encoder\'s and the samplers\' trigonometry in float32 '
                  '(SIMD): 10 to 20 % faster cloud encoding (the float64 samplers are as '
                  'fast already); position steps change by less than 1e-6 of their length, '
                  'quaternions by less than 1.2e-7.'),
    ParameterSpec('odom_jump.max_distance', _DEFAULT.max_odom_jump_distance,
                  'A larger odometry step (m) in one message is a reset of the odometry: '
                  're-anchor, do not move the particles.', 0.001, 1.0e6),
    ParameterSpec('odom_jump.max_angle', _DEFAULT.max_odom_jump_angle,
                  'A larger odometry turn (rad) in one message is a reset of the odometry; '
                  '>= pi disables the angle check.', 0.001, 2.0 * math.pi),
)

PARAMETER_SPECS: Dict[str, ParameterSpec] = {spec.name: spec for spec in PARAMETERS}


def check_parameter(spec: ParameterSpec, value: Any) -> Any:
    """
    Return ``value`` converted to ``spec``'s type if legal, else raise ``ValueError``.

    An int is accepted for a float parameter (YAML ``1`` for ``1.0``); a bool is never a number.
    """
    kind = spec.kind
    if kind is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if type(value) is not kind:
        raise ValueError(f'{spec.name} must be of type {kind.__name__}, got '
                         f'{type(value).__name__} {value!r}')
    if kind is float and not math.isfinite(value):
        raise ValueError(f'{spec.name} must be finite, got {value}')
    if spec.low is not None and value < spec.low or spec.high is not None and value > spec.high:
        raise ValueError(f'{spec.name} must be in [{spec.low}, {spec.high}], got {value}')
    if spec.choices and value not in spec.choices:
        raise ValueError(f'{spec.name} must be one of {spec.choices}, got {value!r}')
    if kind is str and not spec.choices and (not value or '\x00' in value):
        raise ValueError(f'{spec.name} must be a non-empty string without NUL')
    return value


def check_parameters(values: Mapping[str, Any]) -> Dict[str, Any]:
    """
    Return every parameter's value (defaults filled in), each checked by its spec.

    Unknown names are ignored (other parts of a node may own them). Raises ``ValueError``.
    """
    checked = {spec.name: spec.default for spec in PARAMETERS}
    for name, value in values.items():
        if name in PARAMETER_SPECS:
            checked[name] = check_parameter(PARAMETER_SPECS[name], value)
    return checked


def engine_distribution(distribution: str, normal_sampler: str) -> str:
    """Map ``noise.distribution`` and ``noise.normal_sampler`` to the engine's distribution."""
    if distribution == 'triangular':
        return 'triangular'
    if distribution != 'normal' or normal_sampler not in NORMAL_SAMPLERS:
        raise ValueError(f'unknown noise setting {distribution!r} / {normal_sampler!r}')
    return NORMAL_SAMPLERS[normal_sampler]


def _alphas(values: Mapping[str, Any], prefix: str, count: int) -> Sequence[float]:
    return tuple(values[f'{prefix}.alpha{i + 1}'] for i in range(count))


def config_from_parameters(values: Mapping[str, Any]) -> PredictorConfig:
    """
    Build and validate the engine configuration from node parameter values.

    :param values: parameter name -> value (missing names take their defaults), e.g. the node's
        current values updated with a requested change, or the ``ros__parameters`` of a params
        file flattened with dots.
    :raises ValueError: naming the first illegal value (type, range, choice, or the engine's
        own :meth:`PredictorConfig.validate`).
    """
    v = check_parameters(values)
    config = PredictorConfig(
        model=v['model'],
        odometry_alphas=OdometryAlphas(*_alphas(v, 'odometry', 4)),
        velocity_alphas=VelocityAlphas(*_alphas(v, 'velocity', 6)),
        distribution=engine_distribution(v['noise.distribution'], v['noise.normal_sampler']),
        min_translation=v['odometry.min_translation'],
        fold_reverse=v['odometry.fold_reverse'],
        update_min_d=v['update_min_d'],
        update_min_a=v['update_min_a'],
        velocity_source=v['velocity.source'],
        update_rate=v['update_rate'],
        cmd_vel_timeout=v['cmd_vel_timeout'],
        num_particles=v['num_particles'],
        initial_pose=(v['initial_pose.x'], v['initial_pose.y'], v['initial_pose.yaw']),
        initial_cov=(v['initial_cov.xx'], v['initial_cov.yy'], v['initial_cov.aa']),
        initial_pose_from_odom=v['initial_pose_from_odom'],
        random_seed=v['random_seed'],
        max_odom_jump_distance=v['odom_jump.max_distance'],
        max_odom_jump_angle=v['odom_jump.max_angle'],
        fast_trig=v['fast_trig'],
    )
    return config.validate()
