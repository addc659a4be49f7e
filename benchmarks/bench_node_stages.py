#!/usr/bin/env python3
"""
Where the node's CPU per odometry update goes (issue 18, small clouds): a profile by stage.

In one process, on a private rclpy context (the environment's domain, localhost): the node
(``MotionModelNode``, the small-cloud parameters of :mod:`bench_node_path`, a subscriber on
``particlecloud`` so the cloud is encoded) gets serialised odometry messages straight into its
raw subscription callback, one every ``1 / rate`` seconds (the pause matters: after it caches
and branch predictors are cold, as between a robot's messages). Every stage is timed with the
calling thread's CPU clock (``time.thread_time``):

* reading the bytes (``read_odometry``), the engine update (``handle_odometry`` and
  ``flush_odometry``: gates, sampler, history), encoding the cloud, publishing it, the
  estimate (mean and covariance), encoding the estimate, publishing it;
* the rest of the callback: the handler and the node's glue (events, stamps, outcomes, the
  publish decision, statistics).

The stage floor, timed the same way in the same process: the pass-through callback of
:func:`bench_node_path.floor_main` (the stamp spliced into a pre-encoded cloud and estimate,
both published). Beside it a reference, timed the same way: :func:`minimal_callback`, the
update's work in the fewest numpy calls we found (the odometry model's sampler with libm
trigonometry, a one-pass estimate, the cloud written into one array), without the node's
checks, exactness, gates or bookkeeping: a reference for how far trimming the node's own path
can go (not a floor: another way may be cheaper). Not in these figures: the executor's wake-up
and DDS (the pass-through node over DDS measures those, :mod:`bench_node_path`). Usage:
``python benchmarks/bench_node_stages.py [--sizes N ...] [--rate HZ] [--updates K]``.
"""

import argparse
import collections
import math
import struct
import os
import sys
import time
from typing import Callable, Dict, List, Sequence

import _common  # noqa: F401  (environment and sys.path first)
from _common import Figure, print_table  # noqa: I100

SECTION = 'node path, CPU per update by stage (in-process)'
REFERENCE = 'reference: the update in a minimal numpy callback'
STAGES = ('read odometry bytes', 'engine update', 'encode cloud', 'publish cloud', 'estimate',
          'encode estimate', 'publish estimate')


def _timed(function: Callable, totals: Dict[str, float], stage: str) -> Callable:
    def timed(*args, **kwargs):
        start = time.thread_time()
        try:
            return function(*args, **kwargs)
        finally:
            totals[stage] += time.thread_time() - start
    return timed


def _odometry_messages(count: int) -> List[bytes]:
    from nav_msgs.msg import Odometry
    from rclpy.serialization import serialize_message
    messages = []
    for k in range(count):
        message = Odometry()
        message.header.frame_id = 'odom'
        seconds = 1000.0 + 0.02 * k
        message.header.stamp.sec = int(seconds)
        message.header.stamp.nanosec = int(round((seconds % 1.0) * 1e9)) % 1_000_000_000
        message.pose.pose.position.x = 0.01 * k
        message.pose.pose.orientation.z = math.sin(0.0005 * k)
        message.pose.pose.orientation.w = math.cos(0.0005 * k)
        messages.append(serialize_message(message))
    return messages


