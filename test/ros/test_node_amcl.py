"""
A Nav2 parameter file drives the node, run as ``amcl``, over real DDS (ros/amcl.py's mapping).

The file is what a Nav2 user has: an ``amcl:`` section with ``robot_model_type:
nav2_amcl::OmniMotionModel``, ``alpha1..alpha5``, ``max_particles``, the gates, the initial
pose and every laser parameter, next to the sections of other Nav2 nodes. A rotation in place
then spreads the cloud sideways (the omni model's alpha4 acts along and across the heading),
where the differential model spreads it along the heading only.
"""

import math

from lifecycle_msgs.msg import Transition
import numpy as np
import pytest
from ros_harness import NodeProcess, RosClient
from scipy import stats

pytestmark = pytest.mark.ros

P_MIN = 1e-3
Z = stats.norm.isf(P_MIN / 2.0)
N = 3000
START = (1.5, -0.5, 0.3)
ALPHA4 = 0.5

NAV2_PARAMS = f"""
amcl:
  ros__parameters:
    use_sim_time: false
    alpha1: 0.0
    alpha2: 0.3
    alpha3: 0.0
    alpha4: {ALPHA4}
    alpha5: 0.0
    base_frame_id: "base_footprint"
    beam_skip_distance: 0.5
    beam_skip_error_threshold: 0.9
    beam_skip_threshold: 0.3
    do_beamskip: false
    global_frame_id: "map"
    lambda_short: 0.1
    laser_likelihood_max_dist: 2.0
    laser_max_range: 100.0
    laser_min_range: -1.0
    laser_model_type: "likelihood_field"
    max_beams: 60
    max_particles: {N}
    min_particles: 500
    odom_frame_id: "odom"
    pf_err: 0.05
    pf_z: 0.99
    recovery_alpha_fast: 0.0
    recovery_alpha_slow: 0.0
    resample_interval: 1
    robot_model_type: "nav2_amcl::OmniMotionModel"
    save_pose_rate: 0.5
    sigma_hit: 0.2
    tf_broadcast: true
    transform_tolerance: 1.0
    update_min_a: 0.2
    update_min_d: 0.25
    z_hit: 0.5
    z_max: 0.05
    z_rand: 0.5
    z_short: 0.05
    scan_topic: scan
    set_initial_pose: true
    initial_pose:
      x: {START[0]}
      y: {START[1]}
      z: 0.0
      yaw: {START[2]}
    # ours, in the same section: a point cloud to start from, and alpha2 = 0 over AMCL's 0.3
    initial_cov:
      xx: 0.0
      yy: 0.0
      aa: 0.0
    omni:
      alpha2: 0.0
      alpah3: 0.1
bt_navigator:
  ros__parameters:
    global_frame: map
    robot_base_frame: base_link
controller_server:
  ros__parameters:
    controller_frequency: 20.0
"""


@pytest.fixture(scope='module')
def node(tmp_path_factory):
    path = tmp_path_factory.mktemp('nav2') / 'nav2_params.yaml'
    path.write_text(NAV2_PARAMS)
    process = NodeProcess({'random_seed': 7}, remaps=['__node:=amcl'],
                          extra_args=['--params-file', str(path)]).start()
    assert process.wait_for_output(rf"omni model, {N} particles in frame 'map'", 20.0), \
        process.output
    yield process
    process.close()


@pytest.fixture(scope='module')
def client(node):
    ros = RosClient(node_name='amcl')
    ros.wait_for_node()
    yield ros
    ros.close()


def test_the_mapping_is_reported_once(node):
    output = node.output
    assert node.count('AMCL parameters mapped: ') == 1
    mapped = next(line for line in output.splitlines() if 'AMCL parameters mapped' in line)
    for pair in ('robot_model_type -> model', 'alpha1 -> omni.alpha1',
                 'alpha4 -> omni.alpha4', 'alpha5 -> omni.alpha5',
                 'max_particles -> num_particles', 'set_initial_pose -> initial_pose_from_odom'):
        assert pair in mapped, mapped
    assert node.count('both AMCL alpha2 and omni.alpha2 are set: omni.alpha2 wins') == 1
    assert node.count(r'AMCL parameters ignored \(not motion-model parameters\): ') == 1
    ignored = next(line for line in output.splitlines() if 'AMCL parameters ignored' in line)
    for name in ('base_frame_id', 'laser_max_range', 'z_hit', 'recovery_alpha_fast',
                 'min_particles', 'initial_pose.z', 'tf_broadcast'):
        assert name in ignored, ignored
    assert node.count(r'unknown parameters ignored .*omni\.alpah3') == 1
    # other Nav2 nodes' sections are not this node's: not mentioned at all
    assert 'controller_frequency' not in output and 'robot_base_frame' not in output


