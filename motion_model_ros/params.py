"""
The node's parameters, once: their table, their checks, and ROS 2 parameter files.

:data:`PARAMETERS` is the one table (name, default, meaning with units, range, mutability) that
the node declares, the offline mode and the calibration check against, and the README lists.
Parameter files are read exactly as rcl and rclpy read ``--params-file`` and ``-p``
(:func:`read_parameter_file`, :func:`parameters_for_node`, :func:`parameters_from_sources`) and
written with PyYAML (:func:`parameter_file_text`, :func:`write_parameter_file`), both checked
against the same specs, so a file this package writes is always one the node accepts.
"""

from dataclasses import dataclass
import difflib
import math
import os
from pathlib import Path
import re
import sys
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple, Union

from .core.alphas import OdometryAlphas, OmniAlphas, StationaryDiffusion, VelocityAlphas
from .core.noise import STUDENT_T, student_t
from .core.particles import MAX_PARTICLES
from .engine.config import MODELS, PredictorConfig, ROTATION_CENTER_OFFSET_MAX, VELOCITY_SOURCES
from .engine.corrections import InputCorrections, OFFSET_MAX, SCALE_RANGE, TURN_SLOWDOWN_MAX
from .errors import one_line, ToolError

PathLike = Union[str, 'os.PathLike[str]']
#: The node's name: the params-file section that applies besides ``/**``.
DEFAULT_NODE_NAME = 'motion_model'
#: Parameters every rclpy node declares; accepted in parameter files and ignored offline.
RCLPY_PARAMETERS = ('use_sim_time', 'start_type_description_service')
#: Parameters of the lifecycle node itself, not of the prediction (``autostart``, see
#: :mod:`motion_model_ros.ros.node`); accepted in parameter files and ignored offline.
NODE_PARAMETERS = ('autostart',)
#: The largest alpha the node accepts and the calibration fits (its fit bound): any calibrated
#: file loads. Larger noise than this (a standard deviation 30 times the motion) is no model.
ALPHA_MAX = 1.0e3


class ParameterError(ToolError, ValueError):
    """A parameter file, rule or value the node would refuse: one line, exit code 2."""


# --- the table -------------------------------------------------------------------------------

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
_OMNI_ALPHA_UNITS = ('rad^2/rad^2: rotation noise from rotation',
                     'rad^2/m^2: rotation noise from translation',
                     'm^2/m^2: noise along the step from translation',
                     'm^2/rad^2: noise along the step, and (Nav2) across it, from rotation',
                     'm^2/m^2: noise across the step (strafe) from translation')
#: The book's name of the exact sampler and of the 12-uniform sum (Table 5.4).
NORMAL_SAMPLERS = {'exact': 'normal', 'book_12': 'normal_12'}
NOISE_DISTRIBUTIONS = ('normal', 'triangular', STUDENT_T)
#: (noise.distribution, noise.normal_sampler) of each engine distribution
_NOISE_PARAMETERS = {'normal': ('normal', 'exact'), 'normal_12': ('normal', 'book_12'),
                     'triangular': ('triangular', 'exact')}
_NOISE_DEFAULTS = _NOISE_PARAMETERS[_DEFAULT.distribution]
#: Legal degrees of freedom of the Student-t (its variance is infinite at 2 and below; above
#: 1000 it is the normal to within 0.1 %). The calibration clips its fit into this range.
STUDENT_T_DOF_RANGE = (2.1, 1000.0)

