"""Calibration of the binaural sensor model: descriptive statistical learning (paper III-C).

Sources at known head-frame positions are rendered with real sounds (measured HRIRs
convolved with speech, or the rigid-sphere model), passed through the front end in blocks,
and the mean and standard deviation of the block ITD and of each band's ILD are learned per
direction (and distance). Measured sets hold one distance: the ILD at the other table
distances adds the rigid-sphere model's range dependence (Duda & Martens 1998)::

    mu_ILD,k(d, r) = mu_ILD,k(d, r_meas) + [ILD_k^sphere(d, r) - ILD_k^sphere(d, r_meas)]

with ``ILD_k^sphere = 10 log10(sum_f |H_R|^2 / sum_f |H_L|^2)`` over frequencies spanning the
band's ERB. Measured directions are rings of equal elevation; the table on the regular
azimuth grid interpolates each ring periodically in azimuth, then linearly in elevation.
"""

from __future__ import annotations

import json
import math
import warnings
from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.signal import fftconvolve

from bvm.audition.binaural import BinauralFrontEnd, resample_to
from bvm.audition.cochlea import hz_to_erb_rate, erb_rate_to_hz
from bvm.audition.config import AuditionConfig
from bvm.audition.model import BinauralSensorModel
from bvm.audition.synthesis import add_sensor_noise, render_binaural
from bvm.grid import GridSpec
from bvm.hrtf import HRIRSet, SphereHead

__all__ = ["CalibrationPlan", "calibrate", "calibrate_default", "sphere_ild_db", "active_span",
           "CALIBRATION_SOUNDS", "TEST_SOUNDS"]

#: Frequencies sampled across one ERB for the sphere model's band ILD.
_N_BAND_FREQS = 5
#: Fewest detected blocks for a band's ILD statistics; otherwise the band is broad there.
_MIN_SAMPLES = 2
#: Sound onset/offset: samples within this many dB of the peak envelope count as active.
_ACTIVE_DB = 40.0
#: Envelope smoothing for finding the active span, seconds.
_ENVELOPE_S = 0.02
#: Elevations closer than this are one measurement ring, radians.
_RING_TOL_RAD = 1e-6


@dataclass(frozen=True)
class CalibrationPlan:
    """How to calibrate.

    ``snr_db``: signal-to-noise ratios (white sensor noise) each sound is rendered at;
    ``block_s``: duration of one measurement block (match the block length used online);
    ``max_blocks_per_sound``: detected blocks taken from each sound and SNR;
    ``d_az_deg``: azimuth step of the table; ``d_el_deg``: elevation step of the table (a
    single measured ring gives a single table elevation); ``distances_m``: table distances
    (default: the paper grid's distance-cell centres); ``sphere_directions_deg``: azimuth step
    for sphere-only calibration; ``seed``: noise generator seed.
    """

    snr_db: tuple[float, ...] = (30.0, 10.0)
    block_s: float = 0.5
    max_blocks_per_sound: int = 4
    d_az_deg: float = 1.0
    d_el_deg: float = 10.0
    distances_m: tuple[float, ...] = tuple(float(r) for r in GridSpec().rho_centers)
    sphere_d_az_deg: float = 5.0
    seed: int = 0

    def __post_init__(self) -> None:
        if len(self.snr_db) == 0 or not all(np.isfinite(self.snr_db)):
            raise ValueError(f"snr_db must be a non-empty tuple of finite dB values, got {self.snr_db}")
        if not self.block_s > 0 or self.max_blocks_per_sound < 1:
            raise ValueError("block_s must be > 0 seconds and max_blocks_per_sound >= 1")
        for name in ("d_az_deg", "sphere_d_az_deg"):
            v = getattr(self, name)
            if not (v > 0 and abs(360.0 / v - round(360.0 / v)) < 1e-9):
                raise ValueError(f"{name} must divide 360 degrees, got {v}")
        if not self.d_el_deg > 0:
            raise ValueError(f"d_el_deg must be > 0, got {self.d_el_deg}")
        if len(self.distances_m) == 0 or any(r <= 0 for r in self.distances_m) or list(
                self.distances_m) != sorted(set(self.distances_m)):
            raise ValueError("distances_m must be strictly increasing positive metres")

    def to_dict(self) -> dict[str, object]:
        return asdict(self)


