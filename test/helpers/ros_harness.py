"""
Helpers for the node tests: the node as a subprocess, and a test-side client over real DDS.

The environment (localhost discovery, a fresh ROS_DOMAIN_ID, field checks) comes from
``conftest.py`` and is inherited by every node process started here.
"""

import math
import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import tempfile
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

from leftovers import kill_releasing_shm

from motion_model_ros.core.angles import quaternion_from_yaw, wrap_angle
from motion_model_ros.ros.cdr import decode_pose_array

REPO = Path(__file__).resolve().parents[2]
Stamp = Tuple[int, int]

RELIABLE = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=50,
                      reliability=ReliabilityPolicy.RELIABLE)
BEST_EFFORT = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=50,
                         reliability=ReliabilityPolicy.BEST_EFFORT)
LATCHED = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                     reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)


def format_parameter(value: Any) -> str:
    """Return ``value`` as the YAML text of a ``-p name:=value`` argument."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else ('.nan' if value != value else
                                                         ('.inf' if value > 0 else '-.inf'))
    if isinstance(value, str):
        return "'" + value + "'"
    return str(value)


def now_stamp() -> Stamp:
    """Return the system time (the clock of a node without sim time) as ``(sec, nanosec)``."""
    return divmod(time.time_ns(), 1_000_000_000)


def stamp_seconds(stamp: Stamp) -> float:
    """Return ``(sec, nanosec)`` in float seconds, exactly as the node converts it."""
    return (stamp[0] * 1_000_000_000 + stamp[1]) / 1e9


def compose(base: Sequence[float], delta: Sequence[float]) -> np.ndarray:
    """Return ``base (+) delta``: ``delta = (dx, dy, dyaw)`` expressed in ``base``'s frame."""
    bx, by, bt = base
    dx, dy, dt = delta
    return np.array([bx + dx * math.cos(bt) - dy * math.sin(bt),
                     by + dx * math.sin(bt) + dy * math.cos(bt), wrap_angle(bt + dt)])


def pose_error(poses: np.ndarray, expected: Sequence[float]) -> float:
    """Return the largest deviation (m or rad, angles wrapped) of ``poses`` from ``expected``."""
    diff = poses - np.asarray(expected, dtype=np.float64)
    diff[:, 2] = wrap_angle(diff[:, 2])
    return float(np.max(np.abs(diff))) if len(poses) else math.inf


class NodeProcess:
    """
    ``python -m motion_model_ros.ros.node`` as a subprocess; output captured in a file.

    The file is in the run's temporary directory and is deleted by :meth:`close` (the output
    stays readable from memory).
    """

    def __init__(self, parameters: Optional[Dict[str, Any]] = None, *,
                 namespace: Optional[str] = None, remaps: Sequence[str] = (),
                 command: Optional[Sequence[str]] = None, extra_args: Sequence[str] = (),
                 env: Optional[Dict[str, str]] = None,
                 pythonpath: Optional[Sequence[str]] = None, cwd: Optional[str] = None) -> None:
        self.command = list(command or [sys.executable, '-m', 'motion_model_ros.ros.node'])
        self.cwd = str(cwd or REPO)
        args = ['--ros-args']
        for name, value in (parameters or {}).items():
            args += ['-p', f'{name}:={format_parameter(value)}']
        if namespace:
            args += ['-r', f'__ns:={namespace}']
        for remap in remaps:
            args += ['-r', remap]
        self.args = args + list(extra_args)
        self.env = dict(os.environ if env is None else env)
        paths = [str(REPO)] if pythonpath is None else [str(p) for p in pythonpath]
        self.env['PYTHONPATH'] = os.pathsep.join(
            paths + [p for p in [self.env.get('PYTHONPATH')] if p])
        # the node's log lines, unbuffered and without colour codes, for assertions
        self.env['RCUTILS_LOGGING_BUFFERED_STREAM'] = '0'
        self.env['RCUTILS_COLORIZED_OUTPUT'] = '0'
        self.process: Optional[subprocess.Popen] = None
        self.returncode: Optional[int] = None
        self._log = tempfile.NamedTemporaryFile(prefix='motion_model_node_', suffix='.log',
                                                delete=False)
        self._closed_output: Optional[str] = None

    def start(self) -> 'NodeProcess':
        self.process = subprocess.Popen(self.command + self.args, cwd=self.cwd, env=self.env,
                                        stdin=subprocess.DEVNULL, stdout=self._log,
                                        stderr=subprocess.STDOUT)
        return self

    @property
    def output(self) -> str:
        """Everything the node printed so far (stdout and stderr)."""
        if self._closed_output is not None:
            return self._closed_output
        with open(self._log.name, encoding='utf-8', errors='replace') as handle:
            return handle.read()

    def alive(self) -> bool:
        return self.process is not None and self.process.poll() is None

    def count(self, pattern: str) -> int:
        """Return how many lines of the output match the regular expression ``pattern``."""
        return sum(1 for line in self.output.splitlines() if re.search(pattern, line))

    def wait_for_output(self, pattern: str, timeout: float = 10.0, count: int = 1) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.count(pattern) >= count:
                return True
            if not self.alive():
                return self.count(pattern) >= count
            time.sleep(0.05)
        return False

    def stop(self, sig: int = signal.SIGINT, timeout: float = 15.0) -> int:
        """Send ``sig``, wait for the exit (kill after ``timeout``) and return the exit code."""
        if self.process is None:
            return 0
        if self.process.poll() is None:
            self.process.send_signal(sig)
            try:
                self.process.wait(timeout)
            except subprocess.TimeoutExpired:
                kill_releasing_shm(self.process)  # its DDS shared memory is removed too
        self.returncode = self.process.returncode
        return self.returncode

    def close(self) -> None:
        """Stop the node, keep its output in memory and delete the log file."""
        if self._closed_output is not None:
            return
        self.stop()
        self._log.close()
        self._closed_output = self.output
        os.unlink(self._log.name)

    def __enter__(self) -> 'NodeProcess':
        return self.start()

    def __exit__(self, *exc: Any) -> None:
        self.close()


