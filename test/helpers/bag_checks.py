"""
Bags for the bag tools' tests: running ``motion_model_offline``, reading, spoiling, checking.

Shared by ``test/bags/test_offline.py``, ``test_integration_replay.py`` and ``test/test_demo.py``.
"""

import math
import os
from pathlib import Path
import shutil
import struct
import subprocess
import sys

import numpy as np
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.typesys import get_types_from_msg, get_typestore, Stores

from motion_model_ros import params
from motion_model_ros.core.angles import wrap_angle
from motion_model_ros.engine import MotionPredictor
from motion_model_ros.ros import messages
from motion_model_ros.ros.handling import REDRAWS

REPO = Path(__file__).resolve().parents[2]
STORE = get_typestore(Stores.ROS2_JAZZY)
_STORAGES = {'sqlite3': StoragePlugin.SQLITE3, 'mcap': StoragePlugin.MCAP}


def offline_cmd(*args):
    return [sys.executable, '-m', 'motion_model_ros.bags.offline', *[str(a) for a in args]]


def offline_env():
    env = dict(os.environ)
    env['PYTHONPATH'] = str(REPO) + os.pathsep + env.get('PYTHONPATH', '')
    return env


def run_cli(*args, timeout=120.0):
    return subprocess.run(offline_cmd(*args), cwd=REPO, env=offline_env(),
                          capture_output=True, text=True, timeout=timeout)


def bag_messages(path):
    """Return {topic: [(record timestamp ns, raw bytes)]} of a bag, in bag order."""
    out = {}
    with Reader(path) as reader:
        for conn, stamp, data in reader.messages():
            out.setdefault(conn.topic, []).append((stamp, bytes(data)))
    return out


def header_ns(data):
    """Return the header stamp (ns) of a serialised stamped message (little-endian CDR)."""
    sec, nanosec = struct.unpack_from('<iI', data, 4)
    return sec * 1_000_000_000 + nanosec


def rewrite_bag(src, dst, transform=None, storage='sqlite3', extra=()):
    """
    Copy a bag, passing each message through ``transform``.

    ``transform(topic, msgtype, timestamp, data)`` returns a list of ``(topic, msgtype,
    timestamp, data)`` to write (``[]`` drops the message). ``extra`` adds messages.
    """
    records = []
    with Reader(src) as reader:
        for conn, stamp, data in reader.messages():
            item = (conn.topic, conn.msgtype, stamp, bytes(data))
            records.extend(transform(*item) if transform else [item])
    records.extend(extra)
    with Writer(dst, version=Writer.VERSION_LATEST, storage_plugin=_STORAGES[storage]) as out:
        conns = {}
        for topic, msgtype, stamp, data in records:
            if topic not in conns:
                conns[topic] = out.add_connection(topic, msgtype, typestore=STORE)
            out.write(conns[topic], stamp, data)
    return Path(dst)


