"""Binaural audition benchmark: leave-one-head-out localisation vs peers, stability, detection, speed.

Run: ``.venv/bin/python benchmarks/bench_audition.py`` (``BVM_BENCH_QUICK=1`` for a short run).

Accuracy, leave one head out (every figure on a head NOT used for calibration): five heads,
the TU Berlin KEMAR (3 m), the MIT KEMAR (horizontal ring), two human heads of the SONICOM
database (shipped in the ``spatialaudiometrics`` wheel) and the rigid sphere. Each head's
cues are simulated once (:func:`bvm.audition.multicondition.simulate_cues`: augmented head
variants, anechoic and random shoebox rooms with RT60 0.2-0.6 s, 10-30 dB SNR, the CMU ARCTIC
"axb" talker and pink noise); the model tested on head H is calibrated on the other four
(:func:`~bvm.audition.multicondition.calibrate_pool`, tempering fitted inside that pool: by
default ``tempering="front_back_error"``, the ITD, ILD and ILD front-back weights chosen by the
capped site error, leave one head out inside the pool, then scaled for the log score). The front
end of calibration and test alike: the block ITD over every loud cell (``itd_cells="loud"``) and
onset-weighted ILDs (``ild_onset_db=3``); four anechoic and four room blocks per head variant and
site (``BVM_BENCH_BLOCKS``), the pool model a mixture over the pooled table and one table per
pool head and condition (``BVM_BENCH_MIXTURE=heads_rooms``,
:class:`~bvm.audition.multicondition.MixturePlan`), every pool learnt from its blocks and their
left-right mirror images (``BVM_BENCH_MIRROR=1``, ``calibrate_pool(mirror_ears=True)``); the
environment variables below switch each back.
Blind head: FABIAN (:func:`blind_heads`, the TU Berlin head-and-torso simulator) is only ever a
test head, with the model of all five heads; it was added after every design choice above.
Test signals: the "aew" talker and ``arctic_a0010`` (never used for calibration), one 0.5 s
block per trial, every 5 deg of the horizontal plane (2 deg off the sites on the 1-deg QU
and FABIAN sets), anechoic and in random rooms of RT60 0.3 and 0.6 s (image-source model through the
test head's HRIRs), at 30 and 10 dB SNR. Peers on the very same ear signals: GCC-PHAT with
8x band-limited lag interpolation and a parabolic peak mapped through Woodworth's ITD with
the head radius fitted (least squares) on the calibration heads, and pyroomacoustics'
SRP-PHAT and NormMUSIC (two microphones at the ear positions, free field).
Own head: QU calibrated on its own 5-deg sites (+ augmentation), tested 2 deg off them; and QU
as one head of a pool of all five (the same test signals).
Stability: a static talker in a RT60 0.3 s room at 30 dB, consecutive 0.5 s blocks, the
per-block MAP and the direction tracker (:class:`bvm.audition.tracker.DirectionTracker`).
Detection: sentences with 1.5 s pauses at 62 dB SPL (1 m) from 1.7 m, dish-washing noise at
40 dB SPL from behind, microphone self-noise; the share of 0.2 s blocks detected in pauses
and in speech, with the noise-floor tracker and with a fixed -70 dB threshold alone.

Speed: the front end (32 bands, 44.1 kHz stereo input) against the obvious SciPy pipeline
(``sosfilt`` per band, ``lfilter`` per lag) measured in the same run; the per-cell likelihood
on the paper grid (324,000 cells) against a direct NumPy evaluation of the normals per cell.
"""

from __future__ import annotations

import math
import os
import pickle
import time

import numpy as np
from scipy.special import expit
from scipy import signal
from scipy.signal import fftconvolve

from bvm.audition import AuditionConfig, BinauralFrontEnd, CalibrationPlan, calibrate, load_sound, render_binaural
from bvm.audition.binaural import resample_to
from bvm.audition.calibration import active_span
from bvm.audition.gcc import gcc_phat
from bvm.audition.multicondition import ConditionPlan, CueSamples, MixturePlan, calibrate_pool, simulate_cues
from bvm.audition.rooms import binaural_room_ir, random_room
from bvm.audition.synthesis import add_sensor_noise
from bvm.audition.tracker import DirectionTracker
from bvm.datasets import data_path
from bvm.grid import GridSpec
from bvm.hrtf import HRIRSet, SphereHead, load_mit_kemar, load_sofa, load_ssr_wav
from bvm.hrtf.augment import resample_set, sphere_set
from bvm.sim.ears import FABIAN_DISTANCE_M

QUICK = os.environ.get("BVM_BENCH_QUICK") == "1"
#: Optional comma-separated test heads (folds) to run, e.g. ``BVM_BENCH_HEADS="QU KEMAR,MIT KEMAR"``
#: (all five by default); every fold still calibrates on all the other heads.
FOLDS = tuple(h.strip() for h in os.environ.get("BVM_BENCH_HEADS", "").split(",") if h.strip())
#: ``BVM_BENCH_POOL_EXCLUDE``: comma-separated heads that are only ever test heads, never in a
#: calibration pool (e.g. ``sphere``: no pinnae, so its front-back cues contradict the real heads').
POOL_EXCLUDE = tuple(h.strip() for h in os.environ.get("BVM_BENCH_POOL_EXCLUDE", "").split(",") if h.strip())
#: How the pool models weigh their cues (:func:`bvm.audition.multicondition.calibrate_pool`'s
#: ``tempering``): ``BVM_BENCH_TEMPERING`` = ``front_back_error`` (default: ITD, ILD and the ILDs'
#: front-back term, weights chosen by the capped site error leave one head out inside the pool)
#: or ``log_score`` (the two weights ``(w_itd, w_ild)`` by the log score, the earlier model).
TEMPERING = os.environ.get("BVM_BENCH_TEMPERING", "front_back_error")
#: The cells the block ITD sums (:class:`bvm.audition.AuditionConfig`'s ``itd_cells``):
#: ``BVM_BENCH_ITD_CELLS`` = ``loud`` (default here: every in-band cell of the loud frames) or
#: ``selected`` (the coherence-selected cells, the library default and the earlier benchmark).
#: ``BVM_BENCH_ILD_ONSET_DB``: the ILDs' onset weighting (``ild_onset_db``; 3 dB here, 0 = off,
#: the library default).
BENCH_CONFIG = AuditionConfig(itd_cells=os.environ.get("BVM_BENCH_ITD_CELLS", "loud"),
                              ild_onset_db=float(os.environ.get("BVM_BENCH_ILD_ONSET_DB", "3.0")))
