"""Benchmark of the vestibular filter on the BROAD trials, side by side with peer filters.

Tables (all figures measured in this run):

1. Accuracy on the BROAD trials (optical ground truth, ``movement`` samples, NaN rows dropped):
   inclination RMS and rotation-increment RMS over 0.1 s and 1 s windows, for our particle
   filter (default particle count) and Gaussian approximation, x-io Fusion (``imufusion``,
   6-axis with its gyro-offset corrector) and the ``ahrs`` package's Madgwick and Mahony in
   6-axis (no magnetometer) mode; run time and the multiple of real time.
2. Particles vs accuracy vs speed (batch ``run``), with the ratio to real time (285.7 Hz) and to
   the Gaussian method measured in the same run; plus the streaming ``update`` rate.
3. The x-io Fusion example recording (no ground truth): RMS inclination difference to Fusion.

``BVM_BENCH_QUICK=1``: 20 s of movement per trial and fewer particle counts.
Run: ``.venv/bin/python benchmarks/bench_vestibular.py``.
"""

from __future__ import annotations

import os
import time
import warnings

import numpy as np

from bvm.datasets import data_path
from bvm.vestibular import VestibularConfig, VestibularFilter
from bvm.vestibular import quaternion as Q
from bvm.vestibular.broad import BROAD_TRIALS, load_broad_trial
from bvm.vestibular.metrics import inclination_error_rad, rms_deg, score

G = 9.80665
QUICK = os.environ.get("BVM_BENCH_QUICK") == "1"
QUICK_MOVEMENT_S = 20.0


def run_fusion(gyro, accel, fs):
    """x-io Fusion (imufusion) 6-axis: ENU, gain 0.5, 2000 deg/s range, 10 deg acceleration rejection."""
    import imufusion

    ahrs = imufusion.Ahrs()
    s = imufusion.AhrsSettings()
    s.convention = imufusion.CONVENTION_ENU
    s.gain = 0.5
    s.sample_rate = fs
    s.gyroscope_range = 2000.0
    s.acceleration_rejection = 10.0
    s.rejection_timeout = int(5 * fs)
    ahrs.set_settings(s)
    offset = imufusion.Bias()
    bs = imufusion.BiasSettings()
    bs.sample_rate = fs
    offset.set_settings(bs)
    gd, ag = np.degrees(gyro), accel / G
    out = np.empty((gyro.shape[0], 4))
    for k in range(gyro.shape[0]):
        ahrs.update_no_magnetometer(offset.update(gd[k]), ag[k])
        out[k] = ahrs.get_quaternion()
    return out


def run_ahrs(gyro, accel, fs, name):
    """``ahrs`` Madgwick (gain 0.033) or Mahony (k_P 1, k_I 0.3), 6-axis ``updateIMU``, started at
    the accelerometer's tilt like ours."""
    from ahrs.filters import Madgwick, Mahony

    f = Madgwick(frequency=fs) if name == "madgwick" else Mahony(frequency=fs)
    q = Q.tilt_quaternion(accel[0])
    out = np.empty((gyro.shape[0], 4))
    for k in range(gyro.shape[0]):
        q = f.updateIMU(q, gyro[k], accel[k])
        out[k] = q
    return out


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