def sphere_ild_db(head: SphereHead, theta: NDArray[np.float64], phi: NDArray[np.float64], distance_m: float,
                  centres_hz: NDArray[np.float64]) -> NDArray[np.float64]:
    """Band ILDs ``(n_dirs, n_bands)`` dB (right re left) of the sphere model, each band one ERB wide."""
    e = hz_to_erb_rate(centres_hz)
    offs = np.linspace(-0.5, 0.5, _N_BAND_FREQS)
    freqs = erb_rate_to_hz(e[:, None] + offs[None, :]).ravel()
    d = np.stack([np.cos(phi) * np.sin(theta), -np.sin(phi), np.cos(phi) * np.cos(theta)], axis=-1)
    cos_inc = d @ head.ear_directions.T  # (n, 2)
    H = head.series(cos_inc.ravel(), distance_m, freqs).reshape(len(d), 2, len(centres_hz), _N_BAND_FREQS)
    p = (np.abs(H) ** 2).sum(axis=-1)
    return 10.0 * np.log10(p[:, 1] / p[:, 0])


def active_span(sig: NDArray[np.float64], fs_hz: float, max_s: float) -> NDArray[np.float64]:
    """The part of ``sig`` from its first active sample on, at most ``max_s`` seconds long (``inf``: all)."""
    n_env = max(1, int(round(_ENVELOPE_S * fs_hz)))
    env = np.convolve(sig * sig, np.ones(n_env) / n_env, mode="same")
    active = np.flatnonzero(env > env.max() * 10.0 ** (-_ACTIVE_DB / 10.0))
    start = int(active[0]) if active.size else 0
    stop = sig.size if math.isinf(max_s) else start + int(round(max_s * fs_hz))
    return sig[start: stop]


def _site_stats(fe: BinauralFrontEnd, binaural: NDArray[np.float64], plan: CalibrationPlan,
                rng: np.random.Generator) -> tuple[list[float], list[NDArray[np.float64]]]:
    """Block ITDs and band ILDs of one rendered sound at every SNR of the plan."""
    c = fe.config
    n_block = max(1, int(round(plan.block_s / c.hop_s)))
    itds, ilds = [], []
    for snr in plan.snr_db:
        fr = fe.frames(add_sensor_noise(binaural, snr, rng), c.fs_hz)
        taken = 0
        for start in range(0, fr.n_frames - n_block + 1, n_block):
            cues = fe.aggregate(fr, slice(start, start + n_block))
            if cues.detected:
                itds.append(cues.itd_s)
                ilds.append(cues.ild_db)
                taken += 1
                if taken == plan.max_blocks_per_sound:
                    break
    return itds, ilds


