"""
The run's hygiene machinery: domain choice, and the DDS shared memory a killed process leaves.

A real rclpy process is killed with SIGKILL: its Fast DDS files stay in /dev/shm with nobody
holding their locks (what the session-end check reports), ``release_if_orphaned`` removes
exactly those, ``kill_releasing_shm`` leaves none, and a live process's files are never
touched.
"""

import os
from pathlib import Path
import subprocess
import sys
import time

import dds_domain
import leftovers
import pytest

PARTICIPANT = r'''
import time
import rclpy
rclpy.init()
node = rclpy.create_node('leftovers_probe')
print('up', flush=True)
time.sleep(60)
'''


def test_domain_choice_parses_one_id_or_a_range():
    assert dds_domain.parse_domain_range('42') == (42, 42)
    assert dds_domain.parse_domain_range(' 40-49 ') == (40, 49)
    for bad in ('x', '49-40', '233', '-3', '1-2-3', ''):
        with pytest.raises(ValueError, match=dds_domain.VARIABLE):
            dds_domain.parse_domain_range(bad)


def test_a_pinned_domain_is_held_until_released(tmp_path):
    domain_id, lock = dds_domain.claim_domain_id('42', lock_root=str(tmp_path))
    assert domain_id == 42
    with pytest.raises(RuntimeError, match='no free ROS domain id in MOTION_MODEL_TEST_DOMAIN=42'):
        dds_domain.claim_domain_id('42', lock_root=str(tmp_path))
    assert dds_domain.claim_domain_id('42-43', lock_root=str(tmp_path))[0] == 43
    lock.close()
    assert dds_domain.claim_domain_id('42', lock_root=str(tmp_path))[0] == 42


def test_the_run_is_on_its_domain_on_localhost(ros_domain_id):
    assert os.environ['ROS_DOMAIN_ID'] == str(ros_domain_id)
    assert os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    spec = os.environ.get(dds_domain.VARIABLE, '').strip()
    first, last = dds_domain.parse_domain_range(spec) if spec else dds_domain.DEFAULT_RANGE
    assert first <= ros_domain_id <= last


def _participant():
    process = subprocess.Popen([sys.executable, '-c', PARTICIPANT], stdout=subprocess.PIPE,
                               stdin=subprocess.DEVNULL, text=True)
    assert process.stdout.readline().strip() == 'up'
    deadline = time.monotonic() + 10.0
    while not leftovers.lock_files_held_by(process.pid):
        assert time.monotonic() < deadline, 'no Fast DDS lock files held'
        time.sleep(0.05)
    time.sleep(0.5)  # discovery opens the ports shortly after the participant
    return process, leftovers.lock_files_held_by(process.pid)


def _files(held):
    return {name for path, _ in held for name in leftovers._companions(path) + [path]
            if os.path.exists(name)}


@pytest.mark.ros
def test_sigkill_leaves_shared_memory_that_release_removes():
    process, held = _participant()
    names = _files(held)
    assert any(Path(p).name.startswith('fastrtps_') for p in names), names
    alive = leftovers.release_if_orphaned(held)
    assert alive == [] and _files(held) == names  # a live owner: nothing touched
    process.kill()  # the cause: no goodbye, Fast DDS cannot clean up
    process.wait(10)
    assert _files(held) == names  # left behind, locks free: what the session check reports
    removed = leftovers.release_if_orphaned(held)
    segments = {Path(p).name for p in names if not Path(p).name.startswith(('fastrtps_port',
                                                                            'sem.'))}
    assert segments and segments <= set(removed)  # a segment is never reused by anyone
    _assert_gone_or_taken_over(held)


def _assert_gone_or_taken_over(held):
    # a port file may be taken over by a new participant (any process on this machine) in
    # the moment between the kill and the release: then its lock is held again
    for path, _ in held:
        if os.path.exists(path):
            assert not leftovers.release_if_orphaned([(path, os.stat(path).st_ino)]), path


@pytest.mark.ros
def test_kill_releasing_shm_leaves_nothing():
    process, held = _participant()
    assert _files(held)
    assert leftovers.kill_releasing_shm(process) == -9
    _assert_gone_or_taken_over(held)


LISTENER = r'''
import fcntl, mmap, os, sys
port = sys.argv[1]
mutex = os.path.join(os.path.dirname(port), 'sem.' + os.path.basename(port) + '_mutex')
for name in (port, mutex):
    with open(name, 'xb') as created:  # never over a real file
        created.write(bytes(4096))
lock = open(port + '_el', 'xb')
fcntl.flock(lock, fcntl.LOCK_EX)
segment = open(port, 'r+b')
mapped = mmap.mmap(segment.fileno(), 4096) if sys.argv[2] == 'map' else None
print('up', flush=True)
sys.stdin.readline()  # then leave as Fast DDS's listener does: the lock file goes,
os.unlink(port + '_el')  # the port and its mutex stay
lock.close()
print('unlocked', flush=True)
sys.stdin.read()  # a process that maps the port keeps it until it exits
'''


@pytest.mark.parametrize('mapped', [False, True])
def test_a_port_whose_listener_exits_cleanly_is_released_without_its_maps(mapped):
    """A port seen only through its lock is removed at the end; one still mapped is not."""
    token = f'leftovers-test-{os.getpid()}'
    name = f'fastrtps_port{100000 + os.getpid()}'  # above any UDP port: no Fast DDS port
    port, mutex = str(leftovers.SHM_DIR / name), str(leftovers.SHM_DIR / f'sem.{name}_mutex')
    tracker = leftovers.ShmTracker(token)
    tracker._polls = 1  # a poll that does not read the processes' maps (every fifth does)
    env = dict(os.environ, **{leftovers.SESSION_VARIABLE: token})
    listener = subprocess.Popen([sys.executable, '-c', LISTENER, port,
                                 'map' if mapped else 'none'], env=env, text=True,
                                stdin=subprocess.PIPE, stdout=subprocess.PIPE)
    try:
        assert listener.stdout.readline().strip() == 'up'
        tracker.poll()
        listener.stdin.write('\n')
        listener.stdin.flush()
        assert listener.stdout.readline().strip() == 'unlocked'
        if not mapped:
            listener.stdin.close()
            assert listener.wait(10) == 0
        assert os.path.exists(port) and os.path.exists(mutex)  # what Fast DDS leaves
        assert not os.path.exists(port + '_el')
        removed = tracker.release_ports()
        if mapped:  # still open in a process: left alone, and no lock file left behind
            assert removed == [] and os.path.exists(port) and os.path.exists(mutex)
            assert not os.path.exists(port + '_el')
        else:
            assert sorted(removed) == sorted([name, f'sem.{name}_mutex'])
            assert not os.path.exists(port) and not os.path.exists(mutex)
    finally:
        if listener.poll() is None:
            listener.kill()
            listener.wait(10)
        listener.stdout.close()
        if listener.stdin and not listener.stdin.closed:
            listener.stdin.close()
        for path in (port, mutex, port + '_el'):
            if os.path.exists(path):
                os.unlink(path)
