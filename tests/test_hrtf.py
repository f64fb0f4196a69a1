"""HRIR sets (conversion checked on the data itself) and the rigid-sphere head model."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import special

from bvm.datasets import data_path
from bvm.hrtf import HRIRSet, SphereHead, load_mit_kemar, load_sofa, load_ssr_wav, woodworth_itd_s
from bvm.hrtf.sets import ccw_deg_to_project_rad


@pytest.fixture(scope="module")
def qu() -> HRIRSet:
    return load_sofa(data_path("hrtf", "qu_kemar_3m", "KEMAR_HRTFs_lfcorr.sofa"))


@pytest.fixture(scope="module")
def mit() -> HRIRSet:
    return load_mit_kemar(data_path("hrtf", "mit_kemar", "mit_kemar_normal_pinna.npz"))


@pytest.fixture(scope="module")
def fabian() -> HRIRSet:
    return load_ssr_wav(data_path("hrtf", "fabian", "hrirs_fabian_min_phase_eq.wav"), distance_m=2.0)


def _onset_and_level(ir: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per ear: first sample reaching 30 % of the ear's peak, and energy in dB."""
    onset = np.array([np.argmax(np.abs(e) >= 0.3 * np.abs(e).max()) for e in ir])
    return onset, 10.0 * np.log10(np.sum(ir ** 2, axis=-1))


@pytest.mark.parametrize("which", ["qu", "mit", "fabian"])
def test_conversion_on_the_data_right_is_right(which, qu, mit, fabian):
    hr = {"qu": qu, "mit": mit, "fabian": fabian}[which]
    assert hr.ir.shape[1:] == (2, 1024 if which == "fabian" else 512) and hr.fs_hz == 44100.0
    for theta, ipsi in ((math.radians(90.0), 1), (math.radians(-90.0), 0), (math.radians(45.0), 1)):
        i = hr.nearest_index(theta, 0.0)
        assert abs(hr.azimuth[i] - theta) < math.radians(6.0) and abs(hr.elevation[i]) < 1e-9
        onset, level = _onset_and_level(hr.ir[i])
        contra = 1 - ipsi
        assert onset[ipsi] < onset[contra] - 10  # ipsilateral ear first (>= 0.2 ms)
        assert level[ipsi] > level[contra] + 6.0  # and louder
    front = hr.ir[hr.nearest_index(0.0, 0.0)]
    onset, level = _onset_and_level(front)
    assert abs(onset[0] - onset[1]) <= 8 and abs(level[0] - level[1]) < 3.0  # 90 deg: ~32 samples


def test_angle_ranges_and_conversion(qu, mit):
    for hr in (qu, mit):
        assert np.all(hr.azimuth > -math.pi) and np.all(hr.azimuth <= math.pi)
    assert np.allclose(np.degrees(qu.elevation), 0.0) and np.allclose(qu.distance_m, 3.0)
    assert math.degrees(mit.elevation.min()) == pytest.approx(-40.0)
    assert math.degrees(mit.elevation.max()) == pytest.approx(90.0)
    assert np.degrees(ccw_deg_to_project_rad([359.0, 1.0])) == pytest.approx([1.0, -1.0])


def test_nearest_and_interpolate(qu):
    i = qu.nearest_index(math.radians(30.2), math.radians(3.0))
    assert round(math.degrees(qu.azimuth[i])) == 30
    assert np.array_equal(qu.nearest(qu.azimuth[i], 0.0), qu.ir[i])
    assert np.array_equal(qu.interpolate(qu.azimuth[i], 0.0), qu.ir[i])
    mid = qu.interpolate(math.radians(30.5), 0.0)
    a, b = qu.ir[qu.nearest_index(math.radians(30.0), 0.0)], qu.ir[qu.nearest_index(math.radians(31.0), 0.0)]
    assert np.linalg.norm(mid - 0.5 * (a + b)) < 0.2 * np.linalg.norm(a)


def test_nearest_indices_agree_with_nearest_index(mit):
    rng = np.random.default_rng(11)
    th, ph = rng.uniform(-math.pi, math.pi, 300), rng.uniform(-1.4, 1.4, 300)
    d = np.stack([np.cos(ph) * np.sin(th), -np.sin(ph), np.cos(ph) * np.cos(th)], axis=1)  # project frame
    assert list(mit.nearest_indices(d)) == [mit.nearest_index(float(a), float(b)) for a, b in zip(th, ph)]
    with pytest.raises(ValueError, match="unit vectors"):
        mit.nearest_indices(np.array([[0.0, math.nan, 1.0]]))
    with pytest.raises(ValueError, match="unit vectors"):
        mit.nearest_indices(np.zeros(3))


