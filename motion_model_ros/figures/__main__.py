"""``python -m motion_model_ros.figures``: the ``motion_model_figures`` command."""

import sys

from .cli import main

sys.exit(main())
