"""
Seeded generators of bad input for the reliability tests: messages and malformed CDR bytes.

:class:`MessageFuzzer` makes ``nav_msgs/Odometry``, ``geometry_msgs/Twist``, ``TwistStamped``
and ``PoseWithCovarianceStamped`` messages (rclpy message classes; no rclpy context needed)
along a plausible trajectory, with a chosen share of them spoiled in one or more fields: NaN,
infinities, huge and denormal numbers, zero, denormal, huge and non-finite quaternions,
covariances that are not symmetric, not positive semi-definite or not finite, stamps of zero,
in the far past and future, not canonical (``nanosec >= 10^9``) and going backwards.
:func:`mutate_cdr` spoils serialised bytes: truncation, flipped bytes, garbage, lying string
lengths, unknown encapsulations. Every draw comes from one ``numpy.random.Generator``, so a
seed reproduces a run exactly.
"""

import math
import sys
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple

from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseWithCovarianceStamped, Twist, TwistStamped
from nav_msgs.msg import Odometry
import numpy as np

from motion_model_ros.core.angles import quaternion_from_yaw, wrap_angle

Stamp = Tuple[int, int]

INT32_MIN = -(2 ** 31)
INT32_MAX = 2 ** 31 - 1
UINT32_MAX = 2 ** 32 - 1
DENORMAL = 5e-324
FLOAT_MAX = sys.float_info.max
#: Numbers that break arithmetic: non-finite, overflowing when squared, denormal, signed zero.
SPECIAL_FLOATS = (math.nan, math.inf, -math.inf, 0.0, -0.0, DENORMAL, -DENORMAL, 1e-310,
                  sys.float_info.min, 1e154, -1e154, 1e200, 1e300, -1e300, FLOAT_MAX,
                  -FLOAT_MAX, 1e6, -1e6)
STAMP_KINDS = ('zero', 'far_past', 'far_future', 'backwards', 'non_canonical', 'repeat',
               'int32_min')
QUATERNION_KINDS = ('zero', 'denormal', 'nan', 'inf', 'huge', 'tiny', 'scaled', 'negative')
COVARIANCE_KINDS = ('not_psd', 'asymmetric', 'nan', 'inf', 'huge', 'zero', 'denormal', 'random')
FRAMES = ('odom', 'odom', 'odom', '', 'map', 'odom\u00e9', 'x' * 300)


def seconds_stamp(seconds: float) -> Stamp:
    """Return float ``seconds`` as ``(sec, nanosec)``, clipped into the int32 range of sec."""
    sec = math.floor(seconds)
    nanosec = min(int((seconds - sec) * 1e9), 999_999_999)
    return max(INT32_MIN, min(INT32_MAX, int(sec))), nanosec


def time_msg(stamp: Stamp) -> Time:
    """Return ``(sec, nanosec)`` as a ``builtin_interfaces/Time``."""
    return Time(sec=int(stamp[0]), nanosec=int(stamp[1]))


