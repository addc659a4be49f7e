"""
Writing a new bag: the one writer of every tool, complete or not at all under its name.

A bag is written under a hidden temporary name next to its destination
(``.NAME.partial-PID/NAME_0/``) and moved to ``NAME`` only once closed, so an interrupted or
failed write never leaves something at ``NAME`` that looks like a bag. The complete bag has
rosbag2's layout: ``NAME/metadata.yaml`` and ``NAME/NAME_0.db3`` (or ``.mcap``), the names
``ros2 bag record`` gives, which rosbags names after the directory it writes into; metadata and
storage name the same file. :class:`ThreadedBagWriter` writes from a thread of its own (storage
I/O overlaps the caller's work; an sqlite3 connection must stay in the thread that opened it).
"""

import contextlib
from dataclasses import dataclass, field
import os
from pathlib import Path
import queue
import shutil
import threading
from typing import Any, List, Optional, Sequence, Tuple, Union

from rosbags.rosbag2 import StoragePlugin

from ..errors import one_line
from .errors import BagError

PathLike = Union[str, 'os.PathLike[str]']


#: The storages a bag can be written in: rosbags' ``StoragePlugin`` names, in lower case.
STORAGES: Tuple[str, ...] = tuple(plugin.name.lower() for plugin in StoragePlugin)


def storage_plugin(storage: str) -> StoragePlugin:
    """
    Return rosbags' ``StoragePlugin`` named ``storage`` (``'sqlite3'`` or ``'mcap'``).

    :raises StorageError: an unknown storage (a ``ValueError``).
    """
    try:
        return StoragePlugin[storage.upper()]
    except (KeyError, AttributeError):
        raise StorageError(f'unknown storage {storage!r} (use {" or ".join(STORAGES)})') from None


class BagExistsError(BagError, FileExistsError):
    """The output bag exists and may not be replaced."""


class StorageError(BagError, ValueError):
    """A storage name rosbags does not know."""


def check_new_bag(out: PathLike, *, overwrite: bool = False, inputs: Sequence[PathLike] = (),
                  hint: str = ' (use --overwrite)') -> None:
    """
    Fail unless ``out`` can become a new bag.

    :param overwrite: an existing bag may be replaced (once the new one is complete); the tool
        has an ``--overwrite`` option.
    :param inputs: bags being read, which ``out`` must not be or lie inside.
    :param hint: added to the message that ``out`` exists (empty for a tool without
        ``--overwrite``).
    :raises BagExistsError: ``out`` exists and ``overwrite`` is false, or it is no rosbag2
        directory (never replaced).
    :raises BagError: ``out`` is an input or inside one. A missing parent directory is no error:
        the writer creates it, as rosbag2 does.
    """
    target = Path(out)
    for bag in map(Path, inputs):
        if target.exists() and bag.exists() and target.resolve() == bag.resolve():
            raise BagError(f'output bag {str(target)!r} is the input bag')
        if bag.exists() and bag.resolve() in target.resolve().parents:
            raise BagError(f'output bag {str(target)!r} is inside the input bag')
    if target.exists() or target.is_symlink():
        if not overwrite:
            raise BagExistsError(f'output bag {str(target)!r} already exists{hint}')
        if not target.is_dir() or target.is_symlink():
            raise BagExistsError(f'{str(target)!r} exists and is not a directory; not '
                                 'replacing it')
        if any(target.iterdir()) and not (target / 'metadata.yaml').exists():
            raise BagExistsError(f'{str(target)!r} exists and is not a rosbag2 directory; '
                                 'not replacing it')
    if target.parent.exists() and not target.parent.is_dir():
        raise BagError(f'parent of output bag {str(target)!r} is not a directory')


@dataclass(frozen=True)
class TopicSpec:
    """One topic of a new bag: name, message type, and the offered QoS to record for it."""

    topic: str
    msgtype: str
    offered_qos: List[Any] = field(default_factory=list)