PARAMETERS: Tuple[ParameterSpec, ...] = (
    ParameterSpec('model', _DEFAULT.model,
                  'Motion model: odometry (Table 5.6, from nav_msgs/Odometry poses), velocity '
                  "(Table 5.3, from velocity commands or the odometry twist), omni (Nav2's "
                  'OmniMotionModel for holonomic bases, from odometry poses) or stationary '
                  "(Beluga's: the cloud does not move but diffuses with time).",
                  choices=tuple(MODELS)),
    *(ParameterSpec(f'odometry.alpha{i + 1}', value,
                    f'Odometry model alpha{i + 1} ({_ODOM_ALPHA_UNITS[i]}), >= 0.',
                    0.0, ALPHA_MAX)
      for i, value in enumerate(_DEFAULT.odometry_alphas.as_tuple())),
    *(ParameterSpec(f'velocity.alpha{i + 1}', value,
                    f'Velocity model alpha{i + 1} ({_VEL_ALPHA_UNITS[i]}), >= 0.',
                    0.0, ALPHA_MAX)
      for i, value in enumerate(_DEFAULT.velocity_alphas.as_tuple())),
    *(ParameterSpec(f'omni.alpha{i + 1}', value,
                    f'Omni model alpha{i + 1} ({_OMNI_ALPHA_UNITS[i]}), >= 0.',
                    0.0, ALPHA_MAX)
      for i, value in enumerate(_DEFAULT.omni_alphas.as_tuple()[:5])),
    ParameterSpec('omni.separate_strafe_alpha', _DEFAULT.omni_alphas.alpha6 is not None,
                  'Omni model: take the strafe noise from rotation from omni.alpha6 instead of '
                  "reusing alpha4 as Nav2 does (false: Nav2's form)."),
    ParameterSpec('omni.alpha6', 0.2,
                  'Omni model alpha6 (m^2/rad^2: noise across the step from rotation), >= 0; '
                  'used only with omni.separate_strafe_alpha.', 0.0, ALPHA_MAX),
    ParameterSpec('omni.min_translation', _DEFAULT.omni_min_translation,
                  'Omni model with omni.separate_strafe_alpha: at or below this step (m) the '
                  "noise axes are the particle's heading instead of the step's bearing.",
                  0.0, 1.0),
    ParameterSpec('stationary.diffusion_x', _DEFAULT.stationary_diffusion.x,
                  "Stationary model: variance added per second along each particle's heading "
                  '(m^2/s; the standard deviation after T s is sqrt(value T)).', 0.0, 100.0),
    ParameterSpec('stationary.diffusion_y', _DEFAULT.stationary_diffusion.y,
                  "Stationary model: variance added per second across each particle's "
                  'heading (m^2/s).', 0.0, 100.0),
    ParameterSpec('stationary.diffusion_theta', _DEFAULT.stationary_diffusion.theta,
                  'Stationary model: variance of the heading added per second (rad^2/s).',
                  0.0, 100.0),
    ParameterSpec('velocity.stop_diffusion_position', _DEFAULT.stop_diffusion.x,
                  'Velocity model: variance added per second along and across the heading '
                  'right after a command stops (m^2/s), decaying with time constant '
                  'velocity.stop_diffusion_decay: a robot settling after a stop; 0 = the '
                  "book's model (at rest the cloud does not move).", 0.0, 100.0),
    ParameterSpec('velocity.stop_diffusion_theta', _DEFAULT.stop_diffusion.theta,
                  'Velocity model: variance of the heading added per second right after a '
                  'command stops (rad^2/s), decaying alike; 0 = none.', 0.0, 100.0),
    ParameterSpec('velocity.stop_diffusion_decay', _DEFAULT.stop_diffusion_decay,
                  'Velocity model: time constant (s) of the decay of the noise after a stop '
                  '(all of it adds up to the rates times this); it ends 14 time constants '
                  'after the stop.', 0.001, 60.0),
    ParameterSpec('noise.distribution', _NOISE_DEFAULTS[0],
                  'Error distribution of every model: normal or triangular (Table 5.4), or '
                  'student_t (heavy-tailed, of the variance the alphas give, with '
                  'noise.student_t_dof degrees of freedom).',
                  choices=NOISE_DISTRIBUTIONS),
    ParameterSpec('noise.student_t_dof', 5.0,
                  'Degrees of freedom of the student_t distribution (> 2; smaller is '
                  'heavier-tailed). Ignored for normal and triangular.',
                  *STUDENT_T_DOF_RANGE),
    ParameterSpec('noise.normal_sampler', _NOISE_DEFAULTS[1],
                  'Sampler of the normal distribution: exact (numpy Gaussian) or book_12 '
                  "(the book's sum of 12 uniforms). Ignored for triangular.",
                  choices=tuple(NORMAL_SAMPLERS)),
    ParameterSpec('odometry.translation_scale', _DEFAULT.input_corrections.translation_scale,
                  "Odometry model: factor on the odometry increment's translation before the "
                  'model (a systematic scale error the calibration found; 1 = none).',
                  *SCALE_RANGE),
    ParameterSpec('odometry.rotation_scale', _DEFAULT.input_corrections.rotation_scale,
                  "Odometry model: factor on the odometry increment's rotation before the "
                  'model (1 = none).', *SCALE_RANGE),
    ParameterSpec('velocity.v_scale', _DEFAULT.input_corrections.v_scale,
                  'Velocity model: v becomes v_scale v + v_offset before the model (a full '
                  'stop stays a stop; 1 = none).', *SCALE_RANGE),
    ParameterSpec('velocity.v_offset', _DEFAULT.input_corrections.v_offset,
                  'Velocity model: offset added to v (m/s) of a command that is not a full '
                  'stop (0 = none).', -OFFSET_MAX, OFFSET_MAX),
    ParameterSpec('velocity.omega_scale', _DEFAULT.input_corrections.omega_scale,
                  'Velocity model: omega becomes omega_scale omega + omega_offset before the '
                  'model (1 = none).', *SCALE_RANGE),
    ParameterSpec('velocity.omega_offset', _DEFAULT.input_corrections.omega_offset,
                  'Velocity model: offset added to omega (rad/s) of a command that is not a '
                  'full stop (0 = none).', -OFFSET_MAX, OFFSET_MAX),
    ParameterSpec('velocity.turn_slowdown', _DEFAULT.input_corrections.turn_slowdown,
                  'Velocity model: forward speed (m/s) the robot loses per rad/s of commanded '
                  'turn rate, taken off the magnitude of v_scale v + v_offset (never below 0, '
                  'so a turn does not reverse the robot; 0 = none).', -TURN_SLOWDOWN_MAX,
                  TURN_SLOWDOWN_MAX),
    ParameterSpec('odometry.min_translation', _DEFAULT.min_translation,
                  'Odometry model: below this translation (m) a motion counts as rotation in '
                  'place (delta_rot1 = 0).', 0.0, 1.0),
    ParameterSpec('odometry.fold_reverse', _DEFAULT.fold_reverse,
                  'Odometry model: take rotation noise from min(|rot|, pi - |rot|) so that '
                  'driving backwards is as noisy as forwards (AMCL).'),
    ParameterSpec('odometry.rotation_center_offset', _DEFAULT.rotation_center_offset,
                  'Odometry model: the heading error of a motion turns about the point this far '
                  "ahead on the robot's x axis (m), so that turning in place spreads sideways "
                  "too; 0 = the book's form.", -ROTATION_CENTER_OFFSET_MAX,
                  ROTATION_CENTER_OFFSET_MAX),
    ParameterSpec('update_min_d', _DEFAULT.update_min_d,
                  'Odometry and omni models: update once the robot moved more than this (m) '
                  'since the last update; 0 = on every motion.', 0.0, 100.0),
    ParameterSpec('update_min_a', _DEFAULT.update_min_a,
                  'Odometry and omni models: update once the robot turned more than this (rad) '
                  'since the last update; >= pi means never by rotation alone.',
                  0.0, 2.0 * math.pi),
    ParameterSpec('velocity.source', _DEFAULT.velocity_source,
                  'Velocity model input: cmd_vel (commanded) or odom (measured twist of the '
                  'odometry message).', choices=VELOCITY_SOURCES),
    ParameterSpec('update_rate', _DEFAULT.update_rate,
                  'Velocity and stationary models: updates on the time grid k / update_rate '
                  '(Hz); also the rate of the timer that advances the grid when no message '
                  'arrives.',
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
                  'of initial_pose; until the first one the cloud waits (no velocity command '
                  'moves it, nothing is published).'),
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
    ParameterSpec('coalesce_backlog', 2,
                  'Messages queued together on odom or cmd_vel (the node fell behind) at which '
                  'they are handled as one update and one cloud, with all of their motion; '
                  '2 = any backlog, so the latency stays bounded; 0 = never, one update per '
                  'message (the offline mode, which handles every message, byte for byte); '
                  '1 is the same as 2; at most the odom queue depth (20). A coalesced update is '
                  'one step of the model over the whole backlog: its noise is drawn once, as '
                  'for an update gated by update_min_d. Ignored offline.', 0, 20),
    ParameterSpec('fast_trig', _DEFAULT.fast_trig,
                  "Evaluate the cloud encoder's and the samplers' trigonometry in float32 "
                  '(SIMD cos and sin): cloud encoding 17-19 against 24-26 ns a pose, samplers '
                  '4 % faster (measured); '
                  'position steps change by less than 1e-6 of their length, quaternions by '
                  'less than 1.2e-7.'),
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
    if (spec.low is not None and value < spec.low) or (spec.high is not None
                                                       and value > spec.high):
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


def engine_distribution(distribution: str, normal_sampler: str,
                        student_t_dof: float = 5.0) -> str:
    """
    Map the noise parameters to the engine's distribution name.

    ``noise.distribution``, ``noise.normal_sampler`` and ``noise.student_t_dof`` give
    ``'normal'``, ``'normal_12'``, ``'triangular'`` or ``'student_t:<nu>'``.
    """
    if distribution == 'triangular':
        return 'triangular'
    if distribution == STUDENT_T:
        low, high = STUDENT_T_DOF_RANGE
        if not low <= student_t_dof <= high:
            raise ValueError(f'noise.student_t_dof must be in [{low}, {high}], '
                             f'got {student_t_dof}')
        return student_t(student_t_dof)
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
        omni_alphas=OmniAlphas(*_alphas(v, 'omni', 5),
                               v['omni.alpha6'] if v['omni.separate_strafe_alpha'] else None),
        omni_min_translation=v['omni.min_translation'],
        stationary_diffusion=StationaryDiffusion(v['stationary.diffusion_x'],
                                                 v['stationary.diffusion_y'],
                                                 v['stationary.diffusion_theta']),
        stop_diffusion=StationaryDiffusion(v['velocity.stop_diffusion_position'],
                                           v['velocity.stop_diffusion_position'],
                                           v['velocity.stop_diffusion_theta']),
        stop_diffusion_decay=v['velocity.stop_diffusion_decay'],
        distribution=engine_distribution(v['noise.distribution'], v['noise.normal_sampler'],
                                         v['noise.student_t_dof']),
        min_translation=v['odometry.min_translation'],
        fold_reverse=v['odometry.fold_reverse'],
        rotation_center_offset=v['odometry.rotation_center_offset'],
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
        input_corrections=InputCorrections(
            v['odometry.translation_scale'], v['odometry.rotation_scale'], v['velocity.v_scale'],
            v['velocity.v_offset'], v['velocity.omega_scale'], v['velocity.omega_offset'],
            v['velocity.turn_slowdown']),
    )
    return config.validate()


