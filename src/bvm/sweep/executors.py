"""Where a sweep's runs execute: serially in this process, or as Ray tasks.

Both take the same :class:`~bvm.sweep.task.RunTask` list and the same task function and call
``on_outcome`` once per finished task, so the sweep's records and progress bar do not depend on
the executor; both pin each run to ``threads_per_run`` Numba / OpenCV threads, so a run gives
the same numbers on either. A ``KeyboardInterrupt`` (Ctrl-C, or SIGTERM turned into one by the
sweep) stops the executor: the serial one after its current run's loop step, the Ray one by
cancelling every pending task (their ``.partial`` folders are removed by the next start).
"""

from __future__ import annotations

import importlib.util
import os
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass

from bvm.sweep.task import RunOutcome, RunTask, run_task, thread_environment

__all__ = ["EXECUTORS", "LocalExecutor", "RayExecutor", "make_executor", "TaskFunction"]

#: Ray's setting of its workers' niceness increment (``ray._private.ray_constants``).
RAY_WORKER_NICENESS = "RAY_worker_niceness"

#: ``bvm sweep --executor`` choices.
EXECUTORS = ("ray", "local")

TaskFunction = Callable[[RunTask], RunOutcome]
OutcomeCallback = Callable[[RunOutcome], None]


@dataclass(frozen=True)
class LocalExecutor:
    """Runs the tasks one after the other in this process (no Ray: CI, small machines)."""

    def run(self, tasks: Sequence[RunTask], on_outcome: OutcomeCallback, *, task_fn: TaskFunction = run_task) -> None:
        for task in tasks:
            outcome = task_fn(task)
            on_outcome(outcome)
            if outcome.status == "interrupted":
                raise KeyboardInterrupt


@dataclass(frozen=True)
class RayExecutor:
    """Runs each task as a Ray task needing ``threads_per_run`` CPUs.

    ``address``: None starts a local Ray instance for the sweep (all the machine's cores) and
    stops it at the end; a cluster address (``ray://host:10001``, ``auto``) joins that cluster
    and leaves it running. Each worker gets :func:`~bvm.sweep.task.thread_environment` so that
    Numba's pool is the task's size from the worker's start. Every node must have bvm installed
    (and its data): the tasks import it.
    """

    address: str | None = None
    num_cpus: int | None = None

    def run(self, tasks: Sequence[RunTask], on_outcome: OutcomeCallback, *, task_fn: TaskFunction = run_task) -> None:
        if not tasks:
            return
        try:
            import ray
        except ImportError:
            raise RuntimeError("Ray is not installed: pip install 'bvm[ray]', or run with --executor local") from None

        threads = {t.threads for t in tasks}
        started = not ray.is_initialized()
        # A local instance started here with one thread count inherits that environment from this
        # process (its prestarted workers then serve the tasks); otherwise each task asks for it
        # through its runtime_env (Ray then starts workers for it, about a second more each).
        inherit = started and self.address is None and len(threads) == 1
        if started:
            env = thread_environment(next(iter(threads))) if inherit else {}
            if self.address is None:
                # Ray nices its workers by 15; the serial executor runs at the caller's niceness,
                # so do these (``nice bvm sweep ...`` still lowers both).
                env[RAY_WORKER_NICENESS] = "0"
            with _environment(env):
                ray.init(address=self.address, num_cpus=self.num_cpus if self.address is None else None,
                         include_dashboard=False, log_to_driver=False, configure_logging=False)
        try:
            remotes = {n: ray.remote(task_fn).options(
                num_cpus=n, max_retries=0, **({} if inherit else {"runtime_env": {"env_vars": thread_environment(n)}}))
                for n in threads}
            pending = {remotes[t.threads].remote(t): t for t in tasks}
            try:
                while pending:
                    ready, _ = ray.wait(list(pending), num_returns=1)
                    for ref in ready:
                        task = pending.pop(ref)
                        try:
                            outcome = ray.get(ref)
                        except ray.exceptions.RayError as exc:  # the worker died (memory, a signal)
                            outcome = RunOutcome(task.run_id, "failed", float("nan"),
                                                 error=f"{type(exc).__name__}: {exc}".splitlines()[0])
                        on_outcome(outcome)
            except KeyboardInterrupt:
                for ref in pending:
                    ray.cancel(ref, force=True)
                raise
        finally:
            if started:
                ray.shutdown()


@contextmanager
def _environment(values: dict[str, str]) -> Iterator[None]:
    """``os.environ`` with ``values`` set, restored afterwards."""
    saved = {k: os.environ.get(k) for k in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def make_executor(name: str, *, address: str | None = None) -> LocalExecutor | RayExecutor:
    """The executor called ``name`` (:data:`EXECUTORS`); ``address`` only for Ray."""
    if name not in EXECUTORS:
        raise ValueError(f"executor must be one of {EXECUTORS}, got {name!r}")
    if name == "local":
        if address is not None:
            raise ValueError("--address is a Ray cluster address; it does not apply to --executor local")
        return LocalExecutor()
    if importlib.util.find_spec("ray") is None:
        raise ValueError("executor 'ray' needs Ray: pip install 'bvm[ray]', or use --executor local")
    return RayExecutor(address=address)
