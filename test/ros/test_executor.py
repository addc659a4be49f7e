"""
The node's executor (``ros.executor``): rclpy's single-threaded one without self wake-ups.

Every callback still runs (subscriptions, timers, services, a mutually exclusive group), in
the same order, and each message costs one wait set fewer (rclpy's handlers wake the executor
for nothing after every callback): counted by wrapping the wait set rclpy builds, against
rclpy's own executor in the same test (so the count shows what it claims to show).
"""

import os

import pytest
from ros_harness import spin_until

pytestmark = pytest.mark.ros

MESSAGES = 20


def _count_wait_sets(monkeypatch):
    from rclpy import executors
    built = [0]
    real = executors._rclpy.WaitSet

    def counting(*args):
        built[0] += 1
        return real(*args)
    monkeypatch.setattr(executors._rclpy, 'WaitSet', counting)
    return built


def test_make_executor_gives_the_lean_executor_on_this_rclpy():
    import rclpy
    from rclpy.context import Context

    from motion_model_ros.ros.executor import make_executor, SingleThreadExecutor
    context = Context()
    rclpy.init(context=context)
    try:
        executor = make_executor(context=context)
        assert type(executor) is SingleThreadExecutor
        executor.shutdown()
    finally:
        context.try_shutdown()


@pytest.mark.parametrize('kind', ['lean', 'rclpy'])
def test_every_callback_runs_and_a_message_costs_one_wait_set(kind, monkeypatch):
    import rclpy
    from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Int32
    from std_srvs.srv import Trigger

    from motion_model_ros.ros.executor import make_executor

    context = Context()
    rclpy.init(context=context)
    try:
        node = rclpy.create_node(f'executor_{kind}_{os.getpid()}', context=context)
        group = MutuallyExclusiveCallbackGroup()
        received, ticks, calls = [], [], []
        qos = QoSProfile(depth=MESSAGES, reliability=ReliabilityPolicy.RELIABLE)
        node.create_subscription(Int32, 'numbers', lambda m: received.append(m.data), qos,
                                 callback_group=group)
        timer = node.create_timer(0.01, lambda: ticks.append(1), callback_group=group)

        def on_trigger(request, response):
            calls.append(1)
            response.success = True
            return response
        node.create_service(Trigger, 'trigger', on_trigger)
        executor = (make_executor(context=context) if kind == 'lean'
                    else SingleThreadedExecutor(context=context))
        executor.add_node(node)
        driver = rclpy.create_node(f'executor_driver_{kind}_{os.getpid()}', context=context)
        publisher = driver.create_publisher(Int32, 'numbers', qos)
        client = driver.create_client(Trigger, 'trigger')
        executor.add_node(driver)  # its client's response
        assert spin_until(executor, lambda: publisher.get_subscription_count() >= 1
                          and client.service_is_ready())
        assert spin_until(executor, lambda: len(ticks) >= 3)  # timers fire
        future = client.call_async(Trigger.Request())
        assert spin_until(executor, lambda: bool(calls))
        timer.cancel()
        built = _count_wait_sets(monkeypatch)
        for value in range(MESSAGES):  # one at a time, then idle, as a node between messages
            publisher.publish(Int32(data=value))
            assert spin_until(executor, lambda: len(received) == value + 1)
            executor.spin_once(timeout_sec=0.02)  # nothing to do: one wait until the timeout
        assert received == list(range(MESSAGES))  # all, in order
        assert spin_until(executor, future.done)
        assert future.result().success
        if kind == 'lean':
            # per message one wait set that takes it and one idle wait (a slow delivery may
            # add a retry)
            assert built[0] <= 2 * MESSAGES + 2, built[0]
        else:
            # rclpy's handlers wake the executor after each callback: one more, for nothing
            # (the first may fall into the wait before it)
            assert built[0] >= 3 * MESSAGES - 2, built[0]
        driver.destroy_node()
        executor.shutdown()
        node.destroy_node()
    finally:
        context.try_shutdown()
