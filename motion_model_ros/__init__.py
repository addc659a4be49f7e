"""
motion_model_ros: the motion models of Probabilistic Robotics, chapter 5, for ROS 2.

Layers, each importing only those before it: ``core`` (the book, numpy only; which table lives
where: :mod:`motion_model_ros.core`), ``engine`` (the predictor, its configuration and update
gates), ``params`` (the node's parameters and parameter files), ``ros`` (the node, its message
handling and encoding), ``bags`` (bag tools: play, record, offline, sample bag), ``calibration``
and ``figures``; ``cli`` is the command-line convention of every tool. The names below are the
core's public API.
"""

from .core import *  # noqa: F401,F403,RUF100 - the core's public API is the package's
from .core import __all__  # noqa: F401
