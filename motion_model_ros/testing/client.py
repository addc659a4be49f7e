"""
A test-side ROS client over real DDS: publish the node's inputs, record its outputs.

:class:`RosClient` is a node in a private rclpy context, spinning in a thread of the test
process, on the kit's isolated domain (:mod:`.environment`). It publishes odometry, velocity
commands, initial poses, particle sets (``particles_in``) and ``/clock``, records every
``particlecloud`` (decoded straight from CDR) and ``pose_estimate``, and calls the node's
services. :func:`drive_lifecycle` brings a lifecycle node to a state.
"""

import math
import threading
import time
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple
import uuid

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseArray, PoseWithCovarianceStamped, Twist, TwistStamped
from lifecycle_msgs.msg import TransitionEvent
from lifecycle_msgs.srv import ChangeState, GetState
from nav_msgs.msg import Odometry
import numpy as np
from rcl_interfaces.msg import ParameterType
from rcl_interfaces.srv import GetParameters, SetParameters, SetParametersAtomically
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rosgraph_msgs.msg import Clock
from std_srvs.srv import Trigger

from ..core.angles import quaternion_from_yaw
from ..ros.cdr import decode_pose_array, encode_pose_array
from .assertions import compose, pose_error
from .environment import claim_domain_id, is_isolated, isolate_this_process

Stamp = Tuple[int, int]

RELIABLE = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=50,
                      reliability=ReliabilityPolicy.RELIABLE)
BEST_EFFORT = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=50,
                         reliability=ReliabilityPolicy.BEST_EFFORT)
LATCHED = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                     reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)


#: Seconds :meth:`RosClient.wait_for_node` waits for the node's own counts (two or three of
#: its 1 Hz statuses) before it falls back to its fixed settle.
NODE_SIDE_WAIT = 5.0


def now_stamp() -> Stamp:
    """Return the system time (the clock of a node without sim time) as ``(sec, nanosec)``."""
    return divmod(time.time_ns(), 1_000_000_000)


def stamp_seconds(stamp: Stamp) -> float:
    """Return ``(sec, nanosec)`` in float seconds, exactly as the node converts it."""
    return (stamp[0] * 1_000_000_000 + stamp[1]) / 1e9


def seconds_stamp(seconds: float) -> Stamp:
    """Return float seconds as ``(sec, nanosec)``, rounded to the nanosecond."""
    return divmod(round(seconds * 1e9), 1_000_000_000)


def _private_context() -> Context:
    """Initialise a private rclpy context on the kit's domain, localhost only."""
    if not is_isolated():
        isolate_this_process()  # rclpy reads the discovery range from the environment
    context = Context()
    rclpy.init(context=context, domain_id=claim_domain_id(),
               signal_handler_options=SignalHandlerOptions.NO)
    return context


class Cloud:
    """One received particlecloud: stamp, frame, poses (N, 3) and the time it arrived."""

    def __init__(self, data: bytes) -> None:
        self.sec, self.nanosec, self.frame_id, self.poses = decode_pose_array(data)
        self.received = time.monotonic()  # wall clock (s) at receipt

    @property
    def stamp(self) -> Stamp:
        """Return the header stamp ``(sec, nanosec)``."""
        return (self.sec, self.nanosec)

    @property
    def stamp_ns(self) -> int:
        """Return the header stamp in ns."""
        return self.sec * 1_000_000_000 + self.nanosec


