"""``bvm calibrate-imu-camera POSES.csv --intrinsics FILE --out FILE``: the IMU-to-camera rotation.

Lobo & Dias' gravity-vector alignment (``bvm.vision.imu_camera``): N static poses of the rig in
front of a chessboard hung vertically. ``POSES.csv`` has a header and one row per pose:

- ``image,ax,ay,az``: the image file (relative to the CSV's folder) and the accelerometer's mean
  specific force in the IMU frame, m/s^2 (optional columns ``accel_std`` m/s^2 and
  ``gx,gy,gz`` rad/s enable the static-pose checks); or
- ``image,t_start_s,t_end_s``: the static interval of each pose in the IMU stream given with
  ``--imu IMU.csv`` (columns ``t_s,gx,gy,gz,ax,ay,az``; rad/s, m/s^2). The means, the checks and,
  with ``--hand-eye``, the gyro rotations between poses come from the stream.

The camera: ``--stereo-calibration`` (a ``bvm calibrate-stereo`` file; the images are the raw
left camera's, and the result is taken into the rectified head frame with its ``R1``) or
``--intrinsics`` (JSON with ``K`` 3x3 and ``D``; the images' camera frame is the head frame).
The result (:data:`bvm.vision.imu_camera.IMU_CAMERA_FORMAT`) is what
``bvm.loop.VestibularEgomotion.from_calibration`` and
``bvm.vision.imu_camera.load_imu_camera_calibration`` read.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

import cv2
import numpy as np

from bvm.vision.calibration import load_stereo_calibration
from bvm.vision.imu_camera import ImuCameraConfig, StaticPose, calibrate_imu_camera, integrate_gyro

NAME = "calibrate-imu-camera"
HELP = "IMU-to-camera rotation from static views of a vertical chessboard and the sensed gravity (Lobo & Dias)"

_EXIT_BAD_INPUT = 2
_STREAM_COLUMNS = ("t_s", "gx", "gy", "gz", "ax", "ay", "az")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("poses", type=Path, help="CSV: image,ax,ay,az (means) or image,t_start_s,t_end_s (with --imu)")
    p.add_argument("--out", type=Path, required=True, help="output JSON file (bvm-imu-camera/1)")
    cam = p.add_mutually_exclusive_group(required=True)
    cam.add_argument("--stereo-calibration", type=Path, help="bvm calibrate-stereo JSON (raw left images)")
    cam.add_argument("--intrinsics", type=Path, help='JSON {"K": 3x3, "D": [...]} of the imaging camera')
    p.add_argument("--imu", type=Path, help="IMU stream CSV t_s,gx,gy,gz,ax,ay,az (rad/s, m/s^2)")
    p.add_argument("--board", default="9x6", help="inner corners COLSxROWS (default 9x6)")
    p.add_argument("--board-vertical", choices=("x", "y"), default="y",
                   help="board axis that hangs vertically: y = down the corner columns (default), x = along rows")
    p.add_argument("--hand-eye", action="store_true", help="refine with gyro vs camera rotations (needs --imu)")


def _error(msg: str) -> int:
    print(f"bvm {NAME}: error: {msg}", file=sys.stderr)
    return _EXIT_BAD_INPUT


def _read_csv(path: Path) -> tuple[list[str], list[dict[str, str]]]:
    try:
        with path.open(newline="") as fh:
            reader = csv.DictReader(fh)
            rows = list(reader)
            return [c.strip() for c in (reader.fieldnames or [])], rows
    except FileNotFoundError:
        raise ValueError(f"{path}: no such file") from None
    except (UnicodeDecodeError, csv.Error) as exc:
        raise ValueError(f"{path}: not a CSV file ({exc})") from None


def _floats(row: dict[str, str], names: tuple[str, ...], where: str) -> np.ndarray:
    try:
        return np.array([float(row[n]) for n in names])
    except (KeyError, TypeError, ValueError):
        raise ValueError(f"{where}: {', '.join(names)} must be numbers, got "
                         f"{[row.get(n) for n in names]}") from None


def _camera(args) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    if args.stereo_calibration is not None:
        c = load_stereo_calibration(args.stereo_calibration)
        return c.K1, c.D1, c.R1
    try:
        d = json.loads(args.intrinsics.read_text())
        K = np.asarray(d["K"], dtype=np.float64)
        D = np.asarray(d.get("D", np.zeros(5)), dtype=np.float64).ravel()
    except FileNotFoundError:
        raise ValueError(f"{args.intrinsics}: no such file") from None
    except (json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"{args.intrinsics}: need JSON with K (3x3) and D ({type(exc).__name__}: {exc})") from None
    if K.shape != (3, 3) or not np.all(np.isfinite(K)):
        raise ValueError(f"{args.intrinsics}: K must be a finite 3x3 matrix, got shape {K.shape}")
    return K, D, None


def _load_stream(path: Path) -> np.ndarray:
    cols, rows = _read_csv(path)
    missing = [c for c in _STREAM_COLUMNS if c not in cols]
    if missing:
        raise ValueError(f"{path}: missing columns {missing} (need {', '.join(_STREAM_COLUMNS)})")
    data = np.array([_floats(r, _STREAM_COLUMNS, f"{path} line {k + 2}") for k, r in enumerate(rows)])
    if data.shape[0] < 2 or np.any(np.diff(data[:, 0]) <= 0):
        raise ValueError(f"{path}: need at least 2 samples with increasing t_s")
    return data


def _poses(args) -> tuple[list[StaticPose], list]:
    cols, rows = _read_csv(args.poses)
    if "image" not in cols or not rows:
        raise ValueError(f"{args.poses}: need a header with 'image' and one row per pose")
    folder = args.poses.parent
    by_means = all(c in cols for c in ("ax", "ay", "az"))
    by_intervals = all(c in cols for c in ("t_start_s", "t_end_s"))
    if not (by_means or by_intervals):
        raise ValueError(f"{args.poses}: give ax,ay,az (accelerometer means) or t_start_s,t_end_s (with --imu)")
    stream = None
    if by_intervals and not by_means:
        if args.imu is None:
            raise ValueError(f"{args.poses} gives static intervals: pass the IMU stream with --imu")
        stream = _load_stream(args.imu)
    if args.hand_eye and stream is None:
        raise ValueError("--hand-eye needs the IMU stream (--imu) and static intervals in the poses file")
    poses, intervals = [], []
    for k, row in enumerate(rows):
        where = f"{args.poses} line {k + 2}"
        name = (row.get("image") or "").strip()
        path = folder / name
        img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE) if name else None
        if img is None:
            raise ValueError(f"{path}: the image could not be read (missing, empty or not an image file)")
        if stream is None:
            std = float(row["accel_std"]) if row.get("accel_std") else None
            gyro = _floats(row, ("gx", "gy", "gz"), where) if all(row.get(c) for c in ("gx", "gy", "gz")) else None
            poses.append(StaticPose(name, img, _floats(row, ("ax", "ay", "az"), where), std, gyro))
            continue
        t0, t1 = _floats(row, ("t_start_s", "t_end_s"), where)
        sel = (stream[:, 0] >= t0) & (stream[:, 0] <= t1)
        if sel.sum() < 2:
            raise ValueError(f"{where}: fewer than 2 IMU samples between t_start_s {t0} and t_end_s {t1}")
        acc, gyr = stream[sel, 4:7], stream[sel, 1:4]
        poses.append(StaticPose(name, img, acc.mean(0), float(np.linalg.norm(acc, axis=1).std()), gyr.mean(0)))
        intervals.append((t0, t1))
    motions = []
    if args.hand_eye:
        bias = np.median([p.gyro_mean_rad_s for p in poses], axis=0)
        t = stream[:, 0]
        for i in range(len(intervals) - 1):
            sel = (t > intervals[i][1]) & (t <= intervals[i + 1][0])
            idx = np.flatnonzero(sel)
            if idx.size == 0 or idx[0] == 0:
                continue
            dt = t[idx] - t[idx - 1]
            motions.append((i, i + 1, integrate_gyro(stream[idx, 1:4], dt, bias_rad_s=bias)))
    return poses, motions


def run(args: argparse.Namespace) -> int:
    try:
        cols, rows = (int(v) for v in args.board.lower().split("x"))
    except ValueError:
        return _error(f"--board must look like 9x6 (inner corners), got {args.board!r}")
    try:
        K, D, R1 = _camera(args)
        poses, motions = _poses(args)
        calib = calibrate_imu_camera(poses, K=K, D=D, board_size=(cols, rows), R_head_cam=R1, motions=motions,
                                     config=ImuCameraConfig(board_vertical_axis=args.board_vertical))
    except (ValueError, FileNotFoundError) as exc:
        return _error(str(exc))
    for w in calib.warnings:
        print(f"warning: {w}", file=sys.stderr)
    print(f"{sum(p.used for p in calib.poses)}/{len(poses)} poses used; gravity directions span "
          f"{calib.spread_deg:.1f} deg; rms residual {calib.rms_residual_deg:.3f} deg")
    for p in calib.poses:
        print(f"  {p.name}: residual {p.residual_deg:.3f} deg{'' if p.used else ' (left out: ' + p.note + ')'}")
    if calib.hand_eye and calib.hand_eye.get("used"):
        print(f"hand-eye refinement over {len(calib.hand_eye['motions'])} motions changed the rotation by "
              f"{calib.hand_eye['change_from_gravity_only_deg']:.3f} deg")
    print(f"R_head_imu ({calib.head_frame}):")
    for r in calib.R_head_imu:
        print("  [" + ", ".join(f"{x:+.6f}" for x in r) + "]")
    calib.save(args.out)
    print(f"saved {args.out}")
    return 0
