"""
One sampler call over the cloud on several threads: contiguous blocks, a generator each.

numpy's generators and ufuncs release the GIL, so the samplers (whole-array numpy on blocks
of :data:`~motion_model_ros.core._kernels.BLOCK_SIZE` particles, with per-thread scratch)
run in parallel on disjoint parts of the cloud. :class:`BlockSampler` splits the ``N``
particles into ``threads`` contiguous blocks (block ``i`` is rows
``i N // threads .. (i + 1) N // threads``), gives block ``i`` the generator
``default_rng(SeedSequence(seed).spawn(threads)[i])`` (of the sequence it is given) and runs
the sampler on each block in place: the caller's thread takes block 0, a pool the others.

Determinism: a cloud depends on the seed, the thread count and the particle count, never on
scheduling (each block has its own generator and its own rows). One thread is the plain
sampler with one generator (the node's default, bit-identical to it); different thread counts
give different but statistically equivalent clouds (the same distribution per particle,
independent streams).

Threads, not processes: nothing forks. The pool is created on the first multi-threaded call
and :meth:`BlockSampler.close` joins it (callers close before anything that forks).
"""

from concurrent.futures import Future, ThreadPoolExecutor
import os
from typing import Callable, List, Optional

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
#: ``sample(block, rng)``: move the ``(n, 3)`` rows ``block`` in place with ``rng``.
BlockCall = Callable[[FloatArray, np.random.Generator], object]


def available_cores() -> int:
    """Return the CPUs this process may run on (its affinity mask), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


def block_bounds(count: int, threads: int) -> List[slice]:
    """Return the ``threads`` contiguous row slices of ``count`` particles (some may be empty)."""
    edges = [i * count // threads for i in range(threads + 1)]
    return [slice(edges[i], edges[i + 1]) for i in range(threads)]


class BlockSampler:
    """
    Run a sampler on ``threads`` contiguous blocks of a cloud in parallel (module docstring).

    :param seed: the sequence the per-block generators are spawned from.
    :param threads: blocks and threads, ``>= 1``.
    """

    def __init__(self, seed: np.random.SeedSequence, threads: int) -> None:
        if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
            raise ValueError(f'threads must be an integer >= 1, got {threads!r}')
        self.threads = threads
        self.rngs = [np.random.default_rng(child) for child in seed.spawn(threads)]
        self._executor: Optional[ThreadPoolExecutor] = None

    def run(self, sample: BlockCall, poses: FloatArray) -> None:
        """
        Call ``sample(poses[block_i], rngs[i])`` for every block, in parallel; wait for all.

        Every block finishes before an exception of one is re-raised (the first in block
        order), so no thread still writes into ``poses`` afterwards.
        """
        bounds = block_bounds(poses.shape[0], self.threads)
        if self.threads == 1:
            sample(poses, self.rngs[0])
            return
        if self._executor is None:
            self._executor = ThreadPoolExecutor(max_workers=self.threads - 1,
                                                thread_name_prefix='motion-block')
        futures: List['Future[object]'] = [
            self._executor.submit(sample, poses[bound], rng)
            for bound, rng in zip(bounds[1:], self.rngs[1:])]
        error: Optional[BaseException] = None
        try:
            sample(poses[bounds[0]], self.rngs[0])
        except BaseException as exc:  # noqa: B902 - re-raised once the other blocks are done
            error = exc
        for future in futures:
            exception = future.exception()  # waits
            if error is None and exception is not None:
                error = exception
        if error is not None:
            raise error

    def close(self) -> None:
        """Join the pool's threads (idempotent; a later :meth:`run` starts a new pool)."""
        if self._executor is not None:
            self._executor.shutdown(wait=True)
            self._executor = None
