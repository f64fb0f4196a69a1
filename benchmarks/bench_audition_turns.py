"""Front-back resolved by turning the head, on heads the model was not calibrated on (issue 12).

Run: ``python benchmarks/bench_audition_turns.py`` (``make bench``; ``BVM_BENCH_CUE_CACHE``,
``BVM_BENCH_HEADS`` and the calibration options as in ``bench_audition.py``, whose folds, models,
blind head (FABIAN) and test talker it shares). A single block's static cues cannot tell a source from its front-back
mirror on a symmetric head (the sphere: 50 % for any static-cue method), and rarely can on an
unseen one in a room. A robot head can turn: with the pan known from the neck's encoders, a
source in front moves against the turn in the head frame and its mirror image moves with it
(Wallach 1940). Here a static talker is heard for :data:`N_BLOCKS` consecutive 0.5 s blocks
while the head either stays still or pans :data:`PAN_STEP_DEG` to the right after every block
(20 deg/s); :class:`bvm.audition.tracker.DirectionTracker` integrates the blocks with the known
turns. Scored after the last block, in the world frame (head-frame MAP + pan), on the same
trials and signals for both: median / p90 azimuth error, front-back %, median lateral error.
By default the head holds still within a block (quasi-static rendering: each block heard through
the impulse response of its pose); ``BVM_BENCH_TURN_SUBSTEPS=2`` moves it within the blocks too;
``BVM_BENCH_ADAPT_LABELS=24`` first adapts each model to its test head on 24 labelled blocks
(and the peer's Woodworth radius and midline to the same blocks).
In a room the room stays fixed and the head turns in it.

Then a talker walking past a still head (:func:`walking`, added in audition11): :data:`WALK_BLOCKS`
blocks while the source moves at a steady angular speed (0 to 40 deg/s), the tracker not told;
scored after the blocks :data:`WALK_REPORT_BLOCKS` against the source's head-frame azimuth then
(how soon a walker is acquired, and whether it is kept). The tracker's default
(:class:`~bvm.audition.tracker.TrackerConfig`: a small drift about a few angular speeds, audition11)
against the earlier random walk (10 deg per sqrt(s), the speed 0 alone) and a random walk of the
default's small drift, in both parts; and the default with a wandering mode beside its speeds
(:data:`bvm.audition.tracker.WANDERING_TRACKER`, audition14), which follows a talker who starts
walking sooner. ``BVM_BENCH_TURN_PARTS=turning,walking`` picks the parts.

Peer on the same blocks: GCC-PHAT + Woodworth per block (radius fitted on the pool heads, as in
``bench_audition.py``), hemisphere by Wallach's rule: the world azimuth, either hemisphere,
whose predicted lateral angles ``asin(sin(theta_w - pan_k))`` fit the measured ones best (least
squares on a 0.1-deg grid). Still, the peer's two hemispheres tie: it is scored on the lateral
angle only there.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time

import numpy as np
from scipy.signal import fftconvolve

import bench_audition as b
import bench_audition_adapt as ba
from bvm.audition import AdaptationConfig, BinauralFrontEnd, adapt_model, fit_adaptation
from bvm.audition.gcc import gcc_phat
from bvm.audition.rooms import binaural_room_ir, random_room
from bvm.audition.synthesis import add_sensor_noise
from bvm.audition.tracker import WANDERING_TRACKER, DirectionTracker, TrackerConfig

#: Blocks per trial (0.5 s each) and the head's pan step per block, degrees (to the right).
N_BLOCKS = 4
PAN_STEP_DEG = 10.0
#: ``BVM_BENCH_TURN_SUBSTEPS``: poses per block. 1 (default): the head holds still within a block
#: and turns between blocks (quasi-static); 2: it also moves within each block, 5 deg after half
#: of it (a 5-ms crossfade between the two impulse responses), and the tracker is given the
#: change of the blocks' mean pans.
SUBSTEPS = int(os.environ.get("BVM_BENCH_TURN_SUBSTEPS", "1"))
if SUBSTEPS < 1:
    raise ValueError(f"BVM_BENCH_TURN_SUBSTEPS must be >= 1, got {SUBSTEPS}")
#: ``BVM_BENCH_ADAPT_LABELS``: 0 (default) tests each fold's model as calibrated; ``k`` > 0 first adapts it
#: to the test head (:func:`bvm.audition.fit_adaptation`) on ``k`` labelled 0.5 s blocks from the cameras'
#: field of view, heard in the trial's condition with the head still (``bench_audition_adapt.py``).
ADAPT_LABELS = int(os.environ.get("BVM_BENCH_ADAPT_LABELS", "0"))
if ADAPT_LABELS < 0:
    raise ValueError(f"BVM_BENCH_ADAPT_LABELS must be >= 0, got {ADAPT_LABELS}")
#: ``BVM_BENCH_TURN_SEED``: the seed of the turning trials' draws (speech segments, noise, rooms); 23 (default)
#: is the tables' (audition5, audition11); other seeds measure how much one run moves (audition6, audition14).
TURN_SEED = int(os.environ.get("BVM_BENCH_TURN_SEED", "23"))
#: Crossfade between the impulse responses of consecutive poses within a block, seconds.
CROSSFADE_S = 0.005
#: Test conditions: (RT60 s, 0 = anechoic; SNR dB).
CONDITIONS = ((0.0, 30.0), (0.0, 10.0), (0.3, 30.0), (0.3, 10.0), (0.6, 30.0))
#: A pose's head-frame azimuth must be a measured direction of the test set within this, degrees.
POSE_TOLERANCE_DEG = 0.6
#: The peer's world-azimuth grid, degrees (fine enough not to quantise its error).
PEER_GRID_DEG = np.arange(-180.0, 180.0, 0.1)


def _pose_index(t, theta: float) -> int:
    """Index of the test set's horizontal direction at head-frame azimuth ``theta`` (rad)."""
    ring = np.flatnonzero(np.abs(t.elevation) < 1e-6)
    d = np.abs((np.degrees(t.azimuth[ring] - theta) + 180.0) % 360.0 - 180.0)
    k = int(np.argmin(d))
    if d[k] > POSE_TOLERANCE_DEG:
        raise ValueError(f"the test set has no direction at {math.degrees(theta):.1f} deg: use a pan step "
                         "that is a multiple of its spacing")
    return int(ring[k])