def test_parameters_took_the_mapped_values(client):
    assert client.get_parameters('model', 'num_particles', 'omni.alpha2', 'omni.alpha4',
                                 'update_min_d', 'global_frame_id',
                                 'initial_pose_from_odom') == \
        ['omni', N, 0.0, ALPHA4, 0.25, 'map', False]


def test_rotation_in_place_spreads_the_cloud_sideways(client):
    """Turning 0.3 rad in place: variance alpha4 r^2 along AND across each particle's heading."""
    mark = client.mark()
    client.odometry((2.0, 3.0, -1.0))  # the first odometry pose: the reference
    stamp = client.odometry((2.0, 3.0, -0.7))  # turned 0.3 > update_min_a
    cloud = client.wait_for_stamp(mark, stamp, timeout=10.0)
    assert cloud is not None
    assert cloud.frame_id == 'map' and cloud.poses.shape == (N, 3)
    d = cloud.poses[:, :2] - START[:2]
    along = d[:, 0] * math.cos(START[2]) + d[:, 1] * math.sin(START[2])
    across = d[:, 1] * math.cos(START[2]) - d[:, 0] * math.sin(START[2])
    variance = ALPHA4 * 0.3 ** 2
    tolerance = Z * variance * math.sqrt(2.0 / N)  # Gaussian sample variance, N = 3000
    assert abs(np.var(along) - variance) <= tolerance
    assert abs(np.var(across) - variance) <= tolerance  # the diff model would give 0 here
    # rotation noise: alpha1 = 0 and (ours) alpha2 = 0, so every heading turned exactly
    np.testing.assert_allclose(cloud.poses[:, 2], START[2] + 0.3, atol=1e-9)


def test_the_differential_model_spreads_a_line_instead(tmp_path):
    """The same file with nav2_amcl::DifferentialMotionModel: no spread across the heading."""
    path = tmp_path / 'nav2_diff_params.yaml'
    # (in a namespace: the section names the node's full name, as Nav2's namespaced files do)
    path.write_text(NAV2_PARAMS.replace('nav2_amcl::OmniMotionModel',
                                        'nav2_amcl::DifferentialMotionModel')
                    .replace('    omni:\n      alpha2', '    odometry:\n      alpha2')
                    .replace('\namcl:\n', '\n/diff/amcl:\n'))
    with NodeProcess({'random_seed': 8}, namespace='/diff', remaps=['__node:=amcl'],
                     extra_args=['--params-file', str(path)]) as process:
        assert process.wait_for_output(rf"odometry model, {N} particles in frame 'map'", 20.0), \
            process.output
        assert process.count('AMCL alpha5 is only used by the omni model') == 1
        ros = RosClient('/diff', node_name='amcl')
        try:
            ros.wait_for_node()
            mark = ros.mark()
            ros.odometry((2.0, 3.0, -1.0))
            stamp = ros.odometry((2.0, 3.0, -0.7))
            cloud = ros.wait_for_stamp(mark, stamp, timeout=10.0)
        finally:
            ros.close()
    assert cloud is not None
    d = cloud.poses[:, :2] - START[:2]
    along = d[:, 0] * math.cos(START[2]) + d[:, 1] * math.sin(START[2])
    across = d[:, 1] * math.cos(START[2]) - d[:, 0] * math.sin(START[2])
    variance = ALPHA4 * 0.3 ** 2  # alpha4 (rot1^2 + rot2^2), rot1 = 0 in place
    assert abs(np.var(along) - variance) <= Z * variance * math.sqrt(2.0 / N)
    assert np.max(np.abs(across)) <= 1e-9


def test_reconfiguring_keeps_the_mapping_and_reports_it_once(node):
    """Cleanup and configure again (lifecycle): the mapped values stay, no second report."""
    ros = RosClient(node_name='amcl', lifecycle=True)
    try:
        for transition in (Transition.TRANSITION_DEACTIVATE, Transition.TRANSITION_CLEANUP,
                           Transition.TRANSITION_CONFIGURE, Transition.TRANSITION_ACTIVATE):
            assert ros.change_state(transition), transition
        assert ros.get_state() == 'active'
        assert ros.get_parameters('model', 'num_particles', 'omni.alpha2') == ['omni', N, 0.0]
    finally:
        ros.close()
    assert node.count('configured: omni model') == 2
    assert node.count('AMCL parameters mapped: ') == 1
    assert node.count('both AMCL alpha2 and omni.alpha2 are set') == 1
    assert node.count(r'AMCL parameters ignored \(not motion-model parameters\)') == 1
