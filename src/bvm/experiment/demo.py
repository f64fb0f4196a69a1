"""The demo: the paper's single-speaker scenario in its three re-enactments (Fig. 11, Fig. 12).

Runs audio-only, vision-only and fused perception on the simulated IMPEP head, then writes the
Fig. 11 renderings (one row per run), the Fig. 12 curves (information gain and exploration span
for the three runs on shared axes) and a comparison table (``comparison.md``, ``summary.json``).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

from bvm.experiment.config import MODALITY_CHOICES, ExperimentConfig
from bvm.experiment.figures import write_comparison_figures
from bvm.experiment.interrupts import SignalGuard
from bvm.experiment.metrics import RECENCY_BINS_S
from bvm.experiment.runner import ExperimentResult, prepare_output_dir, resolve_scenario, run_experiment
from bvm.persistence import write_text_atomic

__all__ = ["run_demo", "comparison_table"]

#: Snapshot times of the Fig. 11 rows, seconds (the paper shows the fused map at 1.5 s).
DEMO_SNAPSHOTS_S = (1.5, 5.0, 12.0, 30.0)
#: What a demo writes at its top level (besides one folder per modality); --overwrite removes these.
DEMO_RESULTS = ("fig11_single_speaker.png", "fig12_information_gain_span.png", "comparison.md", "summary.json",
                *MODALITY_CHOICES)


def _fmt(v: Any, spec: str) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "never" if spec == "s" else "n/a"
    return f"{v:.1f} s" if spec == "s" else format(v, spec)


def comparison_table(results: dict[str, ExperimentResult]) -> str:
    """Markdown tables comparing the runs (one row per modality): behaviour, map against ground
    truth, memory and audition (definitions in docs/experiments.md)."""
    head = ("| run | first fixation of the speaker | mean information gain (nats/step) | final span "
            "| retained span | loop rate incl. rendering | after sensing |")
    lines = ["Behaviour", "", head, "|" + "---|" * 7]
    for name, res in results.items():
        m = res.metrics
        fix = next(iter(m["time_to_first_fixation_s"].values()), None)
        tm = m["timing"]
        lines.append(
            f"| {name} | {_fmt(fix, 's')} | {_fmt(m['information_gain_mean_nats'], '.4f')} "
            f"| {_fmt(m['exploration_span_final'], '.3f')} | {_fmt(m.get('retained_span_final'), '.3f')} "
            f"| {_fmt(tm['rate_including_rendering_hz'], '.1f')} Hz | {_fmt(tm['rate_after_sensing_hz'], '.1f')} Hz |"
        )
    bins = [label for label, _, _ in RECENCY_BINS_S]
    lines += ["", "The map against the simulator's ground truth (surface recall within one distance cell; "
              "by time since the direction was last in the camera's view)", "",
              "| run | precision | surface recall | free-space accuracy | " + " | ".join(f"recall {b}" for b in bins) + " |",
              "|" + "---|" * (4 + len(bins))]
    for name, res in results.items():
        m = res.metrics
        occ = m["occupancy_scores"]
        rec = m.get("surface_recall_by_time_since_in_view", {})
        cells = " | ".join(
            f"{_fmt(rec[b]['recall'], '.3f')} ({rec[b]['n_columns']})" if b in rec else "n/a" for b in bins)
        lines.append(f"| {name} | {_fmt(occ['precision'], '.3f')} | {_fmt(occ['surface_recall'], '.3f')} "
                     f"| {_fmt(occ['free_accuracy'], '.3f')} | {cells} |")
    lines += ["", "Audition in the map (cells above 0.6 within 25 deg of azimuth of a true source; cells farther "
              "than 45 deg from every source above 0.55; the noise burst's direction)", "",
              "| run | cells > 0.6 near a source | stray cells > 0.55 | burst direction, max P(O=1) |", "|---|---|---|---|"]
    for name, res in results.items():
        aud = res.metrics.get("auditory_scores", {})
        lines.append(f"| {name} | {_fmt(aud.get('share_near_sources'), '.3f')} "
                     f"| {_fmt(aud.get('stray_raised_share'), '.3f')} | {_fmt(aud.get('marked_source_max'), '.3f')} |")
    return "\n".join(lines)


def run_demo(
    out_dir: str | Path,
    *,
    base: ExperimentConfig | None = None,
    overwrite: bool = False,
    progress_factory: Callable[[str, int], Callable[[int, int], None]] | None = None,
) -> dict[str, ExperimentResult]:
    """Run the three modalities of ``base`` (default: the single-speaker scenario, 30 s).

    ``progress_factory(run_name, n_steps)`` may return a per-step callback (a progress bar).
    """
    base = ExperimentConfig(snapshot_times_s=DEMO_SNAPSHOTS_S) if base is None else base
    resolve_scenario(base.scenario)  # a bad scenario fails before any folder exists
    guard = SignalGuard()
    results: dict[str, ExperimentResult] = {}
    with guard:
        output = prepare_output_dir(out_dir, overwrite=overwrite, results=DEMO_RESULTS)
        out = output.path
        for modality in MODALITY_CHOICES:
            cfg = replace(base, modality=modality)
            cb = progress_factory(modality, cfg.n_steps) if progress_factory is not None else None
            try:
                results[modality] = run_experiment(cfg, out / modality, overwrite=True, progress=cb, guard=guard)
            except BaseException:
                if not results:
                    output.discard()
                raise
            if results[modality].interrupted:
                break
        with guard.deferred():
            times = [t for t in base.snapshot_times_s if t <= base.duration_s + 1e-9]
            write_comparison_figures(results, out, times_s=times)
            table = comparison_table(results)
            write_text_atomic(out / "comparison.md", table + "\n")
            write_text_atomic(out / "summary.json", json.dumps({k: r.metrics for k, r in results.items()}, indent=2))
    return results
