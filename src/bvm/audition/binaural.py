"""Binaural unit after Faller & Merimaa (JASA 116(5), 2004): ITD, ILD and coherence per band.

Per band, with inner-hair-cell outputs ``x1`` (left) and ``x2`` (right), the running
normalised cross-correlation over an exponential window (Faller & Merimaa 2004, eqs. 2-3)::

    a12(n, m) = sum_{i <= n} alpha (1 - alpha)^(n - i) x1(i) x2(i - m)
    a11(n)    = sum_{i <= n} alpha (1 - alpha)^(n - i) x1(i)^2
    a22(n, m) = sum_{i <= n - m} alpha (1 - alpha)^(n - m - i) x2(i)^2    (the energy of x2 at n - m)
    gamma(n, m) = a12(n, m) / sqrt(a11(n) a22(n, m)),      alpha = 1 / (T fs)

evaluated at frame ends ``n`` every ``hop_s`` (signals are zero before a block starts). The ITD is the lag of the maximum within the physical range
(``|m| <= max_itd_s``; positive when the RIGHT ear leads, i.e. a source on the right), refined
by a parabola through the peak; the interaural coherence is the maximum. The ILD of a band is
``10 log10(P_right / P_left)`` dB (positive = right louder) of the windowed band powers.
Cues are kept only where coherence > ``c0`` and the frame is above the detection level
(cue selection, Faller & Merimaa section III). A block's cues aggregate the selected frames.
The recursions run in a Numba kernel (:mod:`bvm.audition._kernels`), tested against the
direct float64 sums.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import signal

from bvm.audition._kernels import fm_correlation_kernel
from bvm.audition.cochlea import Cochlea
from bvm.audition.config import AuditionConfig
from bvm.audition.gcc import gcc_phat_itd, parabolic_peak, phat_cross_spectra
from bvm.audition.cochlea import hz_to_erb_rate

__all__ = ["CueFrames", "BinauralCues", "BinauralFrontEnd", "running_coherence", "check_stereo",
           "resample_to", "is_clipped", "track_noise_floor"]

#: Added to energies before dividing, relative units (full scale 1.0).
_TINY = 1e-20
#: Samples within this relative distance of the peak count as "at the peak".
_PEAK_RTOL = 1e-9
#: Fewest samples at the peak that can make a block clipped.
_MIN_CLIPPED = 3
#: The first block's floor is this percentile of its frame levels (it may hold sound throughout).
_FIRST_FLOOR_PERCENTILE = 10.0
#: Largest denominator accepted when resampling between rates.
_MAX_RESAMPLE_DEN = 1000


def check_stereo(block: ArrayLike, name: str = "block") -> NDArray[np.float64]:
    """Validate a stereo signal ``(2, n)`` (row 0 = left ear) and return it as float64."""
    x = np.asarray(block)
    if not (np.issubdtype(x.dtype, np.floating) or np.issubdtype(x.dtype, np.integer)):
        raise TypeError(f"{name} must be a real numeric array, got dtype {x.dtype}")
    if x.ndim == 1 or (x.ndim == 2 and x.shape[0] == 1):
        raise ValueError(f"{name} is mono (shape {x.shape}); binaural processing needs stereo (2, n): "
                         "row 0 left ear, row 1 right ear")
    if x.ndim != 2 or x.shape[0] != 2:
        hint = " (transpose it: rows are ears)" if x.ndim == 2 and x.shape[1] == 2 else ""
        raise ValueError(f"{name} must have shape (2, n), got {x.shape}{hint}")
    x = x.astype(np.float64)
    if not np.all(np.isfinite(x)):
        raise ValueError(f"{name} contains NaN or infinite samples")
    return x


def is_clipped(x: NDArray[np.float64], max_fraction: float) -> bool:
    """True when the peak magnitude of ``x`` is held by more than ``max_fraction`` of its samples
    (and at least :data:`_MIN_CLIPPED` of them): the flat top of a clipped signal."""
    a = np.abs(x)
    peak = float(a.max()) if a.size else 0.0
    if peak == 0.0:
        return False
    n_peak = int(np.count_nonzero(a >= peak * (1.0 - _PEAK_RTOL)))
    return n_peak >= _MIN_CLIPPED and n_peak > max_fraction * a.size


#: Input sampling rates accepted, Hz: from telephone audio to the fastest sound cards (1 Hz would
#: be resampled 44,100-fold: gigabytes for a second of signal).
INPUT_FS_RANGE_HZ = (4_000.0, 768_000.0)


def resample_to(x: NDArray[np.float64], fs_in_hz: float, fs_out_hz: float) -> NDArray[np.float64]:
    """Resample along the last axis with ``scipy.signal.resample_poly`` (rational ratio)."""
    lo, hi = INPUT_FS_RANGE_HZ
    if not (np.isfinite(fs_in_hz) and lo <= fs_in_hz <= hi):
        raise ValueError(f"fs_hz must be a sampling rate in [{lo:g}, {hi:g}] Hz, got {fs_in_hz}")
    if fs_in_hz == fs_out_hz:
        return x
    ratio = Fraction(float(fs_out_hz) / float(fs_in_hz)).limit_denominator(_MAX_RESAMPLE_DEN)
    if abs(float(ratio) - fs_out_hz / fs_in_hz) > 1e-9 * fs_out_hz / fs_in_hz:
        raise ValueError(f"cannot resample {fs_in_hz} Hz to {fs_out_hz} Hz with a small rational ratio")
    return signal.resample_poly(x, ratio.numerator, ratio.denominator, axis=-1)


def running_coherence(z_left: NDArray[np.float64], z_right: NDArray[np.float64],
                      y_left: NDArray[np.float64], y_right: NDArray[np.float64],
                      frame_ends: NDArray[np.int64], *, alpha: float, max_lag: int
                      ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Faller & Merimaa eqs. 2-3 at the frame ends: ``(gamma, p_left, p_right)``.

    ``z_*`` hair-cell outputs and ``y_*`` band signals, time-major ``(n, n_bands)``; ``frame_ends`` strictly
    increasing with ``frame_ends[-1] + max_lag < n``. Returns ``gamma (n_frames, n_bands,
    2 max_lag + 1)`` over lags ``m = -max_lag .. max_lag`` samples (positive: right ear leads)
    and the exponentially windowed band powers ``(n_frames, n_bands)`` of ``y``.
    """
    ends = np.ascontiguousarray(frame_ends, dtype=np.int64)
    n, n_bands = z_left.shape
    if ends.size == 0 or np.any(np.diff(ends) <= 0) or ends[0] < 0 or ends[-1] + max_lag >= n:
        raise ValueError("frame_ends must be increasing indices with frame_ends[-1] + max_lag < n")
    if not 0.0 < alpha <= 1.0:
        raise ValueError(f"alpha must be in (0, 1], got {alpha}")
    M = int(max_lag)
    gamma = np.zeros((ends.size, n_bands, 2 * M + 1))
    p_l = np.zeros((ends.size, n_bands))
    p_r = np.zeros((ends.size, n_bands))
    arrs = [np.ascontiguousarray(a, dtype=np.float64) for a in (z_left, z_right, y_left, y_right)]
    fm_correlation_kernel(*arrs, ends, float(alpha), M, gamma, p_l, p_r)
    return gamma, p_l, p_r