def accuracy_table(cfg):
    print("\n## 1. BROAD accuracy (degrees RMS on movement samples; x RT = multiple of real time)\n")
    print("| trial | method | inclination | incr 0.1 s | incr 1 s | incr 1 s p95 | time s | x RT |")
    print("|---|---|---|---|---|---|---|---|")
    for name in BROAD_TRIALS:
        tr, s = _trial(name)
        g, a, t = tr.gyro_rad_s[s], tr.accel_m_s2[s], tr.t_s[s]
        dur = t[-1] - t[0]
        methods = {
            f"ours particle (N={cfg.n_particles})": lambda: VestibularFilter(cfg, method="particle", seed=0)
            .run(g, a, t).orientation,
            "ours gaussian": lambda: VestibularFilter(cfg, method="gaussian").run(g, a, t).orientation,
            "imufusion (Fusion)": lambda: run_fusion(g, a, tr.sampling_rate_hz),
            "ahrs Madgwick": lambda: run_ahrs(g, a, tr.sampling_rate_hz, "madgwick"),
            "ahrs Mahony": lambda: run_ahrs(g, a, tr.sampling_rate_hz, "mahony"),
        }
        for label, fn in methods.items():
            q, sec = _timed(fn)
            sc = score(q, tr.quat_true[s], tr.movement[s], rate_hz=tr.sampling_rate_hz)
            print(f"| {name[:2]} | {label} | {sc['inclination_rms_deg']:.3f} | {sc['increment_0.1s_rms_deg']:.3f} | "
                  f"{sc['increment_1s_rms_deg']:.3f} | {sc['increment_1s_p95_deg']:.3f} | {sec:.2f} | "
                  f"{dur / sec:.1f} |")


def particle_table(cfg):
    print("\n## 2. Particles vs accuracy vs speed (trial 10; batch run; x RT at 285.7 Hz)\n")
    tr, s = _trial(BROAD_TRIALS[1])
    g, a, t = tr.gyro_rad_s[s], tr.accel_m_s2[s], tr.t_s[s]
    n = g.shape[0]
    dur = t[-1] - t[0]
    runs_g = [_timed_cpu(lambda: VestibularFilter(cfg, method="gaussian").run(g, a, t)) for _ in range(3)]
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
    for method in ("particle", "gaussian"):
        f = VestibularFilter(cfg, method=method, seed=0)
        f.update(g[0], a[0], 1 / tr.sampling_rate_hz)

        def stream():
            for k in range(1, m):
                f.update(g[k], a[k], t[k] - t[k - 1])

        _, wall, cpu = _timed_cpu(stream)
        print(f"\nstreaming update ({method}, N={cfg.n_particles}): {(m - 1) / wall:,.0f} samples/s wall = "
              f"{(m - 1) / wall / tr.sampling_rate_hz:.1f} x RT; {(m - 1) / cpu / tr.sampling_rate_hz:.1f} x RT on CPU time")


def xio_table(cfg):
    print("\n## 3. x-io Fusion example recording (no ground truth): inclination difference to Fusion\n")
    d = np.genfromtxt(data_path("imu", "xio_fusion", "sensor_data.csv"), delimiter=",", skip_header=1)
    if QUICK:
        d = d[:3000]
    t, gyro, accel = d[:, 0], np.radians(d[:, 1:4]), d[:, 4:7] * G
    fs = 1.0 / np.median(np.diff(t))
    q_peer = run_fusion(gyro, accel, fs)
    for method in ("particle", "gaussian"):
        q = VestibularFilter(cfg, method=method, seed=0).run(gyro, accel, t).orientation
        diff = rms_deg(inclination_error_rad(q, q_peer)[int(5 * fs):])
        print(f"- {method}: RMS inclination difference to imufusion {diff:.3f} deg over {t[-1] - t[0]:.0f} s "
              f"({1 / np.median(np.diff(t)):.0f} Hz, irregular steps: dt from {np.diff(t).min() * 1e3:.2f} to "
              f"{np.diff(t).max() * 1e3:.2f} ms)")


def main() -> None:
    cfg = VestibularConfig()
    print(f"# bench_vestibular ({'quick' if QUICK else 'full'}); config: {cfg.to_dict()}")
    # compile the kernels once (Numba caches them on disk)
    VestibularFilter(cfg, method="particle").run(np.zeros((3, 3)), np.tile([0, 0, G], (3, 1)), np.arange(3) * 0.01)
    VestibularFilter(cfg, method="gaussian").run(np.zeros((3, 3)), np.tile([0, 0, G], (3, 1)), np.arange(3) * 0.01)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        accuracy_table(cfg)
        particle_table(cfg)
        xio_table(cfg)


if __name__ == "__main__":
    main()
