"""
Whole-array kernels the two motion models share (private): blocks, scratch, steps, wraps.

Applying a model to the particle array is kept here, apart from the models' formulas.
"""

import decimal
import functools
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


#: The unit vectors' table grid ``g = 2^-9`` rad: a power of two, so that a heading minus its
#: nearest multiple of ``g`` is exact in float64 (no Cody-Waite constants, no rounding).
_GRID_BITS = 9
#: Table entries on each side of 0: headings within 16 rad (a wrapped heading plus any
#: plausible turn) take the table; a block beyond it (or NaN, inf) takes libm.
_TABLE_HALF = 16 << _GRID_BITS
#: ``fl(h + 1.5 2^43)`` is ``1.5 2^43 + k g`` with ``k`` the integer nearest ``h / g`` (ties to
#: even) for ``|h| < 2^42``: the sum's last mantissa bit weighs ``g``, and its bits read as an
#: int64 are ``_ROUNDING_BITS + k``.
_ROUNDING = 1.5 * 2.0 ** (52 - _GRID_BITS)
_ROUNDING_BITS = int(np.array(_ROUNDING).view(np.int64))
#: Taylor coefficients of ``1 - cos r = r^2 (1/2 - r^2 / 24)`` and
#: ``sin r = r (1 - r^2 / 6)`` for ``|r| <= g / 2 = 2^-10``, as the columns of the rows
#: ``(1 - cos r, sin r)`` (both polynomials in one pass each): the first terms left out,
#: ``r^6 / 720 < 1.3e-21`` and ``|r|^5 / 120 < 7.4e-18``, bound the truncation.
_STEP_HIGH = np.array([[-1.0 / 24.0], [-1.0 / 6.0]])
_STEP_LOW = np.array([[0.5], [1.0]])
#: The same rows for ``(1 - cos r, -sin r)`` (:func:`unit_vectors`).
_UNIT_HIGH = np.array([[-1.0 / 24.0], [1.0 / 6.0]])
_UNIT_LOW = np.array([[0.5], [-1.0]])


@functools.lru_cache(maxsize=None)
def unit_table() -> npt.NDArray[np.complex128]:
    """
    Return ``exp(i k g)`` for ``k = -K..K`` (``K = _TABLE_HALF``), each part correctly rounded.

    Computed once (30 ms) in 40-digit decimal arithmetic: the Taylor series of ``exp(i g)``,
    then ``K`` products (their rounding errors add up to under 1e-35), each rounded to float64
    once. Read-only; 256 KiB, of which a cloud's headings use a fraction.
    """
    with decimal.localcontext(decimal.Context(prec=40)):
        grid = decimal.Decimal(2) ** -_GRID_BITS
        parts = [decimal.Decimal(0), decimal.Decimal(0)]  # cos g, sin g
        term, order = decimal.Decimal(1), 0
        while term > decimal.Decimal(10) ** -45:
            parts[order % 2] += term if order % 4 < 2 else -term  # i^order
            order += 1
            term = term * grid / order
        cos_g, sin_g = parts
        re, im = decimal.Decimal(1), decimal.Decimal(0)
        half = [complex(1.0, -0.0)]  # -0: exp(i h) keeps the sign of a zero h (unit_vectors)
        for _ in range(_TABLE_HALF):
            re, im = re * cos_g - im * sin_g, re * sin_g + im * cos_g
            half.append(complex(float(re), float(im)))  # float(Decimal): correctly rounded
    positive = np.array(half)
    table = np.concatenate([np.conj(positive[:0:-1]), positive])
    table.flags.writeable = False
    return table


class _TrigWork:
    """
    One thread's buffers of the table method for ``size`` headings, as named views, made once.

    ``rounded`` (read as the int64 ``index``, ``unsigned``), ``offset`` (``k g``, then ``r``)
    and ``square`` (``r^2``) are the rows of the scratch ``'trig_work'``, ``reversed`` is
    ``(r^2, r)``; ``unit`` is the scratch ``'unit'`` and ``parts`` its ``(real, imag)`` view.
    A small cloud's updates take the same size every time, so making these views (eleven
    numpy calls) once saves them in every call (:func:`_trig_work`).
    """

    __slots__ = ('index', 'offset', 'parts', 'reversed', 'rounded', 'series', 'size', 'square',
                 'table', 'unit', 'unsigned')

    def __init__(self, size: int) -> None:
        work = scratch('trig_work', (3, size))
        self.size = size
        self.rounded = work[0]
        self.index = work[0].view(np.int64)
        self.unsigned = work[0].view(np.uint64)
        self.offset = work[1]
        self.square = work[2]
        self.reversed = work[:0:-1]
        self.table = scratch('trig_table', size, np.complex128)
        self.series = scratch('trig_series', (2, size))
        self.unit = scratch('unit', size, np.complex128)
        self.parts = _parts(self.unit)


