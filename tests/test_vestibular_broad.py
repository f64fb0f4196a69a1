"""Real data: the five shipped BROAD trials with optical ground truth (Laidig et al. 2021).

The default configuration was tuned on trials 01, 10 and 24 and is checked here on all five;
06 (fast rotation) and 15 (fast translation) are held out (``benchmarks/bench_vestibular.py``
prints the tuning and a leave-one-trial-out cross-validation). Targets (issue 13), on whole
trials: inclination RMS <= 1.1x the best of x-io Fusion / Madgwick / Mahony (6-axis), and
1 s rotation increments < 1 deg RMS, or <= 1.1x the best peer where no peer gets under 1 deg.
"""

import shutil
import warnings

import numpy as np
import pytest
import scipy.io
from scipy.spatial.transform import Rotation

from bvm.datasets import data_path
from bvm.vestibular import VestibularFilter
from bvm.vestibular.broad import BROAD_TRIALS, load_broad_trial
from bvm.vestibular.metrics import inclination_error_rad, increment_error_rad, score
from bvm.vestibular.peers import PEERS, run_peer

MOVEMENT_S = 30.0
RATIO = 1.1


@pytest.fixture(scope="module", params=BROAD_TRIALS)
def trial(request):
    return load_broad_trial(request.param)


def test_loader_shapes_and_nan_rows():
    tr = load_broad_trial(BROAD_TRIALS[0])
    assert tr.gyro_rad_s.shape == tr.accel_m_s2.shape == (tr.n, 3)
    assert tr.quat_true.shape == (tr.n, 4) and tr.movement.dtype == bool
    assert tr.sampling_rate_hz == pytest.approx(285.714, abs=1e-3)
    assert np.isnan(tr.quat_true).any(axis=1).sum() > 0  # lost markers exist...
    assert np.all(np.isfinite(tr.gyro_rad_s)) and np.all(np.isfinite(tr.accel_m_s2))  # ...IMU data complete
    # at rest the accelerometer reads +g up in the IMU frame: R_true^T [0, 0, g] (ENU, z up)
    k = 200
    up = Rotation.from_quat(tr.quat_true[k], scalar_first=True).inv().apply([0.0, 0.0, 9.81])
    assert np.degrees(np.arccos(np.dot(up, tr.accel_m_s2[k]) / np.linalg.norm(up) /
                                np.linalg.norm(tr.accel_m_s2[k]))) < 1.0
    assert "tapping" in load_broad_trial("24_disturbed_tapping_A").description


def test_any_trial_loads_by_path_and_bad_files_get_clear_errors(tmp_path):
    src = data_path("imu", "broad", "15_undisturbed_fast_translation_A.mat")
    copy = tmp_path / "15_undisturbed_fast_translation_A.mat"
    shutil.copy(src, copy)
    by_path, by_name = load_broad_trial(copy), load_broad_trial("15_undisturbed_fast_translation_A")
    assert by_path.name == by_name.name and np.array_equal(by_path.gyro_rad_s, by_name.gyro_rad_s)
    assert "fast translational" in by_path.description  # from the shipped trials.json
    with pytest.raises(ValueError, match="shipped name"):
        load_broad_trial("99_unknown")
    with pytest.raises(FileNotFoundError, match="does not exist"):
        load_broad_trial(tmp_path / "missing.mat")
    cut = tmp_path / "cut.mat"
    cut.write_bytes(src.read_bytes()[:5000])
    with pytest.raises(ValueError, match="cannot read|inconsistent|missing"):
        load_broad_trial(cut)
    other = tmp_path / "other.mat"
    scipy.io.savemat(other, {"imu_gyr": np.zeros((5, 3))})
    with pytest.raises(ValueError, match=r"fields \['imu_acc'"):
        load_broad_trial(other)
    with pytest.raises(ValueError, match="unknown peer"):
        run_peer("kalman", np.zeros((3, 3)), np.zeros((3, 3)), 100.0)


def test_metrics_against_scipy():
    rng = np.random.default_rng(0)
    qt = Rotation.random(200, random_state=1).as_quat(scalar_first=True)
    qe = (Rotation.from_rotvec(0.05 * rng.normal(size=(200, 3))) * Rotation.from_quat(qt, scalar_first=True))
    qe = qe.as_quat(scalar_first=True)
    qt[5] = np.nan
    inc = inclination_error_rad(qe, qt)
    ue = Rotation.from_quat(qe[6:], scalar_first=True).inv().apply([0, 0, 1.0])
    ut = Rotation.from_quat(qt[6:], scalar_first=True).inv().apply([0, 0, 1.0])
    assert np.allclose(inc[6:], np.arccos(np.clip(np.sum(ue * ut, axis=1), -1, 1)), atol=1e-7)
    assert np.isnan(inc[5])
    w = 3
    err = increment_error_rad(qe, qt, w)
    Re, Rt = Rotation.from_quat(qe[6:], scalar_first=True), Rotation.from_quat(qt[6:], scalar_first=True)
    ref = ((Re[:-w].inv() * Re[w:]).inv() * (Rt[:-w].inv() * Rt[w:])).magnitude()
    assert np.allclose(err[6:], ref, atol=1e-9)
    assert np.isnan(err[2]) and np.isnan(err[5])  # windows touching the NaN row


def _score(q, tr, s=slice(None)):
    return score(q, tr.quat_true[s], tr.movement[s], rate_hz=tr.sampling_rate_hz)


def test_whole_trials_against_the_best_peer(trial):
    pytest.importorskip("imufusion")
    pytest.importorskip("ahrs")
    tr = trial
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # real data: no unit, saturation or free-fall report is due
        r = VestibularFilter().run(tr.gyro_rad_s, tr.accel_m_s2, tr.t_s)
    assert not r.gyro_saturated.any()
    ours = _score(r.orientation, tr)
    peers = [_score(run_peer(p, tr.gyro_rad_s, tr.accel_m_s2, tr.sampling_rate_hz), tr) for p in PEERS]
    best_incl = min(p["inclination_rms_deg"] for p in peers)
    best_inc = min(p["increment_1s_rms_deg"] for p in peers)
    assert ours["inclination_rms_deg"] <= RATIO * best_incl, (ours, best_incl)
    limit = 1.0 if best_inc < 1.0 else RATIO * best_inc
    assert ours["increment_1s_rms_deg"] < limit, (ours, best_inc)


def test_particle_filter_agrees_with_the_gaussian_filter_on_real_data(trial):
    tr = trial
    k0 = int(np.flatnonzero(tr.movement)[0])
    s = slice(0, k0 + int(MOVEMENT_S * tr.sampling_rate_hz))
    g, a, t = tr.gyro_rad_s[s], tr.accel_m_s2[s], tr.t_s[s]
    rp = VestibularFilter(method="particle", seed=0).run(g, a, t)
    rg = VestibularFilter(method="gaussian").run(g, a, t)
    sp, sg = _score(rp.orientation, tr, s), _score(rg.orientation, tr, s)
    assert sp["inclination_rms_deg"] < 1.3 * sg["inclination_rms_deg"] + 0.1
    assert sp["increment_1s_rms_deg"] < 1.3 * sg["increment_1s_rms_deg"] + 0.1
    # the two reported tilt uncertainties agree within a factor 1.5 (the heading part is analytic in both)
    ratio = np.nanmedian(np.sqrt(rp.orientation_cov_rad2[k0:, 0, 0] / rg.orientation_cov_rad2[k0:, 0, 0]))
    assert 1 / 1.5 < ratio < 1.5
