"""
QoS as bags record it and as rclpy needs it: parsing offered profiles, and building them.

A bag stores each topic's offered QoS (``offered_qos_profiles``) in one of several forms
(:func:`parse_offered_qos`); the player publishes with what they offered
(:func:`qos_from_offered`), the recorder subscribes to match every publisher
(:func:`subscription_qos`) and stores what they offered (:func:`qos_to_bag`), and bags written
from the node's interface get :func:`offered_qos`. rclpy is imported only by the functions
that return rclpy profiles.
"""

from dataclasses import dataclass
import functools
from typing import Any, Dict, List, Sequence

from rosbags.interfaces import (
    Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime)

from ..ros.interface import Endpoint
from .errors import BagError

#: History depth used when a bag records none (Humble-era bags record depth 0).
DEFAULT_DEPTH = 10
#: Subscription depth of the recorder: deep, so a burst in --fast mode is not overwritten.
RECORD_DEPTH = 1000
#: rmw's "unspecified" duration: the DDS default, i.e. infinite.
_UNSPECIFIED = QosTime(0, 0)


def offered_qos(depth: int, reliable: bool, transient_local: bool = False) -> List[Qos]:
    """Return one offered profile (keep-last ``depth``, durations unspecified) for a bag."""
    return [Qos(QosHistory.KEEP_LAST, depth,
                QosReliability.RELIABLE if reliable else QosReliability.BEST_EFFORT,
                QosDurability.TRANSIENT_LOCAL if transient_local else QosDurability.VOLATILE,
                _UNSPECIFIED, _UNSPECIFIED, QosLiveliness.AUTOMATIC, _UNSPECIFIED, False)]


def endpoint_qos(endpoint: Endpoint) -> List[Qos]:
    """Return what the node offers on ``endpoint``, as a bag records it."""
    return offered_qos(endpoint.depth, endpoint.reliable, endpoint.transient_local)


_RELIABILITY_NAMES = {
    'system_default': 'default', 'reliable': 'reliable', 'best_effort': 'best_effort',
    'unknown': 'default', 'best_available': 'default',
}
_RELIABILITY_INTS = {0: 'default', 1: 'reliable', 2: 'best_effort', 3: 'default', 4: 'default'}
_DURABILITY_NAMES = {
    'system_default': 'default', 'transient_local': 'transient_local', 'volatile': 'volatile',
    'unknown': 'default', 'best_available': 'default',
}
_DURABILITY_INTS = {0: 'default', 1: 'transient_local', 2: 'volatile', 3: 'default',
                    4: 'default'}
_HISTORY_NAMES = {'system_default': 'default', 'keep_last': 'keep_last',
                  'keep_all': 'keep_all', 'unknown': 'default'}
_HISTORY_INTS = {0: 'default', 1: 'keep_last', 2: 'keep_all', 3: 'default'}


def _policy(value: object, names: Dict[str, str], ints: Dict[int, str]) -> str:
    """Normalise one QoS policy given as an rosbags enum, an int or a (rmw) name."""
    if hasattr(value, 'name') and not isinstance(value, (int, str)):  # enum member
        value = value.name
    if isinstance(value, bool):
        return 'default'
    if isinstance(value, int):
        return ints.get(value, 'default')
    if isinstance(value, str):
        text = value.strip().lower()
        if text.lstrip('-').isdigit():
            return ints.get(int(text), 'default')
        for prefix in ('rmw_qos_policy_reliability_', 'rmw_qos_policy_durability_',
                       'rmw_qos_policy_history_'):
            if text.startswith(prefix):
                text = text[len(prefix):]
        return names.get(text, 'default')
    return 'default'


@dataclass(frozen=True)
class OfferedQos:
    """
    One recorded offered QoS profile, normalised.

    Each policy is ``'default'`` when the bag says system default, unknown or best available.
    ``depth`` is the history depth (0 when not recorded).
    """

    reliability: str = 'default'
    durability: str = 'default'
    history: str = 'default'
    depth: int = 0


def _attribute(item: object, key: str, default: object = None) -> object:
    return getattr(item, key, default)


