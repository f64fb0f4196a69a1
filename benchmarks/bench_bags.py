"""Benchmark of ROS 2 bags (issue 16): recording overhead and replay speed, on the default run.

Run: ``python benchmarks/bench_bags.py`` (``BVM_BENCH_QUICK=1`` for a short run).

The run is ``bvm run single_speaker`` as shipped (fused, paper grid 10 x 360 x 90, 320 x 240 images,
vision 5 Hz, map 10 Hz, egomotion on). Printed:

- **recording overhead**: the wall and CPU time of the same run (seed 0) without and with
  ``--record run.mcap``, alternated (A B A B ...) so that the machine's load hits both alike, and the
  time spent inside the recorder (serialising, writing, copying the ear signals) as a share of the
  recorded run, which the load of a shared machine disturbs least; the target is <= 10 % more;
- **replay speed**: a 30 s bag (``REPLAY_S``) recorded from that run, replayed through the loop
  (``bvm replay``): the loop's wall time against the 30 s of the bag (real-time factor, target > 1)
  and its CPU time (on a shared machine the wall time also counts the other processes' load),
  reading the bag separately, and the live run's own wall time as the baseline measured in the same
  process (replay runs the same front ends and models, without rendering).
"""

from __future__ import annotations

import os
import statistics
import tempfile
import time
from pathlib import Path

from bvm.bags import SimRecorder, load_topics, read_bag, replay_bag
from bvm.bags.topics import default_topics_path
from bvm.experiment import ExperimentConfig, run_experiment
from bvm.map import BVM

QUICK = os.environ.get("BVM_BENCH_QUICK", "") not in ("", "0")
OVERHEAD_S = 3.0 if QUICK else 10.0
OVERHEAD_REPEATS = 2 if QUICK else 3
REPLAY_S = 5.0 if QUICK else 30.0
TARGET_OVERHEAD = 0.10


def _run(root: Path, name: str, duration_s: float, bag: Path | None) -> tuple[float, float, float]:
    """(wall s, CPU s of this process, seconds inside the recorder) of one run."""
    cfg = ExperimentConfig(duration_s=duration_s)
    rec = SimRecorder(bag) if bag is not None else None
    t0, c0 = time.perf_counter(), time.process_time()
    if run_experiment(cfg, root / name, figures=False, recorder=rec).interrupted:  # a part-run's rate is no rate
        raise SystemExit(f"the {name} run was interrupted: no table")
    return time.perf_counter() - t0, time.process_time() - c0, rec.seconds if rec is not None else 0.0


def main() -> None:
    topics = load_topics(default_topics_path())
    with tempfile.TemporaryDirectory(prefix="bvm-bench-bags-") as tmp:
        root = Path(tmp)
        _run(root, "warm", 1.0, None)  # compile / load every kernel first
        plain, recorded = [], []
        for k in range(OVERHEAD_REPEATS):
            plain.append(_run(root, f"plain{k}", OVERHEAD_S, None))
            recorded.append(_run(root, f"rec{k}", OVERHEAD_S, root / f"rec{k}.mcap"))
        p, r = (statistics.median(x[0] for x in runs) for runs in (plain, recorded))
        p_cpu, r_cpu = (statistics.median(x[1] for x in runs) for runs in (plain, recorded))
        inside = statistics.median(x[2] / x[0] for x in recorded)
        bag_mb = (root / "rec0.mcap").stat().st_size / 1e6

        live_s = _run(root, "live30", REPLAY_S, root / "run30.mcap")[0]
        t0 = time.perf_counter()
        streams = read_bag(root / "run30.mcap", topics)
        read_s = time.perf_counter() - t0
        res = replay_bag(root / "run30.mcap", topics, root / "replay", figures=False)
        loop_s, cpu_s = res.metrics["wall_s"], res.metrics["cpu_s"]
        map_diff = float(abs(BVM.load(root / "replay" / "map.h5").state - BVM.load(root / "live30" / "map.h5").state).max())
        n_pairs = streams.stereo.t.size if streams.stereo is not None else 0

    print(f"recording overhead, {OVERHEAD_S:g} s default fused run, median of {OVERHEAD_REPEATS} alternated pairs")
    print(f"{'':28s} {'wall s':>8s} {'ratio':>7s} {'CPU s':>8s} {'ratio':>7s}")
    print(f"{'run (baseline)':28s} {p:8.2f} {1.0:7.3f} {p_cpu:8.2f} {1.0:7.3f}")
    print(f"{'run --record run.mcap':28s} {r:8.2f} {r / p:7.3f} {r_cpu:8.2f} {r_cpu / p_cpu:7.3f}   bag {bag_mb:.1f} MB")
    print(f"{'time inside the recorder':28s} {100 * inside:7.1f} % of the recorded run's wall time; target <= "
          f"{100 * TARGET_OVERHEAD:.0f} %: {'met' if inside <= TARGET_OVERHEAD else 'NOT met'}")
    print(f"  all runs, wall s: plain {[round(x[0], 2) for x in plain]}, recorded {[round(x[0], 2) for x in recorded]}"
          f" (load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores)")
    print()
    print(f"replay of a {REPLAY_S:g} s bag ({n_pairs} stereo pairs), default settings")
    print(f"{'':28s} {'wall s':>8s} {'x real time':>12s}")
    print(f"{'live run, recorded (base)':28s} {live_s:8.2f} {REPLAY_S / live_s:12.2f}")
    print(f"{'replay loop':28s} {loop_s:8.2f} {REPLAY_S / loop_s:12.2f}   "
          f"target > 1: {'met' if REPLAY_S / loop_s > 1 else 'NOT met'}; replay / live = {loop_s / live_s:.2f}")
    print(f"{'replay loop, CPU time':28s} {cpu_s:8.2f} {REPLAY_S / cpu_s:12.2f}   (this process's CPU seconds, "
          f"all threads; load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores)")
    print(f"{'reading the bag':28s} {read_s:8.2f} {REPLAY_S / read_s:12.2f}")
    print(f"{'replay incl. reading':28s} {loop_s + read_s:8.2f} {REPLAY_S / (loop_s + read_s):12.2f}")
    g = res.metrics["gaze"]
    print(f"  round trip: gaze decisions agreeing with the recorded ones {g['steps_agreeing_with_recorded_commands']}"
          f" / {g['steps']}; map state max difference replay - live {map_diff:.3g}")


if __name__ == "__main__":
    main()
