"""``run_sweep``: validate a sweep, run what is not finished, record every outcome, summarise.

The sweep folder::

    DIR/
      sweep.json            the sweep as parsed and every run's configuration
      runs/<run_id>/        one finished run, exactly as ``bvm run`` writes it
      runs/<run_id>.failed.json   a failed run: its error, traceback and configuration
      runs.csv              every run's status (done / skipped / failed / interrupted / pending)
      summary.csv, summary.md, paired.csv, curves.csv, fig12_*.png   (bvm.sweep.aggregate)

A rerun with the same sweep skips the finished runs, retries the failed ones and removes the
``.partial`` folders of runs that were stopped. Ctrl-C and SIGTERM stop the sweep; every
finished run stays as it is, and ``runs.csv`` says what is left.
"""

from __future__ import annotations

import csv
import json
import math
import os
import shutil
import signal
import sys
import threading
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from bvm.sweep.executors import LocalExecutor, RayExecutor, TaskFunction
from bvm.sweep.keys import SweepError
from bvm.sweep.spec import SweepRun, SweepSpec
from bvm.sweep.task import FAILED_SUFFIX, PARTIAL_SUFFIX, RunOutcome, RunTask, run_task

__all__ = ["SweepReport", "run_sweep", "validate_runs", "RUNS_DIR"]

RUNS_DIR = "runs"


@dataclass(frozen=True)
class SweepReport:
    """What one invocation did: every run's status (``pending``: not reached), the sweep's wall
    time, whether it was interrupted, and the summary files written (none when interrupted)."""

    out_dir: Path
    status: dict[str, str]
    errors: dict[str, str]
    wall_s: float
    interrupted: bool
    summaries: dict[str, Path]

    def count(self, status: str) -> int:
        return sum(1 for s in self.status.values() if s == status)


def validate_runs(runs: Sequence[SweepRun], *, prepare_models: bool = True, progress: bool = False) -> None:
    """Everything a run needs that can be checked without running it: each scenario loads, and
    (``prepare_models``) each binaural model the runs need is calibrated now (once, cached)
    rather than by every worker."""
    from bvm.experiment import resolve_scenario
    from bvm.experiment.models import run_binaural_model

    scenarios = {}
    for run in runs:
        name = run.config.scenario
        if name not in scenarios:
            try:
                scenarios[name] = resolve_scenario(name)
            except (ValueError, FileNotFoundError) as exc:
                raise SweepError(f"run {run.run_id!r}: scenario {name!r}: {exc}") from None
    models = set()
    for run in runs if prepare_models else ():
        cfg = run.config
        if "audition" not in cfg.modalities:
            continue
        key = (cfg.audition, scenarios[cfg.scenario].sim.ears, cfg.equations)
        if key not in models:
            models.add(key)
            run_binaural_model(cfg.audition, key[1], equations=cfg.equations, progress=progress)


def _normalised(d: dict) -> str:
    return json.dumps(d, sort_keys=True, default=str)


def _check_existing(runs: Sequence[SweepRun], runs_dir: Path) -> None:
    """A finished run folder must hold the configuration the sweep asks for."""
    for run in runs:
        cfg_path = runs_dir / run.run_id / "config.json"
        if not cfg_path.is_file():
            continue
        saved = json.loads(cfg_path.read_text()).get("experiment", {})
        expected = json.loads(_normalised(run.config.to_dict()))
        if json.loads(_normalised(saved)) != expected:
            differ = sorted(k for k in set(saved) | set(expected) if saved.get(k) != expected.get(k))
            raise SweepError(f"run {run.run_id!r} in {runs_dir} was made with another configuration "
                             f"(fields {differ} differ); use another --out, or remove that run's folder")


def _finished(run: SweepRun, runs_dir: Path) -> bool:
    return (runs_dir / run.run_id / "metrics.json").is_file()


@contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    """SIGTERM raises KeyboardInterrupt in the main thread while the sweep runs (as Ctrl-C does)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


class _RunBar:
    """A tqdm bar on stderr counting finished runs (those skipped as already done included)."""

    def __init__(self, total: int, done: int) -> None:
        from tqdm import tqdm

        self._bar = tqdm(total=total, initial=done, desc="sweep", unit="run", file=sys.stderr, dynamic_ncols=True)
        self._failed = 0

    def __call__(self, outcome: RunOutcome) -> None:
        self._failed += outcome.status == "failed"
        self._bar.set_postfix(failed=self._failed, last=outcome.run_id, refresh=False)
        self._bar.update(1)

    def close(self) -> None:
        self._bar.close()


def _write_runs_csv(path: Path, runs: Sequence[SweepRun], status: dict[str, str], errors: dict[str, str],
                    walls: dict[str, float]) -> None:
    tmp = path.with_suffix(".tmp")
    with tmp.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["run_id", "cell", "seed", "status", "wall_s", "error"])
        for r in runs:
            wall = walls.get(r.run_id, math.nan)
            w.writerow([r.run_id, r.cell_id, r.seed, status[r.run_id], "" if math.isnan(wall) else f"{wall:.2f}",
                        errors.get(r.run_id, "")])
    os.replace(tmp, path)


def run_sweep(spec: SweepSpec, out_dir: str | Path, *, executor: LocalExecutor | RayExecutor | None = None,
              progress: bool = True, task_fn: TaskFunction = run_task) -> SweepReport:
    """Run ``spec`` into ``out_dir`` (module docstring) on ``executor`` (default: local Ray).

    All runs are expanded and validated before the first starts (:class:`SweepError` names the
    key, value or run). ``task_fn`` runs one task (the default writes a run folder).
    """
    executor = RayExecutor() if executor is None else executor
    runs = spec.expand()
    validate_runs(runs, progress=progress)
    out = Path(out_dir).resolve()
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"output path {out} exists and is not a folder")
    runs_dir = out / RUNS_DIR
    runs_dir.mkdir(parents=True, exist_ok=True)
    _check_existing(runs, runs_dir)
    for stale in runs_dir.glob(f"*{PARTIAL_SUFFIX}"):
        shutil.rmtree(stale, ignore_errors=True)
    (out / "sweep.json").write_text(json.dumps(
        {"spec": spec.to_dict(), "runs": [{"run_id": r.run_id, "cell": dict(r.cell), "seed": r.seed,
                                           "config": r.config.to_dict()} for r in runs]}, indent=2, default=str))

    status = {r.run_id: ("skipped" if _finished(r, runs_dir) else "pending") for r in runs}
    errors: dict[str, str] = {}
    walls: dict[str, float] = {}
    todo = [r for r in runs if status[r.run_id] == "pending"]
    tasks = [RunTask(run_id=r.run_id, config=r.config.to_dict(), run_dir=str(runs_dir / r.run_id),
                     figures=spec.options.figures, threads=spec.options.threads_per_run) for r in todo]
    for r in todo:  # a retried run's old failure record goes; a new failure writes its own
        (runs_dir / f"{r.run_id}{FAILED_SUFFIX}").unlink(missing_ok=True)
    bar = _RunBar(len(runs), len(runs) - len(todo)) if progress else None

    def on_outcome(outcome: RunOutcome) -> None:
        status[outcome.run_id] = outcome.status
        walls[outcome.run_id] = outcome.wall_s
        if outcome.error:
            errors[outcome.run_id] = outcome.error
            record = runs_dir / f"{outcome.run_id}{FAILED_SUFFIX}"
            if not record.exists():  # the worker died before it could write its own
                record.write_text(json.dumps({"run_id": outcome.run_id, "error": outcome.error}, indent=2))
        if bar is not None:
            bar(outcome)

    interrupted = False
    t0 = time.perf_counter()
    try:
        with _sigterm_as_interrupt():
            executor.run(tasks, on_outcome, task_fn=task_fn)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        wall = time.perf_counter() - t0
        if bar is not None:
            bar.close()
        for r in runs:  # a Ray task may finish its folder after the interrupt stopped listening
            if status[r.run_id] in ("pending", "interrupted") and _finished(r, runs_dir):
                status[r.run_id] = "done"
        _write_runs_csv(out / "runs.csv", runs, status, errors, walls)
    summaries = {}
    if not interrupted:
        from bvm.sweep.aggregate import write_summaries

        failed = {rid: errors.get(rid, "") for rid, s in status.items() if s == "failed"}
        summaries = write_summaries(spec, runs, runs_dir, out, failed=failed)
    return SweepReport(out_dir=out, status=status, errors=errors, wall_s=wall, interrupted=interrupted,
                       summaries=summaries)
