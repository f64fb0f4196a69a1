"""The map against ground truth: memory, precision, audition (issue 11), bvm against the printed equations.

Run: ``python benchmarks/bench_memory.py`` (``BVM_BENCH_QUICK=1``: one seed, 12 s, a coarser grid).

First, the unit-level probes of :mod:`bvm.experiment.probes` over the filter's free choices
(velocity prior ``p_still``, prediction, ``eps``): how much of a static object seen for 2 s is
left after 10 and 30 s out of view, and how soon a blob moving a cell per step is found. Then:

The closed loop on ``single_speaker`` (audio-only, vision-only, fused), scored against the
simulator's ground truth (definitions in docs/experiments.md), with the models as bvm runs them
(``ExperimentConfig(equations="bvm")``) and, as the baseline measured in the same run, the
paper's equations as printed (``equations="printed"``: uniform velocity prior and marginal
prediction, Fig. 6's broad density, one ``sigma_min`` at every distance, the occlusion model's
fixed prior). Printed per modality and equation set: the mean over the seeds (and the range) of
the scores the issue sets targets for, and the loop rate after sensing; the targets are listed
under the table. The full run (10 seeds x 3 modalities x 2 equation sets x 30 s, paper grid) takes
about an hour on two cores.
"""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bvm.experiment import ExperimentConfig, run_experiment
from bvm.experiment.probes import PROBE_RATE_HZ, moving_blob_tracking, static_object_persistence
from bvm.filter import P_STILL_UNIFORM, FilterConfig
from bvm.grid import GridSpec

QUICK = os.environ.get("BVM_BENCH_QUICK", "") not in ("", "0")
SEEDS = (0,) if QUICK else tuple(range(10))
DURATION_S = 12.0 if QUICK else 30.0
GRID = GridSpec(n_rho=10, d_theta_deg=3.0, d_phi_deg=4.0) if QUICK else GridSpec()
EQUATIONS = ("bvm", "printed")
MODALITIES = ("audio", "vision", "fused")


@dataclass(frozen=True)
class Score:
    """One scalar pulled out of ``metrics.json``, with its table label and the issue's target."""

    label: str
    path: tuple[str, ...]
    modalities: tuple[str, ...]
    target: str

    def get(self, metrics: dict) -> float:
        v: object = metrics
        for key in self.path:
            v = v[key]  # type: ignore[index]
        return float("nan") if v is None else float(v)  # type: ignore[arg-type]


SCORES = (
    Score("precision", ("occupancy_scores", "precision"), ("vision", "fused"), "fused >= 0.8"),
    Score("surface recall (1 cell)", ("occupancy_scores", "surface_recall"), ("vision", "fused"), "fused >= 0.8"),
    Score("free-space accuracy", ("occupancy_scores", "free_accuracy"), ("vision", "fused"), "fused >= 0.9"),
    Score("recall, unseen > 6 s", ("surface_recall_by_time_since_in_view", ">6s", "recall"), ("vision", "fused"),
          "vision >= 0.7"),
    Score("retained span", ("retained_span_final",), MODALITIES, "-"),
    Score("cells > 0.6 near a source", ("auditory_scores", "share_near_sources"), ("audio",), "audio >= 0.9"),
    Score("stray cells > 0.55", ("auditory_scores", "stray_raised_share"), ("audio",), "audio <= 0.02"),
    Score("burst direction, max P", ("auditory_scores", "marked_source_max"), ("audio", "fused"),
          "audio > 0.8 at the end"),
    Score("first fixation of the speaker (s)", ("time_to_first_fixation_s", "speech"), MODALITIES,
          "audio first, vision later"),
    Score("information gain (nats/step)", ("information_gain_mean_nats",), MODALITIES, "fused highest"),
    Score("exploration span", ("exploration_span_final",), MODALITIES, "fused highest"),
    Score("rate after sensing (Hz)", ("timing", "rate_after_sensing_hz"), MODALITIES, "-"),
)


def _fmt(values: list[float]) -> str:
    v = np.array(values, dtype=float)
    if np.all(np.isnan(v)):
        return "n/a"
    mean = np.nanmean(v)
    if v.size == 1:
        return f"{mean:.3f}"
    missing = int(np.isnan(v).sum())
    note = f", {missing} none" if missing else ""
    return f"{mean:.3f} ({np.nanmin(v):.3f}-{np.nanmax(v):.3f}{note})"


P_STILL_VALUES = (P_STILL_UNIFORM, 0.9, 0.95, 0.99, 0.999)
EPS_VALUES = (1e-3, 5e-4)


def probe_table() -> None:
    """Persistence and motion detection over the filter's free choices (the default row marked)."""
    print("\n| p_still | prediction | eps | static, 10 s unseen | static, 30 s unseen "
          "| blob found (P(+theta) > 0.8) | blob P(+theta) at 3 s |\n|---|---|---|---|---|---|---|")
    default = FilterConfig()
    for pred in ("marginal", "joint"):
        for p in P_STILL_VALUES:
            for eps in EPS_VALUES:
                cfg = FilterConfig(p_still=p, prediction=pred, eps=eps)
                a = static_object_persistence(cfg, seconds_unseen=10.0)
                b = static_object_persistence(cfg, seconds_unseen=30.0)
                p_move, _ = moving_blob_tracking(cfg, n_steps=int(3 * PROBE_RATE_HZ))
                found = f"{(int(np.argmax(p_move > 0.8)) + 1) / PROBE_RATE_HZ:.1f} s" if (p_move > 0.8).any() else "never"
                mark = " (default)" if cfg == default else ""
                print(f"| {p:.3f}{mark} | {pred} | {eps:g} | {a:.3f} | {b:.3f} | {found} | {p_move[-1]:.3f} |")
    print("targets: static > 0.8 after 10 s (aim 30 s); blob found within 1 s and followed")


def main() -> None:
    probe_table()
    print(f"\nbvm memory benchmark{' (quick)' if QUICK else ''}: single_speaker, {DURATION_S:g} s, grid {GRID.shape}, "
          f"seeds {SEEDS[0]}-{SEEDS[-1]}; mean (min-max) over seeds")
    results: dict[tuple[str, str], list[dict]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for eq in EQUATIONS:
            for mod in MODALITIES:
                for seed in SEEDS:
                    cfg = ExperimentConfig(modality=mod, duration_s=DURATION_S, seed=seed, grid=GRID, equations=eq)
                    res = run_experiment(cfg, Path(tmp) / f"{eq}_{mod}_{seed}", figures=False)
                    if res.interrupted:  # a part-run's scores would enter the table as if whole
                        raise SystemExit(f"the {eq} {mod} run of seed {seed} was interrupted ({res.interrupted_by})")
                    results.setdefault((eq, mod), []).append(res.metrics)
    print("\n| score | modality | bvm | printed equations (baseline) | target |\n|---|---|---|---|---|")
    for score in SCORES:
        for mod in score.modalities:
            cells = [_fmt([score.get(m) for m in results[(eq, mod)]]) for eq in EQUATIONS]
            print(f"| {score.label} | {mod} | {cells[0]} | {cells[1]} | {score.target} |")


if __name__ == "__main__":
    main()
