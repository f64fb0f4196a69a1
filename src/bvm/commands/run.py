"""``bvm run SCENARIO``: one closed-loop run of the simulated head, written to a results folder."""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable
from dataclasses import replace

from bvm.experiment import MODALITY_CHOICES, ExperimentConfig, run_experiment
from bvm.experiment.config import EQUATION_SETS
from bvm.loop.crossmodal import LABEL_SEEDS, CrossModalConfig
from bvm.sim.config import HRTF_CHOICES
from bvm.sim.scenario import shipped_scenario_names

NAME = "run"
HELP = "run a scenario on the simulated IMPEP head (closed loop, simulated time) and save the results"

#: Longest simulated run the CLI starts, seconds (an hour of simulated time is about an hour of wall time).
MAX_DURATION_S = 3600.0
#: Most loop steps the CLI starts (duration x rate): an hour at 10 Hz.
MAX_STEPS = 36_000
#: Largest rendered image side, pixels.
MAX_IMAGE_SIDE_PX = 4096


def _positive(upper: float, unit: str) -> Callable[[str], float]:
    """An argparse type: a finite number in (0, upper], with a message that says so."""
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be a number of {unit}, got {text!r}") from None
        if not (math.isfinite(value) and 0 < value <= upper):
            raise argparse.ArgumentTypeError(f"must be in (0, {upper:g}] {unit}, got {text}")
        return value
    return parse


