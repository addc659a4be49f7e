"""Transitional alias of :mod:`motion_model_ros.engine` (until every caller moved)."""

from .engine import *  # noqa: F401,F403
from .engine.predictor import *  # noqa: F401,F403
