"""A particle set: ``N`` poses ``(x, y, theta)`` in one ``(N, 3)`` float64 array (numpy only)."""

import math
from typing import Any, Callable, List, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

from ._kernels import (_trig_work, _unit_vectors_into, BLOCK_SIZE, blocks, scratch, unit_vectors,
                       wrap_into, xy_view)
from .angles import wrap_angle

FloatArray = npt.NDArray[np.float64]

#: An upper bound so no request (a parameter, a service call) can exhaust memory: 10^7
#: particles are 240 MB of poses plus the sampler's temporaries.
MAX_PARTICLES = 10_000_000


def pose_covariance_factor(covariance: npt.ArrayLike) -> FloatArray:
    """
    Return ``L`` with ``L @ L.T == covariance`` for a symmetric PSD 3x3 covariance.

    Eigen-decomposition rather than Cholesky so that singular covariances (a cloud that is
    certain in some direction, e.g. all zeros) are legal. Rejects non-finite, asymmetric or
    non-positive-semidefinite input with ``ValueError``.
    """
    matrix = np.asarray(covariance, dtype=np.float64)
    if matrix.shape != (3, 3):
        raise ValueError(f'pose covariance must be 3x3, got shape {matrix.shape}')
    if not np.all(np.isfinite(matrix)):
        raise ValueError('pose covariance must be finite')
    scale = max(1.0, float(np.max(np.abs(matrix))))
    if not np.allclose(matrix, matrix.T, rtol=0.0, atol=1e-9 * scale):
        raise ValueError('pose covariance must be symmetric')
    eigenvalues, eigenvectors = np.linalg.eigh(matrix)
    if eigenvalues[0] < -1e-9 * scale:
        raise ValueError('pose covariance must be positive semi-definite '
                         f'(smallest eigenvalue {eigenvalues[0]:.3g})')
    return np.asarray(eigenvectors * np.sqrt(np.clip(eigenvalues, 0.0, None)))


