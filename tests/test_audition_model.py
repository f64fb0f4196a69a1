"""The Bayesian binaural sensor model (Fig. 6): calibration, questions 1 and 2, persistence,
held-out accuracy on the KEMAR data, and the map's behaviour with the real BVM (Fig. 11b)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy import stats

from bvm.audition import (AuditionConfig, BinauralFrontEnd, BinauralSensorModel, CalibrationPlan,
                          calibrate, load_sound, render_binaural)
from bvm.audition.calibration import active_span
from bvm.datasets import data_path
from bvm.geometry import angles_to_direction, direction_to_angles, head_rotation
from bvm.grid import GridSpec
from bvm.hrtf import load_sofa

SPEC = GridSpec(n_rho=3, d_theta_deg=2.0, d_phi_deg=10.0)
PLAN = CalibrationPlan(snr_db=(20.0,), block_s=0.5, max_blocks_per_sound=2,
                       distances_m=tuple(float(r) for r in SPEC.rho_centers))


@pytest.fixture(scope="module")
def qu():
    return load_sofa(data_path("hrtf", "qu_kemar_3m", "KEMAR_HRTFs_lfcorr.sofa"))


@pytest.fixture(scope="module")
def model(qu):
    az = np.rint(np.degrees(qu.azimuth)).astype(int)
    sound = load_sound(data_path("sounds", "cmu_arctic_us_aew_a0001.wav"))
    return calibrate(qu.subset(az % 10 == 0), [sound], plan=PLAN)


@pytest.fixture(scope="module")
def test_speech():
    sig, fs = load_sound(data_path("sounds", "cmu_arctic_us_axb_a0004.wav"))
    return active_span(sig, fs, 0.6), fs


def _cues(model, qu, speech, theta_deg, snr_db=30.0, seed=0):
    sig, fs = speech
    x = render_binaural(sig, fs, theta=math.radians(theta_deg), phi=0.0, distance_m=3.0, hrirs=qu,
                        noise_db=snr_db, rng=np.random.default_rng(seed))
    return BinauralFrontEnd(model.config).process(x, fs)


def _ang_err_deg(a, b):
    return abs((math.degrees(a - b) + 180.0) % 360.0 - 180.0)


def test_model_tables(model):
    assert model.azimuth.size == 360 and model.elevation.size == 1
    assert model.ild_mean_db.shape == (1, 360, SPEC.n_rho, 32)
    j90, jm90 = np.argmin(np.abs(model.azimuth - math.pi / 2)), np.argmin(np.abs(model.azimuth + math.pi / 2))
    assert model.itd_mean_s[0, j90] > 500e-6 and model.itd_mean_s[0, jm90] < -500e-6
    mid = (model.centre_frequencies_hz > 2000.0) & (model.centre_frequencies_hz < 5000.0)
    assert model.ild_mean_db[0, j90, 0, mid].mean() > 5.0  # right source: right ear louder
    assert model.ild_mean_db[0, jm90, 0, mid].mean() < -5.0


def test_likelihood_question1(model, qu, test_speech):
    cues = _cues(model, qu, test_speech, 40.0)
    L = model.likelihood(cues, SPEC)
    assert L.dtype == np.float32 and L.shape == (2, *SPEC.shape)
    assert np.all(np.isfinite(L)) and np.all(L > 0)
    ratio = L[1] / L[0]
    assert ratio.min() >= 1.0  # floor_at_broad: never speaks against an occupant
    assert ratio.max() <= 0.5 + 0.5 * math.exp(model.config.max_log_ratio) * (1 + 1e-6)
    j = int(np.argmin(np.abs(SPEC.theta_centers - math.radians(40.0))))
    # the source's direction is the most likely, and clearly raised (two such blocks: odds x 400)
    assert ratio[:, j].max() == ratio.max() > 20.0
    far = np.abs(SPEC.theta_centers - math.radians(40.0)) > math.radians(45.0)
    far &= np.abs(SPEC.theta_centers - math.radians(140.0)) > math.radians(45.0)  # and its cone mirror
    assert np.all(ratio[:, far] == 1.0)  # elsewhere: what silence gives
    quiet = BinauralFrontEnd(model.config).process(np.zeros((2, 8000)), 16000.0)
    assert np.array_equal(model.likelihood(quiet, SPEC), np.ones((2, *SPEC.shape), np.float32))


def _log_normals_slow(model, cues):
    """log N_x(Z) - log B(Z) of every table entry x = (elevation, azimuth, distance), scipy.stats in float64."""
    c = model.config
    m = cues.mask
    out = np.empty(model.ild_mean_db.shape[:3])
    for ie in range(out.shape[0]):
        for ja in range(out.shape[1]):
            n_t = stats.norm.logpdf(cues.itd_s, model.itd_mean_s[ie, ja], model.itd_sd_s[ie, ja])
            for kd in range(out.shape[2]):
                n_c = n_t + stats.norm.logpdf(cues.ild_db[m], model.ild_mean_db[ie, ja, kd, m],
                                              model.ild_sd_db[ie, ja, kd, m]).sum()
                out[ie, ja, kd] = n_c + math.log(2 * c.max_itd_s) + m.sum() * math.log(2 * c.ild_range_db)
    return out


def test_itd_misfit_gate_refuses_cues_no_single_direction_explains(model, qu, test_speech):
    # Before: in two_speakers (audio only, seed 2) 18 of 90 blocks, heard while both talkers spoke,
    # had ILDs that favoured a direction behind the head whose ITD the measured one contradicted by
    # 2-11 standard deviations; each raised that direction for good.
    gate = 3.3
    cues = _cues(model, qu, test_speech, 40.0)
    slow = _log_normals_slow(model, cues)  # the MAP entry, straight from Fig. 6 in float64
    i, j, _ = np.unravel_index(int(np.argmax(slow)), slow.shape)
    expected = abs(cues.itd_s - model.itd_mean_s[i, j]) / model.itd_sd_s[i, j]
    assert model.itd_misfit_sd(cues) == pytest.approx(expected, rel=1e-9)
    assert model.itd_misfit_sd(cues) < gate  # one source explains its own cues
    # two sources at once: the ILDs of a talker at 40 deg, the ITD of one at -70 deg
    mixed = dataclasses.replace(cues, itd_s=_cues(model, qu, test_speech, -70.0).itd_s)
    assert model.itd_misfit_sd(mixed) > gate
    gated = dataclasses.replace(model, config=dataclasses.replace(model.config, max_itd_misfit_sd=gate))
    assert np.array_equal(gated.likelihood(mixed, SPEC), np.ones((2, *SPEC.shape), np.float32))
    assert not gated.source_posterior(mixed, SPEC).detected
    assert model.source_posterior(mixed, SPEC).detected  # without the gate it is heard
    np.testing.assert_array_equal(gated.likelihood(cues, SPEC), model.likelihood(cues, SPEC))
    assert gated.source_posterior(cues, SPEC).theta == model.source_posterior(cues, SPEC).theta
    for bad in (0.0, -1.0, math.nan, math.inf, True):
        with pytest.raises(ValueError, match="max_itd_misfit_sd"):
            AuditionConfig(max_itd_misfit_sd=bad)


@pytest.mark.parametrize("density", ["mixture", "broad"])
def test_likelihood_against_slow_reference(model, qu, test_speech, density):
    """Per cell, straight from Fig. 6 in float64 with scipy.stats, on a coarse grid and a turned head.

    ``"mixture"``: P(Z | S_C = 0) = (1/n) sum_x N_x(Z) over the n table entries; ``"broad"``: the
    uniform densities. Cells more than 30 deg of head elevation from the (horizontal) calibration,
    or more than 30 deg of map elevation from the neck's horizontal plane: 1.
    """
    spec = GridSpec(n_rho=2, d_theta_deg=30.0, d_phi_deg=30.0)
    R = head_rotation(math.radians(25.0), math.radians(10.0))
    mdl = dataclasses.replace(model, config=dataclasses.replace(model.config, no_source_density=density))
    cues = _cues(mdl, qu, test_speech, -60.0)
    L = mdl.likelihood(cues, spec, R_EH=R).astype(np.float64)
    c = mdl.config
    table = _log_normals_slow(mdl, cues)
    if density == "mixture":
        table = table - np.log(np.mean(np.exp(table - table.max()))) - table.max()
    lrr = np.log(mdl.distance_m)
    n_flat = 0
    for i, rho in enumerate(spec.rho_centers):
        for j, th in enumerate(spec.theta_centers):
            for k, ph in enumerate(spec.phi_centers):
                d_h = R.T @ angles_to_direction(th, ph)
                th_h, ph_h = direction_to_angles(d_h)
                ja = int(np.argmin([abs(_ang_err_deg(a, float(th_h))) for a in mdl.azimuth]))
                kd = int(np.argmin(np.abs(lrr - math.log(rho))))
                lr = min(max(table[0, ja, kd], 0.0), c.max_log_ratio)
                expected = 0.5 * 1.0 + 0.5 * math.exp(lr)  # P(Z|O=1)/P(Z|O=0), Fig. 6 table
                if (abs(math.degrees(float(ph_h))) > c.elevation_margin_deg
                        or abs(math.degrees(float(ph))) > c.neck_elevation_limit_deg):
                    expected, n_flat = 1.0, n_flat + 1
                assert L[1, i, j, k] / L[0, i, j, k] == pytest.approx(expected, rel=1e-5)
    assert n_flat > 0  # the test covers the elevation margin


def test_neck_elevation_limit_holds_whatever_the_head_tilt(model, qu, test_speech):
    """Head tilted 40 deg up: with the head-frame margin alone, cells up to 70 deg of map elevation
    are raised; the neck-frame limit leaves every cell beyond 30 deg of map elevation at 1 and the
    others as they were."""
    spec = GridSpec(n_rho=2, d_theta_deg=10.0, d_phi_deg=10.0)
    R = head_rotation(0.0, math.radians(40.0))
    cues = _cues(model, qu, test_speech, 20.0)
    free = dataclasses.replace(model, config=dataclasses.replace(model.config, neck_elevation_limit_deg=90.0))
    ratio_free = free.likelihood(cues, spec, R_EH=R)[1]
    ratio = model.likelihood(cues, spec, R_EH=R)[1]
    high = np.abs(np.degrees(spec.phi_centers)) > model.config.neck_elevation_limit_deg
    assert (ratio_free[:, :, high] > 1.5).any()  # the tilted head's meridians reach high up
    assert np.all(ratio[:, :, high] == 1.0)
    np.testing.assert_array_equal(ratio[:, :, ~high], ratio_free[:, :, ~high])
    with pytest.raises(ValueError, match="neck_elevation_limit_deg"):
        dataclasses.replace(model.config, neck_elevation_limit_deg=120.0)


def test_mixture_raises_only_what_the_cues_favour_over_the_others(model, qu, test_speech):
    """With P(Z | S_C = 0) the table's mixture, far fewer cells are raised than with the broad density,
    and the raised ones lie around the true direction (or its front-back mirror)."""
    cues = _cues(model, qu, test_speech, 40.0)
    raised = {}
    for density in ("mixture", "broad"):
        mdl = dataclasses.replace(model, config=dataclasses.replace(model.config, no_source_density=density))
        L = mdl.likelihood(cues, SPEC)
        raised[density] = (L[1] / L[0] > 1.5).any(axis=(0, 2))  # per azimuth column
    th = np.degrees(SPEC.theta_centers)
    near = (np.abs(th - 40.0) <= 20.0) | (np.abs(th - 140.0) <= 20.0)
    assert raised["mixture"].sum() < raised["broad"].sum()
    assert np.all(near[raised["mixture"]])


def _questions_slow(model, cues, spec, R):
    """Questions 1 and 2 cell by cell in float64, straight from the module docstring: each cell's
    head-frame direction, its nearest table entry, the ratio ``0.5 + 0.5 exp(clip(lr - log mean
    exp lr))`` (ratio 1 beyond the margins), ``P(S=1|Z,C) = expit(clip(lr) + logit(1/4))`` and the
    MAP: the capped maximum, then the largest raw value less 1e-6 |map elevation|, first cell."""
    c = model.config
    lr = model.log_ratio_table(cues)
    cap = c.max_log_ratio
    shifted = lr - (math.log(np.exp(lr - lr.max()).sum()) + lr.max() - math.log(lr.size))
    n_az = model.azimuth.size
    ratio, prob = np.ones(spec.shape), np.empty(spec.shape)
    keys = []
    for ir, rho in enumerate(spec.rho_centers):
        kd = int(np.argmin(np.abs(np.log(model.distance_m) - math.log(rho))))
        for jt, th in enumerate(spec.theta_centers):
            for kp, ph in enumerate(spec.phi_centers):
                d = R.T @ np.array([math.cos(ph) * math.sin(th), -math.sin(ph), math.cos(ph) * math.cos(th)])
                th_h, ph_h = math.atan2(d[0], d[2]), math.asin(-d[1])
                gap = np.abs((model.azimuth - th_h + math.pi) % (2 * math.pi) - math.pi)
                ja, ie = int(np.argmin(gap)), int(np.argmin(np.abs(model.elevation - ph_h)))
                x = lr[ie, ja, kd]
                outside = (ph_h < model.elevation[0] - math.radians(c.elevation_margin_deg)
                           or ph_h > model.elevation[-1] + math.radians(c.elevation_margin_deg)
                           or abs(ph) > math.radians(c.neck_elevation_limit_deg))
                if not outside:
                    ratio[ir, jt, kp] = 0.5 + 0.5 * math.exp(min(max(shifted[ie, ja, kd], 0.0), cap))
                capped = min(max(x, -cap), cap)
                prob[ir, jt, kp] = 1.0 / (1.0 + math.exp(-(capped + math.log(0.25 / 0.75))))
                keys.append((capped, x - 1e-6 * abs(ph), -len(keys), (ir, jt, kp)))
    top = max(k[0] for k in keys)
    best = max(k for k in keys if k[0] == top)[3]
    n_top = sum(k[0] == top for k in keys)
    return ratio, prob, best, n_top


@pytest.mark.parametrize("pan_tilt_deg", [(0.0, 0.0), (25.0, -30.0), (-115.0, 52.0)])
def test_both_questions_agree_with_a_cell_by_cell_float64_reference(model, qu, test_speech, pan_tilt_deg):
    """Question 1's ratio, question 2's posterior and its MAP cell (ties at the cap included), on
    heads turned and tilted so that some columns lie beyond the elevation margins."""
    R = head_rotation(*np.radians(pan_tilt_deg))
    cues = _cues(model, qu, test_speech, 35.0, snr_db=30.0)
    ratio, prob, (i, j, k), n_top = _questions_slow(model, cues, SPEC, R)
    assert n_top > SPEC.n_rho  # several entries at the cap: the tie-break decides
    L = model.likelihood(cues, SPEC, R_EH=R)
    np.testing.assert_array_equal(L[0], 1.0)
    np.testing.assert_allclose(L[1], ratio, rtol=1e-6)
    post = model.source_posterior(cues, SPEC, R_EH=R)
    np.testing.assert_allclose(post.prob, prob, rtol=1e-6, atol=1e-7)
    assert (post.rho, post.theta, post.phi) == (SPEC.rho_centers[i], SPEC.theta_centers[j], SPEC.phi_centers[k])


def test_head_pose_moves_the_heard_direction(model, qu, test_speech):
    cues = _cues(model, qu, test_speech, 30.0)
    R = head_rotation(math.radians(20.0), 0.0)  # head panned right: a head-frame 30 deg is map 50 deg
    post = model.source_posterior(cues, SPEC, R_EH=R)
    assert post.detected and _ang_err_deg(post.theta, math.radians(50.0)) <= 3.0
    assert abs(post.phi) <= math.radians(SPEC.d_phi_deg)  # elevation unobservable here: ties -> horizon
    assert post.prob.shape == SPEC.shape and post.prob.dtype == np.float32
    assert 0.0 <= post.prob.min() and post.prob.max() <= 1.0 and post.prob.max() > 0.99
    theta_h, _, _ = model.localise(cues)
    assert _ang_err_deg(theta_h, math.radians(30.0)) <= 3.0
    quiet = BinauralFrontEnd(model.config).process(np.zeros((2, 8000)), 16000.0)
    q = model.source_posterior(quiet, SPEC)
    assert not q.detected and math.isnan(q.theta) and np.allclose(q.prob, 0.25)


def test_unresolved_elevation_resolves_to_the_map_horizon_with_a_tilted_head(model, qu, test_speech):
    """A horizontal-only calibration cannot tell the elevations along one head-frame meridian
    apart; with the head tilted down, the MAP goes to the map's horizon (where a talker's mouth
    is), not to the head's horizontal plane."""
    cues = _cues(model, qu, test_speech, 30.0)
    R = head_rotation(0.0, math.radians(-20.0))
    post = model.source_posterior(cues, SPEC, R_EH=R)
    assert post.detected and abs(post.phi) <= math.radians(SPEC.d_phi_deg)
    # and that map direction is heard where the cues say: head-frame azimuth 30 deg
    th_h, _ = direction_to_angles(R.T @ angles_to_direction(post.theta, post.phi))
    assert _ang_err_deg(float(th_h), math.radians(30.0)) <= 3.0


