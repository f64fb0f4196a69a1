"""Cochlear unit, Faller & Merimaa binaural unit and bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal

from bvm.audition import AuditionConfig, BinauralFrontEnd, Cochlea, erb_space
from bvm.audition.binaural import running_coherence
from bvm.audition.cochlea import hz_to_erb_rate

FS = 16000.0


def _noise(n: int, seed: int = 0) -> np.ndarray:
    return 0.1 * np.random.default_rng(seed).standard_normal(n)


def _delayed_pair(delay: int, gain_db: float = 0.0, n: int = 8000) -> np.ndarray:
    """Right ear leads by ``delay`` samples (left = right delayed) and is ``gain_db`` louder."""
    s = _noise(n + 64)
    right = s[32: 32 + n] * 10 ** (gain_db / 20)
    left = s[32 - delay: 32 - delay + n]
    return np.stack([left, right])


def test_erb_spacing_uniform_on_erb_scale():
    fc = erb_space(100.0, 7500.0, 32)
    assert fc[0] == pytest.approx(100.0) and fc[-1] == pytest.approx(7500.0)
    assert np.allclose(np.diff(hz_to_erb_rate(fc)), np.diff(hz_to_erb_rate(fc))[0])


def test_filterbank_kernel_matches_scipy_sosfilt():
    cfg = AuditionConfig(n_bands=6)
    coch = Cochlea(cfg)
    x = np.stack([_noise(3000, 1), _noise(3000, 2)])
    y, z = coch.process(x)
    bank, ihc = coch._bank()
    for k, sos in enumerate(bank):
        ref = signal.sosfilt(sos, x, axis=-1)
        assert np.allclose(y[:, :, k], ref, atol=1e-12)
        assert np.allclose(z[:, :, k], signal.sosfilt(ihc, np.maximum(ref, 0.0), axis=-1), atol=1e-12)
    # SciPy's gammatone is unit gain at its centre frequency
    w, h = signal.sosfreqz(bank[2], worN=[coch.centre_frequencies_hz[2]], fs=FS)
    assert abs(h[0]) == pytest.approx(1.0, abs=1e-3)


def test_running_correlation_matches_direct_sums():
    """Faller & Merimaa eqs. 2-3 written straight out in float64 vs the kernel."""
    rng = np.random.default_rng(3)
    n, B, M, alpha = 400, 3, 5, 1.0 / 40.0
    zl, zr, yl, yr = (rng.standard_normal((n, B)) for _ in range(4))
    ends = np.array([60, 199, 300, n - M - 1])
    gamma, p_l, p_r = running_coherence(zl, zr, yl, yr, ends, alpha=alpha, max_lag=M)
    for k, e in enumerate(ends):
        w = alpha * (1 - alpha) ** (e - np.arange(e + 1))
        for b in range(B):
            assert p_l[k, b] == pytest.approx(np.sum(w * yl[: e + 1, b] ** 2), rel=1e-10)
            assert p_r[k, b] == pytest.approx(np.sum(w * yr[: e + 1, b] ** 2), rel=1e-10)
            a11 = np.sum(w * zl[: e + 1, b] ** 2)
            for j, m in enumerate(range(-M, M + 1)):
                i = np.arange(e + 1) - m
                x2 = np.where((i >= 0) & (i < n), zr[np.clip(i, 0, n - 1), b], 0.0)
                # a22 = running energy of x2 at e - m (see the kernel's docstring)
                ii = np.arange(max(0, e - m + 1))
                a22 = np.sum(alpha * (1 - alpha) ** (e - m - ii) * zr[ii, b] ** 2) if e - m < n else np.nan
                ref = np.sum(w * zl[: e + 1, b] * x2) / math.sqrt(a11 * a22)
                assert gamma[k, b, j] == pytest.approx(ref, rel=1e-9, abs=1e-12)


@pytest.mark.parametrize("delay", [-7, -2, 0, 3, 9])
def test_itd_sign_and_value_for_a_pure_delay(delay):
    fe = BinauralFrontEnd(AuditionConfig(n_bands=16))
    cues = fe.process(_delayed_pair(delay), FS)
    assert cues.detected and cues.reason == "ok"
    assert cues.itd_s == pytest.approx(delay / FS, abs=8e-6)  # sub-sample (62.5 us) accuracy
    assert np.all(np.abs(cues.ild_db[cues.mask]) < 0.5)
    assert np.all(cues.coherence[cues.mask] > 0.9)


def test_ild_sign_right_louder_positive():
    fe = BinauralFrontEnd(AuditionConfig(n_bands=8))
    cues = fe.process(_delayed_pair(0, gain_db=6.0), FS)
    assert np.allclose(cues.ild_db[cues.mask], 6.0, atol=0.05)


def test_resampled_input_gives_the_same_cues():
    cfg = AuditionConfig(n_bands=8)
    x16 = _delayed_pair(4)
    x48 = signal.resample_poly(x16, 3, 1, axis=-1)
    # two recordings: a front end each (process() tracks the noise floor across its blocks)
    a, b = BinauralFrontEnd(cfg).process(x16, FS), BinauralFrontEnd(cfg).process(x48, 48000.0)
    assert b.itd_s == pytest.approx(a.itd_s, abs=5e-6)
    assert np.allclose(a.ild_db[a.mask], b.ild_db[a.mask], atol=0.2)


def test_uncorrelated_noise_is_not_selected():
    fe = BinauralFrontEnd(AuditionConfig(n_bands=8))
    x = np.stack([_noise(8000, 5), _noise(8000, 6)])
    cues = fe.process(x, FS)
    assert not cues.detected and cues.reason == "incoherent"


def test_no_detection_cases():
    fe = BinauralFrontEnd(AuditionConfig(n_bands=8))
    assert fe.process(np.zeros((2, 8000)), FS).reason == "silence"
    assert fe.process(1e-6 * _delayed_pair(0), FS).reason == "silence"  # -90 dBFS
    short = fe.process(_delayed_pair(0)[:, : fe.min_samples - 1], FS)
    assert short.reason == "too_short" and not short.detected
    clipped = np.clip(30 * _delayed_pair(0), -1.0, 1.0)
    assert fe.process(clipped, FS).reason == "clipped"
    assert fe.process(np.clip(_delayed_pair(0), -0.2, 0.2), FS).reason == "clipped"  # at any level
    assert fe.process(1.5 * _delayed_pair(0) / np.abs(_delayed_pair(0)).max(), FS).reason == "ok"  # hot, not clipped
    none = fe.process(np.zeros((2, 8000)), FS)
    assert not none.mask.any() and math.isnan(none.itd_s)


def test_bad_input_raises_clear_errors():
    fe = BinauralFrontEnd(AuditionConfig(n_bands=8))
    with pytest.raises(ValueError, match="mono"):
        fe.process(np.zeros(8000), FS)
    with pytest.raises(ValueError, match="transpose"):
        fe.process(np.zeros((8000, 2)), FS)
    bad = _delayed_pair(0)
    bad[0, 10] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        fe.process(bad, FS)
    with pytest.raises(ValueError, match="sampling rate"):
        fe.process(_delayed_pair(0), -1.0)
    with pytest.raises(TypeError):
        fe.process(np.zeros((2, 100), dtype=complex), FS)
    with pytest.raises(ValueError, match="f_max_hz"):
        AuditionConfig(f_max_hz=9000.0)


def test_config_round_trip():
    cfg = AuditionConfig(n_bands=12, coherence_c0=0.8, floor_at_broad=False)
    assert AuditionConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ValueError, match="unknown"):
        AuditionConfig.from_dict({"bands": 3})
