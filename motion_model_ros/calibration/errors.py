"""The calibration's errors: bad data (:class:`CalibrationError`) and bad input files."""


class CalibrationError(ValueError):
    """Input data that cannot be calibrated (too few intervals, no overlap, bad streams)."""


class InputError(Exception):
    """Bad input to the command line (file, topic, column, flag): exit status 2."""
