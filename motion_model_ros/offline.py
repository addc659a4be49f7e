"""Transitional alias of :mod:`motion_model_ros.bags.offline` (until every caller moved)."""

from .bags.offline import *  # noqa: F401,F403
from .bags.offline import main  # noqa: F401
from .errors import ToolError as OfflineError  # noqa: F401
from .params import (DEFAULT_NODE_NAME, parameters_from_sources, parse_parameter_rule,  # noqa
                     read_parameter_file, resolve_parameters, scalar_value)
from .ros.handling import (clock_reading, encode_cloud, encode_estimate,  # noqa: F401
                           MessageHandler, REDRAWS)
from .ros.interface import CLOUD, POSE_ESTIMATE

CLOUD_DEPTH = CLOUD.depth
ESTIMATE_DEPTH = POSE_ESTIMATE.depth

if __name__ == '__main__':
    import sys
    sys.exit(main())
