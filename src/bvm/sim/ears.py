"""The simulated ears: sound sources rendered binaurally, block by block, for the moving head.

Each source plays a timeline of real recordings (``data/sounds/``: CMU ARCTIC speech,
recorded noises), resampled from their rate to the ears' rate with
``scipy.signal.resample_poly`` and scaled so that its RMS pressure at 1 m is
``level_db_spl`` (dB re 20 uPa; RMS over the whole recording). Blocks are rendered in
chunks of at most ``CHUNK_S``; for each chunk the source's head-frame direction and distance
(at the chunk's middle) select the head-related impulse responses, obtained through
``bvm.audition.render_binaural`` (a measured ``bvm.hrtf.HRIRSet`` with 1/r spreading, or the
``bvm.hrtf.SphereHead`` model), and the chunk is convolved with them. Convolution tails carry
over to the next chunk (overlap-add), so consecutive blocks join without seams. The
microphones add white self-noise at ``mic_noise_db_spl``. Signals are in pascals, row 0 the
left ear.

Level calibration: measured sets have an arbitrary gain, so every HRIR is scaled by one
constant that makes a frontal source at 1 m arrive with its free-field energy (mean over the
two ears of ``sum(h^2)`` equal to 1); the sphere model is already referenced to free field.
Propagation delay and Doppler shift are not modelled. In a reverberant room
(``rt60_s > 0``) the room's reflections and diffuse tail follow the direct path
(:mod:`bvm.sim.reverberation`).
"""

from __future__ import annotations

import math
import warnings
from abc import ABC, abstractmethod
from collections.abc import Callable
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray
from scipy import fft as sp_fft
from scipy import signal
from scipy.io import wavfile

from bvm.datasets import data_path
from bvm.geometry import angles_to_direction, direction_to_angles
from bvm.sim.config import REF_DISTANCE_M, EarConfig
from bvm.sim.reverberation import RoomReverberation
from bvm.sim.scenario import SourceSpec
from bvm.sim.scene import Room

__all__ = ["SourceTimeline", "EarRenderer", "MeasuredHrirs", "SphereHrirs", "load_hrirs", "P_REF_PA", "CHUNK_S"]

#: Reference sound pressure of dB SPL, pascals.
P_REF_PA = 20e-6
#: Longest chunk rendered with one head pose, seconds (the pose is updated at 50 Hz).
CHUNK_S = 0.02
#: Most HRIRs kept in a measured set's cache before it is cleared.
_CACHE_MAX = 4096
#: Distance step of the sphere model's tables, metres.
_SPHERE_DIST_STEP_M = 0.05
#: Placeholder measurement distance of the FABIAN set (SSR's format stores none), metres.
FABIAN_DISTANCE_M = 2.0
#: Seconds of rendered audio kept for ``EarRenderer.block`` windows reaching into the past.
HISTORY_S = 2.0


@lru_cache(maxsize=4)
def load_hrirs(kind: str, sphere_radius_m: float):  # noqa: ANN201 - HRIRSet | SphereHead
    """The HRIRs of ``EarConfig.hrtf`` (cached): the shipped KEMAR sets or the sphere model."""
    from bvm.hrtf import SphereHead, load_mit_kemar, load_sofa, load_ssr_wav

    if kind == "qu_kemar_3m":
        return load_sofa(data_path("hrtf", "qu_kemar_3m", "KEMAR_HRTFs_lfcorr.sofa"))
    if kind == "mit_kemar":
        return load_mit_kemar(data_path("hrtf", "mit_kemar", "mit_kemar_normal_pinna.npz"))
    if kind == "sphere":
        return SphereHead(radius_m=sphere_radius_m)
    if kind == "fabian":  # the format stores no distance: only directions are used (1/r from the placeholder)
        return load_ssr_wav(data_path("hrtf", "fabian", "hrirs_fabian_min_phase_eq.wav"), distance_m=FABIAN_DISTANCE_M)
    raise ValueError(f"unknown hrtf {kind!r}")


