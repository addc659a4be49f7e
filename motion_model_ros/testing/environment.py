"""
DDS isolation for tests: localhost discovery and a domain id no other test run holds.

A test that starts nodes must not talk to the robots on the network, nor to another test run
on the same machine (two CI jobs, two developers). So every process the kit starts, and the
kit's own client in the test process, runs with ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``
and a ``ROS_DOMAIN_ID`` claimed for this test process.

``MOTION_MODEL_TEST_DOMAIN`` chooses the domain: one id (``42``) or an inclusive range
(``40-49``); unset, any id in 1..100. Inside that choice the process takes an id that no other
process on this machine holds: an exclusive ``flock`` on
``<temp root>/motion_model_ros_domains/<id>.lock``, held until the process exits (the lock
goes away with the process, even after a crash). The shell's own ``ROS_DOMAIN_ID`` is ignored
on purpose: next to a robot it is the robot's domain.

This is the environment of the *processes*, not the nodes' configuration: parameters, remaps
and parameter files are passed as given. The node itself never sets any of these variables.
The project's own test run, scripts and benchmarks claim their domain here too
(``scripts/dds_domain.py`` re-exports this module's functions).
"""

import fcntl
import os
import random
import tempfile
from typing import Dict, IO, Mapping, Optional, Tuple

#: The variable that chooses the domain id or range.
VARIABLE = 'MOTION_MODEL_TEST_DOMAIN'
#: Ids taken when the variable is unset (the upper ids are left to manual runs).
DEFAULT_RANGE = (1, 100)
#: Fast DDS maps domain d to UDP ports from 7400 + 250 d: 232 is the last id that fits.
MAX_DOMAIN_ID = 232
#: Variables that widen discovery beyond this machine; removed from the kit's processes.
WIDENING_VARIABLES = ('ROS_STATIC_PEERS', 'ROS_LOCALHOST_ONLY')

_claimed: Dict[str, object] = {}  # 'id' -> int, 'handle' -> the open lock file


def parse_domain_range(text: str) -> Tuple[int, int]:
    """Return ``(first, last)`` of ``'42'`` or ``'40-49'``; ValueError with the reason."""
    parts = text.strip().split('-')
    try:
        if len(parts) not in (1, 2) or not all(part.strip().isdigit() for part in parts):
            raise ValueError
        first, last = int(parts[0]), int(parts[-1])
    except ValueError:
        raise ValueError(f'{VARIABLE}={text!r}: expected one domain id (42) or a range '
                         f'(40-49)') from None
    if not 0 <= first <= last <= MAX_DOMAIN_ID:
        raise ValueError(f'{VARIABLE}={text!r}: domain ids are 0 to {MAX_DOMAIN_ID}, '
                         'first <= last')
    return first, last


def lock_directory(lock_root: Optional[str] = None) -> str:
    """Return the directory of the domain lock files (shared by every run on this machine)."""
    return os.path.join(lock_root or tempfile.gettempdir(), 'motion_model_ros_domains')


def claim_domain_lock(spec: Optional[str] = None,
                      lock_root: Optional[str] = None) -> Tuple[int, IO[str]]:
    """
    Return a domain id from ``spec`` (default: the variable, else 1-100) and its held lock.

    Keep the returned file open for as long as the domain is in use; closing it (or the
    process ending) releases the id. Ids are tried in random order, so concurrent runs rarely
    race. RuntimeError when every id of the choice is held.
    """
    spec = os.environ.get(VARIABLE, '') if spec is None else spec
    first, last = parse_domain_range(spec) if spec.strip() else DEFAULT_RANGE
    directory = lock_directory(lock_root)
    os.makedirs(directory, exist_ok=True)
    candidates = list(range(first, last + 1))
    random.SystemRandom().shuffle(candidates)
    for domain_id in candidates:
        # kept open while the domain is in use: the flock is the claim
        handle = open(os.path.join(directory, f'{domain_id}.lock'), 'w')  # noqa: SIM115
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            handle.close()
            continue
        return domain_id, handle
    chosen = f'{VARIABLE}={spec}' if spec.strip() else f'{first}-{last} (the default)'
    raise RuntimeError(f'no free ROS domain id in {chosen}: every one is held by another '
                       f'test or benchmark run on this machine (locks in {directory})')


def claim_domain_id(spec: Optional[str] = None, lock_root: Optional[str] = None) -> int:
    """
    Return this process's ROS domain id, claiming one on the first call (see the module).

    Later calls return the same id (their arguments are ignored); the lock is held for the
    life of the process (:func:`domain_lock`).
    """
    if 'id' not in _claimed:
        domain_id, handle = claim_domain_lock(spec, lock_root)
        _claimed['id'], _claimed['handle'] = domain_id, handle
    return int(_claimed['id'])  # type: ignore[call-overload]


def domain_lock() -> Optional[IO[str]]:
    """Return the open lock file of this process's domain, or None before the claim."""
    return _claimed.get('handle')  # type: ignore[return-value]


def set_local_dds_environment(domain_id: int) -> None:
    """Put this process and its children on ``domain_id``, discovery on this host only."""
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ['ROS_DOMAIN_ID'] = str(domain_id)
    for name in WIDENING_VARIABLES:
        os.environ.pop(name, None)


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
    Put this process on its claimed domain, localhost only (for its rclpy contexts).

    rclpy reads the discovery range from the environment when a context is initialised, so
    call this before the first ``rclpy.init`` (the pytest plugin does, at configure time).
    Also sets ``ROS_PYTHON_CHECK_FIELDS=1`` (an int in a float64 field is then an error
    instead of a NaN on the wire) and, if given, ``ROS_LOG_DIR``. Returns the domain id.
    """
    domain_id = claim_domain_id()
    set_local_dds_environment(domain_id)
    os.environ['ROS_PYTHON_CHECK_FIELDS'] = '1'
    if log_dir is not None:
        os.environ['ROS_LOG_DIR'] = str(log_dir)
    return domain_id


def is_isolated(env: Optional[Mapping[str, str]] = None) -> bool:
    """Whether ``env`` (default ``os.environ``) is localhost-only on this process's domain."""
    env = os.environ if env is None else env
    return (env.get('ROS_AUTOMATIC_DISCOVERY_RANGE') == 'LOCALHOST'
            and 'id' in _claimed and env.get('ROS_DOMAIN_ID') == str(_claimed['id'])
            and not any(name in env for name in WIDENING_VARIABLES))