def _pose_irs(t, world: float, pans_deg: np.ndarray, rt60: float, rng: np.random.Generator) -> list[np.ndarray]:
    """The impulse response of each pose, the head panned ``pans_deg[k]`` (one room for all)."""
    room = None if rt60 == 0.0 else random_room(rng, rt60_s=rt60, theta=world, phi=0.0,
                                                 distance_m=b.ROOM_DISTANCE_M)
    out = []
    for pan in np.radians(pans_deg):
        i = _pose_index(t, world - pan)  # a right turn moves a fixed source to the left in the head frame
        if room is None:
            out.append(t.ir[i])
        else:  # the same room; the head turned right by pan (the room's yaw is counter-clockwise)
            posed = dataclasses.replace(room, yaw_rad=room.yaw_rad - pan)
            out.append(binaural_room_ir(t, posed, theta=float(t.azimuth[i]), phi=0.0,
                                        distance_m=b.ROOM_DISTANCE_M, rng=rng))
    return out


def _blocks(irs: list[list[np.ndarray]], speech: np.ndarray, snr: float, rng: np.random.Generator
            ) -> list[np.ndarray]:
    """The ear signals of block ``k``, heard through the poses ``irs[k]`` in equal parts (speech
    continuous across blocks; consecutive poses crossfaded over :data:`CROSSFADE_S`)."""
    n = int(round(b.BLOCK_S * b.FS))
    out = []
    for k, poses in enumerate(irs):
        parts = [fftconvolve(speech[None, : (k + 1) * n], ir, axes=-1)[:, k * n: (k + 1) * n] for ir in poses]
        y = parts[0]
        if len(parts) > 1:
            t = np.arange(n, dtype=float)
            ramp = CROSSFADE_S * b.FS

            def rise(edge: float) -> np.ndarray:
                return np.clip((t - edge) / ramp + 0.5, 0.0, 1.0)

            edges = [h * n / len(parts) for h in range(1, len(parts))]
            y = sum(((1.0 if h == 0 else rise(edges[h - 1])) - (0.0 if h == len(parts) - 1 else rise(edges[h])))
                    * part for h, part in enumerate(parts))
        out.append(add_sensor_noise(y, snr, rng))
    return out


