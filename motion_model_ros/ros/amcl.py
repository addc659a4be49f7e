"""
Nav2 AMCL parameter files: their motion-model parameters mapped onto ours (ROS-free).

``motion_model_node --ros-args --params-file nav2_params.yaml -r __node:=amcl`` gives the node
the ``amcl:`` section of a Nav2 parameter file. :func:`translate_amcl_parameters` turns those
overrides into ours, and says what it did: nothing is dropped in silence.

==================================  =========================  ===============================
AMCL parameter                      ours                       mapping
==================================  =========================  ===============================
``robot_model_type``                ``model``                  ``nav2_amcl::DifferentialMotion
                                                               Model``, ``differential``,
                                                               ROS 1 ``diff``,
                                                               ``diff-corrected``: odometry;
                                                               ``nav2_amcl::OmniMotionModel``,
                                                               ``omnidirectional``, ROS 1
                                                               ``omni``, ``omni-corrected``:
                                                               omni
``alpha1`` .. ``alpha4``            ``odometry.alpha1..4``     differential model (``alpha5``
                                                               is then unused, and said so)
``alpha1`` .. ``alpha5``            ``omni.alpha1..5``         omni model; ROS 1 omni names
                                                               swap ``alpha1`` and ``alpha4``
``max_particles``                   ``num_particles``          same number (no KLD sampling:
                                                               the cloud size is fixed)
``update_min_d``, ``update_min_a``  same names                 same meaning (m, rad)
``global_frame_id``                 same name                  frame of the cloud
``set_initial_pose``                ``initial_pose_from_odom`` ``true``: start at
                                                               ``initial_pose.*`` (``false``);
                                                               ``false``: our default
``initial_pose.x/y/yaw``            same names                 m, m, rad (``initial_pose.z``
                                                               is ignored: 2-D)
``random_seed``                     same name                  seed (negative: fresh entropy)
==================================  =========================  ===============================

Every other AMCL parameter (laser, beam skipping, recovery, KLD, TF and map settings) is
reported once at start as ignored, because it is not a motion-model parameter. A name that
is neither ours, nor AMCL's, nor one of ROS's own (``use_sim_time``, ``qos_overrides.*``) is
reported as unknown. Where an AMCL name and ours set the same thing, ours wins, and the
report says so. The ROS 1 model names ``diff`` and ``omni`` (the models before the 2013 fix
of ros-planning/navigation issue 20) took the variance for the standard deviation, so their
alphas mean something else: they map to the corrected models with a warning.
"""

from dataclasses import dataclass, field
from typing import Any, Callable, Collection, Dict, List, Mapping, MutableMapping, Optional, Tuple

from ..params import NODE_PARAMETERS, RCLPY_PARAMETERS

#: robot_model_type values: (our model, numbering of the omni alphas, what to warn about)
ROBOT_MODEL_TYPES: Dict[str, Tuple[str, str, str]] = {
    'nav2_amcl::DifferentialMotionModel': ('odometry', 'nav2', ''),
    'nav2_amcl::OmniMotionModel': ('omni', 'nav2', ''),
    'differential': ('odometry', 'nav2', ''),  # Nav2 Foxy and Galactic
    'omnidirectional': ('omni', 'nav2', ''),
    'diff-corrected': ('odometry', 'ros1', ''),
    'omni-corrected': ('omni', 'ros1', ''),
    'diff': ('odometry', 'ros1', 'uncorrected'),
    'omni': ('omni', 'ros1', 'uncorrected'),
}
AMCL_MODEL_PARAMETER = 'robot_model_type'
AMCL_ALPHAS = tuple(f'alpha{i}' for i in range(1, 6))

#: AMCL names mapped one to one onto ours (same meaning and unit).
DIRECT = {
    'max_particles': 'num_particles',
    'update_min_d': 'update_min_d',
    'update_min_a': 'update_min_a',
    'global_frame_id': 'global_frame_id',
    'initial_pose.x': 'initial_pose.x',
    'initial_pose.y': 'initial_pose.y',
    'initial_pose.yaw': 'initial_pose.yaw',
    'random_seed': 'random_seed',
}

