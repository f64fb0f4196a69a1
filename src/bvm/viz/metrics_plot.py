"""Fig. 12: average information gain and exploration span over time, several runs on shared axes.

A run's diagnostics are a plain mapping ``column name -> 1-D array`` (one row per filter step),
e.g. from :func:`load_diagnostics_csv`; the loop's own classes are not needed. Required columns:
``t_s`` (seconds since the start, non-decreasing; ``t`` is accepted too) and the plotted ones, by default
``information_gain`` (mean Kullback-Leibler divergence between each updated cell's new and
previous state, per step) and ``exploration_span`` (share of the map's directions observed so far,
in [0, 1]; ``span`` is accepted too). :func:`diagnostics_to_columns` turns per-step records
(``StepDiagnostics.to_dict()``) into such a mapping.

>>> t = np.linspace(0.0, 30.0, 31)
>>> runs = {"audio": {"t_s": t, "information_gain": np.exp(-t), "exploration_span": t / 60},
...         "fused": {"t_s": t, "information_gain": 2 * np.exp(-t), "exploration_span": t / 30}}
>>> fig = plot_exploration_metrics(runs)
>>> [len(ax.get_lines()) for ax in fig.axes]
[2, 2]
"""

from __future__ import annotations

import csv
from collections.abc import Mapping, Sequence
from os import PathLike
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from numpy.typing import NDArray

from bvm.viz.config import VizConfig

__all__ = ["COLUMN_LABELS", "COLUMN_ALIASES", "RUN_STYLES", "plot_exploration_metrics", "load_diagnostics_csv",
           "diagnostics_to_columns", "check_diagnostics"]

#: Axis labels (with units) of known diagnostic columns; other columns are labelled by name.
COLUMN_LABELS: dict[str, str] = {
    "information_gain": "average information gain (nats)\n(mean KL div. per updated cell)",
    "exploration_span": "exploration span\n(fraction of map directions observed)",
    "retained_span": "retained span\n(directions with |P(O=1) - 0.5| > 0.3 now)",
}
#: Columns that are shares in [0, 1] (their panels get that range).
FRACTION_COLUMNS = ("exploration_span", "retained_span")

#: Line styles of the paper's three runs, keyed by a word the run name contains.
RUN_STYLES: dict[str, dict[str, str]] = {
    "audio": {"color": "tab:orange", "linestyle": "--"},
    "vision": {"color": "tab:blue", "linestyle": ":"},
    "fused": {"color": "tab:green", "linestyle": "-"},
}

TIME_COLUMN = "t_s"
#: Opacity of a run's confidence band.
BAND_ALPHA = 0.2
DEFAULT_COLUMNS: tuple[str, ...] = ("information_gain", "exploration_span")

#: Other names accepted for a column (the loop's ``StepDiagnostics`` says ``t`` and ``span``).
COLUMN_ALIASES: dict[str, tuple[str, ...]] = {"t_s": ("t",), "exploration_span": ("span",)}


def _lookup(diag: Mapping[str, object], col: str) -> object | None:
    for key in (col, *COLUMN_ALIASES.get(col, ())):
        if key in diag:
            return diag[key]
    return None


def diagnostics_to_columns(rows: Sequence[Mapping[str, object]]) -> dict[str, NDArray[np.float64]]:
    """Per-step records (e.g. ``[d.to_dict() for d in result.diagnostics]``) to ``{column: array}``.

    Keeps the fields that are real numbers in every row (bools and nested values are skipped).

    >>> cols = diagnostics_to_columns([{"t": 0.0, "span": 0.1, "sensors": ("vision",)},
    ...                                {"t": 0.1, "span": 0.2, "sensors": ()}])
    >>> sorted(cols), cols["span"].tolist()
    (['span', 't'], [0.1, 0.2])
    """
    if isinstance(rows, (str, bytes)) or not isinstance(rows, Sequence) or not rows:
        raise ValueError("rows must be a non-empty sequence of per-step mappings")
    if not all(isinstance(r, Mapping) for r in rows):
        raise TypeError("each row must be a mapping field name -> value (e.g. StepDiagnostics.to_dict())")
    names = [k for k in rows[0] if all(
        k in r and isinstance(r[k], (int, float, np.integer, np.floating)) and not isinstance(r[k], bool)
        for r in rows)]
    return {k: np.array([float(r[k]) for r in rows]) for k in names}