def _wallach(laterals_rad: list[float], pans_deg: np.ndarray, offset_rad: float = 0.0) -> float:
    """World azimuth (rad) whose lateral angles under the pans fit the measured ones best (the ears'
    midline ``offset_rad`` from the head's front)."""
    th = np.radians(PEER_GRID_DEG)[:, None] - np.radians(pans_deg)[None, :] - offset_rad
    cost = np.sum((np.arcsin(np.sin(th)) - np.asarray(laterals_rad)[None, :]) ** 2, axis=1)
    return float(np.radians(PEER_GRID_DEG[int(np.argmin(cost))]))


def _score(est: list[float], true: list[float]) -> tuple[float, float, float, float]:
    err = [b._err_deg(e, w) for e, w in zip(est, true)]
    lat = [b._lateral_err_deg(e, w) for e, w in zip(est, true)]
    fb = [c for c in (b._front_back(e, w) for e, w in zip(est, true)) if c is not None]
    return (float(np.median(err)), float(np.percentile(err, 90)), 100.0 * float(np.mean(fb)), float(np.median(lat)))


#: The trackers compared: the default (both head hypotheses, ``front_back_cue_prior = 0.5``, a drift
#: of 3 deg per sqrt(s) about the default speeds), one that always trusts the static front-back cues
#: (prior 1: a single filter, the tracker of audition2-4), the random walk of audition5-10 (the speed 0
#: alone, 10 deg per sqrt(s)), a random walk of the default's drift (the speed 0 alone), and the default
#: with the wandering mode (:data:`bvm.audition.tracker.WANDERING_TRACKER`, audition14).
TRACKERS = {"default": TrackerConfig(), "cues trusted": TrackerConfig(front_back_cue_prior=1.0),
            "random walk 10": TrackerConfig(drift_deg_per_sqrt_s=10.0, speeds_deg_per_s=(0.0,)),
            "random walk 3": TrackerConfig(speeds_deg_per_s=(0.0,)), "wandering mode": WANDERING_TRACKER}
#: Result columns: (pose, tracker or peer).
COLUMNS = (("still", "default"), ("turning", "default"), ("turning", "cues trusted"), ("turning", "peer"),
           ("turning", "random walk 10"), ("turning", "random walk 3"), ("turning", "wandering mode"))
#: ``BVM_BENCH_TURN_PARTS``: comma-separated parts to run, ``turning`` and ``walking`` (default both).
PARTS = tuple(p.strip() for p in os.environ.get("BVM_BENCH_TURN_PARTS", "turning,walking").split(",") if p.strip())
#: Blocks per walking trial (0.5 s each) and the source's angular speeds, deg/s (positive toward +theta).
WALK_BLOCKS = 12
#: The walking table's times: errors after these blocks (1-based; 3 blocks = 1.5 s).
WALK_REPORT_BLOCKS = (3, 6, 12)
WALK_SPEEDS_DEG_S = (0.0, 10.0, 20.0, 40.0)
#: Walking trials use every second test direction, in these conditions (RT60 s, 30 dB).
WALK_RT60_S = (0.0, 0.3)


def _trial(model, irs_by_pose: dict[str, list[list[np.ndarray]]], pans_by_pose: dict[str, np.ndarray],
           speech: np.ndarray, snr: float, seed: int, radius: float, offset_rad: float = 0.0
           ) -> dict[tuple[str, str], float]:
    """World-frame estimates after the last block, per (pose, tracker); the peer's per pose (Woodworth's
    ``radius`` (m) and midline ``offset_rad``)."""
    out = {}
    for pose, pans in pans_by_pose.items():
        fe = BinauralFrontEnd(model.config)
        trackers = {k: DirectionTracker(model, cfg) for k, cfg in TRACKERS.items()}
        prev = 0.0
        lat = []
        theta = {}
        for x, pan in zip(_blocks(irs_by_pose[pose], speech, snr, np.random.default_rng(seed)), pans):
            cues = fe.process(x, b.FS)
            for k, tr in trackers.items():
                theta[k] = tr.step(cues, b.BLOCK_S, math.radians(pan - prev))[0]
            prev = pan
            lat.append(b.woodworth_lateral(gcc_phat(x, b.FS, b.GCC_MAX_LAG_S), radius))
        for k, th in theta.items():
            out[(pose, k)] = th + math.radians(prev)
        out[(pose, "peer")] = _wallach(lat, pans, offset_rad)
    return out


