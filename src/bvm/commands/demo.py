"""``bvm demo``: the paper's single-speaker scenario audio-only, vision-only and fused (Figs. 11-12)."""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

from bvm.commands.run import add_experiment_arguments, config_from_args, progress_bar
from bvm.experiment import comparison_table, run_demo
from bvm.experiment.demo import DEMO_SNAPSHOTS_S

NAME = "demo"
HELP = "run the single-speaker scenario in all three modalities and write Fig. 11/12 reproductions"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", default="single_speaker", help="scenario name or .toml path")
    add_experiment_arguments(p, duration_default=30.0)


def run(args: argparse.Namespace) -> int:
    t0 = time.perf_counter()
    base = replace(config_from_args(args, scenario=args.scenario, modality="fused"), snapshot_times_s=DEMO_SNAPSHOTS_S)
    results = run_demo(args.out, base=base, overwrite=args.overwrite, progress_factory=progress_bar)
    print(comparison_table(results))
    stopped = [r for r in results.values() if r.interrupted]
    if stopped:
        print(f"interrupted ({stopped[0].interrupted_by}): the runs so far are saved", file=sys.stderr)
    out = Path(args.out).resolve()
    print(f"\nfinished in {time.perf_counter() - t0:.0f} s; results in {out}:")
    for p in sorted(out.glob("*.png")) + [out / "comparison.md"] + sorted(out.glob("*/metrics.json")):
        print(f"  {p}")
    return stopped[0].exit_code if stopped else 0
