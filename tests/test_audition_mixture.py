"""The mixture over calibration groups (:class:`bvm.audition.model.MixtureSensorModel`,
:func:`bvm.audition.multicondition.group_tables`, ``calibrate_pool(mixture=...)``) against
direct float64 formulas, and the front-back symmetry of the rigid sphere."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats
from scipy.signal import fftconvolve

from bvm.audition import AuditionConfig, BinauralFrontEnd, load_sound
from bvm.audition.binaural import BinauralCues
from bvm.audition.calibration import active_span, sphere_ild_db
from bvm.audition.model import BinauralSensorModel, MixtureSensorModel
from bvm.audition.multicondition import (ConditionPlan, CueSamples, MixturePlan, calibrate_pool, cue_tables,
                                         group_tables)
from bvm.audition.synthesis import add_sensor_noise
from bvm.datasets import data_path
from bvm.hrtf import SphereHead
from bvm.hrtf.augment import sphere_set

FS = 16000.0
NB = 6


def _cfg():
    return AuditionConfig(n_bands=NB)


def _fc(cfg):
    return BinauralFrontEnd(cfg).centre_frequencies_hz


def _table(cfg, rng, n_az=24, n_d=2, weights=(1.0, 1.0, 0.0)):
    az = -math.pi + np.arange(n_az) * (2 * math.pi / n_az)
    return BinauralSensorModel(
        config=cfg, azimuth=az, elevation=np.zeros(1), distance_m=np.array([1.0, 2.0])[:n_d],
        itd_mean_s=(6e-4 * np.sin(az) + rng.normal(0, 3e-5, n_az))[None],
        itd_sd_s=rng.uniform(2e-5, 8e-5, (1, n_az)),
        ild_mean_db=rng.normal(0, 6, (1, n_az, n_d, NB)), ild_sd_db=rng.uniform(0.7, 4.0, (1, n_az, n_d, NB)),
        centre_frequencies_hz=_fc(cfg), itd_weight=weights[0], ild_weight=weights[1], fb_weight=weights[2])


def _fake_cues(cfg, rng):
    mask = np.array([True, True, False, True, True, True])
    ild = np.where(mask, rng.normal(0, 5, NB), np.nan)
    return BinauralCues(itd_s=2.1e-4, band_itd_s=np.full(NB, np.nan), ild_db=ild, coherence=np.full(NB, 0.9),
                        mask=mask, detected=True, reason="ok", n_cues=100, fs_hz=cfg.fs_hz,
                        centre_frequencies_hz=_fc(cfg))


def _direct_lr(model, cues):
    """Untempered-then-weighted log N - log B of one table, entry by entry with scipy.stats (no fb term)."""
    c = model.config
    m = cues.mask
    x = cues.ild_db[m]
    n_el, n_az, n_d = model.ild_mean_db.shape[:3]
    out = np.empty((n_el, n_az, n_d))
    for i in range(n_el):
        for j in range(n_az):
            t = stats.norm.logpdf(cues.itd_s, model.itd_mean_s[i, j], model.itd_sd_s[i, j]) + math.log(2 * c.max_itd_s)
            for k in range(n_d):
                ll = (stats.norm.logpdf(x, model.ild_mean_db[i, j, k, m], model.ild_sd_db[i, j, k, m]).sum()
                      + m.sum() * math.log(2 * c.ild_range_db))
                out[i, j, k] = model.itd_weight * t + model.ild_weight * ll
    return out


def _mixture(cfg, seed=0, log_prior=(0.3, -0.2, 0.0)):
    rng = np.random.default_rng(seed)
    base = _table(cfg, rng, weights=(0.7, 0.05, 0.0))
    comps = (_table(cfg, rng, weights=(0.7, 0.05, 0.0)), _table(cfg, rng, weights=(1.1, 0.02, 0.0)))
    kw = {k: getattr(base, k) for k in BinauralSensorModel._ARRAYS}
    return MixtureSensorModel(config=cfg, itd_weight=0.7, ild_weight=0.05, components=comps, log_prior=log_prior,
                              **kw), base, comps, rng


def test_mixture_log_ratio_against_direct_sum():
    cfg = _cfg()
    mix, base, comps, rng = _mixture(cfg)
    cues = _fake_cues(cfg, rng)
    got = mix.log_ratio_table(cues)
    # direct: N = sum_k pi_k N_k, in float64 without logsumexp (the tables keep exp() in range)
    lrs = [_direct_lr(m, cues) for m in (base, *comps)]
    w = np.exp(np.array([0.3, -0.2, 0.0]))
    w /= w.sum()
    shift = max(float(np.max(l)) for l in lrs)
    ref = np.log(sum(wk * np.exp(l - shift) for wk, l in zip(w, lrs))) + shift
    assert np.allclose(got, ref, rtol=1e-9, atol=1e-8)
    assert np.isclose(np.exp(mix.log_prior).sum(), 1.0)
    # bounds of a mixture: max_k (log pi_k + lr_k) <= lr <= max_k lr_k
    lp = np.log(w)[:, None, None, None]
    assert np.all(got >= np.max(np.stack(lrs) + lp, axis=0) - 1e-9)
    assert np.all(got <= np.max(np.stack(lrs), axis=0) + 1e-9)
    # every question uses the mixture: the MAP of localise is the capped mixture's maximum
    th, _, _ = mix.localise(cues)
    j = int(np.argmax(np.clip(got, -cfg.max_log_ratio, cfg.max_log_ratio).max(axis=2)[0]))
    assert abs((th - mix.azimuth[j] + math.pi) % (2 * math.pi) - math.pi) <= math.pi / mix.azimuth.size + 1e-12


def test_mixture_of_identical_tables_is_the_table(tmp_path):
    cfg = _cfg()
    rng = np.random.default_rng(3)
    base = _table(cfg, rng, weights=(0.5, 0.1, 0.2))
    kw = {k: getattr(base, k) for k in BinauralSensorModel._ARRAYS}
    mix = MixtureSensorModel(config=cfg, itd_weight=0.5, ild_weight=0.1, fb_weight=0.2, components=(base, base),
                             **kw)
    cues = _fake_cues(cfg, rng)
    assert np.allclose(mix.log_ratio_table(cues), base.log_ratio_table(cues), atol=1e-10)
    assert np.allclose(np.exp(mix.log_prior), 1 / 3)


def test_mixture_save_load_roundtrip(tmp_path):
    cfg = _cfg()
    mix, _, _, rng = _mixture(cfg, seed=5)
    cues = _fake_cues(cfg, rng)
    back = BinauralSensorModel.load(mix.save(tmp_path / "mix.npz"))
    assert isinstance(back, MixtureSensorModel) and len(back.components) == 2
    assert np.allclose(back.log_prior, mix.log_prior)
    assert [c.itd_weight for c in back.components] == [c.itd_weight for c in mix.components]
    assert np.array_equal(back.log_ratio_table(cues), mix.log_ratio_table(cues))
    back2 = MixtureSensorModel.load(tmp_path / "mix.npz")
    assert np.array_equal(back2.log_ratio_table(cues), mix.log_ratio_table(cues))


def test_mixture_bad_input_is_refused():
    cfg = _cfg()
    mix, base, comps, rng = _mixture(cfg)
    kw = {k: getattr(base, k) for k in BinauralSensorModel._ARRAYS}
    with pytest.raises(ValueError, match="at least one component"):
        MixtureSensorModel(config=cfg, **kw)
    with pytest.raises(ValueError, match="log_prior"):
        MixtureSensorModel(config=cfg, components=comps, log_prior=(0.0, 1.0), **kw)
    with pytest.raises(ValueError, match="log_prior"):
        MixtureSensorModel(config=cfg, components=comps, log_prior=(0.0, math.nan, 1.0), **kw)
    with pytest.raises(TypeError, match="not a mixture"):
        MixtureSensorModel(config=cfg, components=(mix,), **kw)
    other = _table(cfg, rng, n_az=12)
    with pytest.raises(ValueError, match="azimuth"):
        MixtureSensorModel(config=cfg, components=(other,), **kw)
    with pytest.raises(ValueError, match="AuditionConfig"):
        MixtureSensorModel(config=cfg, components=(_table(AuditionConfig(n_bands=NB, max_log_ratio=5.0), rng),),
                           **kw)
    for bad in ({"groups": "rooms"}, {"sd_prior_blocks": -1.0}, {"sd_prior_blocks": math.inf},
                {"pooled_prior": 0.0}, {"pooled_prior": 1.0}, {"pooled_prior": True}):
        with pytest.raises(ValueError):
            MixturePlan(**bad)


def _synthetic_samples(rng, n_sites=8, n_blocks=60):
    sites = -math.pi + np.arange(n_sites) * (2 * math.pi / n_sites)
    site = rng.integers(0, n_sites, n_blocks)
    head = rng.integers(0, 2, n_blocks)
    rt = np.where(rng.random(n_blocks) < 0.5, 0.0, 0.3)
    itd = 6e-4 * np.sin(sites[site]) * (1 + 0.1 * head) + rng.normal(0, 3e-5, n_blocks)
    ild = rng.normal(0, 3, (n_blocks, NB)) + 5 * np.sin(sites[site])[:, None]
    ild[rng.random((n_blocks, NB)) < 0.3] = np.nan
    return CueSamples(sites, ("a", "b"), site, head, rt, np.full(n_blocks, 20.0), itd, ild)


def test_group_tables_against_direct_per_site_formulas():
    cfg = _cfg()
    rng = np.random.default_rng(8)
    s = _synthetic_samples(rng)
    pooled = cue_tables(s, cfg)
    g = s.subset(s.head == 1)
    nu = 2.5
    mu_t, sd_t, mu_l, sd_l = group_tables(g, pooled, cfg, nu)
    for site in range(s.site_azimuth.size):
        v = g.itd_s[g.site == site]
        if v.size >= 2:
            var = ((v.size - 1) * np.var(v, ddof=1) + nu * pooled[1][site] ** 2) / (v.size - 1 + nu)
            assert np.isclose(mu_t[site], v.mean()) and np.isclose(sd_t[site], max(math.sqrt(var), cfg.itd_sd_floor_s))
        else:
            assert mu_t[site] == pooled[0][site] and sd_t[site] == pooled[1][site]
        for band in range(NB):
            x = g.ild_db[g.site == site, band]
            x = x[np.isfinite(x)]
            if x.size >= 4:
                var = ((x.size - 1) * np.var(x, ddof=1) + nu * pooled[3][site, band] ** 2) / (x.size - 1 + nu)
                assert np.isclose(mu_l[site, band], x.mean())
                assert np.isclose(sd_l[site, band], max(math.sqrt(var), cfg.ild_sd_floor_db))
            else:  # too few cues: the pooled entry
                assert mu_l[site, band] == pooled[2][site, band] and sd_l[site, band] == pooled[3][site, band]
    # nu = 0: the group's own sample sd (where enough blocks)
    _, sd0, _, _ = group_tables(g, pooled, cfg, 0.0)
    _, sd_own, _, _ = cue_tables(g, cfg)
    ok = np.bincount(g.site, minlength=s.site_azimuth.size) >= 2
    assert np.allclose(sd0[ok], sd_own[ok])
    with pytest.raises(ValueError, match="sd_prior_blocks"):
        group_tables(g, pooled, cfg, -1.0)


def test_mixture_plan_groups():
    s = _synthetic_samples(np.random.default_rng(9))
    g = MixturePlan(groups="heads").group_masks(s)
    assert [lab for lab, _ in g] == ["a", "b"]
    assert all(np.array_equal(r, s.head == h) for h, (_, r) in enumerate(g))
    g2 = MixturePlan().group_masks(s)
    assert [lab for lab, _ in g2] == ["a anechoic", "a rooms", "b anechoic", "b rooms"]
    assert np.array_equal(sum(r.astype(int) for _, r in g2), np.ones(s.site.size, int))


def test_calibrate_pool_mixture_on_two_spheres():
    from bvm.audition.multicondition import simulate_cues

    sound, fs = load_sound(data_path("sounds", "cmu_arctic_us_axb_a0004.wav"))
    plan = ConditionPlan(site_step_deg=30.0, block_s=0.3, head_scales=(), rt60_s=(0.3,), snr_db=(30.0,),
                         anechoic_blocks=2, room_blocks=1, distances_m=(1.0, 2.0))
    cfg = AuditionConfig(n_bands=16)
    s = simulate_cues([SphereHead(radius_m=0.075), SphereHead(radius_m=0.11)], [(sound, fs)], config=cfg, plan=plan)
    single = calibrate_pool([], [], config=cfg, plan=plan, samples=s)
    mix = calibrate_pool([], [], config=cfg, plan=plan, samples=s, mixture=MixturePlan(groups="heads"))
    assert isinstance(mix, MixtureSensorModel) and len(mix.components) == 2
    assert np.allclose(np.exp(mix.log_prior), [0.2, 0.4, 0.4])
    # component 0 is the single pooled model; the components carry its weights
    assert np.array_equal(mix.itd_mean_s, single.itd_mean_s) and mix.itd_weight == single.itd_weight
    assert all(c.itd_weight == single.itd_weight and c.ild_weight == single.ild_weight for c in mix.components)
    # the large head's component has the larger lateral ITD (group tables are the group's)
    j = int(np.argmin(np.abs(mix.azimuth - math.radians(60))))
    assert mix.components[1].itd_mean_s[0, j] > mix.components[0].itd_mean_s[0, j] + 5e-5
    # on the small head, its own component explains a lateral block better than the pooled table
    head = sphere_set(SphereHead(radius_m=0.075), azimuth_deg=[60.0], fs_hz=FS)
    sig = active_span(sound, fs, 1.0)
    n = int(0.3 * FS)
    x = add_sensor_noise(fftconvolve(sig[None, :n], head.ir[0], axes=-1)[:, :n], 30.0, np.random.default_rng(1))
    cues = BinauralFrontEnd(cfg).process(x, FS)
    assert cues.detected
    j = int(np.argmin(np.abs(mix.azimuth - math.radians(60.0))))  # the true direction's table entry
    own = mix.components[0].log_ratio_table(cues)[0, j]
    assert np.all(own > mix.components[1].log_ratio_table(cues)[0, j])
    assert np.all(own > single.log_ratio_table(cues)[0, j])
    with pytest.raises(TypeError, match="MixturePlan"):
        calibrate_pool([], [], config=cfg, plan=plan, samples=s, mixture="heads")


def test_rigid_sphere_is_front_back_symmetric():
    """The sphere's ears sit at +-90 deg, so a direction (theta, phi) and its mirror (pi - theta, phi)
    make the same angle with each ear: cos(incidence) = +-cos(phi) sin(theta) = +-cos(phi) sin(pi - theta).
    The ear impulse responses, hence every static cue (ITD, ILDs, spectra), are identical, and no
    static-cue localiser can beat a 50 % front-back confusion rate on front/back-balanced directions."""
    head = SphereHead()
    az = np.array([10.0, 35.0, 60.0, -25.0, -70.0])
    front = sphere_set(head, azimuth_deg=az, fs_hz=FS)
    back = sphere_set(head, azimuth_deg=180.0 - az, fs_hz=FS)
    assert np.allclose(front.ir, back.ir, atol=1e-12 * np.abs(front.ir).max())
    th = np.radians(az)
    fc = _fc(AuditionConfig(n_bands=16))
    assert np.allclose(sphere_ild_db(head, th, 0 * th, 1.5, fc), sphere_ild_db(head, math.pi - th, 0 * th, 1.5, fc),
                       atol=1e-9)
    # so the front end sees the same cues, and any estimator returns the same answer for both
    sound, fs = load_sound(data_path("sounds", "cmu_arctic_us_aew_a0001.wav"))
    sig = active_span(sound, fs, 0.5)[: int(0.4 * FS)]
    fe = BinauralFrontEnd(AuditionConfig(n_bands=16))
    a = fe.process(fftconvolve(sig[None], front.ir[1], axes=-1), FS)
    fe.reset()
    b = fe.process(fftconvolve(sig[None], back.ir[1], axes=-1), FS)
    assert a.itd_s == pytest.approx(b.itd_s, abs=1e-9)
    assert np.allclose(np.nan_to_num(a.ild_db), np.nan_to_num(b.ild_db), atol=1e-6)
