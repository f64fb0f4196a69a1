"""A sweep's summaries: per-cell statistics of every scalar metric, paired comparisons, Fig. 12
curves with confidence bands.

Inputs are the finished runs' folders (``metrics.json``, ``diagnostics.csv``); outputs, in the
sweep folder:

- ``summary.csv``: one row per cell and scalar metric (``metrics.json`` flattened to dotted
  names, e.g. ``occupancy_scores.precision``): n, n_missing, mean, sd, ci_low, ci_high;
- ``paired.csv``: for every key that differs between cells (``modality``, ``equations``, ...)
  and every two of its values, with the other keys equal, the per-seed difference
  ``b - a`` over the seeds both have: n, mean, sd and its interval;
- ``summary.md``: the headline metrics of both, as tables;
- ``curves.csv`` and ``fig12_<cells>.png``: information gain, exploration span and retained
  span over time, mean and interval over the seeds of each cell, the cells that differ only
  by ``modality`` on shared axes.

A metric that is None in a run (a fixation that never happened) counts in ``n_missing`` and is
left out of that cell's statistics.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from bvm.sweep.spec import SweepOptions, SweepRun, SweepSpec, cell_label
from bvm.sweep.stats import Summary, bootstrap_band, paired_difference, summarise

__all__ = ["flatten_metrics", "CellRuns", "collect", "summary_rows", "paired_rows", "write_summaries",
           "HEADLINE_METRICS", "CURVE_COLUMNS"]

#: Metrics of the paper's claims and the map's quality, shown in ``summary.md`` (all are in the CSVs).
HEADLINE_METRICS = (
    "time_to_first_fixation_s.speech",
    "information_gain_mean_nats",
    "exploration_span_final",
    "retained_span_final",
    "occupancy_scores.precision",
    "occupancy_scores.surface_recall",
    "occupancy_scores.free_accuracy",
    "surface_recall_by_time_since_in_view.>6s.recall",
    "auditory_scores.share_near_sources",
    "auditory_scores.stray_raised_share",
    "auditory_scores.marked_source_max",
    "timing.rate_including_rendering_hz",
)
#: ``diagnostics.csv`` columns drawn over time (Fig. 12 and the retained-span panel).
CURVE_COLUMNS = ("information_gain", "exploration_span", "retained_span")
#: The key whose cells share a Fig. 12 panel (one line each).
LINE_KEY = "modality"


def flatten_metrics(metrics: Mapping[str, Any], prefix: str = "") -> dict[str, float | None]:
    """Numeric leaves of ``metrics`` by dotted name (None leaves kept as None; strings, flags and
    lists left out).

    >>> flatten_metrics({"a": 1, "b": {"c": 0.5, "d": None, "e": "x"}, "f": True, "g": [1, 2]})
    {'a': 1.0, 'b.c': 0.5, 'b.d': None}
    """
    out: dict[str, float | None] = {}
    for k, v in metrics.items():
        name = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(flatten_metrics(v, f"{name}."))
        elif v is None:
            out[name] = None
        elif isinstance(v, (int, float)) and not isinstance(v, bool):
            out[name] = float(v)
    return out


@dataclass(frozen=True)
class CellRuns:
    """The finished runs of one cell, by seed: flattened metrics and the curve columns."""

    cell: tuple[tuple[str, Any], ...]
    seeds: tuple[int, ...]
    metrics: tuple[dict[str, float | None], ...]
    curves: tuple[dict[str, np.ndarray], ...]

    @property
    def cell_id(self) -> str:
        return cell_label(self.cell) or "all"

    def values(self, metric: str) -> list[float | None]:
        return [m.get(metric) for m in self.metrics]

    def by_seed(self, metric: str) -> dict[int, float | None]:
        return dict(zip(self.seeds, self.values(metric)))


def _read_curves(path: Path) -> dict[str, np.ndarray]:
    from bvm.viz import load_diagnostics_csv

    cols = load_diagnostics_csv(path)
    return {k: cols[k] for k in ("t_s", *CURVE_COLUMNS) if k in cols}


def collect(runs: Sequence[SweepRun], runs_dir: Path) -> tuple[CellRuns, ...]:
    """The finished runs (those with a results folder) grouped by cell, in sweep order."""
    cells: dict[tuple, list[tuple[int, dict, dict]]] = {}
    order: list[tuple] = []
    for run in runs:
        folder = runs_dir / run.run_id
        key = run.cell
        if key not in cells:
            cells[key] = []
            order.append(key)
        if not (folder / "metrics.json").is_file():
            continue
        metrics = flatten_metrics(json.loads((folder / "metrics.json").read_text()))
        curves = _read_curves(folder / "diagnostics.csv") if (folder / "diagnostics.csv").is_file() else {}
        cells[key].append((run.seed, metrics, curves))
    out = []
    for key in order:
        rows = sorted(cells[key], key=lambda r: r[0])
        out.append(CellRuns(cell=key, seeds=tuple(r[0] for r in rows), metrics=tuple(r[1] for r in rows),
                            curves=tuple(r[2] for r in rows)))
    return tuple(out)


def _metric_names(cells: Sequence[CellRuns]) -> list[str]:
    names: list[str] = []
    for c in cells:
        for m in c.metrics:
            names += [k for k in m if k not in names]
    return [n for n in names if any(v is not None for c in cells for v in c.values(n))]


def summary_rows(cells: Sequence[CellRuns], options: SweepOptions) -> list[tuple[CellRuns, str, Summary]]:
    """``(cell, metric, Summary)`` for every cell and scalar metric."""
    return [(c, name, summarise(c.values(name), **options.interval)) for c in cells for name in _metric_names(cells)]


@dataclass(frozen=True)
class Comparison:
    """``b - a`` for cells that differ only in ``key`` (``context``: the keys they share)."""

    key: str
    a: Any
    b: Any
    context: tuple[tuple[str, Any], ...]
    cell_a: CellRuns
    cell_b: CellRuns

    @property
    def label(self) -> str:
        return f"{self.b} - {self.a}"


def comparisons(cells: Sequence[CellRuns], keys: Sequence[str]) -> list[Comparison]:
    """Every pair of cells that differ in exactly one key, the later value minus the earlier
    (in the sweep file's order of values)."""
    out = []
    for key in keys:
        for i, ca in enumerate(cells):
            for cb in cells[i + 1:]:
                da, db = dict(ca.cell), dict(cb.cell)
                if key not in da or key not in db or da[key] == db[key]:
                    continue
                if {k: v for k, v in da.items() if k != key} != {k: v for k, v in db.items() if k != key}:
                    continue
                ctx = tuple((k, v) for k, v in ca.cell if k != key)
                out.append(Comparison(key, da[key], db[key], ctx, ca, cb))
    return out


def paired_rows(cells: Sequence[CellRuns], keys: Sequence[str], options: SweepOptions
                ) -> list[tuple[Comparison, str, Summary]]:
    """``(comparison, metric, Summary of b - a over the shared seeds)``."""
    names = _metric_names(cells)
    rows = []
    for comp in comparisons(cells, keys):
        seeds = [s for s in comp.cell_a.seeds if s in comp.cell_b.seeds]
        for name in names:
            a, b = comp.cell_a.by_seed(name), comp.cell_b.by_seed(name)
            rows.append((comp, name, paired_difference([a[s] for s in seeds], [b[s] for s in seeds], **options.interval)))
    return rows


def _fmt(v: float, digits: int = 4) -> str:
    return "" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.{digits}g}"