@dataclass(frozen=True)
class CueFrames:
    """Per-frame cues of a signal: arrays ``(n_frames, n_bands)`` unless noted.

    ``itd_s`` (right-leading positive), ``coherence``, ``ild_db`` (right louder positive),
    ``power_left``/``power_right`` (windowed band powers), ``level_dbfs`` ``(n_frames,)``,
    ``gamma`` ``(n_frames, n_bands, n_lags)`` the correlation functions, ``lags_s`` ``(n_lags,)``,
    ``frame_end`` ``(n_frames,)`` sample index at ``fs_hz``; ``clipped``: the input was clipped;
    ``cross`` ``(n_frames, n_freqs)`` the PHAT-normalised cross-spectrum ``X_L conj(X_R) / |.|`` of a
    Hann window of ``2 hop`` samples ending at each frame end, and ``bin_band`` ``(n_freqs,)`` the band
    (nearest centre frequency on the ERB scale) of each of its frequency bins.
    """

    itd_s: NDArray[np.float64]
    coherence: NDArray[np.float64]
    ild_db: NDArray[np.float64]
    power_left: NDArray[np.float64]
    power_right: NDArray[np.float64]
    level_dbfs: NDArray[np.float64]
    gamma: NDArray[np.float64]
    lags_s: NDArray[np.float64]
    frame_end: NDArray[np.int64]
    fs_hz: float
    clipped: bool
    cross: NDArray[np.complex128]
    bin_band: NDArray[np.intp]

    @property
    def n_frames(self) -> int:
        return int(self.frame_end.size)