def minimal_callback(particles: int, publish_cloud: Callable[[bytes], None],
                     publish_estimate: Callable[[bytes], None]) -> Callable[[bytes], None]:
    """
    Return the reference callback: an odometry model update of the cloud, in few numpy calls.

    It reads the stamp and pose from the CDR bytes (frame ids of any length), samples Table
    5.6 with Nav2's default alphas (numpy's ``cos``, ``sin``, a plain ``floor`` wrap), takes
    the mean (circular in the yaw) and covariance in one product, writes the poses and
    quaternions into one ``(N, 7)`` array behind a pre-encoded PoseArray header and publishes
    both messages. Not a floor (another way may be cheaper): a reference for the node's path.
    """
    import numpy as np
    from motion_model_ros.core.angles import wrap_angle, yaw_from_quaternion
    from motion_model_ros.ros import cdr

    rng = np.random.default_rng(1)
    poses = np.zeros((particles, 3))
    rows = np.zeros((particles, 7))  # position x y z, orientation x y z w
    header = bytearray(cdr.encode_pose_array(np.zeros((0, 3)), 'odom', 0, 0))
    header[-4:] = struct.pack('<I', particles)  # the sequence length
    estimate, frame = cdr._estimate_packer('odom')  # the pose; the covariance after it
    covariance = struct.Struct('<36d')
    stamp, uint32, pose = struct.Struct('<iI'), struct.Struct('<I'), struct.Struct('<7d')
    alpha1 = alpha2 = alpha3 = alpha4 = 0.2
    previous: List[tuple] = []

    def callback(data: bytes) -> None:
        sec, nanosec = stamp.unpack_from(data, 4)
        at = (16 + uint32.unpack_from(data, 12)[0] + 3) & ~3  # child_frame_id
        at += 4 + uint32.unpack_from(data, at)[0]
        x, y, _, qx, qy, qz, qw = pose.unpack_from(data, 4 + ((at - 4 + 7) & ~7))
        yaw = yaw_from_quaternion(qx, qy, qz, qw)
        if not previous:
            previous.append((x, y, yaw))
            return
        x0, y0, yaw0 = previous[0]
        previous[0] = (x, y, yaw)
        trans = math.hypot(x - x0, y - y0)
        rot1 = wrap_angle(math.atan2(y - y0, x - x0) - yaw0) if trans > 0.01 else 0.0
        rot2 = wrap_angle(yaw - yaw0 - rot1)
        noise = rng.standard_normal((3, particles))
        noise *= np.array(((math.sqrt(alpha1 * rot1 ** 2 + alpha2 * trans ** 2),),
                           (math.sqrt(alpha3 * trans ** 2 + alpha4 * (rot1 ** 2 + rot2 ** 2)),),
                           (math.sqrt(alpha1 * rot2 ** 2 + alpha2 * trans ** 2),)))
        noise += np.array(((rot1,), (trans,), (rot2,)))
        heading, step, turn = noise
        heading += poses[:, 2]
        turn += heading
        poses[:, 0] += step * np.cos(heading)
        poses[:, 1] += step * np.sin(heading)
        # the arrays' wrap without wrap_angle's clip to [-pi, pi): the least work, for a
        # reference (the node's wrap is wrap_angle)
        turn -= (2.0 * math.pi) * np.floor(turn * (0.5 / math.pi) + 0.5)
        poses[:, 2] = turn
        half_sin, half_cos = np.sin(0.5 * turn), np.cos(0.5 * turn)
        mean_x, mean_y = poses[:, :2].mean(axis=0).tolist()
        mean_yaw = math.atan2(float((2.0 * half_sin * half_cos).sum()),
                              float((half_cos * half_cos - half_sin * half_sin).sum()))
        deviations = poses - (mean_x, mean_y, mean_yaw)
        deviations[:, 2] -= (2.0 * math.pi) * np.floor(deviations[:, 2] * (0.5 / math.pi) + 0.5)
        (xx, xy, xt), (_, yy, yt), (_, _, tt) = (deviations.T @ deviations / particles).tolist()
        rows[:, :2] = poses[:, :2]
        rows[:, 5] = half_sin
        rows[:, 6] = half_cos
        header[4:12] = data[4:12]
        publish_cloud(bytes(header) + rows.tobytes())
        publish_estimate(estimate.pack(
            cdr._ENCAPSULATION_LE, sec, nanosec, len(frame) + 1, frame, mean_x, mean_y, 0.0,
            0.0, 0.0, math.sin(0.5 * mean_yaw), math.cos(0.5 * mean_yaw))
            + covariance.pack(xx, xy, 0.0, 0.0, 0.0, xt, xy, yy, 0.0, 0.0, 0.0, yt,
                              *(0.0,) * 18, xt, yt, 0.0, 0.0, 0.0, tt))
    return callback


