"""bvm.sweep without running anything: keys, sweep files, statistics against independent references,
aggregation of known run folders, the seeded scenario draws and the banded Fig. 12."""

from __future__ import annotations

import csv
import json
import math
from dataclasses import replace

import numpy as np
import pytest
from scipy import stats as sps

from bvm.audition.config import AuditionConfig
from bvm.experiment import ExperimentConfig
from bvm.filter import FilterConfig
from bvm.loop.config import LoopConfig
from bvm.sim import CameraConfig, Simulator, default_scenario_path, load_scenario
from bvm.sweep import SweepError, apply_overrides, load_sweep, parse_sweep, paired_difference, summarise
from bvm.sweep.aggregate import comparisons, collect, flatten_metrics, write_summaries
from bvm.sweep.stats import bootstrap_band


# ---------------------------------------------------------------- keys
@pytest.mark.parametrize("overrides, match", [
    ({"colour": "red"}, "unknown key 'colour'"),
    ({"filtr.eps": 1e-3}, "'filtr' is not a subsystem"),
    ({"filter.epz": 1e-3}, "FilterConfig has no field 'epz'"),
    ({"filter": 1e-3}, "is a subsystem"),
    ({"filter.eps": -1.0}, r"filter\.eps: .*eps"),
    ({"filter.eps": "big"}, r"filter\.eps must be a number, got 'big'"),
    ({"loop.gaze": "stare"}, r"loop\.gaze: gaze must be one of"),
    ({"loop.modalities": ["vision"]}, "follows the experiment's 'modality'"),
    ({"loop.occlusion_prior": "fixed"}, "follows the experiment's 'equations'"),
    ({"loop.entropy_gaze": "always"}, "follows the experiment's 'equations'"),
    ({"audition.n_bands": 0}, r"audition\.n_bands: n_bands must be a positive integer"),
    ({"audition.n_bands": 2.5}, r"audition\.n_bands must be an integer, got 2\.5"),
    ({"modality": "smell"}, "modality must be one of"),
    ({"grid.d_theta_deg": 7.0}, r"grid\.d_theta_deg"),
    ({"egomotion": 1}, "egomotion must be true or false"),
    ({"snapshot_times_s": [1.0, "x"]}, r"snapshot_times_s\[1\] must be a number"),
    ({"rate_hz": 5.0, "loop.rate_hz": 8.0}, "another key sets too"),
])
def test_bad_keys_and_values_are_named(overrides, match):
    with pytest.raises(SweepError, match=match):
        apply_overrides(ExperimentConfig(), overrides)


def test_subsystem_keys_change_the_configuration_the_run_would_use():
    printed = apply_overrides(ExperimentConfig(), {"equations": "printed", "filter.eps": 0.01})
    # the printed equations' filter, with eps changed (not FilterConfig() with eps changed)
    assert printed.filter_config == replace(FilterConfig.paper_literal(), eps=0.01)
    cfg = apply_overrides(ExperimentConfig(), {"loop.rate_hz": 8, "loop.gaze": "entropy", "loop.inhibition_s": 2.0,
                                               "grid.d_theta_deg": 4.0})
    assert cfg.rate_hz == 8.0 and cfg.loop_config.rate_hz == 8.0
    assert cfg.loop_config.gaze == "entropy" and cfg.loop_config.inhibition_s == 2.0
    assert cfg.loop_config.min_fixation_s == cfg.min_fixation_s  # the experiment's, not LoopConfig's 0
    assert cfg.grid.n_theta == 90
    base = AuditionConfig(detection_level_dbfs=-50.0)
    aud = apply_overrides(ExperimentConfig(), {"audition.max_log_ratio": 4.0}, audition_base=lambda c: base)
    assert aud.audition == replace(base, max_log_ratio=4.0)