#: ``BVM_BENCH_MIXTURE``: the pool models' :class:`bvm.audition.multicondition.MixturePlan` grouping,
#: ``heads_rooms`` (default here: the pooled table plus one table per pool head and anechoic / room
#: condition, the likelihood a mixture over them), ``heads`` (one per pool head) or ``none`` (one
#: pooled table, the library default and the earlier benchmark). ``BVM_BENCH_BLOCKS``:
#: ``anechoic,room`` blocks per head variant and site in the calibration plans (default ``4,4``
#: here; ``1,1`` is the library's ``ConditionPlan`` default and the earlier benchmark).
MIXTURE_NAME = os.environ.get("BVM_BENCH_MIXTURE", "heads_rooms")
MIXTURE = None if MIXTURE_NAME == "none" else MixturePlan(groups=MIXTURE_NAME)
CAL_BLOCKS = tuple(int(v) for v in os.environ.get("BVM_BENCH_BLOCKS", "4,4").split(","))
if len(CAL_BLOCKS) != 2:
    raise ValueError(f"BVM_BENCH_BLOCKS must be 'anechoic,room' block counts, got {CAL_BLOCKS}")
#: ``BVM_BENCH_MIRROR``: ``1`` (default here) calibrates every pool on its blocks and their left-right
#: mirror images (``calibrate_pool(mirror_ears=True)``); ``0``: the blocks alone (the library default
#: and the earlier benchmark).
MIRROR_NAME = os.environ.get("BVM_BENCH_MIRROR", "1")
if MIRROR_NAME not in ("0", "1"):
    raise ValueError(f"BVM_BENCH_MIRROR must be 0 or 1, got {MIRROR_NAME!r}")
MIRROR = MIRROR_NAME == "1"
#: ``BVM_BENCH_PARTS``: comma-separated parts of :func:`main` to run (default all):
#: speed, accuracy, elevation, distance, own, pauses.
PARTS = tuple(p.strip() for p in os.environ.get("BVM_BENCH_PARTS", "").split(",") if p.strip())
#: ``BVM_BENCH_TRIAL_SEED``: the seed of the accuracy part's trial draws (speech segments, noise, rooms) per
#: fold; 11 (default) is the tables'; other seeds measure how much one run moves (audition14).
TRIAL_SEED = int(os.environ.get("BVM_BENCH_TRIAL_SEED", "11"))
FS = 16000.0
CAL_SOUNDS = ("cmu_arctic_us_axb_a0004.wav", "cmu_arctic_us_axb_a0005.wav", "cmu_arctic_us_axb_a0006.wav")
TEST_SOUNDS = ("cmu_arctic_us_aew_a0001.wav", "cmu_arctic_us_aew_a0002.wav", "cmu_arctic_us_aew_a0003.wav",
               "arctic_a0010.wav")
BLOCK_S = 0.5
EAR_SPACING_M = 2 * SphereHead().radius_m
C_M_S = 343.0
#: Directions within this of +-90 deg are not scored for front-back confusion (degrees).
LATERAL_BAND_DEG = 10.0
#: Lag range searched by the GCC-PHAT peer, seconds (beyond any head's ITD).
GCC_MAX_LAG_S = 0.0011
#: Test conditions: (RT60 s, 0 = anechoic; SNR dB).
CONDITIONS = ((0.0, 30.0), (0.0, 10.0), (0.3, 30.0), (0.3, 10.0), (0.6, 30.0), (0.6, 10.0))
#: Source distance in the rooms, metres.
ROOM_DISTANCE_M = 1.5
#: Pink-noise calibration sound: seconds and seed.
PINK_S, PINK_SEED = 4.0, 7


def _err_deg(a: float, b: float) -> float:
    return abs((math.degrees(a - b) + 180.0) % 360.0 - 180.0)


def _lateral_err_deg(a: float, b: float) -> float:
    """Error of the lateral angle ``asin(sin theta)``: front-back mirror images count as equal."""
    return abs(math.degrees(math.asin(math.sin(a)) - math.asin(math.sin(b))))


def _front_back(est: float, true: float) -> bool | None:
    if abs(abs(math.degrees(true)) - 90.0) < LATERAL_BAND_DEG:
        return None
    return (math.cos(est) > 0) != (math.cos(true) > 0)


def pink_noise(n: int, seed: int) -> np.ndarray:
    """1/f-power Gaussian noise (a broadband calibration sound), unit RMS."""
    X = np.fft.rfft(np.random.default_rng(seed).standard_normal(n))
    f = np.arange(X.size, dtype=float)
    f[0] = 1.0
    x = np.fft.irfft(X / np.sqrt(f), n)
    return x / np.sqrt(np.mean(x * x))


# ------------------------------------------------------------------ peers
def woodworth_lateral(itd_s: float, radius_m: float) -> float:
    """Lateral angle (rad, sign of the ITD) whose Woodworth ITD ``(a/c)(t + sin t)`` is ``|itd_s|``."""
    lat = np.linspace(0.0, math.pi / 2, 4001)
    return math.copysign(float(np.interp(abs(itd_s), radius_m / C_M_S * (lat + np.sin(lat)), lat)), itd_s)


