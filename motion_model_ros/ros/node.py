"""
The ROS 2 node around :class:`~motion_model_ros.engine.predictor.MotionPredictor`.

The node only moves data: its handling (:mod:`.handling`) converts messages to engine events
(:mod:`.messages`) and feeds the engine, and it publishes the cloud the engine keeps. Models,
update gates, the velocity time grid and fault handling are the engine's, so the offline bag
mode computes the same clouds.

Topics (all relative, so namespaces and remapping apply; names, types and QoS in
:mod:`.interface`):

* subscribes ``odom`` (nav_msgs/Odometry), ``cmd_vel`` (geometry_msgs/Twist, or TwistStamped
  with ``cmd_vel_stamped``), ``initialpose`` (geometry_msgs/PoseWithCovarianceStamped); all
  best effort, which also matches reliable publishers; taken as serialised bytes and
  deserialised here, so that a malformed message is counted and reported, never fatal (an
  RMW may raise from inside the executor on such input);
* publishes ``particlecloud`` (geometry_msgs/PoseArray, reliable, depth 5) and
  ``pose_estimate`` (geometry_msgs/PoseWithCovarianceStamped, reliable, transient local,
  depth 1), both stamped with the time of the update they reflect;
* service ``~/reset`` (std_srvs/Trigger).

Publishing costs O(N), so it is skipped for a topic without subscribers: the cloud is encoded
straight from the particle array to CDR bytes (:mod:`.cdr`) only when someone listens, and an
estimate skipped that way is published as soon as a subscriber appears (checked every
``ESTIMATE_POLL_PERIOD`` s), so late joiners still get the latest one.

Run with ``ros2 run motion_model_ros motion_model_node --ros-args --params-file FILE`` or
``python -m motion_model_ros.ros.node --ros-args ...``.
"""

import math
import sys
import time
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple

from geometry_msgs.msg import PoseArray, PoseWithCovarianceStamped, Twist, TwistStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rcl_interfaces.srv import SetParameters, SetParametersAtomically
import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from rclpy.serialization import deserialize_message
from std_srvs.srv import Trigger

from .. import params
from ..engine.config import PredictorConfig
from ..engine.predictor import MotionPredictor
from . import amcl
from .handling import encode_cloud, encode_estimate, MessageHandler
from .interface import (CLOUD, CMD_VEL, CMD_VEL_STAMPED, INITIALPOSE, NODE_NAME, ODOM,
                        POSE_ESTIMATE, qos_profile, RESET_SERVICE)
from .messages import NS, Stamp
#: Seconds between two reports of the same kind of warning.
WARNING_PERIOD = 10.0
#: Seconds between checks for a late subscriber of an estimate skipped for lack of them.
ESTIMATE_POLL_PERIOD = 0.25


_WARNINGS = {
    'non_finite_odometry_pose': 'ignored an odometry message with a non-finite pose',
    'non_finite_odometry_twist': 'odometry twist is not finite: pose used, twist ignored',
    'invalid_quaternion': 'ignored an odometry message with a zero or non-finite quaternion',
    'non_finite_command': 'ignored a velocity command that is not finite',
    'control_too_large': 'ignored a velocity beyond 1e9 or so large that its noise overflows',
    'odometry_pose_out_of_range': 'ignored an odometry message with a position beyond 1e9 m',
    'non_finite_cloud': 'an update overflowed to a non-finite cloud: cloud re-drawn',
    'malformed_message': 'ignored a message that could not be deserialised',
    'invalid_parameter_request': 'rejected a malformed parameter request',
    'non_finite_stamp': 'ignored a message with a non-finite stamp',
    'zero_stamp': 'a message has no stamp (0): using the time of receipt instead',
    'time_went_backwards': 'time went backwards: cloud re-initialised',
    'odometry_jump': 'odometry jumped: re-anchored without moving the particles',
    'initialpose_frame': 'ignored an initialpose in another frame',
    'initialpose_invalid': 'ignored an invalid initialpose',
    'cloud_not_published': 'could not encode the cloud',
}


