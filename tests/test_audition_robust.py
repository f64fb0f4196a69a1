"""Robust audition: GCC-PHAT, HRIR augmentation, image-source rooms, the noise-floor detector,
multi-condition calibration with fitted tempering, the cap in every question, the direction tracker."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.signal import fftconvolve
from scipy.special import logsumexp

from bvm.audition import AuditionConfig, BinauralFrontEnd, load_sound
from bvm.audition.binaural import track_noise_floor
from bvm.audition.calibration import active_span
from bvm.audition.gcc import gcc_phat
from bvm.audition.multicondition import (ConditionPlan, CueSamples, calibrate_pool, cue_tables, fit_tempering,
                                         simulate_cues, site_log_ratios)
from bvm.audition.rooms import Room, binaural_room_ir, random_room
from bvm.audition.synthesis import add_sensor_noise
from bvm.audition.tracker import (WANDERING_TRACKER, DirectionTracker, TrackerConfig, predict_direction, predict_motion,
                                  update_direction)
from bvm.datasets import data_path
from bvm.grid import GridSpec
from bvm.hrtf import SphereHead, load_sofa, load_ssr_wav, woodworth_itd_s
from bvm.hrtf.augment import perturb_spectrum, resample_set, scale_head, sphere_set

FS = 16000.0


@pytest.fixture(scope="module")
def sphere16():
    return sphere_set(SphereHead(), azimuth_deg=np.arange(0.0, 360.0, 30.0), elevation_deg=(-40.0, 0.0, 40.0),
                      fs_hz=FS)


def _onset_itd_s(ir: np.ndarray, fs: float) -> float:
    """Right-leading ITD of an HRIR pair from the cross-correlation peak (float64, brute force)."""
    c = np.correlate(ir[0], ir[1], mode="full")
    return (int(np.argmax(c)) - (ir.shape[1] - 1)) / fs


def test_gcc_phat_recovers_fractional_delays():
    rng = np.random.default_rng(0)
    n = 8000
    X = np.fft.rfft(rng.standard_normal(n))
    f = np.fft.rfftfreq(n, 1.0 / FS)
    for d in (-7.3, -0.4, 0.0, 2.25, 11.6):  # samples; the right ear leads for d > 0
        left = np.fft.irfft(X * np.exp(-2j * np.pi * f * d / FS), n)
        pair = np.stack([left, np.fft.irfft(X, n)])
        assert gcc_phat(pair, FS, 0.001) * FS == pytest.approx(d, abs=0.05)


def test_scale_head_scales_the_itd(sphere16):
    i = int(np.argmin(np.abs(sphere16.azimuth - math.radians(60.0)) + np.abs(sphere16.elevation)))
    base = _onset_itd_s(resample_set(sphere16, 4 * FS).ir[i], 4 * FS)
    big = _onset_itd_s(resample_set(scale_head(sphere16, 1.2), 4 * FS).ir[i], 4 * FS)
    assert base > 0 and big == pytest.approx(1.2 * base, rel=0.08)
    assert float(woodworth_itd_s(math.radians(60.0))) == pytest.approx(base, rel=0.25)
    with pytest.raises(ValueError, match="factor"):
        scale_head(sphere16, 3.0)


def test_perturb_spectrum_changes_levels_smoothly_not_delays(sphere16):
    p = perturb_spectrum(sphere16, np.random.default_rng(1), sd_db=2.0)
    H0, H1 = np.fft.rfft(sphere16.ir, axis=-1), np.fft.rfft(p.ir, axis=-1)
    g = 20 * np.log10(np.abs(H1) / np.abs(H0))
    assert 0.3 < np.std(g) < 6.0
    assert np.allclose(g[0], g[5], atol=1e-6)  # one gain per ear, the same in every direction
    f = np.fft.rfftfreq(sphere16.n_taps, 1.0 / FS)
    assert np.max(np.abs(np.diff(g[..., f > 1000.0], axis=-1))) < 1.5  # smooth over (log) frequency
    i = 3
    assert _onset_itd_s(p.ir[i], FS) == pytest.approx(_onset_itd_s(sphere16.ir[i], FS), abs=1.0 / FS)


def test_room_ir_direct_path_decay_and_geometry(sphere16):
    rng = np.random.default_rng(2)
    room = random_room(rng, rt60_s=0.4, theta=math.radians(60.0), phi=0.0, distance_m=1.5)
    src = room.source_position(math.radians(60.0), 0.0, 1.5)
    assert np.linalg.norm(src - np.asarray(room.listener_m)) == pytest.approx(1.5)
    # head axes: X right, Y down, Z forward, orthonormal and right-handed in the room frame
    A = room.head_axes()
    assert np.allclose(A @ A.T, np.eye(3)) and np.isclose(np.linalg.det(A), 1.0)
    i = int(np.argmin(np.abs(sphere16.azimuth - math.radians(60.0)) + np.abs(sphere16.elevation)))
    h = binaural_room_ir(sphere16, room, theta=math.radians(60.0), phi=0.0, distance_m=1.5, rng=rng)
    d0 = int(round(1.5 / 343.0 * FS))
    direct = h[:, d0: d0 + sphere16.n_taps]
    assert np.allclose(direct[:, :20], sphere16.ir[i][:, :20], atol=0.02 * np.abs(sphere16.ir[i]).max())
    e = np.sum(h ** 2, axis=0)
    edc = 10 * np.log10(np.cumsum(e[::-1])[::-1] / e.sum())
    i5, i25 = np.argmax(edc < -5), np.argmax(edc < -25)
    assert 3 * (i25 - i5) / FS == pytest.approx(0.4, rel=0.35)  # T20 -> RT60
    with pytest.raises(ValueError, match="inside the room"):
        Room((4.0, 4.0, 3.0), 0.3, (5.0, 1.0, 1.0))


def test_noise_floor_tracker_falls_at_once_and_rises_slowly():
    f = track_noise_floor(None, np.array([-60.0, -50.0, -40.0, -30.0]), 0.2, rise_db_per_s=2.0)
    assert f == pytest.approx(np.percentile([-60.0, -50.0, -40.0, -30.0], 10))
    assert track_noise_floor(-50.0, np.full(5, -70.0), 0.2, rise_db_per_s=2.0) == -70.0
    assert track_noise_floor(-50.0, np.full(5, -20.0), 0.5, rise_db_per_s=2.0) == pytest.approx(-49.0)
    with pytest.raises(ValueError):
        track_noise_floor(None, np.empty(0), 0.2, rise_db_per_s=2.0)


def test_pauses_in_room_noise_read_as_silence():
    """Sentences with pauses at 62 dB SPL, dish-washing noise at 40 dB SPL from behind, mic noise:
    blocks inside the pauses are not detected, blocks inside speech are (no absolute threshold)."""
    qu = resample_set(load_sofa(data_path("hrtf", "qu_kemar_3m", "KEMAR_HRTFs_lfcorr.sofa")), FS)
    p_ref = 20e-6
    talk, on = [], []
    for name in ("cmu_arctic_us_aew_a0001.wav", "cmu_arctic_us_aew_a0002.wav"):
        s, fs = load_sound(data_path("sounds", name))
        s = active_span(s, fs, math.inf)
        s = s / np.sqrt(np.mean(s * s)) * p_ref * 10 ** (62 / 20)
        talk += [s, np.zeros(int(1.5 * FS))]
        on += [np.ones(s.size, bool), np.zeros(int(1.5 * FS), bool)]
    x1, on = np.concatenate(talk), np.concatenate(on)
    d, fs = load_sound(data_path("sounds", "doing_the_dishes.wav"))
    d = d[: x1.size] / np.sqrt(np.mean(d[: x1.size] ** 2)) * p_ref * 10 ** (40 / 20)
    x = (fftconvolve(x1[None], qu.ir[qu.nearest_index(math.radians(-41.0), 0.0)] / 1.7, axes=-1)[:, : x1.size]
         + fftconvolve(d[None], qu.ir[qu.nearest_index(math.pi, 0.0)] / 2.4, axes=-1)[:, : x1.size])
    x += p_ref * 10 ** (27 / 20) * np.random.default_rng(3).standard_normal(x.shape)
    fe = BinauralFrontEnd(AuditionConfig(detection_level_dbfs=-120.0))
    n = int(0.2 * FS)
    pause, speech = [], []
    for b in range(x.shape[1] // n):
        det = fe.process(x[:, b * n: (b + 1) * n], FS).detected
        seg = on[b * n: (b + 1) * n]
        (speech if seg.all() else pause if not seg.any() else []).append(det)
    assert len(pause) >= 8 and len(speech) >= 20
    assert np.mean(pause) <= 0.1 and np.mean(speech) >= 0.7
    fe.reset()
    assert fe.noise_floor_dbfs is None


@pytest.fixture(scope="module")
def pool_samples():
    """Two heads (two sphere radii), 30-deg sites, anechoic + rooms: a small multi-condition set."""
    sound, fs = load_sound(data_path("sounds", "cmu_arctic_us_axb_a0004.wav"))
    plan = ConditionPlan(site_step_deg=30.0, block_s=0.3, head_scales=(1.05,), rt60_s=(0.3,),
                         snr_db=(30.0, 20.0), distances_m=(1.0, 2.0))
    heads = [SphereHead(radius_m=0.0875), SphereHead(radius_m=0.095)]
    cfg = AuditionConfig(n_bands=16)
    return simulate_cues(heads, [(sound, fs)], config=cfg, plan=plan), cfg, plan


def test_cue_tables_and_log_ratios_against_direct_formulas(pool_samples):
    s, cfg, _ = pool_samples
    assert s.site.size >= 0.8 * 12 * 2 * 2 * 2 and set(np.unique(s.head)) == {0, 1}
    assert {0.0, 0.3} == set(np.unique(s.rt60_s))
    mu_t, sd_t, mu_l, sd_l = cue_tables(s, cfg)
    for site in (0, 3, 9):
        v = s.itd_s[s.site == site]
        assert mu_t[site] == pytest.approx(v.mean()) and sd_t[site] == pytest.approx(max(v.std(ddof=1), cfg.itd_sd_floor_s))
    j90 = int(np.argmin(np.abs(s.site_azimuth - math.pi / 2)))
    assert mu_t[j90] > 400e-6 and np.mean(mu_l[j90, 6:12]) > 3.0  # right: leads and louder
    lt, ll = site_log_ratios(s, (mu_t, sd_t, mu_l, sd_l), cfg)
    r = 5
    m = np.isfinite(s.ild_db[r])
    from scipy import stats
    for site in (0, 4):
        ref_t = stats.norm.logpdf(s.itd_s[r], mu_t[site], sd_t[site]) + math.log(2 * cfg.max_itd_s)
        ref_l = (stats.norm.logpdf(s.ild_db[r, m], mu_l[site, m], sd_l[site, m]).sum()
                 + m.sum() * math.log(2 * cfg.ild_range_db))
        assert lt[r, site] == pytest.approx(ref_t, rel=1e-9, abs=1e-9)
        assert ll[r, site] == pytest.approx(ref_l, rel=1e-9, abs=1e-9)
    # the spread reflects the conditions: more than the sd floor in most bands
    assert np.mean(sd_l[sd_l < cfg.ild_range_db] > cfg.ild_sd_floor_db) > 0.8


def test_fit_tempering_maximises_the_cross_validated_log_score(pool_samples):
    s, cfg, _ = pool_samples
    grid = ((0.25, 1.0), (0.05, 0.2, 1.0))
    wt, wl, score = fit_tempering(s, cfg, grid)

    def cv_score(a, b):
        tot = 0.0
        for h in (0, 1):
            lt, ll = site_log_ratios(s.subset(s.head == h), cue_tables(s.subset(s.head != h), cfg), cfg)
            z = a * lt + b * ll
            site = s.site[s.head == h]
            tot += float(np.sum(z[np.arange(site.size), site] - logsumexp(z, axis=1)))
        return tot / s.site.size

    scores = {(a, b): cv_score(a, b) for a in grid[0] for b in grid[1]}
    assert score == pytest.approx(max(scores.values()))
    assert scores[(wt, wl)] == pytest.approx(score)
    assert (wt, wl) != (1.0, 1.0)  # the bands are not independent: untempered is not the best


def test_calibrate_pool_model_cap_and_tracker(pool_samples, tmp_path):
    s, cfg, plan = pool_samples
    model = calibrate_pool([], [], config=cfg, plan=plan, samples=s)
    assert model.azimuth.size == 360 and model.ild_mean_db.shape == (1, 360, 2, 16)
    assert 0 < model.itd_weight <= 2 and 0 < model.ild_weight <= 1
    back = type(model).load(model.save(tmp_path / "m.npz"))
    assert back.itd_weight == model.itd_weight and back.ild_weight == model.ild_weight
    head = sphere_set(SphereHead(radius_m=0.09), azimuth_deg=[50.0], fs_hz=FS)
    sound, fs = load_sound(data_path("sounds", "cmu_arctic_us_aew_a0001.wav"))
    sig = active_span(sound, fs, 3.0)
    fe = BinauralFrontEnd(cfg)
    tracker = DirectionTracker(model)
    rng = np.random.default_rng(4)
    n = int(0.3 * FS)
    tracked = []
    for b in range(6):
        x = add_sensor_noise(fftconvolve(sig[None, b * n: (b + 1) * n], head.ir[0], axes=-1)[:, :n], 30.0, rng)
        cues = fe.process(x, FS)
        assert cues.detected
        lr = model.log_ratio_table(cues)
        capped = model.capped_log_ratio_table(cues)
        assert np.array_equal(capped, np.clip(lr, -cfg.max_log_ratio, cfg.max_log_ratio))
        post = model.source_posterior(cues, GridSpec(n_rho=2, d_theta_deg=10.0, d_phi_deg=30.0))
        assert post.prob.max() <= 1 / (1 + math.exp(-(cfg.max_log_ratio + math.log(0.25 / 0.75)))) + 1e-6
        theta, _, _ = model.localise(cues)
        assert abs(math.degrees(math.asin(math.sin(theta))) - 50.0) <= 12.0
        tracked.append(tracker.step(cues, 0.3)[0])
    assert abs(math.degrees(tracked[-1]) - 50.0) <= 12.0
    assert np.isclose(tracker.p.sum(), 1.0)


def test_a_head_turn_resolves_the_front_back_tie_of_a_symmetric_head(pool_samples):
    """On a rigid sphere a source and its front-back mirror give identical static cues (see
    ``test_rigid_sphere_is_front_back_symmetric``), so blocks from a still head leave the tracker at
    P(front) = 0.5. Panning the head by +20 deg per block moves the source's head-frame azimuth by
    -20 deg and its mirror's by +20 deg (Wallach 1940): integrated with the known turn, only the true
    side stays consistent. Checked for a source in front and one behind; a wrong shift sign would
    pick the mirror."""
    s, cfg, plan = pool_samples
    model = calibrate_pool([], [], config=cfg, plan=plan, samples=s)
    head = SphereHead(radius_m=0.09)
    sound, fs = load_sound(data_path("sounds", "cmu_arctic_us_aew_a0001.wav"))
    sig = active_span(sound, fs, 3.0)
    n = int(0.3 * FS)
    pans = (0.0, 20.0, 40.0)
    for world in (30.0, 150.0):  # front, and its mirror behind (head frame at the end: -10 and 110 deg)
        ring = sphere_set(head, azimuth_deg=[world - p for p in pans], fs_hz=FS)
        for turning in (False, True):
            rng = np.random.default_rng(6)
            fe = BinauralFrontEnd(cfg)
            tracker = DirectionTracker(model)
            prev = 0.0
            for b, pan in enumerate(pans):
                pan = pan if turning else 0.0
                x = add_sensor_noise(fftconvolve(sig[None, b * n: (b + 1) * n], ring.ir[b if turning else 0],
                                                 axes=-1)[:, :n], 30.0, rng)
                theta, _ = tracker.step(fe.process(x, FS), 0.3, math.radians(pan - prev))
                prev = pan
            p_front = tracker.front_probability()
            world_est = math.degrees(theta) + prev
            if not turning:
                assert abs(p_front - 0.5) < 0.05, (world, p_front)
            else:
                p_true = p_front if math.cos(math.radians(world - prev)) > 0 else 1.0 - p_front
                assert p_true > 0.95, (world, p_front)
                assert abs((world_est - world + 180.0) % 360.0 - 180.0) <= 12.0, (world, world_est)


def test_head_turns_resolve_front_back_on_a_measured_head_unlike_the_calibration(pool_samples):
    """The same with real measured HRIRs: FABIAN (a head-and-torso simulator with pinnae, data/SOURCES.md)
    heard through a model calibrated on two rigid spheres only, whose static front-back cues mean
    nothing for it. Turning the head 20 deg per block, the tracker must end on the true side with
    P > 0.95 and near the true world azimuth, for sources in front and behind on both sides (final
    head-frame azimuths -40, -10, 110 and -175 deg: at least 20 deg from the interaural axis, where
    the two sides meet)."""
    s, cfg, plan = pool_samples
    model = calibrate_pool([], [], config=cfg, plan=plan, samples=s)
    fabian = resample_set(load_ssr_wav(data_path("hrtf", "fabian", "hrirs_fabian_min_phase_eq.wav"),
                                       distance_m=2.0), FS)
    sound, fs = load_sound(data_path("sounds", "cmu_arctic_us_aew_a0001.wav"))
    sig = active_span(sound, fs, 3.0)
    n = int(0.3 * FS)
    pans = (0.0, 20.0, 40.0)
    for world in (0.0, 30.0, 150.0, -135.0):
        rng = np.random.default_rng(8)
        fe = BinauralFrontEnd(cfg)
        tracker = DirectionTracker(model)
        prev = 0.0
        for b, pan in enumerate(pans):
            ir = fabian.ir[fabian.nearest_index(math.radians(world - pan), 0.0)]
            x = add_sensor_noise(fftconvolve(sig[None, b * n: (b + 1) * n], ir, axes=-1)[:, :n], 30.0, rng)
            theta, _ = tracker.step(fe.process(x, FS), 0.3, math.radians(pan - prev))
            prev = pan
        p_front = tracker.front_probability()
        p_true = p_front if math.cos(math.radians(world - prev)) > 0 else 1.0 - p_front
        world_est = math.degrees(theta) + prev
        assert p_true > 0.95, (world, p_front)
        assert abs((world_est - world + 180.0) % 360.0 - 180.0) <= 10.0, (world, world_est)


class _GivenLikelihoods(DirectionTracker):
    """The tracker fed a given head-frame log-likelihood per block (``cues.lr``) instead of a model's."""

    def direction_log_likelihood(self, cues):
        return cues.lr


