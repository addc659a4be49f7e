"""
Zero-mean error variables of variance ``b2`` (Tables 5.2 and 5.4), vectorised and ROS-free.

``b2`` is a **variance**, not a standard deviation. All samplers here are scale families:
a draw of variance ``b2`` is ``sqrt(b2)`` times a standardised draw of variance 1, which is
how the motion models draw all their noise in one whole-array call.

``'student_t:<nu>'`` (:func:`student_t`) is a heavy-tailed Student-t with ``nu > 2`` degrees of
freedom, **scaled to variance** ``b2`` (so the alphas keep their meaning, and ``nu -> inf``
gives the normal): ``e = sqrt(b2 (nu - 2) / nu) T_nu``, density

    p(a) = Gamma((nu + 1) / 2) / (Gamma(nu / 2) sqrt(pi (nu - 2) b2))
           (1 + a^2 / ((nu - 2) b2))^(-(nu + 1) / 2).

The motion models draw the three error variables of a particle with **one** shared mixing
variable, ``e_k = sqrt(b2_k) z_k sqrt((nu - 2) / w)``, ``z ~ N(0, I)``, ``w ~ chi2(nu)``: a
multivariate t (:func:`log_prob_student_t_joint`), whose image under the linearised motion is
again a multivariate t in pose space (what the calibration fits). Each variable's marginal is
the univariate t above.

``b2 = 0`` is legal everywhere (a robot that does not move): samplers return exact zeros,
densities are a Dirac (``+inf`` at ``a == 0``, ``0`` elsewhere), log-densities
``+inf`` / ``-inf``; no warning and no NaN. A negative or NaN ``b2`` raises ``ValueError``.
"""

import math
from typing import Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

#: ``'normal'``: exact Gaussian (numpy's ziggurat), the default for sampling;
#: ``'normal_12'``: the book's sum of 12 uniforms (sampling only; its density is the Gaussian);
#: ``'triangular'``: the triangular distribution of Tables 5.2 and 5.4;
#: ``'student_t:<nu>'``: the variance-matched Student-t (module docstring, :func:`student_t`).
DISTRIBUTIONS = ('normal', 'normal_12', 'triangular')
#: The prefix of a Student-t distribution name; the degrees of freedom follow the colon.
STUDENT_T = 'student_t'

FloatArray = npt.NDArray[np.float64]
#: What the functions here take: a float or an array of them.
ArrayLike = npt.ArrayLike
#: What they return: a Python float for scalar input, else an array.
FloatOrArray = Union[float, FloatArray]
Size = Union[None, int, Tuple[int, ...]]

_SQRT6 = math.sqrt(6.0)
_LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)


def student_t(dof: float) -> str:
    """Return the distribution name of a variance-matched Student-t with ``dof > 2``."""
    name = f'{STUDENT_T}:{float(dof)!r}'
    check_distribution(name)
    return name


def student_t_dof(distribution: str) -> Optional[float]:
    """Return the degrees of freedom of a ``'student_t:<nu>'`` name, None for the others."""
    if not distribution.startswith(STUDENT_T + ':'):
        return None
    try:
        dof = float(distribution[len(STUDENT_T) + 1:])
    except ValueError:
        dof = math.nan
    if not (math.isfinite(dof) and dof > 2.0):
        raise ValueError(f'Student-t degrees of freedom must be a finite number > 2 (its '
                         f'variance is infinite at 2 and below), got {distribution!r}')
    return dof


def check_distribution(distribution: str) -> str:
    """Return ``distribution`` if it names a known noise distribution, else raise ValueError."""
    if not isinstance(distribution, str) or (
            distribution not in DISTRIBUTIONS and student_t_dof(distribution) is None):
        raise ValueError(
            f'unknown noise distribution {distribution!r}; expected one of {DISTRIBUTIONS} '
            f"or 'student_t:<nu>' with nu > 2")
    return distribution


