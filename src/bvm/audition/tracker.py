"""Temporal integration of the auditory direction: a discrete Bayes filter over the table's directions.

One block's direction posterior is broad on a head it was not calibrated on (tens of degrees
within a few nats), so its MAP jumps from block to block. A source moves slowly compared
with 0.2-0.5 s blocks; the filter (an HMM on the model's head-frame azimuth grid, per
elevation row) integrates the blocks::

    predict:  p_t^-(a) = (1 - eps) sum_a' K_sigma(a - a') p_{t-1}(a') + eps / N       (random walk + jumps)
    update:   p_t(a)  ~ p_t^-(a) exp(lr(a)),   lr = the model's capped, tempered log-ratio
              (the ratio to the broad density: the same evidence question 2 uses), summed over distance

with ``K_sigma`` a wrapped normal of ``sigma = drift_deg_per_sqrt_s sqrt(dt)`` in azimuth and
``eps = jump_probability``. A head turn of ``d_pan_rad`` between blocks shifts the state by
``-d_pan_rad`` (head-frame azimuths of a fixed source move against the pan). Blocks without a
detection only predict. The map (Bayesian occupancy filter) integrates the per-cell
likelihoods on its own; this filter serves the auditory direction of interest and
benchmarks (block-to-block stability).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.special import logsumexp

from bvm.audition.binaural import BinauralCues
from bvm.audition.model import BinauralSensorModel

__all__ = ["DirectionTracker", "TrackerConfig", "predict_direction", "update_direction"]


@dataclass(frozen=True)
class TrackerConfig:
    """``drift_deg_per_sqrt_s``: random-walk spread of a source's azimuth (deg per sqrt(s));
    ``jump_probability``: per block, the chance that the source is anywhere (a new talker)."""

    drift_deg_per_sqrt_s: float = 10.0
    jump_probability: float = 0.02

    def __post_init__(self) -> None:
        if not (math.isfinite(self.drift_deg_per_sqrt_s) and self.drift_deg_per_sqrt_s > 0):
            raise ValueError(f"drift_deg_per_sqrt_s must be > 0, got {self.drift_deg_per_sqrt_s}")
        if not 0.0 <= self.jump_probability < 1.0:
            raise ValueError(f"jump_probability must be in [0, 1), got {self.jump_probability}")


def predict_direction(p: NDArray[np.float64], *, sigma_deg: float, shift_deg: float, jump_probability: float
                      ) -> NDArray[np.float64]:
    """Prediction on a regular periodic azimuth grid (last axis of ``p`` ``(n_el, n_az)``, sums to 1).

    Circular convolution with a wrapped normal (FFT), a shift of ``shift_deg`` (fractional:
    a linear phase) and the jump mixture.

    >>> p = np.zeros((1, 360)); p[0, 10] = 1.0
    >>> q = predict_direction(p, sigma_deg=2.0, shift_deg=5.0, jump_probability=0.0)
    >>> int(np.argmax(q)), round(float(q.sum()), 6)
    (15, 1.0)
    """
    n = p.shape[-1]
    step = 360.0 / n
    k = np.fft.rfftfreq(n, d=step)  # cycles per degree
    # wrapped normal's Fourier coefficients exp(-2 pi^2 k^2 s^2), shift -> exp(-2 pi i k shift)
    kern = np.exp(-2.0 * math.pi ** 2 * (k * sigma_deg) ** 2 - 2j * math.pi * k * shift_deg)
    q = np.fft.irfft(np.fft.rfft(p, axis=-1) * kern, n=n, axis=-1)
    q = np.maximum(q, 0.0)
    q /= q.sum()
    return (1.0 - jump_probability) * q + jump_probability / q.size


def update_direction(p: NDArray[np.float64], log_lik: NDArray[np.float64]) -> NDArray[np.float64]:
    """Bayes' rule on the grid: ``p exp(log_lik)`` normalised (log domain)."""
    z = np.log(np.maximum(p, 1e-300)) + log_lik
    return np.exp(z - logsumexp(z))


class DirectionTracker:
    """Thin stateful wrapper: ``step(cues, dt_s, d_pan_rad) -> (theta, phi)`` head-frame MAP (rad).

    The state ``p`` ``(n_el, n_az)`` lives on ``model``'s table directions, uniform at the start.
    """

    def __init__(self, model: BinauralSensorModel, config: TrackerConfig | None = None) -> None:
        self.model = model
        self.config = TrackerConfig() if config is None else config
        n = model.elevation.size * model.azimuth.size
        self.p = np.full((model.elevation.size, model.azimuth.size), 1.0 / n)

    def reset(self) -> None:
        self.p[:] = 1.0 / self.p.size

    def direction_log_likelihood(self, cues: BinauralCues) -> NDArray[np.float64]:
        """``(n_el, n_az)``: the capped tempered log-ratio, distances marginalised (equal weights)."""
        cap = self.model.config.max_log_ratio
        lr = np.clip(self.model.log_ratio_table(cues), -cap, cap)
        return logsumexp(lr, axis=-1) - math.log(lr.shape[-1])

    def step(self, cues: BinauralCues, dt_s: float, d_pan_rad: float = 0.0) -> tuple[float, float]:
        if not (math.isfinite(dt_s) and dt_s >= 0):
            raise ValueError(f"dt_s must be >= 0 seconds, got {dt_s}")
        c = self.config
        self.p = predict_direction(self.p, sigma_deg=c.drift_deg_per_sqrt_s * math.sqrt(dt_s),
                                   shift_deg=-math.degrees(d_pan_rad), jump_probability=c.jump_probability)
        if cues.detected:
            self.p = update_direction(self.p, self.direction_log_likelihood(cues))
        i, j = np.unravel_index(int(np.argmax(self.p)), self.p.shape)
        return float(self.model.azimuth[j]), float(self.model.elevation[i])
