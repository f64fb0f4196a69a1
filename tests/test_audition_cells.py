"""Front-end options for reverberant rooms: the block ITD over every loud cell (``itd_cells="loud"``)
and onset-weighted ILDs (``ild_onset_db``), against known answers and direct formulas."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.signal import fftconvolve

from bvm.audition import AuditionConfig, BinauralFrontEnd
from bvm.audition.gcc import gcc_phat_itd
from bvm.audition.rooms import binaural_room_ir, random_room
from bvm.audition.synthesis import add_sensor_noise
from bvm.hrtf import SphereHead
from bvm.hrtf.augment import sphere_set

FS = 16000.0


def _delayed_noise(d_samples: float, n: int = 8000, seed: int = 0) -> np.ndarray:
    """A broadband noise pair whose right ear leads by ``d_samples`` (fractional, by phase shift)."""
    rng = np.random.default_rng(seed)
    X = np.fft.rfft(rng.standard_normal(n))
    f = np.fft.rfftfreq(n, 1.0 / FS)
    left = np.fft.irfft(X * np.exp(-2j * np.pi * f * d_samples / FS), n)
    return 0.1 * np.stack([left, np.fft.irfft(X, n)])


@pytest.mark.parametrize("cells", ["selected", "loud"])
def test_block_itd_recovers_a_known_delay(cells):
    fe = BinauralFrontEnd(AuditionConfig(itd_cells=cells))
    for d in (-6.4, 0.0, 3.7):
        cues = fe.aggregate(fe.frames(_delayed_noise(d), FS))
        assert cues.detected and cues.itd_s * FS == pytest.approx(d, abs=0.15)


def test_loud_cells_itd_is_the_gcc_phat_of_every_loud_in_band_cell():
    cfg = AuditionConfig(itd_cells="loud")
    fe = BinauralFrontEnd(cfg)
    x = add_sensor_noise(_delayed_noise(2.0), 10.0, np.random.default_rng(1))
    fr = fe.frames(x, FS)
    cues = fe.aggregate(fr)
    loud = fr.level_dbfs > cfg.detection_level_dbfs
    summed = np.zeros(fr.cross.shape[1], complex)
    for k in np.flatnonzero(loud):  # direct sum, frame by frame, bin by bin
        for b in range(fr.cross.shape[1]):
            if fr.bin_band[b] >= 0:
                summed[b] += fr.cross[k, b]
    assert cues.itd_s == pytest.approx(gcc_phat_itd(summed, FS, cfg.max_itd_s), abs=1e-12)


def test_loud_cells_itd_holds_better_in_a_reverberant_room():
    """A talker-like noise through a sphere head in random RT60 0.6 s rooms at 10 dB: the ITD over
    every loud cell stays nearer the direct path's than the ITD over the coherence-selected cells."""
    head = sphere_set(SphereHead(), azimuth_deg=np.arange(0.0, 360.0, 10.0), elevation_deg=(-40.0, 0.0, 40.0),
                      fs_hz=FS)
    rng = np.random.default_rng(5)
    src = np.random.default_rng(6).standard_normal(int(0.52 * FS))
    errs = {"selected": [], "loud": []}
    for theta_deg in (-60.0, -20.0, 30.0, 70.0):
        th = math.radians(theta_deg)
        i = int(np.argmin(np.abs(np.angle(np.exp(1j * (head.azimuth - th)))) + np.abs(head.elevation)))
        direct = fftconvolve(src[None], head.ir[i], axes=-1)[:, : src.size]
        ref = BinauralFrontEnd(AuditionConfig()).aggregate(BinauralFrontEnd(AuditionConfig()).frames(direct, FS)).itd_s
        room = random_room(rng, rt60_s=0.6, theta=th, phi=0.0, distance_m=1.5)
        ir = binaural_room_ir(head, room, theta=th, phi=0.0, distance_m=1.5, rng=rng)
        x = add_sensor_noise(fftconvolve(src[None], ir, axes=-1)[:, : src.size], 10.0, rng)
        for cells in errs:
            fe = BinauralFrontEnd(AuditionConfig(itd_cells=cells))
            errs[cells].append(abs(fe.aggregate(fe.frames(x, FS)).itd_s - ref))
    assert np.mean(errs["loud"]) < np.mean(errs["selected"])


