"""Sweeps that run: the issue's tiny sweep (2 seeds x 2 modalities x 3 s, coarse grid) on local
Ray and on the serial executor with identical metrics; resuming; a failing run; interruption."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import pytest

from bvm.sweep import LocalExecutor, RayExecutor, parse_sweep, run_sweep
from bvm.sweep.task import run_task

TINY = {
    "name": "tiny",
    "base": {"duration_s": 3.0, "image_width_px": 96, "image_height_px": 72, "vision_rate_hz": 10.0,
             "snapshot_times_s": [1.5], "grid.n_rho": 6, "grid.d_theta_deg": 4.0, "grid.d_phi_deg": 6.0},
    "grid": {"modality": ["audio", "fused"], "seed": 2},
    "options": {"figures": False, "bootstrap_resamples": 999},
}
FAILING_RUN = "modality=fused,seed=1"


def scores(out: Path, run_id: str) -> dict:
    """A run's metrics without the wall-clock timings (those differ between any two runs)."""
    m = json.loads((out / "runs" / run_id / "metrics.json").read_text())
    m.pop("timing")
    return m


def failing(run_id: str):
    """A task function whose run ``run_id`` fails inside the run (its scenario does not exist)."""
    def task_fn(task):
        if task.run_id == run_id:
            task = replace(task, config={**task.config, "scenario": "no_such_scenario"})
        return run_task(task)
    return task_fn


@pytest.fixture(scope="module")
def local(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep") / "local"
    report = run_sweep(parse_sweep(TINY), out, executor=LocalExecutor(), progress=False)
    return out, report


def test_local_sweep_writes_runs_and_summaries(local):
    out, report = local
    assert not report.interrupted and report.count("done") == 4
    for rid in ("modality=audio,seed=0", "modality=fused,seed=1"):
        assert {"config.json", "metrics.json", "diagnostics.csv", "map.h5"} <= {p.name for p in (out / "runs" / rid).iterdir()}
    assert not list((out / "runs").glob("*.partial"))
    for name in ("summary.csv", "summary.md", "paired.csv", "curves.csv", "fig12_all.png", "runs.csv", "sweep.json"):
        assert (out / name).is_file(), name
    # the seed changes the run: sensor noise, speech start and order
    assert scores(out, "modality=fused,seed=0") != scores(out, "modality=fused,seed=1")
    md = (out / "summary.md").read_text()
    assert "4 of 4 runs finished" in md and "modality: fused - audio" in md


def test_ray_sweep_gives_the_same_metrics_bit_for_bit_and_records_a_failure(local, tmp_path):
    out_local, _ = local
    out = tmp_path / "ray"
    report = run_sweep(parse_sweep(TINY), out, executor=RayExecutor(num_cpus=2), progress=False,
                       task_fn=failing(FAILING_RUN))
    assert report.status[FAILING_RUN] == "failed" and report.count("done") == 3
    assert "no_such_scenario" in report.errors[FAILING_RUN]
    record = json.loads((out / "runs" / f"{FAILING_RUN}.failed.json").read_text())
    assert "no_such_scenario" in record["error"] and "Traceback" in record["traceback"]
    assert not (out / "runs" / FAILING_RUN).exists()
    assert "Failed runs" in (out / "summary.md").read_text()
    for rid in report.status:
        if rid != FAILING_RUN:
            assert scores(out, rid) == scores(out_local, rid), rid
    # a rerun (serial this time) retries the failed run only, and clears its record
    again = run_sweep(parse_sweep(TINY), out, executor=LocalExecutor(), progress=False)
    assert again.status[FAILING_RUN] == "done" and again.count("skipped") == 3
    assert not (out / "runs" / f"{FAILING_RUN}.failed.json").exists()
    assert scores(out, FAILING_RUN) == scores(out_local, FAILING_RUN)


def test_rerun_skips_finished_runs(local):
    out, _ = local
    stamp = (out / "runs" / "modality=audio,seed=0" / "metrics.json").stat().st_mtime_ns
    report = run_sweep(parse_sweep(TINY), out, executor=LocalExecutor(), progress=False)
    assert report.count("skipped") == 4 and report.count("done") == 0
    assert (out / "runs" / "modality=audio,seed=0" / "metrics.json").stat().st_mtime_ns == stamp


def test_changed_sweep_into_the_same_folder_is_refused(local):
    out, _ = local
    changed = {**TINY, "base": {**TINY["base"], "filter.eps": 1e-2}}
    with pytest.raises(ValueError, match="another configuration"):
        run_sweep(parse_sweep(changed), out, executor=LocalExecutor(), progress=False)


def test_interrupt_keeps_finished_runs_and_a_rerun_finishes(tmp_path):
    out = tmp_path / "stopped"

    def stop_at_third(task):
        if task.run_id == "modality=fused,seed=0":
            raise KeyboardInterrupt
        return run_task(task)

    report = run_sweep(parse_sweep(TINY), out, executor=LocalExecutor(), progress=False, task_fn=stop_at_third)
    assert report.interrupted and report.count("done") == 2 and report.count("pending") == 2
    assert not (out / "summary.md").exists()
    assert "pending" in (out / "runs.csv").read_text()
    (out / "runs" / "modality=fused,seed=0.partial").mkdir()  # what a killed worker leaves
    report = run_sweep(parse_sweep(TINY), out, executor=LocalExecutor(), progress=False)
    assert report.count("skipped") == 2 and report.count("done") == 2
    assert not list((out / "runs").glob("*.partial"))


def test_sigterm_stops_the_cli_and_leaves_finished_runs(tmp_path):
    sweep = tmp_path / "slow.toml"
    base = {**TINY["base"], "duration_s": 6.0}
    lines = ['name = "slow"', "[base]"] + [f'"{k}" = {json.dumps(v)}' for k, v in base.items()]
    lines += ["[grid]", 'modality = ["fused"]', "seed = 3", "[options]", "figures = false"]
    sweep.write_text("\n".join(lines) + "\n")
    out = tmp_path / "out"
    env = {**os.environ, "MPLBACKEND": "Agg"}
    proc = subprocess.Popen([sys.executable, "-m", "bvm.cli", "sweep", str(sweep), "--out", str(out),
                             "--executor", "local", "--no-progress"], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    first = out / "runs" / "modality=fused,seed=0" / "metrics.json"
    deadline = time.monotonic() + 300
    while not first.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "rerun the same command" in err
    assert first.is_file() and json.loads(first.read_text())["interrupted"] is False
    assert not list((out / "runs").glob("*.partial"))
    assert not (out / "runs" / "modality=fused,seed=2").exists()


def test_cli_check_lists_runs_and_names_bad_keys(tmp_path, capsys):
    from bvm.cli import main

    good = tmp_path / "good.toml"
    good.write_text('[grid]\nmodality = ["audio", "vision"]\nseed = 2\n')
    assert main(["sweep", str(good), "--out", str(tmp_path / "o"), "--executor", "local", "--check"]) == 0
    assert capsys.readouterr().out.split() == ["modality=audio,seed=0", "modality=audio,seed=1",
                                              "modality=vision,seed=0", "modality=vision,seed=1"]
    bad = tmp_path / "bad.toml"
    bad.write_text('[grid]\n"audition.n_band" = [16, 32]\n')
    assert main(["sweep", str(bad), "--out", str(tmp_path / "o"), "--executor", "local"]) == 2
    assert "AuditionConfig has no field 'n_band'" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()  # nothing ran