def test_ssr_wav_layout_and_bad_input(fabian, tmp_path):
    from scipy.io import wavfile

    assert fabian.n_dirs == 360 and np.allclose(fabian.elevation, 0.0) and np.allclose(fabian.distance_m, 2.0)
    assert np.degrees(fabian.azimuth[[0, 1, 90, 270]]) == pytest.approx([0.0, -1.0, -90.0, 90.0])  # ccw
    # channel 2k is the left ear of direction k: a synthetic file with the left ear's impulse first
    x = np.zeros((16, 720), dtype=np.int16)
    x[2, 0::2] = 1000
    x[5, 1::2] = -1000
    wavfile.write(tmp_path / "ok.wav", 48000, x)
    h = load_ssr_wav(tmp_path / "ok.wav", distance_m=1.5)
    assert h.fs_hz == 48000.0 and h.ir.shape == (360, 2, 16)
    assert h.ir[7, 0, 2] == pytest.approx(1000 / 32768) and h.ir[7, 1, 5] == pytest.approx(-1000 / 32768)
    wavfile.write(tmp_path / "stereo.wav", 48000, x[:, :2])
    with pytest.raises(ValueError, match="720 channels"):
        load_ssr_wav(tmp_path / "stereo.wav", distance_m=1.0)
    (tmp_path / "cut.wav").write_bytes((tmp_path / "ok.wav").read_bytes()[:30])
    with pytest.raises(ValueError, match="not a readable WAV"):
        load_ssr_wav(tmp_path / "cut.wav", distance_m=1.0)
    with pytest.raises(ValueError, match="distance_m"):
        load_ssr_wav(tmp_path / "ok.wav", distance_m=0.0)
    with pytest.raises(FileNotFoundError):
        load_ssr_wav(tmp_path / "missing.wav", distance_m=1.0)


def test_hrirset_rejects_bad_input():
    with pytest.raises(ValueError, match="n_dirs, 2, n_taps"):
        HRIRSet(np.zeros((3, 1, 8)), np.zeros(3), np.zeros(3), np.ones(3), 44100.0)
    with pytest.raises(ValueError, match="NaN"):
        HRIRSet(np.full((1, 2, 8), np.nan), [0.0], [0.0], [1.0], 44100.0)
    with pytest.raises(FileNotFoundError):
        load_sofa("/nonexistent.sofa")


# ------------------------------------------------------------------ sphere


def _plane_wave(mu: np.ndarray, cos_t: float, n_terms: int = 80) -> np.ndarray:
    """Rayleigh's plane-wave solution (the rho -> infinity limit in Duda & Martens 1998), exp(-iwt):
    ``(1 / mu^2) sum (-i)^(m-1) (2m + 1) P_m(cos t) / h'_m(mu)``."""
    m = np.arange(n_terms)[:, None]
    h_d = special.spherical_jn(m, mu, derivative=True) + 1j * special.spherical_yn(m, mu, derivative=True)
    terms = (2 * m + 1) * ((-1j) ** (m - 1)) * special.eval_legendre(m, cos_t) / h_d
    return terms.sum(axis=0) / mu ** 2


def test_sphere_far_field_matches_plane_wave_solution():
    head = SphereHead()
    f = np.array([200.0, 1000.0, 3000.0, 8000.0])
    mu = 2 * math.pi * f * head.radius_m / head.speed_m_s
    for cos_t in (1.0, 0.3, -0.5, -1.0):
        far = head.series([cos_t], 400.0, f)[0]  # rho = 4571
        ref = np.conj(_plane_wave(mu, cos_t))
        assert np.allclose(np.abs(far), np.abs(ref), rtol=2e-3)
        assert np.allclose(np.angle(far * np.conj(ref)), 0.0, atol=2e-2)


def test_sphere_limits_dc_and_bright_spot():
    head = SphereHead()
    H = head.series([1.0, 0.0, -1.0], 1.5, np.array([0.0, 20000.0]))
    assert np.allclose(H[:, 0], 1.0)
    assert 1.8 < abs(H[0, 1]) < 2.2  # +6 dB pressure doubling facing the source


@pytest.mark.parametrize("lateral_deg", [15.0, 30.0, 60.0, 90.0])
def test_sphere_far_field_itd_near_woodworth(lateral_deg):
    """High-frequency interaural group delay of the far-field sphere vs Woodworth's formula."""
    head = SphereHead()
    f = np.linspace(3000.0, 6000.0, 61)
    H = head.transfer(math.radians(lateral_deg), 0.0, 50.0, f)
    ipd = np.unwrap(np.angle(H[0] / H[1]))  # left phase minus right phase
    itd = -np.polyfit(2 * math.pi * f, ipd, 1)[0]  # phase -w tau: left lags -> positive
    ref = float(woodworth_itd_s(math.radians(lateral_deg), radius_m=head.radius_m))
    assert itd > 0 and abs(itd - ref) < 0.12 * ref


def test_sphere_ild_grows_as_lateral_source_approaches():
    head = SphereHead()
    f = np.array([500.0])
    ild = []
    for r in (3.0, 1.0, 0.5, 0.25, 0.15):
        H = head.transfer(math.radians(90.0), 0.0, r, f)
        ild.append(20 * math.log10(abs(H[1, 0]) / abs(H[0, 0])))
    assert np.all(np.diff(ild) > 0) and ild[-1] - ild[0] > 6.0  # near-field low-frequency ILD
    Hf = head.transfer(0.0, 0.0, 0.5, f)  # median plane: no ILD at any range
    assert abs(abs(Hf[0, 0]) - abs(Hf[1, 0])) < 1e-9


def test_sphere_hrir_right_source_right_ear_first():
    head = SphereHead()
    ir = head.hrir(math.radians(60.0), 0.0, 1.2, fs_hz=44100.0, n_taps=256)
    onset, level = _onset_and_level(ir)
    assert onset[1] < onset[0] and level[1] > level[0]
    with pytest.raises(ValueError, match="head radius"):
        head.hrir(0.0, 0.0, 0.05, fs_hz=44100.0, n_taps=256)
    with pytest.raises(ValueError, match="ear_azimuth_deg"):
        SphereHead(ear_azimuth_deg=0.0)
