"""
The command-line convention of every tool: one-line errors, exit codes, Ctrl-C and SIGTERM.

Each console tool's ``main`` parses its arguments and hands its work to :func:`run_tool`:

====  ======================================================================================
code  meaning
====  ======================================================================================
0     success
1     internal error (a bug): one line on stderr; ``<PROG>_DEBUG=1`` (e.g.
      ``MOTION_MODEL_OFFLINE_DEBUG=1``) re-raises it with its traceback
2     the user's mistake (bad argument, parameter, file or bag: a :class:`ToolError`), one
      line ``PROG: error: ...`` on stderr; argparse's usage errors have this code too
130   interrupted by Ctrl-C (SIGINT) or SIGTERM, one line on stderr; partial output removed
      (or, for a recording, closed and kept)
====  ======================================================================================

The node (``motion_model_node``) is a ROS node, not a tool: it exits 0 on Ctrl-C or SIGTERM,
however many arrive (:class:`StopSignals`), and 1 when its start-up parameters are invalid
under ``autostart`` (logged as a fatal error by its logger).
"""

import argparse
import os
import signal
import sys
import threading
from typing import Any, Callable, Dict, List, Optional, Sequence

from .errors import one_line, ToolError

__all__ = ['EXIT_INTERNAL', 'EXIT_INTERRUPTED', 'EXIT_OK', 'EXIT_USAGE', 'StopSignals',
           'ToolError', 'install_signal_handlers', 'one_line', 'run_tool']

EXIT_OK = 0
EXIT_INTERNAL = 1
EXIT_USAGE = 2
EXIT_INTERRUPTED = 130


def install_signal_handlers() -> Dict[int, Any]:
    """
    Make SIGINT and SIGTERM raise KeyboardInterrupt (main thread only).

    SIGINT is set explicitly because a shell starts background jobs with SIGINT ignored, and
    ``kill -INT`` must still stop a tool cleanly. Returns the previous handlers.
    """
    if threading.current_thread() is not threading.main_thread():
        return {}

    def handler(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    return {sig: signal.signal(sig, handler) for sig in (signal.SIGINT, signal.SIGTERM)}


def positive_integer(text: str) -> int:
    """Return ``text`` as an integer >= 1 (an argparse ``type``: a usage error otherwise)."""
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f'must be an integer >= 1, got {text!r}')
    return value


def asks_for_help(argv: Sequence[str]) -> bool:
    """
    Whether a ROS node's command line (``sys.argv``: the program first) asks for ``--help``.

    Only the arguments before ``--ros-args`` count: after it they are ROS's.
    """
    arguments = list(argv[1:])
    if '--ros-args' in arguments:
        arguments = arguments[:arguments.index('--ros-args')]
    return '-h' in arguments or '--help' in arguments


#: The modules of the 'calibration' extra (setup.py) that the calibration imports.
CALIBRATION_MODULES = ('scipy', 'yaml')


def calibrate_main(argv: Optional[Sequence[str]] = None) -> int:
    """
    Run ``motion_model_calibrate`` (:mod:`motion_model_ros.calibration.cli`).

    The calibration needs its extra (scipy, PyYAML): without it, one line that names the
    install command, exit code 2, instead of an import traceback.
    """
    try:
        from .calibration.cli import main
    except ModuleNotFoundError as error:
        if error.name not in CALIBRATION_MODULES:
            raise
        print(f"motion_model_calibrate: error: the calibration needs {error.name}, which is not "
              f"installed: install the package with its 'calibration' extra "
              f"(pip install '.[calibration]' in the clone)", file=sys.stderr)
        return EXIT_USAGE
    return main(argv)


def debug_variable(prog: str) -> str:
    """Return the environment variable that makes ``prog`` re-raise internal errors."""
    return prog.upper().replace('-', '_') + '_DEBUG'


def run_tool(prog: str, body: Callable[[], int], interrupted: str = 'interrupted',
             debug: Optional[str] = None) -> int:
    """
    Run a tool's ``body`` and turn its failures into the exit codes above.

    :param prog: the tool's name, the first word of every line it prints.
    :param body: the tool's work; returns its exit code (it may print its own lines).
    :param interrupted: the line printed after Ctrl-C or SIGTERM (after ``prog: ``).
    :param debug: the variable that re-raises internal errors (default from ``prog``).
    """
    previous = install_signal_handlers()
    try:
        return body()
    except ToolError as exc:
        print(f'{prog}: error: {one_line(exc)}', file=sys.stderr, flush=True)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print(f'{prog}: {interrupted}', file=sys.stderr, flush=True)
        return EXIT_INTERRUPTED
    except Exception as exc:  # noqa: B902 - a bug: still one line unless debugging
        variable = debug or debug_variable(prog)
        if os.environ.get(variable):
            raise
        print(f'{prog}: internal error: {type(exc).__name__}: {one_line(exc)} (set '
              f'{variable}=1 for a traceback)', file=sys.stderr, flush=True)
        return EXIT_INTERNAL
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


class StopSignals:
    """
    SIGINT and SIGTERM request a clean stop, however often they come, and never raise.

    The node's convention (not a tool's: those raise KeyboardInterrupt, see
    :func:`install_signal_handlers`). Installed before ``rclpy.init``: rclpy's own handlers
    (which shut the context down, ending the spin) call these after theirs; once the spin
    ended, both signals are ignored. So Ctrl-C in a terminal plus the SIGINT that
    ``ros2 launch`` forwards, or a signal during start-up or shutdown, end the process with
    exit code 0 and no traceback.
    """

    def __init__(self) -> None:
        self.received: List[int] = []
        for signum in (signal.SIGINT, signal.SIGTERM):
            signal.signal(signum, self._on_signal)

    def _on_signal(self, signum: int, frame: Any) -> None:
        self.received.append(signum)

    def ignore_further(self) -> None:
        """Ignore both signals from now on."""
        # SIG_IGN, not a Python handler: finalisation resets those to the default, under
        # which a late signal still kills the process (exit code -2)
        for signum in (signal.SIGINT, signal.SIGTERM):
            signal.signal(signum, signal.SIG_IGN)

    @property
    def requested(self) -> bool:
        """Get whether a stop was requested."""
        return bool(self.received)
