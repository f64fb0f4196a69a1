"""``bvm adapt-audio``: adapt a binaural model to the robot's head from recordings of known direction."""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
import time
from pathlib import Path

from bvm.audition.adaptation import ITD_SCALE_CHOICES
from bvm.commands._output import check_output_file

NAME = "adapt-audio"
HELP = ("adapt a binaural model (.npz) to the head it runs on: its acoustic midline and ITD scale fitted on "
        "binaural recordings of sounds at known directions (e.g. a talker the cameras see)")

#: Columns of the labels file; ``elevation_deg`` is optional (0).
COLUMNS = ("wav", "azimuth_deg")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("labels", type=Path,
                   help="CSV with columns wav,azimuth_deg[,elevation_deg]: a two-channel recording (left, right; "
                        "path relative to the CSV) and the sound's head-frame direction, degrees (azimuth "
                        "clockwise from straight ahead, to the right positive)")
    p.add_argument("--out", type=Path, required=True, help="adapted model (.npz); the fit is written beside it (.json)")
    p.add_argument("--model", type=Path, default=None,
                   help="model to adapt (default: the shipped TU Berlin KEMAR model, binaural_qu_kemar_3m.npz)")
    p.add_argument("--block-s", type=float, default=0.5, help="seconds per labelled block (default 0.5)")
    p.add_argument("--itd-scale", choices=ITD_SCALE_CHOICES, default="always",
                   help="fit the head's ITD scale with its midline always (default), or only when the labels' "
                        "evidence asks for it (e.g. in a reverberant room)")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")


def _read_labels(path: Path) -> list[tuple[Path, float, float]]:
    if not path.is_file():
        raise FileNotFoundError(f"labels file not found: {path}")
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        missing = [c for c in COLUMNS if c not in (reader.fieldnames or [])]
        if missing:
            raise ValueError(f"{path}: missing column(s) {', '.join(missing)} (need wav,azimuth_deg[,elevation_deg])")
        rows = []
        for line, r in enumerate(reader, start=2):
            try:
                az, el = float(r["azimuth_deg"]), float(r.get("elevation_deg") or 0.0)
            except ValueError:
                raise ValueError(f"{path}, line {line}: azimuth_deg / elevation_deg must be numbers") from None
            if not (math.isfinite(az) and math.isfinite(el) and abs(el) <= 90.0):
                raise ValueError(f"{path}, line {line}: a finite azimuth and an elevation within +-90 deg are needed")
            rows.append((path.parent / r["wav"], az, el))
    if not rows:
        raise ValueError(f"{path} lists no recording")
    return rows


def run(args: argparse.Namespace) -> int:
    import numpy as np
    from tqdm import tqdm

    from bvm.audition import AdaptationConfig, BinauralFrontEnd, BinauralSensorModel, adapt_model, fit_adaptation
    from bvm.audition.synthesis import load_binaural
    from bvm.datasets import data_path
    from bvm.persistence import atomic_path

    check_output_file(args.out)
    if not (math.isfinite(args.block_s) and args.block_s > 0):
        raise ValueError(f"--block-s must be a positive number of seconds, got {args.block_s}")
    t0 = time.perf_counter()
    model_path = data_path("calibration", "binaural_qu_kemar_3m.npz") if args.model is None else args.model
    model = BinauralSensorModel.load(model_path)
    rows = _read_labels(args.labels)
    fe = BinauralFrontEnd(model.config)
    cues, az, el = [], [], []
    with tqdm(total=len(rows), desc="recordings", unit="file", disable=args.no_progress) as bar:
        for wav, a, e in rows:
            x, fs = load_binaural(wav)
            n = int(round(args.block_s * fs))
            if x.shape[1] < n:
                raise ValueError(f"{wav} is shorter than one block "
                                 f"({x.shape[1] / fs:.2f} s < --block-s {args.block_s})")
            fe.reset()  # each recording its own noise floor
            for k in range(x.shape[1] // n):
                cues.append(fe.process(x[:, k * n: (k + 1) * n], fs))
                az.append(math.radians(a))
                el.append(math.radians(e))
            bar.update()
    config = AdaptationConfig(itd_scale_choice=args.itd_scale)
    fit = fit_adaptation(model, cues, np.asarray(az), elevation_rad=np.asarray(el), config=config)
    adapted = adapt_model(model, offset_rad=fit.offset_rad, itd_scale=fit.itd_scale)
    with atomic_path(args.out) as tmp:
        adapted.save(tmp)
    info = {"out": str(args.out), "model": str(model_path), "labels": str(args.labels),
            "blocks": len(cues), "blocks_heard": fit.n_blocks,
            "midline_offset_deg": round(math.degrees(fit.offset_rad), 3),
            "midline_offset_sd_deg": round(math.degrees(fit.offset_sd_rad), 3),
            "itd_scale": round(fit.itd_scale, 4), "itd_scale_sd": round(fit.itd_scale_sd, 4),
            "log_score_gain_nats_per_block": round(fit.log_score_gain, 4),
            "itd_scale_log_evidence_ratio_nats": round(fit.log_evidence_ratio, 4), "itd_scale_fitted": fit.scale_fitted,
            "config": dataclasses.asdict(config),
            "block_s": args.block_s, "seconds": round(time.perf_counter() - t0, 1)}
    side = args.out.with_suffix(".json")
    with atomic_path(side) as tmp:
        Path(tmp).write_text(json.dumps(info, indent=2))
    print(json.dumps(info, indent=2))
    return 0