class ThrottledWarnings:
    """
    Warn on the first occurrence of each kind, then at most once per ``period`` seconds.

    A repeated report says how many occurrences were suppressed since the previous one, so a
    flood of bad messages costs one log line per ``period`` and is still counted.
    """

    def __init__(self, logger: Any, period: float = WARNING_PERIOD,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self._logger = logger
        self._period = period
        self._clock = clock
        self._state: Dict[str, List[float]] = {}  # kind -> [time of last report, suppressed]
        self.counts: Dict[str, int] = {}

    def warn(self, kind: str, detail: str = '') -> None:
        """Count one occurrence of ``kind``; log it unless reported less than a period ago."""
        self.counts[kind] = self.counts.get(kind, 0) + 1
        now = self._clock()
        state = self._state.get(kind)
        text = _WARNINGS.get(kind, kind) + (f' ({detail})' if detail else '')
        if state is None:
            self._state[kind] = [now, 0]
            self._logger.warning(f'{text} [{kind}; further ones at most every '
                                 f'{self._period:g} s]')
        elif now - state[0] >= self._period:
            self._logger.warning(f'{text} [{kind}; {int(state[1])} more since the last report]')
            state[0], state[1] = now, 0
        else:
            state[1] += 1


def _descriptor(spec: params.ParameterSpec) -> ParameterDescriptor:
    descriptor = ParameterDescriptor(description=spec.description, read_only=spec.read_only)
    if spec.choices:
        descriptor.additional_constraints = 'one of: ' + ', '.join(spec.choices)
    if spec.kind is float and spec.low is not None:
        descriptor.floating_point_range = [FloatingPointRange(
            from_value=float(spec.low), to_value=float(spec.high), step=0.0)]
    elif spec.kind is int and spec.low is not None:
        descriptor.integer_range = [IntegerRange(
            from_value=int(spec.low), to_value=int(spec.high), step=0)]
    return descriptor


class MotionModelNode(Node):
    """Particle prediction node: odometry / cmd_vel in, particlecloud / pose_estimate out."""

    def __init__(self, node_name: str = NODE_NAME, **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self._warnings = ThrottledWarnings(self.get_logger())
        self._stats = {'updates': 0, 'clouds_published': 0, 'clouds_skipped_no_subscriber': 0,
                       'pose_estimates_published': 0, 'pose_estimates_skipped_no_subscriber': 0,
                       'publishes_deferred': 0}
        self._declare_parameters()
        values = self._parameter_values()
        config = params.config_from_parameters(values)  # ValueError stops the start
        self._values = values  # as applied, to tell what a parameter change changed
        self._engine = MotionPredictor(config)
        self._frame_id: str = values['global_frame_id']
        self._max_poses: int = values['max_published_poses']
        self._max_rate: float = values['max_publish_rate']
        self._steady_clock = Clock(clock_type=ClockType.STEADY_TIME)
        self._pending: Optional[Stamp] = None  # stamp of a cloud not yet published
        self._last_publish = -math.inf  # time.monotonic() of the last publish
        self._flush_timer = None
        self._estimate_stamp: Optional[Stamp] = None  # of an estimate nobody subscribed to
        # late-bound callbacks: the clock and the publishing stay the node's
        self._handler = MessageHandler(
            self._engine, self._frame_id, lambda: self._now(),  # noqa: PLW0108
            lambda stamp: self._request_publish(stamp),  # noqa: PLW0108
            warn=self._warnings.warn, info=lambda text: self.get_logger().info(text))

        self._cloud_pub = self.create_publisher(PoseArray, CLOUD.name, qos_profile(CLOUD))
        self._pose_pub = self.create_publisher(PoseWithCovarianceStamped, POSE_ESTIMATE.name,
                                               qos_profile(POSE_ESTIMATE))
        self._subscribe(Odometry, ODOM.name, self._on_odometry, qos_profile(ODOM))
        if values['cmd_vel_stamped']:
            self._subscribe(TwistStamped, CMD_VEL_STAMPED.name, self._on_twist_stamped,
                            qos_profile(CMD_VEL_STAMPED))
        else:
            self._subscribe(Twist, CMD_VEL.name, self._on_twist, qos_profile(CMD_VEL))
        self._subscribe(PoseWithCovarianceStamped, INITIALPOSE.name, self._on_initial_pose,
                        qos_profile(INITIALPOSE))
        self.create_service(Trigger, RESET_SERVICE, self._on_reset)
        self._timer = None
        self._start_timer(config.update_rate)
        self.create_timer(ESTIMATE_POLL_PERIOD, self._on_estimate_poll, clock=self._steady_clock)

        self._guard_parameter_services()
        self.add_pre_set_parameters_callback(self._coerce_parameters)
        self.add_on_set_parameters_callback(self._check_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)

        self._handler.start()  # the initial cloud, unless it waits for the first odometry
        self.get_logger().info(
            f'{config.model} model, {config.num_particles} particles in frame '
            f"'{self._frame_id}'" + (', waiting for the first odometry pose'
                                     if config.initial_pose_from_odom else ''))

    # --- parameters ------------------------------------------------------------------------

    def _declare_parameters(self) -> None:
        # A YAML ``1`` for a float parameter is an int; rclpy would refuse it at declaration
        # (the pre-set callback below does the same conversion for changes at run time).
        overrides = getattr(self, '_parameter_overrides', {})
        # a Nav2 AMCL parameter file: its motion-model names onto ours, the rest reported
        amcl.map_overrides(overrides, params.PARAMETER_SPECS, lambda p: p.value,
                           lambda name, value: Parameter(name, value=value), self._log_once)
        for spec in params.PARAMETERS:
            override = overrides.get(spec.name)
            if (spec.kind is float and override is not None
                    and override.type_ == Parameter.Type.INTEGER):
                overrides[spec.name] = Parameter(spec.name, value=float(override.value))
            self.declare_parameter(spec.name, spec.default, _descriptor(spec))

    def _log_once(self, level: str, text: str) -> None:
        # one call site per severity: rclpy refuses a second severity at the same line
        if level == 'warn':
            self.get_logger().warning(text)
        else:
            self.get_logger().info(text)

    def _guard_parameter_services(self) -> None:
        # rclpy's parameter services convert requests with Parameter.from_parameter_msg, which
        # raises on an unknown type code: one malformed request from any peer would leave the
        # executor with the exception and stop the node. Same behaviour otherwise.
        handlers = {SetParameters: self._on_set_parameters,
                    SetParametersAtomically: self._on_set_parameters_atomically}
        for service in self.services:  # rclpy's: named '<node name>/set_parameters...'
            if service.srv_type in handlers:
                service.callback = handlers[service.srv_type]

    def _parameters_of(self, messages: Sequence[Any]) -> List[Parameter]:
        try:
            return [Parameter.from_parameter_msg(message) for message in messages]
        except (ValueError, TypeError) as error:
            self._warnings.warn('invalid_parameter_request', str(error))
            raise

    def _on_set_parameters(self, request: SetParameters.Request,
                           response: SetParameters.Response) -> SetParameters.Response:
        for message in request.parameters:  # one by one, as rclpy's own service does
            try:
                result = self.set_parameters_atomically(self._parameters_of([message]))
            except (ParameterException, ValueError, TypeError) as error:
                result = SetParametersResult(successful=False, reason=str(error))
            response.results.append(result)
        return response

    def _on_set_parameters_atomically(
            self, request: SetParametersAtomically.Request,
            response: SetParametersAtomically.Response) -> SetParametersAtomically.Response:
        try:
            response.result = self.set_parameters_atomically(
                self._parameters_of(request.parameters))
        except (ParameterException, ValueError, TypeError) as error:
            response.result = SetParametersResult(successful=False, reason=str(error))
        return response

    def _parameter_values(self, changes: Sequence[Parameter] = ()) -> Dict[str, Any]:
        values = {spec.name: self.get_parameter(spec.name).value
                  for spec in params.PARAMETERS}
        values.update({p.name: p.value for p in changes if p.name in values})
        return values

    def _coerce_parameters(self, parameters: List[Parameter]) -> List[Parameter]:
        coerced = []
        for parameter in parameters:
            spec = params.PARAMETER_SPECS.get(parameter.name)
            if (spec is not None and spec.kind is float
                    and parameter.type_ == Parameter.Type.INTEGER):
                parameter = Parameter(parameter.name, value=float(parameter.value))
            coerced.append(parameter)
        return coerced

    def _check_parameters(self, parameters: List[Parameter]) -> SetParametersResult:
        # Validate the node's whole candidate configuration, not each value alone.
        try:
            params.config_from_parameters(self._parameter_values(parameters))
        except ValueError as error:
            return SetParametersResult(successful=False, reason=str(error))
        return SetParametersResult(successful=True)

    def _apply_parameters(self, parameters: List[Parameter]) -> None:
        values = self._parameter_values()
        changed = {name: value for name, value in values.items()
                   if value != self._values.get(name)}
        if not changed:
            return
        self._values = values
        config = params.config_from_parameters(values)  # validated in _check_parameters
        old = self._engine.config
        self._engine.reconfigure(config)
        self._max_poses = values['max_published_poses']
        self._max_rate = values['max_publish_rate']
        if config.update_rate != old.update_rate:
            self._start_timer(config.update_rate)
        self.get_logger().info('parameters changed: ' + ', '.join(
            f'{name}={value!r}' for name, value in changed.items()))

    # --- time ------------------------------------------------------------------------------

    def _now(self) -> Tuple[float, Stamp]:
        nanoseconds = self.get_clock().now().nanoseconds
        sec, nanosec = divmod(nanoseconds, NS)
        return nanoseconds / 1e9, (sec, nanosec)

    def _start_timer(self, rate: float) -> None:
        if self._timer is not None:
            self.destroy_timer(self._timer)
        self._period = 1.0 / rate
        self._timer = self.create_timer(self._period, self._on_timer)  # node clock: sim time

    # --- inputs ----------------------------------------------------------------------------

    def _subscribe(self, msg_type: Any, topic: str, handler: Any, qos: QoSProfile) -> None:
        """Subscribe to serialised ``msg_type`` on ``topic``; ``handler`` gets it deserialised."""
        def on_bytes(data: bytes) -> None:
            try:
                msg = deserialize_message(data, msg_type)
            except Exception as error:  # RMWError for truncated or garbage CDR
                self._warnings.warn('malformed_message', f"on '{topic}', {len(data)} bytes: "
                                    f'{str(error).split(", at ")[0]}')
                return
            handler(msg)
        self.create_subscription(msg_type, topic, on_bytes, qos, raw=True)

    # The handling itself is handling.MessageHandler, shared with the offline mode.
    def _on_odometry(self, msg: Odometry) -> None:
        self._handler.odometry(msg)

    def _on_twist(self, msg: Twist) -> None:
        self._handler.twist(msg)  # a Twist has no stamp: it holds from its receipt on

    def _on_twist_stamped(self, msg: TwistStamped) -> None:
        self._handler.twist_stamped(msg)

    def _on_timer(self) -> None:
        self._handler.timer(self._period)

    def _on_initial_pose(self, msg: PoseWithCovarianceStamped) -> None:
        self._handler.initial_pose(msg)

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response
                  ) -> Trigger.Response:
        response.message = self._handler.reset()
        response.success = True
        return response

    # --- output ----------------------------------------------------------------------------

    def _request_publish(self, stamp: Stamp) -> None:
        """Publish now, or when the max_publish_rate window ends (never drop the latest)."""
        self._pending = stamp
        wait = (self._last_publish + 1.0 / self._max_rate - time.monotonic()
                if self._max_rate > 0.0 else 0.0)
        if wait <= 0.0:
            self._publish_pending()
        elif self._flush_timer is None or self._flush_timer.is_canceled():
            self._stats['publishes_deferred'] += 1
            if self._flush_timer is not None:
                self.destroy_timer(self._flush_timer)
            self._flush_timer = self.create_timer(wait, self._on_flush,
                                                  clock=self._steady_clock)

    def _on_flush(self) -> None:
        self._flush_timer.cancel()  # one-shot; destroyed when the next one is made
        if self._pending is not None:
            self._publish_pending()

    def _publish_pending(self) -> None:
        stamp, self._pending = self._pending, None
        self._last_publish = time.monotonic()
        if self._cloud_pub.get_subscription_count() > 0:
            try:
                data = encode_cloud(self._engine, self._frame_id, self._max_poses, stamp)
            except ValueError as error:  # the engine keeps particles finite: never NaN out
                self._warnings.warn('cloud_not_published', str(error))
            else:
                self._cloud_pub.publish(data)
                self._stats['clouds_published'] += 1
        else:
            self._stats['clouds_skipped_no_subscriber'] += 1
        if self._pose_pub.get_subscription_count() > 0:
            self._publish_estimate(stamp)
        else:
            # O(N) work for nobody; _on_estimate_poll publishes it once someone subscribes
            self._estimate_stamp = stamp
            self._stats['pose_estimates_skipped_no_subscriber'] += 1

    def _publish_estimate(self, stamp: Stamp) -> None:
        self._estimate_stamp = None
        try:
            data = encode_estimate(self._engine, self._frame_id, stamp)
        except ValueError as error:  # e.g. a covariance that overflowed
            self._warnings.warn('cloud_not_published', str(error))
            return
        self._pose_pub.publish(data)  # transient local: late joiners get the latest
        self._stats['pose_estimates_published'] += 1

    def _on_estimate_poll(self) -> None:
        # a late joiner of pose_estimate gets the estimate that was skipped for lack of
        # subscribers (unless a publish is pending: that one will include it)
        if (self._estimate_stamp is not None and self._pending is None
                and self._pose_pub.get_subscription_count() > 0):
            self._publish_estimate(self._estimate_stamp)

    # --- lifecycle -------------------------------------------------------------------------

    @property
    def engine(self) -> MotionPredictor:
        """Get the prediction engine; it owns the particles."""
        return self._engine

    @property
    def config(self) -> PredictorConfig:
        """Get the engine's current configuration."""
        return self._engine.config

    def log_statistics(self) -> None:
        """Log what the node did: updates, clouds published or skipped, warnings by kind."""
        self._stats['updates'] = self._handler.updates
        stats = ', '.join(f'{name}={value}' for name, value in self._stats.items())
        warnings = ', '.join(f'{kind}={count}'
                             for kind, count in sorted(self._warnings.counts.items()))
        # a child logger: at shutdown the node's rosout publisher is already gone
        logger = rclpy.logging.get_logger(self.get_logger().name + '.statistics')
        logger.info(f'{stats}; warnings: {warnings or "none"}')


def main(args: Optional[Sequence[str]] = None) -> int:
    """Run the node until Ctrl-C or SIGTERM; return the process exit code."""
    rclpy.init(args=args)
    node = None
    code = 0
    try:
        try:
            node = MotionModelNode()
        except (ValueError, ParameterException) as error:  # only start-up parameters
            rclpy.logging.get_logger(NODE_NAME).fatal(f'invalid parameters: {error}')
            code = 1
        else:
            try:
                rclpy.spin(node)
            except RuntimeError:  # RCLError: a wait set on a context SIGTERM just shut down
                if rclpy.ok():  # (a known rclpy race, ros2/rclpy#398): else a real failure
                    raise
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.log_statistics()
            node.engine.close()
            node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == '__main__':
    sys.exit(main())
