"""
The ROS 2 lifecycle node around :class:`~motion_model_ros.engine.predictor.MotionPredictor`.

The node only moves data: its handling (:mod:`.handling`) converts messages to engine events
(:mod:`.messages`) and feeds the engine, and it publishes the cloud the engine keeps. Models,
update gates, the velocity time grid and fault handling are the engine's, so the offline bag
mode computes the same clouds.

Lifecycle (``ros2 lifecycle``, a lifecycle manager; the README has the table): *configure*
declares and validates the parameters and allocates the engine, publishers and ``~/reset``;
*activate* subscribes and publishes; *deactivate* unsubscribes and publishes nothing, keeping
the cloud; *cleanup* releases the engine; *shutdown* releases everything. With ``autostart``
(default) the node configures and activates itself at start.

Topics (all relative, so namespaces and remapping apply; names, types and QoS in
:mod:`.interface`):

* subscribes ``odom`` (nav_msgs/Odometry), ``cmd_vel`` (geometry_msgs/Twist, or TwistStamped
  with ``cmd_vel_stamped``), ``initialpose`` (geometry_msgs/PoseWithCovarianceStamped); all
  best effort, which also matches reliable publishers; taken as serialised bytes and
  deserialised here, so that a malformed message is counted and reported, never fatal (an
  RMW may raise from inside the executor on such input);
* subscribes ``particles_in`` (geometry_msgs/PoseArray in ``global_frame_id``, best effort):
  particle sets from a measurement step, which replace the cloud (read from the serialised
  bytes straight into numpy: :meth:`~.handling.MessageHandler.particles`);
* publishes ``particlecloud`` (geometry_msgs/PoseArray, reliable, depth 5) and
  ``pose_estimate`` (geometry_msgs/PoseWithCovarianceStamped, reliable, transient local,
  depth 1), both stamped with the time of the update they reflect, and ``/diagnostics``
  (diagnostic_msgs/DiagnosticArray, 1 Hz, in every state; :mod:`.diagnostics`);
* service ``~/reset`` (std_srvs/Trigger).

Late joiners: ``pose_estimate`` is published on every update (O(N), about 15 ns a particle),
so its transient-local history always holds the current estimate. The cloud is encoded
straight from the particle array to CDR bytes (:mod:`.cdr`) only when someone listens, and a
new subscriber gets the current cloud at once (the publisher's matched event republishes it).

Run with ``ros2 run motion_model_ros motion_model_node --ros-args --params-file FILE``,
``ros2 launch motion_model_ros motion_model.launch.py`` or
``python -m motion_model_ros.ros.node --ros-args ...``.
"""

import functools
import math
import sys
import time
import traceback
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseArray, PoseWithCovarianceStamped, Twist, TwistStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import (PublisherEventCallbacks, QoSPublisherMatchedInfo,
                                 SubscriptionEventCallbacks, UnsupportedEventTypeError)
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from rclpy.serialization import deserialize_message
from std_srvs.srv import Trigger

from . import diagnostics
from .. import params
from ..cli import asks_for_help, StopSignals
from ..engine.config import PredictorConfig
from ..engine.predictor import MotionPredictor
from . import amcl
from .cdr_odometry import read_odometry
from .executor import make_executor
from .handling import encode_cloud, encode_estimate, MessageHandler
from .interface import (CLOUD, CMD_VEL, CMD_VEL_STAMPED, DIAGNOSTICS, INITIALPOSE, NODE_NAME,
                        ODOM, PARTICLES_IN, POSE_ESTIMATE, qos_profile, RESET_SERVICE)
from .messages import NS, Stamp
from .parameters import descriptor, GuardedParameterServices

#: Seconds between two /diagnostics reports (also when repeating warnings are found stopped).
DIAGNOSTICS_PERIOD = 1.0

SUCCESS = TransitionCallbackReturn.SUCCESS
FAILURE = TransitionCallbackReturn.FAILURE
ERROR = TransitionCallbackReturn.ERROR