def _synthetic_model(n_az: int = 72):
    return SimpleNamespace(azimuth=np.radians(np.arange(n_az) * 360.0 / n_az - 180.0), elevation=np.zeros(1),
                           midline_rad=0.0, config=AuditionConfig())


@pytest.mark.parametrize("speeds", [(0.0,), (-10.0, 0.0, 10.0)])
def test_tracker_model_averaging_against_the_direct_product_formula(speeds):
    """Without drift, jumps or speed changes and with whole-cell turns and speeds, every (speed,
    start) pair is one trajectory, so each hypothesis' evidence is a direct product:
    P(Z | M) = sum_v pi(v) (1/N) sum_a prod_t exp(lr_M,t(a + v_t t - s_t)) (a: the azimuth at the
    first block, v_t the speed in cells per block, s_t the accumulated pan in cells), and the
    posterior at the last block sums P(M | Z) pi(v) prod_t exp(...) / (N P(Z | M)) over M and v at
    the trajectory's last cell. With the speed 0 alone it is the random walk's (earlier) tracker."""
    model = _synthetic_model()
    n = model.azimuth.size
    rng = np.random.default_rng(8)
    pans_cells = [0, 2, 1, -3]  # turns between blocks (5-deg cells)
    lrs = [rng.normal(scale=1.5, size=(1, n)) for _ in pans_cells]
    prior = 0.3
    cfg = TrackerConfig(drift_deg_per_sqrt_s=1e-9, jump_probability=0.0, front_back_cue_prior=prior,
                        speeds_deg_per_s=speeds, still_probability=0.6, wander_probability=0.0,
                        speed_hold_s=1e12)
    tr = _GivenLikelihoods(model, cfg)
    for d, lr in zip(pans_cells, lrs):
        tr.step(SimpleNamespace(detected=True, lr=lr), 0.5, math.radians(5.0 * d))
    mirror = np.array([int(np.argmin(np.abs(np.angle(np.exp(1j * (math.pi - a - model.azimuth))))))
                       for a in model.azimuth])
    pi = cfg.speed_prior()
    v_cells = [int(round(v * 0.5 / 5.0)) for v in speeds]
    s_tot = np.cumsum(pans_cells)
    last = len(lrs) - 1
    joint = {}  # P(cell at the last block, Z | M)
    for m in (0, 1):
        xs = [lr[0] if m == 0 else np.log(0.5 * (np.exp(lr[0]) + np.exp(lr[0][mirror]))) for lr in lrs]
        at_last = np.zeros(n)
        for k, vc in enumerate(v_cells):
            for a in range(n):  # a: cell of the source at the first block
                logp = sum(x[(a + vc * t - s_tot[t]) % n] for t, x in enumerate(xs))
                at_last[(a + vc * last - s_tot[-1]) % n] += pi[k] * math.exp(logp) / n
        joint[m] = at_last
    ev = np.array([joint[0].sum(), joint[1].sum()])
    post_m = np.array([prior, 1 - prior]) * ev
    post_m /= post_m.sum()
    assert np.allclose(tr.hypothesis_probability, post_m, rtol=1e-9)
    ref = sum(post_m[m] * joint[m] / ev[m] for m in (0, 1))
    assert np.allclose(tr.p[0], ref, atol=1e-12)


