"""Per-pixel stereo confidence as a probability of a correct disparity.

The matcher's raw score is the **local consistency** of one SGBM disparity map over a
``window`` x ``window`` neighbourhood:

    c = c_smooth * c_support,   c_smooth = 1 / (1 + var_w(d) / s^2),   c_support = n_w / window^2

(``var_w`` the variance of the valid disparities in the window, ``n_w`` their number, ``s`` the
``smoothness_scale_px``): SGBM errs at depth discontinuities (edge fattening) and in small
isolated blobs, where the window's disparities spread or thin out.

The score ranks errors well but is no probability (on Middlebury a pixel with ``c`` near 0 is
still right 60 % of the time). :class:`ConfidenceCalibration` maps it to ``P(|d - d_true| <= 2 px)``
with a monotone table fitted by isotonic regression (``scipy.optimize.isotonic_regression``) of
the correctness of pixels binned by score; :func:`reliability` gives the reliability curve
(predicted vs observed share correct per bin) and the expected calibration error.

>>> cal = ConfidenceCalibration(knots=(0.0, 1.0), probability=(0.6, 0.99))
>>> [round(float(p), 3) for p in cal(np.array([0.0, 0.5, 1.0], np.float32))]  # 0 = invalid stays 0
[0.0, 0.795, 0.99]
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import isotonic_regression

__all__ = ["ConfidenceCalibration", "local_consistency", "reliability", "CORRECT_THRESHOLD_PX"]

#: A disparity within this many pixels of the truth is correct (Middlebury's "bad 2.0").
CORRECT_THRESHOLD_PX = 2.0
#: Fewest pixels a score bin needs to enter the isotonic fit.
_MIN_BIN_PIXELS = 50


def local_consistency(disparity_px: NDArray[np.float32], *, window_px: int, smoothness_scale_px: float
                      ) -> NDArray[np.float32]:
    """``c_smooth * c_support`` (module doc) in (0, 1] where the disparity is finite, 0 elsewhere.

    >>> d = np.full((5, 5), 10.0, np.float32)
    >>> float(local_consistency(d, window_px=3, smoothness_scale_px=1.0)[2, 2])
    1.0
    """
    ok = np.isfinite(disparity_px)
    okf = ok.astype(np.float32)
    dz = np.where(ok, disparity_px, 0.0).astype(np.float32)
    win = (window_px, window_px)

    def box(x):
        return cv2.boxFilter(x, cv2.CV_32F, win, normalize=False, borderType=cv2.BORDER_CONSTANT)

    n = box(okf)
    n_safe = np.maximum(n, 1.0)
    mean = box(dz) / n_safe
    var = np.maximum(box(dz * dz) / n_safe - mean * mean, 0.0)
    c = n / np.float32(window_px * window_px) / (1.0 + var / np.float32(smoothness_scale_px**2))
    return np.where(ok, c, 0.0).astype(np.float32)


@dataclass(frozen=True)
class ConfidenceCalibration:
    """Monotone piecewise-linear map from the raw score to ``P(correct)``.

    knots : increasing raw scores in [0, 1] (first 0, last 1).
    probability : ``P(correct)`` at each knot, non-decreasing, in (0, 1].
    """

    knots: tuple[float, ...]
    probability: tuple[float, ...]

    def __post_init__(self) -> None:
        k = np.asarray(self.knots, dtype=np.float64)
        p = np.asarray(self.probability, dtype=np.float64)
        if k.ndim != 1 or k.size < 2 or k.shape != p.shape:
            raise ValueError(f"knots and probability must be equal-length sequences of >= 2 numbers, "
                             f"got {k.shape}, {p.shape}")
        if k[0] != 0.0 or k[-1] != 1.0 or np.any(np.diff(k) <= 0):
            raise ValueError(f"knots must increase from 0 to 1, got {self.knots}")
        if np.any(np.diff(p) < 0) or not (np.all(p > 0) and np.all(p <= 1)):
            raise ValueError(f"probability must be non-decreasing in (0, 1], got {self.probability}")
        object.__setattr__(self, "knots", tuple(float(v) for v in k))
        object.__setattr__(self, "probability", tuple(float(v) for v in p))

    def __call__(self, score: NDArray[np.float32]) -> NDArray[np.float32]:
        """``P(correct)`` (float32) of raw scores; 0 stays 0 (an invalid pixel has no probability)."""
        s = np.asarray(score, dtype=np.float32)
        p = np.interp(s, np.asarray(self.knots, np.float32), np.asarray(self.probability, np.float32))
        return np.where(s > 0, p, 0.0).astype(np.float32)

    @classmethod
    def fit(cls, score: ArrayLike, correct: ArrayLike, *, knots: ArrayLike) -> "ConfidenceCalibration":
        """Isotonic fit of ``correct`` (bool per pixel) on ``score``: the share correct of the pixels
        between the midpoints around each knot, made non-decreasing (weights = pixel counts)."""
        s = np.asarray(score, dtype=np.float64).ravel()
        y = np.asarray(correct, dtype=bool).ravel()
        k = np.asarray(knots, dtype=np.float64)
        if s.shape != y.shape or s.size == 0:
            raise ValueError(f"score and correct must be non-empty and the same size, got {s.size}, {y.size}")
        edges = np.concatenate([[-np.inf], 0.5 * (k[1:] + k[:-1]), [np.inf]])
        idx = np.digitize(s, edges) - 1
        counts = np.bincount(idx, minlength=k.size).astype(np.float64)
        hits = np.bincount(idx, weights=y, minlength=k.size)
        use = counts >= _MIN_BIN_PIXELS
        if use.sum() < 2:
            raise ValueError("too few pixels per score bin to fit a calibration")
        fitted = isotonic_regression(hits[use] / counts[use], weights=counts[use], increasing=True).x
        p = np.interp(k, k[use], fitted)
        return cls(knots=tuple(k), probability=tuple(np.clip(p, 1e-3, 1.0)))


def reliability(probability: ArrayLike, correct: ArrayLike, *, n_bins: int = 10
                ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int64], float]:
    """Reliability curve: per bin of predicted probability (equal width on [0, 1]) the mean
    prediction, the observed share correct and the pixel count (empty bins: NaN, 0), and the
    expected calibration error ``sum_b n_b |pred_b - obs_b| / n``.

    >>> pred, obs, n, ece = reliability([0.9, 0.9, 0.9, 0.9], [True, True, True, False], n_bins=2)
    >>> pred[1].round(2), obs[1], int(n[1]), round(ece, 2)
    (np.float64(0.9), np.float64(0.75), 4, 0.15)
    """
    p = np.asarray(probability, dtype=np.float64).ravel()
    y = np.asarray(correct, dtype=bool).ravel()
    idx = np.minimum((p * n_bins).astype(np.int64), n_bins - 1)
    n = np.bincount(idx, minlength=n_bins)
    with np.errstate(invalid="ignore", divide="ignore"):
        pred = np.bincount(idx, weights=p, minlength=n_bins) / n
        obs = np.bincount(idx, weights=y, minlength=n_bins) / n
    ece = float(np.nansum(n * np.abs(pred - obs)) / max(1, n.sum()))
    return pred, obs, n, ece