#: Nav2 AMCL's other parameters (nav2_amcl/src/amcl_node.cpp) and its lifecycle node's: not
#: motion-model parameters, so ignored here (said once, at start).
IGNORED = frozenset((
    'always_reset_initial_pose', 'base_frame_id', 'beam_skip_distance',
    'beam_skip_error_threshold', 'beam_skip_threshold', 'do_beamskip', 'first_map_only',
    'freespace_downsampling', 'initial_pose.z', 'initialize_at_saved_pose', 'lambda_short',
    'laser_likelihood_max_dist', 'laser_max_range', 'laser_min_range', 'laser_model_type',
    'map_topic', 'max_beams', 'min_particles', 'odom_frame_id', 'pf_err', 'pf_z',
    'recovery_alpha_fast', 'recovery_alpha_slow', 'resample_interval', 'save_pose_rate',
    'saved_pose_filepath', 'scan_topic', 'sigma_hit', 'tf_broadcast', 'transform_tolerance',
    'z_hit', 'z_max', 'z_rand', 'z_short', 'allow_parameter_qos_overrides',
    'bond_heartbeat_period', 'bond_disable_heartbeat_timeout', 'introspection_mode',
    'service_introspection_mode',
))

#: Parameters that rclpy itself or the lifecycle node handle (never reported as unknown).
ROS_PARAMETERS = frozenset(RCLPY_PARAMETERS + NODE_PARAMETERS)
ROS_PREFIXES = ('qos_overrides.',)


@dataclass
class AmclTranslation:
    """The outcome of :func:`translate_amcl_parameters`."""

    #: our parameter name -> value, to apply as this node's overrides
    values: Dict[str, Any] = field(default_factory=dict)
    #: (AMCL name, our name, value as given) of every mapped parameter
    mapped: List[Tuple[str, str, Any]] = field(default_factory=list)
    #: (AMCL name, our name) where our name was given too, and won
    overridden: List[Tuple[str, str]] = field(default_factory=list)
    #: AMCL parameters that have no meaning for a motion model
    ignored: List[str] = field(default_factory=list)
    #: names that are neither ours, nor AMCL's, nor ROS's
    unknown: List[str] = field(default_factory=list)
    #: other things worth a warning (ROS 1 uncorrected models, unused alpha5)
    warnings: List[str] = field(default_factory=list)

    def messages(self) -> List[Tuple[str, str]]:
        """Return the ``(level, text)`` lines to log once at start (level info or warn)."""
        lines: List[Tuple[str, str]] = []
        if self.mapped:
            lines.append(('info', 'AMCL parameters mapped: ' + ', '.join(
                f'{amcl} -> {ours}' for amcl, ours, _ in self.mapped)))
        for amcl, ours in self.overridden:
            lines.append(('warn', f'both AMCL {amcl} and {ours} are set: {ours} wins'))
        lines.extend(('warn', text) for text in self.warnings)
        if self.ignored:
            lines.append(('warn', 'AMCL parameters ignored (not motion-model parameters): '
                          + ', '.join(sorted(self.ignored))))
        if self.unknown:
            lines.append(('warn', "unknown parameters ignored (neither this node's nor "
                          "AMCL's): " + ', '.join(sorted(self.unknown))))
        return lines


def _model_of(value: Any) -> Tuple[str, str, str]:
    if not isinstance(value, str) or value not in ROBOT_MODEL_TYPES:
        raise ValueError(f'{AMCL_MODEL_PARAMETER} must be one of '
                         f'{", ".join(ROBOT_MODEL_TYPES)}; got {value!r}')
    return ROBOT_MODEL_TYPES[value]


def _set(result: AmclTranslation, overrides: Mapping[str, Any], amcl: str, ours: str,
         value: Any) -> None:
    """Map ``amcl`` onto ``ours`` unless ``ours`` is given too (then ours wins)."""
    if ours in overrides:
        result.overridden.append((amcl, ours))
    else:
        result.values[ours] = value
        result.mapped.append((amcl, ours, overrides[amcl]))


