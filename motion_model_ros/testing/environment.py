"""
DDS isolation for tests: localhost discovery and a domain id no other test run holds.

A test that starts nodes must not talk to the robots on the network, nor to another test run
on the same machine (two CI jobs, two developers). So every process the kit starts, and the
kit's own client in the test process, runs with ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``
and a ``ROS_DOMAIN_ID`` claimed for this test process: an exclusive ``flock`` on
``<tmp>/motion_model_ros_domains/<id>.lock``, held until the process exits, so two runs never
share a domain (the lock goes away with the process, even after a crash).

This is the environment of the *processes*, not the node's configuration: parameters, remaps
and parameter files are passed as given. The node itself never sets any of these variables.
"""

import fcntl
import os
from pathlib import Path
import random
import tempfile
from typing import Dict, IO, Mapping, Optional

#: Domain ids the kit claims from (the Fast DDS default port mapping allows 0..232; the
#: upper range is left to manual runs).
DOMAIN_IDS = range(1, 101)
#: Variables that widen discovery beyond this machine; removed from the kit's processes.
WIDENING_VARIABLES = ('ROS_STATIC_PEERS', 'ROS_LOCALHOST_ONLY')

_claimed: Dict[str, object] = {}  # 'id' -> int, 'handle' -> the open lock file


def lock_directory() -> Path:
    """Return the directory of the domain lock files (shared by every run on this machine)."""
    return Path(tempfile.gettempdir()) / 'motion_model_ros_domains'


def claim_domain_id(candidates=DOMAIN_IDS) -> int:
    """
    Return this process's ROS domain id, claiming a free one on the first call.

    The claim is an exclusive non-blocking ``flock`` on the id's lock file, kept open for the
    life of the process; ids are tried in random order so concurrent runs rarely race.

    :raises RuntimeError: every candidate id is held by another process.
    """
    if 'id' in _claimed:
        return int(_claimed['id'])
    directory = lock_directory()
    directory.mkdir(parents=True, exist_ok=True)
    order = list(candidates)
    random.SystemRandom().shuffle(order)
    for domain_id in order:
        handle: IO = open(directory / f'{domain_id}.lock', 'w')
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            handle.close()
            continue
        _claimed['id'] = domain_id
        _claimed['handle'] = handle  # held until the process exits
        return domain_id
    raise RuntimeError(f'no free ROS_DOMAIN_ID in {candidates.start}..{candidates.stop - 1} '
                       f'(lock files in {directory})')


def isolated_environment(base: Optional[Mapping[str, str]] = None) -> Dict[str, str]:
    """
    Return a copy of ``base`` (default ``os.environ``) with DDS kept on this machine.

    ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, ``ROS_DOMAIN_ID`` = :func:`claim_domain_id`,
    no static peers; everything else as in ``base``.
    """
    env = dict(os.environ if base is None else base)
    for name in WIDENING_VARIABLES:
        env.pop(name, None)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['ROS_DOMAIN_ID'] = str(claim_domain_id())
    return env


def isolate_this_process(log_dir: Optional[os.PathLike] = None) -> int:
    """
    Apply :func:`isolated_environment` to ``os.environ`` (for rclpy contexts of this process).

    rclpy reads the discovery range from the environment when a context is initialised, so
    call this before the first ``rclpy.init`` (the pytest plugin does, at configure time).
    Also sets ``ROS_PYTHON_CHECK_FIELDS=1`` (an int in a float64 field is then an error
    instead of a NaN on the wire) and, if given, ``ROS_LOG_DIR``. Returns the domain id.
    """
    os.environ.update(isolated_environment())
    for name in WIDENING_VARIABLES:
        os.environ.pop(name, None)
    os.environ['ROS_PYTHON_CHECK_FIELDS'] = '1'
    if log_dir is not None:
        os.environ['ROS_LOG_DIR'] = str(log_dir)
    return int(os.environ['ROS_DOMAIN_ID'])


def is_isolated(env: Optional[Mapping[str, str]] = None) -> bool:
    """Whether ``env`` (default ``os.environ``) is localhost-only on this process's domain."""
    env = os.environ if env is None else env
    return (env.get('ROS_AUTOMATIC_DISCOVERY_RANGE') == 'LOCALHOST'
            and 'id' in _claimed and env.get('ROS_DOMAIN_ID') == str(_claimed['id'])
            and not any(name in env for name in WIDENING_VARIABLES))
