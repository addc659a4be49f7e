"""
Test-wide environment: the testing kit's plugin (:mod:`motion_model_ros.testing`).

At configure time, before any test imports rclpy, the plugin keeps DDS on this machine
(``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``), claims a ``ROS_DOMAIN_ID`` no other run holds
(a lock file per id), sets ``ROS_PYTHON_CHECK_FIELDS=1`` and puts ``ROS_LOG_DIR`` in a
temporary directory; every node process started by the tests inherits that environment.
"""

import os

os.environ.setdefault('PYTHONUNBUFFERED', '1')

pytest_plugins = ['motion_model_ros.testing']
