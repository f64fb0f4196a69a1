"""``bvm run SCENARIO``: one closed-loop run of the simulated head, written to a results folder."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable

from bvm.experiment import MODALITY_CHOICES, ExperimentConfig, run_experiment

NAME = "run"
HELP = "run a scenario on the simulated IMPEP head (closed loop, simulated time) and save the results"


def add_experiment_arguments(p: argparse.ArgumentParser, *, duration_default: float) -> None:
    """Options shared by ``bvm run`` and ``bvm demo``."""
    d = ExperimentConfig()
    p.add_argument("--duration", type=float, default=duration_default, help="simulated seconds (> 0)")
    p.add_argument("--seed", type=int, default=d.seed, help="seed of all sensor noise")
    p.add_argument("--rate-hz", type=float, default=d.rate_hz, help="map update rate, Hz")
    p.add_argument("--width", type=int, default=d.image_width_px, help="rendered image width, px")
    p.add_argument("--height", type=int, default=d.image_height_px, help="rendered image height, px")
    p.add_argument("--no-egomotion", action="store_true", help="do not run the vestibular filter / map rotation")
    p.add_argument("--viewer-hz", type=float, default=None,
                   help="also write run.rrd for the rerun viewer at this many frames per second (needs bvm[viewer])")
    p.add_argument("--out", required=True, help="results folder")
    p.add_argument("--overwrite", action="store_true", help="replace the results in an existing folder")


def progress_bar(desc: str, total: int) -> Callable[[int, int], None]:
    """A tqdm progress bar advanced once per loop step (on stderr)."""
    from tqdm import tqdm

    bar = tqdm(total=total, desc=desc, unit="step", file=sys.stderr, dynamic_ncols=True)

    def update(done: int, _total: int) -> None:
        bar.update(done - bar.n)
        if done >= total:
            bar.close()

    return update


def config_from_args(args: argparse.Namespace, *, scenario: str, modality: str) -> ExperimentConfig:
    return ExperimentConfig(
        scenario=scenario, modality=modality, duration_s=args.duration, seed=args.seed, rate_hz=args.rate_hz,
        image_width_px=args.width, image_height_px=args.height, egomotion=not args.no_egomotion,
        viewer_rate_hz=args.viewer_hz,
    )


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", help="a shipped scenario name (single_speaker, two_speakers) or a .toml path")
    p.add_argument("--modality", choices=MODALITY_CHOICES, default="fused", help="which senses feed the map")
    add_experiment_arguments(p, duration_default=30.0)
    p.add_argument("--record", default=None, metavar="BAG",
                   help="also write the run's sensor streams as a ROS 2 bag (run.mcap: one MCAP file; "
                        "another path: a rosbag2 folder); topics as in topics/sim_impep.toml")


def run(args: argparse.Namespace) -> int:
    cfg = config_from_args(args, scenario=args.scenario, modality=args.modality)
    recorder = None
    if args.record is not None:
        from bvm.bags import SimRecorder

        recorder = SimRecorder(args.record, overwrite=args.overwrite)
    res = run_experiment(cfg, args.out, overwrite=args.overwrite, progress=progress_bar(args.modality, cfg.n_steps),
                         recorder=recorder)
    m = res.metrics
    if res.interrupted:
        print(f"interrupted after {m['steps']} steps; what was computed is saved in {res.out_dir}", file=sys.stderr)
    print(f"results: {res.out_dir.resolve()}")
    if recorder is not None:
        print(f"  bag: {recorder.path} ({recorder.n_messages} messages)")
    print(f"  first fixation of the speaker: {m['time_to_first_fixation_s']}")
    print(f"  final exploration span: {m['exploration_span_final']:.3f}; "
          f"loop rate (incl. rendering): {m['timing']['rate_including_rendering_hz']:.1f} Hz")
    return 130 if res.interrupted else 0