class MessageFuzzer:
    """
    Adversarial messages around a plausible robot trajectory.

    ``bad`` is the probability that a message is spoiled; a spoiled message has one to three
    bad fields. ``now`` (s) is the clock that good stamps follow; the caller advances it.
    ``kinds`` counts what was generated (``'odometry:stamp:far_future'``, ...), so a test can
    say how many inputs of each kind it tried.
    """

    def __init__(self, rng: np.random.Generator, bad: float = 0.5, now: float = 1.7e9,
                 step: float = 0.05) -> None:
        self.rng = rng
        self.bad = bad
        self.now = now
        self.step = step
        self.pose = np.zeros(3)  # the trajectory's odometry pose (x, y, yaw)
        self.velocity = (0.3, 0.2)  # the trajectory's (v, omega)
        self.last_stamp: Stamp = seconds_stamp(now)
        self.kinds: dict = {}

    # --- scalars -----------------------------------------------------------------------------

    def _count(self, kind: str) -> None:
        self.kinds[kind] = self.kinds.get(kind, 0) + 1

    def _pick(self, options: Sequence):
        return options[int(self.rng.integers(len(options)))]

    def special(self) -> float:
        """Return one of :data:`SPECIAL_FLOATS`."""
        return float(self._pick(SPECIAL_FLOATS))

    def _spoil(self) -> bool:
        spoil = bool(self.rng.random() < self.bad)
        if spoil:
            self._count('spoiled_fields')
        return spoil

    def _fields(self, names: Sequence[str]) -> List[str]:
        """Return the names of one to three fields to spoil."""
        count = min(len(names), int(self.rng.integers(1, 4)))
        return [names[i] for i in self.rng.choice(len(names), count, replace=False)]

    def stamp(self, kind: Optional[str] = None) -> Stamp:
        """Return a stamp: the clock ``now``, or one of :data:`STAMP_KINDS`."""
        if kind is None:
            stamp = seconds_stamp(self.now)
        elif kind == 'zero':
            stamp = (0, 0)
        elif kind == 'far_past':
            stamp = (int(self.rng.integers(1, 1000)), int(self.rng.integers(10 ** 9)))
        elif kind == 'far_future':
            stamp = (INT32_MAX - int(self.rng.integers(0, 1000)), int(self.rng.integers(10 ** 9)))
        elif kind == 'backwards':
            stamp = seconds_stamp(self.now - float(self.rng.uniform(0.001, 100.0)))
        elif kind == 'non_canonical':
            stamp = (seconds_stamp(self.now)[0] - 2, int(self.rng.integers(10 ** 9, UINT32_MAX)))
        elif kind == 'repeat':
            stamp = self.last_stamp
        else:
            stamp = (INT32_MIN, 0)
        self.last_stamp = stamp
        return stamp

    def quaternion(self, yaw: float, kind: Optional[str] = None) -> Tuple[float, ...]:
        """Return the quaternion of ``yaw`` or one of :data:`QUATERNION_KINDS`."""
        q = np.array(quaternion_from_yaw(yaw))
        if kind is None:
            return tuple(float(c) for c in q)
        if kind == 'zero':
            q = np.zeros(4)
        elif kind == 'denormal':
            q = np.array([DENORMAL, 0.0, DENORMAL, DENORMAL])
        elif kind == 'nan':
            q[int(self.rng.integers(4))] = math.nan
        elif kind == 'inf':
            q[int(self.rng.integers(4))] = -math.inf if self.rng.random() < 0.5 else math.inf
        elif kind == 'huge':
            q = q * 1e200
        elif kind == 'tiny':
            q = q * 1e-7  # below the node's threshold for a zero quaternion
        elif kind == 'scaled':
            q = q * 10.0 ** float(self.rng.uniform(-5.0, 5.0))  # non-normalised: legal
        else:
            q = -q  # the same rotation
        return tuple(float(c) for c in q)

    def covariance(self, kind: Optional[str] = None) -> List[float]:
        """Return a row-major 6x6 pose covariance: a plausible one or a spoiled kind."""
        full = np.zeros((6, 6))
        index = np.array([0, 1, 5])
        a = self.rng.normal(0.0, 0.3, (3, 3))
        block = a @ a.T
        if kind == 'not_psd':
            block[0, 0] = -abs(block[0, 0]) - 0.1
        elif kind == 'asymmetric':
            block[0, 1] += 1.0
        elif kind == 'nan':
            block[int(self.rng.integers(3)), int(self.rng.integers(3))] = math.nan
        elif kind == 'inf':
            block[1, 1] = math.inf
        elif kind == 'huge':
            block = block / max(abs(block).max(), 1e-12) * FLOAT_MAX
        elif kind == 'zero':
            block = np.zeros((3, 3))
        elif kind == 'denormal':
            block = np.full((3, 3), DENORMAL)
        elif kind == 'random':
            full = np.array([self.special() for _ in range(36)]).reshape(6, 6)
        full[np.ix_(index, index)] = block
        return [float(c) for c in full.ravel()]

    # --- messages ----------------------------------------------------------------------------

    def advance(self, dt: Optional[float] = None) -> None:
        """Move the trajectory (and the clock) on by ``dt`` seconds (default ``step``)."""
        dt = self.step if dt is None else dt
        v, omega = self.velocity
        self.pose = np.array([self.pose[0] + v * dt * math.cos(self.pose[2]),
                              self.pose[1] + v * dt * math.sin(self.pose[2]),
                              wrap_angle(self.pose[2] + omega * dt)])
        self.now += dt
        if self.rng.random() < 0.05:
            self.velocity = (float(self.rng.uniform(-0.5, 1.0)), float(self.rng.uniform(-1, 1)))

    def _good(self, make):
        bad, self.bad = self.bad, 0.0
        try:
            return make()
        finally:
            self.bad = bad

    def odometry_good(self) -> Odometry:
        """Return the trajectory's odometry message, not spoiled."""
        return self._good(self.odometry)

    def twist_good(self) -> Twist:
        """Return the trajectory's velocity command, not spoiled."""
        return self._good(self.twist)

    def twist_stamped_good(self) -> TwistStamped:
        """Return the trajectory's stamped velocity command, not spoiled."""
        return self._good(self.twist_stamped)

    def initial_pose_good(self) -> PoseWithCovarianceStamped:
        """Return an initial pose near the trajectory, not spoiled."""
        return self._good(self.initial_pose)

    def odometry(self) -> Odometry:
        """Return the trajectory's odometry message, spoiled with probability ``bad``."""
        msg = Odometry()
        msg.header.frame_id = 'odom'
        msg.child_frame_id = 'base_link'
        x, y, yaw = (float(c) for c in self.pose)
        v, omega = self.velocity
        stamp_kind = quaternion_kind = None
        values = {'x': x, 'y': y, 'z': 0.0, 'v': v, 'omega': omega, 'vy': 0.0}
        covariance = [0.0] * 36
        if self._spoil():
            for field in self._fields(('stamp', 'quaternion', 'x', 'y', 'z', 'v', 'omega',
                                       'vy', 'covariance', 'frame')):
                self._count(f'odometry:{field}')
                if field == 'stamp':
                    stamp_kind = self._pick(STAMP_KINDS)
                    self._count(f'odometry:stamp:{stamp_kind}')
                elif field == 'quaternion':
                    quaternion_kind = self._pick(QUATERNION_KINDS)
                    self._count(f'odometry:quaternion:{quaternion_kind}')
                elif field == 'covariance':
                    covariance = [self.special() for _ in range(36)]
                elif field == 'frame':
                    msg.header.frame_id = self._pick(FRAMES)
                    msg.child_frame_id = self._pick(FRAMES)
                else:
                    values[field] = self.special()
        else:
            self._count('odometry:good')
        msg.header.stamp = time_msg(self.stamp(stamp_kind))
        msg.pose.pose.position.x = values['x']
        msg.pose.pose.position.y = values['y']
        msg.pose.pose.position.z = values['z']
        (msg.pose.pose.orientation.x, msg.pose.pose.orientation.y, msg.pose.pose.orientation.z,
         msg.pose.pose.orientation.w) = self.quaternion(yaw, quaternion_kind)
        msg.pose.covariance = covariance
        msg.twist.twist.linear.x = values['v']
        msg.twist.twist.linear.y = values['vy']
        msg.twist.twist.angular.z = values['omega']
        return msg

    def _twist_values(self, prefix: str) -> Tuple[float, float, float]:
        v, omega = self.velocity
        values = {'v': v, 'omega': omega, 'other': 0.0}
        if self._spoil():
            for field in self._fields(('v', 'omega', 'other')):
                self._count(f'{prefix}:{field}')
                values[field] = self.special()
        else:
            self._count(f'{prefix}:good')
        return values['v'], values['omega'], values['other']

    def twist(self) -> Twist:
        """Return the trajectory's velocity command, spoiled with probability ``bad``."""
        msg = Twist()
        msg.linear.x, msg.angular.z, msg.linear.z = self._twist_values('twist')
        return msg

    def twist_stamped(self) -> TwistStamped:
        """Return the trajectory's stamped velocity command, spoiled with probability ``bad``."""
        msg = TwistStamped()
        msg.header.frame_id = 'base_link'
        msg.twist.linear.x, msg.twist.angular.z, msg.twist.linear.z = \
            self._twist_values('twist_stamped')
        kind = None
        if self._spoil():
            kind = self._pick(STAMP_KINDS)
            self._count(f'twist_stamped:stamp:{kind}')
        msg.header.stamp = time_msg(self.stamp(kind))
        return msg

    def initial_pose(self) -> PoseWithCovarianceStamped:
        """Return an initial pose near the trajectory, spoiled with probability ``bad``."""
        msg = PoseWithCovarianceStamped()
        msg.header.frame_id = 'odom'
        x, y, yaw = (float(c) for c in self.pose + self.rng.normal(0.0, 0.2, 3))
        quaternion_kind = covariance_kind = None
        values = {'x': x, 'y': y}
        if self._spoil():
            for field in self._fields(('x', 'y', 'quaternion', 'covariance', 'frame')):
                self._count(f'initialpose:{field}')
                if field == 'quaternion':
                    quaternion_kind = self._pick(QUATERNION_KINDS)
                    self._count(f'initialpose:quaternion:{quaternion_kind}')
                elif field == 'covariance':
                    covariance_kind = self._pick(COVARIANCE_KINDS)
                    self._count(f'initialpose:covariance:{covariance_kind}')
                elif field == 'frame':
                    msg.header.frame_id = self._pick(FRAMES)
                else:
                    values[field] = self.special()
        else:
            self._count('initialpose:good')
        msg.header.stamp = time_msg(self.stamp())
        msg.pose.pose.position.x = values['x']
        msg.pose.pose.position.y = values['y']
        (msg.pose.pose.orientation.x, msg.pose.pose.orientation.y, msg.pose.pose.orientation.z,
         msg.pose.pose.orientation.w) = self.quaternion(yaw, quaternion_kind)
        msg.pose.covariance = self.covariance(covariance_kind)
        return msg


