"""
``motion_model_replay``: play a bag over DDS and optionally record topics into a new bag.

This replaces ``ros2 bag play`` / ``ros2 bag record`` where no rosbag2 install exists (e.g. a
venv with ROS 2 from PyPI wheels). Bags are read with ``rosbags`` (sqlite3 and MCAP storage,
bag format versions 4 to 9); every message's raw CDR bytes are published unchanged, with the
recorded timing scaled by ``--rate`` (or as fast as possible with ``--fast``) and with each
topic's recorded offered QoS, so a best-effort ``/odom`` is replayed best effort
(:mod:`.play`, :mod:`.record`).

Usage::

    motion_model_replay BAG [--topics /odom /cmd_vel ...] [--rate 1.0] [--fast]
        [--clock] [--clock-rate 100] [--remap /odom:=/robot/odom]
        [--wait-for-subscribers N] [--wait-timeout S] [--settle S] [--quiet]
        [--record OUT_BAG] [--record-topics particlecloud pose_estimate]
        [--record-types particlecloud:=geometry_msgs/msg/PoseArray]
        [--record-storage sqlite3|mcap]

With ``--record`` each received message is stamped with its receive time in bag time (the
input bag's timeline as played, i.e. the ``/clock`` time with ``--clock``), so input and output
bags line up.

Exit codes (:mod:`motion_model_ros.cli`): 2 for bad arguments or bag (missing, corrupt, unknown
message type, missing topic, output exists, subscriber wait timed out); 130 when interrupted
(the recording made so far is closed and kept).

The tool does not set any ROS environment variable: the DDS discovery range and domain come
from the caller's environment, so on a robot it talks to the network as configured.
"""

import argparse
import sys
import threading
import time
from typing import Dict, Iterable, List, Optional, Sequence, TextIO

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions

from .. import cli
from ..ros.interface import absolute_topic
from .errors import BagError
from .play import BagPlayer, PlayTopic, PROG, SUBSCRIBER_GRACE
from .record import TopicRecorder
from .write import check_new_bag, STORAGES


def parse_mapping(items: Iterable[str], what: str) -> Dict[str, str]:
    """Parse ``FROM:=TO`` pairs into a dict (``what`` names the option in errors)."""
    mapping = {}
    for item in items:
        if ':=' not in item:
            raise BagError(f'{what} {item!r} is not of the form FROM:=TO')
        src, dst = item.split(':=', 1)
        if not src or not dst:
            raise BagError(f'{what} {item!r} is not of the form FROM:=TO')
        mapping[src] = dst
    return mapping


def build_parser() -> argparse.ArgumentParser:
    """Return the argument parser of the console tool."""
    parser = argparse.ArgumentParser(
        prog=PROG,
        description='Play a rosbag2 (sqlite3 or MCAP, format 4-9) over ROS 2 with its '
                    'recorded timing and QoS, optionally recording topics into a new bag.')
    parser.add_argument('bag', help='rosbag2 directory (or a .db3/.mcap file)')
    parser.add_argument('--topics', nargs='+', metavar='TOPIC',
                        help='bag topics to play (default: all)')
    parser.add_argument('--rate', type=float, default=1.0,
                        help='playback speed factor (default: %(default)s)')
    parser.add_argument('--fast', action='store_true',
                        help='publish as fast as possible (in order), ignoring timing')
    parser.add_argument('--clock', action='store_true',
                        help='publish rosgraph_msgs/Clock on /clock in bag time')
    parser.add_argument('--clock-rate', type=float, default=100.0,
                        help='/clock rate in Hz of wall time (default: %(default)s)')
    parser.add_argument('--remap', action='append', default=[], metavar='FROM:=TO',
                        help='publish bag topic FROM as TO (repeatable)')
    parser.add_argument('--skip-unknown', action='store_true',
                        help='skip topics whose message type is not installed')
    parser.add_argument('--wait-for-subscribers', type=int, default=0, metavar='N',
                        help='before playing, wait until each played topic has N subscribers')
    parser.add_argument('--wait-timeout', type=float, default=10.0, metavar='S',
                        help='limit of the subscriber wait and of record-topic discovery, s '
                             '(default: %(default)s)')
    parser.add_argument('--settle', type=float, default=None, metavar='S',
                        help='keep running (and recording) S s after the last message '
                             '(default: 1.0 with --record, else 0)')
    parser.add_argument('--record', metavar='OUT_BAG',
                        help='record --record-topics into this new bag')
    parser.add_argument('--record-topics', nargs='+', metavar='TOPIC',
                        default=['particlecloud', 'pose_estimate'],
                        help='topics to record (default: %(default)s)')
    parser.add_argument('--record-types', action='append', nargs='+', default=[],
                        metavar='TOPIC:=TYPE',
                        help='message type of a recorded topic, e.g. '
                             'particlecloud:=geometry_msgs/msg/PoseArray')
    parser.add_argument('--record-storage', choices=STORAGES, default='sqlite3',
                        help='storage of the recorded bag (default: %(default)s)')
    parser.add_argument('--quiet', action='store_true', help='no progress or summary lines')
    return parser