def _onset_reference(fr, cfg):
    """ILD per band with onset weighting, by explicit loops over frames (the config's equation)."""
    B = fr.coherence.shape[1]
    loud = fr.level_dbfs > cfg.detection_level_dbfs
    out = np.full(B, np.nan)
    for b in range(B):
        sel = [k for k in range(fr.coherence.shape[0]) if fr.coherence[k, b] > cfg.coherence_c0 and loud[k]]
        if not sel:
            continue
        p = fr.power_left[:, b] + fr.power_right[:, b]
        onset = [k for k in sel if k >= 1 and p[k] >= 10 ** (cfg.ild_onset_db / 10) * p[k - 1]]
        use = onset if onset else sel
        out[b] = 10 * math.log10((sum(fr.power_right[k, b] for k in use) + 1e-30)
                                 / (sum(fr.power_left[k, b] for k in use) + 1e-30))
    return out


def test_onset_ild_against_direct_formula_and_fallback():
    # bursts of noise (onsets) with a right-ear gain: direct sound louder on the right
    rng = np.random.default_rng(2)
    n = int(0.5 * FS)
    env = (np.arange(n) % int(0.1 * FS) < int(0.05 * FS)).astype(float)
    s = rng.standard_normal(n) * env
    x = 0.05 * np.stack([s, 1.5 * s]) + 1e-4 * rng.standard_normal((2, n))
    cfg = AuditionConfig(ild_onset_db=3.0)
    fe = BinauralFrontEnd(cfg)
    fr = fe.frames(x, FS)
    got = fe.aggregate(fr)
    ref = _onset_reference(fr, cfg)
    assert np.array_equal(np.isfinite(got.ild_db), np.isfinite(ref))
    assert np.allclose(got.ild_db[got.mask], ref[got.mask], atol=1e-9)
    # no cell rises by 200 dB: every band keeps all its selected cells, the default ILDs
    plain = BinauralFrontEnd(AuditionConfig()).aggregate(fr)
    never = BinauralFrontEnd(AuditionConfig(ild_onset_db=200.0)).aggregate(fr)
    assert np.allclose(never.ild_db[never.mask], plain.ild_db[plain.mask], atol=1e-12)
    assert np.array_equal(never.mask, plain.mask) and np.array_equal(got.mask, plain.mask)


def test_onset_ild_follows_the_direct_sound():
    """Direct sound louder on the right, then a later (reflected) copy louder on the left: the onset
    ILD stays on the direct sound's side, the ILD over all cells is pulled toward the echo's."""
    rng = np.random.default_rng(3)
    n = int(0.6 * FS)
    period, on = int(0.1 * FS), int(0.04 * FS)
    env = (np.arange(n) % period < on).astype(float)
    s = rng.standard_normal(n) * env
    lag = int(0.012 * FS)  # the echo 12 ms later, louder on the left
    echo = np.concatenate([np.zeros(lag), s[:-lag]])
    x = 0.05 * np.stack([0.5 * s + 1.0 * echo, 1.0 * s + 0.5 * echo]) + 1e-4 * rng.standard_normal((2, n))
    plain = BinauralFrontEnd(AuditionConfig(coherence_c0=0.5))
    onset = BinauralFrontEnd(AuditionConfig(coherence_c0=0.5, ild_onset_db=3.0))
    a = plain.aggregate(plain.frames(x, FS))
    b = onset.aggregate(onset.frames(x, FS))
    m = a.mask & b.mask
    assert m.sum() >= 10
    assert np.median(b.ild_db[m]) > np.median(a.ild_db[m]) + 0.5


def test_bad_cell_options_are_refused():
    with pytest.raises(ValueError, match="itd_cells"):
        AuditionConfig(itd_cells="all")
    for bad in (-1.0, math.inf, math.nan):
        with pytest.raises(ValueError, match="ild_onset_db"):
            AuditionConfig(ild_onset_db=bad)
    assert AuditionConfig().itd_cells == "selected" and AuditionConfig().ild_onset_db == 0.0
    assert AuditionConfig.from_dict({k: v for k, v in AuditionConfig().to_dict().items()
                                     if k not in ("itd_cells", "ild_onset_db")}) == AuditionConfig()