class RosClient:
    """
    A test-side node in a private context, spinning in a background thread.

    It publishes odometry (reliable and best effort), cmd_vel (Twist or TwistStamped),
    initialpose, particle sets on ``particles_in`` (reliable and best effort) and optionally
    /clock, records every particlecloud (raw, decoded with :func:`decode_pose_array`) and
    pose_estimate, and calls the node's services; with ``lifecycle`` it also drives the node's
    lifecycle services and records its transition events, with ``diagnostics`` it records the
    node's statuses on /diagnostics.

    :param namespace: the namespace of the node under test (topics are relative to it).
    :param node_name: its name (for the service names).
    :param cloud: subscribe to ``particlecloud``.
    :param estimate: subscribe to ``pose_estimate``.
    :param stamped: publish ``cmd_vel`` as TwistStamped.
    :param clock: publish ``/clock`` (:meth:`publish_clock`).
    :param odom_topic: the odometry topic name.
    :param particles_in: :meth:`wait_for_node` also waits for the node's ``particles_in``
        subscription (the publishers exist either way).
    :param lifecycle: create the ``change_state`` / ``get_state`` clients and record
        ``transition_event``.
    :param diagnostics: record the node's statuses on ``/diagnostics`` (by default; with
        them :meth:`wait_for_node` waits until the node itself matched this client).
    """

    def __init__(self, namespace: str = '', node_name: str = 'motion_model', *,
                 cloud: bool = True, estimate: bool = True, stamped: bool = False,
                 clock: bool = False, odom_topic: str = 'odom',
                 particles_in: bool = False, lifecycle: bool = False,
                 diagnostics: bool = True) -> None:
        self.namespace = namespace.rstrip('/')
        self.node_path = f'{self.namespace}/{node_name}'
        self.context = _private_context()
        self.node = rclpy.create_node(f'test_client_{uuid.uuid4().hex[:8]}',
                                      namespace=self.namespace or '/', context=self.context)
        node = self.node
        self.odom_pub = node.create_publisher(Odometry, odom_topic, RELIABLE)
        self.odom_best_effort_pub = node.create_publisher(Odometry, odom_topic, BEST_EFFORT)
        self.cmd_pub = node.create_publisher(TwistStamped if stamped else Twist, 'cmd_vel',
                                             RELIABLE)
        self.initialpose_pub = node.create_publisher(PoseWithCovarianceStamped, 'initialpose',
                                                     RELIABLE)
        self.clock_pub = node.create_publisher(Clock, '/clock', RELIABLE) if clock else None
        self.particles_pub = node.create_publisher(PoseArray, 'particles_in', RELIABLE)
        self.particles_best_effort_pub = node.create_publisher(PoseArray, 'particles_in',
                                                               BEST_EFFORT)
        self._wait_for_particles_in = particles_in
        self._lock = threading.Condition()
        self.clouds: List[Cloud] = []
        self.estimates: List[PoseWithCovarianceStamped] = []
        self.non_finite_clouds = 0
        self.cloud_sub = (node.create_subscription(PoseArray, 'particlecloud', self._on_cloud,
                                                   RELIABLE, raw=True) if cloud else None)
        self.estimate_sub = node.create_subscription(
            PoseWithCovarianceStamped, 'pose_estimate', self._on_estimate,
            LATCHED) if estimate else None
        self.reset_client = node.create_client(Trigger, f'{self.node_path}/reset')
        self.set_client = node.create_client(SetParameters, f'{self.node_path}/set_parameters')
        self.set_atomic_client = node.create_client(
            SetParametersAtomically, f'{self.node_path}/set_parameters_atomically')
        self.get_client = node.create_client(GetParameters, f'{self.node_path}/get_parameters')
        self.transitions: List[Tuple[str, str]] = []  # (start, goal) state labels
        self.statuses: List[DiagnosticStatus] = []
        if lifecycle:
            self.change_state_client = node.create_client(
                ChangeState, f'{self.node_path}/change_state')
            self.get_state_client = node.create_client(GetState, f'{self.node_path}/get_state')
            node.create_subscription(TransitionEvent, f'{self.node_path}/transition_event',
                                     self._on_transition, RELIABLE)
        self.diagnostics_sub = (node.create_subscription(
            DiagnosticArray, '/diagnostics', self._on_diagnostics, RELIABLE)
            if diagnostics else None)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(node)
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()
        self.odom_pose = np.zeros(3)  # the last odometry pose published

    def _spin(self) -> None:
        while self.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception:  # context shut down while waiting
                break

    def close(self) -> None:
        """Shut the client's context down and stop its thread."""
        self.context.try_shutdown()
        self._thread.join(5.0)
        self.executor.shutdown()
        self.node.destroy_node()

    # --- recording -------------------------------------------------------------------------

    def _on_cloud(self, data: bytes) -> None:
        cloud = Cloud(data)
        with self._lock:
            if not np.all(np.isfinite(cloud.poses)):
                self.non_finite_clouds += 1
            self.clouds.append(cloud)
            self._lock.notify_all()

    def _on_estimate(self, msg: PoseWithCovarianceStamped) -> None:
        with self._lock:
            self.estimates.append(msg)
            self._lock.notify_all()

    def _on_transition(self, msg: TransitionEvent) -> None:
        with self._lock:
            self.transitions.append((msg.start_state.label, msg.goal_state.label))
            self._lock.notify_all()

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        name = self.node_path.lstrip('/') + ':'  # the node's statuses only
        with self._lock:
            self.statuses += [status for status in msg.status if status.name.startswith(name)]
            self._lock.notify_all()

    def wait_for_status(self, predicate: Callable[[DiagnosticStatus], bool],
                        timeout: float = 5.0) -> Optional[DiagnosticStatus]:
        """Return the first status from now on that satisfies ``predicate``."""
        deadline = time.monotonic() + timeout
        with self._lock:
            index = len(self.statuses)
            while True:
                while index < len(self.statuses):
                    if predicate(self.statuses[index]):
                        return self.statuses[index]
                    index += 1
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return None
                self._lock.wait(remaining)

    def mark(self) -> Tuple[int, int]:
        """Return the counts of clouds and estimates received so far (for ``since=``)."""
        with self._lock:
            return len(self.clouds), len(self.estimates)

    def clouds_since(self, mark: Tuple[int, int]) -> List[Cloud]:
        with self._lock:
            return list(self.clouds[mark[0]:])

    def estimates_since(self, mark: Tuple[int, int]) -> List[PoseWithCovarianceStamped]:
        with self._lock:
            return list(self.estimates[mark[1]:])

    def wait_for_cloud(self, since: Tuple[int, int],
                       predicate: Callable[[Cloud], bool] = lambda cloud: True,
                       timeout: float = 5.0) -> Optional[Cloud]:
        """Return the first cloud received after ``since`` that satisfies ``predicate``."""
        deadline = time.monotonic() + timeout
        index = since[0]
        with self._lock:
            while True:
                while index < len(self.clouds):
                    if predicate(self.clouds[index]):
                        return self.clouds[index]
                    index += 1
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return None
                self._lock.wait(remaining)

    def wait_for_stamp(self, since: Tuple[int, int], stamp: Stamp,
                       timeout: float = 5.0) -> Optional[Cloud]:
        return self.wait_for_cloud(since, lambda cloud: cloud.stamp == tuple(stamp), timeout)

    def wait_for_estimate(self, since: Tuple[int, int],
                          predicate: Callable[[Any], bool] = lambda msg: True,
                          timeout: float = 5.0) -> Optional[PoseWithCovarianceStamped]:
        deadline = time.monotonic() + timeout
        index = since[1]
        with self._lock:
            while True:
                while index < len(self.estimates):
                    if predicate(self.estimates[index]):
                        return self.estimates[index]
                    index += 1
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return None
                self._lock.wait(remaining)

    # --- discovery -------------------------------------------------------------------------

    def wait_for_node(self, timeout: float = 20.0, settle: float = 1.0,
                      publishers: Sequence[Any] = ()) -> None:
        """
        Wait until the node's topics and services matched this client's, on both sides.

        A match is seen by both ends at different times, the node's side up to some tenths of
        a second later on a loaded machine, and best-effort samples sent before it are lost.
        So, once this client's side matched, the wait goes on until a status the node
        computed after that (the second one received) counts at least as many publishers on
        each of the waited-for topics, and subscriptions on the cloud and estimate, as this
        client's graph holds (:meth:`_node_side_matched`). A node that is not active reports
        no such counts, and without ``diagnostics`` there are none; then, and if the counts
        are not reached within :data:`NODE_SIDE_WAIT` s, it waits ``settle`` seconds instead.

        :raises TimeoutError: this client's side not matched within ``timeout`` s.
        """
        deadline = time.monotonic() + timeout
        pubs = list(publishers) or [self.odom_pub, self.odom_best_effort_pub, self.cmd_pub,
                                    self.initialpose_pub]
        if self._wait_for_particles_in and not publishers:
            pubs += [self.particles_pub, self.particles_best_effort_pub]
        subs = [sub for sub in (self.cloud_sub, self.estimate_sub) if sub is not None]
        clients = [self.reset_client, self.set_client, self.get_client]
        while time.monotonic() < deadline:
            if (all(pub.get_subscription_count() > 0 for pub in pubs)
                    and all(sub.get_publisher_count() > 0 for sub in subs)
                    and all(client.service_is_ready() for client in clients)):
                break
            time.sleep(0.05)
        else:
            raise TimeoutError(f'node {self.node_path} not matched within {timeout} s')
        if not self._node_side_matched(pubs, subs,
                                       min(deadline, time.monotonic() + NODE_SIDE_WAIT)):
            time.sleep(settle)

    def _node_side_matched(self, pubs: Sequence[Any], subs: Sequence[Any],
                           deadline: float) -> bool:
        """
        Wait until the node's own counts cover this client's endpoints (True).

        The first status received after this client's side matched may have been computed
        before; the next ones were computed after it. Each counts the node's matched
        publishers (``<topic> publishers``) and subscriptions (``<topic> subscribers``) by
        resolved name (``<topic> topic``); they must reach the counts of this client's graph
        (its own endpoints and every other client's it knows of, of the same message type).
        False: no diagnostics, a node that is not active, or not reached by ``deadline``.
        """
        if self.diagnostics_sub is None:
            return False
        with self._lock:
            index = len(self.statuses) + 1  # skip the first status from now on
        while True:
            with self._lock:
                while len(self.statuses) <= index:
                    remaining = deadline - time.monotonic()
                    if remaining <= 0:
                        return False
                    self._lock.wait(remaining)
                status = self.statuses[index]
                index += 1
            values = status_values(status)
            if values.get('lifecycle state') != 'active':
                return False  # an inactive node has no inputs to match
            counts = {values[key]: values.get(key[:-len('topic')] + kind, '')
                      for key in values if key.endswith(' topic')
                      for kind in ('publishers', 'subscribers')
                      if key[:-len('topic')] + kind in values}
            node = self.node
            wanted = ([(pub.topic_name, _endpoints(node.get_publishers_info_by_topic,
                                                   pub.topic_name, pub.msg_type))
                       for pub in pubs]
                      + [(sub.topic_name, _endpoints(node.get_subscriptions_info_by_topic,
                                                     sub.topic_name, sub.msg_type))
                         for sub in subs])
            if all(counts.get(topic, '').isdigit() and int(counts[topic]) >= count
                   for topic, count in wanted):
                return True

    def node_names(self) -> List[str]:
        return [ns.rstrip('/') + '/' + name
                for name, ns in self.node.get_node_names_and_namespaces()]

    # --- publishing ------------------------------------------------------------------------

    def odometry(self, pose: Sequence[float], twist: Tuple[float, float] = (0.0, 0.0),
                 stamp: Optional[Stamp] = None, quaternion: Optional[Sequence[float]] = None,
                 best_effort: bool = False) -> Stamp:
        """Publish a nav_msgs/Odometry at ``pose`` (x, y, yaw) and return its stamp."""
        stamp = stamp or now_stamp()
        msg = Odometry()
        msg.header.stamp = Time(sec=int(stamp[0]), nanosec=int(stamp[1]))
        msg.header.frame_id = 'odom'
        msg.child_frame_id = 'base_link'
        msg.pose.pose.position.x = float(pose[0])
        msg.pose.pose.position.y = float(pose[1])
        q = quaternion if quaternion is not None else _quaternion(float(pose[2]))
        (msg.pose.pose.orientation.x, msg.pose.pose.orientation.y,
         msg.pose.pose.orientation.z, msg.pose.pose.orientation.w) = (float(c) for c in q)
        msg.twist.twist.linear.x = float(twist[0])
        msg.twist.twist.angular.z = float(twist[1])
        (self.odom_best_effort_pub if best_effort else self.odom_pub).publish(msg)
        if all(map(math.isfinite, pose)) and all(map(math.isfinite, q)) and any(q):
            self.odom_pose = np.array([float(v) for v in pose])  # the node takes it
        return stamp

    def move(self, delta: Sequence[float], **kwargs: Any) -> Stamp:
        """Publish odometry at ``odom_pose (+) delta`` (a motion in the robot's frame)."""
        return self.odometry(compose(self.odom_pose, delta), **kwargs)

    def command(self, v: float, omega: float, stamp: Optional[Stamp] = None) -> None:
        """Publish cmd_vel: a Twist, or a TwistStamped when ``stamp`` is given."""
        if stamp is None:
            msg = Twist()
            msg.linear.x = float(v)
            msg.angular.z = float(omega)
        else:
            msg = TwistStamped()
            msg.header.stamp = Time(sec=int(stamp[0]), nanosec=int(stamp[1]))
            msg.twist.linear.x = float(v)
            msg.twist.angular.z = float(omega)
        self.cmd_pub.publish(msg)

    def initial_pose(self, mean: Sequence[float], cov_xyt: Any, frame_id: str = 'odom',
                     quaternion: Optional[Sequence[float]] = None) -> None:
        msg = PoseWithCovarianceStamped()
        msg.header.frame_id = frame_id
        msg.header.stamp = Time(sec=int(now_stamp()[0]), nanosec=int(now_stamp()[1]))
        msg.pose.pose.position.x = float(mean[0])
        msg.pose.pose.position.y = float(mean[1])
        q = quaternion if quaternion is not None else _quaternion(float(mean[2]))
        (msg.pose.pose.orientation.x, msg.pose.pose.orientation.y,
         msg.pose.pose.orientation.z, msg.pose.pose.orientation.w) = (float(c) for c in q)
        full = np.zeros((6, 6))
        index = np.array([0, 1, 5])
        full[np.ix_(index, index)] = np.asarray(cov_xyt, dtype=np.float64)
        msg.pose.covariance = [float(c) for c in full.ravel()]
        self.initialpose_pub.publish(msg)

    def anchor(self, mean: Sequence[float], timeout: float = 5.0) -> Cloud:
        """Re-draw the cloud with zero covariance at ``mean`` and wait until it is published."""
        for _ in range(3):  # initialpose is best effort at the node: retry a lost one
            mark = self.mark()
            self.initial_pose(mean, np.zeros((3, 3)))
            cloud = self.wait_for_cloud(mark, lambda c: pose_error(c.poses, mean) < 1e-9,
                                        timeout / 3)
            if cloud is not None:
                return cloud
        raise TimeoutError(f'no cloud at {mean} after initialpose')

    def odometry_until_cloud(self, pose: Sequence[float], attempts: int = 3,
                             timeout: float = 5.0) -> Tuple[Stamp, Cloud]:
        """
        Publish one odometry message until a cloud with its stamp arrives; return both.

        For a message whose cloud must arrive: a node's first odometry pose (it anchors the
        cloud and publishes it), or the first motion after an activation. The node subscribes
        best effort, so a message sent before its side of the match is lost; the same message
        again (same stamp, same pose) is no motion, so a copy that arrives after the first
        changes nothing.

        :raises TimeoutError: no such cloud after ``attempts`` sends, ``timeout`` s in all.
        """
        stamp = now_stamp()
        mark = self.mark()
        for _ in range(attempts):
            self.odometry(pose, stamp=stamp)
            cloud = self.wait_for_stamp(mark, stamp, timeout / attempts)
            if cloud is not None:
                return stamp, cloud
        raise TimeoutError(f'no cloud stamped {stamp} after {attempts} odometry messages')

    def particles(self, poses: np.ndarray, stamp: Optional[Stamp] = None,
                  frame_id: str = 'odom', best_effort: bool = False) -> Stamp:
        """
        Publish ``poses`` ((N, 3): x, y, yaw in m, rad) on ``particles_in``; return the stamp.

        ``stamp`` defaults to the system time (the node's clock without sim time).
        """
        stamp = stamp or now_stamp()
        data = encode_pose_array(np.asarray(poses, dtype=np.float64).reshape(-1, 3),
                                 frame_id, int(stamp[0]), int(stamp[1]))
        (self.particles_best_effort_pub if best_effort else self.particles_pub).publish(data)
        return stamp

    def publish_clock(self, seconds: float) -> None:
        """Publish ``seconds`` on ``/clock`` (needs ``clock=True``)."""
        sec, nanosec = divmod(round(seconds * 1e9), 1_000_000_000)
        self.clock_pub.publish(Clock(clock=Time(sec=int(sec), nanosec=int(nanosec))))

    # --- services --------------------------------------------------------------------------

    def _call(self, client: Any, request: Any, timeout: float = 5.0) -> Any:
        if not client.wait_for_service(timeout_sec=timeout):
            raise TimeoutError(f'service {client.srv_name} not available')
        future = client.call_async(request)
        done = threading.Event()
        future.add_done_callback(lambda _: done.set())
        if not done.wait(timeout):
            raise TimeoutError(f'service {client.srv_name} did not answer')
        return future.result()

    def reset(self) -> Trigger.Response:
        return self._call(self.reset_client, Trigger.Request())

    def set_parameters(self, **values: Any) -> List[Any]:
        """Set parameters one by one (names with '.' given as '__'); return the results."""
        request = SetParameters.Request()
        request.parameters = [_parameter(name, value) for name, value in values.items()]
        return list(self._call(self.set_client, request).results)

    def set(self, **values: Any) -> None:
        """Set parameters and assert that every change was accepted."""
        for (name, value), result in zip(values.items(), self.set_parameters(**values)):
            assert result.successful, f'{name}={value!r} rejected: {result.reason}'

    def set_parameters_atomically(self, **values: Any) -> Any:
        request = SetParametersAtomically.Request()
        request.parameters = [_parameter(name, value) for name, value in values.items()]
        return self._call(self.set_atomic_client, request).result

    def change_state(self, transition_id: int) -> bool:
        """Request a lifecycle transition (lifecycle_msgs/Transition id); return its success."""
        request = ChangeState.Request()
        request.transition.id = transition_id
        return bool(self._call(self.change_state_client, request, timeout=20.0).success)

    def get_state(self) -> str:
        """Return the node's lifecycle state label."""
        return str(self._call(self.get_state_client, GetState.Request()).current_state.label)

    def get_parameters(self, *names: str) -> List[Any]:
        request = GetParameters.Request()
        request.names = [name.replace('__', '.') for name in names]
        values = self._call(self.get_client, request).values
        return [_value(value) for value in values]


