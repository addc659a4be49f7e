"""Fixtures of the figures' tests: a short bag with /odom."""

import math
from pathlib import Path

import pytest

from motion_model_ros import figures

from .common import write_odometry_bag


@pytest.fixture(scope='module')
def odometry_bag(tmp_path_factory) -> Path:
    """Return a short bag with /odom: the package's sample bag, or a tiny hand-made one."""
    path = tmp_path_factory.mktemp('bag') / 'sample'
    try:
        from motion_model_ros.bags.sample_bag import write_sample_bag
    except ImportError:  # the sample-bag generator is not there: drive a square by hand
        return write_odometry_bag(path, figures.path_odometry(legs=((2.0, math.pi / 2),) * 4,
                                                              step=0.05))
    write_sample_bag(path, duration=20.0)
    return path
