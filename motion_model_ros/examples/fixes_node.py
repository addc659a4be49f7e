"""
The rclpy node of the position-fix example (:mod:`.position_fixes`).

Topics (relative): subscribes ``particlecloud`` (geometry_msgs/PoseArray, reliable) and
``ground_truth`` (nav_msgs/Odometry, best effort: matches reliable publishers too); publishes
``particles_in`` (geometry_msgs/PoseArray, reliable, the cloud's frame and stamp) and
``position_fix`` (geometry_msgs/PointStamped: each fix, for plots).

Parameters: ``fix_sigma`` (m, 0.2), ``measurement_sigma`` (m, 0 = ``fix_sigma``),
``fix_period`` (s, 1.0), ``max_truth_gap`` (s, 0.05), ``random_seed`` (-1 = fresh entropy),
``delay`` (s, 0): hold each resampled set until the node clock passed its stamp by this much,
as a slow measurement step would (the motion model node then re-applies the motion since).
"""

from collections import deque
from typing import Any, Deque, Tuple

from builtin_interfaces.msg import Time
from geometry_msgs.msg import PointStamped, PoseArray
from nav_msgs.msg import Odometry
import numpy as np
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

from ..ros.cdr import decode_pose_array, encode_pose_array
from .position_fixes import PositionFixCorrector

NODE_NAME = 'position_fixes'
RELIABLE = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5,
                      reliability=ReliabilityPolicy.RELIABLE)
BEST_EFFORT = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=50,
                         reliability=ReliabilityPolicy.BEST_EFFORT)


class PositionFixNode(Node):
    """Weights the motion model node's clouds by noisy position fixes and resamples them."""

    def __init__(self, node_name: str = NODE_NAME, **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        fix_sigma = self.declare_parameter('fix_sigma', 0.2).value
        measurement_sigma = self.declare_parameter('measurement_sigma', 0.0).value
        fix_period = self.declare_parameter('fix_period', 1.0).value
        max_truth_gap = self.declare_parameter('max_truth_gap', 0.05).value
        seed = self.declare_parameter('random_seed', -1).value
        self._delay_ns = round(self.declare_parameter('delay', 0.0).value * 1e9)
        self._held: Deque[Tuple[int, bytes, PointStamped]] = deque()  # (due ns, set, fix)
        rng = np.random.default_rng(None if seed < 0 else seed)
        self.corrector = PositionFixCorrector(
            fix_sigma, measurement_sigma if measurement_sigma > 0.0 else None, fix_period,
            max_truth_gap, rng)
        self._particles_pub = self.create_publisher(PoseArray, 'particles_in', RELIABLE)
        self._fix_pub = self.create_publisher(PointStamped, 'position_fix', RELIABLE)
        self.create_subscription(Odometry, 'ground_truth', self._on_truth, BEST_EFFORT)
        self.create_subscription(PoseArray, 'particlecloud', self._on_cloud, RELIABLE,
                                 raw=True)
        if self._delay_ns > 0:
            self.create_timer(0.01, self._release)  # node clock: sim time with a replay
        self.get_logger().info(
            f'position fixes every {fix_period:g} s with {fix_sigma:g} m noise, weighted '
            f'with sigma {self.corrector.measurement_sigma:g} m')

    def _on_truth(self, msg: Odometry) -> None:
        stamp = msg.header.stamp
        self.corrector.add_truth(stamp.sec * 1_000_000_000 + stamp.nanosec,
                                 msg.pose.pose.position.x, msg.pose.pose.position.y)

    def _on_cloud(self, data: bytes) -> None:
        sec, nanosec, frame_id, poses = decode_pose_array(data)
        correction = self.corrector.correct(sec * 1_000_000_000 + nanosec, poses)
        if correction is None:
            return
        data = encode_pose_array(correction.poses, frame_id, sec, nanosec)
        fix = PointStamped()
        fix.header.stamp = Time(sec=sec, nanosec=nanosec)
        fix.header.frame_id = frame_id
        fix.point.x, fix.point.y = (float(v) for v in correction.fix)
        if self._delay_ns > 0:
            self._held.append((correction.stamp_ns + self._delay_ns, data, fix))
        else:
            self._send(data, fix)

    def _send(self, data: bytes, fix: PointStamped) -> None:
        self._particles_pub.publish(data)
        self._fix_pub.publish(fix)

    def _release(self) -> None:
        now = self.get_clock().now().nanoseconds
        while self._held and self._held[0][0] <= now:
            _, data, fix = self._held.popleft()
            self._send(data, fix)
