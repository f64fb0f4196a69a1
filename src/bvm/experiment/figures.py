"""Figures of experiment runs (pipeline layer over ``bvm.viz``): Fig. 11 rows, Fig. 12 curves, panoramas."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from bvm.experiment.metrics import OCCUPIED_THRESHOLD
from bvm.persistence import atomic_file
from bvm.viz import (
    VizConfig,
    diagnostics_to_columns,
    plot_exploration_metrics,
    plot_map_grid,
    plot_map_sequence,
    plot_panorama,
)

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from bvm.experiment.runner import ExperimentResult

__all__ = ["write_run_figures", "write_comparison_figures", "diagnostic_columns", "FIG11_VIEW", "FIG11_STYLE",
           "FIG12_COLUMNS"]

#: Fig. 11's camera (elevation, azimuth of Matplotlib's 3-D view, degrees): above and behind the
#: head, a little to its right, so that the speaker at -41 deg stands clear of the head on the left.
FIG11_VIEW = (32.0, -78.0)
#: Fig. 11's drawing: cells at their true geometry, the half of the map facing the camera
#: (100 deg either side of its looking direction), a top-down inset with the true objects.
FIG11_STYLE = VizConfig(cutaway_deg=100.0, top_inset=True)
#: Fig. 12's panels: the paper's two, and the retained span beside the accumulated one.
FIG12_COLUMNS = ("information_gain", "exploration_span", "retained_span")


def _save(fig: "Figure", path: Path) -> None:
    """Write ``fig`` as PNG atomically (at the figure's own dpi)."""
    with atomic_file(path) as fh:
        fig.savefig(fh, format="png")


def diagnostic_columns(result: "ExperimentResult") -> dict[str, NDArray[np.float64]]:
    """The run's per-step diagnostics as columns (``t``, ``information_gain``, ``span``, ...)."""
    return diagnostics_to_columns([d.to_dict() for d in result.diagnostics])


def write_run_figures(result: "ExperimentResult") -> list[Path]:
    """Fig. 11-style snapshots, the Fig. 12 curves and a panorama of one run, in its folder."""
    out, m = result.out_dir, result.config.modality
    spec = result.config.grid
    paths: list[Path] = []
    if result.snapshots:
        p = out / f"fig11_{m}.png"
        _save(plot_map_sequence(spec, list(result.snapshots), threshold=OCCUPIED_THRESHOLD, view=FIG11_VIEW,
                                config=FIG11_STYLE), p)
        paths.append(p)
        last = result.snapshots[-1]
        p = out / f"panorama_{m}.png"
        _save(plot_panorama(spec, last.occupancy), p)
        paths.append(p)
    if result.diagnostics:
        p = out / f"fig12_{m}.png"
        _save(plot_exploration_metrics({m: diagnostic_columns(result)}, columns=FIG12_COLUMNS), p)
        paths.append(p)
    return paths


def write_comparison_figures(results: Mapping[str, "ExperimentResult"], out_dir: Path, *,
                             times_s: Sequence[float]) -> list[Path]:
    """Fig. 11 (one row per run at the common snapshot times) and Fig. 12 (all runs on shared axes)."""
    spec = next(iter(results.values())).config.grid
    rows = {}
    for name, res in results.items():
        picked = []
        for t in times_s:
            if res.snapshots:
                picked.append(min(res.snapshots, key=lambda s: abs(s.t_s - t)))
        if picked:
            rows[name] = picked
    paths: list[Path] = []
    if rows and len({len(v) for v in rows.values()}) == 1:
        p = out_dir / "fig11_single_speaker.png"
        _save(plot_map_grid(spec, rows, threshold=OCCUPIED_THRESHOLD, view=FIG11_VIEW, config=FIG11_STYLE), p)
        paths.append(p)
    p = out_dir / "fig12_information_gain_span.png"
    _save(plot_exploration_metrics({name: diagnostic_columns(res) for name, res in results.items()},
                                   columns=FIG12_COLUMNS), p)
    paths.append(p)
    return paths