@pytest.mark.parametrize("wander", [0.0, 0.2])
def test_motion_prediction_against_direct_sums(wander):
    """``predict_motion`` written out: the mode transition (1 - r) [v = u] + r pi(v), then per mode a
    wrapped normal of sigma = drift sqrt(dt) centred v dt + shift away, then the jump mixture; with a
    wandering mode, one more mode of speed 0 and its own drift, its prior taken from the moving speeds."""
    rng = np.random.default_rng(12)
    cfg = TrackerConfig(speeds_deg_per_s=(-20.0, 0.0, 10.0), still_probability=0.5, speed_hold_s=1.5,
                        drift_deg_per_sqrt_s=20.0, jump_probability=0.05, wander_probability=wander,
                        wander_drift_deg_per_sqrt_s=30.0)
    modes = [(-20.0, 20.0), (0.0, 20.0), (10.0, 20.0)] + ([(0.0, 30.0)] if wander else [])
    pi = np.array([0.25 - wander / 2, 0.5, 0.25 - wander / 2] + ([wander] if wander else []))
    n_m = len(modes)
    p = rng.random((n_m, 1, 72))
    p /= p.sum()
    dt, shift = 0.5, -5.0  # whole 5-deg cells: predict_direction shifts by a linear phase
    q = predict_motion(p, config=cfg, dt_s=dt, shift_deg=shift)
    assert np.allclose(cfg.speed_prior(), pi)
    r = 1.0 - math.exp(-dt / 1.5)
    az = np.arange(72) * 5.0
    ref = np.zeros((n_m, 72))
    for k, (v, drift) in enumerate(modes):
        sigma = drift * math.sqrt(dt)  # broad enough for the DFT kernel to equal the sampled one
        mixed = (1 - r) * p[k, 0] + r * pi[k] * p[:, 0].sum(axis=0)
        kern = np.zeros((72, 72))
        for j in range(72):
            for i in range(72):
                d = (az[j] - az[i] - v * dt - shift + 180.0) % 360.0 - 180.0
                kern[j, i] = sum(math.exp(-0.5 * ((d + 360 * w) / sigma) ** 2) for w in (-1, 0, 1))
        kern /= kern.sum(axis=0, keepdims=True)
        ref[k] = kern @ mixed
    ref = 0.95 * ref + 0.05 * pi[:, None] / 72
    assert np.allclose(q[:, 0], ref, atol=1e-9)
    assert q.sum() == pytest.approx(1.0)
    with pytest.raises(ValueError, match="n_modes"):
        predict_motion(p[:2], config=cfg, dt_s=dt, shift_deg=0.0)
    with pytest.raises(ValueError, match="dt_s"):
        predict_motion(p, config=cfg, dt_s=-0.5, shift_deg=0.0)
    for bad in ({"speeds_deg_per_s": (10.0, 20.0)}, {"speeds_deg_per_s": (0.0, 0.0)}, {"still_probability": 0.0},
                {"speed_hold_s": 0.0}, {"wander_probability": 0.7}, {"wander_probability": -0.1},
                {"wander_probability": 1.0, "speeds_deg_per_s": (0.0,)},
                {"wander_drift_deg_per_sqrt_s": 0.0, "wander_probability": 0.1}):
        with pytest.raises(ValueError, match=list(bad)[0]):
            TrackerConfig(**bad)
    # the speed 0 alone: the wandering mode's prior comes from the still mode's (still_probability unused)
    lone = TrackerConfig(speeds_deg_per_s=(0.0,), wander_probability=0.5)
    assert np.allclose(lone.speed_prior(), [0.5, 0.5]) and np.allclose(lone.mode_drifts(), [3.0, 10.0])


