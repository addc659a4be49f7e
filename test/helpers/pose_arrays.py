"""Serialised geometry_msgs/PoseArray messages of any content, for the particles_in tests."""

import struct

import numpy as np

from motion_model_ros.ros.cdr import pose_array_layout


def pose_array_bytes(table, frame_id='odom', sec=5, nanosec=0):
    """Serialise a PoseArray of the (N, 7) table (position xyz, quaternion xyzw), even invalid."""
    table = np.asarray(table, dtype='<f8').reshape(-1, 7)
    frame = frame_id.encode()
    count_offset, poses_offset, total = pose_array_layout(len(frame), len(table))
    data = bytearray(total)
    data[:4] = b'\x00\x01\x00\x00'
    struct.pack_into('<iII', data, 4, sec, nanosec, len(frame) + 1)
    data[16:16 + len(frame)] = frame
    struct.pack_into('<I', data, count_offset, len(table))
    data[poses_offset:] = table.tobytes()
    return bytes(data)