# --- serialised bytes --------------------------------------------------------------------------

MUTATIONS = ('truncate', 'flip', 'garbage', 'string_length', 'encapsulation', 'append',
             'header_only', 'zeros')


def mutate_cdr(rng: np.random.Generator, data: bytes, kind: Optional[str] = None
               ) -> Tuple[str, bytes]:
    """
    Return ``(kind, spoiled)``: serialised message ``data`` spoiled by one of :data:`MUTATIONS`.

    Not every result is invalid: a flipped byte in a float is still a message, which is the
    point (the node must survive what deserialises as well as what does not).
    """
    kind = kind or MUTATIONS[int(rng.integers(len(MUTATIONS)))]
    buffer = bytearray(data)
    if kind == 'truncate':
        buffer = buffer[:int(rng.integers(1, max(2, len(buffer) - 1)))]
    elif kind == 'flip':
        for _ in range(int(rng.integers(1, 9))):
            buffer[int(rng.integers(4, len(buffer)))] = int(rng.integers(256))
    elif kind == 'garbage':
        buffer = bytearray(rng.integers(0, 256, int(rng.integers(1, 2 * len(buffer))),
                                        dtype=np.uint8).tobytes())
    elif kind == 'string_length':
        # the first string (header.frame_id, after the 8-byte stamp) claims to be huge
        if len(buffer) >= 16:
            buffer[12:16] = int(rng.integers(2 ** 16, 2 ** 32)).to_bytes(4, 'little')
        else:
            buffer[0:4] = b'\x00\x01\xff\xff'
    elif kind == 'encapsulation':
        buffer[0:2] = (b'\x00\x00', b'\x00\x02', b'\x00\x07', b'\xff\xff')[int(rng.integers(4))]
    elif kind == 'append':
        buffer += rng.integers(0, 256, int(rng.integers(1, 64)), dtype=np.uint8).tobytes()
    elif kind == 'header_only':
        buffer = buffer[:4]
    else:
        buffer = bytearray(len(buffer))
    return kind, bytes(buffer)