class Cloud:
    """One received particlecloud: stamp, frame, poses (N, 3) and the time it arrived."""

    def __init__(self, data: bytes) -> None:
        self.sec, self.nanosec, self.frame_id, self.poses = decode_pose_array(data)
        self.received = time.monotonic()

    @property
    def stamp(self) -> Stamp:
        return (self.sec, self.nanosec)


class RosClient:
    """
    A test-side node in a private context, spinning in a background thread.

    It publishes odometry (reliable and best effort), cmd_vel (Twist or TwistStamped),
    initialpose and optionally /clock, records every particlecloud (raw, decoded with
    :func:`decode_pose_array`) and pose_estimate, and calls the node's services; with
    ``lifecycle`` it also drives the node's lifecycle services and records its transition
    events, with ``diagnostics`` it records the node's statuses on /diagnostics.
    """

    def __init__(self, namespace: str = '', node_name: str = 'motion_model', *,
                 cloud: bool = True, estimate: bool = True, stamped: bool = False,
                 clock: bool = False, odom_topic: str = 'odom', lifecycle: bool = False,
                 diagnostics: bool = False) -> None:
        self.namespace = namespace.rstrip('/')
        self.node_path = f'{self.namespace}/{node_name}'
        self.context = Context()
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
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
        if diagnostics:
            node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics,
                                     RELIABLE)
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

    def wait_for_node(self, timeout: float = 20.0, settle: float = 0.3,
                      publishers: Sequence[Any] = ()) -> None:
        """
        Wait until the node's topics and services matched this client's, then settle.

        ``settle`` seconds more let the node's side of each match complete too (a match is
        seen by both ends at slightly different times; best-effort samples sent before that
        are lost).
        """
        deadline = time.monotonic() + timeout
        pubs = list(publishers) or [self.odom_pub, self.odom_best_effort_pub, self.cmd_pub,
                                    self.initialpose_pub]
        subs = [sub for sub in (self.cloud_sub, self.estimate_sub) if sub is not None]
        clients = [self.reset_client, self.set_client, self.get_client]
        while time.monotonic() < deadline:
            if (all(pub.get_subscription_count() > 0 for pub in pubs)
                    and all(sub.get_publisher_count() > 0 for sub in subs)
                    and all(client.service_is_ready() for client in clients)):
                time.sleep(settle)
                return
            time.sleep(0.05)
        raise TimeoutError(f'node {self.node_path} not matched within {timeout} s')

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

    def publish_clock(self, seconds: float) -> None:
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

    def change_state(self, transition_id: int) -> bool:
        """Request a lifecycle transition (lifecycle_msgs/Transition id); return its success."""
        request = ChangeState.Request()
        request.transition.id = transition_id
        return bool(self._call(self.change_state_client, request, timeout=20.0).success)

    def get_state(self) -> str:
        """Return the node's lifecycle state label."""
        return str(self._call(self.get_state_client, GetState.Request()).current_state.label)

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

    def get_parameters(self, *names: str) -> List[Any]:
        request = GetParameters.Request()
        request.names = [name.replace('__', '.') for name in names]
        values = self._call(self.get_client, request).values
        return [_value(value) for value in values]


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
