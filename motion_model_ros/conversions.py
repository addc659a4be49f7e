"""Transitional alias: :mod:`motion_model_ros.ros.messages` and :mod:`motion_model_ros.params`."""

from .params import *  # noqa: F401,F403
from .params import _DEFAULT  # noqa: F401
from .ros.messages import *  # noqa: F401,F403
from .ros.messages import _yaw  # noqa: F401