def _track_synthetic_walk(model, cfg: TrackerConfig, speed: float, start: float, noise: np.ndarray
                          ) -> tuple[np.ndarray, float]:
    """0.5-s blocks whose likelihood peaks (sd 8 deg) at a source walking at ``speed`` deg/s from ``start``
    deg, plus ``noise`` (deg, one per block): the tracker's absolute error (deg) after every block, and its
    final speed estimate (deg/s)."""
    az = np.degrees(model.azimuth)
    tr = _GivenLikelihoods(model, cfg)
    errs = np.zeros(noise.size)
    for t, e in enumerate(noise):
        d = (az - (start + speed * 0.5 * t + e) + 180.0) % 360.0 - 180.0
        theta, _ = tr.step(SimpleNamespace(detected=True, lr=(-0.5 * (d / 8.0) ** 2)[None, :]), 0.5)
        errs[t] = abs((math.degrees(theta) - start - speed * 0.5 * t + 180.0) % 360.0 - 180.0)
    return errs, tr.speed_deg_per_s()


def test_a_walking_source_is_followed_and_a_still_one_integrated():
    """Blocks whose likelihood peaks, with 3-deg noise, where a source is (sd 8 deg, the breadth of one
    block's posterior on an unseen head), 10 blocks of 0.5 s, 30 trials. A source walking at 30 deg/s:
    the tracker with speeds follows it (median error at the end within 2 deg, speed estimate within
    5 deg/s), a random walk of the same drift (the speed 0 alone) lags by more than 8 deg, and the
    broad random walk of the earlier tracker (10 deg per sqrt(s)) by more than 5. A still source: the
    speeds cost nothing against the random walk (median within 1.2x + 0.1 deg)."""
    model = _synthetic_model(360)
    rng = np.random.default_rng(21)
    cfgs = {"speeds": TrackerConfig(), "still": TrackerConfig(speeds_deg_per_s=(0.0,)),
            "earlier": TrackerConfig(speeds_deg_per_s=(0.0,), drift_deg_per_sqrt_s=10.0)}
    for speed in (30.0, 0.0):
        err = {k: [] for k in cfgs}
        v_hat = []
        for _ in range(30):
            noise, start = rng.normal(scale=3.0, size=10), float(rng.uniform(-150.0, 150.0))
            for k, c in cfgs.items():
                errs, v = _track_synthetic_walk(model, c, speed, start, noise)
                err[k].append(errs[-1])
                if k == "speeds":
                    v_hat.append(v)
        med = {k: float(np.median(v)) for k, v in err.items()}
        if speed:
            assert med["speeds"] <= 2.0 and abs(np.median(v_hat) - speed) <= 5.0, (med, np.median(v_hat))
            assert med["still"] >= 8.0 and med["earlier"] >= 5.0, med
        else:
            assert med["speeds"] <= 1.2 * med["still"] + 0.1, med