def _image_side(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number of pixels, got {text!r}") from None
    if not 16 <= value <= MAX_IMAGE_SIDE_PX:
        raise argparse.ArgumentTypeError(f"must be in [16, {MAX_IMAGE_SIDE_PX}] pixels, got {value}")
    return value


def add_experiment_arguments(p: argparse.ArgumentParser, *, duration_default: float) -> None:
    """Options shared by ``bvm run`` and ``bvm demo``."""
    d = ExperimentConfig()
    p.add_argument("--duration", type=_positive(MAX_DURATION_S, "simulated seconds"), default=duration_default,
                   help=f"simulated seconds, in (0, {MAX_DURATION_S:g}] (default {duration_default:g})")
    p.add_argument("--seed", type=int, default=d.seed, help="seed of all sensor noise")
    p.add_argument("--rate-hz", type=_positive(1000.0, "Hz"), default=d.rate_hz, help="map update rate, Hz")
    p.add_argument("--width", type=_image_side, default=d.image_width_px, help="rendered image width, px")
    p.add_argument("--height", type=_image_side, default=d.image_height_px, help="rendered image height, px")
    p.add_argument("--no-egomotion", action="store_true", help="do not run the vestibular filter / map rotation")
    p.add_argument("--equations", choices=EQUATION_SETS, default=d.equations,
                   help="'printed': the paper's equations as printed where bvm departs from them "
                        "(docs/design.md); default %(default)s")
    p.add_argument("--viewer-hz", type=_positive(1000.0, "Hz"), default=None,
                   help="also write run.rrd for the rerun viewer at this many frames per second (needs bvm[viewer])")
    p.add_argument("--out", required=True, help="results folder")
    p.add_argument("--overwrite", action="store_true", help="replace the results in an existing folder")


def progress_bar(desc: str, total: int) -> Callable[[int, int], None]:
    """A tqdm progress bar (on stderr), drawn at the first call: runs call it with 0 once
    their input is checked and built, so an error is never printed after an empty bar."""
    bar = None

    def update(done: int, _total: int) -> None:
        nonlocal bar
        if bar is None:
            from tqdm import tqdm

            bar = tqdm(total=total, desc=desc, unit="step", file=sys.stderr, dynamic_ncols=True)
        bar.update(done - bar.n)
        if done >= total:
            bar.close()

    return update


def print_adaptation(metrics: dict) -> None:
    """One line on what vision taught audition (``metrics["audition_adaptation"]``), if it ran."""
    a = metrics.get("audition_adaptation")
    if a is None:
        return
    fit = a["fits"][-1] if a["fits"] else None
    print(f"  audio adaptation: {a['n_labelled']} blocks labelled by vision, {len(a['fits'])} fits"
          + (f", last: midline {fit['offset_deg']:+.2f} deg, ITD scale {fit['itd_scale']:.3f}" if fit else ""))


def add_adaptation_arguments(p: argparse.ArgumentParser, *, needs: str) -> None:
    """``--adapt-audio`` and ``--label-seed`` (:func:`crossmodal_from_args`); ``needs``: what the run must have."""
    p.add_argument("--adapt-audio", action="store_true",
                   help="vision labels the talker's blocks and the loop refits the binaural model to the robot's "
                        f"head (bvm.loop.crossmodal; {needs})")
    p.add_argument("--label-seed", choices=LABEL_SEEDS, default=None,
                   help="with --adapt-audio: where a visual label's blob starts (CrossModalConfig.label_seed; "
                        "default depth; angle or angle_then_depth where other things stand near the talker)")


def crossmodal_from_args(args: argparse.Namespace) -> CrossModalConfig | None:
    """The adapter's options from ``--adapt-audio`` / ``--label-seed`` (None: no adaptation)."""
    if not args.adapt_audio:
        if args.label_seed is not None:
            raise ValueError("--label-seed only applies with --adapt-audio")
        return None
    return CrossModalConfig() if args.label_seed is None else CrossModalConfig(label_seed=args.label_seed)


def config_from_args(args: argparse.Namespace, *, scenario: str, modality: str) -> ExperimentConfig:
    cfg = ExperimentConfig(
        scenario=scenario, modality=modality, duration_s=args.duration, seed=args.seed, rate_hz=args.rate_hz,
        image_width_px=args.width, image_height_px=args.height, egomotion=not args.no_egomotion,
        viewer_rate_hz=args.viewer_hz, equations=args.equations,
    )
    if cfg.n_steps > MAX_STEPS:
        raise ValueError(f"--duration {args.duration:g} s at --rate-hz {args.rate_hz:g} is {cfg.n_steps:,} steps; "
                         f"the CLI runs at most {MAX_STEPS:,} (an hour at 10 Hz)")
    return cfg


def add_arguments(p: argparse.ArgumentParser) -> None:
    names = ", ".join(shipped_scenario_names())
    p.add_argument("scenario", help=f"a shipped scenario name ({names}) or a .toml path")
    p.add_argument("--modality", choices=MODALITY_CHOICES, default="fused", help="which senses feed the map")
    add_experiment_arguments(p, duration_default=30.0)
    p.add_argument("--ears", choices=HRTF_CHOICES, default=None,
                   help="the simulated robot's head (HRIRs), replacing the scenario's sim.ears.hrtf")
    p.add_argument("--room-rt60", type=float, default=None, metavar="S",
                   help="reverberation time of the simulated room, seconds (0: anechoic), replacing the "
                        "scenario's sim.ears.rt60_s")
    p.add_argument("--audio-model-head", choices=HRTF_CHOICES, default=None,
                   help="the head the binaural model was calibrated on (default: the ears' own; only "
                        "qu_kemar_3m ships a model, others are calibrated once and cached)")
    add_adaptation_arguments(p, needs="fused modality only")
    p.add_argument("--record", default=None, metavar="BAG",
                   help="also write the run's sensor streams as a ROS 2 bag (run.mcap: one MCAP file; "
                        "another path: a rosbag2 folder); topics as in topics/sim_impep.toml")


def run(args: argparse.Namespace) -> int:
    cfg = replace(config_from_args(args, scenario=args.scenario, modality=args.modality), ears_hrtf=args.ears,
                  room_rt60_s=args.room_rt60, audition_head=args.audio_model_head,
                  crossmodal=crossmodal_from_args(args))
    recorder = None
    if args.record is not None:
        from bvm.bags import SimRecorder

        recorder = SimRecorder(args.record, overwrite=args.overwrite)
    res = run_experiment(cfg, args.out, overwrite=args.overwrite, progress=progress_bar(args.modality, cfg.n_steps),
                         recorder=recorder)
    m = res.metrics
    if res.interrupted:
        print(f"interrupted ({res.interrupted_by}) after {m['steps']} steps; what was computed is saved in "
              f"{res.out_dir}", file=sys.stderr)
    print(f"results: {res.out_dir.resolve()}")
    if recorder is not None:
        print(f"  bag: {recorder.path} ({recorder.n_messages} messages)")
    print(f"  first fixation of the speaker: {m['time_to_first_fixation_s']}")
    print_adaptation(m)
    rate = m["timing"]["rate_including_rendering_hz"]
    print(f"  final exploration span: {m['exploration_span_final']:.3f}; "
          f"loop rate (incl. rendering, excl. compilation): {rate if rate is None else round(rate, 1)} Hz")
    return res.exit_code
