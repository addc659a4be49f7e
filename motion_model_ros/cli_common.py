"""
What the bag tools' command lines share: one-line errors, clean Ctrl-C, opening a bag.

``motion_model_replay`` and ``motion_model_offline`` both answer a user's mistake with one
line on stderr and exit code 2, an interrupt with exit code 130, and a bug with one line
(and a traceback only when asked for).
"""

import os
from pathlib import Path
import signal
import sys
import threading
from typing import Callable, Dict, Type


class ToolError(Exception):
    """A user-facing error of a command-line tool: one line on stderr, exit code 2."""


def one_line(exc: BaseException) -> str:
    """Return an exception's message on one line (its type name if it has none)."""
    text = ' '.join(str(exc).split())
    return text or type(exc).__name__


def open_bag(path: os.PathLike, error: Type[Exception] = ToolError):
    """
    Open a rosbag2 directory (or a single .db3/.mcap file) for reading with rosbags.

    :raises error: the path does not exist, is not a bag, or the bag is corrupt.
    """
    from rosbags.rosbag2 import Reader
    path = Path(path)
    if not path.exists():
        raise error(f'bag {str(path)!r} does not exist')
    if path.is_dir() and not (path / 'metadata.yaml').exists():
        raise error(f'{str(path)!r} is not a rosbag2 directory (no metadata.yaml)')
    try:
        reader = Reader(path)
        reader.open()
    except Exception as exc:  # noqa: B902 - rosbags, apsw, mcap and OS errors alike
        raise error(f'cannot read bag {str(path)!r}: {one_line(exc)}') from None
    return reader


def install_signal_handlers() -> Dict[int, object]:
    """
    Make SIGINT and SIGTERM raise KeyboardInterrupt (main thread only).

    SIGINT is set explicitly because a shell starts background jobs with SIGINT ignored, and
    ``kill -INT`` must still stop a tool cleanly. Returns the previous handlers.
    """
    if threading.current_thread() is not threading.main_thread():
        return {}

    def handler(signum, frame):
        raise KeyboardInterrupt

    return {sig: signal.signal(sig, handler) for sig in (signal.SIGINT, signal.SIGTERM)}


def run_tool(prog: str, body: Callable[[], int], debug_variable: str,
             interrupted: str = 'interrupted') -> int:
    """
    Run a tool's ``body`` and turn its failures into exit codes.

    :return: ``body()``'s code; 2 after a :class:`ToolError`, 130 after Ctrl-C or SIGTERM, 1
        after any other exception (one line, or re-raised when ``debug_variable`` is set).
    """
    previous = install_signal_handlers()
    try:
        return body()
    except ToolError as exc:
        print(f'{prog}: error: {exc}', file=sys.stderr, flush=True)
        return 2
    except KeyboardInterrupt:
        print(f'{prog}: {interrupted}', file=sys.stderr, flush=True)
        return 130
    except Exception as exc:  # noqa: B902 - a bug: still one line unless debugging
        if os.environ.get(debug_variable):
            raise
        print(f'{prog}: internal error: {type(exc).__name__}: {one_line(exc)} (set '
              f'{debug_variable}=1 for a traceback)', file=sys.stderr, flush=True)
        return 1
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
