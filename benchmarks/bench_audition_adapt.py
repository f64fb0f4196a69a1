"""Adapting the pool model to the head it runs on from blocks the cameras label (issue 12).

Run: ``python benchmarks/bench_audition_adapt.py`` (``make bench``; ``BVM_BENCH_CUE_CACHE``,
``BVM_BENCH_HEADS`` and the calibration options as in ``bench_audition.py``, whose folds, pool
models, blind head (FABIAN), test talker and peer it shares). A robot's cameras see a talker in
front of the head, within about +-30 deg (:data:`LABEL_FOV_DEG`); each heard block from there
carries its true direction. :func:`bvm.audition.fit_adaptation` fits the head's acoustic midline
and ITD scale from :data:`LABEL_COUNTS` such blocks (the test talker, other segments, other
directions than the test trials: 1-deg sets use the sites that are not test directions), and
:func:`bvm.audition.adapt_model` adapts the fold's model; the peer gets the same labels: its
Woodworth radius and midline offset fitted by least squares on their GCC-PHAT ITDs. Labelled
blocks and test trials share the condition (a room's labels come from that room, other
draws). Scored on one block per trial, 72 trials per cell, the model as calibrated and adapted
on the same signals: median / p90 azimuth error, front-back %, median lateral error.
"""

from __future__ import annotations

import itertools
import math
import time

import numpy as np

import bench_audition as b
from bvm.audition import AdaptationConfig, BinauralFrontEnd, adapt_model, fit_adaptation
from bvm.audition.gcc import gcc_phat

#: The cameras' half field of view: labelled blocks come from within this of straight ahead, degrees.
LABEL_FOV_DEG = 30.0
#: Labelled blocks (0.5 s each) the adaptation is fitted on; the first ``k`` of one draw (24 alone when quick).
LABEL_COUNTS = (24,) if b.QUICK else (8, 24)
#: The adaptations compared: midline offset and ITD scale (the library default), offset alone, and the
#: scale only where the labels' evidence asks for it (``itd_scale_choice="evidence"``).
ADAPTATIONS = {"offset + ITD scale": AdaptationConfig(), "offset only": AdaptationConfig(n_itd_scales=1),
               "scale by evidence": AdaptationConfig(itd_scale_choice="evidence")}
#: Conditions (RT60 s, 0 = anechoic; SNR dB) of the labelled blocks and test trials (10 dB left out when quick).
CONDITIONS = ((0.0, 30.0), (0.3, 30.0)) if b.QUICK else ((0.0, 30.0), (0.0, 10.0), (0.3, 30.0))


def fit_woodworth_offset(itd_s: np.ndarray, azimuth_rad: np.ndarray, offsets_rad: np.ndarray,
                         radius_m: float | None = None) -> tuple[float, float]:
    """Radius (m) and midline offset (rad) of Woodworth's ITD ``(a / c)(t + sin t)``, ``t`` the lateral
    angle ``asin(sin(theta - delta))``, by least squares on the offset grid: ``a`` in closed form per
    offset, or ``radius_m`` kept (the offset alone fitted)."""
    best = (math.inf, 0.0, 0.0)
    for d in offsets_rad:
        t = np.arcsin(np.sin(azimuth_rad - d))
        x = t + np.sin(t)
        k = float(np.sum(x * itd_s) / np.sum(x * x)) if radius_m is None else radius_m / b.C_M_S
        sse = float(np.sum((itd_s - k * x) ** 2))
        if sse < best[0]:
            best = (sse, k * b.C_M_S, float(d))
    return best[1], best[2]


def _label_sites(t, idx: np.ndarray) -> np.ndarray:
    ring = np.flatnonzero(np.abs(t.elevation) < 1e-6)
    front = ring[np.abs(np.degrees(t.azimuth[ring])) <= LABEL_FOV_DEG]
    other = np.setdiff1d(front, idx)
    return other if other.size else front


def labelled_blocks(t, idx: np.ndarray, tests: list[np.ndarray], rt60: float, snr: float, fe: BinauralFrontEnd,
                    rng: np.random.Generator, k: int = max(LABEL_COUNTS)) -> list[tuple]:
    """``k`` labelled blocks ``(direction index, cues, ear signals)`` from the cameras' field of view
    (:data:`LABEL_FOV_DEG`), at directions other than the test directions ``idx`` where the set has any."""
    return [(i, *b.heard_block(t, i, j, tests, rt60, snr, fe, rng))
            for j, i in enumerate(rng.choice(_label_sites(t, idx), size=k))]


