"""``bvm sweep SWEEP.toml --out DIR``: many runs over a grid of configurations and seeds, summarised
with confidence intervals (``bvm.sweep``)."""

from __future__ import annotations

import argparse
import sys

from bvm.sweep import EXECUTORS, load_sweep, make_executor, run_sweep
from bvm.sweep.runner import validate_runs

NAME = "sweep"
HELP = "run a sweep (scenarios x modalities x parameters x seeds) on Ray or serially, and summarise it"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("sweep", help="a sweep file (.toml; see sweeps/paper_comparison.toml)")
    p.add_argument("--out", required=True, help="sweep folder (a rerun skips the runs finished there)")
    p.add_argument("--executor", choices=EXECUTORS, default="ray",
                   help="ray: one Ray task per run (default: a local Ray instance); local: serially, without Ray")
    p.add_argument("--address", default=None,
                   help="Ray cluster address (e.g. ray://head:10001 or auto); default: start Ray on this machine")
    p.add_argument("--check", action="store_true",
                   help="validate the sweep (keys, values, scenarios) and list its runs; run nothing")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    spec = load_sweep(args.sweep)
    executor = make_executor(args.executor, address=args.address)
    if args.check:
        runs = spec.expand()
        validate_runs(runs, prepare_models=False)
        for r in runs:
            print(r.run_id)
        print(f"{len(runs)} runs in {len({r.cell for r in runs})} cells: valid", file=sys.stderr)
        return 0
    report = run_sweep(spec, args.out, executor=executor, progress=not args.no_progress)
    done, skipped, failed = report.count("done"), report.count("skipped"), report.count("failed")
    print(f"sweep {spec.name}: {done} runs done, {skipped} already done, {failed} failed "
          f"in {report.wall_s:.1f} s; results in {report.out_dir}")
    for rid, err in report.errors.items():
        print(f"  failed {rid}: {err}", file=sys.stderr)
    if report.interrupted:
        left = report.count("pending") + report.count("interrupted")
        print(f"interrupted: {left} runs left; rerun the same command to finish them", file=sys.stderr)
        return 130
    print(f"summary: {report.summaries['summary_md']}")
    return 1 if failed else 0
