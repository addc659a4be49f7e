"""
Drawing the next motion update's random numbers while the robot drives (numpy only).

This is the one explanation of the noise prefetch; the engine and the node point here.

The random numbers are the floor of a sampler's cost (three normals per particle, about 11 ns
each on one core). Between two updates a node sits idle for tens of milliseconds, and numpy's
generators release the GIL, so :class:`NoisePrefetcher` draws the next update's noise on a
worker thread after each update: the next update then only does the arithmetic.

When to start: :meth:`NoisePrefetcher.start` begins at once. A node instead calls
:meth:`~NoisePrefetcher.request` after each sampler call and
:meth:`~NoisePrefetcher.start_requested` once the cloud is published: on a machine with few
cores the worker would otherwise compete with encoding and sending the cloud (and with its
subscribers) and lengthen the odometry-to-cloud latency. A request that is never started, or
that a newer one replaces (several sampler calls in one update), costs nothing: its call draws
inline, and no random number was drawn for it.

Small clouds draw on the caller's thread: below :data:`MIN_PREFETCH_COUNT` particles the
worker's wake-up, hand-over and the GIL passed back and forth cost more CPU (and as much
latency) as the draw they would save (``benchmarks/bench_node_path.py``, small clouds), so no
thread is started. A caller that has published its cloud may still draw the requested noise
ahead, on its own thread (``start_requested(inline=True)``, from :data:`MIN_INLINE_COUNT` on):
the same draw and about the same CPU, but once the cloud is out instead of before the next
one, so off the odometry-to-cloud latency. Without that call the sampler draws it.

Determinism: the prefetcher owns its generator and draws strictly one block per sampler call,
in call order, with the particle count and distribution of the call before. When the next call
needs something else (the count or distribution changed), the prefetched block is dropped and
the generator is rewound to where it was before that block, so the call draws exactly what it
would have drawn without a prefetcher: results never depend on thread timing or on whether
prefetching is on, nor on whether, or when, a request was started.
"""

from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any, List, Mapping, Optional, Tuple, Union

import numpy as np
import numpy.typing as npt

from ._kernels import draw_sampler_noise

#: Particles below which the noise is drawn inline (3 normals each: about 0.1 ms at this count
#: on one core, what a thread wake-up and hand-over cost).
MIN_PREFETCH_COUNT = 4_000
#: Particles below which not even the caller draws ahead (``start_requested(inline=True)``):
#: the draw (about 30 us) is then no more than the bookkeeping of a draw ahead.
MIN_INLINE_COUNT = 1_000


class _Drawn:
    """Noise drawn on the caller's thread, held as a finished future holds its result."""

    __slots__ = ('noise',)

    def __init__(self, noise: npt.NDArray[np.float64]) -> None:
        self.noise = noise

    def result(self) -> npt.NDArray[np.float64]:
        """Return the noise."""
        return self.noise


class NoisePrefetcher:
    """Standardised sampler noise from one generator, drawn one call ahead on a thread."""

    def __init__(self, rng: np.random.Generator, enabled: bool = True) -> None:
        self.rng = rng
        self.enabled = enabled
        self._executor: Optional[ThreadPoolExecutor] = None
        self._pending: Optional[Tuple[
            Tuple[int, str], Union['Future[npt.NDArray[np.float64]]', _Drawn],
            Mapping[str, Any]]] = None
        self._requested: Optional[Tuple[int, str]] = None  # (count, distribution) not started
        self._buffers: List[npt.NDArray[np.float64]] = [np.empty(0), np.empty(0)]
        self._next_buffer = 0
        self.hits = 0
        self.misses = 0

    def take(self, count: int, distribution: str) -> Optional[npt.NDArray[np.float64]]:
        """
        Return the prefetched noise for a call on ``count`` particles, or None.

        None means: draw inline from :attr:`rng` (nothing was prefetched, or it was drawn for
        another count or distribution and has been dropped). A request not started by now is
        dropped: it was for this call.
        """
        self._requested = None
        if self._pending is None:
            return None
        key, future, state_before = self._pending
        self._pending = None
        noise = future.result()  # usually done long ago; waiting keeps the order exact
        if key == (count, distribution):
            self.hits += 1
            return noise
        self.misses += 1
        self.rng.bit_generator.state = state_before  # as if it had never been drawn
        return None

    def start(self, count: int, distribution: str) -> bool:
        """
        Begin drawing the noise of the next call, assumed like this one, in the background.

        Return whether a draw began (not when off, nor below :data:`MIN_PREFETCH_COUNT`).
        """
        if not self.enabled or count < MIN_PREFETCH_COUNT:
            return False
        buffer = self._next(count)
        if self._executor is None:
            self._executor = ThreadPoolExecutor(max_workers=1,
                                                thread_name_prefix='noise-prefetch')
        state_before = self.rng.bit_generator.state
        future = self._executor.submit(draw_sampler_noise, self.rng, distribution, count,
                                       buffer)
        self._pending = ((count, distribution), future, state_before)
        return True

    def _next(self, count: int) -> npt.NDArray[np.float64]:
        """Drop what is pending (rewound) and return the buffer for the next draw of ``count``."""
        if self._pending is not None:  # never two draws at once: the order must be exact
            self.take(-1, '')
        buffer = self._buffers[self._next_buffer]
        if buffer.shape[0] != 3 * count:
            buffer = self._buffers[self._next_buffer] = np.empty(3 * count)
        self._next_buffer ^= 1  # the other buffer may still be in use by the caller
        return buffer

    def _draw_now(self, count: int, distribution: str) -> None:
        """Draw the next call's noise on this thread, to be taken as a prefetched draw."""
        buffer = self._next(count)
        state_before = self.rng.bit_generator.state
        noise = draw_sampler_noise(self.rng, distribution, count, buffer)
        self._pending = ((count, distribution), _Drawn(noise), state_before)

    def request(self, count: int, distribution: str) -> None:
        """
        Note the noise of the next call, assumed like this one, for :meth:`start_requested`.

        Nothing is drawn yet, so a newer request simply replaces this one.
        """
        self._requested = (count, distribution)

    def start_requested(self, inline: bool = False) -> bool:
        """
        Begin drawing the requested noise (see :meth:`start`); return whether it began.

        Below :data:`MIN_PREFETCH_COUNT` a request is left waiting, unless ``inline``: then it
        is drawn now, on this thread (module docstring), and True returned; below
        :data:`MIN_INLINE_COUNT` it is left for the sampler.
        """
        if self._requested is None or not self.enabled:
            return False
        count, distribution = self._requested
        if count < MIN_PREFETCH_COUNT:
            if not inline or count < MIN_INLINE_COUNT:
                return False
            self._requested = None
            self._draw_now(count, distribution)
            return True
        self._requested = None
        return self.start(count, distribution)

    def close(self) -> None:
        """Stop the worker thread (pending noise and an unstarted request are dropped)."""
        self._requested = None
        if self._pending is not None:
            self.take(-1, '')  # waits, then rewinds: an unused block leaves no trace
        if self._executor is not None:
            self._executor.shutdown(wait=True)
            self._executor = None
