"""
Processes for tests: any ROS command, and the motion model node, with isolated DDS.

:class:`RosProcess` runs a command (your measurement node, a launch of your stack) with the
environment of :func:`~motion_model_ros.testing.environment.isolated_environment`, its output
captured in a file for assertions. :class:`NodeProcess` builds the motion model node's command
line from parameters, parameter files, a namespace, sim time and a lifecycle state.
"""

import math
import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import tempfile
import time
from typing import Any, Callable, Dict, List, Optional, Sequence

from ..params import DEFAULT_NODE_NAME
from .environment import isolated_environment

#: The directory holding the imported ``motion_model_ros`` package: put first on the started
#: processes' ``PYTHONPATH``, so they run the same copy of the package as the test.
PACKAGE_PARENT = Path(__file__).resolve().parents[2]
#: The motion model node's default name.
NODE_NAME = DEFAULT_NODE_NAME
#: Lifecycle states a node can be asked to start in (``lifecycle_msgs/msg/State`` labels).
LIFECYCLE_STATES = ('unconfigured', 'inactive', 'active')


def _kill_and_wait(process: subprocess.Popen) -> int:
    process.kill()
    return process.wait()


_KILL: List[Callable[[subprocess.Popen], Any]] = [_kill_and_wait]


def set_kill_function(kill: Callable[[subprocess.Popen], Any]) -> None:
    """
    Set how a process that ignored SIGINT is killed (default: SIGKILL, then wait).

    A test run that also removes the Fast DDS shared memory a killed process leaves in
    /dev/shm sets its own here (the project's run does).
    """
    _KILL[0] = kill


