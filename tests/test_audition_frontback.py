"""The ILDs' front-back term of the binaural model (``fb_weight``) and its fitted weights
(:func:`bvm.audition.multicondition.fit_tempering_fb`), against direct formulas."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy import stats
from scipy.signal import fftconvolve
from scipy.special import logsumexp

from bvm.audition import AuditionConfig, BinauralFrontEnd, load_sound
from bvm.audition.calibration import active_span
from bvm.audition.model import BinauralSensorModel, front_back_mirror, front_back_term
from bvm.audition.multicondition import (ConditionPlan, calibrate_pool, cue_tables, fit_tempering, fit_tempering_fb,
                                         simulate_cues, site_log_ratios)
from bvm.audition.synthesis import add_sensor_noise
from bvm.datasets import data_path
from bvm.hrtf import SphereHead
from bvm.hrtf.augment import sphere_set

FS = 16000.0


def _wrap(a):
    return (np.asarray(a) + math.pi) % (2 * math.pi) - math.pi


def _mirror_brute(az: np.ndarray) -> np.ndarray:
    """Index of the azimuth nearest (on the circle) to pi - theta, by exhaustive search."""
    d = np.abs(_wrap((math.pi - az)[:, None] - az[None, :]))
    return np.argmin(d, axis=1)


@pytest.mark.parametrize("n", [12, 72, 360])
def test_front_back_mirror_known_answers(n):
    az = -math.pi + np.arange(n) * (2 * math.pi / n)
    m = front_back_mirror(az)
    assert np.array_equal(m, _mirror_brute(az))
    assert np.array_equal(m[m], np.arange(n))  # an involution
    deg = np.rint(np.degrees(az)).astype(int)
    idx = {int(d): i for i, d in enumerate(deg)}
    assert m[idx[0]] == idx[-180] and m[idx[90]] == idx[90] and m[idx[-90]] == idx[-90]
    if n % 12 == 0:
        assert m[idx[30]] == idx[150] and m[idx[-60]] == idx[-120]


def test_front_back_term_identities():
    rng = np.random.default_rng(0)
    n = 72
    mirror = front_back_mirror(-math.pi + np.arange(n) * (2 * math.pi / n))
    L = rng.normal(0.0, 20.0, size=(5, n))
    t = front_back_term(L, mirror, axis=1)
    assert np.all(t <= math.log(2.0) + 1e-12)
    # the two mirror images share one probability: P(front) + P(back) = 1 with t = log 2 P
    assert np.allclose(np.exp(t) / 2 + np.exp(t[:, mirror]) / 2, 1.0)
    # direct formula, per element
    ref = np.array([[math.log(2.0) - math.log1p(math.exp(L[r, mirror[j]] - L[r, j])) for j in range(n)]
                    for r in range(L.shape[0])])
    assert np.allclose(t, ref, atol=1e-12)
    # ILDs that cannot tell front from back give no front-back evidence
    sym = rng.normal(size=n)
    sym = 0.5 * (sym + sym[mirror])
    assert np.allclose(front_back_term(sym[None], mirror, axis=1), 0.0, atol=1e-12)


@pytest.fixture(scope="module")
def pool():
    """Two sphere radii, 30-deg sites, anechoic + one room time, two SNRs."""
    sound, fs = load_sound(data_path("sounds", "cmu_arctic_us_axb_a0004.wav"))
    plan = ConditionPlan(site_step_deg=30.0, block_s=0.3, head_scales=(1.05,), rt60_s=(0.3,),
                         snr_db=(30.0, 20.0), distances_m=(1.0, 2.0))
    cfg = AuditionConfig(n_bands=16)
    s = simulate_cues([SphereHead(radius_m=0.0875), SphereHead(radius_m=0.095)], [(sound, fs)], config=cfg, plan=plan)
    return s, cfg, plan


def _cues(cfg, theta_deg=50.0, seed=4):
    head = sphere_set(SphereHead(radius_m=0.09), azimuth_deg=[theta_deg], fs_hz=FS)
    sound, fs = load_sound(data_path("sounds", "cmu_arctic_us_aew_a0001.wav"))
    sig = active_span(sound, fs, 1.0)
    n = int(0.3 * FS)
    x = add_sensor_noise(fftconvolve(sig[None, :n], head.ir[0], axes=-1)[:, :n], 30.0, np.random.default_rng(seed))
    cues = BinauralFrontEnd(cfg).process(x, FS)
    assert cues.detected
    return cues


def test_log_ratio_table_with_front_back_term_against_direct_formula(pool, tmp_path):
    s, cfg, plan = pool
    base = calibrate_pool([], [], config=cfg, plan=plan, samples=s)
    assert base.fb_weight == 0.0
    kw = {k: getattr(base, k) for k in BinauralSensorModel._ARRAYS}
    model = BinauralSensorModel(config=cfg, provenance="test", itd_weight=0.4, ild_weight=0.05, fb_weight=0.3, **kw)
    cues = _cues(cfg)
    got = model.log_ratio_table(cues)
    # direct: per entry, normals of scipy.stats, the mirror found by exhaustive search
    m = cues.mask
    x = np.clip(cues.ild_db[m], -cfg.ild_range_db, cfg.ild_range_db)
    tau = float(np.clip(cues.itd_s, -cfg.max_itd_s, cfg.max_itd_s))
    n_el, n_az, n_d = model.ild_mean_db.shape[:3]
    L = np.empty((n_el, n_az, n_d))
    T = np.empty((n_el, n_az))
    for i in range(n_el):
        for j in range(n_az):
            T[i, j] = stats.norm.logpdf(tau, model.itd_mean_s[i, j], model.itd_sd_s[i, j]) + math.log(2 * cfg.max_itd_s)
            for k in range(n_d):
                L[i, j, k] = (stats.norm.logpdf(x, model.ild_mean_db[i, j, k, m], model.ild_sd_db[i, j, k, m]).sum()
                              + m.sum() * math.log(2 * cfg.ild_range_db))
    mir = _mirror_brute(model.azimuth)
    fb = math.log(2.0) - np.logaddexp(0.0, L[:, mir, :] - L)
    ref = 0.4 * T[:, :, None] + 0.05 * L + 0.3 * fb
    assert np.allclose(got, ref, rtol=1e-9, atol=1e-7)
    # fb_weight = 0 is the model without the term; save / load keeps the weight
    plain = BinauralSensorModel(config=cfg, itd_weight=0.4, ild_weight=0.05, **kw)
    assert np.allclose(plain.log_ratio_table(cues), 0.4 * T[:, :, None] + 0.05 * L, rtol=1e-9, atol=1e-7)
    back = BinauralSensorModel.load(model.save(tmp_path / "fb.npz"))
    assert back.fb_weight == 0.3 and np.array_equal(back.log_ratio_table(cues), got)
    # every question uses the capped evidence, the term included
    assert np.array_equal(model.capped_log_ratio_table(cues), np.clip(got, -cfg.max_log_ratio, cfg.max_log_ratio))
    for bad in (-0.1, math.nan, True):
        with pytest.raises(ValueError, match="fb_weight"):
            BinauralSensorModel(config=cfg, fb_weight=bad, **kw)


def _cv_terms(s, cfg):
    out = []
    for h in np.unique(s.head):
        lt, ll = site_log_ratios(s.subset(s.head == h), cue_tables(s.subset(s.head != h), cfg), cfg)
        mir = _mirror_brute(s.site_azimuth)
        fb = math.log(2.0) - np.logaddexp(0.0, ll[:, mir] - ll)
        out.append((lt, ll, fb, s.site[s.head == h]))
    return out


def test_fit_tempering_fb_log_score_and_error_criteria(pool):
    s, cfg, _ = pool
    grid = ((0.25, 1.0), (0.05, 0.2, 1.0))
    # without the term it is fit_tempering
    wt, wl, wf, score = fit_tempering_fb(s, cfg, grid, (0.0,))
    assert (wt, wl, score) == pytest.approx(fit_tempering(s, cfg, grid)) and wf == 0.0
    terms = _cv_terms(s, cfg)
    n = s.site.size

    def log_score(a, b, c):
        return sum(float(np.sum((z := a * lt + b * ll + c * fb)[np.arange(st.size), st] - logsumexp(z, axis=1)))
                   for lt, ll, fb, st in terms) / n

    fb_grid = (0.0, 0.1, 1.0)
    wt, wl, wf, score = fit_tempering_fb(s, cfg, grid, fb_grid)
    cands = {(a, b, c): log_score(a, b, c) for a in grid[0] for b in grid[1] for c in fb_grid}
    assert score == pytest.approx(max(cands.values())) and cands[(wt, wl, wf)] == pytest.approx(score)

    def capped_error(a, b, c):
        errs = []
        for lt, ll, fb, st in terms:
            est = s.site_azimuth[np.argmax(a * lt + b * ll + c * fb, axis=1)]
            errs.append(np.mean(np.minimum(np.abs(np.degrees(_wrap(est - s.site_azimuth[st]))), 30.0)))
        return float(np.mean(errs))

    wt, wl, wf, score = fit_tempering_fb(s, cfg, grid, fb_grid, criterion="error")
    errs = {k: capped_error(*k) for k in cands}
    # the direction of the weights is a minimiser of the capped error (scaling leaves the MAP alone)
    ratio_hits = [k for k in cands if np.allclose(np.array(k) / k[0], np.array([wt, wl, wf]) / wt)]
    assert ratio_hits and min(errs[k] for k in ratio_hits) == pytest.approx(min(errs.values()))
    assert capped_error(wt, wl, wf) == pytest.approx(min(errs.values()))
    # its length maximises the log score among the common factors searched, and the score is that
    assert score == pytest.approx(log_score(wt, wl, wf))
    k0 = ratio_hits[0]
    for sc in (0.25, 0.5, 2.0, 4.0):
        assert log_score(*(sc * np.array(k0))) <= score + 1e-9
    with pytest.raises(ValueError, match="criterion"):
        fit_tempering_fb(s, cfg, grid, fb_grid, criterion="median")


def test_calibrate_pool_tempering_options(pool):
    s, cfg, plan = pool
    m = calibrate_pool([], [], config=cfg, plan=plan, samples=s, tempering="front_back_error")
    assert m.fb_weight >= 0.0 and json.loads(m.provenance)["tempering"] == "front_back_error"
    assert calibrate_pool([], [], config=cfg, plan=plan, samples=s).fb_weight == 0.0
    with pytest.raises(ValueError, match="tempering"):
        calibrate_pool([], [], config=cfg, plan=plan, samples=s, tempering="bogus")
