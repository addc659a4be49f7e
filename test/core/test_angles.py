"""Core angle helpers: wrap_angle into [-pi, pi) (also at the float edges), quaternion yaw."""

import math

import numpy as np
import pytest

from motion_model_ros.core.angles import quaternion_from_yaw, wrap_angle, yaw_from_quaternion


def test_wrap_known_values():
    assert wrap_angle(0.0) == 0.0
    assert wrap_angle(math.pi) == -math.pi  # [-pi, pi): +pi maps to -pi
    assert wrap_angle(-math.pi) == -math.pi
    assert wrap_angle(3.5) == pytest.approx(3.5 - 2.0 * math.pi, abs=1e-15)
    assert wrap_angle(-3.5) == pytest.approx(2.0 * math.pi - 3.5, abs=1e-15)
    assert wrap_angle(7.0 * math.pi / 2.0) == pytest.approx(-math.pi / 2.0, abs=1e-14)
    assert isinstance(wrap_angle(1.0), float)


def test_wrap_range_and_equivalence_on_many_angles():
    angles = np.random.default_rng(0).uniform(-50.0, 50.0, 100_000)
    wrapped = wrap_angle(angles)
    assert np.all(wrapped >= -math.pi) and np.all(wrapped < math.pi)
    # same angle: the difference is a multiple of 2 pi (to rounding of |angle| <= 50)
    turns = (angles - wrapped) / (2.0 * math.pi)
    np.testing.assert_allclose(turns, np.round(turns), atol=1e-13)


def test_wrap_range_at_float_neighbours_of_odd_multiples_of_pi():
    """Every float next to +-pi, +-3pi, ... wraps into [-pi, pi), never onto +pi."""
    centres = np.array([k * math.pi for k in range(-9, 10, 2)])
    angles = np.concatenate([centres, np.nextafter(centres, -np.inf),
                             np.nextafter(centres, np.inf)])
    wrapped = wrap_angle(angles)
    bad = (wrapped < -math.pi) | (wrapped >= math.pi)
    assert not np.any(bad), list(zip(angles[bad].tolist(), wrapped[bad].tolist()))


def test_wrap_in_place_equals_allocating():
    angles = np.linspace(-20.0, 20.0, 1001)
    expected = wrap_angle(angles)
    buffer = angles.copy()
    result = wrap_angle(buffer, out=buffer)
    assert result is buffer
    np.testing.assert_array_equal(buffer, expected)


@pytest.mark.parametrize('yaw', [0.0, 0.3, -2.0, 3.0, -math.pi, math.pi / 2.0])
def test_quaternion_round_trip(yaw):
    x, y, z, w = quaternion_from_yaw(yaw)
    assert x == 0.0 and y == 0.0 and z * z + w * w == pytest.approx(1.0, abs=1e-15)
    assert wrap_angle(yaw_from_quaternion(x, y, z, w) - yaw) == pytest.approx(0.0, abs=1e-14)
    # non-normalised quaternions give the same yaw
    assert yaw_from_quaternion(3 * x, 3 * y, 3 * z, 3 * w) == pytest.approx(
        yaw_from_quaternion(x, y, z, w), abs=1e-14)


def test_zero_or_nonfinite_quaternion_rejected():
    for quaternion in ((0.0, 0.0, 0.0, 0.0), (0.0, 0.0, math.nan, 1.0),
                       (0.0, 0.0, 0.0, math.inf)):
        with pytest.raises(ValueError):
            yaw_from_quaternion(*quaternion)
