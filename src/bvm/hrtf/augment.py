"""HRIR augmentation: the head-to-head variability a calibration should learn from.

- :func:`scale_head` stretches every impulse response in time by ``factor``: a head
  ``factor`` times larger (all lengths scaled) has its interaural time differences scaled by
  ``factor`` and its spectral features (pinna notches, head shadow) moved down in frequency
  by ``1 / factor`` (acoustic similarity: ``H'(f) = H(f * factor)``). The gain is rescaled by
  ``1 / factor`` so the magnitude response keeps its level.
- :func:`perturb_spectrum` multiplies each ear's response by a smooth random gain in dB
  over log frequency (zero phase): microphone and ear-canal differences, pinna detail. It is
  drawn once per ear (the same for every direction: a level bias between the ears that
  varies with frequency) plus, optionally, a smaller part drawn per direction.
- :func:`resample_set` and :func:`sphere_set` put measured sets and the rigid-sphere model on
  a common rate, so that every head of a calibration pool is an :class:`HRIRSet`.
"""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import interpolate, signal

from bvm.hrtf.sets import HRIRSet
from bvm.hrtf.sphere import SphereHead

__all__ = ["scale_head", "perturb_spectrum", "resample_set", "sphere_set"]

#: Largest denominator of the rational resampling ratios.
_MAX_DEN = 1000
#: Gain knots of :func:`perturb_spectrum` are this many octaves apart.
_KNOT_OCTAVES = 0.5
#: Lowest knot frequency of :func:`perturb_spectrum`, Hz (the gain is flat below it).
_KNOT_F_MIN_HZ = 100.0


def _ratio(x: float) -> Fraction:
    return Fraction(float(x)).limit_denominator(_MAX_DEN)


def resample_set(hrirs: HRIRSet, fs_hz: float) -> HRIRSet:
    """``hrirs`` at ``fs_hz`` (``scipy.signal.resample_poly``), with the same filter gain.

    >>> s = sphere_set(SphereHead(), azimuth_deg=[0.0, 90.0], fs_hz=32000.0)
    >>> r = resample_set(s, 16000.0)
    >>> r.fs_hz, r.n_taps
    (16000.0, 64)
    """
    if not (np.isfinite(fs_hz) and fs_hz > 0):
        raise ValueError(f"fs_hz must be a positive rate in Hz, got {fs_hz}")
    if fs_hz == hrirs.fs_hz:
        return hrirs
    q = _ratio(fs_hz / hrirs.fs_hz)
    if abs(float(q) - fs_hz / hrirs.fs_hz) > 1e-9 * fs_hz / hrirs.fs_hz:
        raise ValueError(f"cannot resample {hrirs.fs_hz} Hz to {fs_hz} Hz with a small rational ratio")
    ir = signal.resample_poly(hrirs.ir, q.numerator, q.denominator, axis=-1) * (hrirs.fs_hz / fs_hz)
    return HRIRSet(ir, hrirs.azimuth, hrirs.elevation, hrirs.distance_m, float(fs_hz), hrirs.name)


def scale_head(hrirs: HRIRSet, factor: float) -> HRIRSet:
    """The set of a head ``factor`` times the size (time axis stretched by ``factor``, see module doc).

    ``factor`` in [0.5, 2]. The number of taps grows with the stretch (nothing is cut).

    >>> s = sphere_set(SphereHead(), azimuth_deg=[90.0], fs_hz=16000.0)
    >>> scale_head(s, 1.1).n_taps
    141
    """
    if not (0.5 <= factor <= 2.0):
        raise ValueError(f"factor must be in [0.5, 2] (relative head size), got {factor}")
    if factor == 1.0:
        return hrirs
    q = _ratio(factor)
    ir = signal.resample_poly(hrirs.ir, q.numerator, q.denominator, axis=-1) / float(q)
    name = f"{hrirs.name} x{float(q):.3f}"
    return HRIRSet(ir, hrirs.azimuth, hrirs.elevation, hrirs.distance_m, hrirs.fs_hz, name)