def check_diagnostics(name: str, diag: Mapping[str, object], columns: Sequence[str]) -> dict[str, NDArray[np.float64]]:
    """Validate one run's diagnostics; return ``{t_s, *columns}`` as float64 arrays of equal length."""
    if not isinstance(diag, Mapping):
        raise TypeError(f"run {name!r}: diagnostics must be a mapping column name -> 1-D array, "
                        f"got {type(diag).__name__}")
    out: dict[str, NDArray[np.float64]] = {}
    for col in (TIME_COLUMN, *columns):
        values = _lookup(diag, col)
        if values is None:
            aliases = "".join(f" or {a!r}" for a in COLUMN_ALIASES.get(col, ()))
            raise ValueError(f"run {name!r}: diagnostics lack column {col!r}{aliases}; it has {sorted(diag)}")
        try:
            arr = np.asarray(values, dtype=np.float64)
        except (TypeError, ValueError):
            raise TypeError(f"run {name!r}: column {col!r} must be numeric") from None
        if arr.ndim != 1:
            raise ValueError(f"run {name!r}: column {col!r} must be 1-D (one value per step), got shape {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"run {name!r}: column {col!r} contains NaN or infinite values")
        out[col] = arr
    n = out[TIME_COLUMN].size
    if n == 0:
        raise ValueError(f"run {name!r}: diagnostics are empty (no steps)")
    bad = [c for c, a in out.items() if a.size != n]
    if bad:
        raise ValueError(f"run {name!r}: columns {bad} do not have the {n} rows of {TIME_COLUMN!r}")
    if np.any(np.diff(out[TIME_COLUMN]) < 0):
        raise ValueError(f"run {name!r}: {TIME_COLUMN!r} must be non-decreasing seconds")
    return out


def _bands(name: str, diag: Mapping[str, object], columns: Sequence[str], n: int) -> dict[str, tuple[NDArray, NDArray]]:
    """The optional confidence bands of a run: columns ``<col>_lo`` and ``<col>_hi`` (both or neither)."""
    out = {}
    for col in columns:
        lo, hi = diag.get(f"{col}_lo"), diag.get(f"{col}_hi")
        if lo is None and hi is None:
            continue
        if lo is None or hi is None:
            raise ValueError(f"run {name!r}: a band needs both {col}_lo and {col}_hi")
        lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
        if lo.shape != (n,) or hi.shape != (n,):
            raise ValueError(f"run {name!r}: {col}_lo / {col}_hi must have the {n} rows of {TIME_COLUMN!r}")
        out[col] = (lo, hi)
    return out


def _style(name: str, index: int) -> dict[str, str]:
    low = name.lower()
    for key, style in RUN_STYLES.items():
        if key in low:
            return style
    return {"color": f"C{(index + 3) % 10}", "linestyle": "-"}


def plot_exploration_metrics(runs: Mapping[str, Mapping[str, object]], *,
                             columns: Sequence[str] = DEFAULT_COLUMNS, out: str | PathLike[str] | None = None,
                             title: str | None = None, config: VizConfig | None = None) -> Figure:
    """Fig. 12: one panel per column (top to bottom), one line per run, sharing the time axis.

    Parameters
    ----------
    runs : run name -> diagnostics mapping (module docstring). Names containing ``audio``,
        ``vision`` or ``fused`` get the fixed styles of :data:`RUN_STYLES`.
    columns : the diagnostic columns to plot, one panel each.
    out : a path to save the figure to (format from the suffix, e.g. ``.png``, ``.pdf``).

    Lines carry the run name as label; panel ``i`` is ``fig.axes[i]``. A run whose mapping also
    holds ``<col>_lo`` and ``<col>_hi`` (e.g. a confidence interval over seeds, :mod:`bvm.sweep`)
    gets that band shaded around its line.
    """
    config = VizConfig() if config is None else config
    if not isinstance(runs, Mapping) or not runs:
        raise ValueError("runs must be a non-empty mapping run name -> diagnostics")
    if isinstance(columns, str) or not columns:
        raise ValueError(f"columns must be a non-empty sequence of column names, got {columns!r}")
    data = {str(name): check_diagnostics(str(name), diag, columns) for name, diag in runs.items()}
    fig = Figure(figsize=(7.0, 2.6 * len(columns) + 0.6), dpi=config.dpi, layout="constrained")
    axes = fig.subplots(len(columns), 1, sharex=True, squeeze=False)[:, 0]
    for i, (name, d) in enumerate(data.items()):
        style = _style(name, i)
        bands = _bands(name, runs[name], columns, d[TIME_COLUMN].size)
        for ax, col in zip(axes, columns):
            ax.plot(d[TIME_COLUMN], d[col], label=name, lw=1.8, **style)
            if col in bands:
                ax.fill_between(d[TIME_COLUMN], *bands[col], color=style["color"], alpha=BAND_ALPHA, lw=0)
    for ax, col in zip(axes, columns):
        ax.set_ylabel(COLUMN_LABELS.get(col, col), fontsize=9)
        ax.grid(True, alpha=0.3)
    for col in FRACTION_COLUMNS:
        if col in columns:
            axes[list(columns).index(col)].set_ylim(0.0, 1.0)
    axes[-1].set_xlabel("time since start (s)")
    axes[0].legend(loc="best", fontsize=9)
    if title:
        fig.suptitle(title)
    if out is not None:
        fig.savefig(out, dpi=config.dpi)
    return fig


def load_diagnostics_csv(path: str | PathLike[str]) -> dict[str, NDArray[np.float64]]:
    """Read a diagnostics CSV (header row of column names) into ``{column: float64 array}``.

    Columns whose values are not all numbers (e.g. a list of sensors used) are skipped; empty
    cells become NaN (and are refused by :func:`plot_exploration_metrics` if plotted).
    """
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"diagnostics CSV not found: {p}")
    with p.open(newline="") as f:
        reader = csv.DictReader(f)
        if not reader.fieldnames:
            raise ValueError(f"{p}: no header row with column names")
        rows = list(reader)
    out: dict[str, NDArray[np.float64]] = {}
    for col in reader.fieldnames:
        try:
            out[col] = np.array([float(r[col]) if r[col] not in ("", None) else np.nan for r in rows])
        except ValueError:
            continue
    return out
