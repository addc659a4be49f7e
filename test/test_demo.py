"""
The README's demo end to end: sample bag, node, replay with /clock, recorded bag, summary.

``python -m motion_model_ros.demo --model odometry --rate 10 --particles 500`` runs as a
subprocess on this test run's DDS domain (localhost only, from ``conftest.py``); its summary
lines and its output bag are checked against the sample bag, the odometry gates and the noise.
"""

import re
import subprocess
import sys
import time

import numpy as np
import pytest
from rosbags.rosbag2 import Reader
from bag_checks import bag_messages, gate_count, header_ns, offline_env

from motion_model_ros.ros.cdr import decode_pose_array
from motion_model_ros.demo import config_file
from motion_model_ros.params import parameters_from_sources, resolve_parameters

pytestmark = pytest.mark.ros

PARTICLES = 500
NUMBER = r'(-?[0-9.]+)'


def _match(pattern, text):
    found = re.search(pattern, text, re.MULTILINE)
    assert found, f'no line matching {pattern!r} in:\n{text}'
    return found.groups()


def test_demo_odometry(tmp_path, ros_domain_id):
    out = tmp_path / 'demo'
    started = time.monotonic()
    result = subprocess.run(
        [sys.executable, '-m', 'motion_model_ros.demo', '--out', str(out), '--model',
         'odometry', '--rate', '10', '--particles', str(PARTICLES)],
        env=offline_env(), capture_output=True, text=True, timeout=90)
    elapsed = time.monotonic() - started
    text = result.stdout
    assert result.returncode == 0, result.stdout + result.stderr
    assert 'Traceback' not in result.stderr

    # the header line: the sample bag, on this run's domain, localhost only
    bag_path, duration, length, domain, scope = _match(
        r'^\[motion_model_demo\] sample bag: (\S+) \(([0-9.]+) s, path ([0-9.]+) m, '
        r'ROS_DOMAIN_ID=(\d+), ROS_AUTOMATIC_DISCOVERY_RANGE=(\w+)\)$', text)
    assert (int(domain), scope) == (ros_domain_id, 'LOCALHOST')
    assert float(duration) == pytest.approx(53.0, abs=0.1)
    assert float(length) == pytest.approx(13.14, abs=0.05)
    assert '== odometry model ==' in text and '== velocity model ==' not in text

    # the summary against the recorded bag
    count, particles, finite = _match(
        r'updates published : (\d+) clouds of (\d+) particles \(all finite: (\w+)\)', text)
    first_stamp, last_stamp = _match(rf'stamps \(bag time\) : {NUMBER} \.\. {NUMBER} s', text)
    spreads = _match(rf'spread first/last : x {NUMBER} -> {NUMBER} m, y {NUMBER} -> {NUMBER} '
                     rf'm, theta {NUMBER} -> {NUMBER} rad', text)
    mean = _match(rf'final mean pose   : x {NUMBER} m, y {NUMBER} m, theta {NUMBER} rad', text)
    (deviations,) = _match(r'\(([0-9.]+) standard deviations of the cloud in x-y', text)
    (record,) = _match(r'output bag        : (\S+)$', text)
    (done,) = _match(r'^\[motion_model_demo\] done in ([0-9.]+) s$', text)
    assert int(particles) == PARTICLES and finite == 'True'
    messages = bag_messages(record)
    clouds = [data for _, data in messages['/particlecloud']]
    poses = [decode_pose_array(data)[3] for data in clouds]
    assert len(clouds) == int(count) == len(messages['/pose_estimate'])
    assert all(p.shape == (PARTICLES, 3) and np.isfinite(p).all() for p in poses)

    # as many clouds as the gates give on the bag's odometry path, plus the initial one
    values = resolve_parameters(parameters_from_sources(
        [('file', str(config_file('odometry.yaml')))]))
    expected, path, rotation = gate_count(bag_path, values['update_min_d'],
                                          values['update_min_a'])
    # /odom is best effort and replayed at 10x (500 messages/s): on a loaded machine DDS may
    # drop one. Odometry is cumulative, so a lost message only delays a gate crossing, which
    # moves every later gate: the count may shift by one either way (measured: 67 for 68 with
    # both cores busy), never more for one lost message
    assert abs(len(clouds) - expected) <= 1, (len(clouds), expected)

    # stamps in bag time: the first odometry pose, then updates inside the bag
    with Reader(bag_path) as reader:
        start, end = reader.start_time, reader.end_time
    stamps = [header_ns(data) for data in clouds]
    # the first cloud: the first odometry pose (or the next, 20 ms later, if DDS dropped it)
    assert start <= stamps[0] <= start + 25 * 10**6
    assert stamps == sorted(stamps) and stamps[-1] <= end
    assert float(first_stamp) == pytest.approx(stamps[0] / 1e9, abs=0.01)
    assert float(last_stamp) == pytest.approx(stamps[-1] / 1e9, abs=0.01)
    for stamp, data in messages['/particlecloud']:  # received after the motion, in bag time
        assert header_ns(data) - 10**6 <= stamp <= end + 10 * 10**9

    # the spread grows from the start to the end, as much as the translation noise at least
    assert float(spreads[1]) > float(spreads[0]) and float(spreads[3]) > float(spreads[2])
    assert float(spreads[5]) > float(spreads[4])
    last = poses[-1]
    assert float(spreads[1]) == pytest.approx(np.std(last[:, 0]), abs=1e-3)
    assert np.mean(last[:, 0]) == pytest.approx(float(mean[0]), abs=1e-3)
    alpha3 = values['odometry.alpha3']
    floor = alpha3 * path * values['update_min_d'] * 0.5  # sum of alpha3 t^2, t >= d / 2
    assert np.var(last[:, 0]) + np.var(last[:, 1]) > floor
    assert float(deviations) < 3.0  # the ground truth end lies inside the cloud
    assert float(done) < 40.0
    print(f'\n[demo] {len(clouds)} clouds (gates: {expected} updates on {path:.2f} m, '
          f'{rotation:.2f} rad), spread x {spreads[0]} -> {spreads[1]} m, ground truth '
          f'{deviations} sd from the mean; demo {done} s, test {elapsed:.1f} s')
