"""
The ROS 2 side: the node and what it shares with the offline mode.

``node`` (the only module here that imports rclpy at load), ``handling`` (its message handling,
shared with the offline mode), ``messages`` (messages to events), ``cdr`` (the cloud's CDR
encoding) and ``interface`` (the node's topics, types and QoS).
"""