@lru_cache(maxsize=16)
def _load_resampled(name: str, fs_hz: int) -> NDArray[np.float64]:
    from bvm.audition.synthesis import load_sound

    with warnings.catch_warnings():  # the ARCTIC files carry a LIST chunk that scipy skips, harmlessly
        warnings.filterwarnings("ignore", category=wavfile.WavFileWarning)
        x, fs_in = load_sound(data_path("sounds", name))
    if int(fs_in) != fs_hz:
        g = math.gcd(int(fs_in), fs_hz)
        x = signal.resample_poly(x, fs_hz // g, int(fs_in) // g)
    rms = float(np.sqrt(np.mean(x * x)))
    if rms <= 0:
        raise ValueError(f"sound file {name} is silent")
    x = x / rms
    x.setflags(write=False)
    return x


class SourceTimeline:
    """The mono pressure signal (Pa at 1 m) of one source, as a function of the sample index.

    The files (each normalised to unit RMS) follow one another with ``gap_s`` of silence,
    starting at ``start_s``, repeating when ``loop``, silent from ``stop_s`` on.
    """

    def __init__(self, spec: SourceSpec, fs_hz: int) -> None:
        self.spec, self.fs_hz = spec, fs_hz
        gap = np.zeros(int(round(spec.gap_s * fs_hz)))
        parts: list[NDArray[np.float64]] = []
        for f in spec.files:
            parts += [_load_resampled(f, fs_hz), gap]
        if not spec.loop:
            parts = parts[:-1]
        gain = P_REF_PA * 10.0 ** (spec.level_db_spl / 20.0)
        self.cycle = gain * np.concatenate(parts)
        self.start = int(round(spec.start_s * fs_hz))
        self.stop = None if spec.stop_s is None else int(round(spec.stop_s * fs_hz))

    def samples(self, i0: int, n: int) -> NDArray[np.float64]:
        """Samples ``i0 .. i0 + n - 1`` (sample 0 at t = 0)."""
        idx = np.arange(i0, i0 + n) - self.start
        on = idx >= 0
        if self.stop is not None:
            on &= idx < self.stop - self.start
        if not self.spec.loop:
            on &= idx < len(self.cycle)
        out = np.zeros(n)
        out[on] = self.cycle[idx[on] % len(self.cycle)]
        return out

    def active(self, t: float) -> bool:
        """Whether the source is playing a file (not in a gap) at time ``t``."""
        i = int(round(t * self.fs_hz))
        return bool(self.samples(i, 1)[0] != 0.0)


class _SpectrumCache(ABC):
    """Cached HRIR spectra ``rfft(hrir, n_fft)`` per quantised source position (see the subclasses' ``_key``)."""

    n_taps: int

    def __init__(self) -> None:
        self._spectra: dict[tuple, NDArray[np.complex128]] = {}

    @abstractmethod
    def key(self, theta: float, phi: float, distance_m: float) -> tuple:
        """Hashable identity of the HRIR used for this source position."""

    @abstractmethod
    def hrir(self, theta: float, phi: float, distance_m: float) -> NDArray[np.float64]:
        """``(2, n_taps)`` impulse responses for a head-frame source (rad, rad, m)."""

    def keys(self, theta: NDArray[np.float64], phi: NDArray[np.float64], distance_m: float) -> list[tuple]:
        """:meth:`key` of many directions ``(n,)`` (rad) at one distance (m)."""
        return [self.key(float(a), float(b), distance_m) for a, b in zip(theta, phi)]

    def spectrum(self, theta: float, phi: float, distance_m: float, n_fft: int) -> NDArray[np.complex128]:
        """``(2, n_fft // 2 + 1)`` spectrum of ``hrir(theta, phi, distance_m)`` zero-padded to ``n_fft``."""
        key = (self.key(theta, phi, distance_m), n_fft)
        cache = self._spectra
        if key not in cache:
            if len(cache) > _CACHE_MAX:
                cache.clear()
            cache[key] = sp_fft.rfft(self.hrir(theta, phi, distance_m), n_fft, axis=-1)
        return cache[key]


class MeasuredHrirs(_SpectrumCache):
    """HRIRs of a measured set for the simulator: nearest measured direction, 1/r spreading.

    Obtained once per (measured direction, distance to the centimetre) through
    ``bvm.audition.render_binaural`` of a unit impulse, and cached. One gain makes a frontal
    source at 1 m arrive with its free-field energy (the sets' absolute gain is arbitrary).
    """

    def __init__(self, hrirs, fs_hz: int) -> None:  # noqa: ANN001 - bvm.hrtf.HRIRSet
        super().__init__()
        self._set, self.fs_hz = hrirs, fs_hz
        self.n_taps = int(math.ceil(hrirs.n_taps * fs_hz / hrirs.fs_hz))
        self._impulse = np.zeros(self.n_taps)
        self._impulse[0] = 1.0
        self._cache: dict[tuple[int, int], NDArray[np.float64]] = {}
        self.gain = 1.0
        h = self.hrir(0.0, 0.0, REF_DISTANCE_M)
        self.gain = 1.0 / math.sqrt(float(np.mean(np.sum(h * h, axis=1))))
        self._cache.clear()

    def key(self, theta: float, phi: float, distance_m: float) -> tuple:
        return (self._set.nearest_index(theta, phi), int(round(distance_m * 100.0)))

    def keys(self, theta: NDArray[np.float64], phi: NDArray[np.float64], distance_m: float) -> list[tuple]:
        nearest = self._set.nearest_indices(np.atleast_2d(angles_to_direction(theta, phi)))
        cm = int(round(distance_m * 100.0))
        return [(int(i), cm) for i in nearest]

    def hrir(self, theta: float, phi: float, distance_m: float) -> NDArray[np.float64]:
        """``(2, n_taps)`` calibrated impulse responses for a head-frame source (rad, rad, m)."""
        from bvm.audition import render_binaural

        key = self.key(theta, phi, distance_m)
        i = key[0]
        if key not in self._cache:
            if len(self._cache) > _CACHE_MAX:
                self._cache.clear()
            th, ph = float(self._set.azimuth[i]), float(self._set.elevation[i])
            self._cache[key] = self.gain * render_binaural(self._impulse, float(self.fs_hz), theta=th, phi=ph,
                                                            distance_m=key[1] / 100.0, hrirs=self._set)
        return self._cache[key]


@lru_cache(maxsize=64)
def _sphere_table(head, fs_hz: int, n_taps: int, key: int) -> NDArray[np.complex128]:  # noqa: ANN001
    """Sphere transfer functions ``(181, n_freqs)`` for incidence 0..180 deg at distance ``key`` steps.

    Distances closer than 1.5 head radii are evaluated at 1.5 radii (the series converges slowly there).
    """
    freqs = np.fft.rfftfreq(n_taps, 1.0 / fs_hz)
    r = max(key * _SPHERE_DIST_STEP_M, 1.5 * head.radius_m)
    H = head.series(np.cos(np.radians(np.arange(181.0))), r, freqs) * (head.ref_distance_m / r)
    H = H * np.exp(-2j * math.pi * freqs * head.onset_delay_s)
    if n_taps % 2 == 0:
        H[:, -1] = H[:, -1].real  # the Nyquist bin of a real signal is real
    H.setflags(write=False)
    return H


class SphereHrirs(_SpectrumCache):
    """HRIRs of the rigid-sphere model for the simulator, tabulated per distance.

    ``SphereHead.hrir`` sums the Duda & Martens series afresh for every call (seconds each at
    44.1 kHz). The sphere's response depends on the source only through each ear's incidence
    angle and the distance, so the series is evaluated once per distance (to ``_SPHERE_DIST_STEP_M``)
    on a 1-degree grid of incidence angles (``SphereHead.series``), and an HRIR is the inverse FFT
    of the two ears' rows, with the spreading gain and onset delay applied exactly as
    ``SphereHead.hrir`` does (tested to agree).
    """

    def __init__(self, head, fs_hz: int) -> None:  # noqa: ANN001 - bvm.hrtf.SphereHead
        from bvm.audition.synthesis import SPHERE_TAPS_S

        super().__init__()
        self._head, self.fs_hz = head, fs_hz
        self.n_taps = int(math.ceil(SPHERE_TAPS_S * fs_hz))

    def _table(self, distance_m: float) -> NDArray[np.complex128]:
        key = max(1, int(round(distance_m / _SPHERE_DIST_STEP_M)))
        return _sphere_table(self._head, self.fs_hz, self.n_taps, key)

    def _incidence_deg(self, theta: float, phi: float) -> NDArray[np.intp]:
        cos_inc = self._head.ear_directions @ angles_to_direction(theta, phi)
        return np.rint(np.degrees(np.arccos(np.clip(cos_inc, -1.0, 1.0)))).astype(int)

    def key(self, theta: float, phi: float, distance_m: float) -> tuple:
        i_l, i_r = self._incidence_deg(theta, phi)
        return (int(i_l), int(i_r), max(1, int(round(distance_m / _SPHERE_DIST_STEP_M))))

    def hrir(self, theta: float, phi: float, distance_m: float) -> NDArray[np.float64]:
        """``(2, n_taps)`` impulse responses (left, right) for a head-frame source (rad, rad, m)."""
        idx = self._incidence_deg(theta, phi)
        return np.fft.irfft(self._table(distance_m)[idx], n=self.n_taps, axis=-1)


class EarRenderer:
    """Streams the two ear signals for sources moving relative to the head.

    ``positions(t)`` gives, for time ``t``, the head-frame positions ``(n_sources, 3)`` (m) of the
    sources, in the order of ``sources``. A reverberant room (``config.rt60_s > 0``) needs the
    scene's ``room`` and ``head_rotation(t)``, the head's rotation ``R_WH`` in the room frame
    (whose origin is the head's centre): the room's part of each response
    (:class:`bvm.sim.reverberation.RoomReverberation`) is added to the direct path.
    """

    def __init__(self, config: EarConfig, sources: tuple[SourceSpec, ...],
                 positions: Callable[[float], NDArray[np.float64]], *, rng: np.random.Generator,
                 room: Room | None = None, head_rotation: Callable[[float], NDArray[np.float64]] | None = None
                 ) -> None:
        from bvm.hrtf import SphereHead

        self.config, self.fs_hz = config, config.fs_hz
        self.sources = tuple(SourceTimeline(s, config.fs_hz) for s in sources)
        self._positions = positions
        self._rng = rng
        hrirs = load_hrirs(config.hrtf, config.sphere_radius_m)
        self.hrirs = (SphereHrirs(hrirs, self.fs_hz) if isinstance(hrirs, SphereHead)
                      else MeasuredHrirs(hrirs, self.fs_hz))
        self.reverberation: RoomReverberation | None = None
        n_response = self.hrirs.n_taps
        if config.rt60_s > 0:
            if room is None or head_rotation is None:
                raise ValueError(f"EarConfig.rt60_s = {config.rt60_s} s (a reverberant room) needs the scene's room "
                                 "and the head's rotation: pass room= and head_rotation=")
            # its own stream, spawned, so the microphones' noise draws stay those of the anechoic run
            self.reverberation = RoomReverberation(self.hrirs, room, rt60_s=config.rt60_s, fs_hz=self.fs_hz,
                                                   rng=rng.spawn(1)[0])
            n_response = self.reverberation.n_samples
        self._head_rotation = head_rotation
        self._tails = [np.zeros((2, n_response - 1)) for _ in self.sources]
        self._cursor = 0  # next sample to render
        self._history = np.zeros((2, 0))
        self._noise_pa = P_REF_PA * 10.0 ** (config.mic_noise_db_spl / 20.0)

    @property
    def rendered_s(self) -> float:
        return self._cursor / self.fs_hz

    def render_until(self, t_end: float) -> None:
        """Render all samples up to time ``t_end`` (s) into the history."""
        n_end = int(round(t_end * self.fs_hz))
        chunk = max(1, int(round(CHUNK_S * self.fs_hz)))
        pieces = []
        while self._cursor < n_end:
            n = min(chunk, n_end - self._cursor)
            pieces.append(self._render_chunk(self._cursor, n))
            self._cursor += n
        if pieces:
            keep = int(round(HISTORY_S * self.fs_hz))
            self._history = np.concatenate([self._history] + pieces, axis=1)[:, -keep:]

    def _render_chunk(self, i0: int, n: int) -> NDArray[np.float64]:
        out = self._noise_pa * self._rng.standard_normal((2, n))
        t_mid = (i0 + 0.5 * n) / self.fs_hz
        pos = self._positions(t_mid)
        for k, src in enumerate(self.sources):
            x = src.samples(i0, n)
            tail = self._tails[k]
            if not x.any() and not tail.any():
                continue
            y = np.zeros((2, n + tail.shape[1]))
            if x.any():
                # linear convolution through the FFT with the cached HRIR spectrum
                n_fft = sp_fft.next_fast_len(n + tail.shape[1], real=True)
                theta, phi = direction_to_angles(pos[k])
                H = self.hrirs.spectrum(float(theta), float(phi), float(np.linalg.norm(pos[k])), n_fft)
                if self.reverberation is not None:
                    R_WH = self._head_rotation(t_mid)
                    H = H + self.reverberation.spectrum(k, R_WH @ pos[k], R_WH, n_fft)
                y += sp_fft.irfft(sp_fft.rfft(x, n_fft)[None, :] * H, n_fft, axis=-1)[:, : y.shape[1]]
            # overlap-add: the previous chunks' convolution tail (taps - 1 samples) continues here
            y[:, : tail.shape[1]] += tail
            out += y[:, :n]
            self._tails[k] = y[:, n:]
        return out

    def block(self, t_end: float, duration_s: float) -> NDArray[np.float64]:
        """The ``(2, n)`` ear signals (Pa) of the last ``duration_s`` seconds before ``t_end``."""
        n = int(round(duration_s * self.fs_hz))
        if n < 1:
            raise ValueError(f"duration_s must cover at least one sample at {self.fs_hz} Hz, got {duration_s}")
        if n > int(round(HISTORY_S * self.fs_hz)):
            raise ValueError(f"duration_s must be <= {HISTORY_S} s (the kept history), got {duration_s}")
        self.render_until(t_end)
        end = int(round(t_end * self.fs_hz))
        have = self._history.shape[1]
        stop = have - (self._cursor - end)
        if stop - n < 0:  # before t = 0: silence
            return np.concatenate([np.zeros((2, n - stop)), self._history[:, :stop]], axis=1)
        return self._history[:, stop - n: stop].copy()
