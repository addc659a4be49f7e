"""
The node's interface, once: topic names, message types, QoS and depths (no rclpy import).

The node builds its rclpy profiles from these (:func:`qos_profile`), the offline mode writes
them into its bags' metadata (:func:`motion_model_ros.bags.qos.offered_qos`), and the README's
topic list is checked against them. Names are relative, so namespaces and remapping apply.
"""

from dataclasses import dataclass
from typing import Any

from ..errors import ToolError
from ..params import DEFAULT_NODE_NAME

NODE_NAME = DEFAULT_NODE_NAME


@dataclass(frozen=True)
class Endpoint:
    """
    One topic of the node: relative name, message type, and the QoS it uses.

    ``depth``: keep-last history depth; ``reliable``: reliable, else best effort (which also
    matches reliable publishers); ``transient_local``: late joiners get the last ``depth``.
    """

    name: str
    msgtype: str
    depth: int
    reliable: bool
    transient_local: bool = False

    @property
    def absolute(self) -> str:
        """Return the name in the root namespace (what a bag records)."""
        return self.name if self.name.startswith('/') else '/' + self.name


# Inputs, best effort. Odometry may come at 100 Hz and one update of a large cloud takes
# milliseconds, so keep a few hundred milliseconds of it; commands may come in 1 kHz bursts
# (each one is motion: none may be overwritten while an update runs), so keep 100 ms of those.
# The node takes what queued up at once, as one update (node._subscribe, coalesce).
ODOM = Endpoint('odom', 'nav_msgs/msg/Odometry', 20, reliable=False)
CMD_VEL = Endpoint('cmd_vel', 'geometry_msgs/msg/Twist', 100, reliable=False)
CMD_VEL_STAMPED = Endpoint('cmd_vel', 'geometry_msgs/msg/TwistStamped', 100, reliable=False)
INITIALPOSE = Endpoint('initialpose', 'geometry_msgs/msg/PoseWithCovarianceStamped', 5,
                       reliable=False)
# Sets from a measurement step (best effort also matches reliable publishers); a few suffice,
# each replaces the last.
PARTICLES_IN = Endpoint('particles_in', 'geometry_msgs/msg/PoseArray', 5, reliable=False)
# Outputs, reliable. A cloud of 10^5 particles is 5.6 MB; a short history bounds what DDS
# keeps for resends. It is volatile: a new subscriber gets the current cloud from the node
# (the publisher's matched event), never an old one from the history. The estimate is
# published on every update and transient local: late joiners get the current one.
CLOUD = Endpoint('particlecloud', 'geometry_msgs/msg/PoseArray', 5, reliable=True)
POSE_ESTIMATE = Endpoint('pose_estimate', 'geometry_msgs/msg/PoseWithCovarianceStamped', 1,
                         reliable=True, transient_local=True)
#: The node's health at 1 Hz, in every lifecycle state; absolute, as diagnostic aggregators
#: expect, and with diagnostic_updater's depth.
DIAGNOSTICS = Endpoint('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray', 10, reliable=True)
#: The node's service (std_srvs/Trigger): re-draw the cloud.
RESET_SERVICE = '~/reset'


def qos_profile(endpoint: Endpoint) -> Any:
    """Return the rclpy ``QoSProfile`` of ``endpoint`` (imports rclpy)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=endpoint.depth,
        reliability=(ReliabilityPolicy.RELIABLE if endpoint.reliable
                     else ReliabilityPolicy.BEST_EFFORT),
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if endpoint.transient_local
                    else DurabilityPolicy.VOLATILE))


def absolute_topic(name: str) -> str:
    """
    Return ``name`` with a leading slash (topics of a bag are in the root namespace).

    :raises ToolError: an empty name or ``/``.
    """
    name = name.strip()
    if not name or name == '/':
        raise ToolError(f'invalid topic name {name!r}')
    return name if name.startswith('/') else '/' + name