def test_the_wandering_mode_follows_a_talker_who_starts_walking():
    """The blocks of the test above (likelihood sd 8 deg, 3-deg noise), 40 trials, a source walking at
    10 deg/s from the first block. The default tracker's still mode holds the estimate back until the
    speed is identified: after 3 s the median error is above 6 deg. With the wandering mode
    (:data:`WANDERING_TRACKER`: still 0.4, wandering 0.3, the moving speeds 0.3 as before) it is below
    half that and below the lone random walk of 10 deg per sqrt(s) (the earlier tracker, which then
    stays behind); after 6 s both have identified the speed (within 0.3 deg of each other). A still
    source: the wandering mode costs nothing here (median within 1.2x + 0.1 deg at both reports)."""
    model = _synthetic_model(360)
    cfgs = {"wander": WANDERING_TRACKER, "default": TrackerConfig(),
            "earlier": TrackerConfig(speeds_deg_per_s=(0.0,), drift_deg_per_sqrt_s=10.0)}
    assert np.allclose(WANDERING_TRACKER.speed_prior().sum(), 1.0) and TrackerConfig().wander_probability == 0.0
    report = [5, 11]  # after 3 s and 6 s (0.5-s blocks)
    for speed in (10.0, 0.0):
        rng = np.random.default_rng(21)
        err = {k: np.zeros((40, len(report))) for k in cfgs}
        for n in range(40):
            noise, start = rng.normal(scale=3.0, size=12), float(rng.uniform(-150.0, 150.0))
            for k, c in cfgs.items():
                err[k][n] = _track_synthetic_walk(model, c, speed, start, noise)[0][report]
        med = {k: np.median(v, axis=0) for k, v in err.items()}
        if speed:
            assert med["default"][0] > 6.0 and med["wander"][0] < 0.5 * med["default"][0], med
            assert med["wander"][0] < med["earlier"][0], med
            assert abs(med["wander"][1] - med["default"][1]) < 0.3 and med["earlier"][1] > 2.0, med
        else:
            assert np.all(med["wander"] <= 1.2 * med["default"] + 0.1), med


