"""``bvm replay BAG --topics TOPICS.toml --out DIR``: a recorded bag through the perception loop (open loop)."""

from __future__ import annotations

import argparse
import sys

from bvm.commands.run import add_adaptation_arguments
from bvm.experiment import MODALITY_CHOICES

NAME = "replay"
HELP = "replay a ROS 2 bag (MCAP / rosbag2 / ROS 1) through the perception loop and save the map, gaze log and figures"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("bag", help="a .mcap / .db3 / .bag file or a rosbag2 folder")
    p.add_argument("--topics", default=None,
                   help="topics file (TOML) of the robot; default: topics/sim_impep.toml (the simulator's)")
    p.add_argument("--out", required=True, help="results folder")
    p.add_argument("--modality", choices=MODALITY_CHOICES, default=None,
                   help="which senses feed the map (default: the recording's, else all the topics file has)")
    p.add_argument("--duration", type=float, default=None, help="seconds of the bag to replay (default: all)")
    p.add_argument("--rate-hz", type=float, default=None, help="map update rate, Hz (default: the recording's or 10)")
    p.add_argument("--no-egomotion", action="store_true", help="do not run the vestibular filter / map rotation")
    p.add_argument("--map-bag", default=None,
                   help="also write the map as sensor_msgs/PointCloud2 and the gaze decisions to this bag (.mcap)")
    add_adaptation_arguments(p, needs="needs stereo and audio topics")
    p.add_argument("--overwrite", action="store_true", help="replace the results in an existing folder")


def run(args: argparse.Namespace) -> int:
    from bvm.bags import ReplayConfig, default_topics_path, load_topics, replay_bag
    from bvm.commands.run import crossmodal_from_args, print_adaptation, progress_bar

    topics = load_topics(args.topics if args.topics is not None else default_topics_path())
    cfg = ReplayConfig(modality=args.modality, duration_s=args.duration, rate_hz=args.rate_hz,
                       egomotion=False if args.no_egomotion else None,
                       crossmodal=crossmodal_from_args(args))
    bars: dict[str, object] = {}

    def progress(done: int, total: int) -> None:
        if "bar" not in bars:
            bars["bar"] = progress_bar("replay", total)
        bars["bar"](done, total)  # type: ignore[operator]

    res = replay_bag(args.bag, topics, args.out, config=cfg, overwrite=args.overwrite, map_bag=args.map_bag,
                     progress=progress)
    m = res.metrics
    if res.interrupted:
        print(f"interrupted ({res.interrupted_by}) after {m['steps']} steps; what was computed is saved in "
              f"{res.out_dir}", file=sys.stderr)
    print(f"results: {res.out_dir.resolve()}")
    print(f"  replayed {m['replayed_s']:.1f} s of the bag in {m['wall_s']:.1f} s "
          f"({m['real_time_factor']:.2f} x real time)")
    print_adaptation(m)
    g = m["gaze"]
    if "agreement" in g:
        print(f"  gaze decisions agreeing with the recorded commands: {g['steps_agreeing_with_recorded_commands']}"
              f" of {g['steps']} steps")
    return res.exit_code
