"""Nav2 AMCL parameter files mapped onto ours (ROS-free): every name accounted for."""

import pytest

from motion_model_ros.ros.amcl import IGNORED, ROBOT_MODEL_TYPES, translate_amcl_parameters

OURS = frozenset(('model', 'odometry.alpha1', 'odometry.alpha2', 'odometry.alpha3',
                  'odometry.alpha4', 'omni.alpha1', 'omni.alpha2', 'omni.alpha3', 'omni.alpha4',
                  'omni.alpha5', 'num_particles', 'update_min_d', 'update_min_a',
                  'global_frame_id', 'initial_pose.x', 'initial_pose.y', 'initial_pose.yaw',
                  'initial_pose_from_odom', 'random_seed'))

#: The amcl section of Nav2's nav2_bringup/params/nav2_params.yaml (Jazzy), omni variant.
NAV2_AMCL = {
    'use_sim_time': True, 'alpha1': 0.2, 'alpha2': 0.21, 'alpha3': 0.22, 'alpha4': 0.23,
    'alpha5': 0.24, 'base_frame_id': 'base_footprint', 'beam_skip_distance': 0.5,
    'beam_skip_error_threshold': 0.9, 'beam_skip_threshold': 0.3, 'do_beamskip': False,
    'global_frame_id': 'map', 'lambda_short': 0.1, 'laser_likelihood_max_dist': 2.0,
    'laser_max_range': 100.0, 'laser_min_range': -1.0, 'laser_model_type': 'likelihood_field',
    'max_beams': 60, 'max_particles': 2000, 'min_particles': 500, 'odom_frame_id': 'odom',
    'pf_err': 0.05, 'pf_z': 0.99, 'recovery_alpha_fast': 0.0, 'recovery_alpha_slow': 0.0,
    'resample_interval': 1, 'robot_model_type': 'nav2_amcl::OmniMotionModel',
    'save_pose_rate': 0.5, 'sigma_hit': 0.2, 'tf_broadcast': True,
    'transform_tolerance': 1.0, 'update_min_a': 0.2, 'update_min_d': 0.25, 'z_hit': 0.5,
    'z_max': 0.05, 'z_rand': 0.5, 'z_short': 0.05, 'scan_topic': 'scan',
    'set_initial_pose': True, 'initial_pose.x': 1.5, 'initial_pose.y': -0.5,
    'initial_pose.z': 0.0, 'initial_pose.yaw': 0.3,
}


def test_nav2_omni_file_maps_onto_ours_and_reports_the_rest():
    result = translate_amcl_parameters(NAV2_AMCL, OURS)
    assert result.values == {
        'model': 'omni', 'omni.alpha1': 0.2, 'omni.alpha2': 0.21, 'omni.alpha3': 0.22,
        'omni.alpha4': 0.23, 'omni.alpha5': 0.24, 'num_particles': 2000,
        'initial_pose_from_odom': False}
    # names shared with AMCL (update_min_d, global_frame_id, initial_pose.*) are ours as given
    expected_ignored = {name for name in NAV2_AMCL if name in IGNORED}
    assert set(result.ignored) == expected_ignored
    assert 'base_frame_id' in expected_ignored and 'initial_pose.z' in expected_ignored
    assert result.unknown == [] and result.overridden == []
    # every given name is accounted for: ours, mapped, ignored or ROS's
    accounted = (OURS | {amcl for amcl, _, _ in result.mapped} | set(result.ignored)
                 | {'use_sim_time'})
    assert set(NAV2_AMCL) <= accounted
    levels = [level for level, _ in result.messages()]
    assert levels.count('info') == 1  # the mapping, in one line
    ignored_lines = [text for _, text in result.messages() if 'ignored (not motion' in text]
    assert len(ignored_lines) == 1 and 'laser_max_range' in ignored_lines[0]


@pytest.mark.parametrize('value', sorted(ROBOT_MODEL_TYPES))
def test_every_model_name_maps(value):
    model = ROBOT_MODEL_TYPES[value][0]
    result = translate_amcl_parameters({'robot_model_type': value, 'alpha1': 0.1,
                                        'alpha4': 0.4, 'alpha5': 0.5}, OURS)
    assert result.values['model'] == model
    if model == 'odometry':
        assert (result.values['odometry.alpha1'], result.values['odometry.alpha4']) == \
            (0.1, 0.4)
        assert any('alpha5 is only used by the omni model' in w for w in result.warnings)
    elif value in ('omni', 'omni-corrected'):  # ROS 1's omni numbering
        assert (result.values['omni.alpha1'], result.values['omni.alpha4']) == (0.4, 0.1)
    else:
        assert (result.values['omni.alpha1'], result.values['omni.alpha4']) == (0.1, 0.4)
    uncorrected = value in ('diff', 'omni')
    assert any('uncorrected' in w for w in result.warnings) == uncorrected


def test_ours_wins_and_says_so():
    result = translate_amcl_parameters({'max_particles': 500, 'num_particles': 100,
                                        'alpha2': 0.3, 'odometry.alpha2': 0.01,
                                        'set_initial_pose': True,
                                        'initial_pose_from_odom': True}, OURS)
    assert result.values == {}
    assert sorted(result.overridden) == [('alpha2', 'odometry.alpha2'),
                                         ('max_particles', 'num_particles'),
                                         ('set_initial_pose', 'initial_pose_from_odom')]
    texts = [text for _, text in result.messages()]
    assert 'both AMCL max_particles and num_particles are set: num_particles wins' in texts


def test_set_initial_pose_false_keeps_our_default_and_says_so():
    result = translate_amcl_parameters({'set_initial_pose': False}, OURS)
    assert result.values == {}
    assert result.mapped == [('set_initial_pose', 'initial_pose_from_odom (default)', False)]


def test_unknown_names_are_reported_ros_names_are_not():
    result = translate_amcl_parameters({'modle': 'omni', 'odometry.alpha7': 1.0,
                                        'use_sim_time': False, 'autostart': False,
                                        'qos_overrides./odom.subscription.depth': 5}, OURS)
    assert sorted(result.unknown) == ['modle', 'odometry.alpha7']
    assert result.ignored == []


def test_alphas_follow_our_model_without_robot_model_type():
    result = translate_amcl_parameters({'model': 'omni', 'alpha3': 0.3}, OURS)
    assert result.values == {'omni.alpha3': 0.3}
    result = translate_amcl_parameters({'alpha3': 0.3}, OURS)  # AMCL's default: differential
    assert result.values == {'odometry.alpha3': 0.3}


@pytest.mark.parametrize('overrides, message', [
    ({'robot_model_type': 'my_pkg::MyModel'}, 'robot_model_type must be one of'),
    ({'robot_model_type': 3}, 'robot_model_type must be one of'),
    ({'alpha1': 'high'}, 'AMCL alpha1 must be a number'),
    ({'alpha1': True}, 'AMCL alpha1 must be a number'),
    ({'set_initial_pose': 'yes'}, 'set_initial_pose must be a bool'),
])
def test_bad_values_are_rejected(overrides, message):
    with pytest.raises(ValueError, match=message):
        translate_amcl_parameters(overrides, OURS)
