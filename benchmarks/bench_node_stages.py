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
both published). Not in these figures: the executor's wake-up and DDS (the pass-through node
over DDS measures those, :mod:`bench_node_path`). Usage:
``python benchmarks/bench_node_stages.py [--sizes N ...] [--rate HZ] [--updates K]``.
"""

import argparse
import collections
import math
import os
import sys
import time
from typing import Callable, Dict, List, Sequence

import _common  # noqa: F401  (environment and sys.path first)
from _common import Figure, print_table  # noqa: I100

SECTION = 'node path, CPU per update by stage (in-process)'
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
            if stage.startswith('floor'):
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
