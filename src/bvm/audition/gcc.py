"""Generalised cross-correlation with the phase transform (GCC-PHAT, Knapp & Carter 1976).

For left/right spectra ``X_L, X_R`` the PHAT-weighted cross-correlation is::

    r(tau) = IDFT[ X_L(f) conj(X_R(f)) / |X_L(f) conj(X_R(f))| ](tau)

and the interaural time difference is the lag of its maximum, positive when the RIGHT ear
leads (``x_L(t) = x_R(t - d)`` gives ``X_L conj(X_R) = |X_R|^2 exp(-i w d)``, a peak at
``tau = +d``). Sub-sample precision: the correlation is evaluated on a lag grid
``upsample`` times finer than the sampling period (zero-padded inverse DFT: band-limited
interpolation), then refined by a parabola through the three samples around the peak.
The front end sums the PHAT cross-spectra of only the time-frequency cells its binaural unit
selected (coherent, loud), which keeps reflections and noise out of the estimate.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray
from scipy import fft as sp_fft

__all__ = ["phat_cross_spectra", "gcc_phat_itd", "gcc_phat", "parabolic_peak"]

#: Lag-grid refinement of the zero-padded inverse DFT.
UPSAMPLE = 8
#: Added to magnitudes before the phase transform.
_TINY = 1e-30


def parabolic_peak(y: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Sub-sample position (relative to index 0) and height of the maximum along the last axis.

    The vertex of the parabola through the maximum and its two neighbours (none at the ends).

    >>> float(parabolic_peak(np.array([0.0, 1.0, 0.5]))[0])
    1.1666666666666667
    """
    i = np.argmax(y, axis=-1)
    n = y.shape[-1]
    i_c = np.clip(i, 1, n - 2)
    ym = np.take_along_axis(y, (i_c - 1)[..., None], -1)[..., 0]
    y0 = np.take_along_axis(y, i_c[..., None], -1)[..., 0]
    yp = np.take_along_axis(y, (i_c + 1)[..., None], -1)[..., 0]
    den = ym - 2.0 * y0 + yp
    with np.errstate(divide="ignore", invalid="ignore"):
        delta = np.where(den < 0, 0.5 * (ym - yp) / den, 0.0)
    delta = np.where((i == i_c), np.clip(delta, -0.5, 0.5), 0.0)
    peak = np.take_along_axis(y, i[..., None], -1)[..., 0]
    return i + delta, peak


def phat_cross_spectra(x: NDArray[np.float64], ends: NDArray[np.int64], n_win: int) -> NDArray[np.complex128]:
    """PHAT cross-spectra ``(n_frames, n_win + 1)`` of Hann frames of ``n_win`` samples ending at ``ends``.

    ``x (2, n)`` row 0 left; frames reaching before the start are zero-padded; each frame is
    transformed with ``2 n_win`` points so that lags up to ``n_win`` do not wrap around.
    """
    ends = np.asarray(ends, dtype=np.int64)
    pad = np.concatenate([np.zeros((2, n_win)), x], axis=1)
    idx = ends[:, None] + 1 + np.arange(n_win)[None, :]  # into pad: sample e - n_win + 1 + j
    frames = pad[:, idx] * np.hanning(n_win + 2)[1:-1]  # (2, K, n_win)
    X = sp_fft.rfft(frames, 2 * n_win, axis=-1)
    cross = X[0] * np.conj(X[1])
    return cross / (np.abs(cross) + _TINY)


def gcc_phat_itd(cross: NDArray[np.complex128], fs_hz: float, max_lag_s: float, *,
                 upsample: int = UPSAMPLE) -> float:
    """ITD (s, right-leading positive) of a summed PHAT cross-spectrum ``(n_fft // 2 + 1,)``, within ``+-max_lag_s``.

    >>> x = np.random.default_rng(0).standard_normal(4000)
    >>> pair = np.stack([x[:-3], x[3:]])  # the right ear leads by 3 samples
    >>> round(gcc_phat(pair, 16000.0, 0.001) * 16000.0, 2)
    3.0
    """
    n_fft = 2 * (cross.size - 1)
    n_up = n_fft * upsample
    r = sp_fft.irfft(cross, n_up)
    m = int(math.ceil(max_lag_s * fs_hz * upsample))
    m = min(m, n_up // 2 - 1)
    window = np.concatenate([r[-m:], r[: m + 1]])  # lags -m .. m on the fine grid
    pos, _ = parabolic_peak(window)
    return float((float(pos) - m) / (fs_hz * upsample))


def gcc_phat(x: NDArray[np.float64], fs_hz: float, max_lag_s: float, *, upsample: int = UPSAMPLE,
             band_hz: tuple[float, float] | None = None) -> float:
    """Plain block GCC-PHAT ITD of a stereo signal ``x (2, n)`` (row 0 left), seconds.

    ``band_hz``: keep only the frequencies in ``[lo, hi]`` (default: all).
    """
    n = x.shape[1]
    X = sp_fft.rfft(x, 2 * n, axis=-1)
    cross = X[0] * np.conj(X[1])
    cross = cross / (np.abs(cross) + _TINY)
    if band_hz is not None:
        f = np.fft.rfftfreq(2 * n, 1.0 / fs_hz)
        cross = np.where((f >= band_hz[0]) & (f <= band_hz[1]), cross, 0.0)
    return gcc_phat_itd(cross, fs_hz, max_lag_s, upsample=upsample)
