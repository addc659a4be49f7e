"""The figures' errors: one base class, so that the command answers each with one line."""


class FiguresError(Exception):
    """A user-facing error of the figures command (bad input, missing dependency)."""


class BagError(FiguresError, ValueError):
    """The bag cannot be read or holds no usable odometry."""


class MissingMatplotlib(FiguresError, ImportError):
    """matplotlib is not installed; the message says how to install it."""
