"""The calibration's outputs: the parameter file the node loads, and the text report."""

import pytest

from motion_model_ros import calibration as cal
from motion_model_ros.alphas import OdometryAlphas
from motion_model_ros.prediction import PredictorConfig

from .synthetic import biased_recording


def test_parameter_yaml_has_the_node_names():
    yaml = pytest.importorskip('yaml')
    odom, reference = biased_recording(scale=1.0, rotation_scale=1.0, heading_offset=0.0,
                                       lever_arm=(0.0, 0.0))
    result = cal.calibrate_odometry(odom, reference, cal.CalibrationSettings(folds=2))
    text = cal.parameter_yaml([result], write_settings=True)
    parameters = yaml.safe_load(text)['/**']['ros__parameters']
    assert parameters['model'] == 'odometry'
    odometry = dict(parameters['odometry'])
    assert odometry.pop('min_translation') == 0.01 and odometry.pop('fold_reverse') is True
    config = PredictorConfig(update_min_d=parameters['update_min_d'],
                             update_min_a=parameters['update_min_a'],
                             distribution=parameters['noise']['distribution'],
                             odometry_alphas=OdometryAlphas(**odometry))
    config.validate()
