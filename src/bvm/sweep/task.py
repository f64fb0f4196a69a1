"""One run of a sweep, as an executor hands it to a worker: pin the threads, run, record.

A run writes into ``<run_dir>.partial`` and renames it to ``run_dir`` once complete, so that a
run folder exists only for a finished run: a killed worker, a Ctrl-C or a power cut leaves at
most a ``.partial`` folder, which the next start removes. A run that raises is recorded in
``<run_dir>.failed.json`` (the error, its traceback and the configuration) and the sweep goes
on. Everything crossing the process boundary is plain data (:class:`RunTask`, :class:`RunOutcome`).
"""

from __future__ import annotations

import json
import os
import shutil
import time
import traceback
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

__all__ = ["RunTask", "RunOutcome", "run_task", "pin_threads", "thread_environment", "PARTIAL_SUFFIX",
           "FAILED_SUFFIX", "STATUSES"]

PARTIAL_SUFFIX = ".partial"
FAILED_SUFFIX = ".failed.json"
#: ``done``: the run folder is complete; ``failed``: it raised (recorded); ``interrupted``: it
#: was stopped (Ctrl-C / SIGTERM) and left nothing; ``skipped``: done by an earlier invocation.
STATUSES = ("done", "failed", "interrupted", "skipped")


@dataclass(frozen=True)
class RunTask:
    """What a worker needs for one run: its id, its configuration (``ExperimentConfig.to_dict()``),
    its folder (absolute), whether to write figures and how many threads to use."""

    run_id: str
    config: dict[str, Any]
    run_dir: str
    figures: bool
    threads: int


@dataclass(frozen=True)
class RunOutcome:
    """How a run ended (:data:`STATUSES`); ``wall_s`` of the whole task; the error's type and
    message when it failed."""

    run_id: str
    status: str
    wall_s: float
    error: str | None = None

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def thread_environment(threads: int) -> dict[str, str]:
    """Environment variables that cap a worker process's thread pools at ``threads``; they must
    be set before the process starts Numba's threading layer (Ray's ``runtime_env``)."""
    n = str(int(threads))
    return {"NUMBA_NUM_THREADS": n, "OMP_NUM_THREADS": n, "OPENBLAS_NUM_THREADS": n, "MKL_NUM_THREADS": n}


def pin_threads(threads: int) -> int:
    """Use ``threads`` Numba and OpenCV threads in this process from now on (Numba cannot exceed
    the pool it started with, ``NUMBA_NUM_THREADS``); returns the Numba count in force."""
    import cv2
    import numba

    n = max(1, min(int(threads), int(numba.config.NUMBA_NUM_THREADS)))
    numba.set_num_threads(n)
    cv2.setNumThreads(int(threads))
    return n


def run_task(task: RunTask) -> RunOutcome:
    """Run ``task`` (module docstring). Exceptions become a ``failed`` outcome; Ctrl-C stops the
    run and re-raises after cleaning up, so the executor can stop the sweep."""
    from bvm.experiment import ExperimentConfig, run_experiment

    t0 = time.perf_counter()
    final = Path(task.run_dir)
    partial = final.with_name(final.name + PARTIAL_SUFFIX)
    failed = final.with_name(final.name + FAILED_SUFFIX)
    shutil.rmtree(partial, ignore_errors=True)
    try:
        pin_threads(task.threads)
        config = ExperimentConfig.from_dict(task.config)
        result = run_experiment(config, partial, figures=task.figures)
        if result.interrupted:
            shutil.rmtree(partial, ignore_errors=True)
            return RunOutcome(task.run_id, "interrupted", time.perf_counter() - t0)
        os.replace(partial, final)
    except Exception as exc:  # noqa: BLE001 - any failure of one run is recorded, the sweep goes on
        shutil.rmtree(partial, ignore_errors=True)
        message = f"{type(exc).__name__}: {exc}"
        record = {"run_id": task.run_id, "error": message, "traceback": traceback.format_exc(),
                  "config": task.config}
        tmp = failed.with_name(failed.name + f".{os.getpid()}.tmp")
        tmp.write_text(json.dumps(record, indent=2, default=str))
        os.replace(tmp, failed)
        return RunOutcome(task.run_id, "failed", time.perf_counter() - t0, error=message)
    except KeyboardInterrupt:
        shutil.rmtree(partial, ignore_errors=True)
        raise
    failed.unlink(missing_ok=True)
    return RunOutcome(task.run_id, "done", time.perf_counter() - t0)
