"""
Test-wide environment, and the check that a run leaves nothing behind.

Environment (set in ``pytest_configure``, before any test module imports rclpy, and inherited
by every process the tests start): DDS on localhost only; a ROS domain from
``MOTION_MODEL_TEST_DOMAIN`` (one id ``42`` or a range ``40-49``; unset, a fresh id in 1-100
held with a lock file for the run, see ``scripts/dds_domain.py``; the shell's ``ROS_DOMAIN_ID``
is ignored); field checks on; ROS logs and every temporary file (``TMPDIR``) in one session
directory that is removed at the end. pytest's own ``tmp_path`` folders stay where pytest
keeps and rotates them, and are kept only for failed tests (``pytest.ini``).

At the end the run fails (exit code 1, a ``leftovers`` section in the summary) when it leaves:
node logs (in the session directory or the temp root), entries named ``motion_model*`` in the
temp root, new files in the repository, processes of the run still running, or Fast DDS
shared-memory files that processes of this run held and nobody holds any more (a killed
process leaves them; ``leftovers.kill_releasing_shm`` kills and cleans up). Whatever it finds
is removed after it is reported, except entries in the temp root (they may be another run's).
Port files that processes of this run used and that nobody listens on any more are removed
with a note, not counted: Fast DDS leaves them even after clean exits.
"""

import os
from pathlib import Path
import shutil
import sys
import tempfile
import uuid

import pytest

REPO = Path(__file__).resolve().parents[1]
# the tests' shared helpers (test/helpers: ROS harness, message fuzzer, leftovers check, bag
# checks) and the scripts they use are imported by name from every test folder
sys.path[:0] = [str(REPO / 'test' / 'helpers'), str(REPO / 'scripts')]
import dds_domain  # noqa: E402
import leftovers  # noqa: E402, I100

TEMP_ROOT = Path(tempfile.gettempdir())
PREFIXES = ('motion_model',)  # the names this project's temporary files and folders start with


class _Run:
    """The state of this test run, kept between configure and the session end."""

    domain_lock = None
    session_dir: Path = Path()
    tracker: leftovers.ShmTracker
    temp_root_before: set = set()
    repo_before: set = set()
    problems: list = []
    notes: list = []


def pytest_configure(config):
    try:
        domain_id, _Run.domain_lock = dds_domain.claim_domain_id(lock_root=str(TEMP_ROOT))
    except (ValueError, RuntimeError) as error:
        raise pytest.UsageError(str(error)) from None
    dds_domain.set_local_dds_environment(domain_id)
    # An int assigned to a float64 field serialises as NaN unless rclpy checks field types.
    os.environ['ROS_PYTHON_CHECK_FIELDS'] = '1'
    os.environ.setdefault('PYTHONUNBUFFERED', '1')

    _Run.temp_root_before = set(os.listdir(TEMP_ROOT))
    _Run.repo_before = leftovers.tree_files(REPO)
    _Run.session_dir = Path(tempfile.mkdtemp(prefix='motion_model_ros_test_', dir=TEMP_ROOT))
    token = uuid.uuid4().hex
    os.environ[leftovers.SESSION_VARIABLE] = token
    os.environ['ROS_LOG_DIR'] = str(_Run.session_dir / 'ros_log')
    # pytest's tmp_path folders stay in the temp root, where pytest rotates them
    os.environ.setdefault('PYTEST_DEBUG_TEMPROOT', str(TEMP_ROOT))
    os.environ['TMPDIR'] = str(_Run.session_dir)
    tempfile.tempdir = str(_Run.session_dir)
    own_lock = Path(_Run.domain_lock.name)
    _Run.tracker = leftovers.ShmTracker(token, other_runs=lambda: leftovers.locks_held_by_others(
        own_lock.parent, own_lock)).start()


def pytest_report_header(config):
    return (f'ROS_DOMAIN_ID={os.environ["ROS_DOMAIN_ID"]} (set {dds_domain.VARIABLE} to choose), '
            f'ROS_AUTOMATIC_DISCOVERY_RANGE={os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"]}')


@pytest.fixture(scope='session')
def ros_domain_id() -> int:
    """Return the domain id this test run claimed."""
    return int(os.environ['ROS_DOMAIN_ID'])


def _check_leftovers() -> list:
    """Return what the run left behind (and remove it)."""
    problems = []
    tracker = _Run.tracker
    running = tracker.running_children()
    if running:
        problems.append(f'processes of this run still running: {sorted(running)} '
                        '(a test did not stop what it started; killed now)')
        for pid in running:
            held = leftovers.lock_files_held_by(pid)
            try:
                os.kill(pid, 9)
            except OSError:
                continue
            leftovers.release_if_orphaned(held)
    tracker.stop()
    orphans = tracker.orphans()
    if orphans:
        removed = leftovers.release_if_orphaned(orphans)
        problems.append(f'orphaned Fast DDS shared memory in {leftovers.SHM_DIR} from processes '
                        'of this run (killed without leftovers.kill_releasing_shm?): '
                        f'{sorted(removed)} (removed now)')

    ports = tracker.release_ports()
    if ports:
        _Run.notes.append(f'removed {len(ports)} Fast DDS port files in {leftovers.SHM_DIR} that '
                          'processes of this run used and nobody listens on any more (Fast DDS '
                          f'leaves them even after clean exits): {sorted(ports)}')
    logs = sorted(str(p.relative_to(_Run.session_dir)) for p in _Run.session_dir.rglob('*.log')
                  if (_Run.session_dir / 'ros_log') not in p.parents)
    if logs:
        problems.append(f'node logs left in the session temp dir (a NodeProcess not closed?): '
                        f'{logs}')
    outside = leftovers.new_entries(_Run.temp_root_before, TEMP_ROOT, PREFIXES,
                                    exclude=[_Run.session_dir, 'motion_model_ros_domains'])
    if outside:
        # Not removed: without knowing who made them, they may be another run's.
        message = f'new entries in {TEMP_ROOT}, outside the session temp dir: {outside}'
        if tracker.other_runs_seen:
            _Run.notes.append(message + ' (not counted: another test run was active on this '
                              'machine at the same time, they may be its)')
        else:
            problems.append(message)
    new_files = sorted(leftovers.tree_files(REPO) - _Run.repo_before)
    if new_files:
        problems.append(f'new files in the repository {REPO}: {new_files[:20]}'
                        + (f' and {len(new_files) - 20} more' if len(new_files) > 20 else ''))
    return problems


def pytest_sessionfinish(session, exitstatus):
    if _Run.domain_lock is None:
        return  # configure failed
    _Run.problems = _check_leftovers()
    shutil.rmtree(_Run.session_dir, ignore_errors=True)
    if _Run.problems and session.exitstatus in (pytest.ExitCode.OK,
                                                pytest.ExitCode.NO_TESTS_COLLECTED):
        session.exitstatus = pytest.ExitCode.TESTS_FAILED


def pytest_terminal_summary(terminalreporter):
    for note in _Run.notes:
        terminalreporter.write_line(f'leftovers check: {note}', yellow=True)
    if _Run.problems:
        terminalreporter.section('leftovers', sep='=', red=True, bold=True)
        for problem in _Run.problems:
            terminalreporter.write_line(f'LEFT BEHIND: {problem}', red=True)
        terminalreporter.write_line('the run fails: tests must leave nothing behind '
                                    '(test/conftest.py)', red=True)
