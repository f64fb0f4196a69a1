"""Vision teaches audition in the closed loop: the binaural model adapted to a head it was not calibrated on.

Run: ``python benchmarks/bench_crossmodal.py`` (``BVM_BENCH_QUICK=1``: one seed, 45 s).

The simulated robot hears through FABIAN's measured head-related impulse responses (TU Berlin's
head-and-torso simulator, never calibrated on: data/SOURCES.md), while its binaural model is the
one calibrated on the QU KEMAR head (the shipped model). ``single_speaker``, fused, 90 s per run,
the loop as it runs by default. Three runs per seed, the same seeds for all:

- **control**: the adapter collects the visual labels but never fits (``min_labels`` out of
  reach), so the loop hears through the model as calibrated: the baseline, measured in the
  same run of the benchmark;
- **adapted**: the default :class:`bvm.loop.CrossModalConfig` (first fit after 12 labelled
  blocks, then every 12; the midline and the ITD scale);
- **offset only**: the same, fitting the midline alone (``AdaptationConfig(n_itd_scales=1)``),
  a variant reported beside the default, added after the default's first run.

Scored against the simulator's ground truth (:func:`bvm.experiment.runner.crossmodal_scores`):
the visual labels' error, and the heard azimuth's error (median |heard - true|) and bias
(median of heard - true), for talkers within 30 deg of the front (where the labels come from)
and for all talker directions within 45 deg of what was heard; the control over its whole run,
the adapted run after its first fit. Reference for the fitted midline: FABIAN's HRIRs' GCC-PHAT
ITDs cross zero at -3.1 deg (tests/test_audition_adaptation.py). The map's exploration span,
surface recall and precision (docs/experiments.md) show what the runs' maps did; once the model
changes, the runs hear other directions and their gaze paths part, so these are not paired.

Then the same control and adapted runs with the calibration head's own ears (QU KEMAR): what
adapting costs or buys where the model already fits the head (added after the FABIAN runs).

Nothing was tuned on these runs: the adapter's options were set before the first run of this
benchmark, from the scenario's geometry (the talker's width, the camera's field of view). The full
run takes 20-30 minutes on two cores.
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

import numpy as np

from bvm.audition import AdaptationConfig
from bvm.experiment import ExperimentConfig, run_experiment
from bvm.loop import CrossModalConfig

QUICK = os.environ.get("BVM_BENCH_QUICK", "") not in ("", "0")
SEEDS = (0,) if QUICK else (0, 1, 2)
DURATION_S = 45.0 if QUICK else 90.0
#: The control: labels collected, never fitted.
NEVER = 10**9
MODES = {"control": CrossModalConfig(min_labels=NEVER, max_labels=NEVER), "adapted": CrossModalConfig(),
         "offset only": CrossModalConfig(adaptation=AdaptationConfig(n_itd_scales=1))}


#: The robot's ears: FABIAN (a head the model was not calibrated on), and the calibration head itself
#: (what adapting costs or buys where the model already fits the head; not the offset-only variant).
EARS = {"FABIAN": ("fabian", tuple(MODES)), "QU KEMAR (calibration head)": ("qu_kemar_3m", ("control", "adapted"))}


def _run(ears: str, mode: str, seed: int, root: Path) -> dict:
    cfg = ExperimentConfig(duration_s=DURATION_S, seed=seed, ears_hrtf=ears, audition_head="qu_kemar_3m",
                           crossmodal=MODES[mode], snapshot_times_s=())
    return run_experiment(cfg, root / f"{ears}_{mode}_{seed}".replace(" ", "_"), figures=False).metrics


def _fmt(x: float | None, spec: str = ".2f") -> str:
    return "-" if x is None else format(x, spec)


def main() -> None:
    t0 = time.perf_counter()
    for head, (ears, modes) in EARS.items():
        _table(head, ears, modes)
    print(f"({(time.perf_counter() - t0) / 60:.1f} min)")


def _table(head: str, ears: str, modes: tuple[str, ...]) -> None:
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for seed in SEEDS:
            for mode in modes:
                m = _run(ears, mode, seed, Path(tmp))
                a = m["audition_adaptation"]
                heard = a["heard_before_first_fit"] if mode == "control" else a["heard_after_first_fit"]
                fit = a["fits"][-1] if a["fits"] else None
                rows.append((seed, mode, a, heard, fit, m["exploration_span_final"],
                             m["occupancy_scores"]["surface_recall"], m["occupancy_scores"]["precision"]))
    print(f"\n{head} ears, QU KEMAR model, single_speaker fused, {DURATION_S:g} s x {len(SEEDS)} seeds")
    print("| seed | run | labelled | label error median / bias (deg) | fits | last midline (deg) / ITD scale "
          "| front: heard error / bias (n) | all: heard error / bias (n) | map: span / surface recall / precision |")
    print("|---|---|---|---|---|---|---|---|---|")
    for seed, mode, a, heard, fit, span, recall, precision in rows:
        f, al, le = heard["front"], heard["all"], a["label_error"]
        print(f"| {seed} | {mode} | {a['n_labelled']} | {_fmt(le['median_abs_deg'])} / {_fmt(le['bias_deg'])} "
              f"| {len(a['fits'])} | {_fmt(fit['offset_deg'] if fit else None)} / "
              f"{_fmt(fit['itd_scale'] if fit else None, '.3f')} "
              f"| {_fmt(f['median_abs_deg'])} / {_fmt(f['bias_deg'], '+.2f')} ({f['n']}) "
              f"| {_fmt(al['median_abs_deg'])} / {_fmt(al['bias_deg'], '+.2f')} ({al['n']}) "
              f"| {span:.3f} / {recall:.3f} / {precision:.3f} |")
    means = {}
    for mode in modes:
        for part in ("front", "all"):
            v = [r[3][part]["median_abs_deg"] for r in rows if r[1] == mode and r[3][part]["n"]]
            b = [r[3][part]["bias_deg"] for r in rows if r[1] == mode and r[3][part]["n"]]
            means[mode, part] = float(np.mean(v)) if v else float("nan")
            print(f"{mode}, {part}: mean over seeds of the heard error {means[mode, part]:.2f} deg, "
                  f"of the bias {np.mean(b) if b else float('nan'):+.2f} deg")
    for mode in modes[1:]:
        print(f"ratio {mode} / control, heard error: front {means[mode, 'front'] / means['control', 'front']:.2f}, "
              f"all {means[mode, 'all'] / means['control', 'all']:.2f}")
    fits = [f for r in rows if r[1] != "control" for f in r[2]["fits"]]
    if fits:
        print(f"fit wall time: median {np.median([f['fit_s'] for f in fits]):.2f} s, "
              f"max {max(f['fit_s'] for f in fits):.2f} s over {len(fits)} fits")


if __name__ == "__main__":
    main()
