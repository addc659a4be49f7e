"""
Recording topics from the ROS graph into a new bag (raw CDR), for ``motion_model_replay``.

Messages are stamped at reception by a time source (the player's bag time in the console tool)
and written by :class:`~.write.ThreadedBagWriter`: the bag appears under its name only when
complete. With each topic the publishers' offered QoS is stored.
"""

from dataclasses import dataclass
import importlib
import threading
import time
from pathlib import Path
from typing import Any, Callable, Dict, List, Optional, Sequence

from ..ros.interface import absolute_topic
from .errors import BagError
from .qos import qos_to_bag, RECORD_DEPTH, subscription_qos
from .write import check_new_bag, PathLike, storage_plugin, ThreadedBagWriter, TopicSpec


def normalise_msgtype(msgtype: str) -> str:
    """Return ``pkg/msg/Name`` for ``pkg/msg/Name`` or ``pkg/Name``."""
    parts = msgtype.strip().split('/')
    if len(parts) == 2:
        return f'{parts[0]}/msg/{parts[1]}'
    return msgtype.strip()


def load_message_class(msgtype: str) -> type:
    """
    Return the rclpy message class for ``pkg/msg/Name`` (or ``pkg/Name``).

    Uses ``rosidl_runtime_py.utilities.get_message`` when installed, else imports ``pkg.msg``.

    :raises BagError: the type is malformed or its package is not installed.
    """
    parts = msgtype.split('/')
    if len(parts) == 2:
        parts = [parts[0], 'msg', parts[1]]
    if len(parts) != 3 or parts[1] != 'msg' or not all(parts):
        raise BagError(f'malformed message type {msgtype!r}')
    pkg, _, name = parts
    try:
        from rosidl_runtime_py.utilities import get_message
    except ImportError:
        get_message = None
    try:
        if get_message is not None:
            cls = get_message(f'{pkg}/msg/{name}')
        else:
            cls = getattr(importlib.import_module(f'{pkg}.msg'), name)
    except (ImportError, AttributeError, ValueError) as exc:
        raise BagError(f'unknown message type {msgtype!r}: {exc}') from None
    if not hasattr(cls, 'get_fields_and_field_types'):
        raise BagError(f'unknown message type {msgtype!r}: not a ROS message class')
    return cls


@dataclass
class RecordTopic:
    """One recorded topic: name, type, subscription QoS and the publishers' offered QoS."""

    topic: str
    msgtype: str
    qos: Any  # rclpy QoSProfile
    offered: List[Any]
    received: int = 0