# --- reading parameter files as rcl does ----------------------------------------------------


_INT = re.compile(r'[+-]?(?:0[xX][0-9a-fA-F]+|0[0-7]*|[1-9][0-9]*)\Z')
_DECIMAL_FLOAT = re.compile(
    r'[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?\Z')
_HEX_FLOAT = re.compile(
    r'[+-]?0[xX](?:[0-9a-fA-F]+\.?[0-9a-fA-F]*|\.[0-9a-fA-F]+)(?:[pP][+-]?[0-9]+)?\Z')
_SPECIAL_FLOAT = re.compile(r'[+-]?(?:inf|infinity|nan)\Z', re.IGNORECASE)
_TRUE = ('Y', 'y', 'yes', 'Yes', 'YES', 'true', 'True', 'TRUE', 'on', 'On', 'ON')
_FALSE = ('N', 'n', 'no', 'No', 'NO', 'false', 'False', 'FALSE', 'off', 'Off', 'OFF')
_YAML_SPECIALS = {'.nan': math.nan, '.NaN': math.nan, '.NAN': math.nan,
                  **{f'{sign}.{inf}': (-math.inf if sign == '-' else math.inf)
                     for sign in ('', '+', '-') for inf in ('inf', 'Inf', 'INF')}}
_INT64 = 2 ** 63


