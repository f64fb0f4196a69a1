"""Adapting a calibrated binaural model to the head it runs on (bvm.audition.adaptation): the table
warp against direct formulas, the fit against known answers and a measured head, bad input."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.signal import fftconvolve

from bvm.audition import (AdaptationConfig, AuditionConfig, BinauralCues, BinauralFrontEnd, BinauralSensorModel,
                          MixtureSensorModel, adapt_model, fit_adaptation, load_sound)
from bvm.audition.adaptation import _shift_azimuth
from bvm.audition.binaural import resample_to
from bvm.audition.calibration import active_span
from bvm.audition.gcc import gcc_phat
from bvm.audition.model import front_back_mirror
from bvm.audition.synthesis import add_sensor_noise
from bvm.datasets import data_path
from bvm.hrtf import load_ssr_wav, woodworth_itd_s
from bvm.hrtf.augment import resample_set

N_BANDS = 4
CFG = AuditionConfig(n_bands=N_BANDS, max_log_ratio=1e6)  # no cap: the formulas below are uncapped


def _synthetic_model(n_az: int = 180, fb_weight: float = 0.0, radius_m: float = 0.0875) -> BinauralSensorModel:
    """Woodworth ITDs and smooth, front-back asymmetric ILDs on a horizontal 2-deg table, two distances."""
    az = -math.pi + np.arange(n_az) * (2 * math.pi / n_az)
    lat = np.arcsin(np.sin(az))
    itd = woodworth_itd_s(lat, radius_m=radius_m, speed_m_s=343.0)[None, :]
    k = np.arange(1, N_BANDS + 1)
    ild = (6.0 * np.sin(az)[:, None] * k[None, :] / N_BANDS + 2.0 * np.cos(az)[:, None] * (k[None, :] > 2))
    ild = np.repeat(ild[None, :, None, :], 2, axis=2)
    ild[:, :, 1] *= 1.2
    return BinauralSensorModel(config=CFG, azimuth=az, elevation=np.zeros(1), distance_m=np.array([1.0, 2.0]),
                               itd_mean_s=itd, itd_sd_s=np.full_like(itd, 40e-6), ild_mean_db=ild,
                               ild_sd_db=np.full_like(ild, 1.5), centre_frequencies_hz=np.array([500., 1e3, 2e3, 4e3]),
                               fb_weight=fb_weight)


def _cues(itd_s: float, ild_db: np.ndarray) -> BinauralCues:
    nb = ild_db.size
    return BinauralCues(itd_s=float(itd_s), band_itd_s=np.full(nb, itd_s), ild_db=np.asarray(ild_db, float),
                        coherence=np.ones(nb), mask=np.ones(nb, bool), detected=True, reason="ok", n_cues=100,
                        fs_hz=CFG.fs_hz, centre_frequencies_hz=np.array([500., 1e3, 2e3, 4e3]))


def test_shift_azimuth_against_periodic_interpolation():
    """T'(theta_j) = T(theta_j - delta), against np.interp with a period, for offsets on and off the grid."""
    rng = np.random.default_rng(3)
    n = 72
    az = -math.pi + np.arange(n) * (2 * math.pi / n)
    table = rng.normal(size=(2, n, 3))
    for delta in (0.0, math.radians(5.0), math.radians(-7.3), math.radians(13.9), math.radians(-0.4)):
        got = _shift_azimuth(table, delta)
        ref = np.empty_like(table)
        for i in range(2):
            for k in range(3):
                ref[i, :, k] = np.interp(az - delta, az, table[i, :, k], period=2 * math.pi)
        assert np.allclose(got, ref, atol=1e-12), delta


def test_front_back_mirror_in_a_turned_midline():
    """The mirror of theta in a midline m is the grid azimuth nearest 2 m + pi - theta."""
    n = 360
    az = -math.pi + np.arange(n) * (2 * math.pi / n)
    for m_deg in (0.0, -5.0, 3.0, 12.0):
        m = math.radians(m_deg)
        got = front_back_mirror(az, m)
        want = 2 * m + math.pi - az
        ref = np.array([int(np.argmin(np.abs(np.angle(np.exp(1j * (w - az)))))) for w in want])
        assert np.array_equal(got, ref), m_deg