def _variance(b2: ArrayLike, allow_nan: bool = False) -> FloatArray:
    variance = np.asarray(b2, dtype=np.float64)
    bad = variance < 0.0 if allow_nan else ~(variance >= 0.0)  # the second also catches NaN
    if np.any(bad):
        raise ValueError('variance b2 must be >= 0 and not NaN')
    return variance


def _dirac(a: FloatArray) -> FloatArray:
    """Log-density of a zero-variance error: +inf at 0, -inf elsewhere, NaN for NaN."""
    return np.where(a == 0.0, np.inf, np.where(np.isnan(a), np.nan, -np.inf))


def _scalar_or_array(result: FloatArray) -> FloatOrArray:
    return float(result) if result.ndim == 0 else result


# --- Table 5.2: densities -------------------------------------------------------------------

def prob_normal_distribution(a: ArrayLike, b2: ArrayLike) -> FloatOrArray:
    """
    Density of ``a`` under a zero-mean normal of variance ``b2`` (Table 5.2, line 2).

    ``exp(-a^2 / (2 b2)) / sqrt(2 pi b2)``; broadcasts over ``a`` and ``b2``.
    """
    return _scalar_or_array(np.exp(np.asarray(log_prob_normal_distribution(a, b2))))


def prob_triangular_distribution(a: ArrayLike, b2: ArrayLike) -> FloatOrArray:
    """
    Density of ``a`` under a zero-mean triangular of variance ``b2`` (Table 5.2, line 4).

    ``max(0, 1 / (sqrt(6) b) - |a| / (6 b2))`` with ``b = sqrt(b2)``; support
    ``(-sqrt(6) b, sqrt(6) b)``. Broadcasts over ``a`` and ``b2``.
    """
    return _scalar_or_array(np.exp(np.asarray(log_prob_triangular_distribution(a, b2))))


def log_prob_normal_distribution(a: ArrayLike, b2: ArrayLike) -> FloatOrArray:
    """Natural log of :func:`prob_normal_distribution`, without underflow."""
    return _scalar_or_array(_log_normal(np.asarray(a, dtype=np.float64), _variance(b2)))


def log_prob_triangular_distribution(a: ArrayLike, b2: ArrayLike) -> FloatOrArray:
    """Natural log of :func:`prob_triangular_distribution` (``-inf`` outside the support)."""
    return _scalar_or_array(_log_triangular(np.asarray(a, dtype=np.float64), _variance(b2)))


def _log_normal(a: FloatArray, b2: FloatArray) -> FloatArray:
    with np.errstate(divide='ignore', invalid='ignore', over='ignore'):
        result = -0.5 * a * a / b2 - 0.5 * np.log(b2) - _LOG_SQRT_2PI
        degenerate = b2 == 0.0
        if np.any(degenerate):
            result = np.where(degenerate, _dirac(a), result)
    return result


def _log_triangular(a: FloatArray, b2: FloatArray) -> FloatArray:
    b = np.sqrt(b2)
    with np.errstate(divide='ignore', invalid='ignore', over='ignore'):
        density = np.maximum(0.0, 1.0 / (_SQRT6 * b) - np.abs(a) / (6.0 * b2))
        result = np.log(density)
        degenerate = b2 == 0.0
        if np.any(degenerate):
            result = np.where(degenerate, _dirac(a), result)
        result = np.where(np.isnan(a) | np.isnan(b2), np.nan, result)
    return result


def _log_student(a: FloatArray, b2: FloatArray, dof: float) -> FloatArray:
    """Univariate variance-matched Student-t log-density (module docstring)."""
    spread = dof - 2.0
    constant = math.lgamma(0.5 * (dof + 1.0)) - math.lgamma(0.5 * dof) \
        - 0.5 * math.log(math.pi * spread)
    with np.errstate(divide='ignore', invalid='ignore', over='ignore'):
        result = constant - 0.5 * np.log(b2) - 0.5 * (dof + 1.0) * np.log1p(a * a / (spread * b2))
        degenerate = b2 == 0.0
        if np.any(degenerate):
            result = np.where(degenerate, _dirac(a), result)
    return result


