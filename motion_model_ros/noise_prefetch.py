"""
Drawing the next motion update's random numbers while the robot drives (ROS-free).

The random numbers are the floor of a sampler's cost (three normals per particle, about 11 ns
each on one core). Between two updates a node sits idle for tens of milliseconds, and numpy's
generators release the GIL, so :class:`NoisePrefetcher` draws the next update's noise on a
worker thread right after each update: the next update then only does the arithmetic.

Determinism: the prefetcher owns its generator and draws strictly one block per sampler call,
in call order, with the particle count and distribution of the call before. When the next call
needs something else (the count or distribution changed), the prefetched block is dropped and
the generator is rewound to where it was before that block, so the call draws exactly what it
would have drawn without a prefetcher: results never depend on thread timing or on whether
prefetching is on.
"""

from concurrent.futures import Future, ThreadPoolExecutor
from typing import Optional, Tuple

import numpy as np

from ._particle_arrays import draw_sampler_noise


class NoisePrefetcher:
    """Standardised sampler noise from one generator, drawn one call ahead on a thread."""

    def __init__(self, rng: np.random.Generator, enabled: bool = True) -> None:
        self.rng = rng
        self.enabled = enabled
        self._executor: Optional[ThreadPoolExecutor] = None
        self._pending: Optional[Tuple[Tuple[int, str], Future, dict]] = None
        self._buffers = [np.empty(0), np.empty(0)]
        self._next_buffer = 0
        self.hits = 0
        self.misses = 0

    def take(self, count: int, distribution: str) -> Optional[np.ndarray]:
        """
        Return the prefetched noise for a call on ``count`` particles, or None.

        None means: draw inline from :attr:`rng` (nothing was prefetched, or it was drawn for
        another count or distribution and has been dropped).
        """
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

    def start(self, count: int, distribution: str) -> None:
        """Begin drawing the noise of the next call, assumed like this one, in the background."""
        if not self.enabled:
            return
        if self._pending is not None:  # never two draws at once: the order must be exact
            self.take(-1, '')
        buffer = self._buffers[self._next_buffer]
        if buffer.shape[0] != 3 * count:
            buffer = self._buffers[self._next_buffer] = np.empty(3 * count)
        self._next_buffer ^= 1  # the other buffer may still be in use by the caller
        if self._executor is None:
            self._executor = ThreadPoolExecutor(max_workers=1,
                                                thread_name_prefix='noise-prefetch')
        state_before = self.rng.bit_generator.state
        future = self._executor.submit(draw_sampler_noise, self.rng, distribution, count,
                                       buffer)
        self._pending = ((count, distribution), future, state_before)

    def close(self) -> None:
        """Stop the worker thread (pending noise is dropped)."""
        if self._pending is not None:
            self.take(-1, '')  # waits, then rewinds: an unused block leaves no trace
        if self._executor is not None:
            self._executor.shutdown(wait=True)
            self._executor = None