def scalar_value(text: str, quoted: bool) -> Any:
    """
    Return the value of one YAML scalar as rcl's parameter parser types it.

    Quoted scalars are strings. Plain ones are, in this order: bool (``true``, ``yes``,
    ``on``, ``y``, ... in rcl's spellings), int (C ``strtol`` base 0: ``0x1f`` hex, ``017``
    octal; beyond int64 it is not an int), float (C ``strtod``, and YAML's ``.inf``/``.nan``;
    an overflowing or underflowing literal is not a float), else a string. So ``1e-3`` is a
    float (PyYAML would make it a string) and ``1`` is an int (a float parameter accepts it).

    :raises ParameterError: an empty plain scalar (rcl: "No value").
    """
    if quoted:
        return text
    if text == '':
        raise ParameterError('a parameter has no value')
    if text in _TRUE:
        return True
    if text in _FALSE:
        return False
    if _INT.match(text):
        body = text.lstrip('+-')
        if body[:2] in ('0x', '0X'):
            value = int(body, 16)
        elif len(body) > 1 and body.startswith('0'):
            value = int(body, 8)
        else:
            value = int(body)
        if text.startswith('-'):
            value = -value
        if -_INT64 <= value < _INT64:
            return value  # else strtol overflows (ERANGE): try a float
    if text in _YAML_SPECIALS:
        return _YAML_SPECIALS[text]
    value = None
    if _DECIMAL_FLOAT.match(text) or _SPECIAL_FLOAT.match(text):
        value = float(text)
    elif _HEX_FLOAT.match(text):
        sign = -1.0 if text.startswith('-') else 1.0
        value = sign * float.fromhex(text.lstrip('+-'))
    if value is not None:
        mantissa = re.split(r'[eEpP]', text.lstrip('+-'))[0]
        digits = mantissa[2:] if mantissa[:2] in ('0x', '0X') else mantissa
        overflow = math.isinf(value) and not _SPECIAL_FLOAT.match(text)
        underflow = (abs(value) < sys.float_info.min and any(c not in '0.' for c in digits))
        if not (overflow or underflow):  # strtod reports ERANGE: rcl then keeps a string
            return value
    return text


