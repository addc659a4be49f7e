"""
What a test run may leave behind, and the cleanup of DDS shared memory after a killed process.

Fast DDS keeps its shared-memory transport in /dev/shm: per participant a segment
``fastrtps_<id>`` and port files ``fastrtps_port<n>`` (with ``sem.fastrtps_port<n>_mutex``),
each with a lock file ``<name>_el`` (or ``_sl``) that the owning process holds with ``flock``
while it is alive. A clean exit removes them; a process killed by SIGKILL (or SIGTERM without a
handler) leaves them behind, and a lock file that nobody holds marks them as orphaned (the rule
of ``fastdds shm clean``). Unlike that tool this module only ever removes files that a process
of this test run held: the tracker reads /proc/locks while the run goes on and remembers the
lock files of the pytest process and of every process carrying the run's token in its
environment (children inherit it).

No rclpy here: ``conftest.py`` imports this before anything touches DDS.
"""

import fcntl
import os
from pathlib import Path
import signal
import subprocess
import threading
from typing import Callable, Dict, Iterable, List, Optional, Set, Tuple

SHM_DIR = Path('/dev/shm')
SESSION_VARIABLE = 'MOTION_MODEL_TEST_SESSION'
LOCK_SUFFIXES = ('_el', '_sl')  # exclusive and shared lock files of Fast DDS

LockFile = Tuple[str, int]  # (path, inode)


def _shm_device() -> Optional[Tuple[int, int]]:
    try:
        device = os.stat(SHM_DIR).st_dev
    except OSError:
        return None
    return os.major(device), os.minor(device)


def _flock_holders() -> List[Tuple[int, int]]:
    """Return ``(pid, inode)`` of every flock held on a file in /dev/shm (from /proc/locks)."""
    device = _shm_device()
    if device is None:
        return []
    try:
        lines = Path('/proc/locks').read_text().splitlines()
    except OSError:
        return []
    held = []
    for line in lines:
        # "1: FLOCK  ADVISORY  WRITE 11420 00:1c:2249 0 EOF"; waiters have "->" after the index
        fields = line.split()
        if len(fields) < 6 or fields[1] != 'FLOCK':
            continue
        major, minor, inode = fields[5].split(':')
        if (int(major, 16), int(minor, 16)) == device:
            held.append((int(fields[4]), int(inode)))
    return held


def _lock_files_by_inode() -> Dict[int, str]:
    try:
        entries = list(os.scandir(SHM_DIR))
    except OSError:
        return {}
    return {entry.inode(): entry.path for entry in entries if entry.name.endswith(LOCK_SUFFIXES)}


def lock_files_held_by(pid: int) -> List[LockFile]:
    """Return the Fast DDS lock files in /dev/shm that process ``pid`` holds now."""
    inodes = {inode for holder, inode in _flock_holders() if holder == pid}
    names = _lock_files_by_inode() if inodes else {}
    return [(names[inode], inode) for inode in inodes if inode in names]


def _mapped_ports(pid: int) -> Dict[str, int]:
    """Return the Fast DDS port files that process ``pid`` has mapped, with their inodes."""
    try:
        maps = Path(f'/proc/{pid}/maps').read_text()
    except OSError:
        return {}
    ports = {}
    for line in maps.splitlines():
        fields = line.split()
        if len(fields) >= 6 and fields[5].startswith(str(SHM_DIR / 'fastrtps_port')):
            if not fields[5].endswith(LOCK_SUFFIXES):
                ports[fields[5]] = int(fields[4])
    return ports


def _companions(lock_path: str) -> List[str]:
    base = lock_path[:-len('_el')]
    directory, name = os.path.split(base)
    return [base, os.path.join(directory, f'sem.{name}_mutex')]


def release_if_orphaned(lock_files: Iterable[LockFile]) -> List[str]:
    """
    Remove the files of each lock file that nobody holds any more; return what was removed.

    A lock file replaced since (another inode) or held by a live process is left alone. The
    removal happens while this function holds the lock, so no process can take the files over
    half-deleted.
    """
    removed = []
    for path, inode in lock_files:
        try:
            handle = open(path, 'rb')
        except OSError:
            continue  # gone: its owner cleaned up
        with handle:
            if os.fstat(handle.fileno()).st_ino != inode:
                continue
            try:
                fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                continue  # held: the owner (or a new user of the port) is alive
            for name in _companions(path) + [path]:
                try:
                    os.unlink(name)
                except FileNotFoundError:
                    continue
                removed.append(os.path.basename(name))
    return removed


