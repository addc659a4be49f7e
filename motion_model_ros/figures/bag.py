"""The bag figure's data: a bag's odometry fed to the prediction engine."""

import math
import os
from pathlib import Path
from typing import NamedTuple, Union

import numpy as np

from ..angles import yaw_from_quaternion
from .errors import BagError, FiguresError
from .scenes import FigureNoise, snapshot_indices

#: The bag figure: clouds drawn (the start included); topic read.
BAG_SNAPSHOTS = 7
BAG_TOPIC = '/odom'
BAG_MESSAGE_TYPE = 'nav_msgs/msg/Odometry'


class OdometryTrack(NamedTuple):
    """Odometry read from a bag: stamps (s), poses (N, 3) m/rad, twists (N, 2) m/s, rad/s."""

    stamps: np.ndarray
    poses: np.ndarray
    twists: np.ndarray


def read_odometry(bag: Union[str, os.PathLike], topic: str = BAG_TOPIC) -> OdometryTrack:
    """
    Read the ``nav_msgs/msg/Odometry`` messages on ``topic`` of a rosbag2 directory.

    Uses ``rosbags`` (sqlite3 or MCAP storage, no ROS install needed). Stamps are the header
    stamps, or the bag's receive time where a header stamp is zero. Raises :class:`BagError`
    with a clear message for a missing path, a directory that is not a bag, or a bag without
    odometry on ``topic``.
    """
    path = Path(bag)
    if not path.exists():
        raise BagError(f'bag {path} does not exist')
    if not path.is_dir():
        raise BagError(f'bag {path} is not a directory (a rosbag2 bag is a directory with '
                       'metadata.yaml)')
    try:
        from rosbags.rosbag2 import Reader
        from rosbags.typesys import get_typestore, Stores
    except ImportError as error:
        raise BagError('reading bags needs rosbags: pip install motion_model_ros[bags]'
                       ) from error
    typestore = get_typestore(Stores.ROS2_JAZZY)
    stamps, poses, twists = [], [], []
    try:
        with Reader(path) as reader:
            connections = [c for c in reader.connections if c.topic == topic]
            if not connections:
                topics = sorted({c.topic for c in reader.connections})
                raise BagError(f'bag {path} has no topic {topic} (topics: {topics})')
            wrong = [c.msgtype for c in connections if c.msgtype != BAG_MESSAGE_TYPE]
            if wrong:
                raise BagError(f'bag {path}: {topic} has type {wrong[0]}, expected '
                               f'{BAG_MESSAGE_TYPE}')
            for connection, receive_ns, raw in reader.messages(connections=connections):
                message = typestore.deserialize_cdr(raw, connection.msgtype)
                header = message.header.stamp
                stamp = header.sec + header.nanosec * 1e-9
                if stamp == 0.0:
                    stamp = receive_ns * 1e-9
                pose = message.pose.pose
                q = pose.orientation
                try:
                    yaw = yaw_from_quaternion(q.x, q.y, q.z, q.w)
                except ValueError:
                    yaw = math.nan  # the predictor rejects it as non-finite
                stamps.append(stamp)
                poses.append((pose.position.x, pose.position.y, yaw))
                twist = message.twist.twist
                twists.append((twist.linear.x, twist.angular.z))
    except BagError:
        raise
    except Exception as error:  # rosbags' ReaderError, a corrupt file, a bad message
        raise BagError(f'cannot read bag {path}: {error}') from error
    if not stamps:
        raise BagError(f'bag {path} has no messages on {topic}')
    return OdometryTrack(np.array(stamps), np.array(poses), np.array(twists))


def bag_belief(track: OdometryTrack, noise: FigureNoise, samples: int, seed: int = 0,
               snapshots: int = BAG_SNAPSHOTS):
    """
    Feed a bag's odometry into :class:`~motion_model_ros.prediction.MotionPredictor`.

    Odometry model with ``noise``, the node's default update gates, a point start at the
    first odometry pose (zero initial covariance) and a fixed seed. Returns a list of
    ``(stamp s, update count, particles (N, 3))`` at ``snapshots`` update times spread
    evenly over the updates (the start included).
    """
    from ..prediction import MotionPredictor, PredictorConfig

    if noise.model != 'odometry':
        raise FiguresError(f'{noise.path}: the bag figure uses the odometry model, '
                           f'got model {noise.model!r}')
    config = PredictorConfig(model='odometry', odometry_alphas=noise.alphas,
                             num_particles=int(samples), initial_cov=(0.0, 0.0, 0.0),
                             random_seed=int(seed))

    def run(predictor, on_update=None):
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

    def record(stamp: float, state) -> None:
        if state.update_count in wanted:
            clouds.append((stamp, state.update_count, state.particles.poses.copy()))

    run(predictor, record)
    return clouds