def test_audition_keys_start_from_the_calibrated_models_options():
    from bvm.experiment.models import binaural_model, front_end_config
    from bvm.sim.config import EarConfig

    cfg = apply_overrides(ExperimentConfig(), {"audition.max_log_ratio": 4.0})
    expected = replace(front_end_config(binaural_model(EarConfig(), progress=False)), max_log_ratio=4.0)
    assert cfg.audition == expected
    printed = apply_overrides(ExperimentConfig(equations="printed"), {"audition.max_log_ratio": 4.0})
    assert printed.audition.no_source_density == "broad"


def test_experiment_config_round_trips_loop_and_audition():
    cfg = ExperimentConfig(loop=LoopConfig(gaze="entropy"), audition=AuditionConfig(n_bands=16), duration_s=2.0)
    assert ExperimentConfig.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg
    with pytest.raises(ValueError, match="loop.rate_hz is set by the experiment's 'rate_hz'"):
        ExperimentConfig(loop=LoopConfig(rate_hz=5.0))
    with pytest.raises(TypeError, match="audition must be an AuditionConfig"):
        ExperimentConfig(audition={"n_bands": 16})


def test_run_binaural_model_recalibrates_only_for_calibration_fields(monkeypatch):
    from bvm.experiment import models
    from bvm.sim.config import EarConfig

    class Calibrating(Exception):
        pass

    def fake_calibration(ears, path, *, progress, config):
        raise Calibrating(path.name, config)

    monkeypatch.setattr(models, "_calibrate_and_cache", fake_calibration)
    ears = EarConfig()
    shipped = models.binaural_model(ears, progress=False)
    base = models.front_end_config(shipped)
    model = models.run_binaural_model(replace(base, max_log_ratio=3.0, min_cues=16), ears, progress=False)
    assert model.config.max_log_ratio == 3.0 and model.config.min_cues == 16
    with pytest.raises(Calibrating) as info:
        models.run_binaural_model(replace(base, n_bands=16), ears, progress=False)
    name, config = info.value.args
    assert config.n_bands == 16 and name.startswith("binaural_") and name != models.calibration_path(ears).name
    # the calibration keeps the shipped calibration's run-time options (its detection level)
    assert config.detection_level_dbfs == shipped.config.detection_level_dbfs != base.detection_level_dbfs


# ---------------------------------------------------------------- sweep files
def test_grid_and_cells_expand_to_named_runs():
    spec = parse_sweep({"base": {"duration_s": 2.0}, "grid": {"modality": ["audio", "fused"], "seed": [3, 5]},
                        "cells": [{"equations": "bvm"}, {"equations": "printed", "filter.eps": 0.01}]})
    runs = spec.expand()
    assert len(runs) == 8
    assert spec.cell_keys() == ("modality", "equations", "filter.eps")
    assert runs[0].run_id == "modality=audio,equations=bvm,seed=3"
    assert runs[-1].run_id == "modality=fused,equations=printed,filter.eps=0.01,seed=5"
    assert runs[-1].config.filter_config.eps == 0.01 and runs[-1].config.seed == 5
    assert {r.config.duration_s for r in runs} == {2.0}
    assert len({r.cell for r in runs}) == 4


@pytest.mark.parametrize("raw, match", [
    ({"grids": {}}, "unknown sweep sections"),
    ({"grid": {"modality": "audio"}}, "must be a non-empty list"),
    ({"grid": {"seed": 0}}, "number of seeds >= 1"),
    ({"grid": {"seed": [1, -2]}}, "list of integers >= 0"),
    ({"grid": {"modality": ["audio", "audio"]}}, "lists a value twice"),
    ({"grid": {"modality": ["audio"]}, "cells": [{"modality": "fused"}]}, "which \\[grid\\] sweeps too"),
    ({"options": {"threads_per_run": 0}}, "threads_per_run must be an integer >= 1"),
    ({"options": {"confidence": 1.5}}, "confidence must lie in"),
    ({"options": {"colour": 1}}, "unknown options"),
    ({"base": {"filter.nope": 1}}, "FilterConfig has no field 'nope'"),
])
def test_malformed_sweeps_are_refused_by_name(raw, match):
    with pytest.raises(SweepError, match=match):
        parse_sweep(raw).expand()