def run() -> tuple[list[tuple], list[tuple]]:
    heads = b._heads()
    samples = b.calibration_samples()
    tests = b._sounds(b.TEST_SOUNDS)
    cal_speech = [s for s, _ in b._cal_sounds()[: len(b.CAL_SOUNDS)]]
    offsets = AdaptationConfig().offsets_rad()
    rows, fits = [], []
    for name, head in {**heads, **b.blind_heads()}.items():
        if b.FOLDS and name not in b.FOLDS:
            continue
        model, pool = b.pool_model(samples, name)
        radius = b.fit_woodworth_radius([b._test_set(heads[k], k) for k in pool], cal_speech,
                                        np.random.default_rng(11))
        t = b._test_set(head, name)
        idx = b._test_directions(t)
        fe = BinauralFrontEnd(model.config)
        for rt60, snr in CONDITIONS:
            rng = np.random.default_rng(21)
            lab = labelled_blocks(t, idx, tests, rt60, snr, fe, rng)
            variants = {"as calibrated": (model, (radius, 0.0), (radius, 0.0))}
            for (label, cfg), k in itertools.product(ADAPTATIONS.items(), LABEL_COUNTS):
                cues = [c for _, c, _ in lab[:k]]
                az = np.array([t.azimuth[i] for i, _, _ in lab[:k]])
                t0 = time.perf_counter()
                ad = fit_adaptation(model, cues, az, config=cfg)
                t_fit = time.perf_counter() - t0
                itd = np.array([gcc_phat(x, b.FS, b.GCC_MAX_LAG_S) for _, _, x in lab[:k]])
                both = fit_woodworth_offset(itd, az, offsets)
                off = fit_woodworth_offset(itd, az, offsets, radius_m=radius)
                variants[f"{label}, {k} labels"] = (adapt_model(model, offset_rad=ad.offset_rad,
                                                                itd_scale=ad.itd_scale), both, off)
                fits.append((name, rt60, snr, f"{label}, {k}", ad, both, off[1], t_fit))
                print(f"  (progress) {name} RT60 {rt60} SNR {snr} {label}, {k} labels: offset "
                      f"{math.degrees(ad.offset_rad):+.2f} +- {math.degrees(ad.offset_sd_rad):.2f} deg, ITD scale "
                      f"{ad.itd_scale:.3f} +- {ad.itd_scale_sd:.3f}, gain {ad.log_score_gain:.2f} nats/block, "
                      f"log evidence ratio {ad.log_evidence_ratio:+.2f} nats; "
                      f"peer radius {100 * both[0]:.2f} cm, offset {math.degrees(both[1]):+.2f} deg (radius kept: "
                      f"{math.degrees(off[1]):+.2f} deg); fit {t_fit:.1f} s", flush=True)
            res = {v: ([], [], [], [], []) for v in variants}
            for trial, i in enumerate(idx):
                cues, x = b.heard_block(t, int(i), trial, tests, rt60, snr, fe, rng)
                tau = gcc_phat(x, b.FS, b.GCC_MAX_LAG_S)
                true = float(t.azimuth[i])
                for v, (m, (r_p, d_p), (r_o, d_o)) in variants.items():
                    err, lat, fb, peer, peer_o = res[v]
                    peer.append(b._lateral_err_deg(d_p + b.woodworth_lateral(tau, r_p), true))
                    peer_o.append(b._lateral_err_deg(d_o + b.woodworth_lateral(tau, r_o), true))
                    b.score_trial(err, lat, fb, m.localise(cues)[0], true)
            for v, (err, lat, fb, peer, peer_o) in res.items():
                rows.append((name, rt60, snr, v, float(np.median(err)), float(np.percentile(err, 90)),
                             100.0 * float(np.mean(fb)), float(np.median(lat)), float(np.median(peer)),
                             float(np.median(peer_o)), len(err)))
                print("  (progress) " + _row_text(rows[-1]), flush=True)
    return rows, fits


def _row_text(r: tuple) -> str:
    head, rt, snr, v, med, p90, fb, lat, peer, peer_o, n = r
    return (f"| {head} | {rt:.1f} | {snr:.0f} | {v} | {med:.1f} | {p90:.1f} | {fb:.1f} | {lat:.2f} | {peer:.2f} | "
            f"{peer_o:.2f} | {n} |")


def main() -> None:
    print(f"bvm audition adaptation benchmark{' (quick)' if b.QUICK else ''}: labels within +-{LABEL_FOV_DEG:.0f} deg, "
          f"{LABEL_COUNTS} labelled 0.5 s blocks; {ADAPTATIONS}")
    rows, fits = run()
    print("\n| test head | RT60 s | SNR dB | adaptation, labels | midline offset deg (sd) | ITD scale (sd) | "
          "log-score gain nats/block | log evidence ratio nats | peer radius cm, offset deg | peer offset, radius kept, deg "
          "| fit s |\n|---|---|---|---|---|---|---|---|---|---|---|")
    for name, rt60, snr, k, ad, (r_k, d_k), d_o, t_fit in fits:
        print(f"| {name} | {rt60:.1f} | {snr:.0f} | {k} | {math.degrees(ad.offset_rad):+.2f} "
              f"({math.degrees(ad.offset_sd_rad):.2f}) | {ad.itd_scale:.3f} ({ad.itd_scale_sd:.3f}) | "
              f"{ad.log_score_gain:.2f} | {ad.log_evidence_ratio:+.2f} | {100 * r_k:.2f}, {math.degrees(d_k):+.2f} | {math.degrees(d_o):+.2f} | "
              f"{t_fit:.1f} |")
    print("\n| test head | RT60 s | SNR dB | model | median az err deg | p90 az err deg | front-back % | "
          "median lateral err deg | peer lateral deg (GCC-PHAT + Woodworth; radius and offset fitted on the same "
          "labels) | peer lateral deg (offset fitted, radius of the calibration heads) | trials |\n"
          "|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(_row_text(r))


if __name__ == "__main__":
    main()
