"""Benchmark of the vestibular filter on the BROAD trials, side by side with peer filters.

Tables (all figures measured in this run):

1. Accuracy on the five shipped BROAD trials (optical ground truth, ``movement`` samples, NaN rows
   dropped): inclination RMS and rotation-increment RMS over 0.1 s and 1 s windows, for our
   Gaussian filter (the default) and particle filter, x-io Fusion (``imufusion``) and the ``ahrs``
   package's Madgwick and Mahony in 6-axis mode (:mod:`bvm.vestibular.peers`); the ratio to the
   best peer; run time and the multiple of real time. Each row says whether the trial was used
   to tune the defaults (01, 10, 24) or held out (06, 15).
2. Cross-validation: the grid search that chose the defaults (tuned on 01, 10, 24; scored on the
   held-out 06, 15), and a leave-one-trial-out round (each trial scored with the configuration
   tuned on the other four). The loss of a trial is its worst ratio to the issue-13 targets
   (inclination / (1.1 best peer), 1 s increments / (1 deg, or 1.1 best peer where no peer is
   under 1 deg)), the worse of the Gaussian and the particle filter (one configuration serves
   both); a configuration's loss is the worst over its trials, then the mean.
3. Sample-rate independence: exact constant yaw, 1-20 rad/s for 1 s at 100 / 285.7 / 1000 Hz,
   the largest heading error of the ``"process"`` prior, of Laurens & Droulez's per-step
   ``"perceptual"`` prior (the previous model, with its rate-proportional gyro noise) and of the peers.
4. Particles vs accuracy vs speed (batch ``run``) with the ratio to real time and to the Gaussian
   method measured in the same run; the streaming rates (``update`` per sample, ``update_batch``
   per 10 samples as the loop calls it).
5. The x-io Fusion example recording (no ground truth): RMS inclination difference to Fusion.
6. The closed-loop egomotion on the simulated head (:func:`bvm.sim.imu.gaze_shift_session`,
   gaze shifts every 0.5-2 s, 30 s, seeds 0-9): accumulated map rotation with a still base and the
   error against the true base rotation on a turntable, against the previous design (the
   vestibular filter's own stillness bias, every increment applied) run in the same loop.

``BVM_BENCH_QUICK=1``: 20 s of movement per trial, a small grid, fewer particle counts and seeds.
Run: ``.venv/bin/python benchmarks/bench_vestibular.py``.
"""

from __future__ import annotations

import itertools
import math
import os
import time
import warnings

import numpy as np

from bvm.datasets import data_path
from bvm.geometry import head_rotation
from bvm.loop import InertialSample
from bvm.loop.egomotion import VestibularEgomotion
from bvm.sim.head import Turntable
from bvm.sim.imu import gaze_shift_session
from bvm.vestibular import VestibularConfig, VestibularFilter, rotation_increment
from bvm.vestibular.broad import BROAD_TRIALS, load_broad_trial
from bvm.vestibular.metrics import inclination_error_rad, rms_deg, score
from bvm.vestibular.peers import PEERS, run_peer

G = 9.80665
QUICK = os.environ.get("BVM_BENCH_QUICK") == "1"
QUICK_MOVEMENT_S = 20.0
#: The trials the defaults were tuned on; the others are held out.
TUNING_TRIALS = ("01", "10", "24")
#: The grid of the cross-validation (the defaults are its choice on TUNING_TRIALS).
GRID = {
    "orientation_random_walk_rad_sqrt_s": (0.0025, 0.005, 0.01, 0.02, 0.04),
    "velocity_density_m_s_sqrt_s": (0.05, 0.1, 0.25, 0.5, 1.0),
}
QUICK_GRID = {"orientation_random_walk_rad_sqrt_s": (0.005, 0.01), "velocity_density_m_s_sqrt_s": (0.1, 0.25)}
RATIO = 1.1
#: Rest before the constant rotations of table 3, seconds.
REST_S = 3.5


def _trial(name):
    tr = load_broad_trial(name)
    s = slice(0, tr.n)
    if QUICK:
        k0 = int(np.flatnonzero(tr.movement)[0])
        s = slice(0, k0 + int(QUICK_MOVEMENT_S * tr.sampling_rate_hz))
    return tr, s


