"""Defaults derived from the data, and a run without intervals names what to change."""

import math

import numpy as np
import pytest

from motion_model_ros import calibration as cal
from motion_model_ros.calibration.settings import derived_reference_gap

from .synthetic import biased_recording


def test_the_reference_gap_is_derived_from_the_reference():
    assert derived_reference_gap(np.arange(0.0, 10.0, 1 / 60)) == pytest.approx((0.5, 1 / 60))
    assert derived_reference_gap(np.arange(0.0, 100.0, 2.0)) == pytest.approx((6.0, 2.0))


def sparse(stream, every):
    return cal.PoseStream(stream.stamps[::every], stream.poses[::every])


def test_a_sparse_reference_is_used_with_the_default_gap_and_the_report_says_how():
    odom, reference = biased_recording(scale=1.0, rotation_scale=1.0, heading_offset=0.0,
                                       lever_arm=(0.0, 0.0))
    keyframes = sparse(reference, 30)  # 1.5 s apart, as keyframes of a SLAM log
    result = cal.calibrate_odometry(odom, keyframes,
                                    cal.CalibrationSettings(folds=2, fit_space='noise'))
    assert 'reference_gap' not in result.dropped
    assert result.settings.max_reference_gap == pytest.approx(4.5)
    assert 'max_reference_gap: 4.5 s (derived: 3 x' in result.summary()


def test_zero_intervals_name_the_flag_and_the_data_property():
    odom, reference = biased_recording(scale=1.0, rotation_scale=1.0, heading_offset=0.0,
                                       lever_arm=(0.0, 0.0))
    settings = cal.CalibrationSettings(folds=2, max_reference_gap=0.5)
    with pytest.raises(cal.CalibrationError) as info:
        cal.calibrate_odometry(odom, sparse(reference, 30), settings)
    message = str(info.value)
    assert 'reference_gap' in message and 'raise --max-reference-gap (now 0.5 s' in message
    assert "median sample period is 1.5 s" in message
    # odometry that restarts: every step is a jump beyond the limit
    jumping = cal.PoseStream(odom.stamps, odom.poses + np.arange(len(odom))[:, None] *
                             [2.0, 0.0, 0.0])
    with pytest.raises(cal.CalibrationError, match='raise --max-odom-jump-distance'):
        cal.calibrate_odometry(jumping, reference, cal.CalibrationSettings(folds=2))
    assert math.isfinite(cal.CalibrationSettings().max_odom_jump_distance)
