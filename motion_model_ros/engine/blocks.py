"""
One sampler call over the cloud on several threads: contiguous blocks, a generator each.

numpy's generators and ufuncs release the GIL, so the samplers (whole-array numpy on blocks
of :data:`~motion_model_ros.core._kernels.BLOCK_SIZE` particles, with per-thread scratch)
run in parallel on disjoint parts of the cloud. :class:`BlockSampler` splits the ``N``
particles of a call into ``k = min(threads, max(1, N // MIN_THREAD_PARTICLES))`` contiguous
blocks (block ``i`` is rows ``i N // k .. (i + 1) N // k``: fewer threads for small calls,
where handing work to threads costs more than it saves), gives block ``i`` the generator
``default_rng(seed.spawn(threads)[i])`` (``seed`` the ``SeedSequence`` it is given) and runs
the sampler on each block in place: the caller's thread takes block 0, the pool the others.

Determinism: a cloud depends on the seed, the thread count and the particle counts, never on
scheduling (each block has its own generator and its own rows). Different thread counts give
different but statistically equivalent clouds (the same distribution per particle,
independent streams). The engine uses no :class:`BlockSampler` for one thread: its one
generator is then the node's, bit for bit (:class:`~.predictor.MotionPredictor`).

Threads, not processes: nothing forks. The pool is created on the first multi-threaded call
and :meth:`BlockSampler.close` joins it (callers close before anything that forks).
"""

from concurrent.futures import Future, ThreadPoolExecutor
import functools
import os
from typing import Callable, List, Optional

import numpy as np
import numpy.typing as npt

from ..core._kernels import BLOCK_SIZE

FloatArray = npt.NDArray[np.float64]
#: A call on fewer particles than this per thread runs on fewer threads (at least one): below
#: it, handing blocks to threads costs more than it saves (measured: 2 threads are 0.5x as
#: fast at N = 10^3, 1.1x at 10^4, 1.4x at 2 10^4, 1.6x at 10^5).
MIN_THREAD_PARTICLES = 10_000
#: The estimate's sums go to threads only with at least this many sampler blocks each.
MIN_THREAD_BLOCKS = 3
#: The estimate's element-wise work on up to this many blocks per numpy call (then one sum
#: per block): its Python overhead, which holds the GIL and so does not run in parallel, was
#: 30% of the covariance's time per block (46 of 151 us). 4 blocks of 24-byte poses and their
#: scratch (at most 5.5 MB per thread: the mean's unit vectors of a run in one pass) stay in
#: the shared L3 cache (16 MB).
ESTIMATE_RUN_BLOCKS = 4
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

    def run(self, sample: BlockCall, poses: FloatArray) -> List[object]:
        """
        Call ``sample(poses[block_i], rngs[i])`` for every block, in parallel; wait for all.

        Every block finishes before an exception of one is re-raised (the first in block
        order), so no thread still writes into ``poses`` afterwards.

        :return: what each call returned, in block order (one call for a small cloud).
        """
        used = max(1, min(self.threads, poses.shape[0] // MIN_THREAD_PARTICLES))
        if used == 1:
            return [sample(poses, self.rngs[0])]
        bounds = block_bounds(poses.shape[0], used)
        return self._parallel([functools.partial(sample, poses[bound], rng)
                               for bound, rng in zip(bounds, self.rngs)])

    def each_block(self, body: Callable[[int, slice], None], count: int) -> None:
        """
        Visit the sampler blocks of ``count`` particles on the threads (a ``BlockMap``).

        The block indices are split into at most :attr:`threads` contiguous runs of at least
        :data:`MIN_THREAD_BLOCKS`; each thread calls ``body(index, rows)`` on its run in
        pieces of at most :data:`ESTIMATE_RUN_BLOCKS` blocks (the estimate reduces per block
        in index order: the same bits for any thread count and any piece size).
        """
        block_count = -(-count // BLOCK_SIZE)

        def visit(run: slice) -> None:
            for index in range(run.start, run.stop, ESTIMATE_RUN_BLOCKS):
                stop = min(index + ESTIMATE_RUN_BLOCKS, run.stop)
                body(index, slice(index * BLOCK_SIZE, min(stop * BLOCK_SIZE, count)))
        used = max(1, min(self.threads, block_count // MIN_THREAD_BLOCKS))
        if used == 1:
            visit(slice(0, block_count))
        else:
            self._parallel([functools.partial(visit, run)
                            for run in block_bounds(block_count, used)])

    def _parallel(self, tasks: List[Callable[[], object]]) -> List[object]:
        """
        Run ``tasks``, the first on this thread, the others on the pool; wait for all.

        :return: their results, in order.
        """
        if self._executor is None:
            self._executor = ThreadPoolExecutor(max_workers=self.threads - 1,
                                                thread_name_prefix='motion-block')
        futures: List['Future[object]'] = [self._executor.submit(task) for task in tasks[1:]]
        error: Optional[BaseException] = None
        results: List[object] = [None]
        try:
            results[0] = tasks[0]()
        except BaseException as exc:  # noqa: B902 - re-raised once the other tasks are done
            error = exc
        for future in futures:
            exception = future.exception()  # waits
            if error is None and exception is not None:
                error = exception
            results.append(None if exception is not None else future.result())
        if error is not None:
            raise error
        return results

    def close(self) -> None:
        """Join the pool's threads (idempotent; a later :meth:`run` starts a new pool)."""
        if self._executor is not None:
            self._executor.shutdown(wait=True)
            self._executor = None
