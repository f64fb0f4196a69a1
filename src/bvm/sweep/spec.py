"""Sweep files: what to run, as TOML, validated and expanded to runs before anything runs.

A sweep file has up to five parts::

    name = "paper_comparison"           # optional; default: the file's stem
    description = "..."                 # optional

    [base]                              # keys every run sets (bvm.sweep.keys)
    scenario = "single_speaker"
    duration_s = 30.0

    [grid]                              # axes: the runs are every combination of their values
    modality = ["audio", "vision", "fused"]
    "filter.eps" = [5e-4, 1e-3]
    seed = 10                           # seeds 0..9 (or a list of seeds)

    [[cells]]                           # optional list form: each entry is a set of keys,
    equations = "bvm"                   # crossed with the grid (a key may not be in both)
    [[cells]]
    equations = "printed"

    [options]                           # SweepOptions
    figures = false

A *cell* is one combination of every key but the seed; its runs differ only by seed, and the
summaries are per cell. Each run's id names its cell and seed (``modality=audio,seed=3``).

>>> spec = parse_sweep({"grid": {"modality": ["audio", "fused"], "seed": 2}, "base": {"duration_s": 3.0}})
>>> [r.run_id for r in spec.expand()]
['modality=audio,seed=0', 'modality=audio,seed=1', 'modality=fused,seed=0', 'modality=fused,seed=1']
>>> parse_sweep({"grid": {"modality": ["audio", "smell"]}}).expand()
Traceback (most recent call last):
...
bvm.sweep.keys.SweepError: run 'modality=smell,seed=0': modality: modality must be one of ('audio', 'vision', 'fused'), got 'smell'
"""

from __future__ import annotations

import itertools
import re
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from bvm._config_io import read_toml
from bvm.experiment.config import ExperimentConfig
from bvm.sweep.keys import SweepError, apply_overrides, check_key
from bvm.sweep.stats import DEFAULT_CONFIDENCE, DEFAULT_RESAMPLES

__all__ = ["SweepOptions", "SweepRun", "SweepSpec", "load_sweep", "parse_sweep", "SEED_KEY", "cell_label"]

SEED_KEY = "seed"
_TOP_LEVEL = ("name", "description", "base", "grid", "cells", "options")
#: Characters kept in run ids (folder names); others become "_".
_SAFE = re.compile(r"[^A-Za-z0-9._+-]")


