"""
The DDS domain of a test or benchmark run: the caller's choice, else a fresh one.

One implementation, the testing kit's (:mod:`motion_model_ros.testing.environment`), re-exported
here for the scripts and benchmarks: ``MOTION_MODEL_TEST_DOMAIN`` chooses one id (``42``) or an
inclusive range (``40-49``), unset any id in 1..100; inside that choice the run takes an id no
other run on this machine holds (an exclusive ``flock`` on
``<temp root>/motion_model_ros_domains/<id>.lock``). The shell's own ``ROS_DOMAIN_ID`` is
ignored on purpose: next to a robot it is the robot's domain. Discovery is always localhost
only (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``).
"""

import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from motion_model_ros.testing.environment import (  # noqa: E402, F401
    claim_domain_lock as claim_domain_id, DEFAULT_RANGE, MAX_DOMAIN_ID, parse_domain_range,
    set_local_dds_environment, VARIABLE)
