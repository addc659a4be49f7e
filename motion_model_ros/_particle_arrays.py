"""Small array helpers shared by the two motion models (private)."""

import numpy as np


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


def add_to_column(x_prev: np.ndarray, out: np.ndarray, column: int, step: np.ndarray) -> None:
    """Set ``out[:, column] = x_prev[:, column] + step`` (also when ``out is x_prev``)."""
    if out is x_prev:
        out[:, column] += step
    else:
        np.add(x_prev[:, column], step, out=out[:, column])


def combine_log_terms(terms) -> np.ndarray:
    """Sum log-densities of independent error variables.

    A Dirac component (zero variance) evaluated off its support is ``-inf`` and zeroes the
    product even when another Dirac is ``+inf`` on its support (``inf - inf`` is not NaN here).
    """
    with np.errstate(invalid='ignore'):
        total = np.asarray(sum(terms))
        impossible = np.zeros(total.shape, dtype=bool)
        for term in terms:
            impossible |= np.asarray(term) == -np.inf
    return np.where(impossible, -np.inf, total)