def test_itd_scale_law_and_identity():
    """Scaling the ITD normals by s: lr'(tau s) = lr(tau) - w_itd log s at every entry (ILDs unchanged);
    s = 1 and no offset give the model back."""
    m = _synthetic_model()
    ild = np.array([2.0, -1.0, 3.0, 0.5])
    for tau in (-300e-6, 0.0, 120e-6):
        c = _cues(tau, ild)
        same = adapt_model(m, offset_rad=0.0, itd_scale=1.0)
        assert np.array_equal(same.log_ratio_table(c), m.log_ratio_table(c))
        for s in (0.9, 1.15):
            a = adapt_model(m, offset_rad=0.0, itd_scale=s)
            got = a.log_ratio_table(_cues(tau * s, ild))
            assert np.allclose(got, m.log_ratio_table(c) - m.itd_weight * math.log(s), atol=1e-9), (tau, s)


def test_offset_turns_the_whole_log_ratio_with_its_front_back_term():
    """A midline turned by k table steps turns every log-ratio by k entries, the ILDs' front-back term
    included (it must reflect in the moved midline). Mutation: the old midline breaks the identity."""
    m = _synthetic_model(fb_weight=0.7)
    step = 2 * math.pi / m.azimuth.size
    c = _cues(150e-6, np.array([4.0, 1.0, 3.5, 2.0]))
    for k in (3, -4):
        a = adapt_model(m, offset_rad=k * step, itd_scale=1.0)
        assert np.allclose(a.log_ratio_table(c), np.roll(m.log_ratio_table(c), k, axis=1), atol=1e-9)
        stale = dataclasses.replace(a, midline_rad=0.0)
        assert not np.allclose(stale.log_ratio_table(c), np.roll(m.log_ratio_table(c), k, axis=1), atol=1e-3)


def test_mixture_is_adapted_component_by_component_and_survives_a_file(tmp_path):
    base = _synthetic_model()
    other = _synthetic_model(radius_m=0.095)
    mix = MixtureSensorModel(**{f.name: getattr(base, f.name) for f in dataclasses.fields(BinauralSensorModel)
                                if f.init}, components=(other,), log_prior=(math.log(0.5), math.log(0.5)))
    a = adapt_model(mix, offset_rad=math.radians(4.0), itd_scale=1.05)
    assert isinstance(a, MixtureSensorModel) and a.components[0].midline_rad == a.midline_rad
    assert np.allclose(a.components[0].itd_mean_s, 1.05 * _shift_azimuth(other.itd_mean_s, math.radians(4.0)))
    back = BinauralSensorModel.load(a.save(tmp_path / "adapted.npz"))
    c = _cues(-200e-6, np.array([-3.0, -1.0, -2.0, 0.0]))
    assert back.midline_rad == pytest.approx(math.radians(4.0))
    assert np.allclose(back.log_ratio_table(c), a.log_ratio_table(c), atol=1e-12)
    # a file written before the midline existed reads as 0
    shipped = BinauralSensorModel.load(data_path("calibration", "binaural_qu_kemar_3m.npz"))
    assert shipped.midline_rad == 0.0


