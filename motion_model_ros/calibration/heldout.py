"""Held-out evaluation: each interval scored by a fit that did not see its block."""

from dataclasses import dataclass
import math
from typing import Dict, Sequence, Tuple

import numpy as np

from .fit import ALPHA_MIN, AlphaFit, fit_alphas, NAV2_DEFAULT_ALPHA
from .intervals import KINDS
from .problem import interval_log_likelihood, noise_statistic, NoiseProblem, region_threshold
from .settings import CalibrationSettings


@dataclass
class HeldOut:
    """
    Cross-validated evaluation: each interval scored by a fit that did not see its block.

    Per interval: ``log_likelihood`` (fitted) and ``nav2_log_likelihood`` (all alphas 0.2),
    ``statistic`` / ``nav2_statistic`` (see :func:`noise_statistic`), ``errors`` and predicted
    standard deviations ``spread`` ``(n, 3)`` (fitted), ``kinds`` (see :func:`classify_motion`).
    ``coverage[name][kind][level] = (fraction inside, intervals)`` for ``name`` in
    ``('fitted', 'nav2')``, ``kind`` in :data:`KINDS` + ``'all'``.
    """

    log_likelihood: np.ndarray
    nav2_log_likelihood: np.ndarray
    statistic: np.ndarray
    nav2_statistic: np.ndarray
    errors: np.ndarray
    spread: np.ndarray
    nav2_spread: np.ndarray
    kinds: np.ndarray
    coverage: Dict[str, Dict[str, Dict[float, Tuple[float, int]]]]
    folds: int


def _assign_folds(n: int, folds: int, block_length: int, seed: int) -> np.ndarray:
    block_length = max(1, min(block_length, n // (2 * folds) if n >= 2 * folds else 1))
    blocks = np.arange(n) // block_length
    n_blocks = int(blocks[-1]) + 1 if n else 0
    order = np.random.default_rng(seed).permutation(n_blocks)
    return (order % folds)[blocks]


def _coverage_table(statistic: np.ndarray, kinds: np.ndarray, distribution: str,
                    levels: Sequence[float]) -> Dict[str, Dict[float, Tuple[float, int]]]:
    table: Dict[str, Dict[float, Tuple[float, int]]] = {}
    for kind_index, kind in enumerate(KINDS + ('all',)):
        mask = np.ones(kinds.shape, bool) if kind == 'all' else kinds == kind_index
        count = int(np.count_nonzero(mask))
        table[kind] = {}
        for level in levels:
            inside = statistic[mask] <= region_threshold(distribution, level)
            table[kind][level] = (float(np.mean(inside)) if count else math.nan, count)
    return table


def cross_validate(problem: NoiseProblem, fit: AlphaFit, kinds: np.ndarray,
                   settings: CalibrationSettings) -> HeldOut:
    """
    Held-out evaluation of ``fit``'s procedure: refit on all but one fold of contiguous blocks.

    Each fold's fit starts from the full fit's alphas (one start, no uncertainty); the held-out
    intervals get that fold's alphas.
    """
    n = len(problem)
    folds = min(settings.folds, max(2, n // max(problem.n_alphas, 1)))
    assignment = _assign_folds(n, folds, settings.block_length, settings.seed)
    distribution = fit.distribution
    alphas_per_interval = np.empty((n, problem.n_alphas))
    for fold in range(folds):
        test = assignment == fold
        train = ~test
        if not np.any(test):
            continue
        part = fit_alphas(problem.subset(train), distribution, robust=settings.robust,
                          starts=[np.maximum(fit.alphas, ALPHA_MIN)], uncertainty=False,
                          max_outlier_fraction=settings.max_outlier_fraction)
        alphas_per_interval[test] = part.alphas
    variances = problem.variances(alphas_per_interval)
    log_likelihood = interval_log_likelihood(problem, alphas_per_interval, distribution)
    statistic = noise_statistic(problem, alphas_per_interval)
    nav2 = np.full(problem.n_alphas, NAV2_DEFAULT_ALPHA)
    nav2_statistic = noise_statistic(problem, nav2)
    coverage = {
        'fitted': _coverage_table(statistic, kinds, distribution, settings.levels),
        'nav2': _coverage_table(nav2_statistic, kinds, distribution, settings.levels),
    }
    return HeldOut(
        log_likelihood=log_likelihood,
        nav2_log_likelihood=interval_log_likelihood(problem, nav2, distribution),
        statistic=statistic, nav2_statistic=nav2_statistic, errors=problem.errors.copy(),
        spread=np.sqrt(variances), nav2_spread=np.sqrt(problem.variances(nav2)),
        kinds=kinds.copy(), coverage=coverage, folds=folds)
