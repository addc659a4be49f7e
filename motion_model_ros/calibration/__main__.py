"""``python -m motion_model_ros.calibration``: the ``motion_model_calibrate`` command."""

import sys

from .cli import main

sys.exit(main())