def main() -> None:
    t0 = time.perf_counter()
    samples = b.calibration_samples()
    heads = b._heads()
    tests = b._sounds(b.TEST_SOUNDS)
    speech = np.concatenate(tests[:3])
    cal_speech = b._sounds(b.CAL_SOUNDS)
    poses = (PAN_STEP_DEG / SUBSTEPS) * np.arange(N_BLOCKS * SUBSTEPS)  # every pose, in hearing order
    pans = {"still": np.zeros(N_BLOCKS), "turning": poses.reshape(N_BLOCKS, SUBSTEPS).mean(axis=1)}
    models = f"adapted on {ADAPT_LABELS} labels" if ADAPT_LABELS else "as calibrated"
    print(f"{N_BLOCKS} blocks of {b.BLOCK_S} s, pan step {PAN_STEP_DEG:g} deg per block, {SUBSTEPS} pose(s) per "
          f"block; models {models}; cells: median / p90 azimuth error (deg) / front-back % / lateral (deg), "
          "after the last block, world frame")
    if "turning" in PARTS:
        turning(samples, heads, tests, speech, cal_speech, poses, pans)
    if "walking" in PARTS:
        walking(samples, heads, speech)
    print(f"({time.perf_counter() - t0:.0f} s)")


def _folds(samples, heads):
    """Every test head in turn (``BVM_BENCH_HEADS`` picks), the blind ones last: ``(name, head, model,
    pool)``, the model calibrated on the fold's pool."""
    for name, head in {**heads, **b.blind_heads()}.items():
        if b.FOLDS and name not in b.FOLDS:
            continue
        model, pool = b.pool_model(samples, name)
        yield name, head, model, pool