def log_prob_student_t_joint(errors: Sequence[ArrayLike], b2: Sequence[ArrayLike],
                             dof: float) -> FloatOrArray:
    """
    Log-density of errors drawn with one shared mixing variable (the models' Student-t).

    With ``d`` the number of variables of nonzero variance (the others are Diracs: ``-inf``
    unless their error is 0), ``c = nu - 2`` and ``q = sum_k a_k^2 / (c b2_k)``:

        log p = lgamma((nu + d) / 2) - lgamma(nu / 2) - d/2 log(pi c) - 1/2 sum log b2_k
                - (nu + d) / 2 log(1 + q),

    the multivariate t of covariance ``diag(b2)``; ``d = 1`` is :func:`log_prob`'s univariate
    t. NaN in an error or a variance gives NaN. Broadcasts over the arrays.
    """
    spread = dof - 2.0
    a = [np.asarray(value, dtype=np.float64) for value in errors]
    v = [_variance(value, allow_nan=True) for value in b2]
    shape = np.broadcast_shapes(*(x.shape for x in a + v))
    dims = np.zeros(shape)
    q = np.zeros(shape)
    log_det = np.zeros(shape)
    impossible = np.zeros(shape, dtype=bool)
    undefined = np.zeros(shape, dtype=bool)
    with np.errstate(divide='ignore', invalid='ignore', over='ignore'):
        for error, variance in zip(a, v):
            live = variance > 0.0
            dims = dims + live
            q = q + np.where(live, error * error / (spread * np.where(live, variance, 1.0)), 0.0)
            log_det = log_det + np.where(live, np.log(np.where(live, variance, 1.0)), 0.0)
            impossible |= (variance == 0.0) & (error != 0.0)
            undefined |= np.isnan(error) | np.isnan(variance)
        constants = np.array([math.lgamma(0.5 * (dof + d)) - math.lgamma(0.5 * dof)
                              - 0.5 * d * math.log(math.pi * spread)
                              for d in range(len(a) + 1)])
        result = constants[dims.astype(np.intp)] - 0.5 * log_det \
            - 0.5 * (dof + dims) * np.log1p(q)
        result = np.where(dims == 0, np.inf, result)  # every variable a Dirac, all on target
    return _scalar_or_array(np.where(undefined, np.nan,
                                     np.where(impossible, -np.inf, result)))


def log_prob(a: ArrayLike, b2: ArrayLike, distribution: str = 'normal') -> FloatOrArray:
    """
    Log-density of ``a`` under the named distribution with variance ``b2``.

    ``'normal_12'`` is evaluated as the Gaussian it approximates. Unlike the Table 5.2
    functions, a NaN ``b2`` is accepted and gives NaN: the motion models compute variances
    from hypothesised poses, and a NaN pose must give a NaN density, not an exception.
    """
    error = np.asarray(a, dtype=np.float64)
    variance = _variance(b2, allow_nan=True)
    if check_distribution(distribution) == 'triangular':
        return _scalar_or_array(_log_triangular(error, variance))
    dof = student_t_dof(distribution)
    if dof is not None:
        result = _log_student(error, variance, dof)
        return _scalar_or_array(np.where(np.isnan(error) | np.isnan(variance), np.nan, result))
    return _scalar_or_array(_log_normal(error, variance))


def prob(a: ArrayLike, b2: ArrayLike, distribution: str = 'normal') -> FloatOrArray:
    """Density of ``a`` under the named distribution with variance ``b2`` (Table 5.2)."""
    if check_distribution(distribution) == 'triangular':
        return prob_triangular_distribution(a, b2)
    if student_t_dof(distribution) is not None:
        _variance(b2)
        return _scalar_or_array(np.exp(np.asarray(log_prob(a, b2, distribution))))
    return prob_normal_distribution(a, b2)


# --- Table 5.4: samplers --------------------------------------------------------------------