#: The params-file section that applies to every node.
WILDCARD = '/**'


def _yaml_module() -> Any:
    try:
        import yaml
        return yaml
    except ImportError:  # pragma: no cover - ROS installs PyYAML; rosbags brings ruamel
        return None


def _compose(text: str, what: str) -> Any:
    """Return the YAML node tree of ``text`` (node objects with ``style`` and ``value``)."""
    yaml = _yaml_module()
    try:
        if yaml is not None:
            return yaml.compose(text, Loader=getattr(yaml, 'CSafeLoader', yaml.SafeLoader))
        from ruamel.yaml import YAML
        return YAML(typ='safe', pure=True).compose(text)
    except Exception as exc:  # noqa: B902 - any YAML syntax error
        raise ParameterError(f'cannot parse {what}: {one_line(exc)}') from None


def _node_kind(node: Any) -> str:
    name = type(node).__name__
    return {'ScalarNode': 'scalar', 'SequenceNode': 'sequence',
            'MappingNode': 'mapping'}.get(name, name)


def _node_value(node: Any, what: str) -> Any:
    kind = _node_kind(node)
    if kind == 'scalar':
        return scalar_value(node.value, node.style in ("'", '"'))
    if kind == 'sequence':
        return [_node_value(item, what) for item in node.value]
    raise ParameterError(f'{what}: a parameter value must be a scalar or a list')


def _flatten(node: Any, prefix: str, out: Dict[str, Any], what: str) -> None:
    for key, value in node.value:
        name = f'{prefix}.{key.value}' if prefix else str(key.value)
        if _node_kind(value) == 'mapping':
            _flatten(value, name, out, what)
        else:
            try:
                out[name] = _node_value(value, what)
            except ParameterError as exc:
                raise ParameterError(f'{what}, parameter {name}: {exc}') from None