class BagWriter:
    """
    A new bag at ``out``, written under a hidden temporary name and moved there by :meth:`close`.

    Use it from one thread (or as a context manager: an exception aborts the bag).

    :param out: the bag directory to create.
    :param topics: its topics; a type the Jazzy typestore does not know is stored by name only.
    :param storage: ``'sqlite3'`` or ``'mcap'``.
    :param overwrite: replace an existing bag at ``out`` (only once the new one is complete).
    :raises BagError: ``out`` cannot become a bag (:func:`check_new_bag`) or cannot be created.
    """

    def __init__(self, out: PathLike, topics: Sequence[TopicSpec], storage: str = 'sqlite3',
                 overwrite: bool = False, hint: str = ' (use --overwrite)') -> None:
        from rosbags.rosbag2 import Writer
        from rosbags.typesys import get_typestore, Stores
        plugin = storage_plugin(storage)
        self.out = Path(out)
        check_new_bag(self.out, overwrite=overwrite, hint=hint)
        self.overwrite = overwrite
        self.storage = storage
        self.partial = self.out.parent / f'.{self.out.name}.partial-{os.getpid()}'
        shutil.rmtree(self.partial, ignore_errors=True)
        self.written = 0
        self._writer: Any = None
        try:
            self.partial.parent.mkdir(parents=True, exist_ok=True)
            self.partial.mkdir()
            store = get_typestore(Stores.ROS2_JAZZY)
            writer = Writer(self.partial / f'{self.out.name}_0', version=Writer.VERSION_LATEST,
                            storage_plugin=plugin)
            self._writer = writer
            writer.open()
            self.connections: List[Any] = []
            for spec in topics:
                if spec.msgtype in store.fielddefs:
                    conn = writer.add_connection(spec.topic, spec.msgtype, typestore=store,
                                                 offered_qos_profiles=spec.offered_qos)
                else:  # no definition at hand: store the type name only
                    conn = writer.add_connection(spec.topic, spec.msgtype, msgdef='',
                                                 rihs01='RIHS01_' + '0' * 64,
                                                 offered_qos_profiles=spec.offered_qos)
                self.connections.append(conn)
        except Exception as exc:  # noqa: B902 - rosbags or OS errors
            self.abort()
            raise BagError(f'cannot create bag {str(self.out)!r}: {one_line(exc)}') from None

    def write(self, topic: int, timestamp: int, data: bytes) -> None:
        """Write serialised ``data`` on ``topics[topic]`` at ``timestamp`` (ns)."""
        self._writer.write(self.connections[topic], timestamp, data)
        self.written += 1

    def close(self) -> Path:
        """
        Finish the bag and move it to ``out`` (replacing an old bag with ``overwrite``).

        :raises BagError: closing or moving failed (nothing is left behind then).
        """
        writer, self._writer = self._writer, None
        try:
            writer.close()
        except Exception as exc:  # noqa: B902 - storage errors of any kind
            shutil.rmtree(self.partial, ignore_errors=True)
            raise BagError(f'writing bag {str(self.out)!r} failed: {one_line(exc)}') from None
        old = None
        try:
            if self.out.exists() or self.out.is_symlink():
                if not self.overwrite:
                    raise BagError(f'output bag {str(self.out)!r} appeared meanwhile')
                old = self.out.parent / f'.{self.out.name}.old-{os.getpid()}'
                os.rename(self.out, old)
            os.rename(self.partial / f'{self.out.name}_0', self.out)
        except OSError as exc:
            if old is not None and not self.out.exists():
                os.rename(old, self.out)
            shutil.rmtree(self.partial, ignore_errors=True)
            raise BagError(f'cannot move the bag to {str(self.out)!r}: {exc}') from None
        except BagError:
            shutil.rmtree(self.partial, ignore_errors=True)
            raise
        shutil.rmtree(self.partial, ignore_errors=True)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
        return self.out

    def abort(self) -> None:
        """Stop writing and delete the partial bag (nothing appears at ``out``)."""
        writer, self._writer = self._writer, None
        if writer is not None:
            with contextlib.suppress(Exception):  # already broken: the directory goes anyway
                writer.abort()
        shutil.rmtree(self.partial, ignore_errors=True)

    def __enter__(self) -> 'BagWriter':
        """Return the writer."""
        return self

    def __exit__(self, kind: Any, value: Any, traceback: Any) -> None:
        """Close the bag, or abort it after an exception."""
        if kind is None:
            self.close()
        else:
            self.abort()


#: What the writer thread's queue carries: a message, or None (close) or 'abort'.
_Item = Union[Tuple[int, int, bytes], None, str]


class ThreadedBagWriter:
    """
    A :class:`BagWriter` driven by a thread of its own, fed through a queue.

    :param queue_depth: messages queued at most (0: unbounded); ``write`` blocks when full.
    Other parameters as :class:`BagWriter`.
    :raises BagError: as :class:`BagWriter`.
    """

    def __init__(self, out: PathLike, topics: Sequence[TopicSpec], storage: str = 'sqlite3',
                 overwrite: bool = False, queue_depth: int = 0,
                 hint: str = ' (use --overwrite)') -> None:
        storage_plugin(storage)
        check_new_bag(out, overwrite=overwrite, hint=hint)
        self.out = Path(out)
        self._args = (out, list(topics), storage, overwrite, hint)
        self._queue: 'queue.Queue[_Item]' = queue.Queue(queue_depth)
        self._error: Optional[BaseException] = None
        self._ready = threading.Event()
        self._bag: Optional[BagWriter] = None
        self._thread = threading.Thread(target=self._run, name='bag-writer', daemon=True)
        self._thread.start()
        self._ready.wait()
        if self._error is not None:
            self._thread.join()
            error = self._error
            raise error if isinstance(error, BagError) else BagError(one_line(error))

    @property
    def written(self) -> int:
        """Messages written so far."""
        return self._bag.written if self._bag is not None else 0

    def _run(self) -> None:
        try:
            bag = self._bag = BagWriter(*self._args)
        except BaseException as exc:  # noqa: B902 - reported by __init__
            self._error = exc
            self._ready.set()
            return
        self._ready.set()
        item: _Item = None
        try:
            while True:
                item = self._queue.get()
                if item is None or isinstance(item, str):
                    break
                bag.write(*item)
        except BaseException as exc:  # noqa: B902 - reported by write() or close()
            self._error = exc
            bag.abort()
            while item is not None and not isinstance(item, str):
                item = self._queue.get()  # a producer blocked on put() wakes up
            return
        if item is None:
            try:
                bag.close()
            except BaseException as exc:  # noqa: B902 - reported by close()
                self._error = exc
        else:
            bag.abort()

    def _check(self) -> None:
        if self._error is not None:
            raise BagError(f'writing bag {str(self.out)!r} failed: {one_line(self._error)}')

    def write(self, topic: int, timestamp: int, data: bytes) -> None:
        """Queue serialised ``data`` on ``topics[topic]`` at ``timestamp`` (ns)."""
        self._check()
        self._queue.put((topic, timestamp, data))

    def close(self) -> Path:
        """Write out the queue, finish the bag and move it to ``out``."""
        self._queue.put(None)
        self._thread.join()
        error = self._error
        if error is not None:
            raise error if isinstance(error, BagError) else BagError(
                f'writing bag {str(self.out)!r} failed: {one_line(error)}')
        return self.out

    def abort(self) -> None:
        """Stop writing and delete the partial bag."""
        if self._thread.is_alive():
            self._queue.put('abort')
            self._thread.join()
        if self._bag is not None:
            self._bag.abort()
