"""Transitional alias of :mod:`motion_model_ros.core.velocity_model` (until every caller moved)."""

import importlib
import sys

sys.modules[__name__] = importlib.import_module('motion_model_ros.core.velocity_model')