_trig_works = threading.local()


def _trig_work(size: int) -> _TrigWork:
    """
    Return this thread's :class:`_TrigWork` for ``size`` headings (the last one, or a new one).

    Only the last size is kept: its views are of the grow-only scratch buffers, so keeping it
    costs no memory, and a size that changes every call costs what the views cost anyway.
    """
    work: Optional[_TrigWork] = getattr(_trig_works, 'work', None)
    if work is None or work.size != size:
        work = _trig_works.work = _TrigWork(size)
    return work


def _reduce(heading: FloatArray, work: _TrigWork) -> bool:
    """
    Fill ``work`` with ``T_k``, ``r`` and ``r^2`` of ``h = k g + r``; False beyond the table.

    ``k`` is the integer nearest ``h / g``, ``|r| <= g / 2`` (exact), ``T_k = exp(i k g)``
    (``work.table``, ``work.offset``, ``work.square``).
    """
    rounded = np.add(heading, _ROUNDING, out=work.rounded)
    np.subtract(rounded, _ROUNDING, out=work.offset)  # k g
    index = np.subtract(work.index, _ROUNDING_BITS - _TABLE_HALF, out=work.index)  # k + K
    # One unsigned maximum checks -K <= k <= K (a negative k wraps to a huge value); NaN,
    # inf and |h| >= 2^42 land outside too. Checked before take, which must stay in range.
    if work.size and int(np.maximum.reduce(work.unsigned)) > 2 * _TABLE_HALF:
        return False
    np.subtract(heading, work.offset, out=work.offset)  # r = h - k g, exact
    unit_table().take(index, out=work.table, mode='wrap')  # in range: 'wrap' skips the check
    np.square(work.offset, out=work.square)
    return True


def _series(work: _TrigWork, high: FloatArray, low: FloatArray,
            out: Optional[FloatArray] = None) -> FloatArray:
    """Return the rows ``(r^2 (low_0 + high_0 r^2), r (low_1 + high_1 r^2))`` (in ``out``)."""
    series = np.multiply(work.square, high, out=work.series)
    series += low
    result: FloatArray = np.multiply(series, work.reversed, out=series if out is None else out)
    return result


def _parts(unit: npt.NDArray[np.complex128]) -> FloatArray:
    """Return the ``(2, size)`` float64 view ``(real, imag)`` of a complex array."""
    return unit.view(np.float64).reshape(unit.shape[0], 2).T


def _float32_or_libm(heading: FloatArray, unit: npt.NDArray[np.complex128],
                     fast_trig: bool) -> npt.NDArray[np.complex128]:
    """Write ``exp(i h)`` into ``unit`` with numpy's float32 (SIMD) or float64 (libm) cos, sin."""
    if fast_trig:
        size = heading.shape[0]
        heading32 = scratch('heading32', size, np.float32)
        np.copyto(heading32, heading, casting='same_kind')
        part = scratch('trig32', size, np.float32)
        np.copyto(unit.real, np.cos(heading32, out=part))
        np.copyto(unit.imag, np.sin(heading32, out=part))
    else:
        np.cos(heading, out=unit.real)
        np.sin(heading, out=unit.imag)
    return unit


def unit_vectors(heading: FloatArray, fast_trig: bool = False) -> npt.NDArray[np.complex128]:
    """
    Return ``exp(i h) = cos h + i sin h`` of each heading ``h`` (rad) in the scratch ``'unit'``.

    numpy's float64 ``sin``, ``cos`` and ``tan`` are scalar libm calls without AVX512 (17 to
    24 ns each on an AVX2 EPYC; its SIMD versions need AVX512), so this is Tang's table method
    in whole-array float64 steps (about 7 ns a heading there): ``h = k g + r`` with
    ``g = 2^-9``, ``k`` the integer nearest ``h / g`` and ``|r| <= 2^-10``, both exact (``g``
    is a power of two); then
    ``exp(i h) = T_k - T_k D`` with ``T_k = exp(i k g)`` from :func:`unit_table` and
    ``D = 1 - exp(i r) = r^2 (1/2 - r^2 / 24) - i r (1 - r^2 / 6)`` (Taylor).
    Each part errs from the exact value by at most ``2^-53 + 1e-17`` (1.2e-16): half a float64
    spacing below 1 for the table entry and for the final difference, plus the truncation
    (``|r|^5 / 120 < 7.4e-18``) and roundings of the small ``T_k D`` (below 1e-18); a zero
    heading's sign survives in the sine. A block with a heading beyond 16 rad (or not finite)
    is computed with libm's ``cos`` and ``sin`` instead (five times slower).

    ``fast_trig`` evaluates ``cos`` and ``sin`` in float32 (numpy's SIMD kernels) instead:
    errors below ``1e-6`` (float32 rounding of a heading up to 2 pi and of the trigonometry),
    orders of magnitude below any motion noise.

    :param heading: a 1-D float64 array of headings in radians (may be a strided column).
    :return: a contiguous complex128 scratch array, valid until the next call on this thread.
    """
    size = heading.shape[0]
    if size <= BLOCK_SIZE:
        work = _trig_work(size)
        _unit_vectors_into(heading, work.unit, fast_trig, work)
        return work.unit
    unit = scratch('unit', size, np.complex128)
    for block in blocks(size):  # block by block: the passes stay in the cache
        _unit_vectors_into(heading[block], unit[block], fast_trig,
                           _trig_work(block.stop - block.start))
    return unit