def test_shipped_paper_comparison_is_valid():
    from pathlib import Path

    spec = load_sweep(Path(__file__).resolve().parents[1] / "sweeps" / "paper_comparison.toml")
    runs = spec.expand()
    assert len(runs) == 60
    assert {r.config.modality for r in runs} == {"audio", "vision", "fused"}
    assert {r.config.equations for r in runs} == {"bvm", "printed"}
    assert sorted({r.seed for r in runs}) == list(range(10))
    assert {r.config.duration_s for r in runs} == {30.0} and {r.config.scenario for r in runs} == {"single_speaker"}


def test_shipped_thirty_seed_sweep_is_valid():
    from pathlib import Path

    spec = load_sweep(Path(__file__).resolve().parents[1] / "sweeps" / "vision_fused_30_seeds.toml")
    runs = spec.expand()
    assert len(runs) == 60
    assert {r.config.modality for r in runs} == {"vision", "fused"} and {r.config.equations for r in runs} == {"bvm"}
    assert sorted({r.seed for r in runs}) == list(range(30))


def test_shipped_held_out_sweep_is_valid():
    from pathlib import Path

    spec = load_sweep(Path(__file__).resolve().parents[1] / "sweeps" / "two_speakers_heldout.toml")
    runs = spec.expand()
    assert len(runs) == 30 and {r.config.scenario for r in runs} == {"two_speakers"}
    assert {r.config.equations for r in runs} == {"bvm"} and sorted({r.seed for r in runs}) == list(range(10))


def test_bad_sweep_file_names_the_file(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text('[grid]\n"filter.eps" = [1e-3, -1.0]\n')
    with pytest.raises(SweepError, match=r"bad\.toml.*filter\.eps=-1\.0.*eps"):
        load_sweep(p).expand()
    p.write_text("[grid\n")
    with pytest.raises(SweepError, match="not valid TOML"):
        load_sweep(p)


# ---------------------------------------------------------------- statistics
def test_interval_matches_the_normal_theory_interval_for_a_large_sample():
    x = np.random.default_rng(1).normal(3.0, 2.0, 400)
    s = summarise(x, seed=0)
    half = sps.t.ppf(0.975, x.size - 1) * x.std(ddof=1) / math.sqrt(x.size)
    assert s.mean == pytest.approx(x.mean()) and s.sd == pytest.approx(x.std(ddof=1))
    assert s.ci_low == pytest.approx(x.mean() - half, abs=0.03 * half * 2)
    assert s.ci_high == pytest.approx(x.mean() + half, abs=0.03 * half * 2)


def test_intervals_cover_the_true_mean_nearly_95_percent_of_the_time():
    # 400 independent samples of 10 seeds each (one column each), a skewed distribution
    # (measured: 0.86 on this exponential, 0.91 on a normal: bootstrap intervals of 10 values under-cover)
    x = np.random.default_rng(2).exponential(1.0, (10, 400))
    lo, hi = bootstrap_band(x, n_resamples=1999, seed=0)
    coverage = np.mean((lo <= 1.0) & (1.0 <= hi))
    assert 0.80 <= coverage <= 0.98, coverage  # an interval of +-1 sd would cover ~99.8 %, of +-1 se ~65 %
    assert np.all(lo <= x.mean(axis=0)) and np.all(x.mean(axis=0) <= hi)


def test_summary_is_seeded_and_handles_missing_and_constant_values():
    vals = [0.2, None, 0.5, float("nan"), 0.9, 0.4]
    a, b = summarise(vals, seed=3), summarise(vals, seed=3)
    assert a == b and a.n == 4 and a.n_missing == 2
    assert a.mean == pytest.approx(0.5)
    assert summarise([], seed=0).n == 0 and math.isnan(summarise([1.0]).ci_low)
    with pytest.raises(ValueError, match="confidence"):
        summarise([1.0, 2.0], confidence=1.0)


def test_paired_interval_removes_the_shared_seed_effect():
    rng = np.random.default_rng(4)
    seed_effect = rng.normal(0.0, 1.0, 10)
    a = seed_effect + rng.normal(0.0, 0.02, 10)
    b = seed_effect + 0.1 + rng.normal(0.0, 0.02, 10)
    d = paired_difference(list(a), list(b), seed=0)
    assert d.mean == pytest.approx(np.mean(b - a)) and d.ci_low > 0.05 and d.ci_high < 0.15
    sa, sb = summarise(a), summarise(b)
    assert sa.ci_high > sb.ci_low  # unpaired, the two intervals overlap
    d2 = paired_difference([1.0, None, 3.0], [2.0, 5.0, 3.5])
    assert d2.n == 2 and d2.n_missing == 1 and d2.mean == pytest.approx(0.75)
    with pytest.raises(ValueError, match="equal lengths"):
        paired_difference([1.0], [1.0, 2.0])


# ---------------------------------------------------------------- aggregation of known run folders
def _fake_runs(tmp_path, spec):
    """Run folders with known metrics: value = base[modality] + seed / 10."""
    base = {"audio": 1.0, "fused": 3.0}
    runs_dir = tmp_path / "runs"
    for run in spec.expand():
        d = runs_dir / run.run_id
        d.mkdir(parents=True)
        m = run.config.modality
        fix = None if (m == "fused" and run.seed == 2) else 0.5 + run.seed
        (d / "metrics.json").write_text(json.dumps(
            {"information_gain_mean_nats": base[m] + run.seed / 10, "time_to_first_fixation_s": {"speech": fix},
             "modality": m, "interrupted": False}))
        t = np.arange(5) * 0.1
        with (d / "diagnostics.csv").open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["step", "t_s", "information_gain", "exploration_span", "retained_span"])
            for i, ti in enumerate(t):
                w.writerow([i, ti, base[m] * ti + run.seed, ti / 2, ti / 3])
    return runs_dir


