"""
Test-wide environment: DDS on localhost only, a fresh domain id per run, logs in a temp dir.

This module runs before any test imports rclpy, so every rclpy context and every node process
started by the tests (they inherit ``os.environ``) stays off the external network.
"""

import fcntl
import os
import random
import tempfile

import pytest

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.pop('ROS_STATIC_PEERS', None)
os.environ.pop('ROS_LOCALHOST_ONLY', None)
# An int assigned to a float64 field serialises as NaN unless rclpy checks field types.
os.environ['ROS_PYTHON_CHECK_FIELDS'] = '1'
os.environ['ROS_LOG_DIR'] = tempfile.mkdtemp(prefix='motion_model_ros_test_log_')
os.environ.setdefault('PYTHONUNBUFFERED', '1')


def _claim_fresh_domain_id() -> int:
    """Pick an unused ROS_DOMAIN_ID in [1, 100] and hold a lock on it for this run."""
    lock_dir = os.path.join(tempfile.gettempdir(), 'motion_model_ros_domains')
    os.makedirs(lock_dir, exist_ok=True)
    candidates = list(range(1, 101))
    random.SystemRandom().shuffle(candidates)
    for domain_id in candidates:
        handle = open(os.path.join(lock_dir, f'{domain_id}.lock'), 'w')
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            handle.close()
            continue
        globals()['_DOMAIN_LOCK'] = handle  # held until the process exits
        return domain_id
    raise RuntimeError('no free ROS_DOMAIN_ID in 1..100 for this test run')


os.environ['ROS_DOMAIN_ID'] = str(_claim_fresh_domain_id())


@pytest.fixture(scope='session')
def ros_domain_id() -> int:
    """Return the domain id this test run claimed."""
    return int(os.environ['ROS_DOMAIN_ID'])
