"""Benchmark of the perception loop's own overhead on the paper grid (target <= 10 ms per step).

Run: ``python benchmarks/bench_loop.py`` (``BVM_BENCH_QUICK=1`` for a short run).

The loop runs on the paper grid (10 x 360 x 90) with a fake clock, a head that moves at
once, and sources that hand over ready-made likelihoods (a 60 x 46 deg stereo field of view
and one auditory column per step, plus an auditory direction of interest), so the sensor
front ends cost nothing and what is timed is the loop itself: polling and buffering,
predict + update with the entropy (eq. 12) and the information gain (one fused pass), the
exploration span, the entropy's gradient (eq. 13), the gaze policy and arbitration.

Printed: the median milliseconds per stage and per step (overhead = everything but the
front ends), the rate in steps per second, each with warm caches and with the caches
flushed between steps ("cold", as in the closed loop, where rendering and stereo matching
run between map steps), and baselines measured in the same run:

- ``bare core``: the same computations called directly (``BVM.step`` with the entropy and
  gain, ``entropy_gradient``, ``choose_gaze``) without the loop, so ``loop / bare`` is the
  loop's bookkeeping cost;
- ``metrics as 2nd pass``: the same, with the entropy and the information gain from a
  second pass over both states (``BVM.entropy_and_information_gain``), i.e. what
  computing them inside the filter's pass saves;
- ``numpy reference``: those computations on the NumPy reference paths of ``bvm.filter``
  (``backend="numpy"``), i.e. the speed-up of the Numba kernels the loop uses;
- ``state copy``: one ``np.copyto`` of the filter state (112 B per cell moved), a memory
  floor that scales with the machine's load the same way, so ``overhead / copy`` can be
  compared across runs on a busy shared machine;
- ``explain_away="off"``: the loop without vision's explaining away of audition
  (:mod:`bvm.loop.evidence`), so the difference is what the ledger costs per step; and the
  ledger alone (``explain`` + ``take_back``) with an auditory likelihood informative in every
  cell, as the binaural model's is (the scripted one raises a single column).
"""

from __future__ import annotations

import math
import os
import statistics
import time

import numpy as np

from bvm import filter as bof
from bvm.exploration import RETAINED_MARGIN, ExplorationConfig, ExplorationSpan, choose_gaze
from bvm.grid import GridSpec
from bvm.loop import (
    STAGES,
    AuditoryInterest,
    FakeClock,
    HeadPose,
    LikelihoodFrame,
    LoopConfig,
    PerceptionLoop,
    ReplaySource,
)
from bvm.loop.evidence import AuditoryLedger
from bvm.map import BVM

QUICK = os.environ.get("BVM_BENCH_QUICK", "") not in ("", "0")
N_STEPS = 15 if QUICK else 60
N_WARMUP = 3
NUMPY_REPEATS = 2 if QUICK else 5
RATE_HZ = 10.0
TARGET_MS = 10.0
FOV_DEG = (60.0, 46.0)      # stereo field of view, azimuth x elevation
SEED = 20130201


# Cache flush between steps, standing in for the rendering and stereo matching that run
# between map steps in the closed loop (the paper grid's three states, 54 MB, fit in this
# machine's large L3 cache when nothing else runs).
FLUSH_BYTES = 512 * 2**20