def _stats(values: NDArray[np.float64], floor: float, broad: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """nan-aware mean and sd over axis 0 with an sd floor; too few samples -> mean 0, sd ``broad``."""
    n = np.sum(np.isfinite(values), axis=0)
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN columns: handled below
        mu = np.nanmean(values, axis=0)
        sd = np.nanstd(values, axis=0, ddof=1)
    ok = n >= _MIN_SAMPLES
    return np.where(ok, mu, 0.0), np.where(ok, np.maximum(sd, floor), broad)


def _ring_table(az: NDArray[np.float64], el: NDArray[np.float64], values: NDArray[np.float64],
                az_grid: NDArray[np.float64], el_grid: NDArray[np.float64]) -> NDArray[np.float64]:
    """Interpolate site values ``(n_sites, ...)`` onto ``(n_el_grid, n_az_grid, ...)`` ring by ring."""
    rings = np.unique(np.round(el / _RING_TOL_RAD) * _RING_TOL_RAD)
    tail = values.shape[1:]
    flat = values.reshape(len(values), -1)
    per_ring = np.empty((rings.size, az_grid.size, flat.shape[1]))
    for r, e in enumerate(rings):
        sel = np.abs(el - e) < 2 * _RING_TOL_RAD
        a = np.mod(az[sel] + math.pi, 2 * math.pi)
        order = np.argsort(a)
        q = np.mod(az_grid + math.pi, 2 * math.pi)
        for col in range(flat.shape[1]):
            per_ring[r, :, col] = np.interp(q, a[order], flat[sel][order, col], period=2 * math.pi)
    if rings.size == 1:
        out = np.repeat(per_ring, el_grid.size, axis=0)
    else:
        out = np.empty((el_grid.size, az_grid.size, flat.shape[1]))
        for col in range(flat.shape[1]):
            for j in range(az_grid.size):
                out[:, j, col] = np.interp(el_grid, rings, per_ring[:, j, col])
    return out.reshape(el_grid.size, az_grid.size, *tail)


def _elevation_grid(el: NDArray[np.float64], d_el_deg: float) -> NDArray[np.float64]:
    lo, hi = float(el.min()), float(el.max())
    if hi - lo < _RING_TOL_RAD:
        return np.array([lo])
    n = max(1, int(round(math.degrees(hi - lo) / d_el_deg)))
    return np.linspace(lo, hi, n + 1)


def calibrate(source: HRIRSet | SphereHead, sounds: Sequence[tuple[NDArray[np.float64], float]], *,
              config: AuditionConfig | None = None, plan: CalibrationPlan | None = None,
              progress: bool = False) -> BinauralSensorModel:
    """Learn the cue normals from ``sounds`` (mono signal, rate in Hz) rendered by ``source``.

    ``source``: a measured :class:`HRIRSet` (every direction it holds, at its distance; other
    distances via the sphere model's ILD range dependence) or a :class:`SphereHead` (directions
    every ``plan.sphere_d_az_deg`` on the horizontal plane at every table distance).
    ``progress`` shows a tqdm bar.
    """
    config = AuditionConfig() if config is None else config
    plan = CalibrationPlan() if plan is None else plan
    if len(sounds) == 0:
        raise ValueError("calibrate needs at least one sound (mono signal, fs_hz)")
    fe = BinauralFrontEnd(config)
    fs = config.fs_hz
    # only what the plan uses: warm-up + the blocks, from the sound's onset
    span_s = config.warmup_s + 2 * config.max_itd_s + plan.block_s * plan.max_blocks_per_sound
    sigs = [active_span(resample_to(np.asarray(s, dtype=np.float64), float(f), fs), fs, span_s)
            for s, f in sounds]
    rng = np.random.default_rng(plan.seed)
    dists = np.asarray(plan.distances_m, dtype=np.float64)
    head = source if isinstance(source, SphereHead) else SphereHead()
    if isinstance(source, HRIRSet):
        if np.ptp(source.distance_m) > 1e-6:
            raise ValueError("calibrate needs a measured set with one distance")
        site_az, site_el = source.azimuth, source.elevation
        site_r = np.array([float(source.distance_m[0])])
        ir = resample_to(source.ir, source.fs_hz, fs) * (source.fs_hz / fs)  # same gain at the new rate
    elif isinstance(source, SphereHead):
        n = int(round(360.0 / plan.sphere_d_az_deg))
        site_az = -math.pi + np.arange(n) * (2 * math.pi / n)
        site_el = np.zeros(n)
        site_r = dists
        ir = None
    else:
        raise TypeError(f"source must be an HRIRSet or a SphereHead, got {type(source).__name__}")
    nb = config.n_bands
    itd_mu = np.empty((site_az.size, site_r.size)); itd_sd = np.empty_like(itd_mu)
    ild_mu = np.empty((site_az.size, site_r.size, nb)); ild_sd = np.empty_like(ild_mu)
    jobs = [(s, r) for s in range(site_az.size) for r in range(site_r.size)]
    it = jobs
    if progress:
        from tqdm import tqdm

        it = tqdm(jobs, desc="calibrating binaural model", unit="site")
    for s, r in it:
        itds: list[float] = []
        ilds: list[NDArray[np.float64]] = []
        for sig in sigs:
            if ir is not None:
                x = fftconvolve(sig[None, :], ir[s], axes=-1)[:, : sig.size]
            else:
                x = render_binaural(sig, fs, theta=site_az[s], phi=site_el[s], distance_m=site_r[r], hrirs=head)
            a, b = _site_stats(fe, x, plan, rng)
            itds += a
            ilds += b
        itd_mu[s, r], itd_sd[s, r] = _stats(np.asarray(itds, dtype=np.float64).reshape(-1),
                                            config.itd_sd_floor_s, config.max_itd_s)
        ild_arr = np.asarray(ilds, dtype=np.float64).reshape(-1, nb)
        ild_mu[s, r], ild_sd[s, r] = _stats(ild_arr, config.ild_sd_floor_db, config.ild_range_db)
    n_az = int(round(360.0 / plan.d_az_deg))
    az_grid = -math.pi + np.arange(n_az) * (2 * math.pi / n_az)
    el_grid = _elevation_grid(site_el, plan.d_el_deg)
    fc = fe.centre_frequencies_hz
    # ITD of direction only (the paper's P(tau | S O theta)): pooled over the site distances
    t_mu = _ring_table(site_az, site_el, itd_mu.mean(axis=1), az_grid, el_grid)
    t_sd = _ring_table(site_az, site_el, itd_sd.mean(axis=1), az_grid, el_grid)
    if isinstance(source, HRIRSet):
        base_mu = _ring_table(site_az, site_el, ild_mu[:, 0], az_grid, el_grid)  # (el, az, nb)
        base_sd = _ring_table(site_az, site_el, ild_sd[:, 0], az_grid, el_grid)
        th, ph = np.meshgrid(az_grid, el_grid)
        ref = sphere_ild_db(head, th.ravel(), ph.ravel(), float(site_r[0]), fc)
        l_mu = np.empty((el_grid.size, n_az, dists.size, nb))
        for k, r in enumerate(dists):
            delta = (sphere_ild_db(head, th.ravel(), ph.ravel(), float(r), fc) - ref).reshape(el_grid.size, n_az, nb)
            l_mu[:, :, k] = base_mu + delta
        l_sd = np.repeat(base_sd[:, :, None, :], dists.size, axis=2)
        name = source.name
    else:
        l_mu = _ring_table(site_az, site_el, ild_mu, az_grid, el_grid)
        l_sd = _ring_table(site_az, site_el, ild_sd, az_grid, el_grid)
        name = f"SphereHead(radius_m={head.radius_m})"
    provenance = json.dumps({"source": name, "n_sites": int(site_az.size), "n_sounds": len(sigs),
                             "plan": plan.to_dict()})
    return BinauralSensorModel(config=config, azimuth=az_grid, elevation=el_grid, distance_m=dists,
                               itd_mean_s=t_mu, itd_sd_s=t_sd, ild_mean_db=l_mu, ild_sd_db=l_sd,
                               centre_frequencies_hz=fc, provenance=provenance)


#: Speech used for calibration (the ``axb`` speaker's sentences are kept for testing).
CALIBRATION_SOUNDS = ("cmu_arctic_us_aew_a0001.wav", "cmu_arctic_us_aew_a0002.wav", "arctic_a0010.wav")
#: Held-out test speech (another speaker).
TEST_SOUNDS = ("cmu_arctic_us_axb_a0004.wav", "cmu_arctic_us_axb_a0005.wav", "cmu_arctic_us_axb_a0006.wav")
#: Shipped HRIR sets by name: (loader name, folder, file).
HRIR_SETS = {"mit": ("mit_kemar", "mit_kemar_normal_pinna.npz"), "qu": ("qu_kemar_3m", "KEMAR_HRTFs_lfcorr.sofa")}
#: Quick calibration keeps every n-th measured direction.
_QUICK_STRIDE = 10


def calibrate_default(*, source: str = "mit", quick: bool = False, config: AuditionConfig | None = None,
                      plan: CalibrationPlan | None = None, progress: bool = False) -> BinauralSensorModel:
    """Calibrate from the shipped data: ``source`` in ``{"mit", "qu", "sphere"}``.

    ``"mit"``: MIT KEMAR (1.4 m, elevations -40..90 deg); ``"qu"``: TU Berlin KEMAR (3 m,
    horizontal plane); ``"sphere"``: the rigid-sphere model. Sounds: :data:`CALIBRATION_SOUNDS`.
    ``quick``: every 10th direction, one sentence, one SNR, two blocks (for tests and demos).
    """
    from bvm.audition.synthesis import load_sound
    from bvm.datasets import data_path
    from bvm.hrtf import load_mit_kemar, load_sofa

    if source not in ("mit", "qu", "sphere"):
        raise ValueError(f"source must be 'mit', 'qu' or 'sphere', got {source!r}")
    names = CALIBRATION_SOUNDS[:1] if quick else CALIBRATION_SOUNDS
    sounds = [load_sound(data_path("sounds", n)) for n in names]
    if plan is None:
        plan = CalibrationPlan(snr_db=(20.0,), max_blocks_per_sound=2, sphere_d_az_deg=30.0) if quick \
            else CalibrationPlan()
    src: HRIRSet | SphereHead
    if source == "sphere":
        src = SphereHead()
    else:
        folder, fname = HRIR_SETS[source]
        path = data_path("hrtf", folder, fname)
        src = load_mit_kemar(path) if source == "mit" else load_sofa(path)
        if quick:
            keep = np.zeros(src.n_dirs, bool)
            keep[::_QUICK_STRIDE] = True
            if source == "qu":
                keep = np.rint(np.degrees(src.azimuth)).astype(int) % _QUICK_STRIDE == 0
            src = src.subset(keep)
    return calibrate(src, sounds, config=config, plan=plan, progress=progress)