def test_held_out_directions_accuracy_guard(model, qu, test_speech):
    """Calibrated every 10 deg, tested 5 deg off the calibration sites (benchmark: finer split)."""
    errs, fb = [], 0
    for k, th in enumerate(range(-175, 180, 30)):
        cues = _cues(model, qu, test_speech, float(th), snr_db=30.0, seed=k)
        est, _, _ = model.localise(cues)
        errs.append(_ang_err_deg(est, math.radians(th)))
        fb += (abs(est) < math.pi / 2) != (abs(math.radians(th)) < math.pi / 2)
    assert np.median(errs) <= 3.0 and fb <= 1


def test_save_load_round_trip(model, qu, test_speech, tmp_path):
    path = model.save(tmp_path / "binaural.npz")
    back = BinauralSensorModel.load(path)
    assert back.config == model.config and back.provenance == model.provenance
    cues = _cues(model, qu, test_speech, -20.0)
    assert np.array_equal(back.likelihood(cues, SPEC), model.likelihood(cues, SPEC))
    with pytest.raises(FileNotFoundError, match="calibrate-audio"):
        BinauralSensorModel.load(tmp_path / "missing.npz")


def test_model_rejects_bad_input(model, qu, test_speech):
    cues = _cues(model, qu, test_speech, 0.0)
    with pytest.raises(ValueError, match="rotation"):
        model.likelihood(cues, SPEC, R_EH=2 * np.eye(3))
    other = BinauralFrontEnd(AuditionConfig(n_bands=8)).process(np.zeros((2, 8000)), 16000.0)
    with pytest.raises(ValueError, match="front end"):
        model.likelihood(other, SPEC)
    with pytest.raises(TypeError):
        model.likelihood("cues", SPEC)
    with pytest.raises(ValueError, match="at least one sound"):
        calibrate(qu, [])


