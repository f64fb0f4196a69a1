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
    """A Markdown table comparing the runs (one row per modality)."""
    head = ("| run | first fixation of the speaker | mean information gain (nats/step) | final span "
            "| precision | surface recall | free-space accuracy | loop rate incl. rendering | after sensing |")
    lines = [head, "|" + "---|" * 9]
    for name, res in results.items():
        m = res.metrics
        fix = next(iter(m["time_to_first_fixation_s"].values()), None)
        occ = m["occupancy_scores"]
        tm = m["timing"]
        lines.append(
            f"| {name} | {_fmt(fix, 's')} | {_fmt(m['information_gain_mean_nats'], '.4f')} "
            f"| {_fmt(m['exploration_span_final'], '.3f')} | {_fmt(occ['precision'], '.3f')} "
            f"| {_fmt(occ['surface_recall'], '.3f')} | {_fmt(occ['free_accuracy'], '.3f')} "
            f"| {_fmt(tm['rate_including_rendering_hz'], '.1f')} Hz | {_fmt(tm['rate_after_sensing_hz'], '.1f')} Hz |"
        )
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