def kill_releasing_shm(process: subprocess.Popen, timeout: float = 10.0) -> int:
    """SIGKILL ``process`` (if running), wait, remove the DDS files it leaves; return its code."""
    if process.poll() is None:
        held = lock_files_held_by(process.pid)
        process.send_signal(signal.SIGKILL)
        process.wait(timeout)
        release_if_orphaned(held)
    return process.wait(timeout)


class ShmTracker:
    """
    Remember the DDS lock files held by the processes of this test run.

    A background thread reads /proc/locks every ``interval`` seconds; a process is this run's
    when it is the pytest process or has ``SESSION_VARIABLE=<token>`` in its environment.
    """

    def __init__(self, token: str, interval: float = 0.1,
                 other_runs: Optional[Callable[[], bool]] = None) -> None:
        self._other_runs = other_runs
        self.other_runs_seen = False  # another test run was active at some poll
        self._polls = 0
        self._marker = f'{SESSION_VARIABLE}={token}'.encode()
        self._interval = interval
        self._ours: Dict[str, int] = {}  # lock file path -> inode
        self._ports: Dict[str, int] = {}  # port file mapped by a process of the run -> inode
        self._pids: Dict[int, bool] = {}  # pids seen in the last poll -> belongs to the run
        self._mutex = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name='shm-tracker', daemon=True)

    def start(self) -> 'ShmTracker':
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(5.0)
        self.poll()

    def _run(self) -> None:
        while not self._stop.wait(self._interval):
            self.poll()
            self._polls += 1
            if self._other_runs is not None and self._polls % 20 == 1:
                self.other_runs_seen = self.other_runs_seen or self._other_runs()

    def _is_ours(self, pid: int) -> bool:
        if pid == os.getpid():
            return True
        try:
            environ = Path(f'/proc/{pid}/environ').read_bytes()
        except OSError:
            return False
        return self._marker in environ.split(b'\0')

    def poll(self) -> None:
        """Record the lock files that processes of this run hold now."""
        holders = _flock_holders()
        with self._mutex:
            # a pid is classified once while it keeps holding locks; a reused pid starts afresh
            pids = {pid: self._pids[pid] if pid in self._pids else self._is_ours(pid)
                    for pid in {pid for pid, _ in holders}}
            self._pids = pids
            inodes = {inode for pid, inode in holders if pids[pid]}
            if self._polls % 5 == 0:
                for pid in [pid for pid, ours in pids.items() if ours]:
                    self._ports.update(_mapped_ports(pid))
            if inodes - set(self._ours.values()):
                names = _lock_files_by_inode()
                for inode in inodes:
                    if inode in names:
                        self._ours[names[inode]] = inode
                        self._remember_port(names[inode])

    def _remember_port(self, lock_path: str) -> None:
        """
        Record the port file of a port's lock file that a process of this run holds.

        Its listener's clean exit removes the lock file but may leave the port file (see
        :meth:`release_ports`), and a process that lives less than the maps' polling interval
        is never seen mapping it: the lock, polled every time, names the port too.
        """
        name = os.path.basename(lock_path)
        if not (name.startswith('fastrtps_port') and name.endswith(LOCK_SUFFIXES[0])):
            return  # a reader's shared lock (_sl) names a port that others listen on
        port = lock_path[:-len(LOCK_SUFFIXES[0])]
        try:
            self._ports[port] = os.stat(port).st_ino  # the newest: a port may be re-created
        except OSError:
            return

    def orphans(self) -> List[LockFile]:
        """Return the recorded lock files that still exist and that nobody holds."""
        with self._mutex:
            recorded = list(self._ours.items())
        orphaned = []
        for path, inode in recorded:
            try:
                with open(path, 'rb') as handle:
                    if os.fstat(handle.fileno()).st_ino != inode:
                        continue
                    fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                continue  # gone, replaced or held
            orphaned.append((path, inode))
        return orphaned

    def release_ports(self) -> List[str]:
        """
        Remove the port files that processes of this run mapped and that nobody listens on.

        Fast DDS leaves such files even after clean exits (a port whose listener has gone
        while a writer still had it open keeps its segment and mutex, without a lock file).
        Left alone: a port whose lock file is held again (a live listener), whose readers'
        shared lock is held, that was re-created since, or that any process still maps (a
        listener between opening the port and locking it, a writer of another run).
        """
        with self._mutex:
            ports = list(self._ports.items())
            self._ports.clear()
        removed = []
        for path, inode in ports:
            try:
                if os.stat(path).st_ino != inode:
                    continue
            except OSError:
                continue
            if _held(path + LOCK_SUFFIXES[1]):
                continue  # readers of a shared (multicast) port are alive
            lock_path = path + LOCK_SUFFIXES[0]
            had_lock = os.path.exists(lock_path)
            # take the lock first, so that no new listener adopts the port while it goes
            with open(lock_path, 'ab') as handle:
                try:
                    fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
                except OSError:
                    continue
                if (not os.path.exists(path) or os.stat(path).st_ino != inode
                        or _mapped_by_anyone(path, inode)):
                    # gone, re-created, or open in a process (a listener between opening the
                    # port and locking it, a writer of any run): not ours to remove
                    if not had_lock:
                        os.unlink(lock_path)
                    continue
                for name in _companions(lock_path) + [lock_path]:
                    try:
                        os.unlink(name)
                    except FileNotFoundError:
                        continue
                    if name != lock_path or had_lock:
                        removed.append(os.path.basename(name))
        return removed

    def running_children(self) -> Set[int]:
        """Return the pids of live processes of this run other than the pytest process."""
        pids = set()
        for entry in os.scandir('/proc'):
            if not entry.name.isdigit() or int(entry.name) == os.getpid():
                continue
            if self._is_ours(int(entry.name)):
                pids.add(int(entry.name))
        return pids