def fit_woodworth_radius(heads: list[HRIRSet], sounds: list[np.ndarray], rng: np.random.Generator) -> float:
    """Least-squares head radius of Woodworth's formula from GCC-PHAT ITDs of the calibration heads
    (their horizontal-plane directions, speech at 30 dB): ``itd = (a / c) (t + sin t)``."""
    x, y = [], []
    n = int(BLOCK_S * FS)
    for h in heads:
        for i in np.flatnonzero(np.abs(h.elevation) < 1e-6):
            s = sounds[int(rng.integers(len(sounds)))]
            st = int(rng.integers(0, s.size - n))
            sig = add_sensor_noise(fftconvolve(s[None, st: st + n], h.ir[i], axes=-1)[:, :n], 30.0, rng)
            lat = abs(math.asin(math.sin(h.azimuth[i])))
            x.append(lat + math.sin(lat))
            y.append(abs(gcc_phat(sig, FS, GCC_MAX_LAG_S)))
    xa, ya = np.asarray(x), np.asarray(y)
    return float(np.sum(xa * ya) / np.sum(xa * xa)) * C_M_S


class PraPeer:
    """pyroomacoustics DOA (SRP-PHAT or NormMUSIC) on the two ear signals, a free-field 2-mic array."""

    def __init__(self, name: str, fs: float, nfft: int = 512) -> None:
        import pyroomacoustics as pra

        a = EAR_SPACING_M / 2
        mics = np.array([[-a, a], [0.0, 0.0]])  # x right, y forward; left ear first
        self.nfft = nfft
        self.doa = pra.doa.algorithms[name](mics, fs, nfft, c=C_M_S, num_src=1,
                                            azimuth=np.radians(np.arange(360.0)))

    def azimuth(self, x: np.ndarray) -> float:
        _, _, Z = signal.stft(x, nperseg=self.nfft, noverlap=self.nfft // 2)
        self.doa.locate_sources(Z, freq_range=[200.0, 7000.0])
        phi = float(self.doa.azimuth_recon[0])  # counter-clockwise from +x (right)
        th = math.pi / 2 - phi  # project azimuth: clockwise from forward
        return (th + math.pi) % (2 * math.pi) - math.pi


# --------------------------------------------------------------- accuracy
def _heads() -> dict[str, HRIRSet | SphereHead]:
    def ring(h: HRIRSet) -> HRIRSet:
        return h.subset(np.abs(h.elevation) < 1e-6)

    return {"QU KEMAR": load_sofa(data_path("hrtf", "qu_kemar_3m", "KEMAR_HRTFs_lfcorr.sofa")),
            "MIT KEMAR": ring(load_mit_kemar(data_path("hrtf", "mit_kemar", "mit_kemar_normal_pinna.npz"))),
            "SONICOM 1": load_sofa(data_path("hrtf", "sonicom", "sonicom_example_1.sofa")),
            "SONICOM 2": load_sofa(data_path("hrtf", "sonicom", "sonicom_example_2.sofa")),
            "sphere": SphereHead()}


#: Heads that are only ever tested, never calibrated on and never seen while the method was
#: designed ("blind"): each is tested with the model calibrated on all the heads of :func:`_heads`.
#: FABIAN (TU Berlin head-and-torso simulator, horizontal ring every 1 deg, from the SoundScape
#: Renderer's Debian package; data/SOURCES.md) was added after every design choice and run once.
#: The format stores no distance: ``FABIAN_DISTANCE_M`` is the simulator's placeholder (only directions are used).


def blind_heads() -> dict[str, HRIRSet]:
    return {"FABIAN": load_ssr_wav(data_path("hrtf", "fabian", "hrirs_fabian_min_phase_eq.wav"),
                                   distance_m=FABIAN_DISTANCE_M)}


def _test_set(head: HRIRSet | SphereHead, name: str) -> HRIRSet:
    """The test head at 16 kHz; the sphere sampled 2.5 deg off the sites (plus elevations for rooms)."""
    if isinstance(head, SphereHead):
        return sphere_set(head, azimuth_deg=np.arange(2.5, 360.0, 5.0), elevation_deg=np.arange(-60.0, 61.0, 20.0),
                          distance_m=ROOM_DISTANCE_M, fs_hz=FS)
    return resample_set(head, FS)


def _test_directions(t: HRIRSet) -> np.ndarray:
    ring = np.flatnonzero(np.abs(t.elevation) < 1e-6)
    deg = np.rint(np.degrees(t.azimuth[ring])).astype(int)
    if ring.size >= 360:  # a 1-deg set (QU KEMAR, FABIAN): 2 deg off the 5-deg sites
        ring = ring[deg % 5 == 2]
    return ring[:: 3] if QUICK else ring


def _render(t: HRIRSet, i: int, seg: np.ndarray, rt60: float, snr: float, rng: np.random.Generator) -> np.ndarray:
    th = float(t.azimuth[i])
    if rt60 == 0.0:
        ir = t.ir[i]
    else:
        room = random_room(rng, rt60_s=rt60, theta=th, phi=0.0, distance_m=ROOM_DISTANCE_M)
        ir = binaural_room_ir(t, room, theta=th, phi=0.0, distance_m=ROOM_DISTANCE_M, rng=rng)
    y = fftconvolve(seg[None, :], ir, axes=-1)[:, : seg.size]
    return add_sensor_noise(y, snr, rng)


def _noise_floor_dbfs(x: np.ndarray, snr: float) -> float:
    """Level of the sensor noise in ``x`` at ``snr`` (what the tracked floor converges to in a pause)."""
    return 10.0 * math.log10(float(np.mean(x * x)) / (1.0 + 10.0 ** (snr / 10.0)))


def heard_block(t: HRIRSet, i: int, trial: int, tests: list[np.ndarray], rt60: float, snr: float,
                fe: BinauralFrontEnd, rng: np.random.Generator) -> tuple:
    """One trial's 0.5 s block (plus the front end's warm-up) of test sound ``trial`` (cycling) from
    direction ``i`` of ``t`` in the condition: its cues (the noise floor known) and ear signals."""
    n = int(round((BLOCK_S + fe.config.warmup_s) * FS))
    sig = tests[trial % len(tests)]
    st = int(rng.integers(0, sig.size - n))
    x = _render(t, int(i), sig[st: st + n], rt60, snr, rng)
    return fe.aggregate(fe.frames(x, FS), noise_floor_dbfs=_noise_floor_dbfs(x, snr)), x


def score_trial(err: list, lat: list, fb: list, est: float, true: float) -> None:
    """Append one trial's azimuth error, lateral error (deg) and front-back confusion (none within
    :data:`LATERAL_BAND_DEG` of +-90 deg); no estimate counts as 180 and 90 deg."""
    if not np.isfinite(est):
        err.append(180.0)
        lat.append(90.0)
        return
    err.append(_err_deg(est, true))
    lat.append(_lateral_err_deg(est, true))
    c = _front_back(est, true)
    if c is not None:
        fb.append(c)


def _sounds(names: tuple[str, ...]) -> list[np.ndarray]:
    out = []
    for f in names:
        x, fs = load_sound(data_path("sounds", f))
        out.append(active_span(resample_to(x, fs, FS), FS, math.inf))
    return out


def pool_plan() -> ConditionPlan:
    """The calibration plan of the leave-one-head-out pools."""
    return ConditionPlan(site_step_deg=5.0, block_s=BLOCK_S, head_scales=(1.0,) if QUICK else (0.93, 1.07),
                         anechoic_blocks=CAL_BLOCKS[0], room_blocks=CAL_BLOCKS[1])


def calibration_samples() -> dict[str, CueSamples]:
    """Every head's simulated calibration cues (:func:`pool_plan`), from ``BVM_BENCH_CUE_CACHE`` when it
    holds the cues of this front end and plan (written there otherwise)."""
    heads = _heads()
    cfg = BENCH_CONFIG
    plan = pool_plan()
    cal = _cal_sounds()
    cache = os.environ.get("BVM_BENCH_CUE_CACHE")  # a pickle of the simulated cues (same plan, same front end)
    key = (cfg.to_dict(), plan.to_dict())  # a cache holds the cues of one front end and one plan
    samples = None
    if cache and os.path.exists(cache):
        with open(cache, "rb") as fh:
            got = pickle.load(fh)
        if isinstance(got, tuple) and len(got) == 2 and got[0] == key:
            samples = got[1]
    if samples is None:
        samples = {k: simulate_cues([h], cal, config=cfg, plan=plan) for k, h in heads.items()}
        if cache:
            with open(cache, "wb") as fh:
                pickle.dump((key, samples), fh)
    return samples


def pool_model(samples: dict[str, CueSamples], test_name: str):
    """The fold's model, calibrated on every head but ``test_name`` (and ``POOL_EXCLUDE``); and that pool."""
    pool = [k for k in samples if k != test_name and k not in POOL_EXCLUDE]
    model = calibrate_pool([], [], config=BENCH_CONFIG, plan=pool_plan(), tempering=TEMPERING, mixture=MIXTURE,
                           mirror_ears=MIRROR, samples=CueSamples.concat([samples[k] for k in pool]))
    return model, pool


def leave_one_head_out() -> tuple[list[tuple], list[tuple], dict]:
    heads = _heads()
    cfg = BENCH_CONFIG
    plan = pool_plan()
    cal = _cal_sounds()
    t0 = time.perf_counter()
    samples = calibration_samples()
    t_sim = time.perf_counter() - t0
    tests = _sounds(TEST_SOUNDS)
    cal_speech = [s for s, _ in cal[: len(CAL_SOUNDS)]]
    rows, stab = [], []
    info = {"t_sim_s": t_sim, "n_blocks": {k: int(v.site.size) for k, v in samples.items()}}
    fe_cfg = cfg
    for test_name, test_head in {**heads, **blind_heads()}.items():  # each head left out, then the blind ones
        if FOLDS and test_name not in FOLDS:
            continue
        model, pool = pool_model(samples, test_name)
        info.setdefault("weights", {})[test_name] = (model.itd_weight, model.ild_weight, model.fb_weight)
        rng = np.random.default_rng(TRIAL_SEED)
        radius = fit_woodworth_radius([_test_set(heads[k], k) for k in pool], cal_speech, rng)
        info.setdefault("radius_m", {})[test_name] = radius
        t = _test_set(test_head, test_name)
        idx = _test_directions(t)
        peers = {"GCC-PHAT+Woodworth": lambda x: woodworth_lateral(gcc_phat(x, FS, GCC_MAX_LAG_S), radius),
                 "pra SRP-PHAT": PraPeer("SRP", FS).azimuth, "pra NormMUSIC": PraPeer("NormMUSIC", FS).azimuth}
        fe = BinauralFrontEnd(fe_cfg)
        for rt60, snr in CONDITIONS:
            res: dict[str, tuple[list, list, list]] = {k: ([], [], []) for k in ["bvm (ours)", *peers]}
            for trial, i in enumerate(idx):
                cues, x = heard_block(t, int(i), trial, tests, rt60, snr, fe, rng)
                est = {"bvm (ours)": model.localise(cues)[0]}
                est.update({k: f(x) for k, f in peers.items()})
                true = float(t.azimuth[i])
                for k, e in est.items():
                    score_trial(*res[k], e, true)
            for k, (err, lat, fb) in res.items():
                rows.append((test_name, rt60, snr, k, float(np.median(err)), float(np.percentile(err, 90)),
                             100.0 * float(np.mean(fb)), float(np.median(lat)), len(err)))
                print("  (progress) " + _row_text(rows[-1]), flush=True)
        stab.append((test_name, *stability(model, t, idx, tests, rng)))
        print(f"  (progress) stability {test_name}: {tuple(round(v, 2) for v in stab[-1][1:])}", flush=True)
    if not FOLDS or "QU KEMAR" in FOLDS:  # QU as a head of the calibration: the pool of all heads
        model = calibrate_pool([], [], config=cfg, plan=plan, tempering=TEMPERING, mixture=MIXTURE, mirror_ears=MIRROR,
                               samples=CueSamples.concat([samples[k] for k in heads if k not in POOL_EXCLUDE]))
        info["in_pool"] = _own_test(model, heads["QU KEMAR"])
    return rows, stab, info


def stability(model, t: HRIRSet, idx: np.ndarray, tests: list[np.ndarray], rng: np.random.Generator
              ) -> tuple[float, float, float, float, int]:
    """Static talkers in a RT60 0.3 s room at 30 dB: median |change| of consecutive estimates and
    median error, per block and tracked (deg), over consecutive 0.5 s blocks of the test talker."""
    speech = np.concatenate(tests[:3])
    n = int(round(BLOCK_S * FS))
    n_blocks = 6 if QUICK else 10
    raw_d, trk_d, raw_e, trk_e = [], [], [], []
    for i in idx[:: max(1, idx.size // (4 if QUICK else 8))]:
        th = float(t.azimuth[i])
        room = random_room(rng, rt60_s=0.3, theta=th, phi=0.0, distance_m=ROOM_DISTANCE_M)
        ir = binaural_room_ir(t, room, theta=th, phi=0.0, distance_m=ROOM_DISTANCE_M, rng=rng)
        y = add_sensor_noise(fftconvolve(speech[None, : n * n_blocks], ir, axes=-1)[:, : n * n_blocks], 30.0, rng)
        fe = BinauralFrontEnd(model.config)
        tracker = DirectionTracker(model)
        prev_r = prev_t = None
        for b in range(n_blocks):
            cues = fe.process(y[:, b * n: (b + 1) * n], FS)
            tr, _ = tracker.step(cues, BLOCK_S)
            if not cues.detected:
                continue
            r = model.localise(cues)[0]
            raw_e.append(_err_deg(r, th))
            trk_e.append(_err_deg(tr, th))
            if prev_r is not None:
                raw_d.append(_err_deg(r, prev_r))
                trk_d.append(_err_deg(tr, prev_t))
            prev_r, prev_t = r, tr
    return (float(np.median(raw_d)), float(np.median(trk_d)), float(np.median(raw_e)), float(np.median(trk_e)),
            len(raw_d))


def own_head(head: HRIRSet) -> tuple[float, float, float, int]:
    """``head`` calibrated on its own 5-deg sites (augmented, rooms, noise), tested 2 deg off them at 30 dB.

    Its blocks are not mirrored: the model is used on this very head and should keep its asymmetry
    (FABIAN's midline is turned 5.5 deg from its labels; QU gives the same figure either way)."""
    plan = ConditionPlan(block_s=BLOCK_S, head_scales=(1.0,) if QUICK else (0.97, 1.03),
                         spectral_sd_db=0.5, per_direction_sd_db=0.25,
                         anechoic_blocks=CAL_BLOCKS[0], room_blocks=CAL_BLOCKS[1])
    model = calibrate_pool([head], _cal_sounds(), config=BENCH_CONFIG, plan=plan, tempering=TEMPERING,
                           mixture=MIXTURE, mirror_ears=False)
    return _own_test(model, head)


def _cal_sounds() -> list[tuple[np.ndarray, float]]:
    """The calibration sounds: the "axb" talker and pink noise."""
    return [(s, FS) for s in _sounds(CAL_SOUNDS)] + [(0.1 * pink_noise(int(PINK_S * FS), PINK_SEED), FS)]


def blind_head_in_pool(samples: dict[str, CueSamples], head: HRIRSet) -> tuple[float, float, float, int]:
    """A blind head added to the pool of all the others (its cues simulated with :func:`pool_plan`),
    tested 2 deg off its sites at 30 dB: what calibrating on a user's own head buys. With mirror images
    on, only the other heads' blocks are mirrored (the model is used on this head)."""
    own = simulate_cues([head], _cal_sounds(), config=BENCH_CONFIG, plan=pool_plan())
    pooled = CueSamples.concat([*samples.values(), own])
    others = tuple(h for h in pooled.head_names if h not in own.head_names)
    model = calibrate_pool([], [], config=BENCH_CONFIG, plan=pool_plan(), tempering=TEMPERING, mixture=MIXTURE,
                           mirror_ears=others if MIRROR else False, samples=pooled)
    return _own_test(model, head)


def _own_test(model, head: HRIRSet) -> tuple[float, float, float, int]:
    """Median, p90 azimuth error (deg), front-back % and trials of ``model`` on a 1-deg set (QU, FABIAN)
    2 deg off its 5-deg sites, 30 dB anechoic (the same seeded signals for every model)."""
    cfg = model.config
    t = resample_set(head, FS)
    idx = _test_directions(t)
    tests = _sounds(TEST_SOUNDS)
    rng = np.random.default_rng(12)
    fe = BinauralFrontEnd(cfg)
    err, fb = [], []
    for trial, i in enumerate(idx):
        e = model.localise(heard_block(t, int(i), trial, tests, 0.0, 30.0, fe, rng)[0])[0]
        err.append(_err_deg(e, float(t.azimuth[i])) if np.isfinite(e) else 180.0)
        c = _front_back(e, float(t.azimuth[i])) if np.isfinite(e) else True
        if c is not None:
            fb.append(c)
    return float(np.median(err)), float(np.percentile(err, 90)), 100.0 * float(np.mean(fb)), len(err)


def pause_detection() -> list[tuple[str, float, float, int, int]]:
    """Share of 0.2 s blocks detected inside pauses and inside speech (see the module docstring)."""
    qu = resample_set(load_sofa(data_path("hrtf", "qu_kemar_3m", "KEMAR_HRTFs_lfcorr.sofa")), FS)
    p_ref = 20e-6
    gap = int(1.5 * FS)
    sents = _sounds(TEST_SOUNDS[:3])
    parts, active = [], []
    for s in sents:
        s = s / np.sqrt(np.mean(s * s))
        parts += [s, np.zeros(gap)]
        active += [np.ones(s.size, bool), np.zeros(gap, bool)]
    talk = np.concatenate(parts) * p_ref * 10 ** (62.0 / 20.0)
    on = np.concatenate(active)
    dishes, fs_d = load_sound(data_path("sounds", "doing_the_dishes.wav"))
    dishes = resample_to(dishes, fs_d, FS)[: talk.size]
    dishes = dishes / np.sqrt(np.mean(dishes ** 2)) * p_ref * 10 ** (40.0 / 20.0)
    spk = qu.ir[qu.nearest_index(math.radians(-41.0), 0.0)] / 1.7
    bg = qu.ir[qu.nearest_index(math.pi, 0.0)] / 2.4
    x = fftconvolve(talk[None], spk, axes=-1)[:, : talk.size] + fftconvolve(dishes[None], bg, axes=-1)[:, : talk.size]
    x += p_ref * 10 ** (27.0 / 20.0) * np.random.default_rng(13).standard_normal(x.shape)
    n = int(0.2 * FS)
    out = []
    for label, cfg, tracked in (("noise-floor tracker (ours)", AuditionConfig(detection_level_dbfs=-100.0), True),
                                ("fixed -70 dB threshold only", AuditionConfig(detection_level_dbfs=-70.0), False)):
        fe = BinauralFrontEnd(cfg)
        det_pause, det_talk = [], []
        for b in range(x.shape[1] // n):
            blk = x[:, b * n: (b + 1) * n]
            # the fixed threshold: the block judged without a tracked floor (aggregate's default)
            d = fe.process(blk, FS).detected if tracked else fe.aggregate(fe.frames(blk, FS)).detected
            seg = on[b * n: (b + 1) * n]
            if not seg.any():
                det_pause.append(d)
            elif seg.all():
                det_talk.append(d)
        out.append((label, 100.0 * float(np.mean(det_pause)), 100.0 * float(np.mean(det_talk)), len(det_pause),
                    len(det_talk)))
    return out


def elevation_accuracy() -> tuple[float, float, float, int]:
    mit = load_mit_kemar(data_path("hrtf", "mit_kemar", "mit_kemar_normal_pinna.npz"))
    order = np.lexsort((mit.azimuth, mit.elevation))
    rank = np.empty(mit.n_dirs, int)
    # alternate directions within each elevation ring
    for e in np.unique(mit.elevation):
        ring = order[mit.elevation[order] == e]
        rank[ring] = np.arange(ring.size)
    cal_mask = rank % 2 == 0
    plan = CalibrationPlan(snr_db=(30.0,), block_s=BLOCK_S, max_blocks_per_sound=2, d_el_deg=10.0)
    sounds = [load_sound(data_path("sounds", f)) for f in CAL_SOUNDS[: 1 if QUICK else 2]]
    model = calibrate(mit.subset(cal_mask), sounds, plan=plan, progress=not QUICK)
    fe = BinauralFrontEnd(model.config)
    test_idx = np.flatnonzero(~cal_mask)[:: 6 if QUICK else 2]
    sig, f = load_sound(data_path("sounds", TEST_SOUNDS[0]))
    sig = active_span(sig, f, 2.0)
    rng = np.random.default_rng(1)
    el_err, az_err = [], []
    for i in test_idx:
        start = int(rng.integers(0, sig.size - int(BLOCK_S * f)))
        x = render_binaural(sig[start: start + int(BLOCK_S * f)], f, theta=mit.azimuth[i], phi=mit.elevation[i],
                            distance_m=1.4, hrirs=mit, noise_db=30.0, rng=rng)
        th, ph, _ = model.localise(fe.aggregate(fe.frames(x, f)))
        el_err.append(abs(math.degrees(ph - mit.elevation[i])))
        if abs(math.degrees(mit.elevation[i])) < 60:
            az_err.append(_err_deg(th, mit.azimuth[i]))
    return float(np.median(el_err)), float(np.percentile(el_err, 90)), float(np.median(az_err)), len(test_idx)


def distance_accuracy() -> tuple[float, float, float, int]:
    head = SphereHead()
    spec = GridSpec()
    plan = CalibrationPlan(snr_db=(30.0,), block_s=BLOCK_S, max_blocks_per_sound=1 if QUICK else 2,
                           sphere_d_az_deg=30.0 if QUICK else 10.0)
    sounds = [load_sound(data_path("sounds", CAL_SOUNDS[0]))]
    model = calibrate(head, sounds, plan=plan)
    fe = BinauralFrontEnd(model.config)
    sig, f = load_sound(data_path("sounds", TEST_SOUNDS[0]))
    sig = active_span(sig, f, 2.0)
    rng = np.random.default_rng(2)
    err, base = [], []
    for _ in range(8 if QUICK else 30):
        th = math.radians(float(rng.uniform(-90, 90)))
        r = float(np.exp(rng.uniform(math.log(spec.rho_min), math.log(spec.rho_max))))
        start = int(rng.integers(0, sig.size - int(BLOCK_S * f)))
        x = render_binaural(sig[start: start + int(BLOCK_S * f)], f, theta=th, phi=0.0, distance_m=r, hrirs=head,
                            noise_db=30.0, rng=rng)
        _, _, r_est = model.localise(fe.aggregate(fe.frames(x, f)))
        err.append(abs(r_est - r))
        base.append(abs(math.sqrt(spec.rho_min * spec.rho_max) - r))
    return float(np.median(err)), float(np.percentile(err, 90)), float(np.median(base)), len(err)


# ------------------------------------------------------------------ speed
def _median_time(f, n: int) -> float:
    """Median CPU seconds of ``f()`` (process time: one core's work, robust to a shared machine)."""
    ts = []
    for _ in range(n):
        t = time.process_time()
        f()
        ts.append(time.process_time() - t)
    return float(np.median(ts))


def scipy_front_end(x: np.ndarray, fs: float, fe: BinauralFrontEnd) -> np.ndarray:
    """The obvious SciPy pipeline: resample, sosfilt per band, hair cells, lfilter per lag."""
    c = fe.config
    x = signal.resample_poly(x, 160, 441, axis=-1) if fs == 44100.0 else x
    bank, ihc = fe.cochlea._bank()
    M = int(math.ceil(c.max_itd_s * c.fs_hz))
    alpha = 1.0 / (c.window_s * c.fs_hz)
    hop = int(round(c.hop_s * c.fs_hz))
    out = []
    for sos in bank:
        y = signal.sosfilt(sos, x, axis=-1)
        z = signal.sosfilt(ihc, np.maximum(y, 0.0), axis=-1)
        zp = np.pad(z[1], M)
        prods = np.stack([z[0] * zp[2 * M - j: 2 * M - j + z.shape[1]] for j in range(2 * M + 1)])
        a12 = signal.lfilter([alpha], [1.0, alpha - 1.0], prods, axis=-1)[:, ::hop]
        out.append(a12)
    return np.stack(out)


def speed() -> list[tuple]:
    rows = []
    fs = 44100.0
    dur = 2.0 if QUICK else 5.0
    rng = np.random.default_rng(3)
    x = 0.1 * rng.standard_normal((2, int(dur * fs)))
    fe = BinauralFrontEnd(BENCH_CONFIG)
    fe.process(x[:, :4410], fs)  # compile / load kernels
    n = 3 if QUICK else 7
    t_ours = _median_time(lambda: (fe.reset(), fe.process(x, fs)), n)
    t_ref = _median_time(lambda: scipy_front_end(x, fs, fe), max(1, n // 2))
    rows.append(("front end, 32 bands, 44.1 kHz stereo", f"{dur / t_ours:.1f}x real time",
                 f"{dur / t_ref:.1f}x real time", f"{t_ref / t_ours:.1f}x"))
    # likelihood on the paper grid
    qu = load_sofa(data_path("hrtf", "qu_kemar_3m", "KEMAR_HRTFs_lfcorr.sofa"))
    az = np.rint(np.degrees(qu.azimuth)).astype(int)
    model = calibrate(qu.subset(az % 30 == 0), [load_sound(data_path("sounds", CAL_SOUNDS[0]))],
                      plan=CalibrationPlan(snr_db=(20.0,), max_blocks_per_sound=1))
    spec = GridSpec()
    sig, f = load_sound(data_path("sounds", TEST_SOUNDS[0]))
    xs = render_binaural(active_span(sig, f, BLOCK_S), f, theta=0.5, phi=0.0, distance_m=3.0, hrirs=qu)
    cues = BinauralFrontEnd(model.config).process(xs, f)
    R = np.eye(3)
    model.likelihood(cues, spec, R_EH=R)
    t_lik = _median_time(lambda: model.likelihood(cues, spec, R_EH=R), 20)
    flat = model._index_map(spec, R)[0].ravel()

    n_entries = model.ild_mean_db[..., 0].size
    # Head elevation of each cell's column (R = I: the map's elevation); beyond the margin: ratio 1.
    flat_el = np.broadcast_to(spec.phi_centers[None, None, :], spec.shape).ravel()
    outside = np.abs(flat_el) > math.radians(model.config.elevation_margin_deg)

    def log_normals(entries: np.ndarray) -> np.ndarray:
        """log N_x(Z) - log B(Z) for table entries x, directly from the normals."""
        c = model.config
        i_el, rest = np.divmod(entries, model.azimuth.size * model.distance_m.size)
        i_az, i_d = np.divmod(rest, model.distance_m.size)
        m = cues.mask
        zt = (cues.itd_s - model.itd_mean_s[i_el, i_az]) / model.itd_sd_s[i_el, i_az]
        mu, sd = model.ild_mean_db[i_el, i_az, i_d][:, m], model.ild_sd_db[i_el, i_az, i_d][:, m]
        zl = (cues.ild_db[m] - mu) / sd
        itd = -0.5 * zt ** 2 - np.log(model.itd_sd_s[i_el, i_az]) + math.log(2 * c.max_itd_s / math.sqrt(2 * math.pi))
        ild = (-0.5 * zl ** 2 - np.log(sd)).sum(-1) + m.sum() * math.log(2 * c.ild_range_db / math.sqrt(2 * math.pi))
        return model.itd_weight * itd + model.ild_weight * ild  # the fitted tempering (1 when untempered)

    def naive() -> np.ndarray:
        c = model.config
        # P(Z | S=0) = the table's mixture: log N_C / M = log N_C / B - log mean_x N_x / B
        mix = np.logaddexp.reduce(log_normals(np.arange(n_entries))) - math.log(n_entries)
        ratio = 0.5 + 0.5 * np.exp(np.clip(log_normals(flat) - mix, 0.0, c.max_log_ratio))
        return np.where(outside, 1.0, ratio)

    t_naive = _median_time(naive, 3)
    ref = naive().reshape(spec.shape)
    got = model.likelihood(cues, spec, R_EH=R)
    assert np.allclose(got[1] / got[0], ref, rtol=1e-4), "fast and direct likelihoods disagree"
    t_new_pose = _median_time(lambda: (model._cache.clear(), model.likelihood(cues, spec, R_EH=R)), 5)
    rows.append(("likelihood, 324,000 cells (cached pose)", f"{1e3 * t_lik:.2f} ms", f"{1e3 * t_naive:.1f} ms",
                 f"{t_naive / t_lik:.1f}x"))
    rows.append(("likelihood, 324,000 cells (new head pose)", f"{1e3 * t_new_pose:.2f} ms", f"{1e3 * t_naive:.1f} ms",
                 f"{t_naive / t_new_pose:.1f}x"))

    # question 2 (what the loop asks of every heard block): per table entry and gathered, against
    # the same posterior and MAP computed on every cell (the implementation before this one)
    def per_cell_posterior() -> tuple[np.ndarray, tuple[int, ...]]:
        cap, p_s = model.config.max_log_ratio, 0.25
        raw = np.take(model.log_ratio_table(cues).ravel(), flat).reshape(spec.shape)
        lr = np.clip(raw, -cap, cap)
        prob = expit(lr + math.log(p_s / (1.0 - p_s))).astype(np.float32)
        key = np.where(lr == lr.max(), raw, -np.inf) - 1e-6 * np.abs(spec.phi_centers)[None, None, :]
        return prob, np.unravel_index(int(np.argmax(key)), spec.shape)

    post = model.source_posterior(cues, spec, R_EH=R)
    prob, (i, j, k) = per_cell_posterior()
    assert np.array_equal(post.prob, prob) and (post.rho, post.theta, post.phi) == (
        spec.rho_centers[i], spec.theta_centers[j], spec.phi_centers[k]), "posteriors disagree"
    t_post = _median_time(lambda: model.source_posterior(cues, spec, R_EH=R), 20)
    t_post_cells = _median_time(per_cell_posterior, 5)
    rows.append(("source posterior + MAP, 324,000 cells (cached pose)", f"{1e3 * t_post:.2f} ms",
                 f"per cell {1e3 * t_post_cells:.1f} ms", f"{t_post_cells / t_post:.1f}x"))
    return rows


def _row_text(r: tuple) -> str:
    head, rt, snr, k, med, p90, fb, lat, n = r
    return f"| {head} | {rt:.1f} | {snr:.0f} | {k} | {med:.1f} | {p90:.1f} | {fb:.1f} | {lat:.2f} | {n} |"


def _part(name: str) -> bool:
    return not PARTS or name in PARTS


def main() -> None:
    print(f"bvm binaural audition benchmark{' (quick)' if QUICK else ''}; times are median CPU time "
          f"of one thread (time.process_time); itd_cells={BENCH_CONFIG.itd_cells}, "
          f"ild_onset_db={BENCH_CONFIG.ild_onset_db}, pool tempering {TEMPERING}, mixture {MIXTURE_NAME}, "
          f"calibration blocks (anechoic, room) {CAL_BLOCKS}, mirror images {MIRROR}")
    if _part("speed"):
        rows = speed()
        print("\n| speed | ours | baseline (SciPy / direct NumPy) | ratio |\n|---|---|---|---|")
        for r in rows:
            print("| " + " | ".join(r) + " |", flush=True)
    if _part("accuracy"):
        _accuracy()
    if _part("elevation"):
        el_med, el_p90, az_med, n = elevation_accuracy()
        print(f"\nMIT KEMAR held-out directions (single-head calibrate(), 30 dB, n={n}): elevation error median "
              f"{el_med:.1f} deg, p90 {el_p90:.1f} deg; azimuth median {az_med:.1f} deg (|elev| < 60)")
    if _part("distance"):
        d_med, d_p90, d_base, n = distance_accuracy()
        print(f"sphere model distance in 1-2.5 m (30 dB, n={n}): |error| median {d_med:.2f} m, p90 {d_p90:.2f} m "
              f"(always guessing the geometric middle: {d_base:.2f} m)")
    if _part("own"):
        qu = load_sofa(data_path("hrtf", "qu_kemar_3m", "KEMAR_HRTFs_lfcorr.sofa"))
        fabian = blind_heads()["FABIAN"]
        for name, head in (("QU", qu), ("FABIAN", fabian)):
            med, p90, fb, n = own_head(head)
            print(f"\nown head ({name} calibrated on its 5-deg sites, tested 2 deg off, 30 dB anechoic, n={n}): "
                  f"median {med:.2f} deg, p90 {p90:.1f} deg, front-back {fb:.1f} %", flush=True)
        med, p90, fb, n = blind_head_in_pool(calibration_samples(), fabian)
        print(f"FABIAN added to the pool of all heads (tested 2 deg off its sites, 30 dB anechoic, n={n}): "
              f"median {med:.2f} deg, p90 {p90:.1f} deg, front-back {fb:.1f} %", flush=True)
    if _part("pauses"):
        print("\n| detector | pause blocks detected % | speech blocks detected % | pause / speech blocks |\n"
              "|---|---|---|---|")
        for label, p, q, n_p, n_t in pause_detection():
            print(f"| {label} | {p:.1f} | {q:.1f} | {n_p} / {n_t} |", flush=True)


def _accuracy() -> None:
    acc, stab, info = leave_one_head_out()
    print(f"\nleave one head out: cues simulated in {info['t_sim_s']:.0f} s, blocks per head {info['n_blocks']}; "
          f"tempering {TEMPERING} (w_itd, w_ild, w_fb) per test head { {k: tuple(round(w, 3) for w in v) for k, v in info['weights'].items()} }; "
          f"Woodworth radius fitted on the other heads { {k: round(v * 100, 2) for k, v in info['radius_m'].items()} } cm")
    print("\n| test head (not calibrated on) | RT60 s | SNR dB | method | median az err deg | p90 az err deg | "
          "front-back % | median lateral err deg | trials |\n|---|---|---|---|---|---|---|---|---|")
    for r in acc:
        print(_row_text(r))
    if "in_pool" in info:
        med, p90, fb, n = info["in_pool"]
        print(f"\nQU KEMAR as a calibrated head (pool of all heads, tested 2 deg off the sites, 30 dB anechoic, "
              f"n={n}): median {med:.2f} deg, p90 {p90:.1f} deg, front-back {fb:.1f} %")
    print("\n| test head | consecutive-block change, per block (deg) | tracked (deg) | median error per block | "
          "tracked | block pairs |\n|---|---|---|---|---|---|")
    for head, d_raw, d_trk, e_raw, e_trk, n in stab:
        print(f"| {head} | {d_raw:.1f} | {d_trk:.1f} | {e_raw:.1f} | {e_trk:.1f} | {n} |", flush=True)


if __name__ == "__main__":
    main()
