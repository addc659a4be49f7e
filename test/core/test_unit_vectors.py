"""
The heading trigonometry of every sampler and estimate: ``_kernels.unit_vectors``, ``unit_steps``.

Bounds, from their docstrings (U = 2^-53, so half a float64 spacing below 1 is U / 2): each of
cos h and sin h errs from the exact value by at most U / 2 (the table entry, correctly rounded)
+ U / 2 (the final difference T - T D) + 1e-17 (the Taylor truncation |r|^5 / 120 < 7.4e-18
for |r| <= 2^-10 and the roundings of the small T D, |D| < 0.001: below 1e-18): UNIT_BOUND.
glibc's cos and sin err by under one float64 spacing (U below 1; checked here against 60-digit
sums), so ours and libm's differ by at most UNIT_BOUND + LIBM_BOUND. A step ``L exp(i h)`` with
the length folded in before the table's product errs by at most STEP_BOUND |L|: U |L| each for
the rounding of L cos r, of the larger product and of the sum, U |L| / 2 for the table entry.
"""

from decimal import Context, Decimal, localcontext
import math

import numpy as np

from motion_model_ros.core import _kernels
from motion_model_ros.core._kernels import (advance_positions, BLOCK_SIZE, unit_steps,
                                            unit_table, unit_vectors)

U = 2.0 ** -53
UNIT_BOUND = U + 1e-17
LIBM_BOUND = U
STEP_BOUND = 3.5 * U + 1e-17
GRID = 2.0 ** -_kernels._GRID_BITS
LIMIT = _kernels._TABLE_HALF * GRID  # 16 rad: the table's last entry


def exact_cos_sin(angle: float):
    """Return cos and sin of the double ``angle`` to about 1e-50 (60-digit Taylor sums)."""
    with localcontext(Context(prec=60)):
        x = Decimal(angle)  # exact: the double's value
        parts = [Decimal(0), Decimal(0)]
        term, order = Decimal(1), 0
        while order < 4 or abs(term) > Decimal(10) ** -70:
            parts[order % 2] += term if order % 4 < 2 else -term
            order += 1
            term = term * x / order
        return parts


def edge_headings():
    """Headings where the reduction or the table could slip: ties, +-pi, zeros, the table end."""
    ties = (np.arange(-20, 21) + 0.5) * GRID  # h / g halfway between integers
    return np.concatenate([
        ties, ties + 3.0, [math.pi, -math.pi, math.nextafter(math.pi, 0.0),
                           math.nextafter(-math.pi, 0.0), math.pi / 2, -math.pi / 2, 0.0, -0.0,
                           1e-300, -5e-324, 5e-324, 2.0 ** -9, -(2.0 ** -8), LIMIT, -LIMIT,
                           LIMIT + GRID / 2, -LIMIT - GRID / 2]])


def test_table_entries_are_correctly_rounded():
    """exp(i k g): each checked entry the double nearest the exact value; k < 0 the conjugates."""
    table = unit_table()
    half = _kernels._TABLE_HALF
    assert table.shape == (2 * half + 1,)
    assert table[half] == 1.0
    assert np.array_equal(table[:half], np.conj(table[:half:-1]))
    for k in list(range(0, half + 1, 7)) + [half]:
        cos_k, sin_k = exact_cos_sin(k * GRID)
        assert table[half + k].real == float(cos_k) and table[half + k].imag == float(sin_k), k
    angles = np.arange(-half, half + 1) * GRID
    assert np.max(np.abs(table.real - np.cos(angles))) <= LIBM_BOUND
    assert np.max(np.abs(table.imag - np.sin(angles))) <= LIBM_BOUND


def largest_error(values, exact) -> float:
    """Return max |value - exact| over pairs, each difference taken exactly (in Decimal)."""
    with localcontext(Context(prec=60)):
        return float(max(abs(Decimal(float(value)) - reference)
                         for value, reference in zip(values, exact)))


def test_unit_vectors_within_bound_of_exact():
    """Random headings in the table's range and the edges: within UNIT_BOUND; libm within U."""
    rng = np.random.default_rng(60)
    heading = np.concatenate([rng.uniform(-LIMIT, LIMIT, 1500), rng.uniform(-0.02, 0.02, 200),
                              edge_headings()])
    unit = unit_vectors(heading).copy()
    exact_cos, exact_sin = zip(*(exact_cos_sin(h) for h in heading))
    assert largest_error(unit.real, exact_cos) <= UNIT_BOUND
    assert largest_error(unit.imag, exact_sin) <= UNIT_BOUND
    assert largest_error(np.cos(heading), exact_cos) <= LIBM_BOUND
    assert largest_error(np.sin(heading), exact_sin) <= LIBM_BOUND
    assert unit_vectors(np.array([-0.0, 5e-324, 1e-300]))[1:].imag.tolist() == [5e-324, 1e-300]
    # the step (from the origin, so the position is the step itself), and a scalar length
    length = rng.uniform(-3.0, 3.0, heading.shape[0])
    poses = np.zeros((heading.shape[0], 3))
    advance_positions(poses, poses, heading, length, fast_trig=False)
    scalar = unit_steps(heading, -0.7).copy()
    with localcontext(Context(prec=60)):
        for steps, lengths in ((poses[:, 0] + 1j * poses[:, 1], length),
                               (scalar, np.full(heading.shape[0], -0.7))):
            for part, exact in ((steps.real, exact_cos), (steps.imag, exact_sin)):
                relative = max(abs(Decimal(float(step)) - Decimal(float(scale)) * reference)
                               / abs(Decimal(float(scale)))
                               for step, scale, reference in zip(part, lengths, exact))
                assert float(relative) <= STEP_BOUND


