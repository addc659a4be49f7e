"""
Whole-array kernels the two motion models share (private): blocks, scratch, steps, wraps.

Applying a model to the particle array is kept here, apart from the models' formulas.
"""

import math
import threading
from typing import Any, Iterator, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

from .angles import wrap_angle, wrap_turns
from .noise import log_prob, log_prob_student_t_joint, standard_noise, student_t_dof

FloatArray = npt.NDArray[np.float64]
Shape = Union[int, Tuple[int, ...]]

_scratch_buffers = threading.local()


#: Particles per block: the samplers process the cloud in blocks this size, so that their
#: temporaries (about 80 bytes per particle) stay in the CPU cache instead of streaming
#: hundreds of MB through memory at N = 10^6. Fixed, so a seed gives the same cloud anywhere.
BLOCK_SIZE = 16384


def scratch(name: str, shape: Shape, dtype: npt.DTypeLike = np.float64) -> npt.NDArray[Any]:
    """
    Return a reusable uninitialised C-contiguous buffer, one per (thread, name).

    The samplers run every update on blocks of the same size: reusing their temporaries
    avoids allocating (and page-faulting) memory per update. ``shape`` is an int or a tuple.
    """
    buffers = getattr(_scratch_buffers, 'buffers', None)
    if buffers is None:
        buffers = _scratch_buffers.buffers = {}
    size = shape if isinstance(shape, int) else math.prod(shape)
    key = (name, dtype)
    buffer = buffers.get(key)
    if buffer is None or buffer.size < size:
        buffer = buffers[key] = np.empty(size, dtype=dtype)
    return buffer[:size] if isinstance(shape, int) else buffer[:size].reshape(shape)


def blocks(count: int) -> Iterator[slice]:
    """Yield consecutive slices of at most :data:`BLOCK_SIZE` covering ``range(count)``."""
    for start in range(0, count, BLOCK_SIZE):
        yield slice(start, min(start + BLOCK_SIZE, count))


def block_noise(rng: np.random.Generator, distribution: str, block: slice,
                prepared: Optional[FloatArray] = None) -> FloatArray:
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
    out = scratch('noise', (3, size))
    if distribution == 'normal':  # the common case, without standard_noise's checks
        rng.standard_normal(dtype=np.float64, out=out)
        return out
    return standard_noise(rng, distribution, (3, size), out=out)


def draw_sampler_noise(rng: np.random.Generator, distribution: str, count: int,
                       out: Optional[FloatArray] = None) -> FloatArray:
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


def block_of(value: npt.ArrayLike, block: slice) -> npt.NDArray[Any]:
    """Return the part of a per-particle array in ``block``; scalars pass through."""
    value = np.asarray(value)
    if value.ndim == 0 or value.shape[0] == 1:
        return value if value.ndim == 0 else value[0]
    return value[block]


def particle_array(x_prev: npt.ArrayLike, check_finite: bool) -> FloatArray:
    """Return ``x_prev`` as an ``(N, 3)`` float64 array, rejecting a wrong shape or NaN."""
    x_prev = np.asarray(x_prev, dtype=np.float64)
    if x_prev.ndim != 2 or x_prev.shape[1] != 3:
        raise ValueError(f'x_prev must have shape (N, 3), got {x_prev.shape}')
    if check_finite and not np.all(np.isfinite(x_prev)):
        raise ValueError('x_prev contains NaN or infinite poses')
    return x_prev


def output_array(x_prev: FloatArray, out: Optional[FloatArray]) -> FloatArray:
    """Return ``out`` checked against ``x_prev``, or a new array like it."""
    if out is None:
        return np.empty_like(x_prev)
    if out.shape != x_prev.shape or out.dtype != np.float64:
        raise ValueError('out must be a float64 array of the same shape as x_prev')
    return out


def xy_view(poses: FloatArray) -> Optional[npt.NDArray[np.complex128]]:
    """Return the ``(x, y)`` columns of ``(N, 3)`` poses as one complex128 view, or None."""
    if poses.strides[1] != 8:
        return None
    return poses[:, :2].view(np.complex128)[:, 0]


