"""
The DDS domain of a test or benchmark run: the caller's choice, else a fresh one.

``MOTION_MODEL_TEST_DOMAIN`` chooses it: one id (``42``) or an inclusive range (``40-49``);
unset, any id in 1..100. Inside that choice the run takes an id that no other run on this
machine holds: an exclusive ``flock`` on ``<temp root>/motion_model_ros_domains/<id>.lock``,
held until the process exits, so two runs never share a domain. The shell's own
``ROS_DOMAIN_ID`` is ignored on purpose: next to a robot it is the robot's domain.
Discovery is always localhost only (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``).
"""

import fcntl
import os
import random
import tempfile
from typing import IO, Optional, Tuple

VARIABLE = 'MOTION_MODEL_TEST_DOMAIN'
DEFAULT_RANGE = (1, 100)
# Fast DDS maps domain d to UDP ports from 7400 + 250 d: 232 is the last id that fits.
MAX_DOMAIN_ID = 232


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


def claim_domain_id(spec: Optional[str] = None,
                    lock_root: Optional[str] = None) -> Tuple[int, IO[str]]:
    """
    Return a domain id from ``spec`` (default: the variable, else 1-100) and its held lock.

    Keep the returned file open for as long as the domain is in use; closing it (or the
    process ending) releases the id. RuntimeError when every id of the choice is held.
    """
    spec = os.environ.get(VARIABLE, '') if spec is None else spec
    first, last = parse_domain_range(spec) if spec.strip() else DEFAULT_RANGE
    lock_dir = os.path.join(lock_root or tempfile.gettempdir(), 'motion_model_ros_domains')
    os.makedirs(lock_dir, exist_ok=True)
    candidates = list(range(first, last + 1))
    random.SystemRandom().shuffle(candidates)
    for domain_id in candidates:
        handle = open(os.path.join(lock_dir, f'{domain_id}.lock'), 'w')
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            handle.close()
            continue
        return domain_id, handle
    chosen = f'{VARIABLE}={spec}' if spec.strip() else f'{first}-{last} (the default)'
    raise RuntimeError(f'no free ROS domain id in {chosen}: every one is held by another '
                       f'test or benchmark run on this machine (locks in {lock_dir})')


def set_local_dds_environment(domain_id: int) -> None:
    """Put this process and its children on ``domain_id``, discovery on this host only."""
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ['ROS_DOMAIN_ID'] = str(domain_id)
    os.environ.pop('ROS_STATIC_PEERS', None)
    os.environ.pop('ROS_LOCALHOST_ONLY', None)
