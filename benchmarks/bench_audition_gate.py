"""The simulator's detection gate ``min_cues`` from calibration sounds at held-out directions (issue 11).

Run: ``python benchmarks/bench_audition_gate.py`` (``BVM_BENCH_QUICK=1``: every 4th direction,
one SNR). The simulator's binaural model (calibrated every 2 deg of azimuth on its ears' HRIRs)
localises the calibration talker's sentences (never played in a scenario) from the odd-degree
azimuths it was not calibrated at, in half-overlapping 0.2 s blocks with white sensor noise at
10, 20 and 30 dB (:func:`bvm.audition.reliability.measure_block_errors`). Printed: the gross-error
rate (error > 25 deg) per octave of cue counts, the gate :func:`~bvm.audition.reliability.min_reliable_cues`
derives from it, the gate the simulator runs with (``bvm.experiment.models.SIM_MIN_CUES``), the
ITD-misfit gate of the blocks it keeps (:func:`~bvm.audition.reliability.max_itd_misfit`, against
``SIM_MAX_ITD_MISFIT_SD``, which a run may select), and
the measurement's rate in blocks per second against the front end's frames alone on one of its sentences.
"""

from __future__ import annotations

import os
import time
from dataclasses import replace

import numpy as np

from bvm.audition import BinauralFrontEnd, load_sound, render_binaural
from bvm.audition.reliability import (GROSS_ERROR_TOLERANCE_DEG, MISFIT_REFUSAL_RATE, gross_error_rates,
                                     max_itd_misfit, measure_block_errors, min_reliable_cues)
from bvm.datasets import data_path
from bvm.experiment import resolve_scenario
from bvm.experiment.models import (CALIBRATION_SOUNDS, SIM_AUDIO_BLOCK_S, SIM_MAX_ITD_MISFIT_SD, SIM_MIN_CUES,
                                   SITE_STEP_DEG, binaural_model, front_end_config)
from bvm.hrtf import HRIRSet
from bvm.sim.ears import load_hrirs

#: Source distance of the test renderings, metres (the shipped sets hold one measured distance).
TEST_DISTANCE_M = 1.5
#: Cue counts whose octave rates are printed.
SHOWN_COUNTS = (8, 16, 32, 48, 56, 64, 80, 96, 128, 192, 256)
SEED = 0


def main() -> None:
    quick = os.environ.get("BVM_BENCH_QUICK") == "1"
    ears = resolve_scenario("single_speaker").sim.ears
    model = binaural_model(ears, progress=False)
    front_end = BinauralFrontEnd(replace(front_end_config(model), min_cues=1))
    hrirs = load_hrirs(ears.hrtf, ears.sphere_radius_m)
    if not isinstance(hrirs, HRIRSet):
        raise RuntimeError("the benchmark needs a measured HRIR set (held-out directions between calibration sites)")
    deg = np.rint(np.degrees(hrirs.azimuth)).astype(int)
    # the directions calibrate_sim_model leaves out (it keeps every SITE_STEP_DEG), on the horizon
    held_out = np.flatnonzero((deg % SITE_STEP_DEG != 0) & (np.abs(hrirs.elevation) < 1e-6))
    if quick:
        held_out = held_out[::4]
    sounds = [load_sound(data_path("sounds", name)) for name in CALIBRATION_SOUNDS]
    snr = (20.0,) if quick else (10.0, 20.0, 30.0)
    t0 = time.perf_counter()
    errs = measure_block_errors(model, front_end, hrirs, sounds, azimuths_rad=hrirs.azimuth[held_out], snr_db=snr,
                                block_s=SIM_AUDIO_BLOCK_S, distance_m=TEST_DISTANCE_M, rng=np.random.default_rng(SEED))
    elapsed = time.perf_counter() - t0
    counts, rates, n = gross_error_rates(errs.n_cues, errs.error_deg)
    print(f"{held_out.size} held-out azimuths x {len(sounds)} sentences x SNR {snr} dB: {errs.n_cues.size} detected blocks")
    print(f"| cues N | blocks with N..2N-1 cues | gross errors (> {GROSS_ERROR_TOLERANCE_DEG:g} deg) | median error (deg) |")
    print("|---|---|---|---|")
    for c in SHOWN_COUNTS:
        i = np.searchsorted(counts, c)
        if i < counts.size:
            m = (errs.n_cues >= counts[i]) & (errs.n_cues < 2 * counts[i])
            print(f"| {counts[i]} | {n[i]} | {rates[i]:.3f} | {np.median(errs.error_deg[m]):.1f} |")
    gate = min_reliable_cues(errs.n_cues, errs.error_deg)
    kept = errs.n_cues >= SIM_MIN_CUES
    print(f"derived min_cues = {gate}; the simulator runs with SIM_MIN_CUES = {SIM_MIN_CUES}: it keeps "
          f"{kept.mean():.1%} of the blocks, {np.mean(errs.error_deg[kept] > GROSS_ERROR_TOLERANCE_DEG):.3f} of them "
          f"gross errors (all blocks: {np.mean(errs.error_deg > GROSS_ERROR_TOLERANCE_DEG):.3f})")
    mis = errs.itd_misfit_sd[kept]
    q = np.quantile(mis, [0.5, 0.9, 0.99, 0.999])
    print(f"ITD misfit at the MAP of the kept single-source blocks (SD): median {q[0]:.2f}, p90 {q[1]:.2f}, "
          f"p99 {q[2]:.2f}, p99.9 {q[3]:.2f}; derived max_itd_misfit_sd = {max_itd_misfit(mis):.1f} (refusing "
          f"{MISFIT_REFUSAL_RATE:.1%} of them); the project's SIM_MAX_ITD_MISFIT_SD = {SIM_MAX_ITD_MISFIT_SD} (an option of a run) "
          f"refuses {np.mean(mis > SIM_MAX_ITD_MISFIT_SD):.2%}; of their gross errors it refuses "
          f"{np.mean(mis[errs.error_deg[kept] > GROSS_ERROR_TOLERANCE_DEG] > SIM_MAX_ITD_MISFIT_SD):.1%} (front-back "
          "mirrors share the source's ITD: this gate is for blocks no single source explains)")
    # baseline in the same run: the front end's frames alone on one rendered sentence, per block of the measurement
    sig, fs = sounds[0]
    x = render_binaural(sig, fs, theta=float(hrirs.azimuth[held_out[0]]), phi=0.0, distance_m=TEST_DISTANCE_M,
                        hrirs=hrirs, noise_db=snr[0], rng=np.random.default_rng(SEED))
    n_block = int(round(SIM_AUDIO_BLOCK_S / front_end.config.hop_s))
    f0 = time.perf_counter()
    n_frames = front_end.frames(x, fs).n_frames
    fe_rate = max(1, (n_frames - n_block) // (n_block // 2) + 1) / (time.perf_counter() - f0)
    rate = errs.n_blocks / elapsed
    print("| stage | blocks/s | ratio to the front end alone |")
    print("|---|---|---|")
    print(f"| render + front end + aggregate + localise (the measurement) | {rate:.0f} | {rate / fe_rate:.2f} |")
    print(f"| front end frames alone, same blocks (baseline) | {fe_rate:.0f} | 1.00 |")

if __name__ == "__main__":
    main()