def profile(particles: int, rate: float, updates: int) -> Dict[str, float]:
    """Return the CPU per update (us) of each stage, the rest, the total and the floor."""
    import numpy as np
    import rclpy
    from geometry_msgs.msg import PoseArray
    from rclpy.context import Context
    from rclpy.parameter import Parameter

    import bench_node_path
    from motion_model_ros.engine import predictor
    from motion_model_ros.ros import cdr, node as node_module

    totals: Dict[str, float] = collections.defaultdict(float)
    patched = [(node_module, 'read_odometry', 'read odometry bytes'),
               (node_module, 'encode_cloud', 'encode cloud'),
               (node_module, 'encode_estimate', 'encode estimate'),
               (predictor.MotionPredictor, 'handle_odometry', 'engine update'),
               (predictor.MotionPredictor, 'flush_odometry', 'engine update'),
               (predictor.MotionPredictor, 'estimate', 'estimate')]
    originals = [(owner, name, getattr(owner, name)) for owner, name, _ in patched]
    context = Context()
    rclpy.init(context=context)
    try:
        for owner, name, stage in patched:
            setattr(owner, name, _timed(getattr(owner, name), totals, stage))
        node = node_module.MotionModelNode(
            f'bench_stages_{os.getpid()}', context=context,
            parameter_overrides=[Parameter(name, value=value) for name, value in
                                 bench_node_path._small_parameters(particles).items()])
        assert node.autostart_transitions(), node.configure_error
        listener = rclpy.create_node(f'bench_stages_listener_{os.getpid()}', context=context)
        listener.create_subscription(PoseArray, 'particlecloud', lambda data: None, 5,
                                     raw=True)
        deadline = time.monotonic() + 10.0
        while node._cloud_pub.get_subscription_count() < 1 and time.monotonic() < deadline:
            time.sleep(0.01)
        originals_of_publish = (node._cloud_pub.publish, node._pose_pub.publish)
        for publisher, stage in ((node._cloud_pub, 'publish cloud'),
                                 (node._pose_pub, 'publish estimate')):
            publisher.publish = _timed(publisher.publish, totals, stage)
        callback = node._inputs[0].callback  # the raw odometry subscription's
        warm_up = 50
        messages = _odometry_messages(warm_up + updates)
        period = 1.0 / rate
        callback_total = 0.0
        for index, data in enumerate(messages):
            if index == warm_up:
                totals.clear()
                callback_total = 0.0
            time.sleep(period)
            start = time.thread_time()
            callback(data)
            callback_total += time.thread_time() - start
        # the pass-through callback, timed the same way
        cloud = cdr.encode_pose_array(np.zeros((particles, 3)), 'odom', 0, 0)
        estimate = cdr.encode_pose_with_covariance_stamped(np.zeros(3), np.eye(6), 'odom',
                                                           0, 0)
        cloud_publish, pose_publish = originals_of_publish
        floor_total = 0.0
        for index, data in enumerate(messages):
            time.sleep(period)
            start = time.thread_time()
            stamp = data[4:12]
            cloud_publish(cloud[:4] + stamp + cloud[12:])
            pose_publish(estimate[:4] + stamp + estimate[12:])
            if index >= warm_up:
                floor_total += time.thread_time() - start
        reference = minimal_callback(particles, cloud_publish, pose_publish)
        reference_total = 0.0
        for index, data in enumerate(messages):
            time.sleep(period)
            start = time.thread_time()
            reference(data)
            if index >= warm_up:
                reference_total += time.thread_time() - start
        node.close()
        listener.destroy_node()
    finally:
        for owner, name, original in originals:
            setattr(owner, name, original)
        context.try_shutdown()
    per_update = {stage: 1e6 * totals[stage] / updates for stage in STAGES}
    per_update['encode estimate'] -= per_update['estimate']  # encode_estimate calls it
    per_update['the rest (handler, node glue)'] = (1e6 * callback_total / updates
                                                   - sum(per_update.values()))
    per_update['callback total'] = 1e6 * callback_total / updates
    per_update['floor: pass-through callback'] = 1e6 * floor_total / updates
    per_update[REFERENCE] = 1e6 * reference_total / updates
    return per_update


def run(sizes: Sequence[int] = (500, 2_000, 5_000), rate: float = 50.0, updates: int = 200
        ) -> List[Figure]:
    """Profile each size; return one figure per stage."""
    figures = []
    for particles in sizes:
        result = profile(particles, rate, updates)
        label = f'N={particles:.0e} @ {rate:g} Hz'.replace('e+0', 'e')
        floor = result['floor: pass-through callback']
        for stage, value in result.items():
            if stage.startswith('floor') or stage == REFERENCE:
                continue
            figures.append(Figure(
                SECTION, f'{label}: {stage}', value, 'us',
                baseline='pass-through callback' if stage == 'callback total' else '',
                baseline_value=floor if stage == 'callback total' else math.nan,
                ratio_label='x floor' if stage == 'callback total' else '',
                ratio=value / floor if stage == 'callback total' and floor > 0 else math.nan,
                note=(f'the mean over {updates} updates, thread CPU clock; '
                      'not in it: the executor wake-up and DDS') if stage == 'callback total'
                else ''))
        reference = result[REFERENCE]
        figures.append(Figure(
            SECTION, f'{label}: {REFERENCE}', reference, 'us', baseline='pass-through callback',
            baseline_value=floor, ratio_label='x floor', ratio=reference / floor,
            note=(f'minimal_callback: no checks, gates or bookkeeping, libm trigonometry; the '
                  f'node callback is {result["callback total"] / reference:.2f} x it')))
    return figures


def main(argv=None) -> int:
    """Run the profile and print its table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--sizes', type=int, nargs='+', default=[500, 2_000, 5_000])
    parser.add_argument('--rate', type=float, default=50.0)
    parser.add_argument('--updates', type=int, default=200)
    args = parser.parse_args(argv)
    print_table(run(args.sizes, args.rate, args.updates))
    return 0


if __name__ == '__main__':
    sys.exit(main())
