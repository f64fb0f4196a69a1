"""Compiling the Numba kernels ahead of use: ``python -m bvm.warmup`` (run by ``make setup``).

The kernels are compiled on first use and cached on disk by Numba (``cache=True``), so only
the very first use on a machine is slow (about a minute on 2 cores). :func:`compile_kernels`
does that once, up front: the filter's kernels on a tiny grid (every call the README tour
makes) and a three-step closed-loop run on a coarse grid (the sensor models, the vestibular
filter, the gaze policy). :func:`compile_notice` prints a one-line notice as soon as Numba
starts compiling, so that a cold start never looks like a hang.
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np
from numba.core import event as numba_event

__all__ = ["compile_kernels", "compile_notice", "NOTICE"]

#: What a cold start prints (once, on stderr).
NOTICE = "bvm: compiling kernels, about a minute, once (Numba caches them for later runs)"

_shown = threading.Event()


class _FirstCompile(numba_event.Listener):
    """Prints :data:`NOTICE` when Numba starts compiling (a cache miss), once per process."""

    def on_start(self, event: numba_event.Event) -> None:
        if not _shown.is_set():
            _shown.set()
            print(NOTICE, file=sys.stderr, flush=True)

    def on_end(self, event: numba_event.Event) -> None:
        pass


@contextmanager
def compile_notice() -> Iterator[None]:
    """Print :data:`NOTICE` if Numba compiles anything inside (kernels loaded from its cache
    print nothing): Numba's event API reports each compilation as it starts."""
    with numba_event.install_listener("numba:compile", _FirstCompile()):
        yield


def _filter_kernels() -> None:
    """Every map operation of the README tour, on a tiny grid."""
    from bvm.grid import GridSpec
    from bvm.map import BVM

    spec = GridSpec(n_rho=2, theta_range_deg=(-10.0, 10.0), d_theta_deg=10.0,
                    phi_range_deg=(-4.0, 4.0), d_phi_deg=2.0)
    m = BVM(spec)
    L = np.ones((2, *spec.shape), np.float32)
    L[1, 0, 0, 0] = 2.0
    H = np.empty(spec.shape, np.float32)
    m.step(L)
    m.step(L, L, information_gain=True)
    m.step(L, entropy_out=H)
    m.predict(information_gain=True)
    m.predict()
    m.update(L)
    m.entropy_gradient(m.entropy())
    m.information_gain()
    m.entropy_and_information_gain()
    m.rotate(spec.d_theta, spec.d_phi)
    # vision's explaining away of audition (bvm.loop.evidence), whose kernels the loop calls
    from bvm.loop.evidence import AuditoryLedger

    ledger = AuditoryLedger(spec.shape)
    ledger.explain([L])
    cells, p = ledger.take_back([L], m.state)
    m.revise_occupancy(cells, p)


def _loop_kernels() -> None:
    """The sensor models, vestibular filter and gaze policy, via a short closed-loop run."""
    from bvm.experiment.config import ExperimentConfig
    from bvm.experiment.runner import resolve_scenario, warm_up

    cfg = ExperimentConfig()
    warm_up(cfg, resolve_scenario(cfg.scenario))


def compile_kernels() -> float:
    """Compile (or load from the cache) the kernels bvm uses; returns the seconds it took."""
    import bvm.experiment.runner  # noqa: F401 - imports first: they are not compilation

    t0 = time.perf_counter()
    with compile_notice():
        _filter_kernels()
        _loop_kernels()
    return time.perf_counter() - t0


def main() -> int:  # pragma: no cover - exercised by make setup
    seconds = compile_kernels()
    print(f"bvm: kernels ready ({seconds:.0f} s)")
    return 0


if __name__ == "__main__":  # pragma: no cover
    # Through the imported module, not this __main__ copy: one notice flag for the whole process.
    from bvm import warmup

    sys.exit(warmup.main())
