"""Runs are never lost and the CLI never shows a traceback (issue 15, defects 2-4, 6-7).

SIGTERM is handled like Ctrl-C, a second signal while saving corrupts nothing, outputs are
checked before work starts, failed runs leave no folder, ``--overwrite`` removes the previous
run's files, every failure is one ``bvm <command>: error:`` line with exit status 2.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from test_experiment import small_config

import bvm.experiment.runner as runner
from bvm.cli import main
from bvm.experiment import run_experiment
from bvm.map import BVM
REPO = Path(__file__).resolve().parents[1]
SCENARIOS_DIR = REPO / "scenarios"


def _one_error_line(err: str, command: str) -> str:
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith(f"bvm {command}: error: "), err
    assert "Traceback" not in err and "%|" not in err, err  # no progress bar before the error
    return lines[0]


@pytest.fixture
def no_sigterm_kill():
    """Until run_experiment installs its own handler, a SIGTERM fails the test instead of killing pytest."""
    def fail(signum, frame):
        raise AssertionError("SIGTERM reached the test: run_experiment does not handle it")

    old = signal.signal(signal.SIGTERM, fail)
    yield
    signal.signal(signal.SIGTERM, old)


# ------------------------------------------------------------------------------ signals
def test_sigterm_saves_everything_and_exits_143(tmp_path):
    # Before: SIGTERM killed the process at once and only config.json was left.
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [sys.executable, "-m", "bvm.cli", "run", "single_speaker", "--modality", "audio", "--duration", "60",
         "--out", str(out)], stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, cwd=REPO,
        env={**os.environ, "MPLBACKEND": "Agg"})
    err = bytearray()
    reader = threading.Thread(target=lambda: [err.extend(c) for c in iter(lambda: proc.stderr.read1(4096), b"")])
    reader.start()
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and proc.poll() is None:
        steps = [int(n) for n in re.findall(rb"\| *(\d+)/600", bytes(err))]
        if steps and max(steps) >= 5:
            break
        time.sleep(0.1)
    assert proc.poll() is None, bytes(err).decode(errors="replace")
    proc.send_signal(signal.SIGTERM)
    proc.wait(timeout=120)
    reader.join()  # the reader has all of stderr once the process closed it
    text = bytes(err).decode(errors="replace")
    assert proc.returncode == 143, text
    assert "interrupted (SIGTERM)" in text and "Traceback" not in text
    m = json.loads((out / "metrics.json").read_text())
    assert m["interrupted"] is True and m["interrupted_by"] == "SIGTERM" and 5 <= m["steps"] < 600
    assert len((out / "diagnostics.csv").read_text().strip().splitlines()) == m["steps"] + 1
    assert BVM.load(out / "map.h5").spec.n_cells == 324_000
    assert (out / "fig12_audio.png").stat().st_size > 0 and (out / "fig11_audio.png").stat().st_size > 0
    assert not [p.name for p in out.iterdir() if p.name.startswith(".")]


def test_a_second_signal_while_saving_corrupts_nothing(tmp_path, monkeypatch, no_sigterm_kill):
    # Before: a second Ctrl-C during saving lost the figures.
    def sigterm_at_step_4(done, total):
        if done == 4:
            os.kill(os.getpid(), signal.SIGTERM)

    write_diagnostics = runner._write_diagnostics

    def interrupted_write(path, diags):
        os.kill(os.getpid(), signal.SIGINT)  # Ctrl-C in the middle of saving
        os.kill(os.getpid(), signal.SIGTERM)
        write_diagnostics(path, diags)

    monkeypatch.setattr(runner, "_write_diagnostics", interrupted_write)
    sigint_before = signal.getsignal(signal.SIGINT)
    res = run_experiment(small_config(modality="vision", egomotion=False), tmp_path / "r", progress=sigterm_at_step_4)
    assert res.interrupted and res.interrupted_by == "SIGTERM" and res.exit_code == 143
    assert len(res.diagnostics) == 4
    names = sorted(p.name for p in res.out_dir.iterdir())
    assert names == ["config.json", "diagnostics.csv", "fig11_vision.png", "fig12_vision.png", "map.h5",
                     "metrics.json", "panorama_vision.png", "snapshots.npz"]
    assert json.loads((res.out_dir / "metrics.json").read_text())["interrupted_by"] == "SIGTERM"
    assert signal.getsignal(signal.SIGINT) is sigint_before  # handlers restored


def test_the_demo_stops_cleanly_and_overwrite_clears_the_previous_demo(tmp_path, no_sigterm_kill):
    from bvm.experiment import run_demo

    def stop_in(run_name, at_step):
        def factory(name, n_steps):
            def progress(done, total):
                if name == run_name and done == at_step:
                    os.kill(os.getpid(), signal.SIGTERM)
            return progress
        return factory

    out = tmp_path / "demo"
    base = small_config(egomotion=False, snapshot_times_s=(0.5, 1.0))
    results = run_demo(out, base=base, progress_factory=stop_in("vision", 3))
    assert list(results) == ["audio", "vision"] and results["vision"].interrupted_by == "SIGTERM"
    assert not results["audio"].interrupted and len(results["vision"].diagnostics) == 3
    table = (out / "comparison.md").read_text()
    assert "| audio |" in table and "| vision |" in table and "| fused |" not in table
    assert set(json.loads((out / "summary.json").read_text())) == {"audio", "vision"}
    assert (out / "fig12_information_gain_span.png").is_file() and not (out / "fused").exists()
    (out / "fused").mkdir()
    (out / "fused" / "fig11_fused.png").write_bytes(b"from an older demo")
    results = run_demo(out, base=base, overwrite=True, progress_factory=stop_in("audio", 2))
    assert list(results) == ["audio"] and results["audio"].exit_code == 143
    assert sorted(p.name for p in out.iterdir()) == ["audio", "comparison.md", "fig11_single_speaker.png",
                                                     "fig12_information_gain_span.png", "summary.json"]


def test_a_signal_inside_a_steps_bookkeeping_still_saves_a_consistent_run(tmp_path, monkeypatch, no_sigterm_kill):
    # Before: a SIGTERM between a step's diagnostics and its ground-truth bookkeeping left one more
    # step than in-view record, and saving failed ("times_s (10,) and in_view (9,) differ in shape").
    in_fov = runner.in_field_of_view
    calls = []

    def sigterm_at_the_fifth_record(*args, **kwargs):
        calls.append(1)
        if len(calls) == 5:
            os.kill(os.getpid(), signal.SIGTERM)  # raised on return, before the record is appended
        return in_fov(*args, **kwargs)

    monkeypatch.setattr(runner, "in_field_of_view", sigterm_at_the_fifth_record)
    res = run_experiment(small_config(modality="audio", egomotion=False), tmp_path / "r", figures=False)
    assert res.interrupted and res.interrupted_by == "SIGTERM"
    m = json.loads((res.out_dir / "metrics.json").read_text())
    assert m["steps"] == len(res.diagnostics) == 5
    assert len((res.out_dir / "diagnostics.csv").read_text().strip().splitlines()) == m["steps"] + 1


def test_rates_exclude_the_kernel_compilation(tmp_path, monkeypatch):
    # Before: a first run reported 0.4 Hz because compilation was counted in the loop's wall time.
    compile_s = 1.5
    calls = []

    def slow_warm_up(config, scenario):
        calls.append(config.modality)
        time.sleep(compile_s)

    monkeypatch.setattr(runner, "warm_up", slow_warm_up)
    t0 = time.perf_counter()
    res = run_experiment(small_config(modality="vision", egomotion=False), tmp_path / "r", figures=False)
    total = time.perf_counter() - t0
    assert calls == ["vision"]
    assert res.metrics["timing"]["wall_s"] <= total - compile_s


def test_a_compilation_says_so_once(monkeypatch, capsys):
    # Before: with a cold cache the first step stalled 72 s with no message.
    from numba import njit

    from bvm import warmup

    monkeypatch.setattr(warmup, "_shown", threading.Event())

    def twice(x):
        return 2 * x

    with warmup.compile_notice():
        twice_jit = njit(cache=False)(twice)
        assert twice_jit(1) == 2  # compiles: the notice
        assert twice_jit(1.5) == 3.0  # compiles again: no second notice
    with warmup.compile_notice():
        assert twice_jit(2) == 4  # compiled already: nothing
    assert capsys.readouterr().err == warmup.NOTICE + "\n"


# ------------------------------------------------------------------------- output folders
def test_overwrite_removes_the_previous_runs_files_only(tmp_path):
    # Before: --overwrite kept the previous modality's figures.
    out = tmp_path / "r"
    out.mkdir()
    for name in ("fig11_audio.png", "fig12_audio.png", "panorama_audio.png", "metrics.json", "run.rrd"):
        (out / name).write_bytes(b"old")
    (out / f".map.h5.{_dead_pid()}.0badc0de.tmp.h5").write_bytes(b"\0" * 100)
    (out / "notes.txt").write_text("mine")
    run_experiment(small_config(modality="vision", egomotion=False), out, overwrite=True, figures=False)
    assert sorted(p.name for p in out.iterdir()) == ["config.json", "diagnostics.csv", "map.h5", "metrics.json",
                                                     "notes.txt", "snapshots.npz"]


def _dead_pid():
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_a_run_that_fails_before_its_results_leaves_no_folder(tmp_path, monkeypatch, capsys):
    # Before: errors left empty output folders.
    def broken_build(*args):
        raise RuntimeError("sensor exploded")

    monkeypatch.setattr(runner, "_build", broken_build)
    out = tmp_path / "a" / "b"
    assert main(["run", "single_speaker", "--out", str(out)]) == 2
    line = _one_error_line(capsys.readouterr().err, "run")
    assert "RuntimeError: sensor exploded (set BVM_TRACEBACK=1 to see where)" in line
    assert not (tmp_path / "a").exists()
    assert main(["run", "no_such_scenario", "--out", str(out)]) == 2
    assert "no shipped scenario 'no_such_scenario'" in capsys.readouterr().err and not (tmp_path / "a").exists()
    monkeypatch.setenv("BVM_TRACEBACK", "1")
    with pytest.raises(RuntimeError, match="sensor exploded"):
        main(["run", "single_speaker", "--out", str(out)])


def _read_only_dir(tmp_path):
    """A folder nothing can be created in: a chmod-ed folder, or /sys for root (chmod binds no root)."""
    if os.geteuid() != 0:
        d = tmp_path / "ro"
        d.mkdir(mode=0o555)
        return d
    try:
        os.mkdir("/sys/bvm-probe")
    except OSError:
        return Path("/sys")
    os.rmdir("/sys/bvm-probe")
    pytest.skip("no read-only place to write to on this machine")


@pytest.mark.parametrize("case", ["under_a_file", "read_only", "is_a_file"])
def test_bad_output_folders_are_one_error_line(tmp_path, capsys, case):
    # Before: tracebacks (NotADirectoryError, PermissionError).
    (tmp_path / "file").write_text("x")
    out, message = {
        "under_a_file": (tmp_path / "file" / "run", r"cannot create results folder .*file is a file, not a folder"),
        "read_only": (_read_only_dir(tmp_path) / "bvm-run", r"cannot create results folder .*bvm-run: "),
        "is_a_file": (tmp_path / "file", r"output path .*file exists and is not a folder"),
    }[case]
    assert main(["run", "single_speaker", "--modality", "audio", "--out", str(out)]) == 2
    assert re.search(message, _one_error_line(capsys.readouterr().err, "run"))


def test_a_corrupt_shipped_calibration_is_one_error_line(tmp_path, monkeypatch, capsys):
    # Before: a traceback from numpy's npz reader.
    from bvm.experiment import models

    data = tmp_path / "data"
    data.mkdir()
    for entry in (REPO / "data").iterdir():
        if entry.name != "calibration":
            (data / entry.name).symlink_to(entry)
    (data / "calibration").mkdir()
    bad = data / "calibration" / "binaural_qu_kemar_3m.npz"
    bad.write_bytes(b"PK\x03\x04 truncated")
    monkeypatch.setenv("BVM_DATA_DIR", str(data))
    models.binaural_model.cache_clear()
    try:
        assert main(["run", "single_speaker", "--modality", "audio", "--out", str(tmp_path / "r")]) == 2
    finally:
        models.binaural_model.cache_clear()
    line = _one_error_line(capsys.readouterr().err, "run")
    assert str(bad) in line
    assert not (tmp_path / "r").exists()


def test_shipped_scenario_names_work_with_bvm_data_dir(tmp_path, monkeypatch):
    # Before: BVM_DATA_DIR set made the shipped scenario names fail (looked beside the data copy).
    data = tmp_path / "elsewhere" / "data"  # a copy of the data, with no scenarios/ beside it
    data.mkdir(parents=True)
    for entry in (REPO / "data").iterdir():
        (data / entry.name).symlink_to(entry)
    monkeypatch.setenv("BVM_DATA_DIR", str(data))
    assert runner.resolve_scenario("single_speaker").name == runner.resolve_scenario(
        str(SCENARIOS_DIR / "single_speaker.toml")).name


# ------------------------------------------------------------------------- first contact
def test_version(capsys):
    # Before: there was no bvm --version.
    from importlib.metadata import version

    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"bvm {version('bvm')}"


def test_run_help_lists_every_shipped_scenario(capsys):
    # Before: bvm run --help did not list single_speaker_turntable.
    assert main(["run", "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    shipped = sorted(p.stem for p in SCENARIOS_DIR.glob("*.toml"))
    assert "single_speaker_turntable" in shipped and all(name in text for name in shipped)


@pytest.mark.parametrize("argv, message", [
    (["--duration", "1e9"], r"argument --duration: must be in \(0, 3600\] simulated seconds, got 1e9"),
    (["--duration", "nan"], r"argument --duration: must be in \(0, 3600\]"),
    (["--duration", "3600", "--rate-hz", "100"], r"is 360,000 steps; the CLI runs at most 36,000"),
    (["--width", "100000"], r"argument --width: must be in \[16, 4096\] pixels"),
])
def test_absurd_run_lengths_are_refused_before_anything_starts(tmp_path, capsys, argv, message):
    # Before: bvm run --duration 1e9 started (ETA 146,883 h).
    assert main(["run", "single_speaker", *argv, "--out", str(tmp_path / "r")]) == 2
    assert re.search(message, _one_error_line(capsys.readouterr().err, "run"))
    assert not (tmp_path / "r").exists()


# ------------------------------------------------------------------------ calibrate-audio
@pytest.mark.parametrize("case", ["folder", "missing_folder", "read_only"])
def test_calibrate_audio_checks_out_before_calibrating(tmp_path, monkeypatch, capsys, case):
    # Before: --out was checked only after the calibration, with a traceback.
    import bvm.audition.calibration as calibration

    monkeypatch.setattr(calibration, "calibrate_default", lambda **kw: pytest.fail("calibrated before checking --out"))
    out, message = {
        "folder": (tmp_path, r"--out .* is a folder; give a file name"),
        "missing_folder": (tmp_path / "no" / "m.npz", r"the folder .*no does not exist"),
        "read_only": (_read_only_dir(tmp_path) / "m.npz", r"cannot write in"),
    }[case]
    assert main(["calibrate-audio", "--out", str(out), "--quick", "--no-progress"]) == 2
    assert re.search(message, _one_error_line(capsys.readouterr().err, "calibrate-audio"))


def test_calibrate_audio_writes_atomically(tmp_path, monkeypatch, capsys):
    # Before: the .npz was written in place; an interrupted write left half a file.
    import bvm.audition.calibration as calibration

    class Model:
        def save(self, path):
            Path(path).write_bytes(b"half a model")
            raise KeyboardInterrupt

    monkeypatch.setattr(calibration, "calibrate_default", lambda **kw: Model())
    target = tmp_path / "m.npz"
    target.write_bytes(b"the previous model")
    assert main(["calibrate-audio", "--out", str(target), "--quick", "--no-progress"]) == 130
    assert target.read_bytes() == b"the previous model" and [p.name for p in tmp_path.iterdir()] == ["m.npz"]
