"""How far a block's localisation can be trusted, by its number of cues: the detection gate ``min_cues``.

The sensor model treats every detected block alike, but a block with few selected
time-frequency cues (the start or end of a sentence, a faint syllable) is often grossly wrong,
typically front-back mirrored, and its likelihood raises both the source's direction and the
mirror's. In the map's independent cells nothing later lowers the mirror (audition only raises,
``AuditionConfig.floor_at_broad``), so one such block leaves a false source for good. The gate
keeps only blocks whose cue count localises reliably, measured on calibration sounds at
directions the calibration did not use:

    rate(N) = share of blocks with N <= n_cues < 2 N whose azimuth error exceeds tolerance_deg
    min_cues = the smallest N such that rate(N') <= max_gross_rate for every N' >= N

(an octave window of cue counts). With ``tolerance_deg = 25`` and ``max_gross_rate = 0.1``, a kept
block is as reliable as the map is asked to be: 90 % of audition's raised cells within 25 deg of a
source (issue 11's target). :func:`measure_block_errors` gives the samples, :func:`min_reliable_cues`
applies the rule.

A second gate, for blocks no single direction explains: the ITD misfit at the MAP
(:meth:`bvm.audition.BinauralSensorModel.itd_misfit_sd`). Single-source calibration blocks give
its distribution; :func:`max_itd_misfit` keeps all but ``refusal_rate`` of them:

    max_itd_misfit_sd = the (1 - refusal_rate) quantile of the single-source blocks' misfits

>>> import numpy as np
>>> n = np.repeat([10, 20, 40, 80, 160], 100)
>>> err = np.where(np.arange(500) % 100 < np.repeat([50, 30, 8, 5, 1], 100), 90.0, 2.0)
>>> min_reliable_cues(n, err)
40
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bvm.audition.binaural import BinauralFrontEnd
from bvm.audition.model import BinauralSensorModel
from bvm.audition.synthesis import add_sensor_noise, render_binaural
from bvm.hrtf import HRIRSet, SphereHead

__all__ = ["BlockErrors", "measure_block_errors", "gross_error_rates", "min_reliable_cues", "max_itd_misfit",
           "GROSS_ERROR_TOLERANCE_DEG", "MAX_GROSS_ERROR_RATE", "MISFIT_REFUSAL_RATE"]

#: An azimuth error beyond this is a gross error (the map's near-source tolerance), degrees.
GROSS_ERROR_TOLERANCE_DEG = 25.0
#: Largest share of gross errors among the blocks of one octave of cue counts that are kept.
MAX_GROSS_ERROR_RATE = 0.1
#: Share of single-source blocks the ITD-misfit gate may refuse.
MISFIT_REFUSAL_RATE = 0.001
#: Peak level each rendering is scaled to, full scale.
PEAK_FULL_SCALE = 0.1


@dataclass(frozen=True)
class BlockErrors:
    """Per detected block: ``n_cues`` ``(n,)`` its selected cues, ``error_deg`` ``(n,)`` the
    absolute azimuth error of the model's MAP (front-back mirrors count as errors),
    ``itd_misfit_sd`` ``(n,)`` its ITD misfit at the MAP (standard deviations);
    ``n_blocks``: the blocks measured, detected or not."""

    n_cues: NDArray[np.int64]
    error_deg: NDArray[np.float64]
    n_blocks: int
    itd_misfit_sd: NDArray[np.float64]


def measure_block_errors(model: BinauralSensorModel, front_end: BinauralFrontEnd, hrirs: HRIRSet | SphereHead,
                         sounds: Sequence[tuple[NDArray[np.float64], float]], *, azimuths_rad: ArrayLike,
                         snr_db: Sequence[float], block_s: float, distance_m: float,
                         rng: np.random.Generator) -> BlockErrors:
    """Localise every half-overlapping ``block_s`` block of each sound at each azimuth and SNR.

    ``sounds``: ``(signal, fs_hz)`` pairs (e.g. :func:`bvm.audition.load_sound`); ``azimuths_rad``:
    head-frame source azimuths on the horizontal plane (use directions the model was not
    calibrated at); ``snr_db``: white sensor noise ratios (:func:`add_sensor_noise`); each
    rendering is scaled to a peak of 0.1 full scale. ``front_end``'s own ``min_cues`` still
    applies (give it 1 to see every block).
    """
    az = np.atleast_1d(np.asarray(azimuths_rad, dtype=np.float64))
    if az.ndim != 1 or az.size == 0 or not np.all(np.isfinite(az)):
        raise ValueError(f"azimuths_rad must be a non-empty 1-D array of finite angles, got shape {az.shape}")
    if not snr_db or not all(math.isfinite(s) for s in snr_db):
        raise ValueError(f"snr_db must hold finite ratios in dB, got {snr_db!r}")
    if not sounds:
        raise ValueError("sounds must hold at least one (signal, fs_hz) pair")
    hop = front_end.config.hop_s
    n_block = int(round(block_s / hop))
    if n_block < 2:
        raise ValueError(f"block_s must span at least 2 cue frames of {hop} s, got {block_s}")
    n_cues, errors, misfits, n_blocks = [], [], [], 0
    for theta in az:
        for signal, fs_hz in sounds:
            clean = render_binaural(signal, fs_hz, theta=float(theta), phi=0.0, distance_m=distance_m, hrirs=hrirs)
            clean = clean * (PEAK_FULL_SCALE / np.abs(clean).max())
            for snr in snr_db:
                fr = front_end.frames(add_sensor_noise(clean, float(snr), rng), fs_hz)
                for start in range(0, fr.n_frames - n_block + 1, n_block // 2):
                    cues = front_end.aggregate(fr, slice(start, start + n_block))
                    n_blocks += 1
                    if cues.detected:
                        est = model.localise(cues)[0]
                        n_cues.append(cues.n_cues)
                        errors.append(abs((math.degrees(est - theta) + 180.0) % 360.0 - 180.0))
                        misfits.append(model.itd_misfit_sd(cues))
    return BlockErrors(np.asarray(n_cues, dtype=np.int64), np.asarray(errors, dtype=np.float64), n_blocks,
                       np.asarray(misfits, dtype=np.float64))


def gross_error_rates(n_cues: ArrayLike, error_deg: ArrayLike, *, tolerance_deg: float = GROSS_ERROR_TOLERANCE_DEG
                      ) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.int64]]:
    """``(N, rate(N), count(N))`` for every cue count ``N`` seen: the share of blocks with
    ``N <= n_cues < 2 N`` whose error exceeds ``tolerance_deg``, and how many blocks that is."""
    n = np.asarray(n_cues)
    err = np.asarray(error_deg, dtype=np.float64)
    if n.ndim != 1 or n.shape != err.shape or n.size == 0:
        raise ValueError(f"n_cues and error_deg must be non-empty 1-D arrays of one length, got {n.shape}, {err.shape}")
    if not np.all(np.isfinite(err)) or np.any(err < 0.0) or np.any(n < 1):
        raise ValueError("error_deg must be finite and >= 0 and n_cues >= 1")
    order = np.argsort(n, kind="stable")
    n_sorted, gross = n[order].astype(np.int64), (err[order] > tolerance_deg).astype(np.int64)
    cum = np.concatenate([[0], np.cumsum(gross)])
    counts_at = np.unique(n_sorted)
    lo = np.searchsorted(n_sorted, counts_at, side="left")
    hi = np.searchsorted(n_sorted, 2 * counts_at, side="left")
    count = hi - lo
    return counts_at, (cum[hi] - cum[lo]) / count, count


def min_reliable_cues(n_cues: ArrayLike, error_deg: ArrayLike, *, tolerance_deg: float = GROSS_ERROR_TOLERANCE_DEG,
                      max_gross_rate: float = MAX_GROSS_ERROR_RATE) -> int:
    """The module's rule: the smallest cue count from which every octave's gross-error rate is at
    most ``max_gross_rate`` (the largest count seen + 1 if even the last octave fails)."""
    if not 0.0 <= max_gross_rate <= 1.0:
        raise ValueError(f"max_gross_rate must be in [0, 1], got {max_gross_rate}")
    counts, rates, _ = gross_error_rates(n_cues, error_deg, tolerance_deg=tolerance_deg)
    bad = np.flatnonzero(rates > max_gross_rate)
    if bad.size == 0:
        return int(counts[0])
    if bad[-1] == counts.size - 1:
        return int(counts[-1]) + 1
    return int(counts[bad[-1] + 1])


def max_itd_misfit(itd_misfit_sd: ArrayLike, *, refusal_rate: float = MISFIT_REFUSAL_RATE) -> float:
    """The ITD-misfit gate (module docstring): the ``1 - refusal_rate`` quantile of single-source
    blocks' misfits (standard deviations), rounded up to 0.1.

    >>> max_itd_misfit(np.linspace(0.0, 4.0, 1001), refusal_rate=0.01)
    4.0
    """
    m = np.asarray(itd_misfit_sd, dtype=np.float64)
    if m.ndim != 1 or m.size == 0 or not np.all(np.isfinite(m)) or np.any(m < 0.0):
        raise ValueError(f"itd_misfit_sd must be a non-empty 1-D array of finite values >= 0, got shape {m.shape}")
    if not 0.0 < refusal_rate < 1.0:
        raise ValueError(f"refusal_rate must be in (0, 1), got {refusal_rate}")
    return math.ceil(10.0 * float(np.quantile(m, 1.0 - refusal_rate)) - 1e-9) / 10.0