def test_fit_recovers_a_known_midline_and_itd_scale():
    """Blocks drawn from the normals of a head whose midline is turned by -6 deg and whose ITDs are 8 %
    larger, labelled within +-30 deg: the MAP lies near the truth, the truth within 3 posterior sds
    (plus a grid step), and the adapted model explains the blocks better; one misheard block (cues
    of the opposite side) does not move the fit far (the outlier term); blocks of an unturned,
    unscaled head give no adaptation."""
    m = _synthetic_model()
    truth = adapt_model(m, offset_rad=math.radians(-6.0), itd_scale=1.08)
    rng = np.random.default_rng(5)
    labels = np.radians(rng.uniform(-30.0, 30.0, 60))

    def draw(head, th):  # the source at a random one of the table's two distances
        j, k = int(np.argmin(np.abs(np.angle(np.exp(1j * (th - head.azimuth)))))), int(rng.integers(2))
        return _cues(rng.normal(head.itd_mean_s[0, j], head.itd_sd_s[0, j]),
                     rng.normal(head.ild_mean_db[0, j, k], head.ild_sd_db[0, j, k]))

    cues = [draw(truth, th) for th in labels]
    fit = fit_adaptation(m, cues, labels)
    assert abs(math.degrees(fit.offset_rad) + 6.0) <= 1.5, fit
    assert abs(fit.itd_scale - 1.08) <= 0.06, fit  # the posterior at the label instead: 1.15-1.2
    assert abs(fit.offset_rad - math.radians(-6.0)) <= 3 * fit.offset_sd_rad + math.radians(0.25), fit
    assert abs(fit.itd_scale - 1.08) <= 3 * fit.itd_scale_sd + 0.01, fit
    assert fit.log_score_gain > 0 and fit.n_blocks == 60
    misheard = fit_adaptation(m, cues + [draw(truth, math.radians(70.0))], np.append(labels, math.radians(-20.0)))
    assert abs(misheard.offset_rad - fit.offset_rad) <= math.radians(0.5), misheard
    assert abs(misheard.itd_scale - fit.itd_scale) <= 0.03, misheard
    fit0 = fit_adaptation(m, [draw(m, th) for th in labels], labels)
    assert abs(math.degrees(fit0.offset_rad)) <= 1.0 and abs(fit0.itd_scale - 1.0) <= 0.04, fit0


def _reference_log_evidence(m: BinauralSensorModel, cues, labels, config: AdaptationConfig, scales) -> float:
    """log sum_{delta, s} p(delta) p(s) prod_b P(Z_b | label_b; delta, s) / B(Z_b), written out: every
    grid point's model adapted whole (``adapt_model``) and read at the label's wrapped-normal
    neighbourhood on its own table, the priors normalised over the grid points."""
    offsets = config.offsets_rad()
    label_sd, eps = math.radians(config.label_sd_deg), config.outlier_probability
    p_off = np.exp(-0.5 * (offsets / math.radians(config.offset_prior_sd_deg)) ** 2)
    p_s = np.exp(-0.5 * (np.log(scales) / config.itd_scale_prior_sd) ** 2)
    p_off, p_s = p_off / p_off.sum(), p_s / p_s.sum()
    total = 0.0
    for s, ps in zip(scales, p_s):
        for d, pd in zip(offsets, p_off):
            a = adapt_model(m, offset_rad=float(d), itd_scale=float(s))
            like = 1.0
            for c, lab in zip(cues, labels):
                lr = a.log_ratio_table(c)[0]  # (n_az, n_dist)
                ratio_dir = np.exp(lr).mean(axis=1)  # the distance uniform
                diff = np.angle(np.exp(1j * (a.azimuth - lab)))
                w = np.exp(-0.5 * (diff / label_sd) ** 2)
                like *= (1.0 - eps) * float(w @ ratio_dir / w.sum()) + eps
            total += ps * pd * like
    return math.log(total)


def test_evidence_of_the_itd_scale_against_the_written_out_marginal_likelihoods():
    """The log evidence ratio of :func:`fit_adaptation` equals ``log E_s - log E_1`` summed directly
    over a small grid whose offsets are whole table steps (there the warp is exact), to within the
    label kernel's truncation at 4 sds."""
    m = _synthetic_model()
    config = AdaptationConfig(max_offset_deg=6.0, offset_step_deg=2.0, n_itd_scales=5, max_itd_scale=1.2)
    truth = adapt_model(m, offset_rad=math.radians(-4.0), itd_scale=1.1)
    labels = np.radians([-24.0, -10.0, 2.0, 14.0, 26.0])
    cues = []
    for th in labels:
        j = int(np.argmin(np.abs(np.angle(np.exp(1j * (th - truth.azimuth))))))
        cues.append(_cues(truth.itd_mean_s[0, j] + 15e-6, truth.ild_mean_db[0, j, 0] - 0.4))
    fit = fit_adaptation(m, cues, labels, config=config)
    ref = (_reference_log_evidence(m, cues, labels, config, config.itd_scales())
           - _reference_log_evidence(m, cues, labels, config, np.ones(1)))
    assert abs(fit.log_evidence_ratio - ref) <= 1e-3, (fit.log_evidence_ratio, ref)
    even = dataclasses.replace(config, n_itd_scales=4)  # 1 is not on this grid: E_1 from the model as it is
    ref_even = (_reference_log_evidence(m, cues, labels, even, even.itd_scales())
                - _reference_log_evidence(m, cues, labels, even, np.ones(1)))
    assert abs(fit_adaptation(m, cues, labels, config=even).log_evidence_ratio - ref_even) <= 1e-3
    assert fit.scale_fitted  # "always", the default, whatever the evidence
    only = fit_adaptation(m, cues, labels, config=dataclasses.replace(config, n_itd_scales=1))
    assert only.log_evidence_ratio == 0.0 and not only.scale_fitted and only.itd_scale == 1.0