def half_angle_tangent(heading: FloatArray, fast_trig: bool = False) -> FloatArray:
    """
    Return ``tan(heading / 2)`` in the scratch array ``'temporary_a'``.

    Accuracy, and ``fast_trig`` (the tangent taken in float32): :func:`half_angle_step`.
    """
    size = heading.shape[0]
    tangent = scratch('temporary_a', size)
    if fast_trig:
        half32 = scratch('half32', size, np.float32)
        np.multiply(heading, 0.5, out=half32, casting='same_kind')
        np.tan(half32, out=half32)
        np.copyto(tangent, half32)
    else:
        np.multiply(heading, 0.5, out=tangent)
        np.tan(tangent, out=tangent)
    return tangent


def half_angle_step(heading: FloatArray, length: Union[float, FloatArray],
                    fast_trig: bool = False) -> Tuple[FloatArray, FloatArray]:
    """
    Return ``(t, b)``: ``t = tan(h / 2)`` and ``b = length / (1/2 + t^2 / 2)``, in scratch.

    Then ``length cos h = b - length`` and ``length sin h = t b``, because
    ``cos h = 2 / (1 + t^2) - 1`` and ``sin h = 2 t / (1 + t^2)``. numpy evaluates float64
    ``tan`` with SIMD (about 1.5 ns) but ``sin`` and ``cos`` with scalar libm calls (8 to 18 ns
    each); the two agree with ``length * (cos h, sin h)`` to within ``6e-16 |length|``
    (a few float64 roundings) for every finite heading (radians), and ``t`` never overflows
    (no double is closer to an odd multiple of ``pi`` than about ``1e-19``).

    ``fast_trig`` evaluates the tangent in float32 (SIMD) instead: errors below
    ``1e-6 |length|`` (float32 rounding of a heading up to 2 pi and of the trigonometry),
    orders of magnitude below any motion noise (what it buys: :mod:`motion_model_ros.ros.cdr`).

    :param heading: a 1-D float64 array of headings in radians (may be a strided column).
    :param length: a scalar or an array like ``heading`` (metres for the samplers; 1 for a
        unit vector).
    :return: two contiguous scratch arrays (``'temporary_a'`` and ``'temporary_b'``), valid
        until the next call that uses those names on this thread.
    """
    size = heading.shape[0]
    tangent = half_angle_tangent(heading, fast_trig)
    scaled = np.square(tangent, out=scratch('temporary_b', size))
    scaled *= 0.5
    scaled += 0.5
    np.divide(length, scaled, out=scaled)  # b = 2 length / (1 + t^2)
    return tangent, scaled


def advance_positions(x_prev: FloatArray, out: FloatArray, heading: FloatArray,
                      length: Union[float, FloatArray], fast_trig: bool) -> None:
    """
    Set ``out[:, :2] = x_prev[:, :2] + length * (cos(heading), sin(heading))``.

    The step is ``(b - length, t b)`` from :func:`half_angle_step` (accuracy and
    ``fast_trig`` there).

    ``(x, y)`` are written as one complex128 per pose (one strided pass instead of two).
    """
    size = heading.shape[0]
    xy_prev, xy_out = xy_view(x_prev), xy_view(out)
    complex_rows = xy_prev is not None and xy_out is not None
    if complex_rows:
        step = scratch('step', size, np.complex128)
        step_x, step_y = step.real, step.imag
    else:
        step_x, step_y = scratch('step_x', size), scratch('step_y', size)
    tangent, scaled = half_angle_step(heading, length, fast_trig)
    np.multiply(tangent, scaled, out=step_y)  # length sin h
    np.subtract(scaled, length, out=step_x)  # length cos h
    if xy_prev is not None and xy_out is not None:
        np.add(xy_prev, step, out=xy_out)
    else:
        np.add(x_prev[:, 0], step_x, out=out[:, 0])
        np.add(x_prev[:, 1], step_y, out=out[:, 1])


