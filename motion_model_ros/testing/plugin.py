"""
The kit's pytest fixtures and hooks; enable: ``pytest_plugins = ['motion_model_ros.testing']``.

At configure time the test process is isolated (:func:`.environment.isolate_this_process`:
localhost discovery, a claimed domain id, ``ROS_LOG_DIR`` in a temporary directory removed at
the end), so every rclpy context of the run and every process started from it stays on this
machine and off other runs' domains. The fixtures start processes and clients and stop them at
teardown, printing the tail of each process's output (pytest shows it when a test fails).
"""

import itertools
import os
from pathlib import Path
import shutil
import tempfile
from typing import Any, Callable, Iterator, List, Sequence

import pytest

from .environment import claim_domain_id, is_isolated, isolate_this_process

#: Lines of a process's output printed at teardown.
OUTPUT_TAIL_LINES = 40

_log_dirs: List[str] = []


def pytest_configure(config: Any) -> None:
    """Isolate this test process's DDS before any test runs (and before rclpy.init)."""
    config.addinivalue_line('markers', 'ros: needs rclpy and DDS on localhost')
    if is_isolated():
        return  # a conftest did it with the kit's claim (as this project's own)
    log_dir = tempfile.mkdtemp(prefix='motion_model_ros_test_log_')
    _log_dirs.append(log_dir)
    isolate_this_process(log_dir)


def pytest_unconfigure(config: Any) -> None:
    """Remove the run's ROS log directory."""
    while _log_dirs:
        shutil.rmtree(_log_dirs.pop(), ignore_errors=True)


def pytest_report_header(config: Any) -> str:
    """Say which domain the run uses."""
    return (f"motion_model_ros.testing: ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID')}, "
            f"ROS_AUTOMATIC_DISCOVERY_RANGE={os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE')}")


@pytest.fixture(scope='session')
def ros_domain_id() -> int:
    """Return the ROS domain id this test run claimed."""
    return claim_domain_id()


def _print_tail(name: str, process: Any) -> None:
    lines = process.output.splitlines()[-OUTPUT_TAIL_LINES:]
    print(f'--- {name} (exit {process.returncode}), last {len(lines)} lines ---')
    print('\n'.join(lines))


@pytest.fixture
def ros_process(tmp_path: Path) -> Iterator[Callable[..., Any]]:
    """
    Return ``start(command, **kwargs) -> RosProcess``: any command, started with isolated DDS.

    Keyword arguments go to :class:`~motion_model_ros.testing.RosProcess`; the output is
    logged under ``tmp_path``. Every process is stopped (SIGINT, then killed) at teardown.
    """
    from .processes import RosProcess
    started: List[Any] = []
    counter = itertools.count()

    def start(command: Sequence[str], **kwargs: Any) -> Any:
        kwargs.setdefault('log_path', tmp_path / f'process_{next(counter)}.log')
        process = RosProcess(command, **kwargs)
        started.append(process)
        return process.start()

    yield start
    for process in started:
        process.close()
        _print_tail(' '.join(process.command[:3]), process)


@pytest.fixture
def motion_model_node(tmp_path: Path) -> Iterator[Callable[..., Any]]:
    """
    Return ``start(parameters=None, **kwargs) -> NodeProcess``: the motion model node.

    Keyword arguments go to :class:`~motion_model_ros.testing.NodeProcess`:
    ``params_files``, ``namespace``, ``use_sim_time``, ``lifecycle_state``, ``remaps`` ...
    Parameters are passed exactly as given (nothing is added). Stopped at teardown.
    """
    from .processes import NodeProcess
    started: List[Any] = []
    counter = itertools.count()

    def start(parameters: Any = None, **kwargs: Any) -> Any:
        kwargs.setdefault('log_path', tmp_path / f'motion_model_node_{next(counter)}.log')
        node = NodeProcess(parameters, **kwargs)
        started.append(node)
        return node.start()

    yield start
    for node in started:
        node.close()
        _print_tail(node.node_path, node)


@pytest.fixture
def ros_client() -> Iterator[Callable[..., Any]]:
    """
    Return ``connect(namespace='', **kwargs) -> RosClient``: a client of the node under test.

    Keyword arguments go to :class:`~motion_model_ros.testing.RosClient`. Closed at teardown.
    """
    from .client import RosClient
    clients: List[Any] = []

    def connect(namespace: str = '', **kwargs: Any) -> Any:
        client = RosClient(namespace, **kwargs)
        clients.append(client)
        return client

    yield connect
    for client in clients:
        client.close()


@pytest.fixture(scope='session')
def sample_bag(tmp_path_factory: Any) -> Path:
    """
    Return the package's sample bag (53 s loop, ``/odom``, ``/cmd_vel``, ``/ground_truth``).

    Written once per test run (seed 0, sqlite3) into a temporary directory.
    """
    from ..bags.sample_bag import write_sample_bag
    return write_sample_bag(tmp_path_factory.mktemp('sample_bag') / 'sample', seed=0).path
