"""``bvm calibrate-stereo FOLDER --square-mm 24 --out FILE``: chessboard stereo calibration of a folder of pairs.

The folder holds the pairs under any common naming (``left01.jpg``/``right01.jpg``,
``left_01.png``/``right_01.png``, ``L_0001.png``/``R_0001.png``, ``left/`` + ``right/`` or
``L/`` + ``R/`` sub-folders: :mod:`bvm.vision.image_pairs`). The square size is required: it
sets the unit of the baseline, and a wrong one gives a wrong baseline without any other sign.
Outlying corners are listed by file and corner with what was done about them. The result
(rectified camera, OpenCV matrices, residual statistics, ``sigma_min`` at ``--rho-max`` and the
figure it came from) is saved as JSON; ``bvm.vision.load_stereo_calibration(FILE)`` reads it
back (``.camera``: the :class:`~bvm.vision.StereoCamera`; ``.vision_model(spec)``: the sensor model).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2

from bvm.vision.calibration import CalibrationConfig, calibrate_stereo, sigma_min_from_reprojection
from bvm.vision.image_pairs import find_image_pairs

NAME = "calibrate-stereo"
HELP = "calibrate a stereo pair from chessboard image pairs (left01/right01, L/ + R/, ...) and save JSON"

#: Exit code for bad input (argparse's convention).
_EXIT_BAD_INPUT = 2
_MM_PER_M = 1000.0


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("folder", type=Path, help="folder with the chessboard pairs (left01.jpg/right01.jpg, L/ + R/, ...)")
    p.add_argument("--out", type=Path, required=True, help="output JSON file")
    p.add_argument("--board", default="9x6", help="inner corners COLSxROWS (default 9x6)")
    size = p.add_mutually_exclusive_group(required=True)
    size.add_argument("--square-mm", type=float, help="side of one chessboard square in millimetres (measure it)")
    size.add_argument("--square-m", type=float, help="the same in metres")
    p.add_argument("--swap", action="store_true", help="the files named left are the right camera's (swap them)")
    p.add_argument("--rho-max", type=float, default=2.5,
                   help="grid reach in metres at which sigma_min is evaluated (default 2.5)")


def _error(msg: str) -> int:
    print(f"bvm {NAME}: error: {msg}", file=sys.stderr)
    return _EXIT_BAD_INPUT


def run(args: argparse.Namespace) -> int:
    try:
        cols, rows = (int(v) for v in args.board.lower().split("x"))
    except ValueError:
        return _error(f"--board must look like 9x6 (inner corners), got {args.board!r}")
    square_m = args.square_m if args.square_m is not None else args.square_mm / _MM_PER_M
    if not square_m > 0:
        return _error(f"the square size must be > 0, got {args.square_mm if args.square_m is None else args.square_m}")
    try:
        found = find_image_pairs(args.folder)
    except ValueError as exc:
        return _error(str(exc))
    pairs = [(b, a) for a, b in found.pairs] if args.swap else list(found.pairs)
    print(f"{len(pairs)} pairs ({found.layout}{', swapped' if args.swap else ''}) in {args.folder}; "
          f"board {cols}x{rows} inner corners, squares {square_m * _MM_PER_M:g} mm")
    for f in found.unpaired:
        print(f"warning: {f} has no partner image; skipped", file=sys.stderr)
    names = [(str(a), str(b)) for a, b in pairs]
    lefts = [cv2.imread(str(a), cv2.IMREAD_GRAYSCALE) for a, _ in pairs]
    rights = [cv2.imread(str(b), cv2.IMREAD_GRAYSCALE) for _, b in pairs]
    config = CalibrationConfig()
    try:
        calib = calibrate_stereo(lefts, rights, board_size=(cols, rows), square_size_m=square_m,
                                 config=config, names=names)
    except ValueError as exc:
        return _error(str(exc))
    for _, reason in calib.dropped:
        print(f"warning: pair left out: {reason}", file=sys.stderr)
    for o in calib.outliers:
        print(f"warning: {o.message()}", file=sys.stderr)
    sigma = calib.sigma_min_m(rho_m=args.rho_max)
    sigma_rms = sigma_min_from_reprojection(calib.camera, calib.rms_error_px, rho_m=args.rho_max)
    cam = calib.camera
    calib.save(args.out, pairs=[[a.name, b.name] for a, b in pairs], swapped=bool(args.swap),
               rho_max_m=args.rho_max, sigma_min_m=sigma, sigma_min_from_rms_m=sigma_rms)
    n_corners = 2 * len(calib.used_pairs) * cols * rows
    print(f"{len(calib.used_pairs)}/{len(pairs)} pairs used; f = {cam.focal_px:.2f} px, "
          f"baseline = {cam.baseline_m * _MM_PER_M:.2f} mm")
    print(f"corner residuals over {n_corners} corners: rms {calib.rms_error_px:.3f} px, median "
          f"{calib.median_error_px:.3f} px, max {calib.max_error_px:.3f} px")
    print(f"sigma_min({args.rho_max:g} m) = {sigma * _MM_PER_M:.1f} mm from the corner-error bound "
          f"e = {calib.error_bound_px:.3f} px ({config.bound_coverage:.1%} Rayleigh quantile from the median "
          f"residual); from the rms it would be {sigma_rms * _MM_PER_M:.1f} mm")
    print(f"saved {args.out}")
    return 0