class TopicRecorder:
    """
    Records topics (raw CDR) from the ROS graph into a new rosbag2.

    Messages are stamped with ``time_source()`` at reception (the player's bag time in the
    console tool) and written by a :class:`~.write.ThreadedBagWriter`.
    """

    def __init__(self, node: Any, out: PathLike, topics: Sequence[str],
                 types: Optional[Dict[str, str]] = None, storage: str = 'sqlite3',
                 time_source: Callable[[], int] = time.time_ns,
                 depth: int = RECORD_DEPTH) -> None:
        """
        Prepare recording ``topics`` on ``node`` into the new bag ``out``.

        :param node: the node to subscribe with (spun by the caller's executor).
        :param out: output bag directory; must not exist, its parent must.
        :param topics: topic names (relative names are taken from the root namespace).
        :param types: topic -> message type overrides, for topics not (yet) in the graph.
        :param storage: ``'sqlite3'`` or ``'mcap'``.
        :param time_source: returns the receive timestamp (ns) written to the bag.
        :param depth: subscription history depth.

        :raises BagError: bad storage, output exists or its parent is missing.
        """
        storage_plugin(storage)
        check_new_bag(out, hint='')
        self.node = node
        self.out = Path(out)
        self.topics = [absolute_topic(t) for t in topics]
        if not self.topics:
            raise BagError('no topics to record')
        self.types = {absolute_topic(k): v for k, v in (types or {}).items()}
        self.storage = storage
        self.time_source = time_source
        self.depth = depth
        self.plan: Dict[str, RecordTopic] = {}
        self._subs: List[Any] = []
        self._writer: Optional[ThreadedBagWriter] = None
        self._index: Dict[str, int] = {}
        self._stopped = False

    def discover(self, timeout: float, stop: Optional[threading.Event] = None) -> None:
        """
        Find each topic's type and publishers' QoS in the graph, polling up to ``timeout`` s.

        A topic with a type override whose publisher has not appeared is subscribed best
        effort (which matches any publisher).

        :raises BagError: a topic without override did not appear in time, or its type is
            unknown.
        """
        deadline = time.monotonic() + timeout
        pending = list(self.topics)
        while True:
            graph = dict(self.node.get_topic_names_and_types())
            for topic in list(pending):
                pubs = self.node.get_publishers_info_by_topic(topic)
                msgtype = self.types.get(topic) or (graph.get(topic) or [None])[0]
                if msgtype and pubs:
                    self._add(topic, msgtype, [p.qos_profile for p in pubs])
                    pending.remove(topic)
            if not pending:
                return
            if time.monotonic() >= deadline or (stop is not None and stop.is_set()):
                break
            time.sleep(0.05)
        missing = [t for t in pending if t not in self.types]
        if missing:
            raise BagError(f'topic(s) to record {", ".join(missing)} did not appear in '
                           f'{timeout:g} s (give the type with --record-types '
                           'TOPIC:=pkg/msg/Type to record it anyway)')
        for topic in pending:
            self._add(topic, self.types[topic], [])

    def _add(self, topic: str, msgtype: str, offered: List[Any]) -> None:
        msgtype = normalise_msgtype(msgtype)
        load_message_class(msgtype)
        self.plan[topic] = RecordTopic(topic=topic, msgtype=msgtype,
                                       qos=subscription_qos(offered, self.depth),
                                       offered=offered)

    def start(self) -> None:
        """Open the output bag and subscribe to every discovered topic."""
        if len(self.plan) != len(self.topics):
            raise BagError('TopicRecorder.start() called before discover()')
        recs = list(self.plan.values())
        self._index = {rec.topic: index for index, rec in enumerate(recs)}
        self._writer = ThreadedBagWriter(
            self.out, [TopicSpec(rec.topic, rec.msgtype,
                                 [qos_to_bag(p) for p in rec.offered] or [qos_to_bag(rec.qos)])
                       for rec in recs], self.storage, hint='')
        for rec in recs:
            cls = load_message_class(rec.msgtype)
            self._subs.append(self.node.create_subscription(
                cls, rec.topic, self._callback(rec), rec.qos, raw=True))

    def _callback(self, rec: RecordTopic) -> Callable[[bytes], None]:
        def receive(data: bytes) -> None:
            if self._stopped:
                return
            rec.received += 1
            assert self._writer is not None  # subscribed only once it exists
            self._writer.write(self._index[rec.topic], self.time_source(), data)
        return receive

    def received(self, topic: str) -> int:
        """Return how many messages of ``topic`` were received."""
        rec = self.plan.get(absolute_topic(topic))
        return rec.received if rec else 0

    def stop(self, abort: bool = False) -> int:
        """
        Unsubscribe, write out and close the bag, and move it to ``out``.

        With ``abort`` the partial bag is deleted instead.  Returns the number of messages
        written.

        :raises BagError: writing or renaming failed (the partial bag is deleted).
        """
        self._stopped = True
        for sub in self._subs:
            self.node.destroy_subscription(sub)
        self._subs = []
        writer, self._writer = self._writer, None
        if writer is None:
            return 0
        total = sum(r.received for r in self.plan.values())
        if abort:
            writer.abort()
            return 0
        try:
            writer.close()
        except BagError as exc:
            raise BagError(f'recording to {self.out} failed: {exc}') from None
        return total
