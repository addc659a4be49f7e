"""Streams and SE(2) interpolation of the reference."""

import numpy as np

from motion_model_ros import calibration as cal
from motion_model_ros.core.angles import wrap_angle


def test_se2_interpolation_is_exact_on_arcs_and_reports_gaps():
    t = np.linspace(0.0, 10.0, 11)
    radius, rate = 2.0, 0.3
    poses = np.column_stack([radius * np.sin(rate * t), radius * (1 - np.cos(rate * t)),
                             rate * t])
    stream = cal.PoseStream(np.delete(t, 6), np.delete(poses, 6, axis=0))
    query = np.array([-1.0, 0.5, 5.5, 6.0, 9.75, 10.0, 11.0])
    out, code = cal.interpolate_poses(stream, query, max_gap=2.5)
    expected = np.column_stack([radius * np.sin(rate * query),
                                radius * (1 - np.cos(rate * query)),
                                wrap_angle(rate * query)])
    assert list(code) == [1, 0, 0, 0, 0, 0, 1]
    np.testing.assert_allclose(out[code == 0], expected[code == 0], atol=1e-12)
    _, code = cal.interpolate_poses(stream, query, max_gap=1.5)
    assert list(code) == [1, 0, 2, 2, 0, 0, 1]
