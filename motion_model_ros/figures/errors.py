"""The figures' errors: one base class, so that the command answers each with one line."""

from ..bags.errors import BagError as _BagToolError
from ..errors import ToolError


class FiguresError(ToolError):
    """A user-facing error of the figures command (bad input, missing dependency)."""


class BagError(FiguresError, _BagToolError, ValueError):
    """The bag cannot be read or holds no usable odometry or clouds."""


class MissingMatplotlib(FiguresError, ImportError):
    """matplotlib is not installed; the message says how to install it."""
