"""
The node tests' helpers: the public testing kit, :mod:`motion_model_ros.testing`.

The tests use the kit as users do, so the kit is exercised on every run; this module only
adds the repository root. (``test/conftest.py`` gives the kit this run's domain and its
shared-memory-releasing kill, ``leftovers.kill_releasing_shm``.)
"""

from pathlib import Path
import time

from motion_model_ros.testing import (  # noqa: F401
    Cloud, compose, format_parameter, NodeProcess, now_stamp, pose_error, replay_bag,
    ReplayError, RosClient, RosProcess, stamp_seconds, status_values, wait_until)

REPO = Path(__file__).resolve().parents[2]


def spin_until(executor, condition, timeout: float = 10.0) -> bool:
    """Spin ``executor`` until ``condition()`` is true or ``timeout`` seconds pass."""
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            return False
        executor.spin_once(timeout_sec=0.05)
    return True