def _exact(v: float) -> str:
    """A CSV number at full precision (empty for NaN)."""
    return "" if math.isnan(v) else repr(float(v))


def _stat_fields(s: Summary) -> list[str]:
    return [str(s.n), str(s.n_missing), _exact(s.mean), _exact(s.sd), _exact(s.ci_low), _exact(s.ci_high)]


def _md_cell(s: Summary) -> str:
    if s.n == 0:
        return "n/a" + (f" ({s.n_missing} none)" if s.n_missing else "")
    text = _fmt(s.mean, 3)
    if s.n > 1:
        text += f" ± {_fmt(s.sd, 2)} [{_fmt(s.ci_low, 3)}, {_fmt(s.ci_high, 3)}]"
    if s.n_missing:
        text += f" ({s.n_missing} none)"
    return text


def _curve_groups(cells: Sequence[CellRuns]) -> dict[str, list[CellRuns]]:
    groups: dict[str, list[CellRuns]] = {}
    for c in cells:
        if not c.curves or not all(c.curves):
            continue
        ctx = tuple((k, v) for k, v in c.cell if k != LINE_KEY)
        groups.setdefault(cell_label(ctx) or "all", []).append(c)
    return groups


def _band(cell: CellRuns, options: SweepOptions) -> dict[str, np.ndarray]:
    n = min(len(c["t_s"]) for c in cell.curves)
    out: dict[str, np.ndarray] = {"t_s": cell.curves[0]["t_s"][:n]}
    for col in CURVE_COLUMNS:
        if not all(col in c for c in cell.curves):
            continue
        x = np.stack([c[col][:n] for c in cell.curves])
        out[col] = x.mean(axis=0)
        if x.shape[0] >= 2:
            out[f"{col}_lo"], out[f"{col}_hi"] = bootstrap_band(x, **options.interval)
    return out


