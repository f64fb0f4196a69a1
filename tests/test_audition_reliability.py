"""The cue-count gate (bvm.audition.reliability) against slow loops and known answers, and the
simulator's runs using it (bvm.experiment.models.SIM_MIN_CUES)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from bvm.audition import AuditionConfig, BinauralFrontEnd, load_sound
from bvm.audition.reliability import (GROSS_ERROR_TOLERANCE_DEG, gross_error_rates, max_itd_misfit,
                                      measure_block_errors, min_reliable_cues)
from bvm.datasets import data_path
from bvm.experiment import resolve_scenario
from bvm.experiment.models import (CALIBRATION_SOUNDS, SIM_AUDIO_BLOCK_S, SIM_MAX_ITD_MISFIT_SD, SIM_MIN_CUES,
                                   binaural_model, front_end_config, run_audition_config)
from bvm.sim.ears import load_hrirs


def _slow_rates(n, err, tol):
    """Straight from the definition: for each count N seen, the blocks with N <= n < 2N."""
    out = {}
    for c in sorted(set(n.tolist())):
        window = [e for k, e in zip(n, err) if c <= k < 2 * c]
        out[c] = (sum(e > tol for e in window) / len(window), len(window))
    return out


def _slow_gate(n, err, tol, max_rate):
    """The smallest seen count from which every seen count's octave rate is <= max_rate."""
    rates = _slow_rates(n, err, tol)
    counts = sorted(rates)
    for i, c in enumerate(counts):
        if all(rates[d][0] <= max_rate for d in counts[i:]):
            return c
    return counts[-1] + 1


def test_gross_error_rates_match_the_definition() -> None:
    rng = np.random.default_rng(4)
    n = rng.integers(1, 300, size=400)
    err = np.abs(rng.normal(0.0, 30.0, size=400)) * (60.0 / (10.0 + n))  # fewer cues, larger errors
    counts, rates, count = gross_error_rates(n, err)
    slow = _slow_rates(n, err, GROSS_ERROR_TOLERANCE_DEG)
    assert counts.tolist() == sorted(slow)
    np.testing.assert_allclose(rates, [slow[c][0] for c in counts.tolist()], rtol=0, atol=1e-12)
    assert count.tolist() == [slow[c][1] for c in counts.tolist()]
    for max_rate in (0.02, 0.1, 0.3):
        assert min_reliable_cues(n, err, max_gross_rate=max_rate) == _slow_gate(n, err, 25.0, max_rate)


def test_min_reliable_cues_known_answers() -> None:
    n = np.repeat([10, 20, 40, 80, 160], 100)
    share_gross = np.repeat([0.5, 0.3, 0.08, 0.05, 0.01], 100)
    err = np.where((np.arange(500) % 100) < 100 * share_gross, 90.0, 1.0)
    assert min_reliable_cues(n, err) == 40
    assert min_reliable_cues(n, err, max_gross_rate=0.3) == 20
    assert min_reliable_cues(n, err, max_gross_rate=0.0) == 161  # even the last octave has gross errors
    assert min_reliable_cues(n, err, tolerance_deg=90.0) == 10  # nothing is gross
    # a late bad octave moves the gate past it
    err2 = err.copy()
    err2[400:450] = 90.0  # 160 cues: 50 % gross
    assert min_reliable_cues(n, err2) == 161


@pytest.mark.parametrize("bad", [
    dict(n_cues=np.array([]), error_deg=np.array([])),
    dict(n_cues=np.array([10, 20]), error_deg=np.array([1.0])),
    dict(n_cues=np.array([10, 20]), error_deg=np.array([1.0, np.nan])),
    dict(n_cues=np.array([10, 0]), error_deg=np.array([1.0, 2.0])),
    dict(n_cues=np.array([10, 20]), error_deg=np.array([-1.0, 2.0])),
])
def test_rates_reject_bad_samples(bad) -> None:
    with pytest.raises(ValueError, match="n_cues|error_deg"):
        gross_error_rates(**bad)


def test_gate_rejects_a_rate_outside_0_1() -> None:
    with pytest.raises(ValueError, match="max_gross_rate"):
        min_reliable_cues([10], [1.0], max_gross_rate=1.5)


@pytest.fixture(scope="module")
def sim_parts():
    ears = resolve_scenario("single_speaker").sim.ears
    model = binaural_model(ears, progress=False)
    return ears, model, load_hrirs(ears.hrtf, ears.sphere_radius_m)