def format_parameter(value: Any) -> str:
    """Return ``value`` as the YAML text of a ``-p name:=value`` argument."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else ('.nan' if value != value else
                                                         ('.inf' if value > 0 else '-.inf'))
    if isinstance(value, str):
        return "'" + value + "'"
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(format_parameter(item) for item in value) + ']'
    return str(value)


def ros_arguments(parameters: Optional[Dict[str, Any]] = None, *,
                  params_files: Sequence[os.PathLike] = (), namespace: Optional[str] = None,
                  node_name: Optional[str] = None, remaps: Sequence[str] = (),
                  use_sim_time: Optional[bool] = None) -> list:
    """
    Return ``--ros-args`` arguments: parameter files, then ``-p`` rules, then remaps.

    ``use_sim_time`` None leaves it to the node (and its files); a ``-p`` rule given later on
    the command line wins over a file's ``/**`` value, as in rcl.
    """
    args = ['--ros-args']
    for path in params_files:
        args += ['--params-file', str(path)]
    if use_sim_time is not None:
        args += ['-p', f'use_sim_time:={format_parameter(bool(use_sim_time))}']
    for name, value in (parameters or {}).items():
        args += ['-p', f'{name}:={format_parameter(value)}']
    if namespace:
        args += ['-r', f'__ns:={namespace}']
    if node_name:
        args += ['-r', f'__node:={node_name}']
    for remap in remaps:
        args += ['-r', remap]
    return args


class RosProcess:
    """
    A command run as a subprocess with isolated DDS; stdout and stderr captured.

    :param command: the command and its arguments.
    :param env: the base environment (default ``os.environ``); DDS isolation is applied on top.
    :param pythonpath: directories put first on ``PYTHONPATH`` (default: the one holding this
        ``motion_model_ros``; ``[]`` for none).
    :param cwd: working directory (default: the test's).
    :param log_path: where the output goes (default: a temporary file, deleted by
        :meth:`close`; :attr:`output` still answers afterwards).
    """

    def __init__(self, command: Sequence[str], *, env: Optional[Dict[str, str]] = None,
                 pythonpath: Optional[Sequence[os.PathLike]] = None,
                 cwd: Optional[os.PathLike] = None,
                 log_path: Optional[os.PathLike] = None) -> None:
        self.command = [str(part) for part in command]
        self.cwd = None if cwd is None else str(cwd)
        self.env = isolated_environment(env)
        paths = [str(PACKAGE_PARENT)] if pythonpath is None else [str(p) for p in pythonpath]
        self.env['PYTHONPATH'] = os.pathsep.join(
            paths + [p for p in [self.env.get('PYTHONPATH')] if p])
        # log lines unbuffered and without colour codes, for assertions
        self.env['RCUTILS_LOGGING_BUFFERED_STREAM'] = '0'
        self.env['RCUTILS_COLORIZED_OUTPUT'] = '0'
        self.env.setdefault('PYTHONUNBUFFERED', '1')
        self.process: Optional[subprocess.Popen] = None
        self.returncode: Optional[int] = None
        self._temporary = log_path is None
        if log_path is None:
            handle, name = tempfile.mkstemp(prefix='motion_model_process_', suffix='.log')
            os.close(handle)
            log_path = name
        self.log_path = Path(log_path)
        self._log: Optional[Any] = None
        self._final_output: Optional[str] = None

    def start(self) -> 'RosProcess':
        """Start the process (once)."""
        if self.process is not None:
            raise RuntimeError('process already started')
        self._log = open(self.log_path, 'wb')  # noqa: SIM115 - open while the process runs
        self.process = subprocess.Popen(self.command, cwd=self.cwd, env=self.env,
                                        stdin=subprocess.DEVNULL, stdout=self._log,
                                        stderr=subprocess.STDOUT)
        return self

    @property
    def pid(self) -> Optional[int]:
        """Return the process id, or None before :meth:`start`."""
        return None if self.process is None else self.process.pid

    @property
    def output(self) -> str:
        """Everything the process printed so far (stdout and stderr)."""
        if self._final_output is not None:
            return self._final_output
        if not self.log_path.exists():
            return ''
        return self.log_path.read_text(encoding='utf-8', errors='replace')

    def alive(self) -> bool:
        """Whether the process was started and has not exited."""
        return self.process is not None and self.process.poll() is None

    def count(self, pattern: str) -> int:
        """Return how many lines of the output match the regular expression ``pattern``."""
        return sum(1 for line in self.output.splitlines() if re.search(pattern, line))

    def wait_for_output(self, pattern: str, timeout: float = 10.0, count: int = 1) -> bool:
        """Wait until ``count`` lines match ``pattern``; return whether they did in time."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.count(pattern) >= count:
                return True
            if not self.alive():
                return self.count(pattern) >= count
            time.sleep(0.05)
        return False

    def stop(self, sig: int = signal.SIGINT, timeout: float = 15.0) -> int:
        """Send ``sig``, wait for the exit (kill after ``timeout`` s); return the exit code."""
        if self.process is None:
            return 0
        if self.process.poll() is None:
            self.process.send_signal(sig)
            try:
                self.process.wait(timeout)
            except subprocess.TimeoutExpired:
                _KILL[0](self.process)
        self.returncode = self.process.returncode
        return self.returncode

    def close(self) -> None:
        """Stop the process and release the log (a temporary one is deleted)."""
        self.stop()
        if self._log is not None:
            self._log.close()
            self._log = None
        if self._temporary and self._final_output is None:
            self._final_output = self.output
            self.log_path.unlink(missing_ok=True)

    def __enter__(self) -> 'RosProcess':
        """Start the process."""
        return self.start()

    def __exit__(self, *exc: Any) -> None:
        """Stop the process."""
        self.close()


class NodeProcess(RosProcess):
    """
    The motion model node as a subprocess (``python -m motion_model_ros.ros.node``).

    :param parameters: ``{name: value}`` given as ``-p name:=value`` (after the files).
    :param params_files: parameter files, in order.
    :param namespace: ``__ns`` remap, e.g. ``/robot1``.
    :param node_name: ``__node`` remap (default: the node's own name).
    :param remaps: further ``from:=to`` remaps.
    :param use_sim_time: True/False sets ``use_sim_time``; None leaves it to the files.
    :param lifecycle_state: for a lifecycle node: the state to bring it to after the start
        (``'unconfigured'``, ``'inactive'`` or ``'active'``); the node is then started with
        ``autostart:=false`` and driven with the standard ``change_state`` service by
        :meth:`start`. None (default): the node starts as it is configured to.
    :param command: the command (default the node of this package).
    :param extra_args: appended after the ``--ros-args`` arguments.

    Further keyword arguments go to :class:`RosProcess`.
    """

    def __init__(self, parameters: Optional[Dict[str, Any]] = None, *,
                 params_files: Sequence[os.PathLike] = (), namespace: Optional[str] = None,
                 node_name: Optional[str] = None, remaps: Sequence[str] = (),
                 use_sim_time: Optional[bool] = None, lifecycle_state: Optional[str] = None,
                 command: Optional[Sequence[str]] = None, extra_args: Sequence[str] = (),
                 lifecycle_timeout: float = 20.0, **kwargs: Any) -> None:
        if lifecycle_state is not None and lifecycle_state not in LIFECYCLE_STATES:
            raise ValueError(f'lifecycle_state must be one of {LIFECYCLE_STATES}, '
                             f'got {lifecycle_state!r}')
        parameters = dict(parameters or {})
        if lifecycle_state is not None:
            parameters.setdefault('autostart', False)
        self.lifecycle_state = lifecycle_state
        self.lifecycle_timeout = lifecycle_timeout
        self.namespace = (namespace or '').rstrip('/')
        self.node_name = node_name or NODE_NAME
        self.args = ros_arguments(parameters, params_files=params_files, namespace=namespace,
                                  node_name=node_name, remaps=remaps,
                                  use_sim_time=use_sim_time) + [str(a) for a in extra_args]
        base = list(command or [sys.executable, '-m', 'motion_model_ros.ros.node'])
        super().__init__(base + self.args, **kwargs)

    @property
    def node_path(self) -> str:
        """Return the node's fully qualified name, e.g. ``/robot1/motion_model``."""
        return f'{self.namespace}/{self.node_name}'

    def start(self) -> 'NodeProcess':
        """Start the node; with a ``lifecycle_state``, bring it there (or raise)."""
        super().start()
        if self.lifecycle_state is not None:
            from .client import drive_lifecycle
            try:
                drive_lifecycle(self.node_path, self.lifecycle_state, self.lifecycle_timeout)
            except BaseException:
                self.close()
                raise
        return self
