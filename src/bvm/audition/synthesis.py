"""Binaural synthesis: a mono sound rendered at a head-frame position by HRIR convolution.

HRIRs come from a measured :class:`bvm.hrtf.HRIRSet` (nearest or interpolated direction,
resampled to the signal's rate when the rates differ) or from the rigid-sphere model
:class:`bvm.hrtf.SphereHead` (any direction and distance). Optional sensor noise (white,
independent per ear) at a given signal-to-noise ratio, and a competing second source with
:func:`render_mixture`.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.io import wavfile
from scipy.signal import fftconvolve

from bvm.audition.binaural import resample_to
from bvm.hrtf import HRIRSet, SphereHead

__all__ = ["load_binaural", "load_sound", "render_binaural", "render_mixture", "add_sensor_noise", "BinauralSource",
           "SPHERE_TAPS_S"]

#: Length of sphere-model impulse responses, seconds (the response lasts under 2 ms).
SPHERE_TAPS_S = 0.008
#: Distances closer than this to the measured one are rendered without a level change, metres.
_DISTANCE_TOL_M = 1e-6


def _pcm_to_float(data: NDArray) -> NDArray[np.float64]:
    """WAV samples as float64; integer PCM scaled to [-1, 1)."""
    x = np.asarray(data)
    if np.issubdtype(x.dtype, np.integer):
        return x.astype(np.float64) / float(np.iinfo(x.dtype).max + 1)
    return x.astype(np.float64)


def load_sound(path: str | Path) -> tuple[NDArray[np.float64], float]:
    """Read a WAV file as a float64 mono signal in [-1, 1] and its rate in Hz (channels averaged)."""
    fs, data = wavfile.read(str(path))
    x = _pcm_to_float(data)
    if x.ndim == 2:
        x = x.mean(axis=1)
    return x, float(fs)


def load_binaural(path: str | Path) -> tuple[NDArray[np.float64], float]:
    """Read a two-channel WAV recording as float64 ears ``(2, n)`` (left, right) in [-1, 1] and its rate
    in Hz; a file that is not a WAV, is truncated, holds another channel count, no samples or non-finite
    samples is refused with the reason."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"binaural recording not found: {path}")
    try:
        fs, data = wavfile.read(str(path))
    except (ValueError, EOFError, OSError, struct.error) as exc:  # not a WAV, truncated, damaged
        raise ValueError(f"{path} is not a readable WAV file ({exc})") from exc
    x = np.asarray(data)
    if x.ndim != 2 or x.shape[1] != 2:
        raise ValueError(f"{path}: a binaural recording needs 2 channels (left, right), got "
                         f"{1 if x.ndim == 1 else x.shape[1]}")
    if x.shape[0] == 0:
        raise ValueError(f"{path} holds no samples")
    x = np.ascontiguousarray(_pcm_to_float(x).T)
    if not np.all(np.isfinite(x)):
        raise ValueError(f"{path} contains NaN or infinite samples")
    return x, float(fs)