def _timed(fn):
    """``(result, wall seconds)``."""
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0


def _timed_cpu(fn):
    """``(result, wall seconds, CPU seconds of this process)``: on a shared machine the CPU time
    is the better measure of one core's work (all kernels here are single-threaded)."""
    c0, t0 = time.process_time(), time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0, time.process_time() - c0


def _split(name):
    return "tuning" if name[:2] in TUNING_TRIALS else "held out"


def _limits(peer_scores):
    """Issue-13 targets of one trial: (inclination limit, 1 s increment limit), degrees."""
    best_incl = min(s["inclination_rms_deg"] for s in peer_scores)
    best_inc = min(s["increment_1s_rms_deg"] for s in peer_scores)
    return RATIO * best_incl, (1.0 if best_inc < 1.0 else RATIO * best_inc)


def _loss(sc, limits):
    return max(sc["inclination_rms_deg"] / limits[0], sc["increment_1s_rms_deg"] / limits[1])


def accuracy_table(cfg, trials):
    print("\n## 1. BROAD accuracy (degrees RMS on movement samples; x RT = multiple of real time)\n")
    print("| trial | split | method | inclination | incl / best peer | incr 0.1 s | incr 1 s | incr 1 s p95 | "
          "target met | time s | x RT |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    limits = {}
    for name in BROAD_TRIALS:
        tr, s = trials[name]
        g, a, t = tr.gyro_rad_s[s], tr.accel_m_s2[s], tr.t_s[s]
        dur = t[-1] - t[0]
        rows = {}
        for label, fn in {
            "ours gaussian (default)": lambda: VestibularFilter(cfg).run(g, a, t).orientation,
            f"ours particle (N={cfg.n_particles})": lambda: VestibularFilter(cfg, method="particle", seed=0)
            .run(g, a, t).orientation,
            **{f"peer {p}": (lambda p=p: run_peer(p, g, a, tr.sampling_rate_hz)) for p in PEERS},
        }.items():
            q, sec = _timed(fn)
            rows[label] = (score(q, tr.quat_true[s], tr.movement[s], rate_hz=tr.sampling_rate_hz), sec)
        peer_scores = [sc for label, (sc, _) in rows.items() if label.startswith("peer")]
        limits[name] = lim = _limits(peer_scores)
        best_incl = lim[0] / RATIO
        for label, (sc, sec) in rows.items():
            met = "-" if label.startswith("peer") else ("yes" if _loss(sc, lim) <= 1.0 else "NO")
            print(f"| {name[:2]} | {_split(name)} | {label} | {sc['inclination_rms_deg']:.3f} | "
                  f"{sc['inclination_rms_deg'] / best_incl:.2f} | {sc['increment_0.1s_rms_deg']:.3f} | "
                  f"{sc['increment_1s_rms_deg']:.3f} | {sc['increment_1s_p95_deg']:.3f} | {met} | {sec:.2f} | "
                  f"{dur / sec:.1f} |")
    return limits


def _grid_configs(base):
    grid = QUICK_GRID if QUICK else GRID
    keys = list(grid)
    for values in itertools.product(*grid.values()):
        yield dict(zip(keys, values)), VestibularConfig.from_dict({**base.to_dict(), **dict(zip(keys, values))})


def cross_validation_table(cfg, trials, limits):
    print("\n## 2. Cross-validation of the tuned parameters (both inference methods)\n")
    configs = list(_grid_configs(cfg))
    losses = np.empty((len(configs), len(BROAD_TRIALS)))  # the worse of the two methods
    scores = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        for i, (_, c) in enumerate(configs):
            for j, name in enumerate(BROAD_TRIALS):
                tr, s = trials[name]
                for method in ("gaussian", "particle"):
                    q = VestibularFilter(c, method=method, seed=0).run(tr.gyro_rad_s[s], tr.accel_m_s2[s],
                                                                      tr.t_s[s]).orientation
                    scores[i, j, method] = score(q, tr.quat_true[s], tr.movement[s], rate_hz=tr.sampling_rate_hz)
                losses[i, j] = max(_loss(scores[i, j, m], limits[name]) for m in ("gaussian", "particle"))

    def pick(cols):
        return min(range(len(configs)), key=lambda i: (losses[i, cols].max(), losses[i, cols].mean()))

    def row(label, i, j):
        g, p = scores[i, j, "gaussian"], scores[i, j, "particle"]
        return (f"| {label} | {g['inclination_rms_deg']:.3f} / {p['inclination_rms_deg']:.3f} | "
                f"{g['increment_1s_rms_deg']:.3f} / {p['increment_1s_rms_deg']:.3f} | {losses[i, j]:.3f} |")

    tune = [j for j, n in enumerate(BROAD_TRIALS) if n[:2] in TUNING_TRIALS]
    best = pick(tune)
    print(f"{len(configs)} configurations of {list(configs[0][0])}; the loss of a trial is the worse of the "
          f"two methods' worst ratio to the targets (<= 1: met)\n")
    chosen = configs[best][0]
    same = all(getattr(cfg, k) == v for k, v in chosen.items())
    verdict = "the defaults" if same else ("(quick mode: slices and a small grid)" if QUICK else
                                           "NOT the defaults: update VestibularConfig")
    print(f"tuned on {', '.join(TUNING_TRIALS)}: {chosen} (loss {losses[best, tune].max():.3f}); {verdict}\n")
    print("| held-out trial | inclination gaussian / particle | incr 1 s gaussian / particle | loss |")
    print("|---|---|---|---|")
    for j, name in enumerate(BROAD_TRIALS):
        if j not in tune:
            print(row(name[:2], best, j))
    print("\nLeave one trial out (tuned on the other four, scored on it):\n")
    print("| trial (chosen configuration) | inclination gaussian / particle | incr 1 s gaussian / particle | loss |")
    print("|---|---|---|---|")
    for j, name in enumerate(BROAD_TRIALS):
        i = pick([k for k in range(len(BROAD_TRIALS)) if k != j])
        print(row(f"{name[:2]} ({', '.join(f'{v:g}' for v in configs[i][0].values())})", i, j))


def rate_table(cfg):
    print(f"\n## 3. Sample-rate independence: exact constant yaw for 1 s (after {REST_S} s at rest: Fusion "
          f"ignores the gyro for its first 3 s), largest |heading error| (deg) over 1, 2, 5, 10, 15, 20 rad/s\n")
    old = VestibularConfig.from_dict({**cfg.to_dict(), "omega_model": "perceptual",
                                      "gyro_noise_density_rad_s_sqrt_hz": math.hypot(1e-3, 0.004 * 20.0)})
    methods = {
        "ours, process prior (default)": lambda g, a, t: VestibularFilter(cfg).run(g, a, t).orientation,
        "L&D per-step prior (old model at 20 rad/s)": lambda g, a, t: VestibularFilter(old).run(g, a, t).orientation,
        **{f"peer {p}": (lambda g, a, t, p=p: run_peer(p, g, a, 1.0 / (t[1] - t[0]))) for p in PEERS},
    }
    print("| method | 100 Hz | 285.7 Hz | 1000 Hz |")
    print("|---|---|---|---|")
    for label, fn in methods.items():
        cells = []
        for fs in (100.0, 285.714, 1000.0):
            worst = 0.0
            for rate in (1.0, 2.0, 5.0, 10.0, 15.0, 20.0):
                rest, n = int(round(REST_S * fs)), int(round(fs))
                g = np.zeros((rest + n + 1, 3))
                g[rest + 1:, 2] = rate  # at rest, then exactly `rate` for n samples (1 s)
                a, t = np.tile([0.0, 0.0, G], (g.shape[0], 1)), np.arange(g.shape[0]) / fs
                q = fn(g, a, t)
                turned = 2.0 * (math.atan2(q[-1, 3], q[-1, 0]) - math.atan2(q[rest, 3], q[rest, 0]))
                err = math.remainder(turned - rate * n / fs, 2 * math.pi)
                worst = max(worst, abs(math.degrees(err)))
            cells.append(f"{worst:.3f}")
        print(f"| {label} | " + " | ".join(cells) + " |")
    print("\n(the old model is emulated with its rate-proportional noise at 20 rad/s folded into the white noise)")


def particle_table(cfg, trials):
    print("\n## 4. Particles vs accuracy vs speed (trial 10; batch run; x RT at 285.7 Hz)\n")
    tr, s = trials[BROAD_TRIALS[2]]
    g, a, t = tr.gyro_rad_s[s], tr.accel_m_s2[s], tr.t_s[s]
    n = g.shape[0]
    dur = t[-1] - t[0]
    runs_g = [_timed_cpu(lambda: VestibularFilter(cfg).run(g, a, t)) for _ in range(3)]
    wall_g = float(np.median([r[1] for r in runs_g]))
    cpu_g = float(np.median([r[2] for r in runs_g]))
    print(f"baseline gaussian: {n / wall_g:,.0f} samples/s wall, {n / cpu_g:,.0f} samples/s CPU "
          f"({dur / cpu_g:.1f} x RT on CPU time), median of 3\n")
    print("| particles | inclination | incr 1 s | samples/s (wall) | x RT (wall) | x RT (CPU) | CPU time / gaussian |")
    print("|---|---|---|---|---|---|---|")
    counts = (64, 256, 1024) if QUICK else (32, 64, 128, 256, 512, 1024, 2048)
    for n_p in counts:
        c = VestibularConfig.from_dict({**cfg.to_dict(), "n_particles": n_p})
        reps = 1 if n_p >= 1024 else 3
        runs = [_timed_cpu(lambda: VestibularFilter(c, method="particle", seed=0).run(g, a, t)) for _ in range(reps)]
        wall = float(np.median([r[1] for r in runs]))
        cpu = float(np.median([r[2] for r in runs]))
        sc = score(runs[0][0].orientation, tr.quat_true[s], tr.movement[s], rate_hz=tr.sampling_rate_hz)
        print(f"| {n_p} | {sc['inclination_rms_deg']:.3f} | {sc['increment_1s_rms_deg']:.3f} | {n / wall:,.0f} | "
              f"{dur / wall:.1f} | {dur / cpu:.1f} | {cpu / cpu_g:.1f} |")
    m = 1000 if QUICK else 3000
    dts = np.diff(t[:m + 1])
    print()
    for method in ("gaussian", "particle"):
        f = VestibularFilter(cfg, method=method, seed=0)
        f.update(g[0], a[0], 1 / tr.sampling_rate_hz)
        _, wall, cpu = _timed_cpu(lambda: [f.update(g[k], a[k], dts[k - 1]) for k in range(1, m)])
        f2 = VestibularFilter(cfg, method=method, seed=0)
        _, wall2, _ = _timed_cpu(lambda: [f2.update_batch(g[k:k + 10], a[k:k + 10], dts[k:k + 10])
                                          for k in range(0, m - 10, 10)])
        print(f"- streaming {method}: update per sample {(m - 1) / wall:,.0f} samples/s wall = "
              f"{(m - 1) / wall / tr.sampling_rate_hz:.1f} x RT ({(m - 1) / cpu / tr.sampling_rate_hz:.1f} x RT "
              f"CPU); update_batch per 10 samples {(m - 10) / wall2 / tr.sampling_rate_hz:.1f} x RT wall")


def xio_table(cfg):
    print("\n## 5. x-io Fusion example recording (no ground truth): inclination difference to Fusion\n")
    d = np.genfromtxt(data_path("imu", "xio_fusion", "sensor_data.csv"), delimiter=",", skip_header=1)
    if QUICK:
        d = d[:3000]
    t, gyro, accel = d[:, 0], np.radians(d[:, 1:4]), d[:, 4:7] * G
    fs = 1.0 / np.median(np.diff(t))
    q_peer = run_peer("imufusion", gyro, accel, fs)
    for method in ("gaussian", "particle"):
        q = VestibularFilter(cfg, method=method, seed=0).run(gyro, accel, t).orientation
        diff = rms_deg(inclination_error_rad(q, q_peer)[int(5 * fs):])
        print(f"- {method}: RMS inclination difference to imufusion {diff:.3f} deg over {t[-1] - t[0]:.0f} s "
              f"({fs:.0f} Hz, irregular steps: dt from {np.diff(t).min() * 1e3:.2f} to "
              f"{np.diff(t).max() * 1e3:.2f} ms)")


def _session(seed, turntable, cfg):
    """Per-step (d_theta, d_phi) in degrees of the egomotion and of the previous design, and the true yaw."""
    ego = VestibularEgomotion(VestibularFilter(cfg))
    old = VestibularFilter(cfg)
    q_step = R_step = None
    new, prev, yaw = [], [], []
    for st in gaze_shift_session(seed, turntable=turntable):
        joints = [head_rotation(p, tl) for p, tl in zip(st.pan_rad, st.tilt_rad)]
        samples = [InertialSample(float(st.sample_t_s[i]), st.gyro_rad_s[i], st.accel_m_s2[i], joints[i])
                   for i in range(st.sample_t_s.shape[0])]
        R_EH = head_rotation(*st.step_pan_tilt_rad)
        new.append(np.degrees(ego.increment(samples, R_EH=R_EH)))
        # the previous design: the filter's own stillness bias, every increment of R_WE applied
        est = None
        for i in range(st.sample_t_s.shape[0]):
            est = old.update(st.gyro_rad_s[i], st.accel_m_s2[i], 0.01)
        d = (0.0, 0.0)
        if est is not None and est.initialized:
            if q_step is not None:
                d = rotation_increment(q_step, est.orientation, R_EH_prev=R_step, R_EH_now=R_EH)
            q_step, R_step = est.orientation, R_EH
        prev.append(np.degrees(d))
        yaw.append(math.degrees(st.base_yaw_rad))
    return np.array(new), np.array(prev), np.array(yaw)


def egomotion_table(cfg):
    print("\n## 6. Closed-loop egomotion, simulated head (gaze shifts every 0.5-2 s, 30 s, 10 Hz steps, "
          "IMU at 100 Hz)\n")
    seeds = range(3) if QUICK else range(10)
    print("| seed | still base: accumulated rotation theta / phi (deg) | without the joint encoders | "
          "turntable: max / final error vs true yaw (deg) | without the joint encoders |")
    print("|---|---|---|---|---|")
    worst = np.zeros(4)
    t0 = time.perf_counter()
    steps = 0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        for seed in seeds:
            new, prev, _ = _session(seed, None, cfg)
            tn, tp, yaw = _session(seed, Turntable(amplitude_deg=30.0, period_s=10.0, start_s=5.0), cfg)
            steps += 2 * new.shape[0]
            en, ep = np.cumsum(tn[:, 0]) - yaw, np.cumsum(tp[:, 0]) - yaw
            a, b = new.sum(axis=0), prev.sum(axis=0)
            worst = np.maximum(worst, [np.abs(a).max(), np.abs(b).max(), np.abs(en).max(), np.abs(ep).max()])
            print(f"| {seed} | {a[0]:+.3f} / {a[1]:+.3f} | {b[0]:+.2f} / {b[1]:+.2f} | "
                  f"{np.abs(en).max():.2f} / {en[-1]:+.2f} | {np.abs(ep).max():.2f} / {ep[-1]:+.2f} |")
    print(f"\nworst over seeds: still base {worst[0]:.3f} deg (previous {worst[1]:.2f}); turntable "
          f"{worst[2]:.2f} deg (previous {worst[3]:.2f}); both designs {1e3 * (time.perf_counter() - t0) / steps:.2f} "
          f"ms per step with the simulation")


def main() -> None:
    cfg = VestibularConfig()
    print(f"# bench_vestibular ({'quick' if QUICK else 'full'}); config: {cfg.to_dict()}")
    # compile the kernels once (Numba caches them on disk)
    for method in ("gaussian", "particle"):
        VestibularFilter(cfg, method=method).run(np.zeros((3, 3)), np.tile([0, 0, G], (3, 1)), np.arange(3) * 0.01)
    trials = {name: _trial(name) for name in BROAD_TRIALS}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        limits = accuracy_table(cfg, trials)
    cross_validation_table(cfg, trials, limits)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        rate_table(cfg)
        particle_table(cfg, trials)
        xio_table(cfg)
    egomotion_table(cfg)


if __name__ == "__main__":
    main()