def read_parameter_file(path: PathLike) -> List[Tuple[str, Dict[str, Any]]]:
    """
    Read a ROS 2 parameter file into ``[(node name, {flattened name: value})]``.

    The layout is rcl's: node names (``/**``, ``motion_model``, ``/ns/motion_model``, or nested
    namespace keys) map to ``ros__parameters``, whose nested keys are joined with dots
    (``odometry: {alpha1: 0.2}`` is ``odometry.alpha1``). Node names get a leading ``/`` as
    rclpy gives them. Values are typed by :func:`scalar_value`.

    :raises ParameterError: unreadable file, YAML error, or a layout rcl rejects.
    """
    path = Path(path)
    what = f'parameter file {str(path)!r}'
    try:
        text = path.read_text(encoding='utf-8')
    except (OSError, UnicodeDecodeError) as exc:
        raise ParameterError(f'cannot read {what}: {one_line(exc)}') from None
    root = _compose(text, what)
    if root is None:
        return []
    if _node_kind(root) != 'mapping':
        raise ParameterError(f'{what}: expected a mapping of node names to ros__parameters')
    sections: List[Tuple[str, Dict[str, Any]]] = []

    def walk(node: Any, names: List[str]) -> None:
        for key, value in node.value:
            if _node_kind(key) != 'scalar':
                raise ParameterError(f'{what}: a node name must be a string')
            if key.value == 'ros__parameters':
                if not names:
                    raise ParameterError(f'{what}: ros__parameters must be under a node name')
                if _node_kind(value) != 'mapping':
                    raise ParameterError(f'{what}: ros__parameters of {"/".join(names)} must '
                                         'be a mapping')
                params: Dict[str, Any] = {}
                _flatten(value, '', params, what)
                name = '/'.join(n.strip('/') for n in names if n.strip('/'))
                sections.append(('/' + name, params))
            elif _node_kind(value) == 'mapping':
                walk(value, names + [str(key.value)])
            else:
                raise ParameterError(f'{what}: {key.value!r} is neither a node name with '
                                     'ros__parameters nor ros__parameters')

    walk(root, [])
    return sections


def parse_parameter_rule(rule: str) -> Tuple[str, Any]:
    """
    Parse one ``-p name:=value`` rule (``value`` is YAML, typed by :func:`scalar_value`).

    :raises ParameterError: no ``:=``, an empty name, or a value that is a mapping.
    """
    name, separator, text = rule.partition(':=')
    if not separator or not name.strip():
        raise ParameterError(f'-p {rule!r} is not of the form name:=value')
    node = _compose(text, f'the value of -p {rule!r}')
    if node is None:
        raise ParameterError(f'-p {rule!r} has no value')
    return name.strip(), _node_value(node, f'-p {rule!r}')


def parameters_from_sources(sources: Sequence[Tuple[str, str]],
                            node_name: str = DEFAULT_NODE_NAME) -> Dict[str, Any]:
    """
    Merge parameter files and ``-p`` rules as rclpy does for a node named ``node_name``.

    :param sources: ``('file', path)`` and ``('param', 'name:=value')`` in command-line order.
    :param node_name: the node's name, optionally with its namespace (``/robot1/motion_model``).

    rcl collects the files and the ``-p`` rules in command-line order (a later value replaces an
    earlier one); ``-p`` rules count as ``/**``. rclpy then takes the ``/**`` values and lets
    the section of the node's fully qualified name override them, so a file's
    ``motion_model:`` section wins even over a later ``-p``. Sections of other nodes are
    ignored, as the node ignores them.

    :returns: ``{name: value}`` of everything given (not checked: see :func:`resolve_parameters`).
    """
    sections: List[Tuple[str, Dict[str, Any]]] = []
    for kind, text in sources:
        if kind == 'file':
            sections += read_parameter_file(text)
        elif kind == 'param':
            name, value = parse_parameter_rule(text)
            sections.append((WILDCARD, {name: value}))
        else:
            raise ValueError(f'unknown parameter source kind {kind!r}')
    return parameters_for_node(sections, node_name)


def parameters_for_node(sections: Sequence[Tuple[str, Mapping[str, Any]]],
                        node_name: str = DEFAULT_NODE_NAME) -> Dict[str, Any]:
    """
    Return the values that apply to the node ``node_name`` from ``(node pattern, values)``.

    rclpy's precedence: the ``/**`` values in order (a later one replaces an earlier one),
    then the section of the node's fully qualified name (``/motion_model``, or with its
    namespace), which wins over every ``/**`` value. Other sections are ignored.

    :param sections: what :func:`read_parameter_file` returns, possibly of several files.
    :param node_name: the node's name, optionally with its namespace.
    """
    fqn = '/' + node_name.strip('/')
    wildcard: Dict[str, Any] = {}
    specific: Dict[str, Any] = {}
    for name, params in sections:
        if name == WILDCARD:
            wildcard.update(params)
        elif name == fqn:
            specific.update(params)
    values = dict(wildcard)
    values.update(specific)
    return values


