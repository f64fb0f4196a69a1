"""``bvm export MAP.h5 --format {ply,pcd,bt}``: a saved map's occupied cells in a standard format."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from bvm.experiment.metrics import OCCUPIED_THRESHOLD
from bvm.export import DEFAULT_VOXEL_M, EXPORT_FORMATS, FRAMES

NAME = "export"
HELP = "export a saved map (map.h5) as a PLY / PCD point cloud or an OctoMap .bt"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("map", help="a map.h5 written by bvm run / bvm replay")
    p.add_argument("--format", choices=EXPORT_FORMATS, required=True, dest="fmt", help="output format")
    p.add_argument("--out", default=None, help="output file (default: the map's name with the format's suffix)")
    p.add_argument("--threshold", type=float, default=OCCUPIED_THRESHOLD,
                   help="cells with P(O=1) above this are exported")
    p.add_argument("--frame", choices=FRAMES, default="ros",
                   help="ros: x forward, y left, z up (REP 103); bvm: X right, Y down, Z forward")
    p.add_argument("--resolution-m", type=float, default=DEFAULT_VOXEL_M, help="OctoMap voxel edge (bt only), m")


def run(args: argparse.Namespace) -> int:
    from bvm.export import export_map

    src = Path(args.map)
    if not src.is_file():
        raise FileNotFoundError(f"map file {src} not found")
    out = Path(args.out) if args.out is not None else src.with_suffix(f".{args.fmt}")
    summary = export_map(src, out, fmt=args.fmt, threshold=args.threshold, frame=args.frame,
                         resolution_m=args.resolution_m)
    print(json.dumps(summary, indent=2))
    return 0