def test_unit_vectors_match_libm_on_dense_grids():
    """2 * 10^6 grid headings over +-16 rad, random ones, unwrapped sums: within both bounds."""
    rng = np.random.default_rng(61)
    heading = np.concatenate([np.linspace(-LIMIT, LIMIT, 2_000_001),
                              rng.uniform(-math.pi, math.pi, 200_000), edge_headings(),
                              rng.uniform(-math.pi, math.pi, 50_000)
                              + rng.uniform(-math.pi, math.pi, 50_000)])  # theta + a turn
    unit = unit_vectors(heading)
    assert np.max(np.abs(unit.real - np.cos(heading))) <= UNIT_BOUND + LIBM_BOUND
    assert np.max(np.abs(unit.imag - np.sin(heading))) <= UNIT_BOUND + LIBM_BOUND
    # strided input (a pose column), as the estimate passes it
    poses = np.zeros((BLOCK_SIZE + 3, 3))
    poses[:, 2] = rng.uniform(-math.pi, math.pi, BLOCK_SIZE + 3)
    strided = unit_vectors(poses[:, 2]).copy()
    assert np.array_equal(strided, unit_vectors(poses[:, 2].copy()))


def test_blocks_beyond_the_table_take_libm():
    """One heading beyond 16 rad (or NaN, inf) sends its call to np.cos / np.sin, bit for bit."""
    inside = np.array([LIMIT + GRID / 2, 1.0, -2.0])  # the tie rounds to k = K: still inside
    assert np.max(np.abs(unit_vectors(inside).real - np.cos(inside))) <= UNIT_BOUND + LIBM_BOUND
    for outlier in (math.nextafter(LIMIT + GRID / 2, 20.0), -17.0, 1e5, -1e10, 2.0 ** 44,
                    -(2.0 ** 60), 1e300, -1e300):
        heading = np.array([1.0, outlier, -2.0])
        unit = unit_vectors(heading)
        assert np.array_equal(unit.real, np.cos(heading)), outlier
        assert np.array_equal(unit.imag, np.sin(heading)), outlier
    with np.errstate(invalid='ignore'):
        unit = unit_vectors(np.array([math.nan, 1.0, math.inf, -math.inf]))
    assert np.all(np.isnan(unit[[0, 2, 3]].real)) and np.all(np.isnan(unit[[0, 2, 3]].imag))
    assert unit[1] == complex(math.cos(1.0), math.sin(1.0))
    assert unit_vectors(np.empty(0)).shape == (0,)


def test_fast_trig_within_documented_error():
    """float32 cosine and sine: below 1e-6 for headings up to 2 pi (the docstring's claim)."""
    heading = np.linspace(-2 * math.pi, 2 * math.pi, 1_000_001)
    unit = unit_vectors(heading, fast_trig=True)
    assert np.max(np.abs(unit.real - np.cos(heading))) < 1e-6
    assert np.max(np.abs(unit.imag - np.sin(heading))) < 1e-6


def test_long_arrays_are_computed_block_by_block_with_the_same_bits():
    """More than BLOCK_SIZE headings: each block as on its own, the last one partial."""
    rng = np.random.default_rng(62)
    count = 2 * BLOCK_SIZE + 5
    heading = rng.uniform(-math.pi, math.pi, count)
    heading[BLOCK_SIZE + 7] = 40.0  # this block alone takes libm
    length = rng.uniform(0.1, 0.3, count)
    whole = unit_vectors(heading).copy()
    steps = unit_steps(heading, length).copy()
    scalar_steps = unit_steps(heading, 0.25).copy()
    for start in range(0, count, BLOCK_SIZE):
        rows = slice(start, min(start + BLOCK_SIZE, count))
        assert np.array_equal(whole[rows], unit_vectors(heading[rows]))
        assert np.array_equal(steps[rows], unit_steps(heading[rows], length[rows]))
        assert np.array_equal(scalar_steps[rows], unit_steps(heading[rows], 0.25))
    middle = slice(BLOCK_SIZE, 2 * BLOCK_SIZE)
    assert np.array_equal(whole[middle].real, np.cos(heading[middle]))
