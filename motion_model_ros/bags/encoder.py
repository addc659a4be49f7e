"""
The offline mode's published messages: encoded inline, or on a thread beside the engine.

What the node publishes for a cloud is :func:`~motion_model_ros.ros.handling.encode_cloud`
(the thinned ``PoseArray``) and :func:`~motion_model_ros.ros.handling.encode_estimate` (the
mean and covariance of every particle). At 10^5 particles and 1000 published poses that is
about a third of the time of a motion update on one CPU, spent between two updates while the
engine waits. :class:`CloudEncoder` with ``on_thread`` copies the cloud (one ``memcpy``, which
releases the GIL) and encodes the copy on a thread of its own while the engine goes on with
the next messages and the next update, so two CPUs are busy where one was.

The bytes are the same either way: the same two functions on the same poses (the estimate's
sums are per block and reduced in block order, bit for bit for every visit:
:data:`~motion_model_ros.core.particles.BlockMap`; the copy is summed on the encoder's
thread alone). At most one copy is in flight: a publish waits for the one before it, so the
memory grows by one cloud (24 bytes a particle), and the outputs come out in publish order.
"""

from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor
import copy
from dataclasses import dataclass
import time
from typing import Any, Deque, Iterator, List, Optional, Tuple, Union

import numpy as np

from ..core.particles import ParticleSet
from ..ros.handling import encode_cloud, encode_estimate
from ..ros.messages import NS, Stamp


@dataclass
class CloudOutput:
    """One published cloud: header stamp, serialised PoseArray and PoseWithCovarianceStamped."""

    stamp: Stamp
    cloud: Optional[bytes]
    estimate: Optional[bytes]

    @property
    def stamp_ns(self) -> int:
        """Return the stamp in ns (the record timestamp of both messages)."""
        return self.stamp[0] * NS + self.stamp[1]


@dataclass
class Encoded:
    """A :class:`CloudOutput`, the errors of the messages left out, the seconds it took."""

    output: CloudOutput
    errors: List[str]
    seconds: float


class _Frozen:
    """What the encoders read of the engine (its cloud, config and estimate), at one publish."""

    def __init__(self, particles: ParticleSet, config: Any) -> None:
        self.particles = particles
        self.config = config

    def estimate(self) -> Tuple[np.ndarray, np.ndarray]:
        """Return the mean and covariance as the engine's ``estimate`` (the same bits)."""
        mean = self.particles.mean()
        return mean, self.particles.covariance(mean)


def _encode(engine: Any, frame_id: str, max_poses: int, stamp: Stamp) -> Encoded:
    tic = time.perf_counter()
    cloud = estimate = None
    errors = []
    try:
        cloud = encode_cloud(engine, frame_id, max_poses, stamp)
    except ValueError as error:  # as the node: never a NaN cloud
        errors.append(str(error))
    try:
        estimate = encode_estimate(engine, frame_id, stamp)
    except ValueError as error:
        errors.append(str(error))
    return Encoded(CloudOutput(stamp, cloud, estimate), errors, time.perf_counter() - tic)


class CloudEncoder:
    """
    Encode each published cloud, inline or on a thread of its own (module docstring).

    :param frame_id: the messages' frame.
    :param max_poses: ``max_published_poses`` (0: every particle).
    :param on_thread: encode a copy of the cloud on the encoder's thread.
    """

    def __init__(self, frame_id: str, max_poses: int, on_thread: bool) -> None:
        self.frame_id = frame_id
        self.max_poses = max_poses
        self.on_thread = on_thread
        self._pending: Deque[Union[Encoded, 'Future[Encoded]']] = deque()
        self._executor: Optional[ThreadPoolExecutor] = None
        self._in_flight: Optional['Future[Encoded]'] = None
        self._buffer: Optional[np.ndarray] = None

    def submit(self, engine: Any, stamp: Stamp) -> None:
        """Encode the engine's cloud as it is now (a ``MotionPredictor``), stamped ``stamp``."""
        if not self.on_thread:
            self._pending.append(_encode(engine, self.frame_id, self.max_poses, stamp))
            return
        if self._in_flight is not None:
            self._in_flight.exception()  # waits; its copy is the buffer this one takes
        poses = engine.particles.poses
        if self._buffer is None or self._buffer.shape != poses.shape:
            self._buffer = np.empty_like(poses)
        np.copyto(self._buffer, poses)
        frozen = copy.copy(engine.particles)  # not ParticleSet(): its wrap could move bits
        frozen.poses = self._buffer
        if self._executor is None:
            self._executor = ThreadPoolExecutor(max_workers=1,
                                                thread_name_prefix='offline-encoder')
        self._in_flight = self._executor.submit(_encode, _Frozen(frozen, engine.config),
                                                self.frame_id, self.max_poses, stamp)
        self._pending.append(self._in_flight)

    def done(self, wait: bool = False) -> Iterator[Encoded]:
        """
        Yield the encoded clouds in publish order, as far as they are done (``wait``: all).

        An encoder's exception other than the messages' ``ValueError`` is raised here.
        """
        while self._pending:
            head = self._pending[0]
            if isinstance(head, Future) and not wait and not head.done():
                return
            self._pending.popleft()
            yield head.result() if isinstance(head, Future) else head

    def close(self) -> None:
        """Join the encoder's thread (what was not yielded is dropped); idempotent."""
        if self._executor is not None:
            self._executor.shutdown(wait=True)
            self._executor = None
        self._pending.clear()
        self._in_flight = None
