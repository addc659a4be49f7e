"""
Parameter abuse over DDS while the node is updating: refused whole, or applied at once.

A background thread drives the node (50 Hz odometry with a twist, 25 Hz cmd_vel) while the
test sends a seeded random sequence of ``SetParameters`` and ``SetParametersAtomically``
requests over every parameter: legal values, values out of range, non-finite, unknown choices,
wrong types (strings, arrays, bytes, unset), read-only ones, and malformed messages (an
unknown type code). The test keeps the values it expects the node to hold: a plain set
applies each legal value and refuses the others, an atomic set applies all or nothing.
After every request ``GetParameters`` must return exactly the expected values, and the next
cloud must already have the expected size (``num_particles``, thinned to
``max_published_poses``). The node stays up, logs the malformed requests once and stops
cleanly.
"""

import math
import re
import signal
import threading
import time

from fuzz_messages import random_parameter_value
import numpy as np
import pytest
from rcl_interfaces.msg import Parameter as ParameterMsg, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters, SetParametersAtomically
from rclpy.parameter import Parameter
from ros_harness import compose, NodeProcess, RosClient, stamp_seconds

from motion_model_ros.params import check_parameter, PARAMETER_SPECS, PARAMETERS

pytestmark = pytest.mark.ros

STEPS = 40
START = {'num_particles': 400, 'random_seed': 5, 'update_min_d': 0.05, 'update_min_a': 0.05,
         'update_rate': 20.0}
# legal values that keep the cloud moving under the driver (every gate crossed within
# 0.2 s, no odometry jump, no publish deferred) and the node light
RANGES = {'num_particles': (1, 2000), 'max_published_poses': (0, 2500),
          'update_min_d': (0.0, 0.2), 'update_min_a': (0.0, 0.2),
          'odom_jump.max_distance': (0.5, 1e6), 'odom_jump.max_angle': (0.5, 2 * math.pi),
          'update_rate': (5.0, 100.0), 'cmd_vel_timeout': (0.3, 60.0),
          'max_publish_rate': (0.0, 0.0)}
MARGIN = 0.25  # s: a cloud stamped this much after a response reflects the change


class Driver:
    """Odometry (50 Hz, with twist) and cmd_vel (25 Hz) on a circle, in a thread."""

    def __init__(self, client: RosClient) -> None:
        self.client = client
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self) -> 'Driver':
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(5.0)

    def _run(self) -> None:
        pose = np.zeros(3)
        tick = 0
        while not self._stop.is_set():
            pose = compose(pose, (0.02, 0.0, 0.01))
            self.client.odometry(pose, twist=(1.0, 0.5))
            if tick % 2 == 0:
                self.client.command(1.0, 0.5)
            tick += 1
            time.sleep(0.02)


def _message(name, value):
    """Return a ``rcl_interfaces/Parameter`` for any value, including ones rclpy refuses."""
    if isinstance(value, bytes):
        return ParameterMsg(name=name, value=ParameterValue(
            type=ParameterType.PARAMETER_BYTE_ARRAY, byte_array_value=[value]))
    return Parameter(name, value=value).to_parameter_msg()


def _legal(name, value):
    spec = PARAMETER_SPECS[name]
    if spec.read_only:
        return False
    try:
        check_parameter(spec, value)
    except ValueError:
        return False
    return True


def _expected_size(values):
    count, limit = values['num_particles'], values['max_published_poses']
    return count if limit <= 0 or limit >= count else limit


def _call(client, service, request):
    return client._call(client.set_client if service is SetParameters
                        else client.set_atomic_client, request)


def test_random_parameter_changes_during_motion():
    node = NodeProcess(START, namespace='/params').start()
    client = RosClient('/params')
    rng = np.random.default_rng(77)
    expected = {spec.name: spec.default for spec in PARAMETERS}
    expected.update(START)
    names = [spec.name for spec in PARAMETERS]
    tried = {'plain': 0, 'atomic': 0, 'values': 0, 'accepted': 0, 'refused': 0,
             'malformed': 0}
    try:
        client.wait_for_node()
        with Driver(client):
            mark = client.mark()
            assert client.wait_for_cloud(mark, timeout=10.0) is not None
            for step in range(STEPS):
                chosen = {names[step % len(names)]}  # every parameter, then random others
                chosen |= set(rng.choice(names, int(rng.integers(0, 4)), replace=False))
                change = {name: random_parameter_value(rng, PARAMETER_SPECS[name], RANGES)[0]
                          for name in sorted(chosen)}
                messages = [_message(name, value) for name, value in change.items()]
                if step % 8 == 5:  # a malformed parameter message among them
                    messages.append(ParameterMsg(name='update_min_d',
                                                 value=ParameterValue(type=99)))
                    tried['malformed'] += 1
                atomic = bool(rng.integers(2))
                tried['atomic' if atomic else 'plain'] += 1
                tried['values'] += len(messages)
                legal = {name: _legal(name, value) for name, value in change.items()}
                if atomic:
                    request = SetParametersAtomically.Request(parameters=messages)
                    result = _call(client, SetParametersAtomically, request).result
                    ok = all(legal.values()) and len(messages) == len(change)
                    assert result.successful == ok, (change, result.reason)
                    if ok:
                        expected.update({n: check_parameter(PARAMETER_SPECS[n], v)
                                         for n, v in change.items()})
                    tried['accepted' if ok else 'refused'] += len(messages)
                else:
                    request = SetParameters.Request(parameters=messages)
                    results = _call(client, SetParameters, request).results
                    assert len(results) == len(messages)
                    for (name, value), result in zip(change.items(), results):
                        assert result.successful == legal[name], (name, value, result.reason)
                        if result.successful:
                            expected[name] = check_parameter(PARAMETER_SPECS[name], value)
                        tried['accepted' if result.successful else 'refused'] += 1
                    if len(results) > len(change):
                        assert not results[-1].successful
                        tried['refused'] += 1
                answered = time.time()
                # nothing half-applied: the node holds exactly the expected values
                assert client.get_parameters(*names) == [expected[n] for n in names], change
                # and the next update already has them
                mark = client.mark()
                cloud = client.wait_for_cloud(
                    mark, lambda c: stamp_seconds(c.stamp) > answered + MARGIN, timeout=5.0)
                assert cloud is not None, f'no cloud after {change}'
                assert len(cloud.poses) == _expected_size(expected), change
                assert np.isfinite(cloud.poses).all()
        assert node.alive(), node.output
        assert client.non_finite_clouds == 0
    finally:
        client.close()
        code = node.stop(signal.SIGTERM)
        node.close()
    output = node.output
    assert code == 0 and 'Traceback' not in output, output
    assert len(re.findall(r'\[invalid_parameter_request; further', output)) == 1, output
    print(f'\nparameters: {STEPS} requests ({tried["plain"]} plain, {tried["atomic"]} atomic),'
          f' {tried["values"]} values, {tried["accepted"]} applied, {tried["refused"]} refused,'
          f' {tried["malformed"]} malformed messages')