def serialized(messages: Sequence) -> List[bytes]:
    """Return the CDR bytes of ``messages`` (rclpy.serialization, no context needed)."""
    from rclpy.serialization import serialize_message
    return [serialize_message(msg) for msg in messages]


def spoiled_payloads(rng: np.random.Generator, make: Callable[[], object], count: int
                     ) -> List[Tuple[str, bytes]]:
    """Return ``count`` ``(mutation, bytes)`` pairs, each a fresh ``make()`` message spoiled."""
    return [mutate_cdr(rng, data) for data in serialized([make() for _ in range(count)])]


# --- parameters ----------------------------------------------------------------------------

#: Values of a wrong type for any parameter (an int is legal for a float parameter).
WRONG_TYPES = ('1.0', None, [1.0], b'\x01', True, 3, 2.5, 'true', [True], ['odometry'])
BAD_STRINGS = ('', 'ackermann', 'ODOMETRY', 'normal ', '\x00', 'x' * 1000)


def random_parameter_value(rng: np.random.Generator, spec: Any,
                           ranges: Optional[Dict[str, Tuple[float, float]]] = None
                           ) -> Tuple[Any, bool]:
    """
    Return ``(value, surely_valid)`` for a ``params.ParameterSpec``.

    Half the values are legal (within ``ranges[spec.name]`` if given, else the spec's range),
    a quarter out of range, non-finite or not a choice, a quarter of a wrong type. A value
    that is not surely valid may still be legal (an int for a float, a bool's 0 or 1).
    """
    roll = rng.random()
    if roll < 0.5:
        if spec.choices:
            return spec.choices[int(rng.integers(len(spec.choices)))], True
        if spec.kind is bool:
            return bool(rng.integers(2)), True
        if spec.kind is str:
            return spec.default, True
        low, high = (ranges or {}).get(spec.name, (spec.low, spec.high))
        low = -1e3 if low is None else low
        high = 1e3 if high is None else high
        if spec.kind is int:
            return int(rng.integers(int(low), int(high) + 1)), True
        return float(rng.uniform(low, high)), True
    if roll < 0.75:
        if spec.choices or spec.kind is str:
            return BAD_STRINGS[int(rng.integers(len(BAD_STRINGS)))], False
        if spec.kind is bool:
            return int(rng.integers(2)), False
        if spec.kind is int:
            return int(rng.choice([-1, -(2 ** 62), 2 ** 62, 10 ** 8])), False
        return SPECIAL_FLOATS[int(rng.integers(len(SPECIAL_FLOATS)))], False
    return WRONG_TYPES[int(rng.integers(len(WRONG_TYPES)))], False