def wrap_into(angle: FloatArray, out: FloatArray) -> None:
    """
    Write ``wrap_angle(angle)`` into ``out`` (a strided column), bit for bit; ``angle`` is lost.

    :func:`~motion_model_ros.core.angles.wrap_turns` without ``wrap_angle``'s per-call
    ``errstate``, on contiguous scratch before one strided store.
    """
    wrap_turns(angle, scratch('temporary_a', angle.shape[0]), angle, out)


def combine_log_terms(terms: Sequence[npt.ArrayLike]) -> FloatArray:
    """
    Sum log-densities of independent error variables.

    NaN (a NaN input) wins; otherwise a Dirac component (zero variance) evaluated off its
    support is ``-inf`` and zeroes the product even when another Dirac is ``+inf`` on its
    support (``inf - inf`` is not NaN here).
    """
    with np.errstate(invalid='ignore'):
        total = np.asarray(sum(np.asarray(term, dtype=np.float64) for term in terms))
        impossible = np.zeros(total.shape, dtype=bool)
        undefined = np.zeros(total.shape, dtype=bool)
        for term in terms:
            impossible |= np.asarray(term) == -np.inf
            undefined |= np.isnan(term)
    return np.where(undefined, np.nan, np.where(impossible, -np.inf, total))


def joint_log_density(errors: Sequence[npt.ArrayLike], variances: Sequence[npt.ArrayLike],
                      distribution: str) -> FloatArray:
    """
    Log-density of a model's error variables under ``distribution``, as its sampler draws them.

    Independent for the book's distributions (:func:`combine_log_terms` of the three
    ``log_prob``); a Student-t shares one mixing variable
    (:func:`~.noise.log_prob_student_t_joint`).
    """
    dof = student_t_dof(distribution)
    if dof is not None:
        return np.asarray(log_prob_student_t_joint(errors, variances, dof))
    return combine_log_terms(tuple(log_prob(error, variance, distribution)
                                   for error, variance in zip(errors, variances)))


def divide_by_jacobian(log_density: npt.ArrayLike, jacobian: npt.ArrayLike) -> FloatArray:
    """
    Return ``log_density - log(jacobian)``; an impossible pose stays impossible.

    Where the Jacobian vanishes the pose density is singular (``+inf``) unless the density over
    the noise variables is already zero (``-inf``): ``-inf - log(0)`` is taken as ``-inf``.
    """
    with np.errstate(divide='ignore', invalid='ignore'):
        result = log_density - np.log(jacobian)
    return np.where(log_density == -np.inf, -np.inf, result)


def check_variances(*variances: npt.ArrayLike) -> None:
    """Reject controls so large that their noise variance overflows (it would give NaN)."""
    for variance in variances:
        if isinstance(variance, float):  # one control's: no numpy call
            if not math.isfinite(variance):
                raise ValueError('control too large: its noise variance overflows float64')
        elif not np.all(np.isfinite(variance)):
            raise ValueError('control too large: its noise variance overflows float64')


def odometry_control(u_t: npt.ArrayLike) -> Tuple[FloatArray, FloatArray]:
    """Return ``(odom_prev, odom_now)`` of an odometry control ``(..., 2, 3)``, checked finite."""
    control = np.asarray(u_t, dtype=np.float64)
    if control.shape[-2:] != (2, 3):
        raise ValueError(f'u_t must have shape (..., 2, 3) = (odom_prev, odom_now), '
                         f'got {control.shape}')
    if not np.all(np.isfinite(control)):
        raise ValueError('u_t (odometry poses) must be finite')
    return control[..., 0, :], control[..., 1, :]


def unmoved(x_prev: FloatArray, out: FloatArray) -> FloatArray:
    """Return ``out`` holding ``x_prev`` with headings wrapped: the sample of a zero step."""
    if out is not x_prev:
        out[...] = x_prev
    wrap_angle(out[:, 2], out=out[:, 2])
    return out
