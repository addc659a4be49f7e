"""Systematic errors: time offset, scales, heading offset and lever arm are found, or not."""

import numpy as np

from motion_model_ros import calibration as cal

from .synthetic import biased_recording, wiggly_odometry, Z4


def test_time_offset_is_estimated():
    stamps, poses = wiggly_odometry()
    reference = cal.PoseStream(stamps + 0.12, poses)  # the reference is stamped 0.12 s late
    delta = cal.se2_relative(poses[:-1], poses[1:])
    rate = np.diff(stamps)
    velocity = np.column_stack([delta[:, 0] / rate, delta[:, 2] / rate])
    tau, correlation = cal.estimate_time_offset(0.5 * (stamps[1:] + stamps[:-1]), velocity,
                                                reference)
    assert abs(tau - 0.12) < 0.005 and correlation > 0.9


def test_injected_scale_heading_offset_and_lever_arm_are_detected_and_estimated():
    odom, reference = biased_recording()
    result = cal.calibrate_odometry(odom, reference, cal.CalibrationSettings(folds=2))
    found = result.systematic
    for estimate, truth in ((found.translation_scale, 0.03), (found.rotation_scale, -0.02),
                            (found.heading_offset, 0.04), (found.lever_arm_x, 0.05),
                            (found.lever_arm_y, -0.02)):
        assert estimate.significant
        assert abs(estimate.value - truth) < Z4 * estimate.stderr, (estimate, truth)
    assert found.lever_arm_significant
    # the reference artefacts were corrected before the fit; nothing significant is left
    assert {'heading_offset', 'lever_arm_x', 'lever_arm_y'} <= set(result.corrections)
    after = result.systematic_after
    assert not after.heading_offset.significant and not after.lever_arm_significant
    report = result.summary()
    assert 'SIGNIFICANT' in report and 'lever arm' in report


def test_clean_recording_reports_no_systematic_error():
    odom, reference = biased_recording(scale=1.0, rotation_scale=1.0, heading_offset=0.0,
                                       lever_arm=(0.0, 0.0))
    result = cal.calibrate_odometry(odom, reference, cal.CalibrationSettings(folds=2))
    found = result.systematic
    assert not any(e.significant for e in (found.translation_scale, found.rotation_scale,
                                           found.heading_offset))
    assert not found.lever_arm_significant
    assert set(result.corrections) == {'time_offset'}