def turning(samples, heads, tests, speech, cal_speech, poses, pans) -> None:
    """The turning table: a static talker, the head still or panning (module docstring)."""
    print("| test head | RT60 s | SNR dB | trials | still, tracked | **turning, tracked** | turning, tracked, "
          "cues trusted | turning, GCC-PHAT+Woodworth+Wallach | turning, random walk 10 (audition5-10) "
          "| turning, random walk 3 | turning, wandering mode (audition14) | still, peer lateral |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for name, head, model, pool in _folds(samples, heads):
        rng = np.random.default_rng(TURN_SEED)
        radius = b.fit_woodworth_radius([b._test_set(heads[k], k) for k in pool], cal_speech, rng)
        t = b._test_set(head, name)
        idx = b._test_directions(t)
        for rt60, snr in CONDITIONS:
            est: dict[tuple[str, str], list[float]] = {}
            true = []
            used, peer = model, (radius, 0.0)
            if ADAPT_LABELS:  # the model and the peer adapted on the same labelled blocks
                lab = ba.labelled_blocks(t, idx, tests, rt60, snr, BinauralFrontEnd(model.config),
                                         np.random.default_rng(21), ADAPT_LABELS)
                az = np.array([t.azimuth[i] for i, _, _ in lab])
                fit = fit_adaptation(model, [c for _, c, _ in lab], az)
                used = adapt_model(model, offset_rad=fit.offset_rad, itd_scale=fit.itd_scale)
                itd = np.array([gcc_phat(x, b.FS, b.GCC_MAX_LAG_S) for _, _, x in lab])
                peer = ba.fit_woodworth_offset(itd, az, AdaptationConfig().offsets_rad())
                print(f"  (adapted on {ADAPT_LABELS} labels: midline {math.degrees(fit.offset_rad):+.2f} deg, "
                      f"ITD scale {fit.itd_scale:.3f}; peer radius {100 * peer[0]:.2f} cm, midline "
                      f"{math.degrees(peer[1]):+.2f} deg)", flush=True)
            for i in idx:
                world = float(t.azimuth[i])
                start = int(rng.integers(0, speech.size - (N_BLOCKS + 1) * int(b.BLOCK_S * b.FS)))
                irs = _pose_irs(t, world, poses, rt60, rng)  # the still head keeps the first pose
                seed = int(rng.integers(2 ** 32))  # both poses hear the same room, speech and noise draws
                by_block = [irs[k * SUBSTEPS: (k + 1) * SUBSTEPS] for k in range(N_BLOCKS)]
                got = _trial(used, {"still": [[irs[0]]] * N_BLOCKS, "turning": by_block}, pans,
                             speech[start:], snr, seed, *peer)
                for k, v in got.items():
                    est.setdefault(k, []).append(v)
                true.append(world)
            cells = [_score(est[c], true) for c in COLUMNS]
            lat_still = float(np.median([b._lateral_err_deg(e, w) for e, w in zip(est[("still", "peer")], true)]))
            text = [f"{v[0]:.1f} / {v[1]:.0f} / {v[2]:.0f} / {v[3]:.2f}" for v in cells]
            text[1] = f"**{text[1]}**"
            print(f"| {name} | {rt60:g} | {snr:g} | {len(true)} | " + " | ".join(text) + f" | {lat_still:.2f} |",
                  flush=True)


def walking(samples, heads, speech) -> None:
    """A talker walking past a still head at a steady angular speed, the tracker not told (module
    docstring): median error (deg) after each of :data:`WALK_REPORT_BLOCKS`, and p90 after the last,
    head frame, per tracker; the block alone (that block's ``localise``) for reference."""
    times = " / ".join(f"{b.BLOCK_S * k:g}" for k in WALK_REPORT_BLOCKS)
    print(f"\nWalking talker, {WALK_BLOCKS} blocks of {b.BLOCK_S} s, 30 dB, head still; median error (deg) "
          f"after {times} s, then p90 after the last")
    names = ("default", "random walk 10", "random walk 3", "wandering mode")
    print("| test head | RT60 s | speed deg/s | trials | the block alone | **default** | random walk 10 "
          "(audition5-10) | random walk 3 | wandering mode (audition14) |")
    print("|---|---|---|---|---|---|---|---|---|")
    report = [k - 1 for k in WALK_REPORT_BLOCKS]
    for name, head, model, _ in _folds(samples, heads):
        t = b._test_set(head, name)
        idx = b._test_directions(t)[::2]
        for rt60 in WALK_RT60_S:
            rng = np.random.default_rng(5)
            for speed in WALK_SPEEDS_DEG_S:
                err = {k: np.zeros((len(idx), len(report))) for k in ("one block", *names)}
                # the source moving +speed is the head panning -speed (whole 1-deg or 5-deg steps)
                pans_deg = -speed * b.BLOCK_S * np.arange(WALK_BLOCKS)
                for n_trial, i in enumerate(idx):
                    world = float(t.azimuth[i])
                    start = int(rng.integers(0, speech.size - (WALK_BLOCKS + 1) * int(b.BLOCK_S * b.FS)))
                    irs = _pose_irs(t, world, pans_deg, rt60, rng)
                    seed = int(rng.integers(2 ** 32))
                    fe = BinauralFrontEnd(model.config)
                    trackers = {k: DirectionTracker(model, TRACKERS[k]) for k in names}
                    blocks = _blocks([[ir] for ir in irs], speech[start:], 30.0, np.random.default_rng(seed))
                    for k_block, x in enumerate(blocks):
                        cues = fe.process(x, b.FS)
                        est = {k: tr.step(cues, b.BLOCK_S, 0.0)[0] for k, tr in trackers.items()}
                        if k_block not in report:
                            continue
                        est["one block"] = model.localise(cues)[0]
                        truth = world - math.radians(pans_deg[k_block])
                        for k, e in est.items():
                            err[k][n_trial, report.index(k_block)] = (180.0 if not math.isfinite(e)
                                                                      else b._err_deg(e, truth))
                cells = [" / ".join(f"{v:.1f}" for v in np.median(e, axis=0)) + f" ({np.percentile(e[:, -1], 90):.0f})"
                         for e in err.values()]
                cells[1] = f"**{cells[1]}**"
                print(f"| {name} | {rt60:g} | {speed:g} | {len(idx)} | " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