def _block_count(count: int) -> int:
    """Return how many slices :func:`~._particle_arrays.blocks` yields for ``count``."""
    return -(-count // BLOCK_SIZE)


#: ``each_block(body, count)`` calls ``body(index, rows)`` so that every block of
#: ``enumerate(blocks(count))`` is covered once, in any order or concurrently: ``rows`` is one
#: block or a run of consecutive ones (``rows.start == index * BLOCK_SIZE``; only the cloud's
#: last block may be short), and each body writes only the sums of its own blocks ``index ..``.
#: This is how :meth:`ParticleSet.mean` and :meth:`ParticleSet.covariance` visit the cloud.
#: Their sums are per block whatever the run (element-wise work on a run, then one pairwise
#: sum per block) and reduced afterwards in block order, so the result does not depend on the
#: visit (``engine.blocks.BlockSampler.each_block`` spreads runs over threads: a run costs the
#: Python overhead of one block, which holds the GIL).
BlockMap = Callable[[Callable[[int, slice], None], int], None]


def each_block(body: Callable[[int, slice], None], count: int) -> None:
    """Visit the blocks one by one in order on this thread (the serial :data:`BlockMap`)."""
    for index, block in enumerate(blocks(count)):
        body(index, block)


def block_sums(values: npt.NDArray[Any]) -> npt.NDArray[Any]:
    """
    Return the pairwise sum of each :data:`BLOCK_SIZE` block of a run (the last may be short).

    One ``np.add.reduce`` over the full blocks as rows: the same bits as one reduce per block.
    """
    size = values.shape[0]
    full = size // BLOCK_SIZE
    sums = np.empty(_block_count(size), dtype=values.dtype)
    np.add.reduce(values[:full * BLOCK_SIZE].reshape(full, BLOCK_SIZE), axis=1,
                  out=sums[:full])
    if full < sums.shape[0]:
        sums[full] = np.add.reduce(values[full * BLOCK_SIZE:])
    return sums


#: Below this many particles a block's covariance products are formed in one call (their
#: 72 bytes per particle then stay in the cache; larger blocks take them one at a time).
_ONE_CALL_PRODUCTS = 4096
#: dx dx, dx dy, dx dtheta, dy dy, dy dtheta, dtheta dtheta in the row-major 3x3 products.
_UPPER_TRIANGLE = np.array([0, 1, 2, 4, 5, 8])


def _visit(visit: 'BlockMap', body: Callable[[int, slice], None], count: int) -> None:
    """Run ``visit(body, count)``; one block directly on this thread (the same sums)."""
    if count <= BLOCK_SIZE:
        body(0, slice(0, count))
    else:
        visit(body, count)


RunSums = Tuple[Callable[[npt.NDArray[Any]], Any], Union[int, slice]]


def _run_sums(index: int, size: int) -> RunSums:
    """
    Return how to sum a run of ``size`` particles from block ``index``, and where to.

    One block (the serial visit): ``np.add.reduce`` into ``[index]``; more: :func:`block_sums`
    into ``[index:index + blocks]``.
    """
    if size <= BLOCK_SIZE:
        return np.add.reduce, index
    return block_sums, slice(index, index + _block_count(size))


#: Headings below this magnitude (rad) are all in :func:`~._kernels.unit_vectors`' table (16 rad;
#: a NaN fails the test).
_IN_TABLE = 15.0


def _run_unit_vectors(heading: FloatArray) -> npt.NDArray[np.complex128]:
    """
    Return :func:`~._kernels.unit_vectors` of a run of blocks, in one pass where it can.

    A run (a threaded visit's piece, :data:`BlockMap`) in one pass, one numpy call per step
    instead of one per step and block, if every heading is in the table, which each block
    would then take too: the same bits, element by element; else block by block. On two
    threads each numpy call takes the GIL back, and one block's calls on one thread
    (16384 headings, about 10 us each) wait for the other's: the mean of 10^5 particles then
    ran hardly faster on two threads than on one (0.95x to 1.05x), in one pass 1.3x to 1.4x.
    """
    size = heading.shape[0]
    if size <= BLOCK_SIZE or not float(np.maximum.reduce(np.abs(heading))) < _IN_TABLE:
        return unit_vectors(heading)
    unit = scratch('estimate_units', size, np.complex128)
    _unit_vectors_into(heading, unit, False, _trig_work(size))
    return unit


class ParticleSet:
    """
    ``N`` pose hypotheses, updated in place by the samplers of the motion models.

    ``poses`` is a C-contiguous ``(N, 3)`` float64 array of ``(x, y, theta)`` in metres and
    radians, theta in ``[-pi, pi)``. All particles have equal weight (this package does the
    prediction step only: no sensor update, no resampling).
    """

    def __init__(self, poses: npt.ArrayLike) -> None:
        array = np.ascontiguousarray(poses, dtype=np.float64)
        if array.ndim != 2 or array.shape[1] != 3:
            raise ValueError(f'poses must have shape (N, 3), got {array.shape}')
        if array.shape[0] < 1 or array.shape[0] > MAX_PARTICLES:
            raise ValueError(f'number of particles must be in [1, {MAX_PARTICLES}], '
                             f'got {array.shape[0]}')
        if not np.all(np.isfinite(array)):
            raise ValueError('poses must be finite')
        wrap_angle(array[:, 2], out=array[:, 2])
        self.poses: FloatArray = array

    @classmethod
    def from_gaussian(cls, mean: npt.ArrayLike, covariance: npt.ArrayLike, count: int,
                      rng: np.random.Generator) -> 'ParticleSet':
        """
        Draw ``count`` particles from a Gaussian around ``mean = (x, y, theta)``.

        :param covariance: 3x3 covariance of ``(x, y, theta)`` (m^2, m^2, rad^2, PSD); the
            theta column may be wider than ``pi``: angles are wrapped after drawing.
        """
        centre = np.asarray(mean, dtype=np.float64)
        if centre.shape != (3,) or not np.all(np.isfinite(centre)):
            raise ValueError(f'mean must be 3 finite numbers (x, y, theta), got {centre!r}')
        count = int(count)
        if count < 1 or count > MAX_PARTICLES:
            raise ValueError(f'number of particles must be in [1, {MAX_PARTICLES}], '
                             f'got {count}')
        factor = pose_covariance_factor(covariance)
        poses = rng.standard_normal((count, 3)) @ factor.T
        poses += centre
        return cls(poses)

    def __len__(self) -> int:
        """Return the number of particles."""
        return int(self.poses.shape[0])

    def mean(self, visit: BlockMap = each_block) -> FloatArray:
        """
        Return the mean pose ``(x, y, theta)`` (m, m, rad); theta is the circular mean.

        theta is ``atan2`` of the mean sine and cosine of the headings; if they cancel out
        exactly (no preferred direction) theta is 0.

        One pass over the cloud in blocks of ``BLOCK_SIZE`` particles (cache-sized scratch,
        float64 sums, pairwise within a block and across blocks). Sine and cosine come from
        :func:`~._kernels.unit_vectors` (within ``1.2e-16`` of the exact values);
        ``(x, y)`` are summed as offsets from the first particle, so a cloud far from the origin
        keeps its digits. ``visit``: how the blocks are visited (:data:`BlockMap`; the same bits).
        """
        poses = np.ascontiguousarray(self.poses)  # a no-op for our own array; (x, y) as complex
        count = poses.shape[0]
        if count <= BLOCK_SIZE:
            with np.errstate(over='ignore', invalid='ignore'):  # an overflowed cloud: inf/NaN
                return _block_mean(poses)
        xy = xy_view(poses)
        assert xy is not None  # a C-contiguous (N, 3) array has complex-viewable rows
        origin = complex(xy[0])
        block_count = _block_count(count)
        xy_sums = np.empty(block_count, dtype=np.complex128)
        unit_sums = np.empty(block_count, dtype=np.complex128)  # per block: sum of exp(i h)

        def body(index: int, rows: slice) -> None:
            with np.errstate(over='ignore', invalid='ignore'):  # per thread; overflow: inf/NaN
                sums, at = _run_sums(index, rows.stop - rows.start)
                xy_sums[at], unit_sums[at] = _offset_and_unit_sums(xy[rows], origin,
                                                                   poses[rows, 2], sums)
        _visit(visit, body, count)
        with np.errstate(over='ignore', invalid='ignore'):  # an overflowed cloud gives inf/NaN
            return _mean_pose(origin, complex(np.add.reduce(xy_sums)),
                              complex(np.add.reduce(unit_sums)), count)

    def covariance(self, mean: Optional[npt.ArrayLike] = None,
                   visit: BlockMap = each_block) -> FloatArray:
        """
        Return the 3x3 covariance of ``(x, y, theta)`` about :meth:`mean` (or ``mean``).

        Heading deviations are wrapped about the circular mean, so a cloud straddling
        ``+-pi`` has a small angular variance, as it should. Population covariance (divides by
        ``N``), units m^2, m rad, rad^2.

        :param mean: the pose ``(x, y, theta)`` (m, m, rad) to take the deviations from; by
            default :meth:`mean`.

        Two-pass (the mean first, then the sums of products of the deviations from it), so a
        cloud far from the origin keeps an accurate covariance. This pass runs in blocks of
        ``BLOCK_SIZE`` particles on cache-sized scratch and sums each product in float64,
        pairwise within a block and across blocks, with no full-size temporary. ``visit``: as
        for :meth:`mean`.
        """
        if mean is None:
            mean = self.mean(visit)
        center = np.asarray(mean, dtype=np.float64).reshape(3, 1)
        poses = self.poses
        count = poses.shape[0]
        if count <= BLOCK_SIZE:
            with np.errstate(over='ignore', invalid='ignore'):  # an overflowed cloud: inf/NaN
                return _block_covariance(poses, center)
        # per block: the sums of dx dx, dx dy, dx dtheta, dy dy, dy dtheta, dtheta dtheta
        partial = np.empty((6, _block_count(count)))

        def body(index: int, rows: slice) -> None:
            with np.errstate(over='ignore', invalid='ignore'):  # an overflowed cloud: inf/NaN
                sums, at = _run_sums(index, rows.stop - rows.start)
                for row, value in enumerate(_product_sums(poses[rows], center, sums)):
                    partial[row, at] = value
        _visit(visit, body, count)
        with np.errstate(over='ignore', invalid='ignore'):
            total = np.add.reduce(partial, axis=1)
            total /= count
        xx, xy, xt, yy, yt, tt = total.tolist()
        return np.array([[xx, xy, xt], [xy, yy, yt], [xt, yt, tt]])

    def estimate(self, visit: BlockMap = each_block) -> Tuple[FloatArray, FloatArray]:
        """
        Return :meth:`mean` and :meth:`covariance` about it, bit for bit, in one call.

        A cloud of one block takes both in one ``errstate`` (the calls and contexts of a small
        cloud's estimate cost more than its arithmetic); larger ones as the two methods.
        """
        poses = self.poses
        if poses.shape[0] <= BLOCK_SIZE and poses.flags.c_contiguous:
            with np.errstate(over='ignore', invalid='ignore'):  # an overflowed cloud: inf/NaN
                mean = _block_mean(poses)
                return mean, _block_covariance(poses, mean.reshape(3, 1))
        mean = self.mean(visit)
        return mean, self.covariance(mean, visit)


def _offset_and_unit_sums(xy: npt.NDArray[np.complex128], origin: complex,
                          heading: FloatArray, sums: Callable[[npt.NDArray[Any]], Any]
                          ) -> Tuple[Any, Any]:
    """Return ``sums`` of the ``(x, y)`` offsets from ``origin`` and of ``exp(i heading)``."""
    offsets = np.subtract(xy, origin, out=scratch('estimate_offsets', xy.shape[0],
                                                  np.complex128))
    return sums(offsets), sums(_run_unit_vectors(heading))


def _mean_pose(origin: complex, offset_sum: complex, unit_sum: complex,
               count: int) -> FloatArray:
    """Return the mean pose from the summed offsets and unit vectors of ``count`` poses."""
    offset = offset_sum / count
    sin_mean = unit_sum.imag / count
    cos_mean = unit_sum.real / count
    theta = math.atan2(sin_mean, cos_mean) if (sin_mean or cos_mean) else 0.0
    return np.array([origin.real + offset.real, origin.imag + offset.imag, theta])


def _product_sums(poses: FloatArray, center: FloatArray,
                  sums: Callable[[npt.NDArray[Any]], Any]) -> Sequence[Any]:
    """
    Return ``sums`` of dx dx, dx dy, dx dtheta, dy dy, dy dtheta, dtheta dtheta about ``center``.

    ``poses``: one run of rows; ``center`` (3, 1); the heading deviations wrapped.
    """
    size = poses.shape[0]
    deviations = scratch('estimate_deviations', (3, size))
    np.subtract(poses.T, center, out=deviations)  # contiguous rows
    dx, dy, dtheta = deviations
    wrap_into(dtheta, dtheta)  # wrap_angle, bit for bit
    if sums is np.add.reduce and size <= _ONE_CALL_PRODUCTS:
        # a small block: the nine products in one call and their sums in another (each row's
        # pairwise sum, the bits of the six one by one below)
        products = scratch('estimate_products', (3, 3, size))
        np.multiply(deviations[:, None, :], deviations[None, :, :], out=products)
        one_call: List[float] = np.add.reduce(products.reshape(9, size),
                                              axis=1)[_UPPER_TRIANGLE].tolist()
        return one_call
    # one product at a time into one buffer: fewer bytes through the cache than all six at
    # once, which measured slower
    product = scratch('estimate_product', size)
    return [sums(np.square(dx, out=product)), sums(np.multiply(dx, dy, out=product)),
            sums(np.multiply(dx, dtheta, out=product)), sums(np.square(dy, out=product)),
            sums(np.multiply(dy, dtheta, out=product)), sums(np.square(dtheta, out=product))]


def _block_mean(poses: FloatArray) -> FloatArray:
    """
    :meth:`ParticleSet.mean` of at most :data:`BLOCK_SIZE` C-contiguous poses, bit for bit.

    The caller sets the ``errstate``. The block's sums are the method's; its reduction across
    the one block's sums is ``0 + sum`` (numpy's pairwise sum starts from 0: a -0 becomes 0).
    """
    xy = xy_view(poses)
    assert xy is not None  # a C-contiguous (N, 3) array has complex-viewable rows
    origin = complex(xy[0])
    offset_sum, unit_sum = _offset_and_unit_sums(xy, origin, poses[:, 2], np.add.reduce)
    return _mean_pose(origin, complex(offset_sum) + 0j, complex(unit_sum) + 0j, poses.shape[0])


def _block_covariance(poses: FloatArray, center: FloatArray) -> FloatArray:
    """
    :meth:`ParticleSet.covariance` of at most :data:`BLOCK_SIZE` poses about ``center`` (3, 1).

    Bit for bit (the caller sets the ``errstate``): the method's block sums, then ``0 + sum``
    as its reduction across the one block, divided by ``N``.
    """
    size = poses.shape[0]
    xx, xy, xt, yy, yt, tt = ((0.0 + float(value)) / size
                              for value in _product_sums(poses, center, np.add.reduce))
    return np.array([[xx, xy, xt], [xy, yy, yt], [xt, yt, tt]])