def write_curves(cells: Sequence[CellRuns], out_dir: Path, options: SweepOptions) -> list[Path]:
    """``curves.csv`` and one Fig. 12 per group of cells that differ only by modality."""
    from bvm.viz import plot_exploration_metrics
    import matplotlib.pyplot as plt

    figures = []
    rows = []
    for name, group in _curve_groups(cells).items():
        lines = {}
        for c in group:
            band = _band(c, options)
            label = f"{dict(c.cell).get(LINE_KEY, c.cell_id)} (n={len(c.seeds)})"
            lines[label] = band
            for i, t in enumerate(band["t_s"]):
                rows.append([c.cell_id, f"{t:.4f}"] + [_exact(band[k][i]) if k in band else ""
                                                      for col in CURVE_COLUMNS for k in (col, f"{col}_lo", f"{col}_hi")])
        cols = [col for col in CURVE_COLUMNS if all(col in b for b in lines.values())]
        path = out_dir / f"fig12_{name}.png"
        fig = plot_exploration_metrics(lines, columns=cols, out=path,
                                       title=f"{name}: mean and {options.confidence:.0%} interval over seeds")
        plt.close(fig)
        figures.append(path)
    with (out_dir / "curves.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["cell", "t_s"] + [k for col in CURVE_COLUMNS for k in (col, f"{col}_lo", f"{col}_hi")])
        w.writerows(rows)
    return figures


def write_summaries(spec: SweepSpec, runs: Sequence[SweepRun], runs_dir: Path, out_dir: Path, *,
                    failed: Mapping[str, str] | None = None, figures: bool = True) -> dict[str, Path]:
    """Write the module docstring's files; returns their paths by name."""
    options = spec.options
    cells = collect(runs, runs_dir)
    keys = list(spec.cell_keys())
    summ = summary_rows(cells, options)
    pair = paired_rows(cells, keys, options)
    paths = {"summary_csv": out_dir / "summary.csv", "paired_csv": out_dir / "paired.csv",
             "summary_md": out_dir / "summary.md"}
    with paths["summary_csv"].open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["cell", *keys, "metric", "n", "n_missing", "mean", "sd", "ci_low", "ci_high"])
        for c, name, s in summ:
            d = dict(c.cell)
            w.writerow([c.cell_id, *(d.get(k, "") for k in keys), name, *_stat_fields(s)])
    with paths["paired_csv"].open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["key", "a", "b", "context", "metric", "n", "n_missing", "mean_diff", "sd", "ci_low", "ci_high"])
        for comp, name, s in pair:
            w.writerow([comp.key, comp.a, comp.b, cell_label(comp.context), name, *_stat_fields(s)])
    paths["summary_md"].write_text(_markdown(spec, runs, cells, summ, pair, failed or {}))
    if figures:
        for i, p in enumerate(write_curves(cells, out_dir, options)):
            paths[f"fig12_{i}"] = p
    return paths


def _markdown(spec: SweepSpec, runs: Sequence[SweepRun], cells: Sequence[CellRuns],
              summ: list[tuple[CellRuns, str, Summary]], pair: list[tuple[Comparison, str, Summary]],
              failed: Mapping[str, str]) -> str:
    o = spec.options
    n_done = sum(len(c.seeds) for c in cells)
    lines = [f"# Sweep `{spec.name}`", ""]
    if spec.description:
        lines += [spec.description, ""]
    lines += [f"{n_done} of {len(runs)} runs finished, {len(failed)} failed. Each entry: mean ± sd "
              f"[{o.confidence:.0%} BCa bootstrap interval of the mean, {o.bootstrap_resamples} resamples, "
              f"seed {o.bootstrap_seed}] over the cell's seeds; \"k none\": runs where the metric has no value "
              "(e.g. the speaker was never fixated), left out. All metrics are in `summary.csv` and `paired.csv`.", ""]
    present = [m for m in HEADLINE_METRICS if any(name == m for _, name, _ in summ)]
    table = {(c.cell_id, name): s for c, name, s in summ}
    lines += ["## Per cell", "", "| metric | " + " | ".join(f"{c.cell_id} (n={len(c.seeds)})" for c in cells) + " |",
              "|---|" + "---|" * len(cells)]
    for m in present:
        lines.append(f"| {m} | " + " | ".join(_md_cell(table[(c.cell_id, m)]) if (c.cell_id, m) in table else ""
                                             for c in cells) + " |")
    if pair:
        lines += ["", "## Paired differences (same seeds)", "",
                  "Difference b - a of the per-seed values; * marks an interval that excludes 0.", "",
                  "| comparison | with | " + " | ".join(present) + " |", "|---|---|" + "---|" * len(present)]
        by_comp: dict[int, dict[str, Summary]] = {}
        comps: dict[int, Comparison] = {}
        for comp, name, s in pair:
            by_comp.setdefault(id(comp), {})[name] = s
            comps[id(comp)] = comp
        for cid, stats_ in by_comp.items():
            comp = comps[cid]
            cells_txt = []
            for m in present:
                s = stats_.get(m)
                if s is None:
                    cells_txt.append("")
                    continue
                star = "*" if s.n > 1 and (s.ci_low > 0 or s.ci_high < 0) else ""
                cells_txt.append(_md_cell(s) + star)
            lines.append(f"| {comp.key}: {comp.label} | {cell_label(comp.context) or '-'} | " + " | ".join(cells_txt) + " |")
    if failed:
        lines += ["", "## Failed runs", ""] + [f"- `{rid}`: {err}" for rid, err in failed.items()]
    return "\n".join(lines) + "\n"