def _held(lock_path: str) -> bool:
    """Return whether a process holds a lock on ``lock_path`` (False if it does not exist)."""
    try:
        with open(lock_path, 'rb') as handle:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except FileNotFoundError:
        return False
    except OSError:
        return True
    return False


def _mapped_by_anyone(path: str, inode: int) -> bool:
    """Return whether any process on this machine has the file ``path`` (``inode``) mapped."""
    for entry in os.scandir('/proc'):
        if not entry.name.isdigit():
            continue
        try:
            maps = Path(f'/proc/{entry.name}/maps').read_text()
        except OSError:
            continue
        for line in maps.splitlines():
            fields = line.split()
            if len(fields) >= 6 and fields[5] == path and int(fields[4]) == inode:
                return True
    return False


def locks_held_by_others(lock_dir: Path, own: Optional[Path]) -> bool:
    """Return whether a process other than this one holds one of the lock files in ``lock_dir``."""
    try:
        names = os.listdir(lock_dir)
    except OSError:
        return False
    for name in names:
        path = lock_dir / name
        if own is not None and path == own:
            continue
        try:
            with open(path, 'rb') as handle:
                fcntl.flock(handle, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except OSError:
            return True
    return False


def new_entries(before: Set[str], directory: Path, prefixes: Tuple[str, ...],
                exclude: Iterable[Path]) -> List[str]:
    """Return the entries of ``directory`` named ``prefixes*`` that are not in ``before``."""
    excluded = {Path(p).name for p in exclude}
    try:
        names = os.listdir(directory)
    except OSError:
        return []
    return sorted(name for name in names if name.startswith(prefixes)
                  and name not in before and name not in excluded)


def tree_files(root: Path) -> Set[str]:
    """Return the files under ``root``, relative, skipping .git, caches and virtual envs."""
    files = set()
    for directory, subdirs, names in os.walk(root):
        if 'pyvenv.cfg' in names and directory != str(root):
            subdirs[:] = []
            continue
        subdirs[:] = [d for d in subdirs if d not in ('.git', '__pycache__', '.pytest_cache')
                      and not d.endswith('.egg-info')]
        for name in names:
            files.add(os.path.relpath(os.path.join(directory, name), root))
    return files
