"""Transitional alias of :mod:`motion_model_ros.bags.replay` (until every caller moved)."""

from .bags.open import open_bag  # noqa: F401
from .bags.play import *  # noqa: F401,F403
from .bags.qos import *  # noqa: F401,F403
from .bags.record import *  # noqa: F401,F403
from .bags.replay import *  # noqa: F401,F403
from .bags.replay import main, run  # noqa: F401
from .errors import ToolError as ReplayError  # noqa: F401
from .ros.interface import absolute_topic  # noqa: F401

if __name__ == '__main__':
    import sys
    sys.exit(main())
