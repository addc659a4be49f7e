"""Transitional alias of :mod:`motion_model_ros.ros.node` (until every caller moved)."""

import importlib
import sys

if __name__ == '__main__':
    sys.exit(importlib.import_module('motion_model_ros.ros.node').main())
sys.modules[__name__] = importlib.import_module('motion_model_ros.ros.node')
