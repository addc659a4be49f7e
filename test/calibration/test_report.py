"""The calibration's outputs: the parameter file the node loads, and the text report."""

import math

import numpy as np
import pytest

from motion_model_ros import calibration as cal, params
from motion_model_ros.core.alphas import OdometryAlphas
from motion_model_ros.engine import PredictorConfig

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
    noise = parameters['noise']  # the normal or the t, whichever the held-out fit chose
    config = PredictorConfig(update_min_d=parameters['update_min_d'],
                             update_min_a=parameters['update_min_a'],
                             distribution=params.engine_distribution(
                                 noise['distribution'], 'exact',
                                 noise.get('student_t_dof', 5.0)),
                             odometry_alphas=OdometryAlphas(**odometry))
    config.validate()


def straight_recording(n=4001, rate=16.0, speed=0.5, jitter=2e-3, seed=3):
    """
    Odometry driving straight at constant speed, and the reference with jitter.

    Stamps and positions are exact binary fractions, so the odometry's speed is exactly
    constant: nothing turns, nothing stands still, and there is no velocity signal to
    correlate for a time offset.
    """
    rng = np.random.default_rng(seed)
    k = np.arange(n)
    stamps = 100.0 + k / rate
    odometry = np.column_stack([k * (speed / rate), np.zeros(n), np.zeros(n)])
    reference = odometry + rng.normal(0.0, jitter, (n, 3))
    return cal.PoseStream(stamps, odometry), cal.PoseStream(stamps, reference)


def test_an_empty_category_says_there_were_none():
    """No turning, no rest, no time-offset signal: the report says none, never nan +- inf."""
    odom, reference = straight_recording()
    result = cal.calibrate_odometry(odom, reference, cal.CalibrationSettings(folds=2))
    assert result.rest.control_count == 0 and result.rest.reference_count == 0
    assert not result.systematic.rotation_scale.estimated
    assert result.kind_counts['turning'] == 0 and result.kind_counts['still'] == 0
    assert math.isnan(result.time_offset_estimate[0])
    report = result.summary()
    assert 'nan' not in report and 'inf' not in report, report
    lines = report.split('\n')

    def line(start):
        found = [text for text in lines if text.startswith(start)]
        assert len(found) == 1, (start, report)
        return found[0]

    assert line('  rotation scale - 1:').endswith('none (fewer than 3 intervals turned)')
    assert 'time offset (reference lags control): estimate none' in report
    assert line('  at rest:') == (
        '  at rest: control velocity while the reference stood still: none (0 intervals); '
        'reference velocity while the control stood still: none (0 intervals)')
    assert line('  turning ').split() == ['turning', '0', 'none']
    assert line('  still ').split() == ['still', '0', 'none']


def test_intervals_the_noise_space_stage_cannot_explain_are_named():
    """A few hopeless intervals drag the mean: the report says how many and why."""
    odom, reference = straight_recording()
    result = cal.calibrate_odometry(odom, reference, cal.CalibrationSettings(folds=2))
    assert 'dominate the fitted mean' not in result.summary()
    result.heldout.log_likelihood[:3] = -1e6  # as turning in place against a noisy reference
    assert '\n  3 intervals below -100 each dominate the fitted mean' in result.summary()


def test_an_estimate_without_data_or_error_is_worded():
    """``Estimate`` formats as value +- error, and says so when either is missing."""
    assert str(cal.Estimate(0.01234, 0.0005)) == '0.01234 +- 0.0005'
    assert str(cal.Estimate(math.nan, math.inf)) == 'none'
    assert str(cal.Estimate(0.5, math.inf)) == '0.5 (standard error unknown: too few intervals)'


def test_the_parameter_file_is_checked_and_loads_up_to_the_fit_bound(tmp_path):
    """The fit's bound is the node's limit: an alpha there loads; above it, no file."""
    odom, reference = biased_recording(scale=1.0, rotation_scale=1.0, heading_offset=0.0,
                                       lever_arm=(0.0, 0.0))
    # the noise-space fit's alphas are the ones written (no pose-space refit)
    result = cal.calibrate_odometry(odom, reference,
                                    cal.CalibrationSettings(folds=2, fit_space='noise'))
    result.fit.at_bound[:] = False
    result.fit.alphas[2] = cal.ALPHA_MAX
    path = tmp_path / 'alphas.yaml'
    path.write_text(cal.parameter_yaml([result], write_settings=True))
    sections = params.read_parameter_file(path)
    values = params.resolve_parameters(params.parameters_for_node(sections))
    assert values['odometry.alpha3'] == cal.ALPHA_MAX
    assert params.config_from_parameters(values).odometry_alphas.alpha3 == cal.ALPHA_MAX
    result.fit.alphas[2] = math.nextafter(cal.ALPHA_MAX, math.inf)
    with pytest.raises(params.ParameterError, match=r'odometry\.alpha3 must be in'):
        cal.parameter_yaml([result])


def test_a_chosen_student_t_is_written_and_the_node_loads_it(tmp_path):
    """Every value the calibration writes with a t (distribution, dof, alphas) reads back."""
    odom, reference = biased_recording(scale=1.0, rotation_scale=1.0, heading_offset=0.0,
                                       lever_arm=(0.0, 0.0))
    result = cal.calibrate_odometry(odom, reference, cal.CalibrationSettings(folds=2))
    assert result.pose is not None
    result.pose.distribution, result.pose.alpha_factor = 'student_t:3.7', 1.25
    path = tmp_path / 'alphas.yaml'
    path.write_text(cal.parameter_yaml([result]))
    values = params.resolve_parameters(params.parameters_for_node(
        params.read_parameter_file(path)))
    assert values['noise.distribution'] == 'student_t'
    assert values['noise.student_t_dof'] == 3.7
    config = params.config_from_parameters(values)
    assert config.distribution == 'student_t:3.7'
    np.testing.assert_allclose(config.odometry_alphas.as_tuple(),
                               np.minimum(result.pose.fit.alphas * 1.25, cal.ALPHA_MAX),
                               rtol=1e-15)
    # a fitted nu below the node's range is written at its lower limit, never refused
    result.pose.distribution = 'student_t:2.01'
    values = params.parameters_for_node(params.read_parameter_file(
        params.write_parameter_file(tmp_path / 'low.yaml',
                                    cal.parameter_values([result])[0])))
    assert values['noise.student_t_dof'] == params.STUDENT_T_DOF_RANGE[0]