def translate_amcl_parameters(overrides: Mapping[str, Any],
                              ours: Collection[str]) -> AmclTranslation:
    """
    Map the AMCL parameters among ``overrides`` onto ours; classify every other name.

    :param overrides: parameter name -> value given to this node (params file, ``-p``),
        names flattened with dots (``initial_pose.x``).
    :param ours: the names of this node's own parameters.
    :return: the values to use for our parameters (only those that AMCL names set) and the
        report; our own names among ``overrides`` are left to the caller, unchanged.
    :raises ValueError: for a ``robot_model_type`` that names no model we have, or a value of
        the wrong type for the parameter it maps onto (e.g. a string ``max_particles``).
    """
    result = AmclTranslation()
    model: Optional[Tuple[str, str, str]] = None
    if AMCL_MODEL_PARAMETER in overrides:
        model = _model_of(overrides[AMCL_MODEL_PARAMETER])
        _set(result, overrides, AMCL_MODEL_PARAMETER, 'model', model[0])
        if model[2] == 'uncorrected':
            result.warnings.append(
                f"{AMCL_MODEL_PARAMETER} {overrides[AMCL_MODEL_PARAMETER]!r} is ROS 1's "
                'uncorrected model, which took the variance for the standard deviation '
                '(ros-planning/navigation issue 20): its alphas mean something else here, '
                'retune them (mapped to the corrected model)')
    if model is not None:
        target, numbering = model[0], model[1]
    else:  # AMCL's default model, unless our own model parameter says omni
        target = 'omni' if overrides.get('model') == 'omni' else 'odometry'
        numbering = 'nav2'
    for name in (name for name in AMCL_ALPHAS if name in overrides):
        index = int(name[-1])
        if target == 'odometry' and index == 5:
            result.warnings.append('AMCL alpha5 is only used by the omni model: ignored for '
                                   'the differential (odometry) model')
            continue
        if target == 'omni' and numbering == 'ros1':
            index = {1: 4, 4: 1}.get(index, index)
        _set(result, overrides, name, f'{target}.alpha{index}', _number(name, overrides[name]))
    if target == 'omni' and numbering == 'ros1' and any(name in overrides
                                                        for name in AMCL_ALPHAS):
        result.warnings.append('ROS 1 omni model: its alpha1 is our omni.alpha4 and its alpha4 '
                               'our omni.alpha1 (ROS 1 uses alpha1 for the translation noise '
                               'from rotation, alpha4 for the rotation noise from rotation)')
    for amcl, ours_name in DIRECT.items():
        if amcl in overrides and amcl != ours_name:
            _set(result, overrides, amcl, ours_name, overrides[amcl])
    if 'set_initial_pose' in overrides:
        value = overrides['set_initial_pose']
        if not isinstance(value, bool):
            raise ValueError(f'set_initial_pose must be a bool, got {value!r}')
        if value:
            _set(result, overrides, 'set_initial_pose', 'initial_pose_from_odom', False)
        else:
            result.mapped.append(('set_initial_pose', 'initial_pose_from_odom (default)',
                                  value))
    handled = {AMCL_MODEL_PARAMETER, 'set_initial_pose', *AMCL_ALPHAS, *DIRECT}
    for name in overrides:
        if name in ours or name in handled or name in ROS_PARAMETERS or \
                name.startswith(ROS_PREFIXES):
            continue
        (result.ignored if name in IGNORED else result.unknown).append(name)
    return result


def _number(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f'AMCL {name} must be a number, got {value!r}')
    return float(value)


def map_overrides(overrides: MutableMapping[str, Any], ours: Collection[str],
                  value_of: Callable[[Any], Any], make: Callable[[str, Any], Any],
                  log: Callable[[str, str], None]) -> AmclTranslation:
    """
    Translate a node's parameter overrides in place: set ours from the AMCL names, report.

    :param overrides: name -> override as the node holds them (rclpy ``Parameter`` objects).
    :param ours: the node's own parameter names.
    :param value_of: the value of one override; ``make(name, value)`` a new override.
    :param log: called once per report line as ``log(level, text)``, level info or warn.
    :raises ValueError: see :func:`translate_amcl_parameters`.
    """
    translation = translate_amcl_parameters(
        {name: value_of(override) for name, override in overrides.items()}, ours)
    for name, value in translation.values.items():
        overrides[name] = make(name, value)
    for level, text in translation.messages():
        log(level, text)
    return translation
