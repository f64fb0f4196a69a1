"""``bvm calibrate-audio``: calibrate the binaural sensor model from the shipped HRIRs and speech."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from bvm.commands._output import check_output_file

NAME = "calibrate-audio"
HELP = "calibrate the Bayesian binaural sensor model (Fig. 6) and save it to a file (.npz)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=Path, required=True, help="output file (.npz)")
    p.add_argument("--source", choices=("mit", "qu", "sphere"), default="mit",
                   help="HRIRs: MIT KEMAR (1.4 m, elevations), TU Berlin KEMAR (3 m, horizontal) or the sphere model")
    p.add_argument("--quick", action="store_true", help="every 10th direction, one sentence (seconds, for demos)")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")


def run(args: argparse.Namespace) -> int:
    from bvm.audition.calibration import calibrate_default

    from bvm.persistence import atomic_path

    check_output_file(args.out)  # before minutes of calibration, not after
    t0 = time.perf_counter()
    model = calibrate_default(source=args.source, quick=args.quick, progress=not args.no_progress)
    with atomic_path(args.out) as tmp:
        model.save(tmp)
    path = args.out
    print(json.dumps({"out": str(path), "source": args.source, "quick": bool(args.quick),
                      "table_shape": list(model.ild_mean_db.shape), "seconds": round(time.perf_counter() - t0, 1)},
                     indent=2))
    return 0
