"""Small array helpers shared by the two motion models (private)."""

import threading
from typing import Optional

import numpy as np

from .noise import standard_noise

_scratch_buffers = threading.local()


#: Particles per block: the samplers process the cloud in blocks this size, so that their
#: temporaries (about 80 bytes per particle) stay in the CPU cache instead of streaming
#: hundreds of MB through memory at N = 10^6. Fixed, so a seed gives the same cloud anywhere.
BLOCK_SIZE = 16384


def scratch(name: str, shape, dtype=np.float64) -> np.ndarray:
    """
    Return a reusable uninitialised C-contiguous buffer, one per (thread, name).

    The samplers run every update on blocks of the same size: reusing their temporaries
    avoids allocating (and page-faulting) memory per update.
    """
    buffers = getattr(_scratch_buffers, 'buffers', None)
    if buffers is None:
        buffers = _scratch_buffers.buffers = {}
    size = int(np.prod(shape))
    buffer = buffers.get((name, np.dtype(dtype)))
    if buffer is None or buffer.size < size:
        buffer = buffers[(name, np.dtype(dtype))] = np.empty(size, dtype=dtype)
    return buffer[:size].reshape(shape)


def blocks(count: int):
    """Yield consecutive slices of at most :data:`BLOCK_SIZE` covering ``range(count)``."""
    for start in range(0, count, BLOCK_SIZE):
        yield slice(start, min(start + BLOCK_SIZE, count))


def block_noise(rng: np.random.Generator, distribution: str, block: slice,
                prepared: Optional[np.ndarray] = None) -> np.ndarray:
    """
    Return the ``(3, size)`` standardised noise of one block, drawn now or taken prepared.

    Drawing block by block in this order is what :func:`draw_sampler_noise` replays, so noise
    drawn ahead of time is bit-identical to noise drawn inside the sampler.
    """
    size = block.stop - block.start
    if prepared is not None:
        if prepared.ndim != 1 or prepared.shape[0] < 3 * block.stop:
            raise ValueError('prepared_noise must be the flat (3 N,) array of '
                             'draw_sampler_noise for this N')
        return prepared[3 * block.start:3 * block.stop].reshape(3, size)
    return standard_noise(rng, distribution, (3, size), out=scratch('noise', (3, size)))


def draw_sampler_noise(rng: np.random.Generator, distribution: str, count: int,
                       out: Optional[np.ndarray] = None) -> np.ndarray:
    """
    Draw the standardised noise one sampler call on ``count`` particles would draw.

    :return: a flat float64 array of ``3 count`` numbers, block after block, to pass as
        ``prepared_noise``. numpy's generators release the GIL, so this can run on another
        thread while the caller does other work.
    """
    if out is None:
        out = np.empty(3 * count, dtype=np.float64)
    for block in blocks(count):
        standard_noise(rng, distribution, (3, block.stop - block.start),
                       out=out[3 * block.start:3 * block.stop].reshape(3, -1))
    return out


def block_of(value, block: slice):
    """Return the part of a per-particle array in ``block``; scalars pass through."""
    value = np.asarray(value)
    if value.ndim == 0 or value.shape[0] == 1:
        return value if value.ndim == 0 else value[0]
    return value[block]


def particle_array(x_prev, check_finite: bool) -> np.ndarray:
    """Return ``x_prev`` as an ``(N, 3)`` float64 array, rejecting a wrong shape or NaN."""
    x_prev = np.asarray(x_prev, dtype=np.float64)
    if x_prev.ndim != 2 or x_prev.shape[1] != 3:
        raise ValueError(f'x_prev must have shape (N, 3), got {x_prev.shape}')
    if check_finite and not np.all(np.isfinite(x_prev)):
        raise ValueError('x_prev contains NaN or infinite poses')
    return x_prev


def output_array(x_prev: np.ndarray, out) -> np.ndarray:
    """Return ``out`` checked against ``x_prev``, or a new array like it."""
    if out is None:
        return np.empty_like(x_prev)
    if out.shape != x_prev.shape or out.dtype != np.float64:
        raise ValueError('out must be a float64 array of the same shape as x_prev')
    return out


def advance_positions(x_prev: np.ndarray, out: np.ndarray, heading: np.ndarray, length,
                      fast_trig: bool) -> None:
    """
    Set ``out[:, :2] = x_prev[:, :2] + length * (cos(heading), sin(heading))``.

    ``fast_trig`` evaluates the step ``length * cos(heading)`` in float32 (SIMD, about 13 times
    cheaper than numpy's float64 trigonometry on x86-64) and adds it to the float64 positions.
    The step's error is below ``1e-6 |length|`` (float32 rounding of a heading up to 2 pi and
    of the product), orders of magnitude below any motion noise.
    """
    if fast_trig:
        heading32 = scratch('heading32', heading.shape, np.float32)
        np.copyto(heading32, heading, casting='same_kind')
        if np.ndim(length):
            length32 = scratch('length32', heading.shape, np.float32)
            np.copyto(length32, length, casting='same_kind')
        else:
            length32 = np.float32(length)
        step = np.cos(heading32, out=scratch('step32', heading.shape, np.float32))
        step *= length32
        add_to_column(x_prev, out, 0, step)
        np.sin(heading32, out=step)
        step *= length32
        add_to_column(x_prev, out, 1, step)
        return
    step = np.cos(heading, out=scratch('step', heading.shape))
    step *= length
    add_to_column(x_prev, out, 0, step)
    np.sin(heading, out=step)
    step *= length
    add_to_column(x_prev, out, 1, step)


def add_to_column(x_prev: np.ndarray, out: np.ndarray, column: int, step: np.ndarray) -> None:
    """Set ``out[:, column] = x_prev[:, column] + step`` (``out`` may alias ``x_prev``)."""
    np.add(x_prev[:, column], step, out=out[:, column])


def combine_log_terms(terms) -> np.ndarray:
    """
    Sum log-densities of independent error variables.

    NaN (a NaN input) wins; otherwise a Dirac component (zero variance) evaluated off its
    support is ``-inf`` and zeroes the product even when another Dirac is ``+inf`` on its
    support (``inf - inf`` is not NaN here).
    """
    with np.errstate(invalid='ignore'):
        total = np.asarray(sum(terms))
        impossible = np.zeros(total.shape, dtype=bool)
        undefined = np.zeros(total.shape, dtype=bool)
        for term in terms:
            impossible |= np.asarray(term) == -np.inf
            undefined |= np.isnan(term)
    return np.where(undefined, np.nan, np.where(impossible, -np.inf, total))


def divide_by_jacobian(log_density: np.ndarray, jacobian) -> np.ndarray:
    """
    Return ``log_density - log(jacobian)``; an impossible pose stays impossible.

    Where the Jacobian vanishes the pose density is singular (``+inf``) unless the density over
    the noise variables is already zero (``-inf``): ``-inf - log(0)`` is taken as ``-inf``.
    """
    with np.errstate(divide='ignore', invalid='ignore'):
        result = log_density - np.log(jacobian)
    return np.where(log_density == -np.inf, -np.inf, result)


def check_variances(*variances) -> None:
    """Reject controls so large that their noise variance overflows (it would give NaN)."""
    for variance in variances:
        if not np.all(np.isfinite(variance)):
            raise ValueError('control too large: its noise variance overflows float64')