def test_folded_hypothesis_takes_over_when_static_front_back_cues_lie():
    """Blocks whose lateral information is right but whose front-back cue always names the mirror
    image (a head unlike the calibration heads). A still head cannot notice; a turning one can.
    The tracker that always trusts the cues (prior 1, the earlier tracker) ends on the mirror; the
    default (prior 0.5) moves its weight to the folded hypothesis and ends on the source. With the
    speeds (the default) a mirror image moving at twice the turn's rate is a walking source the
    cue hypothesis may also claim, at its prior cost: the weight moves less far (above its prior of
    0.5; measured 0.60) than with the speed 0 alone (> 0.99), and the estimate is the source either way."""
    model = _synthetic_model()
    az = np.degrees(model.azimuth)
    world = 40.0
    ends = {}
    for key, cfg in ((1.0, TrackerConfig(front_back_cue_prior=1.0)), (0.5, TrackerConfig(front_back_cue_prior=0.5)),
                     ("still", TrackerConfig(front_back_cue_prior=0.5, speeds_deg_per_s=(0.0,)))):
        tr = _GivenLikelihoods(model, cfg)
        prev = 0.0
        for pan in (0.0, 10.0, 20.0, 30.0):
            head = world - pan
            lateral = np.degrees(np.arcsin(np.sin(np.radians(az))))
            lr = -0.5 * ((lateral - math.degrees(math.asin(math.sin(math.radians(head))))) / 4.0) ** 2
            wrong_side = (np.cos(np.radians(az)) > 0) != (math.cos(math.radians(head)) > 0)
            lr = lr + 3.0 * wrong_side  # 3 nats for the mirror, every block
            theta, _ = tr.step(SimpleNamespace(detected=True, lr=lr[None, :]), 0.5, math.radians(pan - prev))
            prev = pan
        ends[key] = ((math.degrees(theta) + prev - world + 180.0) % 360.0 - 180.0, tr.hypothesis_probability[1])
    assert abs(ends[1.0][0]) > 90.0 and ends[1.0][1] == 0.0  # trusted cues: the mirror
    assert abs(ends[0.5][0]) <= 5.0 and ends[0.5][1] > 0.55, ends  # folded: the source
    assert abs(ends["still"][0]) <= 5.0 and ends["still"][1] > 0.99, ends