def test_summaries_of_known_runs(tmp_path):
    spec = parse_sweep({"grid": {"modality": ["audio", "fused"], "seed": 4},
                        "options": {"bootstrap_resamples": 999}})
    runs_dir = _fake_runs(tmp_path, spec)
    paths = write_summaries(spec, spec.expand(), runs_dir, tmp_path)
    rows = {(r["cell"], r["metric"]): r for r in csv.DictReader(paths["summary_csv"].open())}
    gain = [1.0 + s / 10 for s in range(4)]
    r = rows[("modality=audio", "information_gain_mean_nats")]
    assert float(r["mean"]) == pytest.approx(np.mean(gain)) and float(r["sd"]) == pytest.approx(np.std(gain, ddof=1))
    assert float(r["ci_low"]) < np.mean(gain) < float(r["ci_high"])
    fix = rows[("modality=fused", "time_to_first_fixation_s.speech")]
    assert fix["n"] == "3" and fix["n_missing"] == "1" and float(fix["mean"]) == pytest.approx(np.mean([0.5, 1.5, 3.5]))
    paired = {(r["a"], r["b"], r["metric"]): r for r in csv.DictReader(paths["paired_csv"].open())}
    p = paired[("audio", "fused", "information_gain_mean_nats")]
    assert float(p["mean_diff"]) == pytest.approx(2.0) and float(p["sd"]) == pytest.approx(0.0, abs=1e-12)
    assert float(p["ci_low"]) == pytest.approx(2.0) and float(p["ci_high"]) == pytest.approx(2.0)
    md = paths["summary_md"].read_text()
    assert "8 of 8 runs finished" in md and "modality: fused - audio" in md and "(1 none)" in md
    curves = list(csv.DictReader((tmp_path / "curves.csv").open()))
    first = [c for c in curves if c["cell"] == "modality=fused"]
    assert float(first[2]["information_gain"]) == pytest.approx(3.0 * 0.2 + 1.5)  # mean over seeds 0..3
    assert (tmp_path / "fig12_all.png").stat().st_size > 10_000


