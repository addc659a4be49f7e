"""
The node applies the velocity model's noise after a stop from a written parameter file.

One node process, zero alphas, the ``velocity.stop_diffusion_*`` parameters in a file written
by the package's parameter writer (the one the calibration uses). One command is held for
``cmd_vel_timeout``; the cloud then must go on spreading for 14 decay times and stop there,
with the variance the integrated rates give.
"""

import math
import time

import numpy as np
import pytest
from ros_harness import NodeProcess, RosClient, stamp_seconds

from motion_model_ros import params

pytestmark = pytest.mark.ros

COUNT = 4000
TIMEOUT = 0.5
DECAY = 0.1
RATES = (1e-2, 4e-2)  # m^2/s along and across the heading, rad^2/s


@pytest.fixture(scope='module')
def settling(tmp_path_factory):
    path = params.write_parameter_file(
        tmp_path_factory.mktemp('stop') / 'stop.yaml',
        {'velocity.stop_diffusion_position': RATES[0],
         'velocity.stop_diffusion_theta': RATES[1],
         'velocity.stop_diffusion_decay': DECAY})
    process = NodeProcess({'model': 'velocity', 'num_particles': COUNT, 'random_seed': 5,
                           'initial_pose_from_odom': False, 'update_rate': 10.0,
                           'cmd_vel_timeout': TIMEOUT, 'initial_cov.xx': 0.0,
                           'initial_cov.yy': 0.0, 'initial_cov.aa': 0.0,
                           **{f'velocity.alpha{i}': 0.0 for i in range(1, 7)}},
                          params_files=[path], namespace='/settle')
    process.start()
    client = RosClient('/settle')
    try:
        client.wait_for_node()
        yield client
        assert process.alive(), process.output
    finally:
        client.close()
        process.close()


def test_the_cloud_spreads_after_the_stop_and_then_rests(settling):
    settling.anchor((0.0, 0.0, 0.0))
    mark = settling.mark()
    settling.command(0.4, 0.0)  # held for the timeout, then the robot stops
    deadline = time.monotonic() + 10.0
    clouds = []
    while time.monotonic() < deadline:
        clouds = settling.clouds_since(mark)
        if clouds and time.monotonic() - clouds[-1].received > 0.6:
            break
        time.sleep(0.05)
    seconds = np.array([stamp_seconds(cloud.stamp) for cloud in clouds])
    moving = TIMEOUT * 10.0  # grid intervals the command was in force in, 5 or 6
    # the spreading goes on for 14 decay times after the stop (1.4 s: 14 or 15 updates)
    assert moving + 14 - 1 <= len(clouds) <= moving + 1 + 15, seconds - seconds[0]
    poses = clouds[-1].poses
    covariance = np.cov(poses.T)
    weight = DECAY * (1.0 - math.exp(-14.0))
    # sample variances of normal noise: relative standard error sqrt(2 / N); 5 of them
    tolerance = 5.0 * math.sqrt(2.0 / COUNT)
    assert covariance[0, 0] == pytest.approx(RATES[0] * weight, rel=tolerance)
    assert covariance[1, 1] == pytest.approx(RATES[0] * weight, rel=tolerance)
    assert covariance[2, 2] == pytest.approx(RATES[1] * weight, rel=tolerance)
    # the motion itself: 0.4 m/s for the timeout (the mean within 5 standard errors)
    assert float(np.mean(poses[:, 0])) == pytest.approx(
        0.4 * TIMEOUT, abs=5.0 * math.sqrt(RATES[0] * weight / COUNT))