def _check_mono(signal: ArrayLike) -> NDArray[np.float64]:
    x = np.asarray(signal, dtype=np.float64)
    if x.ndim != 1 or x.size == 0:
        raise ValueError(f"signal must be a non-empty mono array (n,), got shape {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError("signal contains NaN or infinite samples")
    return x


def _hrir_for(hrirs: HRIRSet | SphereHead, theta: float, phi: float, distance_m: float,
              fs_hz: float, interpolate: bool) -> NDArray[np.float64]:
    if isinstance(hrirs, SphereHead):
        n_taps = int(np.ceil(SPHERE_TAPS_S * fs_hz))
        return hrirs.hrir(theta, phi, distance_m, fs_hz=fs_hz, n_taps=n_taps)
    if not isinstance(hrirs, HRIRSet):
        raise TypeError(f"hrirs must be an HRIRSet or a SphereHead, got {type(hrirs).__name__}")
    i = hrirs.nearest_index(theta, phi)
    ir = hrirs.interpolate(theta, phi) if interpolate else hrirs.ir[i]
    if hrirs.fs_hz != fs_hz:
        # resampling changes the number of taps: rescale so the filter's gain stays the same
        ir = resample_to(ir, hrirs.fs_hz, fs_hz) * (hrirs.fs_hz / fs_hz)
    measured = float(hrirs.distance_m[i])
    if abs(distance_m - measured) > _DISTANCE_TOL_M:
        ir = ir * (measured / distance_m)  # spherical spreading only: a measured set has one distance
    return ir


def add_sensor_noise(x: NDArray[np.float64], snr_db: float, rng: np.random.Generator) -> NDArray[np.float64]:
    """``x (2, n)`` plus white Gaussian noise, independent per ear, at ``snr_db`` below its mean power."""
    if not np.isfinite(snr_db):
        raise ValueError(f"snr_db must be finite, got {snr_db}")
    power = float(np.mean(x * x))
    if power <= 0:
        raise ValueError("cannot set a signal-to-noise ratio on an all-zero signal")
    sd = np.sqrt(power / 10.0 ** (snr_db / 10.0))
    return x + sd * rng.standard_normal(x.shape)


def render_binaural(signal: ArrayLike, fs_hz: float, *, theta: float, phi: float, distance_m: float,
                    hrirs: HRIRSet | SphereHead, interpolate: bool = False, noise_db: float | None = None,
                    rng: np.random.Generator | None = None) -> NDArray[np.float64]:
    """Render mono ``signal`` (sampled at ``fs_hz``) from head-frame ``(theta, phi)`` rad at ``distance_m``.

    Returns ``(2, n)`` (row 0 = left ear), the causal convolution cut to the input length.
    ``hrirs``: a measured set (nearest direction, or a 3-direction blend with
    ``interpolate=True``; it holds one distance, so another ``distance_m`` only scales the
    level by 1/r — use the sphere for near-field cues) or a :class:`SphereHead`.
    ``noise_db``: if given, the signal-to-noise ratio in dB of added white sensor noise
    (independent per ear; ``rng`` draws it, default a fresh generator).

    >>> x = render_binaural(np.r_[1.0, np.zeros(99)], 16000.0, theta=1.0, phi=0.0,
    ...                     distance_m=1.5, hrirs=SphereHead())
    >>> x.shape
    (2, 100)
    """
    x = _check_mono(signal)
    if not (np.isfinite(fs_hz) and fs_hz > 0):
        raise ValueError(f"fs_hz must be a positive sampling rate, got {fs_hz}")
    if not (np.isfinite(distance_m) and distance_m > 0):
        raise ValueError(f"distance_m must be > 0 metres, got {distance_m}")
    ir = _hrir_for(hrirs, float(theta), float(phi), float(distance_m), float(fs_hz), interpolate)
    out = fftconvolve(x[None, :], ir, axes=-1)[:, : x.size]
    if noise_db is not None:
        out = add_sensor_noise(out, float(noise_db), np.random.default_rng() if rng is None else rng)
    return out


@dataclass(frozen=True)
class BinauralSource:
    """One source of a mixture: mono ``signal``, head-frame ``theta``/``phi`` (rad), ``distance_m``,
    and a level change ``gain_db``."""

    signal: NDArray[np.float64]
    theta: float
    phi: float
    distance_m: float
    gain_db: float = 0.0


def render_mixture(sources: Sequence[BinauralSource], fs_hz: float, *, hrirs: HRIRSet | SphereHead,
                   interpolate: bool = False, noise_db: float | None = None,
                   rng: np.random.Generator | None = None) -> NDArray[np.float64]:
    """Sum of several rendered sources (e.g. a target and a competing talker), ``(2, n_max)``.

    Shorter sources are zero-padded at the end; noise (``noise_db`` SNR re the mixture) is added last.
    """
    if len(sources) == 0:
        raise ValueError("render_mixture needs at least one source")
    parts = [10.0 ** (s.gain_db / 20.0) * render_binaural(s.signal, fs_hz, theta=s.theta, phi=s.phi,
                                                          distance_m=s.distance_m, hrirs=hrirs,
                                                          interpolate=interpolate) for s in sources]
    out = np.zeros((2, max(p.shape[1] for p in parts)))
    for p in parts:
        out[:, : p.shape[1]] += p
    if noise_db is not None:
        out = add_sensor_noise(out, float(noise_db), np.random.default_rng() if rng is None else rng)
    return out
