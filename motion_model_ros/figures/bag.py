"""The bag figure's data: a bag's odometry through the prediction engine, or its clouds."""

from dataclasses import dataclass
import math
import os
from pathlib import Path
from typing import Any, Callable, List, NamedTuple, Optional, Tuple, Union

import numpy as np

from ..bags.open import open_bag
from ..core.angles import yaw_from_quaternion
from ..errors import one_line
from ..ros.cdr import decode_pose_array
from ..ros.messages import recorded_stamp_seconds
from .errors import BagError, FiguresError
from .scenes import FigureNoise, snapshot_indices

#: The bag figure: clouds drawn (the start included); topic read.
BAG_SNAPSHOTS = 7
BAG_TOPIC = '/odom'
BAG_MESSAGE_TYPE = 'nav_msgs/msg/Odometry'
#: Without odometry: the recorded clouds, ``geometry_msgs/msg/PoseArray`` on the node's cloud
#: topic (any namespace).
CLOUD_TOPIC_NAME = 'particlecloud'
CLOUD_MESSAGE_TYPE = 'geometry_msgs/msg/PoseArray'


@dataclass(frozen=True)
class RecordedClouds:
    """
    Clouds recorded in a bag (by the node, or by ``motion_model_offline``).

    ``topic``: where they were; ``count``: non-empty clouds in the bag; ``stamps`` ``(count,)``
    s and ``means`` ``(count, 3)`` (m, m, rad; circular mean heading) of every one;
    ``snapshots``: ``(stamp s, index in the bag, poses (N, 3))`` of the clouds drawn.
    """

    topic: str
    count: int
    stamps: np.ndarray
    means: np.ndarray
    snapshots: List[Tuple[float, int, np.ndarray]]


class OdometryTrack(NamedTuple):
    """Odometry read from a bag: stamps (s), poses (N, 3) m/rad, twists (N, 2) m/s, rad/s."""

    stamps: np.ndarray
    poses: np.ndarray
    twists: np.ndarray


def _open(bag: Union[str, os.PathLike[str]]) -> Any:
    """Open a rosbag2 for reading (the bag tools' one opener); a bad bag is a :class:`BagError`."""
    try:
        import rosbags  # noqa: F401 - only to say how to install it
    except ImportError as error:
        raise BagError('reading bags needs rosbags: pip install motion_model_ros[bags]'
                       ) from error
    return open_bag(bag, BagError)


def _odometry_of(reader: Any, connections: List[Any], topic: str) -> OdometryTrack:
    """Read the ``nav_msgs/msg/Odometry`` messages of ``connections`` (all on ``topic``)."""
    from rosbags.typesys import get_typestore, Stores

    wrong = [c.msgtype for c in connections if c.msgtype != BAG_MESSAGE_TYPE]
    if wrong:
        raise BagError(f'odometry topic {topic} has type {wrong[0]}, expected '
                       f'{BAG_MESSAGE_TYPE}')
    typestore = get_typestore(Stores.ROS2_JAZZY)
    stamps: List[float] = []
    poses: List[Tuple[float, float, float]] = []
    twists: List[Tuple[float, float]] = []
    for connection, receive_ns, raw in reader.messages(connections=connections):
        message: Any = typestore.deserialize_cdr(raw, connection.msgtype)
        header = message.header.stamp
        pose = message.pose.pose
        q = pose.orientation
        try:
            yaw = yaw_from_quaternion(q.x, q.y, q.z, q.w)
        except ValueError:
            yaw = math.nan  # the predictor rejects it as non-finite
        stamps.append(recorded_stamp_seconds(header.sec, header.nanosec, receive_ns))
        poses.append((pose.position.x, pose.position.y, yaw))
        twist = message.twist.twist
        twists.append((twist.linear.x, twist.angular.z))
    if not stamps:
        raise BagError(f'odometry topic {topic} has no messages')
    return OdometryTrack(np.array(stamps), np.array(poses), np.array(twists))


def _cloud_connections(reader: Any) -> List[Any]:
    """
    Return the connections of the recorded clouds: PoseArray on one ``particlecloud`` topic.

    ``/particlecloud`` if the bag has it, else the first namespaced one (``/robot/particlecloud``).
    """
    clouds = [c for c in reader.connections if c.msgtype == CLOUD_MESSAGE_TYPE and
              c.topic.rstrip('/').rsplit('/', 1)[-1] == CLOUD_TOPIC_NAME]
    if not clouds:
        return []
    topics = sorted({c.topic for c in clouds}, key=lambda name: (name != '/' + CLOUD_TOPIC_NAME,
                                                                 name))
    return [c for c in clouds if c.topic == topics[0]]


def _recorded_clouds(reader: Any, connections: List[Any],
                     snapshots: int) -> RecordedClouds:
    """Read the recorded clouds: the mean of every one, and ``snapshots`` of them whole."""
    count = sum(int(c.msgcount) for c in connections)
    wanted = set(snapshot_indices(count, snapshots))
    stamps: List[float] = []
    means: List[Tuple[float, float, float]] = []
    kept: List[Tuple[float, int, np.ndarray]] = []
    for index, (_, receive_ns, raw) in enumerate(reader.messages(connections=connections)):
        try:
            sec, nanosec, _, poses = decode_pose_array(raw)
        except ValueError as error:
            raise BagError(f'cloud {index} on {connections[0].topic} cannot be read: '
                           f'{error}') from None
        if poses.shape[0] == 0:
            continue  # an empty cloud has no mean and nothing to draw
        stamp = recorded_stamp_seconds(sec, nanosec, receive_ns)
        stamps.append(stamp)
        heading = math.atan2(float(np.mean(np.sin(poses[:, 2]))),
                             float(np.mean(np.cos(poses[:, 2]))))
        means.append((float(np.mean(poses[:, 0])), float(np.mean(poses[:, 1])), heading))
        if index in wanted:
            kept.append((stamp, index, poses))
    if not kept:
        raise BagError(f'cloud topic {connections[0].topic} has only empty clouds')
    return RecordedClouds(connections[0].topic, len(stamps), np.array(stamps), np.array(means),
                          kept)