def test_measured_errors_fall_with_the_cue_count(sim_parts) -> None:
    """Real renderings through the real front end and model: blocks with many cues localise within
    a few degrees of the true azimuth, and gross errors gather at low cue counts."""
    ears, model, hrirs = sim_parts
    fe = BinauralFrontEnd(replace(front_end_config(model), min_cues=1))
    sound = load_sound(data_path("sounds", CALIBRATION_SOUNDS[0]))
    az = np.radians([-61.0, -23.0, 17.0, 77.0, 131.0])  # odd degrees: between the 2-deg calibration sites
    errs = measure_block_errors(model, fe, hrirs, [sound], azimuths_rad=az, snr_db=(20.0,),
                                block_s=SIM_AUDIO_BLOCK_S, distance_m=1.5, rng=np.random.default_rng(0))
    assert errs.n_cues.shape == errs.error_deg.shape and 20 < errs.n_cues.size <= errs.n_blocks
    many = errs.n_cues >= 200
    assert many.sum() >= 10 and np.median(errs.error_deg[many]) < 3.0
    assert np.mean(errs.error_deg[many] > 25.0) <= np.mean(errs.error_deg[~many] > 25.0)
    # one source explains its own cues: its ITD sits near its MAP entry's
    assert errs.itd_misfit_sd.shape == errs.n_cues.shape and np.median(errs.itd_misfit_sd[many]) < 1.5
    assert np.mean(errs.itd_misfit_sd[many] > SIM_MAX_ITD_MISFIT_SD) <= 0.02


def test_misfit_gate_is_a_quantile_of_single_source_blocks() -> None:
    rng = np.random.default_rng(3)
    m = np.abs(rng.standard_normal(20000))  # |z| of a Gaussian: the 99.9th percentile is 3.29
    assert max_itd_misfit(m) == pytest.approx(3.3, abs=0.11)
    assert max_itd_misfit(m) >= np.quantile(m, 0.999)  # rounded up, never down
    assert max_itd_misfit(np.full(5, 2.0), refusal_rate=0.5) == 2.0
    for bad in ([], [np.nan], [-1.0]):
        with pytest.raises(ValueError, match="itd_misfit_sd"):
            max_itd_misfit(bad)
    with pytest.raises(ValueError, match="refusal_rate"):
        max_itd_misfit([1.0], refusal_rate=0.0)


def test_measure_rejects_bad_options(sim_parts) -> None:
    ears, model, hrirs = sim_parts
    fe = BinauralFrontEnd(front_end_config(model))
    sound = load_sound(data_path("sounds", CALIBRATION_SOUNDS[0]))
    kw = dict(snr_db=(20.0,), block_s=0.2, distance_m=1.5, rng=np.random.default_rng(0))
    with pytest.raises(ValueError, match="azimuths_rad"):
        measure_block_errors(model, fe, hrirs, [sound], azimuths_rad=[], **kw)
    with pytest.raises(ValueError, match="snr_db"):
        measure_block_errors(model, fe, hrirs, [sound], azimuths_rad=[0.1], **{**kw, "snr_db": (np.nan,)})
    with pytest.raises(ValueError, match="block_s"):
        measure_block_errors(model, fe, hrirs, [sound], azimuths_rad=[0.1], **{**kw, "block_s": 0.01})
    with pytest.raises(ValueError, match="sounds"):
        measure_block_errors(model, fe, hrirs, [], azimuths_rad=[0.1], **kw)


def test_simulator_runs_gate_blocks_by_cue_count(sim_parts) -> None:
    """bvm's runs use SIM_MIN_CUES; the printed equations keep the calibration's own gate. The
    misfit gate is a run's choice (``audition.max_itd_misfit_sd``), off in both."""
    ears, model, _ = sim_parts
    assert model.config.min_cues == SIM_MIN_CUES
    assert model.config.max_itd_misfit_sd is None is run_audition_config(None, ears).max_itd_misfit_sd
    assert binaural_model(ears, progress=False, equations="printed").config.max_itd_misfit_sd is None
    assert run_audition_config(None, ears).min_cues == SIM_MIN_CUES
    printed = binaural_model(ears, progress=False, equations="printed")
    assert printed.config.min_cues == AuditionConfig().min_cues < SIM_MIN_CUES
    assert run_audition_config(None, ears, equations="printed").min_cues == AuditionConfig().min_cues
