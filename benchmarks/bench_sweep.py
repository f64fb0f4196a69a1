"""Benchmark of ``bvm sweep``: 8 short closed-loop runs on Ray against the same runs serially,
timed back to back in this process; then the paper's claims as intervals over 10 seeds.

Run: ``python benchmarks/bench_sweep.py`` (``BVM_BENCH_QUICK=1``: shorter runs, no paper sweep).

Part 1 (target: Ray <= 0.6 x the serial time on this 2-core machine). Eight runs of the
single-speaker scenario (vision-only and fused x 4 seeds, 15 s on the paper grid, 320 x 240
images, no figures; about 15 s of one core each) three ways, each into a fresh folder:

- ``serial, 1 thread``: ``--executor local`` with one Numba / OpenCV thread per run (what
  each Ray task gets);
- ``serial, 2 threads``: ``--executor local`` with both cores' threads for each run (the
  strongest serial baseline: Numba's parallel kernels and OpenCV use the second core);
- ``ray``: a local Ray instance started and stopped by the sweep, one task per run on
  each core, one thread each; its time includes Ray's start, its workers' start and import
  of bvm (Numba's cached kernels), and its shutdown.

The ratio is against the faster serial baseline; the machine's 1-minute load average before
and after each is printed (the cores are shared). The Ray runs' metrics are compared with the
serial 1-thread runs' bit for bit (wall-clock timings excepted).

Part 2: ``sweeps/paper_comparison.toml`` (60 runs, about an hour on two cores the first time)
into ``results/paper_comparison`` (``$BVM_PAPER_SWEEP_DIR``), resumed: runs finished earlier
are not run again. Printed: the paper's claims (audio fixates the speaker first, vision later,
fusion has the highest information gain and span) as means and 95 % intervals over the seeds,
and the paired differences on the same seeds, for bvm's and the printed equations.
"""

from __future__ import annotations

import json
import os
import tempfile
import time
from pathlib import Path

from bvm.sweep import LocalExecutor, RayExecutor, load_sweep, parse_sweep, run_sweep
from bvm.sweep.aggregate import CellRuns, collect
from bvm.sweep.stats import paired_difference, summarise

QUICK = os.environ.get("BVM_BENCH_QUICK", "") not in ("", "0")
ROOT = Path(__file__).resolve().parents[1]
DURATION_S = 4.0 if QUICK else 15.0
#: The paper's grid; QUICK: a coarse one.
GRID_KEYS = {"grid.n_rho": 6, "grid.d_theta_deg": 4.0, "grid.d_phi_deg": 6.0} if QUICK else {}
TARGET_RATIO = 0.6
N_CORES = 2
SHORT_RUNS = {
    "name": "bench_sweep",
    "base": {"scenario": "single_speaker", "duration_s": DURATION_S, "snapshot_times_s": [1.5], **GRID_KEYS},
    "grid": {"modality": ["vision", "fused"], "seed": 4},
    "options": {"figures": False, "bootstrap_resamples": 999},
}
PAPER_SWEEP = ROOT / "sweeps" / "paper_comparison.toml"
PAPER_DIR = Path(os.environ.get("BVM_PAPER_SWEEP_DIR", ROOT / "results" / "paper_comparison"))


def _load() -> float:
    return os.getloadavg()[0]


def _scores(out: Path) -> dict[str, dict]:
    res = {}
    for d in sorted((out / "runs").iterdir()):
        if d.is_dir():
            m = json.loads((d / "metrics.json").read_text())
            m.pop("timing")
            res[d.name] = m
    return res


def timing_table() -> None:
    rows = []
    outs = {}
    with tempfile.TemporaryDirectory(prefix="bench_sweep_") as tmp:
        for name, executor, threads in (("serial, 1 thread", LocalExecutor(), 1),
                                        ("ray (2 tasks x 1 thread)", RayExecutor(num_cpus=N_CORES), 1),
                                        ("serial, 2 threads", LocalExecutor(), N_CORES)):
            spec = parse_sweep({**SHORT_RUNS, "options": {**SHORT_RUNS["options"], "threads_per_run": threads}})
            out = Path(tmp) / name.split()[0] / str(threads)
            load0 = _load()
            t0 = time.perf_counter()
            report = run_sweep(spec, out, executor=executor, progress=False)
            wall = time.perf_counter() - t0
            if report.count("done") != 8:
                raise RuntimeError(f"{name}: {report.errors}")
            rows.append((name, wall, load0, _load()))
            outs[name] = _scores(out)
        same = outs["ray (2 tasks x 1 thread)"] == outs["serial, 1 thread"]
        same2 = outs["serial, 2 threads"] == outs["serial, 1 thread"]
    best_serial = min(w for n, w, *_ in rows if n.startswith("serial"))
    ray_wall = next(w for n, w, *_ in rows if n.startswith("ray"))
    grid = "a coarse grid" if QUICK else "the paper grid"
    print(f"8 runs (vision, fused x 4 seeds), {DURATION_S:g} s each, {grid}, 320 x 240 images; {os.cpu_count()} cores")
    print(f"{'executor':<28} {'wall s':>8} {'runs/min':>9} {'vs best serial':>15} {'load before':>12} {'after':>6}")
    for name, wall, l0, l1 in rows:
        print(f"{name:<28} {wall:8.1f} {8 * 60 / wall:9.2f} {wall / best_serial:15.2f} {l0:12.2f} {l1:6.2f}")
    ratio = ray_wall / best_serial
    print(f"ray / best serial = {ratio:.2f} (target <= {TARGET_RATIO}: {'met' if ratio <= TARGET_RATIO else 'NOT met'})")
    print(f"metrics bit-identical, ray vs serial 1 thread: {same}; serial 2 threads vs 1 thread: {same2}")