@dataclass(frozen=True)
class SweepOptions:
    """How a sweep runs and is summarised.

    figures : bool
        Each run writes its Fig. 11 / 12 / panorama PNGs as ``bvm run`` does (seconds per run).
    threads_per_run : int
        Numba and OpenCV threads of each run (>= 1); Ray gives each run this many CPUs, so that
        runs side by side do not oversubscribe the cores.
    confidence : float
        Two-sided coverage of the bootstrap intervals, in (0, 1).
    bootstrap_resamples : int
        Resamples per interval (>= 100).
    bootstrap_seed : int
        Seed of the resampling (the same runs always give the same summary).
    """

    figures: bool = True
    threads_per_run: int = 1
    confidence: float = DEFAULT_CONFIDENCE
    bootstrap_resamples: int = DEFAULT_RESAMPLES
    bootstrap_seed: int = 0

    def __post_init__(self) -> None:
        if not isinstance(self.figures, bool):
            raise SweepError(f"options.figures must be true or false, got {self.figures!r}")
        for name, lo in (("threads_per_run", 1), ("bootstrap_resamples", 100), ("bootstrap_seed", 0)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < lo:
                raise SweepError(f"options.{name} must be an integer >= {lo}, got {v!r}")
        c = self.confidence
        if isinstance(c, bool) or not isinstance(c, (int, float)) or not 0.0 < c < 1.0:
            raise SweepError(f"options.confidence must lie in (0, 1), got {c!r}")

    @property
    def interval(self) -> dict[str, Any]:
        """The keywords of :func:`bvm.sweep.stats.summarise` these options ask for."""
        return {"confidence": self.confidence, "n_resamples": self.bootstrap_resamples, "seed": self.bootstrap_seed}


@dataclass(frozen=True)
class SweepRun:
    """One run: its id (a folder name), its cell (every key but the seed, in file order), its
    seed and its validated configuration."""

    run_id: str
    cell: tuple[tuple[str, Any], ...]
    seed: int
    config: ExperimentConfig

    @property
    def cell_id(self) -> str:
        return cell_label(self.cell) or "all"


@dataclass(frozen=True)
class SweepSpec:
    """A parsed sweep file (module docstring); :meth:`expand` gives its runs."""

    name: str
    description: str = ""
    base: Mapping[str, Any] = field(default_factory=dict)
    axes: tuple[tuple[str, tuple[Any, ...]], ...] = ()
    cells: tuple[Mapping[str, Any], ...] = ({},)
    options: SweepOptions = SweepOptions()
    path: str | None = None

    def cell_keys(self) -> tuple[str, ...]:
        """The keys that differ between cells (grid axes but the seed, then the cells' keys)."""
        keys = [k for k, _ in self.axes if k != SEED_KEY]
        for c in self.cells:
            keys += [k for k in c if k not in keys]
        return tuple(keys)

    def expand(self) -> tuple[SweepRun, ...]:
        """Every run, each configuration built and validated (:class:`SweepError` names the run)."""
        names = [k for k, _ in self.axes]
        runs: list[SweepRun] = []
        seen: dict[str, tuple] = {}
        base_cfg = ExperimentConfig()
        for cell in self.cells:
            for combo in itertools.product(*(v for _, v in self.axes)):
                keys = {**self.base, **cell, **dict(zip(names, combo))}
                seed = keys.get(SEED_KEY, base_cfg.seed)
                cell_items = tuple((k, keys[k]) for k in self.cell_keys() if k in keys)
                run_id = ",".join(filter(None, (cell_label(cell_items), f"{SEED_KEY}={seed}")))
                try:
                    cfg = apply_overrides(base_cfg, keys)
                except SweepError as exc:
                    where = f"{Path(self.path).name}: " if self.path else ""
                    raise SweepError(f"{where}run {run_id!r}: {exc}") from None
                if run_id in seen:
                    raise SweepError(f"two runs have the id {run_id!r} (cells {seen[run_id]} and {cell_items}); "
                                     "make the values of each key distinct")
                seen[run_id] = cell_items
                runs.append(SweepRun(run_id=run_id, cell=cell_items, seed=int(seed), config=cfg))
        return tuple(runs)

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "description": self.description, "base": dict(self.base),
                "grid": {k: list(v) for k, v in self.axes}, "cells": [dict(c) for c in self.cells],
                "options": asdict(self.options), "path": self.path}


def _value_label(v: Any) -> str:
    if isinstance(v, str) and (v.endswith(".toml") or "/" in v):
        v = Path(v).stem
    if isinstance(v, (list, tuple)):
        return "-".join(_value_label(x) for x in v)
    if isinstance(v, float):
        return repr(v)
    return _SAFE.sub("_", str(v))


def cell_label(items: tuple[tuple[str, Any], ...]) -> str:
    return ",".join(f"{k}={_value_label(v)}" for k, v in items)


def _seeds(value: Any) -> tuple[int, ...]:
    if isinstance(value, int) and not isinstance(value, bool):
        if value < 1:
            raise SweepError(f"grid.seed = {value}: give a number of seeds >= 1 or a list of seeds")
        return tuple(range(value))
    if not isinstance(value, list) or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in value):
        raise SweepError(f"grid.seed must be a number of seeds or a list of integers >= 0, got {value!r}")
    return tuple(value)