def _quaternion(yaw: float) -> Tuple[float, float, float, float]:
    # a non-finite yaw becomes a non-finite quaternion (bad input for the node to reject)
    return quaternion_from_yaw(yaw) if math.isfinite(yaw) else (0.0, 0.0, yaw, 1.0)


def _parameter(name: str, value: Any) -> Any:
    return Parameter(name.replace('__', '.'), value=value).to_parameter_msg()


def _value(value: Any) -> Any:
    return {ParameterType.PARAMETER_BOOL: lambda v: v.bool_value,
            ParameterType.PARAMETER_INTEGER: lambda v: v.integer_value,
            ParameterType.PARAMETER_DOUBLE: lambda v: v.double_value,
            ParameterType.PARAMETER_STRING: lambda v: v.string_value,
            }.get(value.type, lambda v: None)(value)


def _endpoints(info_by_topic: Callable[[str], Any], topic: str, msg_type: Any) -> int:
    """Return how many endpoints of ``msg_type`` this node's graph holds on ``topic``."""
    package, kind = msg_type.__module__.split('.')[:2]
    name = f'{package}/{kind}/{msg_type.__name__}'  # e.g. nav_msgs/msg/Odometry
    return sum(1 for info in info_by_topic(topic) if info.topic_type == name)


def status_values(status: DiagnosticStatus) -> Dict[str, str]:
    """Return the key-values of a diagnostic status as a dict."""
    return {pair.key: pair.value for pair in status.values}