@dataclass(frozen=True)
class BinauralCues:
    """A block's binaural measurement ``Z`` for the sensor model.

    ``itd_s``: the block's ITD (peak of the summed correlation of the selected cues), seconds;
    ``band_itd_s``, ``ild_db``, ``coherence``: per band ``(n_bands,)`` (NaN where the band has
    no selected cue); ``mask``: bands with selected cues; ``detected``: a sound was heard;
    ``reason``: ``"ok"``, ``"silence"``, ``"too_short"``, ``"clipped"`` or ``"incoherent"``;
    ``n_cues``: selected time-frequency cues; ``fs_hz``: processing rate;
    ``centre_frequencies_hz`` ``(n_bands,)``.
    """

    itd_s: float
    band_itd_s: NDArray[np.float64]
    ild_db: NDArray[np.float64]
    coherence: NDArray[np.float64]
    mask: NDArray[np.bool_]
    detected: bool
    reason: str
    n_cues: int
    fs_hz: float
    centre_frequencies_hz: NDArray[np.float64]

    @property
    def n_bands(self) -> int:
        return int(self.mask.size)


def track_noise_floor(floor_dbfs: float | None, levels_dbfs: NDArray[np.float64], dt_s: float, *,
                      rise_db_per_s: float) -> float:
    """One step of the noise-floor tracker: the new background level, dB re full scale.

    The block statistic is the median frame level ``q`` (the 10th percentile for the first
    block, which may be all sound). The floor follows ``q`` down at once and up by at most
    ``rise_db_per_s * dt_s`` (minimum statistics: a pause lowers it, a sentence barely moves it)::

        floor' = q                                      if floor is None or q <= floor
        floor' = floor + min(q - floor, rise dt)        otherwise

    >>> f = track_noise_floor(None, np.array([-60.0, -40.0, -20.0]), 0.2, rise_db_per_s=2.0)
    >>> round(f, 1), round(track_noise_floor(f, np.full(3, -20.0), 0.2, rise_db_per_s=2.0), 1)
    (-56.0, -55.6)
    """
    lv = np.asarray(levels_dbfs, dtype=np.float64)
    if lv.size == 0:
        raise ValueError("track_noise_floor needs at least one frame level")
    if floor_dbfs is None:
        return float(np.percentile(lv, _FIRST_FLOOR_PERCENTILE))
    q = float(np.median(lv))
    return q if q <= floor_dbfs else float(floor_dbfs + min(q - floor_dbfs, rise_db_per_s * dt_s))