def _cell(cells: tuple[CellRuns, ...], **keys: str) -> CellRuns:
    return next(c for c in cells if all(dict(c.cell).get(k) == v for k, v in keys.items()))


def _iv(s) -> str:
    if s.n == 0:
        return f"none of {s.n_missing}"
    text = f"{s.mean:.4g} [{s.ci_low:.4g}, {s.ci_high:.4g}]" if s.n > 1 else f"{s.mean:.4g} (n=1)"
    return text + (f" ({s.n_missing} none)" if s.n_missing else "")


def _never_as(values: list, bound: float) -> list:
    """A first-fixation time that never happened, as the run's end: a lower bound of the time."""
    return [bound if v is None else v for v in values]


def paper_claims() -> None:
    spec = load_sweep(PAPER_SWEEP)
    print(f"\n{PAPER_SWEEP.relative_to(ROOT)} into {PAPER_DIR} (finished runs are kept; load {_load():.2f})")
    t0 = time.perf_counter()
    report = run_sweep(spec, PAPER_DIR, executor=RayExecutor(), progress=True)
    print(f"{report.count('done')} runs now, {report.count('skipped')} from before, {report.count('failed')} failed, "
          f"{time.perf_counter() - t0:.0f} s")
    cells = collect(spec.expand(), PAPER_DIR / "runs")
    kw = spec.options.interval
    metrics = (("first fixation of the speaker, s", "time_to_first_fixation_s.speech"),
               ("information gain, nats/step", "information_gain_mean_nats"),
               ("exploration span (final)", "exploration_span_final"),
               ("retained span (final)", "retained_span_final"))
    for eq in ("bvm", "printed"):
        print(f"\nequations = {eq}: mean [95 % interval] over seeds")
        print(f"{'metric':<36}" + "".join(f"{m:>30}" for m in ("audio", "vision", "fused")))
        for label, key in metrics:
            vals = [summarise(_cell(cells, modality=m, equations=eq).values(key), **kw) for m in ("audio", "vision", "fused")]
            print(f"{label:<36}" + "".join(f"{_iv(v):>30}" for v in vals))
        print("paired differences on the same seeds (claim holds where the interval excludes 0 on the right side):")
        for label, key, a, b in (("vision - audio first fixation, s", "time_to_first_fixation_s.speech", "audio", "vision"),
                                 ("fused - audio information gain", "information_gain_mean_nats", "audio", "fused"),
                                 ("fused - vision information gain", "information_gain_mean_nats", "vision", "fused"),
                                 ("fused - audio span", "exploration_span_final", "audio", "fused"),
                                 ("fused - vision span", "exploration_span_final", "vision", "fused")):
            ca, cb = _cell(cells, modality=a, equations=eq), _cell(cells, modality=b, equations=eq)
            seeds = [s for s in ca.seeds if s in cb.seeds]
            va, vb = [ca.by_seed(key)[s] for s in seeds], [cb.by_seed(key)[s] for s in seeds]
            d = paired_difference(va, vb, **kw)
            print(f"  {label:<34} {_iv(d)}  n={d.n}")
            if key.startswith("time") and (None in va or None in vb):
                end = _cell(cells, modality=b, equations=eq).metrics[0]["simulated_s"]
                low = paired_difference(_never_as(va, end), _never_as(vb, end), **kw)
                print(f"  {'  never fixated = the run end':<34} {_iv(low)}  n={low.n} (a lower bound; never: "
                      f"{a} {va.count(None)}, {b} {vb.count(None)} of {len(seeds)})")
    print(f"\nfull tables: {PAPER_DIR / 'summary.md'}")


def main() -> None:
    timing_table()
    if QUICK:
        print("\n(BVM_BENCH_QUICK: the 60-run paper comparison is skipped)")
        return
    paper_claims()


if __name__ == "__main__":
    main()