def wait_until(condition: Callable[[], bool], timeout: float = 10.0) -> bool:
    """Poll ``condition`` every 50 ms until it holds (True) or ``timeout`` s passed (False)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.05)
    return condition()


def wait_for_graph(subscribers: Optional[Dict[str, int]] = None,
                   publishers: Optional[Dict[str, int]] = None, timeout: float = 30.0) -> None:
    """
    Wait until each topic has at least the given numbers of subscribers and publishers.

    For a stack started as processes: e.g. ``wait_for_graph({'particlecloud': 1})`` before a
    replay, so that a measurement node hears the first clouds (discovery takes a moment, more
    on a loaded machine). Names as seen from the root namespace (``'particlecloud'`` is
    ``/particlecloud``).

    :raises TimeoutError: not all were seen within ``timeout`` s.
    """
    context = _private_context()
    node = rclpy.create_node(f'test_graph_{uuid.uuid4().hex[:8]}', context=context)
    try:
        def ready() -> bool:
            return (all(node.count_subscribers(topic) >= count
                        for topic, count in (subscribers or {}).items())
                    and all(node.count_publishers(topic) >= count
                            for topic, count in (publishers or {}).items()))
        if not wait_until(ready, timeout):
            raise TimeoutError(f'subscribers {subscribers}, publishers {publishers} not all '
                               f'seen within {timeout} s')
    finally:
        node.destroy_node()
        context.try_shutdown()


def drive_lifecycle(node_path: str, target: str, timeout: float = 20.0) -> str:
    """
    Bring the lifecycle node ``node_path`` from its current state to ``target``; return it.

    ``target`` is a primary state label: ``'unconfigured'``, ``'inactive'`` or ``'active'``.
    Uses the node's ``get_state`` and ``change_state`` services (``lifecycle_msgs``), going
    up with configure and activate, down with deactivate and cleanup.

    :raises TimeoutError: the services do not answer within ``timeout`` s.
    :raises RuntimeError: a transition failed, or the node is in another state
        (finalized, error processing).
    """
    from lifecycle_msgs.msg import State, Transition
    from lifecycle_msgs.srv import ChangeState, GetState
    order = ['unconfigured', 'inactive', 'active']
    if target not in order:
        raise ValueError(f'target must be one of {order}, got {target!r}')
    up = {'unconfigured': Transition.TRANSITION_CONFIGURE,
          'inactive': Transition.TRANSITION_ACTIVATE}
    down = {'active': Transition.TRANSITION_DEACTIVATE,
            'inactive': Transition.TRANSITION_CLEANUP}
    labels = {State.PRIMARY_STATE_UNCONFIGURED: 'unconfigured',
              State.PRIMARY_STATE_INACTIVE: 'inactive', State.PRIMARY_STATE_ACTIVE: 'active'}
    context = _private_context()
    node = rclpy.create_node(f'test_lifecycle_{uuid.uuid4().hex[:8]}', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    deadline = time.monotonic() + timeout
    try:
        get_state = node.create_client(GetState, f'{node_path}/get_state')
        change_state = node.create_client(ChangeState, f'{node_path}/change_state')

        def call(client: Any, request: Any) -> Any:
            while not client.service_is_ready():
                if time.monotonic() > deadline:
                    raise TimeoutError(f'{client.srv_name} not available within {timeout} s')
                executor.spin_once(timeout_sec=0.05)
            future = client.call_async(request)
            executor.spin_until_future_complete(future, max(0.0, deadline - time.monotonic()))
            if not future.done():
                raise TimeoutError(f'{client.srv_name} did not answer within {timeout} s')
            return future.result()

        while True:
            state = call(get_state, GetState.Request()).current_state
            label = labels.get(state.id)
            if label is None:
                raise RuntimeError(f'{node_path} is in lifecycle state {state.label!r}')
            if label == target:
                return label
            step = (up if order.index(label) < order.index(target) else down)[label]
            result = call(change_state, ChangeState.Request(
                transition=Transition(id=step)))
            if not result.success:
                raise RuntimeError(f'{node_path}: transition {step} from {label!r} failed')
    finally:
        executor.shutdown()
        node.destroy_node()
        context.try_shutdown()