def test_the_scale_is_fitted_only_where_the_labels_ask_for_it():
    """``itd_scale_choice="evidence"``: blocks of a head 12 % larger buy the scale (near the truth);
    blocks of the calibrated head itself, and a few blocks of any head, do not (the fit is then the
    offset-only fit, exactly): the scale's prior mass the labels leave unused counts against it."""
    m = _synthetic_model()
    rng = np.random.default_rng(8)

    def blocks(head, n):
        th = np.radians(rng.uniform(-30.0, 30.0, n))
        out = []
        for a in th:
            j, k = int(np.argmin(np.abs(np.angle(np.exp(1j * (a - head.azimuth)))))), int(rng.integers(2))
            out.append(_cues(rng.normal(head.itd_mean_s[0, j], head.itd_sd_s[0, j]),
                             rng.normal(head.ild_mean_db[0, j, k], head.ild_sd_db[0, j, k])))
        return out, th

    evidence = AdaptationConfig(itd_scale_choice="evidence")
    large, th = blocks(adapt_model(m, offset_rad=math.radians(3.0), itd_scale=1.12), 60)
    fit = fit_adaptation(m, large, th, config=evidence)
    assert fit.scale_fitted and fit.log_evidence_ratio > 2.0 and abs(fit.itd_scale - 1.12) <= 0.05, fit
    assert fit == fit_adaptation(m, large, th)  # where the scale is fitted, "always" agrees
    for cues, th in (blocks(m, 60), blocks(adapt_model(m, offset_rad=0.0, itd_scale=1.05), 3)):
        fit = fit_adaptation(m, cues, th, config=evidence)
        assert not fit.scale_fitted and fit.log_evidence_ratio < 0 and fit.itd_scale == 1.0, fit
        only = fit_adaptation(m, cues, th, config=AdaptationConfig(n_itd_scales=1))
        assert (fit.offset_rad, fit.offset_sd_rad, fit.log_score_gain) == (
            only.offset_rad, only.offset_sd_rad, only.log_score_gain)


def fabian_blocks(model: BinauralSensorModel, degrees, *, block_s: float, rng: np.random.Generator
                  ) -> tuple[list[BinauralCues], list[float]]:
    """One block of a talker (random segments of its active speech) through FABIAN's HRIR nearest
    each of ``degrees`` at 30 dB, processed with ``model``'s front end; with the HRIRs' azimuths (rad)."""
    fs = model.config.fs_hz
    fab = resample_set(load_ssr_wav(data_path("hrtf", "fabian", "hrirs_fabian_min_phase_eq.wav"), distance_m=2.0),
                       fs)
    sound, fs_s = load_sound(data_path("sounds", "cmu_arctic_us_aew_a0001.wav"))
    sig = active_span(resample_to(sound, fs_s, fs), fs, 4.0)
    n = int(block_s * fs)
    fe = BinauralFrontEnd(model.config)
    cues, az = [], []
    for deg in degrees:
        i = fab.nearest_index(math.radians(deg), 0.0)
        st = int(rng.integers(0, sig.size - n))
        fe.reset()
        cues.append(fe.process(add_sensor_noise(fftconvolve(sig[None, st: st + n], fab.ir[i], axes=-1)[:, :n], 30.0,
                                                rng), fs))
        az.append(float(fab.azimuth[i]))
    return cues, az