def _table(raw: Any, where: str) -> dict[str, Any]:
    if not isinstance(raw, Mapping):
        raise SweepError(f"{where} must be a table of key = value, got {raw!r}")
    for k in raw:
        check_key(k)
    return dict(raw)


def parse_sweep(raw: Mapping[str, Any], *, name: str = "sweep", path: str | None = None) -> SweepSpec:
    """A :class:`SweepSpec` from a parsed TOML document (module docstring)."""
    if not isinstance(raw, Mapping):
        raise SweepError("a sweep must be a table")
    unknown = sorted(set(raw) - set(_TOP_LEVEL))
    if unknown:
        raise SweepError(f"unknown sweep sections {unknown}; allowed: {list(_TOP_LEVEL)}")
    base = _table(raw.get("base", {}), "[base]")
    grid = _table(raw.get("grid", {}), "[grid]")
    axes: list[tuple[str, tuple[Any, ...]]] = []
    for k, v in grid.items():
        values = _seeds(v) if k == SEED_KEY else v
        if k != SEED_KEY and (not isinstance(v, list) or not v):
            raise SweepError(f"grid.{k} must be a non-empty list of values, got {v!r}")
        values = tuple(tuple(x) if isinstance(x, list) else x for x in values)
        if len(set(map(repr, values))) != len(values):
            raise SweepError(f"grid.{k} lists a value twice: {list(values)}")
        axes.append((k, values))
    cells_raw = raw.get("cells", [{}])
    if not isinstance(cells_raw, list) or not cells_raw:
        raise SweepError("[[cells]] must be a non-empty list of tables")
    cells = tuple(_table(c, f"[[cells]] entry {i}") for i, c in enumerate(cells_raw))
    for i, c in enumerate(cells):
        both = sorted(set(c) & set(grid))
        if both:
            raise SweepError(f"[[cells]] entry {i} sets {both}, which [grid] sweeps too; set each key in one place")
    opts = raw.get("options", {})
    if not isinstance(opts, Mapping):
        raise SweepError("[options] must be a table")
    allowed = set(SweepOptions.__dataclass_fields__)
    bad = sorted(set(opts) - allowed)
    if bad:
        raise SweepError(f"unknown options {bad}; allowed: {sorted(allowed)}")
    description = raw.get("description", "")
    if not isinstance(description, str):
        raise SweepError("description must be a string")
    sweep_name = raw.get("name", name)
    if not isinstance(sweep_name, str) or not sweep_name:
        raise SweepError("name must be a non-empty string")
    spec = SweepSpec(name=sweep_name, description=description, base=base, axes=tuple(axes), cells=cells,
                     options=SweepOptions(**opts), path=path)
    return spec


def load_sweep(path: str | Path) -> SweepSpec:
    """Read and parse a sweep file (a relative ``scenario`` path is taken relative to the file)."""
    p = Path(path)
    raw = _resolve_scenario_paths(read_toml(p, what="sweep", error=SweepError), p.parent)
    try:
        return parse_sweep(raw, name=p.stem, path=str(p.resolve()))
    except SweepError as exc:
        raise SweepError(f"{p}: {exc}") from None


def _resolve_scenario_paths(raw: dict[str, Any], root: Path) -> dict[str, Any]:
    """``scenario`` values that are relative ``.toml`` paths, made absolute against ``root``."""
    def fix(v: Any) -> Any:
        if isinstance(v, str) and v.endswith(".toml") and not Path(v).is_absolute():
            return str((root / v).resolve())
        return v

    out = dict(raw)
    for section in ("base", "grid"):
        table = out.get(section)
        if isinstance(table, dict) and "scenario" in table:
            v = table["scenario"]
            out[section] = {**table, "scenario": [fix(x) for x in v] if isinstance(v, list) else fix(v)}
    cells = out.get("cells")
    if isinstance(cells, list):
        out["cells"] = [{**c, "scenario": fix(c["scenario"])} if isinstance(c, dict) and "scenario" in c else c
                        for c in cells]
    return out