def parse_offered_qos(profiles: object) -> List[OfferedQos]:
    """
    Parse ``offered_qos_profiles`` in any form a bag or rosbags version exposes.

    Accepts a list of rosbags ``Qos`` tuples (what rosbags >= 0.10 returns for every bag
    version), a list of dicts (the version-9 metadata form, string enums), the YAML string of
    versions 4 to 8 (integer enums, rmw numbering), or ``None``/empty.
    """
    if profiles is None or profiles == '' or profiles == []:
        return []
    if isinstance(profiles, str):
        from ruamel.yaml import YAML  # rosbags dependency
        try:
            profiles = YAML(typ='safe').load(profiles)
        except Exception as exc:  # noqa: B902 - any YAML error is a bad bag
            raise BagError(f'cannot parse offered_qos_profiles: {exc}') from None
        if not profiles:
            return []
    if isinstance(profiles, (dict, Qos)):
        profiles = [profiles]
    result = []
    for item in profiles:
        if isinstance(item, Qos):
            get = item._asdict().get
        elif isinstance(item, dict):
            get = item.get
        else:
            get = functools.partial(_attribute, item)
        depth = get('depth', 0)
        try:
            depth = max(0, int(depth or 0))
        except (TypeError, ValueError):
            depth = 0
        result.append(OfferedQos(
            reliability=_policy(get('reliability'), _RELIABILITY_NAMES, _RELIABILITY_INTS),
            durability=_policy(get('durability'), _DURABILITY_NAMES, _DURABILITY_INTS),
            history=_policy(get('history'), _HISTORY_NAMES, _HISTORY_INTS),
            depth=depth))
    return result


def qos_from_offered(profiles: object, default_depth: int = DEFAULT_DEPTH) -> Any:
    """
    Return the publisher QoS that reproduces a topic's recorded offered QoS.

    ``profiles`` is anything ``parse_offered_qos`` accepts.  Reliability and durability are
    taken from the recording when all recorded publishers agree (as ``ros2 bag play`` does);
    when they disagree, or nothing was recorded, the default reliable / volatile is used, which
    every subscriber accepts.  History is keep-all if recorded so, else keep-last with the
    recorded depth, or ``default_depth`` if none was recorded (Humble records depth 0).
    """
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    offers = parse_offered_qos(profiles)
    reliability = ReliabilityPolicy.RELIABLE
    durability = DurabilityPolicy.VOLATILE
    history = HistoryPolicy.KEEP_LAST
    depth = default_depth
    if offers:
        rel = {o.reliability for o in offers}
        if rel == {'best_effort'}:
            reliability = ReliabilityPolicy.BEST_EFFORT
        dur = {o.durability for o in offers}
        if dur == {'transient_local'}:
            durability = DurabilityPolicy.TRANSIENT_LOCAL
        if {o.history for o in offers} == {'keep_all'}:
            history = HistoryPolicy.KEEP_ALL
        depths = [o.depth for o in offers if o.history == 'keep_last' and o.depth > 0]
        if depths:
            depth = max(depths)
    return QoSProfile(history=history, depth=depth, reliability=reliability,
                      durability=durability)


def qos_to_bag(profile: Any) -> Qos:
    """Convert an rclpy QoS profile into a rosbags ``Qos`` for bag metadata."""
    def enum(cls: Any, policy: Any, fallback: Any) -> Any:
        return cls.__members__.get(getattr(policy, 'name', str(policy)).upper(), fallback)

    zero = _UNSPECIFIED
    return Qos(
        enum(QosHistory, profile.history, QosHistory.KEEP_LAST), int(profile.depth),
        enum(QosReliability, profile.reliability, QosReliability.RELIABLE),
        enum(QosDurability, profile.durability, QosDurability.VOLATILE),
        zero, zero, enum(QosLiveliness, profile.liveliness, QosLiveliness.AUTOMATIC),
        zero, bool(profile.avoid_ros_namespace_conventions))


def subscription_qos(publisher_profiles: Sequence[Any], depth: int = RECORD_DEPTH) -> Any:
    """
    Return a subscription QoS that matches every given publisher.

    Best effort if any publisher offers best effort (a reliable subscription would not match
    it), else reliable; transient local only if every publisher offers it.
    """
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    reliability = ReliabilityPolicy.RELIABLE
    durability = DurabilityPolicy.VOLATILE
    if not publisher_profiles or any(
            p.reliability != ReliabilityPolicy.RELIABLE for p in publisher_profiles):
        reliability = ReliabilityPolicy.BEST_EFFORT
    if publisher_profiles and all(
            p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in publisher_profiles):
        durability = DurabilityPolicy.TRANSIENT_LOCAL
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=reliability,
                      durability=durability)
