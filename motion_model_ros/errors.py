"""The base of every user-facing error of the package's tools (stdlib only)."""


class ToolError(Exception):
    """A user's mistake (bad argument, parameter, file or bag): one line, exit code 2."""


def one_line(exc: BaseException) -> str:
    """Return an exception's message on one line (its type name if it has none)."""
    text = ' '.join(str(exc).split())
    return text or type(exc).__name__