def _unit_vectors_into(heading: FloatArray, unit: npt.NDArray[np.complex128],
                       fast_trig: bool, work: _TrigWork) -> None:
    """Write :func:`unit_vectors` of at most ``BLOCK_SIZE`` headings into ``unit``."""
    if fast_trig or not _reduce(heading, work):
        _float32_or_libm(heading, unit, fast_trig)
        return
    table = work.table
    _series(work, _UNIT_HIGH, _UNIT_LOW,
            out=work.parts if unit is work.unit else _parts(unit))  # 1 - cos r, -sin r
    np.multiply(table, unit, out=unit)
    np.subtract(table, unit, out=unit)  # T - T (1 - exp(i r)); -sin r of -0 is -0


def unit_steps(heading: FloatArray, length: Union[float, FloatArray],
               fast_trig: bool = False) -> npt.NDArray[np.complex128]:
    """
    Return ``length exp(i h)`` (m) of each heading, in the scratch ``'unit'``.

    :func:`unit_vectors`' table, with the length folded in before the table's product:
    ``T_k (L cos r + i L sin r)``, ``L cos r = L - L r^2 (1/2 - r^2 / 24)``. Each part errs from
    the exact step by at most ``(3.5 2^-53 + 1e-17) |L|`` (3.9e-16 ``|L|``): a rounding of
    ``L cos r``, of the two products and of their difference (each at most ``2^-53`` of
    ``|L|``) and half a spacing of the table entry, besides the truncation. ``fast_trig`` and
    headings beyond the table: :func:`unit_vectors`, times ``L``.

    :param heading: a 1-D float64 array of headings in radians (may be a strided column).
    :param length: a scalar or an array like ``heading`` (one per heading).
    """
    size = heading.shape[0]
    if size <= BLOCK_SIZE:
        work = _trig_work(size)
        _unit_steps_into(heading, length, work.unit, fast_trig, work)
        return work.unit
    unit = scratch('unit', size, np.complex128)
    for block in blocks(size):  # block by block: the passes stay in the cache
        _unit_steps_into(heading[block], block_of(length, block), unit[block], fast_trig,
                         _trig_work(block.stop - block.start))
    return unit


def _unit_steps_into(heading: FloatArray, length: Union[float, FloatArray],
                     unit: npt.NDArray[np.complex128], fast_trig: bool,
                     work: _TrigWork) -> None:
    """Write :func:`unit_steps` of at most ``BLOCK_SIZE`` headings into ``unit``."""
    if fast_trig or not _reduce(heading, work):
        np.multiply(_float32_or_libm(heading, unit, fast_trig), length, out=unit)
        return
    parts = np.multiply(_series(work, _STEP_HIGH, _STEP_LOW), length,
                        out=work.parts if unit is work.unit else _parts(unit))
    np.subtract(length, parts[0], out=parts[0])  # L cos r; the imaginary part is L sin r
    np.multiply(work.table, unit, out=unit)


def advance_positions(x_prev: FloatArray, out: FloatArray, heading: FloatArray,
                      length: Union[float, FloatArray], fast_trig: bool) -> None:
    """
    Set ``out[:, :2] = x_prev[:, :2] + length * (cos(heading), sin(heading))``.

    The step is :func:`unit_steps` (accuracy and ``fast_trig`` there). ``(x, y)`` are written
    as one complex128 per pose (one strided pass instead of two).
    """
    step = unit_steps(heading, length, fast_trig)
    xy_prev, xy_out = xy_view(x_prev), xy_view(out)
    if xy_prev is not None and xy_out is not None:
        np.add(xy_prev, step, out=xy_out)
    else:
        np.add(x_prev[:, 0], step.real, out=out[:, 0])
        np.add(x_prev[:, 1], step.imag, out=out[:, 1])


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
    if not np.logical_and.reduce(np.isfinite(control), axis=None):
        raise ValueError('u_t (odometry poses) must be finite')
    return control[..., 0, :], control[..., 1, :]


def unmoved(x_prev: FloatArray, out: FloatArray) -> FloatArray:
    """Return ``out`` holding ``x_prev`` with headings wrapped: the sample of a zero step."""
    if out is not x_prev:
        out[...] = x_prev
    wrap_angle(out[:, 2], out=out[:, 2])
    return out