def standard_noise(rng: np.random.Generator, distribution: str, shape: Tuple[int, ...],
                   out: Optional[FloatArray] = None) -> FloatArray:
    """
    Draw zero-mean, unit-variance noise of the named distribution, whole-array.

    ``'normal'``: ``rng.standard_normal``. ``'normal_12'``: ``sum of 12 U(0, 1) - 6``, the
    book's approximation, support ``[-6, 6]``. ``'triangular'``: ``sqrt(6) (U + U' - 1)``,
    support ``[-sqrt(6), sqrt(6)]``. ``'student_t:<nu>'``: ``z sqrt((nu - 2) / w)`` with
    ``z`` standard normal and ``w ~ chi2(nu)`` **shared along the first axis** (one per column
    of the models' ``(3, N)`` blocks: a multivariate t per particle; 1-D: independent draws).

    :param out: optional C-contiguous float64 array of ``shape`` to fill (avoids allocation).
    """
    check_distribution(distribution)
    if out is None:
        out = np.empty(shape, dtype=np.float64)
    if distribution == 'normal':
        rng.standard_normal(dtype=np.float64, out=out)
        return out
    dof = student_t_dof(distribution)
    if dof is not None:
        rng.standard_normal(dtype=np.float64, out=out)
        mixing = rng.chisquare(dof, size=out.shape[1:] if out.ndim > 1 else out.shape)
        np.divide(dof - 2.0, mixing, out=mixing)
        np.sqrt(mixing, out=mixing)
        out *= mixing
        return out
    scratch = np.empty_like(out)  # only the book's samplers need a second buffer
    rng.random(dtype=np.float64, out=out)
    if distribution == 'normal_12':
        for _ in range(11):  # 11 more uniforms, whole-array each
            rng.random(dtype=np.float64, out=scratch)
            out += scratch
        out -= 6.0
        return out
    rng.random(dtype=np.float64, out=scratch)
    out += scratch
    out -= 1.0
    out *= _SQRT6
    return out


def _sample(b2: ArrayLike, rng: np.random.Generator, distribution: str,
            size: Size) -> FloatOrArray:
    variance = _variance(b2)
    shape = np.broadcast_shapes(variance.shape,
                                () if size is None else tuple(np.atleast_1d(size)))
    # flat, so that a Student-t's draws are independent (no mixing shared along an axis)
    draws = standard_noise(rng, distribution, (math.prod(shape),)).reshape(shape)
    draws *= np.sqrt(variance)
    return _scalar_or_array(draws)


def sample_normal_distribution(b2: ArrayLike, rng: np.random.Generator,
                               size: Size = None) -> FloatOrArray:
    """
    Book's approximate normal sample of variance ``b2`` (Table 5.4, line 2).

    ``0.5 * sum_{i=1..12} rand(-b, b)``, ``b = sqrt(b2)``: variance exactly ``b2``, support
    ``[-6 b, 6 b]`` (the book's text says ``[-2b, 2b]``, which is wrong). ``size`` draws
    several values; ``b2`` may be an array (one draw per element).
    """
    return _sample(b2, rng, 'normal_12', size)


def sample_triangular_distribution(b2: ArrayLike, rng: np.random.Generator,
                                   size: Size = None) -> FloatOrArray:
    """
    Triangular sample of variance ``b2`` (Table 5.4, line 4).

    ``sqrt(6) / 2 * (rand(-b, b) + rand(-b, b))``, support ``[-sqrt(6) b, sqrt(6) b]``.
    """
    return _sample(b2, rng, 'triangular', size)


def sample_gaussian(b2: ArrayLike, rng: np.random.Generator, size: Size = None) -> FloatOrArray:
    """Exact normal sample of variance ``b2`` (numpy's ``Generator.standard_normal``)."""
    return _sample(b2, rng, 'normal', size)


def sample(b2: ArrayLike, rng: np.random.Generator, distribution: str = 'normal',
           size: Size = None) -> FloatOrArray:
    """Sample zero-mean noise of variance ``b2`` from the named distribution."""
    return _sample(b2, rng, check_distribution(distribution), size)
