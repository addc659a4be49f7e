"""The bag tools' error (stdlib only)."""

from ..errors import ToolError


class BagError(ToolError):
    """A bag that cannot be read or written, a topic it lacks, or an output path in the way."""