def resolve_parameters(values: Mapping[str, Any]) -> Dict[str, Any]:
    """
    Check parameter values as the node does and return all of them, defaults filled in.

    Unlike the node, which ignores overrides it did not declare, an unknown name is an error
    (``use_sim_time`` and the other parameters every rclpy node has are accepted and ignored).
    The whole set is validated by :func:`config_from_parameters`.

    :raises ParameterError: an unknown name, or an illegal value (type, range, combination).
    """
    unknown = [name for name in values if name not in PARAMETER_SPECS
               and name not in RCLPY_PARAMETERS and name not in NODE_PARAMETERS]
    if unknown:
        hints = []
        guessed = True
        for name in unknown:
            close = difflib.get_close_matches(name, list(PARAMETER_SPECS), 1)
            hints.append(f'{name!r}' + (f' (did you mean {close[0]!r}?)' if close else ''))
            guessed = guessed and bool(close)
        names = ', '.join(spec.name for spec in PARAMETERS)
        raise ParameterError(f'unknown parameter{"s" if len(unknown) > 1 else ""} '
                             f'{", ".join(hints)}'
                             + ('' if guessed else f'; the node has: {names}'))
    known = {name: value for name, value in values.items()
             if name in PARAMETER_SPECS}
    try:
        config_from_parameters(known)
        return check_parameters(known)
    except ValueError as exc:
        raise ParameterError(f'invalid parameters: {exc}') from None


# --- writing parameter files ----------------------------------------------------------------

def parameter_file_text(values: Mapping[str, Any], node_name: str = WILDCARD,
                        comments: Sequence[str] = ()) -> str:
    """
    Return a ROS 2 parameter file that sets ``values`` for ``node_name`` (default ``/**``).

    Every name must be one of :data:`PARAMETERS` and every value legal for it
    (:func:`check_parameter`); dotted names nest (``odometry.alpha1`` is ``odometry:
    alpha1:``), in the order given. Written by PyYAML's ``safe_dump``, read back by
    :func:`read_parameter_file` (and by rcl) to the same values.

    :param comments: lines written first, each as a ``#`` comment.
    :raises ParameterError: an unknown name or an illegal value.
    """
    unknown = [name for name in values if name not in PARAMETER_SPECS]
    if unknown:
        raise ParameterError(f'not parameters of the node: {", ".join(unknown)}')
    tree: Dict[str, Any] = {}
    for name, value in values.items():
        try:
            checked = check_parameter(PARAMETER_SPECS[name], value)
        except ValueError as exc:
            raise ParameterError(str(exc)) from None
        *groups, leaf = name.split('.')
        branch = tree
        for group in groups:
            branch = branch.setdefault(group, {})
        branch[leaf] = checked
    import yaml
    body = yaml.safe_dump({node_name: {'ros__parameters': tree}}, sort_keys=False,
                          default_flow_style=False, allow_unicode=True)
    header = ''.join(f'# {line}\n' if line else '#\n' for text in comments
                     for line in text.splitlines() or [''])
    return header + body


def write_parameter_file(path: PathLike, values: Mapping[str, Any],
                         node_name: str = WILDCARD, comments: Sequence[str] = (),
                         overwrite: bool = False) -> Path:
    """
    Write :func:`parameter_file_text` to ``path`` (whole or not at all); return the path.

    :raises ParameterError: bad values, ``path`` exists (without ``overwrite``), or it cannot
        be written.
    """
    target = Path(path)
    text = parameter_file_text(values, node_name, comments)
    if target.exists() and not overwrite:
        raise ParameterError(f'parameter file {str(target)!r} already exists (use --overwrite)')
    partial = target.with_name(f'.{target.name}.partial-{os.getpid()}')
    try:
        partial.write_text(text, encoding='utf-8')
        os.replace(partial, target)
    except OSError as exc:
        partial.unlink(missing_ok=True)
        raise ParameterError(f'cannot write parameter file {str(target)!r}: '
                             f'{one_line(exc)}') from None
    return target