def test_tracker_prediction_and_update_against_direct_sums():
    rng = np.random.default_rng(5)
    p = rng.random((1, 72))
    p /= p.sum()
    q = predict_direction(p, sigma_deg=12.0, shift_deg=10.0, jump_probability=0.1)
    az = np.arange(72) * 5.0
    ref = np.zeros(72)
    for j in range(72):
        for k in range(72):
            d = (az[j] - az[k] - 10.0 + 180.0) % 360.0 - 180.0
            ref[j] += p[0, k] * sum(math.exp(-0.5 * ((d + 360 * w) / 12.0) ** 2) for w in (-1, 0, 1))
    ref /= ref.sum()
    assert np.allclose(q[0], 0.9 * ref + 0.1 / 72, atol=1e-9)
    ll = rng.normal(size=(1, 72))
    u, log_ev = update_direction(q, ll)
    assert np.allclose(u, q * np.exp(ll) / np.sum(q * np.exp(ll)))
    assert log_ev == pytest.approx(math.log(np.sum(q * np.exp(ll))))


def test_bad_input_is_refused():
    with pytest.raises(ValueError, match="itd_method"):
        AuditionConfig(itd_method="cross")
    with pytest.raises(ValueError, match="site_step_deg"):
        ConditionPlan(site_step_deg=7.0)
    with pytest.raises(ValueError, match="at least one"):
        simulate_cues([], [(np.ones(10), FS)])
    with pytest.raises(ValueError, match="same sites"):
        CueSamples.concat([])
    with pytest.raises(ValueError, match="front_back_cue_prior"):
        TrackerConfig(front_back_cue_prior=1.5)
    tracker = _GivenLikelihoods(_synthetic_model())
    with pytest.raises(ValueError, match="d_pan_rad"):
        tracker.step(SimpleNamespace(detected=True, lr=np.zeros((1, 72))), 0.5, math.nan)
