"""Rigid-sphere head model with range dependence (Duda & Martens, JASA 104(5), 1998).

A point source at distance ``r`` from the centre of a rigid sphere of radius ``a``; the
pressure at a point of the surface at angle of incidence ``Theta`` (angle between the ray to
the ear and the ray to the source), relative to the free-field pressure at the centre, is
(Duda & Martens 1998, eq. 4)::

    H(rho, mu, Theta) = -(rho / mu) exp(-i mu rho)
                        * sum_{m>=0} (2m + 1) P_m(cos Theta) h_m(mu rho) / h'_m(mu)

with ``rho = r / a`` (normalised distance), ``mu = 2 pi f a / c`` (normalised frequency),
``P_m`` Legendre polynomials and ``h_m`` spherical Hankel functions of the first kind
(``h_m = j_m + i y_m``, time factor ``exp(-i omega t)``). The project works with
``exp(+i omega t)`` spectra (NumPy's FFT), so the value is conjugated. The series is summed
until its terms are negligible; terms that overflow are ones whose magnitude decays like
``rho^-m`` and are dropped.

Ears sit on the interaural axis at head-frame azimuth ``-ear_azimuth`` (left) and
``+ear_azimuth`` (right), elevation 0 (default 90 deg: the classic sphere; Brown & Duda 1998
use 100 deg). Head frame: X right, Y down, Z forward (docs/conventions.md section 1).

>>> head = SphereHead()
>>> ir = head.hrir(math.radians(90.0), 0.0, 1.5, fs_hz=16000.0, n_taps=128)
>>> ir.shape
(2, 128)
>>> bool(np.sum(ir[1] ** 2) > np.sum(ir[0] ** 2))  # a source on the right is louder at the right ear
True
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import special

from bvm.geometry import angles_to_direction

__all__ = ["SphereHead", "woodworth_itd_s", "SPEED_OF_SOUND_M_S"]

#: Speed of sound in air at about 20 deg C, m/s.
SPEED_OF_SOUND_M_S = 343.0
#: Extra series terms beyond ``mu * rho`` (the terms decay like ``rho^-m`` past there).
_SERIES_MARGIN_TERMS = 30
#: Normalised frequency used in place of 0 Hz (the series' DC limit is H = 1).
_MU_DC = 1e-6


def woodworth_itd_s(lateral_rad: ArrayLike, *, radius_m: float = 0.0875,
                    speed_m_s: float = SPEED_OF_SOUND_M_S) -> NDArray[np.float64]:
    """Woodworth's far-field ITD ``(a / c) (theta + sin theta)`` for lateral angle ``theta`` (rad).

    >>> round(float(woodworth_itd_s(math.pi / 2)) * 1e6, 1)  # microseconds
    655.8
    """
    t = np.asarray(lateral_rad, dtype=np.float64)
    return radius_m / speed_m_s * (t + np.sin(t))


@dataclass(frozen=True)
class SphereHead:
    """Analytic rigid-sphere head (Duda & Martens 1998).

    Parameters
    ----------
    radius_m : float
        Head radius ``a`` in metres (default 8.75 cm, the classic average).
    ear_azimuth_deg : float
        Ear positions at head-frame azimuth -/+ this angle (degrees, 0 < . <= 180).
    speed_m_s : float
        Speed of sound, m/s.
    onset_delay_s : float
        Constant delay added to both ears so that the impulse responses are causal, seconds.
    ref_distance_m : float
        Distance at which the gain is 1; the response scales as ``ref / r`` (spherical spreading).
    """

    radius_m: float = 0.0875
    ear_azimuth_deg: float = 90.0
    speed_m_s: float = SPEED_OF_SOUND_M_S
    onset_delay_s: float = 1e-3
    ref_distance_m: float = 1.0

    def __post_init__(self) -> None:
        for name in ("radius_m", "speed_m_s", "ref_distance_m"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive finite number, got {v}")
        if not (0.0 < self.ear_azimuth_deg <= 180.0):
            raise ValueError(f"ear_azimuth_deg must be in (0, 180] degrees, got {self.ear_azimuth_deg}")
        if not (np.isfinite(self.onset_delay_s) and self.onset_delay_s >= 0):
            raise ValueError(f"onset_delay_s must be >= 0 seconds, got {self.onset_delay_s}")

    @property
    def ear_directions(self) -> NDArray[np.float64]:
        """``(2, 3)`` unit vectors from the centre to the left and right ear (head frame)."""
        az = math.radians(self.ear_azimuth_deg)
        return angles_to_direction(np.array([-az, az]), np.zeros(2))

    def _check_distance(self, distance_m: float) -> float:
        d = float(distance_m)
        if not (np.isfinite(d) and d > self.radius_m):
            raise ValueError(
                f"distance_m must exceed the head radius ({self.radius_m} m), got {distance_m}"
            )
        return d

    def series(self, cos_incidence: ArrayLike, distance_m: float,
               freqs_hz: ArrayLike) -> NDArray[np.complex128]:
        """Duda & Martens eq. 4, ``H`` for incidence cosines ``(n,)`` and frequencies ``(f,)`` -> ``(n, f)``.

        Relative to the free-field pressure at the head centre; ``exp(+i omega t)`` convention.
        """
        r = self._check_distance(distance_m)
        cos_t = np.atleast_1d(np.asarray(cos_incidence, dtype=np.float64))
        f = np.atleast_1d(np.asarray(freqs_hz, dtype=np.float64))
        if np.any(f < 0) or not np.all(np.isfinite(f)):
            raise ValueError("freqs_hz must be finite and >= 0")
        if np.any(np.abs(cos_t) > 1.0 + 1e-9):
            raise ValueError("cos_incidence must lie in [-1, 1]")
        rho = r / self.radius_m
        mu = np.maximum(2.0 * math.pi * f * self.radius_m / self.speed_m_s, _MU_DC)
        n_terms = int(math.ceil(mu.max() * rho)) + _SERIES_MARGIN_TERMS
        n_terms = min(n_terms, int(math.ceil(mu.max())) * 2 + 200)
        m = np.arange(n_terms, dtype=np.float64)[:, None]
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            h_num = special.spherical_jn(m, mu * rho) + 1j * special.spherical_yn(m, mu * rho)
            h_den = (special.spherical_jn(m, mu, derivative=True)
                     + 1j * special.spherical_yn(m, mu, derivative=True))
            ratio = h_num / h_den  # (n_terms, f)
        ratio = np.where(np.isfinite(ratio), ratio, 0.0)
        legendre = special.eval_legendre(m.T, np.clip(cos_t, -1.0, 1.0)[:, None])  # (n, n_terms)
        coef = (2.0 * m + 1.0) * ratio
        # Duda & Martens eq. 4 (time factor exp(-i w t)); conjugated to exp(+i w t) below.
        H = -(rho / mu) * np.exp(-1j * mu * rho) * (legendre @ coef)
        H = np.conj(H)
        H[:, f == 0] = 1.0  # exact DC limit
        return H

    def transfer(self, theta: float, phi: float, distance_m: float,
                 freqs_hz: ArrayLike) -> NDArray[np.complex128]:
        """``(2, f)`` left/right transfer functions for a head-frame source at ``(theta, phi)`` rad.

        Includes the ``ref_distance_m / r`` spreading gain but not the propagation delay nor
        the onset delay.
        """
        r = self._check_distance(distance_m)
        if not (np.isfinite(theta) and np.isfinite(phi)):
            raise ValueError(f"direction must be finite, got theta={theta}, phi={phi}")
        d = angles_to_direction(float(theta), float(phi))
        cos_inc = self.ear_directions @ d
        return self.series(cos_inc, r, freqs_hz) * (self.ref_distance_m / r)

    def hrir(self, theta: float, phi: float, distance_m: float, *, fs_hz: float,
             n_taps: int = 256) -> NDArray[np.float64]:
        """``(2, n_taps)`` impulse responses (left, right) at ``fs_hz`` for a source at ``(theta, phi, r)``."""
        if not (np.isfinite(fs_hz) and fs_hz > 0):
            raise ValueError(f"fs_hz must be a positive sampling rate, got {fs_hz}")
        n_taps = int(n_taps)
        if n_taps < 16:
            raise ValueError(f"n_taps must be >= 16, got {n_taps}")
        if self.onset_delay_s * fs_hz >= n_taps / 2:
            raise ValueError(
                f"n_taps={n_taps} too short for onset_delay_s={self.onset_delay_s} at {fs_hz} Hz"
            )
        freqs = np.fft.rfftfreq(n_taps, 1.0 / fs_hz)
        H = self.transfer(theta, phi, distance_m, freqs)
        H = H * np.exp(-2j * math.pi * freqs * self.onset_delay_s)
        if n_taps % 2 == 0:
            H[:, -1] = H[:, -1].real  # the Nyquist bin of a real signal is real
        return np.fft.irfft(H, n=n_taps, axis=-1)