def _smooth_gain_db(rng: np.random.Generator, sd_db: float, freqs_hz: NDArray[np.float64], fs_hz: float,
                    size: tuple[int, ...]) -> NDArray[np.float64]:
    """Random gains ``size + (n_freqs,)`` dB: normal knots every half octave, cubic in log frequency."""
    n_knots = max(2, int(math.ceil(math.log2(fs_hz / 2 / _KNOT_F_MIN_HZ) / _KNOT_OCTAVES)) + 1)
    knots = np.log2(_KNOT_F_MIN_HZ) + _KNOT_OCTAVES * np.arange(n_knots)
    g = sd_db * rng.standard_normal(size + (n_knots,))
    lf = np.log2(np.maximum(freqs_hz, _KNOT_F_MIN_HZ))
    return interpolate.CubicSpline(knots, g, axis=-1, bc_type="natural")(np.clip(lf, knots[0], knots[-1]))


def perturb_spectrum(hrirs: HRIRSet, rng: np.random.Generator, *, sd_db: float,
                     per_direction_sd_db: float = 0.0) -> HRIRSet:
    """Each ear's responses times a smooth random zero-phase gain (dB normal with sd ``sd_db`` per knot).

    The ear gain is drawn once per ear; ``per_direction_sd_db`` adds an independent gain per
    direction and ear. Knots every half octave from 100 Hz to Nyquist, cubic in log frequency.

    >>> s = sphere_set(SphereHead(), azimuth_deg=[0.0], fs_hz=16000.0)
    >>> p = perturb_spectrum(s, np.random.default_rng(0), sd_db=0.0)
    >>> bool(np.allclose(p.ir, s.ir))
    True
    """
    if not (sd_db >= 0 and per_direction_sd_db >= 0):
        raise ValueError("sd_db and per_direction_sd_db must be >= 0 dB")
    n = hrirs.n_taps
    freqs = np.fft.rfftfreq(n, 1.0 / hrirs.fs_hz)
    gain_db = _smooth_gain_db(rng, sd_db, freqs, hrirs.fs_hz, (1, 2))
    if per_direction_sd_db > 0:
        gain_db = gain_db + _smooth_gain_db(rng, per_direction_sd_db, freqs, hrirs.fs_hz, (hrirs.n_dirs, 2))
    H = np.fft.rfft(hrirs.ir, axis=-1) * 10.0 ** (gain_db / 20.0)
    ir = np.fft.irfft(H, n=n, axis=-1)
    return HRIRSet(ir, hrirs.azimuth, hrirs.elevation, hrirs.distance_m, hrirs.fs_hz, f"{hrirs.name} perturbed")


def sphere_set(head: SphereHead, *, azimuth_deg: ArrayLike, elevation_deg: ArrayLike = (0.0,),
               distance_m: float = 1.5, fs_hz: float = 16000.0, n_taps: int = 128) -> HRIRSet:
    """The rigid-sphere head sampled as an :class:`HRIRSet` on an azimuth x elevation grid (degrees).

    Azimuths in the project convention (positive to the right).
    """
    az = np.radians(np.asarray(azimuth_deg, dtype=np.float64).ravel())
    el = np.radians(np.asarray(elevation_deg, dtype=np.float64).ravel())
    if az.size == 0 or el.size == 0:
        raise ValueError("azimuth_deg and elevation_deg must hold at least one angle")
    A, E = np.meshgrid(az, el)
    ir = np.stack([head.hrir(float(a), float(e), distance_m, fs_hz=fs_hz, n_taps=n_taps)
                   for a, e in zip(A.ravel(), E.ravel())])
    theta = np.mod(A.ravel() + math.pi, 2 * math.pi) - math.pi
    theta = np.where(theta <= -math.pi + 1e-12, math.pi, theta)
    return HRIRSet(ir, theta, E.ravel(), distance_m, fs_hz, f"SphereHead(radius_m={head.radius_m})")