def run(args: argparse.Namespace, stream: TextIO = sys.stderr) -> int:
    """
    Run the console tool for parsed ``args``; returns the exit code.

    :raises BagError: for every user-facing error (``main`` prints it and returns 2).
    """
    if args.wait_for_subscribers < 0:
        raise BagError('--wait-for-subscribers must be >= 0')
    if not args.wait_timeout >= 0:
        raise BagError('--wait-timeout must be >= 0')
    settle = args.settle if args.settle is not None else (1.0 if args.record else 0.0)
    if not settle >= 0:
        raise BagError('--settle must be >= 0')
    remap = parse_mapping(args.remap, '--remap')
    record_types = parse_mapping([x for group in args.record_types for x in group],
                                 '--record-types')
    if args.record:
        check_new_bag(args.record, hint='')
        recorded_names = {absolute_topic(t) for t in args.record_topics}
        stray = [t for t in record_types if absolute_topic(t) not in recorded_names]
        if stray:
            raise BagError(f'--record-types given for {", ".join(stray)}, which is not in '
                           '--record-topics')
    player = BagPlayer(args.bag, topics=args.topics, rate=args.rate, fast=args.fast,
                       clock=args.clock, clock_rate=args.clock_rate, remap=remap,
                       skip_unknown=args.skip_unknown, progress=not args.quiet, stream=stream)
    context = Context()
    recorder = None
    spinner = None
    stop_spin = threading.Event()
    stop = threading.Event()
    node = None
    executor = None
    rc = 0
    try:
        rclpy.init(args=[], context=context, signal_handler_options=SignalHandlerOptions.NO)
        node = rclpy.create_node('motion_model_replay', context=context,
                                 start_parameter_services=False)
        player.create_publishers(node)
        if args.record:
            recorder = TopicRecorder(node, args.record, args.record_topics, record_types,
                                     args.record_storage, time_source=player.now_ns)
            recorder.discover(args.wait_timeout, stop)
            executor = SingleThreadedExecutor(context=context)
            executor.add_node(node)

            def spin() -> None:
                while not stop_spin.is_set() and context.ok():
                    executor.spin_once(timeout_sec=0.05)

            spinner = threading.Thread(target=spin, name='recorder-spin', daemon=True)
            spinner.start()
            recorder.start()
            # Our own subscriptions to played topics must be matched before playing.
            own = [t for t in player.topics if t.out_topic in recorder.plan]
            if own and args.wait_for_subscribers < 1:
                _wait_own(own, args.wait_timeout)
        player.wait_for_subscribers(args.wait_for_subscribers, args.wait_timeout, stop)
        try:
            stats = player.play(stop)
            player.settle(settle, stop)
            player.linger(stop)
        except KeyboardInterrupt:
            player.stats.interrupted = True
            stats = player.stats
        recorded = recorder.stop() if recorder is not None else None
        recorder = None
        if stats.interrupted:
            print(f'{PROG}: interrupted after {stats.published} of {player.total} messages',
                  file=stream, flush=True)
            rc = 130
        if not args.quiet:
            timing = (f', mean lateness {stats.mean_lateness * 1e3:.2f} ms, max '
                      f'{stats.max_lateness * 1e3:.2f} ms' if not args.fast else
                      f', {stats.throughput:.0f} msgs/s')
            timing += f', final ack wait {stats.ack_wait * 1e3:.0f} ms'
            print(f'[{PROG}] published {stats.published} messages in {stats.wall_time:.2f} s '
                  f'(bag {stats.bag_time:.2f} s, rate {stats.rate_achieved:.2f}x{timing})',
                  file=stream, flush=True)
            if recorded is not None:
                print(f'[{PROG}] recorded {recorded} messages to {args.record}',
                      file=stream, flush=True)
    except KeyboardInterrupt:
        print(f'{PROG}: interrupted', file=stream, flush=True)
        rc = 130
        if recorder is not None:
            try:
                recorder.stop()
            except BagError as exc:
                print(f'{PROG}: error: {exc}', file=stream, flush=True)
            recorder = None
    finally:
        if recorder is not None:  # an error: do not leave a partial recording behind
            recorder.stop(abort=True)
        stop_spin.set()
        if spinner is not None:
            spinner.join(timeout=2.0)
        if executor is not None:
            executor.shutdown(timeout_sec=1.0)
        player.close()
        if node is not None:
            node.destroy_node()
        if context.ok():
            context.try_shutdown()
    return rc


def _wait_own(topics: List[PlayTopic], timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while any(t.publisher.get_subscription_count() < 1 for t in topics):
        if time.monotonic() >= deadline:
            raise BagError('the recorder did not match the played topics')
        time.sleep(0.02)
    time.sleep(SUBSCRIBER_GRACE)


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Console entry point; returns the process exit code (0, 2 on errors, 130 on Ctrl-C)."""
    args = build_parser().parse_args(argv)
    return cli.run_tool(PROG, lambda: run(args))


if __name__ == '__main__':
    sys.exit(main())
