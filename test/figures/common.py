"""What the figures' tests share: the repository's config folder, the settings, a bag writer."""

import math
from pathlib import Path

from matplotlib import image as mpimg
import numpy as np
from PIL import Image
from rosbags.rosbag2 import Writer
from rosbags.typesys import get_typestore, Stores

from motion_model_ros import figures

REPO = Path(__file__).resolve().parents[2]


CONFIG = REPO / 'config'


PNG_SIGNATURE = b'\x89PNG\r\n\x1a\n'


MODEL_SETTINGS = [(model, setting) for model in figures.MODEL_FIGURES
                  for setting in figures.SETTINGS]


SETTING_IDS = [f'{model}_{setting}' for model, setting in MODEL_SETTINGS]


def write_odometry_bag(path: Path, poses: np.ndarray, period_ns: int = 50_000_000,
                       topic: str = '/odom') -> Path:
    """Write a tiny rosbag2 with nav_msgs/Odometry ``poses`` (K, 3) on ``topic``."""
    store = get_typestore(Stores.ROS2_JAZZY)
    types = store.types
    odometry_type = 'nav_msgs/msg/Odometry'
    start_ns = 1_700_000_000_000_000_000
    with Writer(path, version=Writer.VERSION_LATEST) as bag:
        connection = bag.add_connection(topic, odometry_type, typestore=store)
        for index, (x, y, yaw) in enumerate(poses):
            stamp = start_ns + index * period_ns
            message = types[odometry_type](
                header=types['std_msgs/msg/Header'](
                    stamp=types['builtin_interfaces/msg/Time'](
                        sec=stamp // 1_000_000_000, nanosec=stamp % 1_000_000_000),
                    frame_id='odom'),
                child_frame_id='base_link',
                pose=types['geometry_msgs/msg/PoseWithCovariance'](
                    pose=types['geometry_msgs/msg/Pose'](
                        position=types['geometry_msgs/msg/Point'](x=float(x), y=float(y),
                                                                  z=0.0),
                        orientation=types['geometry_msgs/msg/Quaternion'](
                            x=0.0, y=0.0, z=math.sin(0.5 * yaw), w=math.cos(0.5 * yaw))),
                    covariance=np.zeros(36)),
                twist=types['geometry_msgs/msg/TwistWithCovariance'](
                    twist=types['geometry_msgs/msg/Twist'](
                        linear=types['geometry_msgs/msg/Vector3'](x=0.0, y=0.0, z=0.0),
                        angular=types['geometry_msgs/msg/Vector3'](x=0.0, y=0.0, z=0.0)),
                    covariance=np.zeros(36)))
            bag.write(connection, stamp, bytes(store.serialize_cdr(message, odometry_type)))
    return path


def check_png(path: Path, min_size=(300, 150)) -> None:
    """Check for a valid PNG that PIL and matplotlib read back, non-trivial and not blank."""
    assert path.read_bytes()[:8] == PNG_SIGNATURE, path
    with Image.open(path) as image:
        image.verify()
    with Image.open(path) as image:
        assert image.format == 'PNG'
        assert image.size[0] >= min_size[0] and image.size[1] >= min_size[1], image.size
    pixels = mpimg.imread(path)
    assert pixels.ndim == 3 and pixels.shape[0] >= min_size[1]
    assert float(np.std(pixels[..., :3])) > 0.02, f'{path} looks blank'
    assert path.stat().st_size < 300_000, f'{path} is {path.stat().st_size} bytes'
