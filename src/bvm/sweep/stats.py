"""Summary statistics of a sweep: mean, standard deviation and a seeded bootstrap interval.

The interval is SciPy's bias-corrected and accelerated (BCa) bootstrap of the mean
(``scipy.stats.bootstrap``), seeded, so that the same runs always give the same summary. A
paired comparison bootstraps the mean of the per-seed differences ``b_i - a_i`` (the two
conditions share their seeds, so the seed-to-seed spread common to both cancels).

>>> s = summarise([1.0, 2.0, 3.0, 4.0, 5.0], seed=0)
>>> s.n, s.mean, round(s.sd, 4), s.ci_low < 3.0 < s.ci_high
(5, 3.0, 1.5811, True)
>>> summarise([0.7, 0.7, 0.7]).ci_low, summarise([0.7, 0.7, 0.7]).ci_high
(0.7, 0.7)
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import stats

__all__ = ["Summary", "summarise", "paired_difference", "bootstrap_band", "DEFAULT_CONFIDENCE",
           "DEFAULT_RESAMPLES"]

#: Two-sided coverage of the reported intervals.
DEFAULT_CONFIDENCE = 0.95
#: Bootstrap resamples per interval (SciPy's default).
DEFAULT_RESAMPLES = 9999
_BATCH_VALUES = 4_000_000


@dataclass(frozen=True)
class Summary:
    """``n`` values present (``n_missing`` were None / NaN), their mean, sample standard deviation
    (``ddof=1``; NaN below two values) and the bootstrap interval of the mean (NaN below two)."""

    n: int
    n_missing: int
    mean: float
    sd: float
    ci_low: float
    ci_high: float


def _check(confidence: float, n_resamples: int) -> None:
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must lie in (0, 1), got {confidence}")
    if isinstance(n_resamples, bool) or not isinstance(n_resamples, int) or n_resamples < 100:
        raise ValueError(f"n_resamples must be an integer >= 100, got {n_resamples!r}")


def _present(values: Sequence[float | None] | ArrayLike) -> tuple[NDArray[np.float64], int]:
    raw = [np.nan if v is None else v for v in np.asarray(values, dtype=object).ravel()]
    x = np.asarray(raw, dtype=np.float64)
    ok = np.isfinite(x)
    return x[ok], int(x.size - ok.sum())


def summarise(values: Sequence[float | None] | ArrayLike, *, confidence: float = DEFAULT_CONFIDENCE,
              n_resamples: int = DEFAULT_RESAMPLES, seed: int = 0) -> Summary:
    """Mean, sd and the ``confidence`` BCa bootstrap interval of the mean of ``values``
    (None and NaN are counted as missing and left out)."""
    _check(confidence, n_resamples)
    x, missing = _present(values)
    n = int(x.size)
    if n == 0:
        return Summary(0, missing, math.nan, math.nan, math.nan, math.nan)
    mean = float(x.mean())
    if n == 1:
        return Summary(1, missing, mean, math.nan, math.nan, math.nan)
    lo, hi = bootstrap_band(x[:, None], confidence=confidence, n_resamples=n_resamples, seed=seed)
    return Summary(n, missing, mean, float(x.std(ddof=1)), float(lo[0]), float(hi[0]))


def paired_difference(a: Sequence[float | None], b: Sequence[float | None], *,
                      confidence: float = DEFAULT_CONFIDENCE, n_resamples: int = DEFAULT_RESAMPLES,
                      seed: int = 0) -> Summary:
    """:func:`summarise` of ``b_i - a_i`` over the pairs where both are present (same seeds in
    the same order); ``n_missing`` counts the pairs left out."""
    if len(a) != len(b):
        raise ValueError(f"paired values need equal lengths (one per seed), got {len(a)} and {len(b)}")
    xa = np.array([np.nan if v is None else v for v in a], dtype=np.float64)
    xb = np.array([np.nan if v is None else v for v in b], dtype=np.float64)
    return summarise(xb - xa, confidence=confidence, n_resamples=n_resamples, seed=seed)


def bootstrap_band(samples: ArrayLike, *, confidence: float = DEFAULT_CONFIDENCE,
                   n_resamples: int = DEFAULT_RESAMPLES, seed: int = 0
                   ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Per column of ``samples`` ``(n_runs, n_columns)`` (no NaN, ``n_runs >= 2``): the BCa
    bootstrap interval of the column mean, as ``(low (n_columns,), high (n_columns,))``.

    Columns whose values are all equal get the degenerate interval ``[value, value]`` (BCa is
    undefined there); a curve over time passes one column per step.
    """
    _check(confidence, n_resamples)
    x = np.asarray(samples, dtype=np.float64)
    if x.ndim != 2 or x.shape[0] < 2:
        raise ValueError(f"samples must be (n_runs >= 2, n_columns), got shape {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError("samples must be finite (leave missing runs out first)")
    lo = x[0].copy()
    hi = x[0].copy()
    varies = np.ptp(x, axis=0) > 0
    if varies.any():
        # Resamples per vectorised batch: about 32 MB of float64 at a time, whatever the curve's length.
        kw = dict(n_resamples=n_resamples, confidence_level=confidence, axis=0, vectorized=True,
                  batch=max(1, _BATCH_VALUES // x[:, varies].size))
        with warnings.catch_warnings():
            # A column with one outlier among equal values makes BCa's jackknife degenerate.
            warnings.simplefilter("ignore", stats.DegenerateDataWarning)
            warnings.simplefilter("ignore", RuntimeWarning)  # its acceleration 0 / 0: NaN, handled below
            res = stats.bootstrap((x[:, varies],), np.mean, method="BCa", rng=np.random.default_rng(seed), **kw)
        ci_lo, ci_hi = res.confidence_interval.low, res.confidence_interval.high
        if np.any(~np.isfinite(ci_lo) | ~np.isfinite(ci_hi)):
            pct = stats.bootstrap((x[:, varies],), np.mean, method="percentile", rng=np.random.default_rng(seed), **kw)
            bad = ~np.isfinite(ci_lo) | ~np.isfinite(ci_hi)
            ci_lo = np.where(bad, pct.confidence_interval.low, ci_lo)
            ci_hi = np.where(bad, pct.confidence_interval.high, ci_hi)
        lo[varies], hi[varies] = ci_lo, ci_hi
    return lo, hi