def truncated_copy(bag, dst):
    """Copy ``bag`` with its storage file cut to half its size."""
    shutil.copytree(bag, dst)
    storage = next(p for p in Path(dst).iterdir() if p.suffix in ('.db3', '.mcap'))
    with open(storage, 'r+b') as handle:
        handle.truncate(storage.stat().st_size // 2)
    return Path(dst)


def garbage_copy(bag, dst):
    """Copy ``bag`` with its storage file replaced by bytes that are no database."""
    shutil.copytree(bag, dst)
    storage = next(p for p in Path(dst).iterdir() if p.suffix in ('.db3', '.mcap'))
    storage.write_bytes(np.random.default_rng(0).integers(0, 256, 65536, np.uint8).tobytes())
    return Path(dst)


def broken_mcap_record_copy(mcap_bag, dst, index=300):
    """Copy an MCAP bag with the length of its ``index``-th message record corrupted."""
    shutil.copytree(mcap_bag, dst)
    path = next(Path(dst).glob('*.mcap'))
    data = bytearray(path.read_bytes())
    offset = 8
    while data[offset] != 0x06:  # the first chunk record
        offset += 9 + struct.unpack_from('<Q', data, offset + 1)[0]
    content = offset + 9
    compression_length = struct.unpack_from('<I', data, content + 28)[0]
    record = content + 32 + compression_length + 8
    count = 0
    while True:
        opcode, length = data[record], struct.unpack_from('<Q', data, record + 1)[0]
        if opcode == 0x05:
            count += 1
            if count == index:
                struct.pack_into('<Q', data, record + 1, 2 ** 40)
                break
        record += 9 + length
    path.write_bytes(bytes(data))
    return Path(dst)


def unknown_type_bag(path):
    """Write a bag with one topic of a type nobody has installed."""
    store = get_typestore(Stores.ROS2_JAZZY)
    store.register(get_types_from_msg('int32 value\nstring label', 'mystery_msgs/msg/Widget'))
    widget = store.types['mystery_msgs/msg/Widget']
    with Writer(path, version=Writer.VERSION_LATEST) as writer:
        conn = writer.add_connection('/odom', 'mystery_msgs/msg/Widget', typestore=store)
        for i in range(3):
            data = store.serialize_cdr(widget(value=i, label='w'), 'mystery_msgs/msg/Widget')
            writer.write(conn, 1_700_000_000_000_000_000 + i * 10**8, bytes(data))
    return Path(path)


def engine_reference(bag, parameters, odom_topic='/odom', cmd_vel_topic='/cmd_vel'):
    """
    Drive :class:`MotionPredictor` over a bag directly, without the offline module.

    Odometry at its header stamp, ``Twist`` at its record time; the velocity grid's tail is
    processed one period at a time after the last message. Returns ``(engine, clouds)`` with
    ``clouds`` the number of clouds the node publishes (updating events and re-draws).
    """
    values = params.check_parameters(parameters)
    config = params.config_from_parameters(values)
    engine = MotionPredictor(config)
    clouds = 0
    last = None
    with Reader(bag) as reader:
        conns = [c for c in reader.connections if c.topic in (odom_topic, cmd_vel_topic)]
        for conn, stamp, data in reader.messages(connections=conns):
            msg = STORE.deserialize_cdr(data, conn.msgtype)
            if conn.topic == odom_topic:
                event = messages.odometry_event(msg)
                outcome = engine.handle_odometry(*event)
                last = max(event[0], stamp / 1e9)
            else:
                outcome = engine.handle_command(stamp / 1e9, *messages.twist_command(msg))
                last = stamp / 1e9
            clouds += bool(outcome.updated or outcome.reset in REDRAWS)
    if config.model == 'velocity':
        period = 1.0 / config.update_rate
        for step in range(1, int(math.ceil((config.cmd_vel_timeout + 2 * period) / period))
                          + 1):
            clouds += engine.advance(last + step * period).updated
    return engine, clouds


def gate_count(bag, update_min_d, update_min_a, odom_topic='/odom'):
    """Count the odometry model's updates by applying the gates to the odometry path by hand."""
    poses = []
    with Reader(bag) as reader:
        conns = [c for c in reader.connections if c.topic == odom_topic]
        for conn, _, data in reader.messages(connections=conns):
            poses.append(messages.odometry_event(STORE.deserialize_cdr(data, conn.msgtype))
                         [1:4])
    poses = np.array(poses)
    reference = poses[0]
    count = 0
    for pose in poses[1:]:
        moved = math.hypot(*(pose[:2] - reference[:2]))
        turned = abs(wrap_angle(pose[2] - reference[2]))
        if moved > update_min_d or turned > update_min_a:
            count += 1
            reference = pose
    steps = np.diff(poses, axis=0)
    path = float(np.hypot(steps[:, 0], steps[:, 1]).sum())
    rotation = float(np.abs(wrap_angle(steps[:, 2])).sum())
    return count, path, rotation