def test_map_behaviour_with_the_bvm(model, qu, test_speech):
    """Sound raises occupancy along its direction, elsewhere stays at the silence level; a brief
    noise burst from another direction leaves a persistent false positive (paper Fig. 11b)."""
    from bvm.map import BVM

    fe = BinauralFrontEnd(model.config)
    sig, fs = test_speech
    bvm = BVM(SPEC)
    quiet = fe.process(np.zeros((2, 8000)), fs)
    for _ in range(3):
        bvm.step(model.likelihood(quiet, SPEC))
    silent = bvm.occupancy
    j_a = int(np.argmin(np.abs(SPEC.theta_centers - math.radians(-40.0))))
    j_b = int(np.argmin(np.abs(SPEC.theta_centers - math.radians(70.0))))
    for k in range(4):
        x = render_binaural(sig, fs, theta=math.radians(-41.0), phi=0.0, distance_m=3.0, hrirs=qu,
                            noise_db=30.0, rng=np.random.default_rng(k))
        bvm.step(model.likelihood(fe.process(x, fs), SPEC))
    occ = bvm.occupancy
    assert occ[:, j_a].max() > silent[:, j_a].max() + 0.3
    assert occ.min() >= silent.min() - 1e-3
    for k in range(3):  # a 0.9 s burst (the scenario's lasts 0.8 s), three blocks
        burst = 0.03 * np.random.default_rng(9 + k).standard_normal(int(0.3 * fs))
        x = render_binaural(burst, fs, theta=math.radians(70.0), phi=0.0, distance_m=3.0, hrirs=qu,
                            noise_db=30.0, rng=np.random.default_rng(10 + k))
        bvm.step(model.likelihood(fe.process(x, fs), SPEC))
    peak_b = bvm.occupancy[:, j_b].max()
    assert peak_b > silent[:, j_b].max() + 0.3
    for k in range(10):
        x = render_binaural(sig, fs, theta=math.radians(-41.0), phi=0.0, distance_m=3.0, hrirs=qu,
                            noise_db=30.0, rng=np.random.default_rng(20 + k))
        L = model.likelihood(fe.process(x, fs), SPEC)
        assert np.all(L[1, :, j_b] == L[0, :, j_b])  # the speaker's sound says nothing about B
        bvm.step(L)
    # the false positive persists (it only relaxes through the filter's own motion model)
    assert bvm.occupancy[:, j_b].max() > silent[:, j_b].max() + 0.15


def test_competing_talker_quieter_does_not_move_the_estimate(model, qu, test_speech):
    from bvm.audition import BinauralSource, render_mixture

    sig, fs = test_speech
    other, f2 = load_sound(data_path("sounds", "cmu_arctic_us_axb_a0005.wav"))
    other = active_span(other, f2, 0.6)
    x = render_mixture([BinauralSource(sig, math.radians(30.0), 0.0, 3.0),
                        BinauralSource(other, math.radians(-70.0), 0.0, 3.0, gain_db=-15.0)],
                       fs, hrirs=qu, noise_db=30.0, rng=np.random.default_rng(4))
    est, _, _ = model.localise(BinauralFrontEnd(model.config).process(x, fs))
    assert _ang_err_deg(est, math.radians(30.0)) <= 4.0