class BinauralFrontEnd:
    """Cochlear + binaural units: ``process(block (2, n), fs_hz) -> BinauralCues``.

    Each block is processed on its own (filter states start at rest; the first ``warmup_s``
    is skipped). Input at a rate other than ``config.fs_hz`` is resampled to it.

    >>> fe = BinauralFrontEnd(AuditionConfig(n_bands=8))
    >>> fe.process(np.zeros((2, 8000)), 16000.0).reason
    'silence'
    """

    def __init__(self, config: AuditionConfig | None = None) -> None:
        self.config = AuditionConfig() if config is None else config
        if not isinstance(self.config, AuditionConfig):
            raise TypeError(f"config must be an AuditionConfig, got {type(self.config).__name__}")
        self.cochlea = Cochlea(self.config)
        c = self.config
        self._alpha = 1.0 / (c.window_s * c.fs_hz)
        self._max_lag = int(math.ceil(c.max_itd_s * c.fs_hz))
        self._hop = max(1, int(round(c.hop_s * c.fs_hz)))
        self._first_end = int(round(c.warmup_s * c.fs_hz))
        self._floor: float | None = None
        # band of every STFT bin (2 hop-sample frames, 4 hop-point transforms): nearest centre on
        # the ERB scale; bins beyond half a band step outside the filterbank's range get -1
        f = np.fft.rfftfreq(4 * self._hop, 1.0 / c.fs_hz)
        e_c = hz_to_erb_rate(self.cochlea.centre_frequencies_hz)
        e_f = hz_to_erb_rate(f)
        half = 0.5 * (e_c[1] - e_c[0]) if e_c.size > 1 else 0.5
        band = np.argmin(np.abs(e_f[:, None] - e_c[None, :]), axis=1)
        self._bin_band = np.where((e_f >= e_c[0] - half) & (e_f <= e_c[-1] + half), band, -1).astype(np.intp)

    @property
    def centre_frequencies_hz(self) -> NDArray[np.float64]:
        return self.cochlea.centre_frequencies_hz

    @property
    def min_samples(self) -> int:
        """Shortest block (at ``config.fs_hz``) that yields one cue frame."""
        return self._first_end + self._max_lag + 1

    def frames(self, block: ArrayLike, fs_hz: float) -> CueFrames:
        """Per-frame cues of a stereo signal ``(2, n)`` sampled at ``fs_hz``."""
        x = check_stereo(block)
        c = self.config
        clipped = is_clipped(x, c.max_clipped_fraction)
        x = resample_to(x, float(fs_hz), c.fs_hz)
        n = x.shape[-1]
        ends = np.arange(self._first_end, n - self._max_lag, self._hop, dtype=np.int64)
        M = self._max_lag
        lags_s = np.arange(-M, M + 1) / c.fs_hz
        B = c.n_bands
        bin_band = self._bin_band
        if ends.size == 0:
            e = np.empty((0, B))
            return CueFrames(e, e, e, e, e, np.empty(0), np.empty((0, B, 2 * M + 1)), lags_s,
                             ends, c.fs_hz, clipped, np.empty((0, bin_band.size), complex), bin_band)
        y, z = self.cochlea.process(x)  # (2, n, B) each, time-major
        gamma, p_l, p_r = running_coherence(z[0], z[1], y[0], y[1], ends, alpha=self._alpha, max_lag=M)
        pos, coh = parabolic_peak(gamma)
        itd = (pos - M) / c.fs_hz
        ild = 10.0 * np.log10((p_r + _TINY) / (p_l + _TINY))
        # the same exponential window on the broadband power gives the frame level
        px = signal.lfilter([self._alpha], [1.0, self._alpha - 1.0], 0.5 * (x[0] ** 2 + x[1] ** 2))[ends]
        level = 10.0 * np.log10(px + _TINY)
        cross = phat_cross_spectra(x, ends, 2 * self._hop)
        return CueFrames(itd, coh, ild, p_l, p_r, level, gamma, lags_s, ends, c.fs_hz, clipped, cross, bin_band)

    def aggregate(self, fr: CueFrames, frame_slice: slice = slice(None), *,
                  noise_floor_dbfs: float | None = None) -> BinauralCues:
        """The block measurement from the selected frames ``frame_slice`` of ``fr``.

        ``noise_floor_dbfs``: the background level (e.g. from :func:`track_noise_floor`); frames
        must exceed it by ``config.noise_floor_margin_db`` (and the absolute
        ``detection_level_dbfs``) to count, and a detection needs ``config.min_active_frames`` of them.
        """
        c = self.config
        B = c.n_bands
        fc = self.centre_frequencies_hz
        nan = np.full(B, np.nan)

        def none(reason: str) -> BinauralCues:
            return BinauralCues(math.nan, nan, nan, nan, np.zeros(B, bool), False, reason, 0, c.fs_hz, fc)

        coh = fr.coherence[frame_slice]
        if fr.clipped:
            return none("clipped")
        if coh.shape[0] == 0:
            return none("too_short")
        loud = fr.level_dbfs[frame_slice] > c.detection_level_dbfs
        if noise_floor_dbfs is not None:
            loud &= fr.level_dbfs[frame_slice] > noise_floor_dbfs + c.noise_floor_margin_db
        if np.count_nonzero(loud) < c.min_active_frames:
            return none("silence")
        sel = (coh > c.coherence_c0) & loud[:, None]  # cue selection (Faller & Merimaa sec. III)
        n_cues = int(sel.sum())
        if n_cues < c.min_cues:
            return none("incoherent")
        if c.itd_method == "gcc_phat":
            # GCC-PHAT over the selected time-frequency cells (each bin belongs to one band)
            # (itd_cells="loud": every in-band bin of every loud frame)
            rows = sel if c.itd_cells == "selected" else np.broadcast_to(loud[:, None], sel.shape)
            cells = rows[:, np.maximum(fr.bin_band, 0)] & (fr.bin_band >= 0)[None, :]
            itd = gcc_phat_itd(np.sum(np.where(cells, fr.cross[frame_slice], 0.0), axis=0), c.fs_hz, c.max_itd_s)
        else:  # peak of the summary (summed selected) correlation of the binaural unit
            summary = np.einsum("kb,kbl->l", sel.astype(np.float64), fr.gamma[frame_slice])
            pos, _ = parabolic_peak(summary)
            itd = float((pos - (summary.size - 1) // 2) / c.fs_hz)
        mask = sel.any(axis=0)
        pl_f, pr_f = fr.power_left[frame_slice], fr.power_right[frame_slice]
        ild_sel = sel
        if c.ild_onset_db > 0.0:
            # onset cells: band power P = p_L + p_R up by >= ild_onset_db since the frame before
            pw = pl_f + pr_f
            rising = np.zeros_like(sel)
            rising[1:] = pw[1:] >= 10.0 ** (c.ild_onset_db / 10.0) * pw[:-1]
            onset = sel & rising
            ild_sel = np.where(onset.any(axis=0)[None, :], onset, sel)  # bands without an onset: all cells
        p_l = np.where(ild_sel, pl_f, 0.0).sum(axis=0)
        p_r = np.where(ild_sel, pr_f, 0.0).sum(axis=0)
        ild = np.where(mask, 10.0 * np.log10((p_r + _TINY) / (p_l + _TINY)), np.nan)
        band_itd = np.full(B, np.nan)
        itd_sel = np.where(sel, fr.itd_s[frame_slice], np.nan)
        band_itd[mask] = np.nanmedian(itd_sel[:, mask], axis=0)
        band_coh = np.where(mask, coh[loud].mean(axis=0), np.nan)
        return BinauralCues(itd, band_itd, ild, band_coh, mask, True, "ok", n_cues, c.fs_hz, fc)

    @property
    def noise_floor_dbfs(self) -> float | None:
        """The tracked background level (None before the first block or after :meth:`reset`)."""
        return self._floor

    def reset(self) -> None:
        """Forget the tracked noise floor (a new recording starts)."""
        self._floor = None

    def process(self, block: ArrayLike, fs_hz: float) -> BinauralCues:
        """Binaural cues of one stereo block ``(2, n)`` (row 0 = left ear) sampled at ``fs_hz``.

        Consecutive calls are taken as consecutive blocks of one recording: the block's frames are
        judged against the noise floor tracked over the blocks before it (:func:`track_noise_floor`;
        the first block after construction or :meth:`reset` only against ``detection_level_dbfs``),
        then the floor is updated. A sound that never stops becomes the background.
        """
        fr = self.frames(block, fs_hz)
        cues = self.aggregate(fr, noise_floor_dbfs=self._floor)
        if fr.n_frames:
            self._floor = track_noise_floor(self._floor, fr.level_dbfs, fr.n_frames * self.config.hop_s,
                                            rise_db_per_s=self.config.noise_floor_rise_db_per_s)
        return cues
