"""``bvm calibrate-audio`` end to end (quick mode) and the saved model's use."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.io import wavfile
from scipy.signal import fftconvolve

from bvm.audition import BinauralFrontEnd, BinauralSensorModel, load_sound, render_binaural
from bvm.audition.calibration import active_span
from bvm.cli import main
from bvm.datasets import data_path
from bvm.grid import GridSpec
from bvm.hrtf import load_sofa, load_ssr_wav
from bvm.hrtf.augment import resample_set


def test_calibrate_audio_cli_quick(tmp_path, capsys):
    out = tmp_path / "qu.npz"
    assert main(["calibrate-audio", "--out", str(out), "--source", "qu", "--quick", "--no-progress"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["out"] == str(out) and out.is_file()
    model = BinauralSensorModel.load(out)
    sig, fs = load_sound(data_path("sounds", "cmu_arctic_us_axb_a0005.wav"))
    x = render_binaural(active_span(sig, fs, 0.5), fs, theta=math.radians(-125.0), phi=0.0, distance_m=3.0,
                        hrirs=load_sofa(data_path("hrtf", "qu_kemar_3m", "KEMAR_HRTFs_lfcorr.sofa")),
                        noise_db=30.0, rng=np.random.default_rng(0))
    cues = BinauralFrontEnd(model.config).process(x, fs)
    est = model.source_posterior(cues, GridSpec(n_rho=10, d_theta_deg=2.0, d_phi_deg=10.0))
    assert est.detected and abs(math.degrees(est.theta) + 125.0) <= 4.0  # behind, to the left


def _fabian_recordings(folder, degrees, seconds=1.0):
    """Two-channel WAVs of the test talker through FABIAN's measured responses (midline 3 deg to the right)."""
    sig, fs = load_sound(data_path("sounds", "cmu_arctic_us_aew_a0001.wav"))
    fab = resample_set(load_ssr_wav(data_path("hrtf", "fabian", "hrirs_fabian_min_phase_eq.wav"), distance_m=2.0), fs)
    sig = active_span(sig, fs, 6.0)
    rng = np.random.default_rng(4)
    n = int(seconds * fs)
    rows = ["wav,azimuth_deg"]
    for k, deg in enumerate(degrees):
        i = fab.nearest_index(math.radians(deg), 0.0)
        st = int(rng.integers(0, sig.size - n))
        x = fftconvolve(sig[None, st: st + n], fab.ir[i], axes=-1)[:, :n]
        x = x + 10 ** (-30 / 20) * np.sqrt(np.mean(x ** 2)) * rng.standard_normal(x.shape)
        wavfile.write(folder / f"rec{k}.wav", int(fs), (x.T / np.abs(x).max() * 0.5 * 32767).astype(np.int16))
        rows.append(f"rec{k}.wav,{math.degrees(fab.azimuth[i]):.3f}")
    (folder / "labels.csv").write_text("\n".join(rows) + "\n")
    return folder / "labels.csv"


def test_adapt_audio_cli_fits_a_measured_heads_midline(tmp_path, capsys):
    """``bvm adapt-audio`` on recordings of FABIAN at known frontal directions: the shipped model's fit
    puts the midline to the right (negative azimuth) and writes the adapted model and the fit beside it."""
    labels = _fabian_recordings(tmp_path, (-27, -19, -11, -5, 1, 7, 15, 23))
    out = tmp_path / "adapted.npz"
    assert main(["adapt-audio", str(labels), "--out", str(out), "--no-progress"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["blocks"] == 16 and info["blocks_heard"] >= 14
    assert -5.0 <= info["midline_offset_deg"] <= -1.0, info
    saved = json.loads(out.with_suffix(".json").read_text())
    assert saved["midline_offset_deg"] == info["midline_offset_deg"] and saved["config"]["label_sd_deg"] == 1.0
    model = BinauralSensorModel.load(out)
    assert math.degrees(model.midline_rad) == pytest.approx(info["midline_offset_deg"], abs=1e-3)
    assert info["itd_scale_fitted"] and saved["config"]["itd_scale_choice"] == "always"
    by_evidence = tmp_path / "by_evidence.npz"
    assert main(["adapt-audio", str(labels), "--out", str(by_evidence), "--itd-scale", "evidence", "--no-progress"]) == 0
    ev = json.loads(capsys.readouterr().out)
    assert ev["config"]["itd_scale_choice"] == "evidence"
    assert ev["itd_scale_log_evidence_ratio_nats"] == info["itd_scale_log_evidence_ratio_nats"]  # same labels, grid
    assert ev["itd_scale_fitted"] == (ev["itd_scale_log_evidence_ratio_nats"] > 0)
    assert ev["itd_scale_fitted"] or ev["itd_scale"] == 1.0


def test_adapt_audio_cli_refuses_bad_input(tmp_path, capsys):
    out = tmp_path / "a.npz"
    (tmp_path / "no_az.csv").write_text("wav\nx.wav\n")
    assert main(["adapt-audio", str(tmp_path / "no_az.csv"), "--out", str(out)]) == 2
    assert "missing column(s) azimuth_deg" in capsys.readouterr().err
    wavfile.write(tmp_path / "mono.wav", 16000, np.zeros(16000, np.int16))
    (tmp_path / "mono.csv").write_text("wav,azimuth_deg\nmono.wav,10\n")
    assert main(["adapt-audio", str(tmp_path / "mono.csv"), "--out", str(out)]) == 2
    assert "needs 2 channels" in capsys.readouterr().err
    (tmp_path / "trunc.wav").write_bytes(b"RIFF\x10\x00\x00\x00WAVEfmt ")
    (tmp_path / "trunc.csv").write_text("wav,azimuth_deg\ntrunc.wav,10\n")
    assert main(["adapt-audio", str(tmp_path / "trunc.csv"), "--out", str(out)]) == 2
    assert "not a readable WAV file" in capsys.readouterr().err
    (tmp_path / "nan.csv").write_text("wav,azimuth_deg\nmono.wav,north\n")
    assert main(["adapt-audio", str(tmp_path / "nan.csv"), "--out", str(out)]) == 2
    assert "line 2: azimuth_deg / elevation_deg must be numbers" in capsys.readouterr().err
    wavfile.write(tmp_path / "short.wav", 16000, np.zeros((100, 2), np.int16))
    (tmp_path / "short.csv").write_text("wav,azimuth_deg\nshort.wav,10\n")
    assert main(["adapt-audio", str(tmp_path / "short.csv"), "--out", str(out), "--no-progress"]) == 2
    assert "shorter than one block" in capsys.readouterr().err
    assert not out.exists()