def test_fit_finds_a_measured_heads_turned_midline():
    """FABIAN's measured ITDs cross zero 3 deg to the right of its labelled front (data/SOURCES.md;
    the reference here: a line through the GCC-PHAT ITDs of its responses to noise within +-20 deg).
    Twelve labelled frontal 0.3 s blocks of speech through the shipped QU KEMAR model (mirror
    symmetric about 0): the fitted midline lies within 1.5 deg of that crossing, and labels turned by
    5.5 deg move it by 5.5 deg."""
    model = BinauralSensorModel.load(data_path("calibration", "binaural_qu_kemar_3m.npz"))
    fs = model.config.fs_hz
    fab = resample_set(load_ssr_wav(data_path("hrtf", "fabian", "hrirs_fabian_min_phase_eq.wav"), distance_m=2.0),
                       fs)
    rng = np.random.default_rng(9)
    noise = rng.standard_normal(int(fs))
    front = np.flatnonzero(np.abs(np.degrees(fab.azimuth)) <= 20.0)
    itd = [gcc_phat(fftconvolve(noise[None], fab.ir[i], axes=-1)[:, : noise.size], fs, 0.0011) for i in front]
    slope, icpt = np.polyfit(np.degrees(fab.azimuth[front]), itd, 1)
    crossing_deg = -icpt / slope
    assert -4.5 < crossing_deg < -1.5  # the data as documented

    cues, az = fabian_blocks(model, (-29, -23, -17, -11, -7, -3, 1, 5, 9, 13, 21, 27), block_s=0.3, rng=rng)
    fit = fit_adaptation(model, cues, az)
    assert abs(math.degrees(fit.offset_rad) - crossing_deg) <= 1.5, (fit, crossing_deg)
    turned = fit_adaptation(model, cues, np.asarray(az) + math.radians(5.5))
    assert abs(math.degrees(turned.offset_rad - fit.offset_rad) - 5.5) <= 0.75, turned


def test_bad_input_is_refused():
    m = _synthetic_model()
    c = _cues(0.0, np.zeros(N_BANDS))
    with pytest.raises(ValueError, match="one label per block"):
        fit_adaptation(m, [c, c], [0.0])
    with pytest.raises(ValueError, match="finite"):
        fit_adaptation(m, [c], [math.nan])
    with pytest.raises(ValueError, match="no labelled block was detected"):
        fit_adaptation(m, [dataclasses.replace(c, detected=False)], [0.0])
    with pytest.raises(TypeError, match="BinauralCues"):
        fit_adaptation(m, [np.zeros(3)], [0.0])
    with pytest.raises(TypeError, match="AdaptationConfig"):
        fit_adaptation(m, [c], [0.0], config={"max_offset_deg": 5})
    with pytest.raises(ValueError, match="itd_scale must be > 0"):
        adapt_model(m, offset_rad=0.0, itd_scale=-1.0)
    with pytest.raises(ValueError, match="finite"):
        adapt_model(m, offset_rad=math.inf, itd_scale=1.0)
    with pytest.raises(ValueError, match="front and back would swap"):
        adapt_model(m, offset_rad=2.0, itd_scale=1.0)
    with pytest.raises(ValueError, match="max_offset_deg must be < 90"):
        AdaptationConfig(max_offset_deg=95.0)
    with pytest.raises(ValueError, match="max_itd_scale"):
        AdaptationConfig(max_itd_scale=0.9)
    with pytest.raises(ValueError, match="label_sd_deg"):
        AdaptationConfig(label_sd_deg=0.0)
    with pytest.raises(ValueError, match="outlier_probability"):
        AdaptationConfig(outlier_probability=0.0)
    with pytest.raises(ValueError, match="itd_scale_choice must be one of"):
        AdaptationConfig(itd_scale_choice="auto")
    with pytest.raises(ValueError, match="midline_rad"):
        dataclasses.replace(m, midline_rad=math.nan)