def _transition(method: Callable[..., TransitionCallbackReturn]) -> Callable[..., Any]:
    """Log an exception of a transition callback (rclpy turns it into ERROR silently)."""
    @functools.wraps(method)
    def wrapper(self: 'MotionModelNode', state: LifecycleState) -> TransitionCallbackReturn:
        try:
            return method(self, state)
        except Exception as error:  # becomes the error-processing transition
            if not self.context.ok():  # Ctrl-C or SIGTERM during the transition: no fault
                self.get_logger().info(f'{method.__name__} interrupted: shutting down')
                return ERROR
            self.get_logger().error(f'{method.__name__} failed: {error!r}\n'
                                    + traceback.format_exc())
            return ERROR
    return wrapper


class MotionModelNode(GuardedParameterServices, LifecycleNode):
    """Particle prediction node: odometry / cmd_vel in, particlecloud / pose_estimate out."""

    def __init__(self, node_name: str = NODE_NAME, **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self._warnings = diagnostics.WarningLog(self.get_logger())
        self._stats = {'clouds_published': 0, 'clouds_skipped_no_subscriber': 0,
                       'clouds_republished_for_new_subscriber': 0,
                       'pose_estimates_published': 0, 'publishes_deferred': 0,
                       'clouds_coalesced': 0, 'inputs_lost': 0}
        self._received: Dict[str, int] = {}  # input topic -> messages received
        self._released_updates = 0  # updates of engines released by cleanup
        self._released_coalesced = 0  # and their coalesced input messages
        self._rates = diagnostics.Rates()
        self._update_rates = diagnostics.Rates()
        self._steady_clock = Clock(clock_type=ClockType.STEADY_TIME)
        # start-up problems main() reports as FATAL (a node exists by then: its name is right)
        self.startup_error: Optional[str] = None
        self.autostart = self._declare_autostart()
        self._configure_error: Optional[str] = None
        self._amcl_mapped = False  # a Nav2 AMCL file's names mapped onto ours (at configure)
        # configured state (see _allocate / _release)
        self._values: Dict[str, Any] = {}  # as applied, to tell what a parameter change changed
        self._engine: Optional[MotionPredictor] = None
        self._handler: Optional[MessageHandler] = None
        self._cloud_pub: Any = None
        self._pose_pub: Any = None
        self._reset_service: Any = None
        self._frame_id = ''
        self._max_poses = 0
        self._max_rate = 0.0
        self._started = False  # the initial cloud was requested (first activation)
        self._cloud_stamp: Optional[Stamp] = None  # of the current cloud (published or not)
        # active state (see _open_inputs / _close_inputs)
        self._active = False
        self._inputs: List[Any] = []
        self._input_topics: Dict[str, Any] = {}  # input topic -> its subscription (active)
        self._timer: Any = None
        self._period = 0.1
        self._flush_timer: Any = None
        self._pending: Optional[Stamp] = None  # stamp of a cloud not yet published
        self._last_publish = -math.inf  # time.monotonic() of the last publish
        self._receipt: Optional[float] = None  # perf_counter() at the current input's receipt
        self._last_latency: Optional[float] = None

        self._guard_parameter_services()
        self.add_pre_set_parameters_callback(self._coerce_parameters)
        self.add_on_set_parameters_callback(self._check_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        self._diagnostics_pub = self.create_publisher(DiagnosticArray, DIAGNOSTICS.name,
                                                      qos_profile(DIAGNOSTICS))
        self.create_timer(DIAGNOSTICS_PERIOD, self._on_diagnostics, clock=self._steady_clock)

    # --- lifecycle -------------------------------------------------------------------------

    @_transition
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Declare and validate the parameters, allocate the engine, publishers and service."""
        try:
            values, config = self._configuration()
        except (ParameterException, ValueError, TypeError) as error:
            self._configure_error = f'invalid parameters: {error}'
            self.get_logger().error(f'configure failed: {self._configure_error}')
            return FAILURE
        self._configure_error = None
        self._allocate(values, config)
        self.get_logger().info(
            f'configured: {config.model} model, {config.num_particles} particles in frame '
            f"'{self._frame_id}'")
        return super().on_configure(state)

    @_transition
    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Subscribe, enable the publishers and publish the current cloud."""
        result = super().on_activate(state)  # the lifecycle publishers publish from now on
        self._active = True
        self._open_inputs()
        if not self._started:
            self._started = True
            self._handler.start()  # the initial cloud, unless it waits for the first odometry
        elif self._engine.anchored:
            self._request_publish(self._cloud_stamp or self._now()[1])
        waiting = not self._engine.anchored
        self.get_logger().info('active' + (': the cloud waits for the first odometry pose'
                                           if waiting else ''))
        return result

    @_transition
    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Unsubscribe and stop publishing; the cloud and the parameters stay."""
        self._close_inputs()
        self.get_logger().info('inactive: inputs ignored, nothing published, cloud kept')
        return super().on_deactivate(state)

    @_transition
    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Release the engine, the publishers and the service (parameters keep their values)."""
        self._release()
        self.get_logger().info('unconfigured: engine released')
        return super().on_cleanup(state)

    @_transition
    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Release whatever the state before holds."""
        self._close_inputs()
        self._release()
        return super().on_shutdown(state)

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Release everything after a failed transition; the node becomes unconfigured."""
        try:
            self._close_inputs()
            self._release()
        except Exception as error:  # finalized instead
            self.get_logger().error(f'error processing failed: {error!r}')
            return FAILURE
        return SUCCESS

    @property
    def configure_error(self) -> Optional[str]:
        """Get the reason the last configure failed (None after a successful one)."""
        return self._configure_error

    @property
    def state_label(self) -> str:
        """Get the lifecycle state: unconfigured, inactive, active, finalized (or a transition)."""
        return self._state_machine.current_state[1]

    def autostart_transitions(self) -> bool:
        """Configure and activate (the ``autostart`` parameter); return whether both worked."""
        if self.trigger_configure() != SUCCESS:
            return False
        return self.trigger_activate() == SUCCESS

    def _allocate(self, values: Dict[str, Any], config: PredictorConfig) -> None:
        self._values = values
        self._engine = MotionPredictor(config)
        self._frame_id = values['global_frame_id']
        self._max_poses = values['max_published_poses']
        self._max_rate = values['max_publish_rate']
        self._started = False
        self._cloud_stamp = None
        # late-bound callbacks: the clock and the publishing stay the node's
        self._handler = MessageHandler(
            self._engine, self._frame_id, lambda: self._now(),  # noqa: PLW0108
            lambda stamp: self._request_publish(stamp),  # noqa: PLW0108
            warn=self._warnings.warn, info=lambda text: self.get_logger().info(text),
            coalesce_backlog=values['coalesce_backlog'])
        self._cloud_pub = self.create_lifecycle_publisher(
            PoseArray, CLOUD.name, qos_profile(CLOUD),
            event_callbacks=PublisherEventCallbacks(matched=self._on_cloud_matched))
        self._pose_pub = self.create_lifecycle_publisher(
            PoseWithCovarianceStamped, POSE_ESTIMATE.name, qos_profile(POSE_ESTIMATE))
        self._reset_service = self.create_service(Trigger, RESET_SERVICE, self._on_reset)

    def _release(self) -> None:
        for publisher in (self._cloud_pub, self._pose_pub):
            if publisher is not None:
                self.destroy_lifecycle_publisher(publisher)
        if self._reset_service is not None:
            self.destroy_service(self._reset_service)
        if self._engine is not None:
            self._engine.close()
        if self._handler is not None:
            self._released_updates += self._handler.updates
            self._released_coalesced += sum(self._handler.coalesced.values())
        self._cloud_pub = self._pose_pub = self._reset_service = None
        self._engine = self._handler = None
        self._values = {}

    def _open_inputs(self) -> None:
        # odometry and commands: what queued up while an update ran is taken at once and
        # coalesced into one update and one cloud (MessageHandler.odometries, .twists); the
        # handler of this configuration (inputs close before a cleanup)
        handler = self._handler
        self._inputs = [self._subscribe(Odometry, ODOM.name, handler.odometries,
                                        qos_profile(ODOM), coalesce=True)]
        if self._values['cmd_vel_stamped']:
            self._inputs.append(self._subscribe(TwistStamped, CMD_VEL_STAMPED.name,
                                                handler.twists_stamped,
                                                qos_profile(CMD_VEL_STAMPED), coalesce=True))
        else:
            self._inputs.append(self._subscribe(Twist, CMD_VEL.name, handler.twists,
                                                qos_profile(CMD_VEL), coalesce=True))
        self._inputs.append(self._subscribe(PoseWithCovarianceStamped, INITIALPOSE.name,
                                            self._on_initial_pose, qos_profile(INITIALPOSE)))
        self._inputs.append(self._subscribe(PoseArray, PARTICLES_IN.name, self._on_particles,
                                            qos_profile(PARTICLES_IN), deserialize=False))
        self._start_timer(self._engine.config)

    def _close_inputs(self) -> None:
        self._active = False
        for subscription in self._inputs:
            self.destroy_subscription(subscription)
        self._inputs = []
        self._input_topics = {}
        for timer in (self._timer, self._flush_timer):
            if timer is not None:
                self.destroy_timer(timer)
        self._timer = self._flush_timer = None
        self._pending = None  # published on the next activation (as the current cloud)

    # --- parameters ------------------------------------------------------------------------

    def _declare_autostart(self) -> bool:
        descriptor = ParameterDescriptor(
            description='Configure and activate at start (true), or wait in the unconfigured '
                        'state for a lifecycle manager (false).', read_only=True)
        try:
            return bool(self.declare_parameter('autostart', True, descriptor).value)
        except ParameterException as error:
            self.startup_error = f'invalid parameters: autostart: {error}'
            return False

    def _declare_parameters(self) -> None:
        """Declare the parameters not declared yet (they stay declared across cleanup)."""
        # A YAML ``1`` for a float parameter is an int; rclpy would refuse it at declaration
        # (the pre-set callback below does the same conversion for changes at run time).
        overrides = getattr(self, '_parameter_overrides', {})
        if not self._amcl_mapped:  # once: the overrides keep the mapped values
            # a Nav2 AMCL parameter file: its motion-model names onto ours, the rest reported
            amcl.map_overrides(overrides, params.PARAMETER_SPECS, lambda p: p.value,
                               lambda name, value: Parameter(name, value=value),
                               self._log_once)
            self._amcl_mapped = True
        errors = []
        for spec in params.PARAMETERS:
            if self.has_parameter(spec.name):
                continue
            override = overrides.get(spec.name)
            if (spec.kind is float and override is not None
                    and override.type_ == Parameter.Type.INTEGER):
                overrides[spec.name] = Parameter(spec.name, value=float(override.value))
            try:
                self.declare_parameter(spec.name, spec.default, descriptor(spec))
            except ParameterException as error:  # each reported, the rest still declared
                errors.append(f'{spec.name}: {error}')
        if errors:
            raise ValueError('; '.join(errors))

    def _log_once(self, level: str, text: str) -> None:
        # one call site per severity: rclpy refuses a second severity at the same line
        if level == 'warn':
            self.get_logger().warning(text)
        else:
            self.get_logger().info(text)

    def _configuration(self) -> Tuple[Dict[str, Any], PredictorConfig]:
        self._declare_parameters()
        values = self._parameter_values()
        return values, params.config_from_parameters(values)

    def _parameter_values(self, changes: Sequence[Parameter] = ()) -> Dict[str, Any]:
        values = {spec.name: self.get_parameter(spec.name).value
                  for spec in params.PARAMETERS}
        values.update({p.name: p.value for p in changes if p.name in values})
        return values

    def _check_parameters(self, parameters: List[Parameter]) -> SetParametersResult:
        # Validate the node's whole candidate configuration, not each value alone; before
        # configure (or while declaring) only the descriptors' ranges apply, configure checks
        # the whole.
        if self._engine is None:
            return SetParametersResult(successful=True)
        try:
            params.config_from_parameters(self._parameter_values(parameters))
        except ValueError as error:
            return SetParametersResult(successful=False, reason=str(error))
        return SetParametersResult(successful=True)

    def _apply_parameters(self, parameters: List[Parameter]) -> None:
        if self._engine is None:
            return  # configure reads them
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
        if self._handler is not None:
            self._handler.coalesce_backlog = values['coalesce_backlog']
        if self._active and (config.update_rate != old.update_rate
                             or config.motion.on_time_grid != old.motion.on_time_grid):
            self._start_timer(config)
        self.get_logger().info('parameters changed: ' + ', '.join(
            f'{name}={value!r}' for name, value in changed.items()))

    def _warn(self, kind: str, detail: str) -> None:
        self._warnings.warn(kind, detail)

    # --- time ------------------------------------------------------------------------------

    def _now(self) -> Tuple[float, Stamp]:
        nanoseconds = self.get_clock().now().nanoseconds
        sec, nanosec = divmod(nanoseconds, NS)
        return nanoseconds / 1e9, (sec, nanosec)

    def _start_timer(self, config: PredictorConfig) -> None:
        """(Re)start the grid timer; only the time-grid models need one (one wake-up less)."""
        if self._timer is not None:
            self.destroy_timer(self._timer)
            self._timer = None
        self._period = 1.0 / config.update_rate
        if config.motion.on_time_grid:  # node clock: sim time
            self._timer = self.create_timer(self._period, self._on_timer)

    # --- inputs ----------------------------------------------------------------------------

    def _subscribe(self, msg_type: Any, topic: str, handler: Any, qos: QoSProfile,
                   deserialize: bool = True, coalesce: bool = False) -> Any:
        """
        Subscribe to serialised ``msg_type`` on ``topic``; ``handler`` gets it deserialised.

        ``deserialize=False``: ``handler`` gets the bytes (it reads and checks them itself).
        ``coalesce``: ``handler`` gets a list, the message and every one queued behind it
        (taken from the subscription at once, so a backlog is one call, not one per message;
        with ``coalesce_backlog`` 0 only the message, as rclpy delivers it).
        """
        self._received.setdefault(topic, 0)
        subscription: List[Any] = []
        # odometry straight from the bytes (rclpy's message objects cost 85-135 us), what
        # the direct reader does not surely read as rclpy does by rclpy (cdr_odometry)
        read = read_odometry if msg_type is Odometry else lambda data: None
        received = self._received

        def on_bytes(data: bytes) -> None:
            receipt = time.perf_counter()
            batch = [data]
            if coalesce and self._handler is not None and self._handler.coalesce_backlog:
                handle = subscription[0].handle
                with handle:  # as rclpy's executor takes
                    while len(batch) < qos.depth:
                        taken = handle.take_message(msg_type, True)
                        if taken is None:
                            break
                        batch.append(taken[0])
            received[topic] += len(batch)
            msgs = []
            for data in batch:
                try:
                    msgs.append((read(data) or deserialize_message(data, msg_type))
                                if deserialize else data)
                except Exception as error:  # RMWError for truncated or garbage CDR
                    self._warnings.warn('malformed_message', f"on '{topic}', {len(data)} "
                                        f'bytes: {str(error).split(", at ")[0]}')
            if not msgs:
                return
            self._receipt = receipt
            try:
                handler(msgs if coalesce else msgs[0])
            finally:
                self._receipt = None

        events = SubscriptionEventCallbacks(message_lost=self._on_message_lost)
        try:
            subscription.append(self.create_subscription(
                msg_type, topic, on_bytes, qos, raw=True, event_callbacks=events))
        except UnsupportedEventTypeError:  # an RMW without the message-lost event
            subscription.append(self.create_subscription(msg_type, topic, on_bytes, qos,
                                                         raw=True))
        self._input_topics[topic] = subscription[0]  # its publishers go to /diagnostics
        return subscription[0]

    def _on_message_lost(self, info: Any) -> None:
        self._stats['inputs_lost'] += int(info.total_count_change)

    # The handling itself is handling.MessageHandler, shared with the offline mode.
    def _on_odometry(self, msg: Odometry) -> None:
        self._handler.odometry(msg)

    def _on_twist(self, msg: Twist) -> None:
        self._handler.twist(msg)  # a Twist has no stamp: it holds from its receipt on

    def _on_twist_stamped(self, msg: TwistStamped) -> None:
        self._handler.twist_stamped(msg)

    def _on_timer(self) -> None:
        self._receipt = time.perf_counter()
        try:
            self._handler.timer(self._period)
        finally:
            self._receipt = None

    def _on_initial_pose(self, msg: PoseWithCovarianceStamped) -> None:
        self._handler.initial_pose(msg)

    def _on_particles(self, data: bytes) -> None:
        self._handler.particles(data)

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response
                  ) -> Trigger.Response:
        response.message = self._handler.reset()
        if not self._active:
            response.message += ' (inactive: published on activation)'
        response.success = True
        return response

    # --- output ----------------------------------------------------------------------------

    def _request_publish(self, stamp: Stamp) -> None:
        """Publish now, or when the max_publish_rate window ends (never drop the latest)."""
        self._cloud_stamp = stamp
        if not self._active:
            return  # inactive: the cloud goes out on activation
        if self._pending is not None:
            self._stats['clouds_coalesced'] += 1  # superseded before it went out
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
            if self._publish_cloud(stamp):
                self._stats['clouds_published'] += 1
        else:
            self._stats['clouds_skipped_no_subscriber'] += 1
        # the cloud is out: the next update's noise may be drawn on the other core while the
        # estimate is computed here (the handler's own start is then a no-op)
        self._engine.start_prefetch()
        # every update, as AMCL's amcl_pose: the transient-local history stays current
        self._publish_estimate(stamp)
        if self._receipt is not None:
            self._last_latency = time.perf_counter() - self._receipt

    def _publish_cloud(self, stamp: Stamp) -> bool:
        try:
            data = encode_cloud(self._engine, self._frame_id, self._max_poses, stamp)
        except ValueError as error:  # the engine keeps particles finite: never NaN out
            self._warnings.warn('cloud_not_published', str(error))
            return False
        self._cloud_pub.publish(data)
        return True

    def _publish_estimate(self, stamp: Stamp) -> None:
        try:
            data = encode_estimate(self._engine, self._frame_id, stamp)
        except ValueError as error:  # e.g. a covariance that overflowed
            self._warnings.warn('cloud_not_published', str(error))
            return
        self._pose_pub.publish(data)  # transient local: late joiners get the latest
        self._stats['pose_estimates_published'] += 1

    def _on_cloud_matched(self, info: QoSPublisherMatchedInfo) -> None:
        # a new subscriber gets the current cloud now (a standing robot publishes no other);
        # a pending publish will include it anyway
        if (info.current_count_change > 0 and self._active and self._pending is None
                and self._cloud_stamp is not None and self._engine.anchored
                and self._publish_cloud(self._cloud_stamp)):
            self._stats['clouds_republished_for_new_subscriber'] += 1

    # --- diagnostics -----------------------------------------------------------------------

    def snapshot(self) -> diagnostics.Snapshot:
        """Return the figures /diagnostics reports (rates since the previous call)."""
        self._warnings.check()
        input_rates = self._rates.update(self._received)
        updates = self.updates
        update_rate = self._update_rates.update({'updates': updates})['updates']
        engine = self._engine
        counts = self._warnings.counts
        return diagnostics.Snapshot(
            state=self.state_label, configure_error=self._configure_error,
            model=engine.config.model if engine else '',
            particles=len(engine.particles) if engine else 0,
            anchored=engine.anchored if engine else True,
            update_rate=update_rate, input_rates=dict(input_rates),
            inputs_received=dict(self._received), inputs_lost=self._stats['inputs_lost'],
            input_publishers={topic: (subscription.topic_name,
                                      subscription.get_publisher_count())
                              for topic, subscription in self._input_topics.items()},
            output_subscribers={topic: (publisher.topic_name,
                                        publisher.get_subscription_count())
                                for topic, publisher in ((CLOUD.name, self._cloud_pub),
                                                         (POSE_ESTIMATE.name, self._pose_pub))
                                if publisher is not None and self._active},
            inputs_rejected=sum(count for kind, count in counts.items()
                                if kind in diagnostics.REJECTED_INPUT_KINDS),
            clouds_coalesced=self._stats['clouds_coalesced'], updates=updates,
            inputs_coalesced=self._released_coalesced + (
                sum(self._handler.coalesced.values()) if self._handler is not None else 0),
            clouds_published=(self._stats['clouds_published']
                              + self._stats['clouds_republished_for_new_subscriber']),
            estimates_published=self._stats['pose_estimates_published'],
            last_update_latency=self._last_latency, warnings=dict(counts),
            active_warnings=self._warnings.active)

    def _on_diagnostics(self) -> None:
        level, message, values = diagnostics.status(self.snapshot())
        report = DiagnosticArray()
        report.header.stamp = self.get_clock().now().to_msg()
        name = self.get_fully_qualified_name().lstrip('/')
        report.status = [DiagnosticStatus(
            level=bytes([level]), name=f'{name}: motion model',
            message=message, hardware_id='',
            values=[KeyValue(key=key, value=value) for key, value in values])]
        self._diagnostics_pub.publish(report)

    # --- access ----------------------------------------------------------------------------

    @property
    def engine(self) -> Optional[MotionPredictor]:
        """Get the prediction engine, which owns the particles; None unless configured."""
        return self._engine

    @property
    def updates(self) -> int:
        """Get the number of motion updates applied since the start (over every configure)."""
        current = self._handler.updates if self._handler is not None else 0
        return self._released_updates + current

    @property
    def config(self) -> PredictorConfig:
        """Get the engine's current configuration."""
        return self._engine.config

    def log_statistics(self) -> None:
        """Log what the node did: updates, clouds published or skipped, warnings by kind."""
        handler = self._handler  # its figures: since the last configure
        sets = (handler.particle_sets, handler.motions_reapplied) if handler else (0, 0)
        coalesced = {f'{kind}_coalesced': count for kind, count in
                     (handler.coalesced if handler else {}).items()}
        received = {f'received_{topic.strip("/").replace("/", "_")}': count
                    for topic, count in self._received.items()}
        stats = ', '.join(f'{name}={value}' for name, value in
                          dict(updates=self.updates, **self._stats, particle_sets=sets[0],
                               motions_reapplied=sets[1], **coalesced, **received).items())
        warnings = ', '.join(f'{kind}={count}'
                             for kind, count in sorted(self._warnings.counts.items()))
        # a child logger: at shutdown the node's rosout publisher is already gone
        logger = rclpy.logging.get_logger(self.get_logger().name + '.statistics')
        logger.info(f'{stats}; warnings: {warnings or "none"}')

    def close(self) -> None:
        """Log the statistics and release everything (at process exit)."""
        self.log_statistics()
        self._close_inputs()
        if self._engine is not None:
            self._engine.close()
        self.destroy_node()


#: What ``motion_model_node --help`` prints (the node's arguments are ROS's).
USAGE = """usage: motion_model_node [--ros-args [-p NAME:=VALUE] [--params-file FILE]
                                     [-r OLD:=NEW] [--log-level LEVEL]]

The prediction step of a particle filter: odometry (odom) and velocity commands (cmd_vel) in,
particlecloud and pose_estimate out, a lifecycle node (autostart:=false to manage it).
Parameters: the README's Parameters table, or `ros2 param describe` on the running node;
config/*.yaml are ready parameter files. Ctrl-C or SIGTERM stops it (exit code 0); invalid
start-up parameters exit with code 1."""


def main(args: Optional[Sequence[str]] = None) -> int:
    """Run the node until Ctrl-C or SIGTERM; return the process exit code."""
    if asks_for_help(sys.argv if args is None else args):
        print(USAGE)
        return 0
    stop = StopSignals()
    rclpy.init(args=args)
    node = None
    code = 0
    try:
        node = MotionModelNode()
        if node.startup_error:
            node.get_logger().fatal(node.startup_error)
            code = 1
        elif (node.autostart and not stop.requested and not node.autostart_transitions()
              and not stop.requested):  # else a transition failed as the context is gone
            node.get_logger().fatal(
                node.configure_error or f'autostart failed in state {node.state_label}')
            code = 1
        if code == 0 and not stop.requested:
            rclpy.spin(node, make_executor())
    except ExternalShutdownException:
        pass
    except RuntimeError:  # RCLError: a wait set on a context SIGTERM just shut down
        if rclpy.ok():  # (a known rclpy race, ros2/rclpy#398): else a real failure
            raise
    finally:
        stop.ignore_further()
        if stop.requested:
            sys.unraisablehook = _quiet_rclpy_finalizers
        if node is not None:
            node.close()
        rclpy.try_shutdown()
    return code


def _quiet_rclpy_finalizers(unraisable: Any) -> None:
    """
    Drop errors of rclpy's own finalizers once a signal stopped the node; report any other.

    A signal that shuts the context down while rclpy builds its executor leaves a half-made
    guard condition whose ``__del__`` raises at exit (printed as "Exception ignored ...
    Traceback"): nothing is wrong then, and a clean Ctrl-C must print no traceback.
    """
    if getattr(unraisable.object, '__module__', '').startswith('rclpy'):
        return
    sys.__unraisablehook__(unraisable)


if __name__ == '__main__':
    sys.exit(main())