def read_odometry(bag: Union[str, os.PathLike[str]], topic: str = BAG_TOPIC) -> OdometryTrack:
    """
    Read the ``nav_msgs/msg/Odometry`` messages on ``topic`` of a rosbag2.

    Uses ``rosbags`` (sqlite3 or MCAP storage, no ROS install needed). Stamps are the header
    stamps, or the bag's receive time where a header stamp is zero. Raises :class:`BagError`
    with a clear message for a missing path, a directory that is not a bag, or a bag without
    odometry on ``topic``.
    """
    data = read_bag_figure(bag, topic, clouds=False)
    assert isinstance(data, OdometryTrack)
    return data


def read_bag_figure(bag: Union[str, os.PathLike[str]], topic: str = BAG_TOPIC, *,
                    clouds: bool = True, snapshots: int = BAG_SNAPSHOTS
                    ) -> Union[OdometryTrack, RecordedClouds]:
    """
    Read what the bag figure draws from a rosbag2: its odometry, or the clouds it recorded.

    A bag with odometry on ``topic`` gives its :class:`OdometryTrack` (the figure predicts the
    clouds from it, :func:`bag_belief`). A bag without it that holds
    ``geometry_msgs/msg/PoseArray`` clouds on a ``particlecloud`` topic (a recording of the node,
    or the output of ``motion_model_offline``) gives its :class:`RecordedClouds`
    (``clouds=False``: an error instead).

    :raises BagError: a missing or unreadable bag, or a bag with neither.
    """
    reader = _open(bag)
    path = Path(bag)
    try:
        odometry = [c for c in reader.connections if c.topic == topic]
        if odometry:
            return _odometry_of(reader, odometry, topic)
        recorded = _cloud_connections(reader) if clouds else []
        if recorded:
            return _recorded_clouds(reader, recorded, snapshots)
        topics = sorted({c.topic for c in reader.connections})
        also = (f', nor recorded clouds ({CLOUD_MESSAGE_TYPE} on {CLOUD_TOPIC_NAME})'
                if clouds else '')
        raise BagError(f'odometry topic {topic} not in the bag{also} (it has '
                       f'{", ".join(topics) or "no topics"})')
    except BagError:
        raise
    except Exception as error:  # noqa: B902 - rosbags' ReaderError, a corrupt file, a bad message
        raise BagError(f'cannot read bag {str(path)!r}: {one_line(error)}') from error
    finally:
        reader.close()


def bag_belief(track: OdometryTrack, noise: FigureNoise, samples: int, seed: int = 0,
               snapshots: int = BAG_SNAPSHOTS) -> List[Tuple[float, int, np.ndarray]]:
    """
    Feed a bag's odometry into :class:`~motion_model_ros.engine.predictor.MotionPredictor`.

    Odometry model with ``noise``, the node's default update gates, a point start at the
    first odometry pose (zero initial covariance) and a fixed seed. Returns a list of
    ``(stamp s, update count, particles (N, 3))`` at ``snapshots`` update times spread
    evenly over the updates (the start included).
    """
    from ..engine import MotionPredictor, PredictorConfig

    if noise.model != 'odometry':
        raise FiguresError(f'{noise.path}: the bag figure uses the odometry model, '
                           f'got model {noise.model!r}')
    config = PredictorConfig(model='odometry', odometry_alphas=noise.alphas,
                             num_particles=int(samples), initial_cov=(0.0, 0.0, 0.0),
                             random_seed=int(seed))

    def run(predictor: Any,
            on_update: Optional[Callable[[float, Any], None]] = None) -> None:
        for stamp, (x, y, yaw), (v, omega) in zip(track.stamps, track.poses, track.twists):
            outcome = predictor.handle_odometry(float(stamp), float(x), float(y), float(yaw),
                                                float(v), float(omega))
            if outcome.updated and on_update is not None:
                on_update(float(stamp), predictor)

    # the gates do not depend on the particles: a one-particle dry run counts the updates
    counter = MotionPredictor(PredictorConfig(model='odometry', odometry_alphas=noise.alphas,
                                              num_particles=1, random_seed=int(seed)))
    run(counter)
    wanted = set(snapshot_indices(counter.update_count + 1, snapshots))
    predictor = MotionPredictor(config)
    clouds = []
    first = np.isfinite(track.poses).all(axis=1).nonzero()[0]
    if first.size == 0:
        raise BagError('the bag has no finite odometry pose')
    if 0 in wanted:
        start = track.poses[first[0]]
        clouds.append((float(track.stamps[first[0]]), 0, np.tile(start, (int(samples), 1))))

    def record(stamp: float, state: Any) -> None:
        if state.update_count in wanted:
            clouds.append((stamp, state.update_count, state.particles.poses.copy()))

    run(predictor, record)
    return clouds