class _FlushingClock(FakeClock):
    """A fake clock whose ``sleep`` (between steps, untimed) streams through a large buffer."""

    def __init__(self) -> None:
        super().__init__()
        self._junk = np.ones(FLUSH_BYTES // 4, dtype=np.float32)

    def sleep(self, seconds: float) -> None:
        self._junk += 1.0
        super().sleep(seconds)


class _Head:
    def __init__(self) -> None:
        self._pose = HeadPose(0.0, 0.0)

    def pose(self) -> HeadPose:
        return self._pose

    def command(self, pan: float, tilt: float) -> None:
        self._pose = HeadPose(pan, tilt)


def _vision_likelihood(spec: GridSpec, rng: np.random.Generator, pan: float) -> np.ndarray:
    """Free space up to a random depth, occupied there, unknown behind, inside the field of view."""
    L = np.ones((2, *spec.shape), dtype=np.float32)
    th = np.degrees(spec.theta_centers) - math.degrees(pan)
    ph = np.degrees(spec.phi_centers)
    cols_t = np.nonzero(np.abs((th + 180) % 360 - 180) <= FOV_DEG[0] / 2)[0]
    cols_p = np.nonzero(np.abs(ph) <= FOV_DEG[1] / 2)[0]
    depth = rng.integers(0, spec.n_rho, size=(cols_t.size, cols_p.size))
    for a, j in enumerate(cols_t):
        for b, k in enumerate(cols_p):
            d = depth[a, b]
            L[1, :d, j, k] = 0.3
            L[0, d, j, k] = 0.3
    return L


def _schedules(spec: GridSpec, n: int, rng: np.random.Generator):
    vis, aud = [], []
    for s in range(n):
        t = s / RATE_HZ - 0.01
        vis.append((t + 0.005, LikelihoodFrame(t=t, likelihood=_vision_likelihood(spec, rng, pan=0.3 * s))))
        La = np.ones((2, *spec.shape), dtype=np.float32)
        j = int(rng.integers(0, spec.n_theta))
        La[0, :, j, spec.n_phi // 2] = 0.7
        interest = AuditoryInterest(theta=float(spec.theta_centers[j]), phi=0.0, probability=0.9, t=t)
        aud.append((t + 0.005, LikelihoodFrame(t=t, likelihood=La, interest=interest)))
    return vis, aud


def _bench_loop(spec: GridSpec, *, cold: bool = False, explain_away: str = "vision") -> dict[str, float]:
    rng = np.random.default_rng(SEED)
    clock = _FlushingClock() if cold else FakeClock()
    vis, aud = _schedules(spec, N_WARMUP + N_STEPS, rng)
    loop = PerceptionLoop(
        spec, config=LoopConfig(rate_hz=RATE_HZ, egomotion=False, explain_away=explain_away), map=BVM(spec),
        vision=ReplaySource(vis, clock=clock), audition=ReplaySource(aud, clock=clock),
        head=_Head(), clock=clock, exploration=ExplorationConfig(),
    )
    for n in (N_WARMUP, N_STEPS):
        res = loop.run(n)
        if res.interrupted:  # a part-run's medians would enter the table as if whole
            raise SystemExit("the loop benchmark was interrupted: no table")
    out = {s: statistics.median(getattr(d.timings, s) for d in res.diagnostics) for s in STAGES}
    out["overhead"] = statistics.median(d.timings.overhead_s for d in res.diagnostics)
    out["total"] = statistics.median(d.timings.total_s for d in res.diagnostics)
    return out


def _bench_direct(spec: GridSpec, variant: str, repeats: int) -> float:
    """Median seconds of step + entropy + information gain + spans + gradient + policy, called directly.

    ``variant``: ``"fused"`` (entropy and gain from the filter's own pass, as the loop does),
    ``"separate"`` (a second pass over both states, ``BVM.entropy_and_information_gain``),
    or ``"numpy"`` (the NumPy reference paths).
    """
    rng = np.random.default_rng(SEED)
    cfg = ExplorationConfig()
    liks = [_vision_likelihood(spec, rng, 0.0), np.ones((2, *spec.shape), np.float32)]
    bvm = BVM(spec)
    span = ExplorationSpan(spec, config=cfg)
    state = np.array(bvm.state)
    H = np.empty(spec.shape, dtype=np.float32)
    times = []
    for r in range(repeats + 1):
        t0 = time.perf_counter()
        if variant == "fused":
            bvm.step(*liks, information_gain=True, entropy_out=H)
        elif variant == "separate":
            bvm.step(*liks)
            bvm.entropy_and_information_gain(out=H)
        else:
            new = bof.step(state, spec, *liks, config=bvm.config, backend="numpy")
            H, _gain, _n = bof.entropy_and_information_gain(new, state, backend="numpy")
            state = new
        span.observe(*liks)
        if variant == "numpy":  # the retained span (bvm.exploration.retained_columns) in NumPy
            kept = (np.abs(bof.occupancy(state).astype(np.float64) - 0.5) > RETAINED_MARGIN).any(axis=0)
            float(span.weights[kept].sum())
        else:
            span.retained(bvm.state)
        grad = bof.entropy_gradient(H, spec)
        choose_gaze(grad, spec, heading=(0.0, 0.0), config=cfg)
        if r:  # the first call warms up
            times.append(time.perf_counter() - t0)
    return statistics.median(times)


def _bench_ledger(spec: GridSpec, repeats: int) -> float:
    """Median seconds of the ledger's work per step: one auditory likelihood informative in every
    cell through ``explain``, one vision frame through ``take_back``."""
    rng = np.random.default_rng(SEED)
    aud = np.ones((2, *spec.shape), dtype=np.float32)
    aud[1] = rng.uniform(0.5, 3.0, size=spec.shape)
    vis = _vision_likelihood(spec, rng, 0.0)
    bvm = BVM(spec)
    ledger = AuditoryLedger(spec.shape)
    times = []
    for r in range(repeats + 1):
        t0 = time.perf_counter()
        ledger.explain([aud])
        ledger.take_back([vis], bvm.state)
        if r:
            times.append(time.perf_counter() - t0)
    return statistics.median(times)


def _bench_copy(spec: GridSpec, repeats: int) -> float:
    src = np.array(BVM(spec).state)
    dst = np.empty_like(src)
    times = []
    for r in range(repeats + 1):
        t0 = time.perf_counter()
        np.copyto(dst, src)
        if r:
            times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    spec = GridSpec()
    print(f"bench_loop: paper grid {spec.shape} = {spec.n_cells:,} cells, {N_STEPS} steps"
          f"{' (quick)' if QUICK else ''}; median ms")
    loop = _bench_loop(spec)
    cold = _bench_loop(spec, cold=True)
    bare = _bench_direct(spec, "fused", N_STEPS)
    separate = _bench_direct(spec, "separate", N_STEPS)
    ref = _bench_direct(spec, "numpy", NUMPY_REPEATS)
    copy = _bench_copy(spec, N_STEPS)
    no_ledger = _bench_loop(spec, explain_away="off")
    ledger = _bench_ledger(spec, N_STEPS)
    print(f"{'stage':<18}{'warm':>9}{'cold':>9}")
    for s in STAGES:
        note = "  (sensor front end, excluded)" if s in ("vision", "audition") else ""
        print(f"{s:<18}{1e3 * loop[s]:9.3f}{1e3 * cold[s]:9.3f}{note}")
    print("-" * 36)
    for name, key in (("loop overhead", "overhead"), ("loop total", "total")):
        print(f"{name:<18}{1e3 * loop[key]:9.3f}{1e3 * cold[key]:9.3f}")
    for label, res in (("warm", loop), ("cold", cold)):
        ms = 1e3 * res["overhead"]
        print(f"{label}: overhead {ms:.2f} ms, target <= {TARGET_MS:g} ms: {'met' if ms <= TARGET_MS else 'NOT met'}"
              f" -> {1.0 / res['total']:.0f} steps/s possible")
    print(f"(cold: {FLUSH_BYTES >> 20} MiB streamed between steps, as rendering and matching do in the closed loop)")
    print()
    print(f"{'variant':<34}{'ms/step':>9}{'steps/s':>9}{'ratio':>9}")
    rows = (("loop (overhead, warm)", loop["overhead"]), ("bare core, Numba (baseline)", bare),
            ("bare core, metrics as 2nd pass", separate), ("numpy reference paths", ref),
            ("state copy (memory floor)", copy), ("loop, explain_away='off'", no_ledger["overhead"]),
            ("ledger alone, dense audio", ledger))
    for name, sec in rows:
        print(f"{name:<34}{1e3 * sec:9.2f}{1.0 / sec:9.1f}{sec / bare:9.2f}")
    print("ratio = time / bare-core time measured in this run; "
          f"loop overhead = {loop['overhead'] / copy:.1f} x one state copy")


if __name__ == "__main__":
    main()