def test_comparisons_pair_cells_that_differ_in_one_key(tmp_path):
    spec = parse_sweep({"grid": {"modality": ["audio", "vision", "fused"], "equations": ["printed", "bvm"],
                                 "seed": 1}})
    cells = collect(spec.expand(), tmp_path)  # no run folders: empty cells still pair
    pairs = {(c.key, c.label, tuple(c.context)) for c in comparisons(cells, spec.cell_keys())}
    assert ("modality", "fused - audio", (("equations", "bvm"),)) in pairs
    assert ("equations", "bvm - printed", (("modality", "vision"),)) in pairs
    assert len(pairs) == 3 * 2 + 3  # three modality pairs per equation set, one equation pair per modality


def test_flatten_metrics_keeps_numbers_and_nones():
    flat = flatten_metrics({"occupancy_scores": {"precision": 0.8, "n": 3}, "t": {"speech": None}, "s": "audio"})
    assert flat == {"occupancy_scores.precision": 0.8, "occupancy_scores.n": 3.0, "t.speech": None}


# ---------------------------------------------------------------- seeds reach the scenario's sources
def test_seed_changes_speech_start_and_order_only_where_the_scenario_says():
    sc = load_scenario(default_scenario_path("single_speaker"))
    small = CameraConfig().with_resolution(64, 48)
    sims = [Simulator(sc, seed=s, camera=small) for s in range(6)]
    speech = [next(s for s in sim.sources if s.name == "speech") for sim in sims]
    starts = {sp.start_s for sp in speech}
    assert len(starts) == 6 and all(0.3 <= t <= 0.8 for t in starts)
    assert len({sp.files for sp in speech}) > 1
    assert Simulator(sc, seed=3, camera=small).sources == sims[3].sources
    burst = {next(s for s in sim.sources if s.name == "burst").start_s for sim in sims}
    assert burst == {9.8}  # the burst has no jitter: the paper's false positive at ~10 s
    # a scenario that fixes its sources draws the same sensor noise as before (IMU biases first)
    fixed = replace(sc, sources=tuple(replace(s, start_jitter_s=0.0, shuffle=False) for s in sc.sources))
    a, b = Simulator(sc, seed=5, camera=small), Simulator(fixed, seed=5, camera=small)
    np.testing.assert_array_equal(a._imu.gyro_bias, b._imu.gyro_bias)
    assert b.sources == fixed.sources


def test_scenario_refuses_negative_jitter(tmp_path):
    from bvm.sim.scenario import ScenarioError

    text = default_scenario_path("single_speaker").read_text().replace("start_jitter_s = 0.5", "start_jitter_s = -1")
    p = tmp_path / "s.toml"
    p.write_text(text)
    with pytest.raises(ScenarioError, match="start_jitter_s"):
        load_scenario(p)


# ---------------------------------------------------------------- Fig. 12 bands
def test_fig12_draws_bands_when_given():
    from matplotlib.collections import PolyCollection

    from bvm.viz import plot_exploration_metrics

    t = np.linspace(0, 3, 31)
    run = {"t_s": t, "information_gain": np.exp(-t), "information_gain_lo": np.exp(-t) - 0.1,
           "information_gain_hi": np.exp(-t) + 0.1, "exploration_span": t / 10}
    fig = plot_exploration_metrics({"fused": run})
    assert sum(isinstance(c, PolyCollection) for c in fig.axes[0].collections) == 1
    assert not fig.axes[1].collections
    with pytest.raises(ValueError, match="needs both"):
        plot_exploration_metrics({"fused": {**run, "exploration_span_lo": t}})
