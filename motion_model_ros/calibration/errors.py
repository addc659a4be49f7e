"""The calibration's errors: bad data (:class:`CalibrationError`) and bad input files."""

from ..errors import ToolError


class CalibrationError(ToolError, ValueError):
    """Input data that cannot be calibrated (too few intervals, no overlap, bad streams)."""


class InputError(ToolError):
    """Bad input to the command line (file, topic, column, flag): exit status 2."""
