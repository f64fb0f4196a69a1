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
detection only predict.

**Can this head's static front-back cues be trusted?** On a head the model was not calibrated
on they can be wrong for whole regions, block after block (a rigid sphere has none, yet a model
calibrated on heads with pinnae reads "front" into it), and blocks that repeat one bias are not
independent evidence. The filter therefore runs two hypotheses about the head, ``M = cues``
(the likelihood as it is) and ``M = folded`` (the same likelihood with its front-back
information removed: ``lr_f(a) = log((exp lr(a) + exp lr(a_m)) / 2)``, ``a_m = 2 m + pi - a`` the
mirror in the model's acoustic midline ``m = model.midline_rad``), each its own HMM
above, and weighs them by their evidence (Bayesian model averaging)::

    P(M | Z_1..t) ~ P(M) prod_t sum_a p_t^-(a | M) exp(lr_M(a))      p_t(a) = sum_M P(M | Z_1..t) p_t(a | M)

with ``P(M = cues) = TrackerConfig.front_back_cue_prior``. The first block cannot tell them
apart (both predict the same mean), nor can a still head beyond about a factor 2 per block (a
consistent cue against a prediction split between a direction and its mirror); a head turn
can: the mirror image of a fixed source moves with the pan, so cues that keep naming the mirror
stop predicting the blocks and the folded hypothesis, whose front-back comes from the turn alone
(Wallach 1940), takes over. The map (Bayesian occupancy filter) integrates the per-cell
likelihoods on its own; this filter serves the auditory direction of interest and benchmarks
(block-to-block stability, front-back under head turns).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.special import logsumexp

from bvm.audition.binaural import BinauralCues
from bvm.audition.model import BinauralSensorModel, front_back_mirror, parabolic_peak_azimuth

__all__ = ["DirectionTracker", "TrackerConfig", "predict_direction", "update_direction"]


@dataclass(frozen=True)
class TrackerConfig:
    """``drift_deg_per_sqrt_s``: random-walk spread of a source's azimuth (deg per sqrt(s));
    ``jump_probability``: per block, the chance that the source is anywhere (a new talker);
    ``front_back_cue_prior``: prior probability that the head's static front-back cues hold
    (module docstring; 0.5 = no opinion, 1.0 = always trusted: a single filter on the likelihood
    as it is, the earlier tracker; 0.0 = front-back from head turns alone)."""

    drift_deg_per_sqrt_s: float = 10.0
    jump_probability: float = 0.02
    front_back_cue_prior: float = 0.5

    def __post_init__(self) -> None:
        if not (math.isfinite(self.drift_deg_per_sqrt_s) and self.drift_deg_per_sqrt_s > 0):
            raise ValueError(f"drift_deg_per_sqrt_s must be > 0, got {self.drift_deg_per_sqrt_s}")
        if not 0.0 <= self.jump_probability < 1.0:
            raise ValueError(f"jump_probability must be in [0, 1), got {self.jump_probability}")
        if not 0.0 <= self.front_back_cue_prior <= 1.0:
            raise ValueError(f"front_back_cue_prior must be a probability in [0, 1], got {self.front_back_cue_prior}")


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


def update_direction(p: NDArray[np.float64], log_lik: NDArray[np.float64]) -> tuple[NDArray[np.float64], float]:
    """Bayes' rule on the grid: ``p exp(log_lik)`` normalised (log domain), and the log evidence
    ``log sum p exp(log_lik)`` (how well the prediction ``p`` foresaw the block)."""
    z = np.log(np.maximum(p, 1e-300)) + log_lik
    log_ev = float(logsumexp(z))
    return np.exp(z - log_ev), log_ev


#: Cells within this relative distance of the maximum belong to the peak's plateau.
PLATEAU_RTOL = 1e-9
#: |cos theta| below this counts as exactly lateral (half front, half back).
LATERAL_COS_TOL = 1e-9


def peak_azimuth(p_row: NDArray[np.float64], azimuth: NDArray[np.float64], j: int) -> float:
    """The azimuth (rad) of the maximum ``j`` of a posterior row on a regular periodic grid.

    A confident block reaches the model's log-ratio cap over a run of neighbouring directions,
    and the posterior is flat there: the peak is then the middle of that run (the first cell of it
    would lean to one side by up to half the run). A single-cell peak is refined by the parabola
    through the log posterior, as :meth:`BinauralSensorModel.localise` refines its own MAP.

    >>> az = np.radians(np.arange(-180.0, 180.0, 5.0))
    >>> p = np.full(72, 0.1); p[40:44] = 1.0                  # a plateau over 20, 25, 30, 35 deg
    >>> round(math.degrees(peak_azimuth(p, az, 40)), 6)
    27.5
    """
    n = azimuth.size
    top = p_row >= p_row[j] * (1.0 - PLATEAU_RTOL)
    if top.all():
        return float(azimuth[j])
    left = right = 0
    while top[(j - left - 1) % n]:
        left += 1
    while top[(j + right + 1) % n]:
        right += 1
    if left == right == 0:
        return parabolic_peak_azimuth(np.log(np.maximum(p_row, 1e-300)), azimuth, j)
    theta = float(azimuth[j]) + 0.5 * (right - left) * 2.0 * math.pi / n
    return (theta + math.pi) % (2.0 * math.pi) - math.pi


class DirectionTracker:
    """Thin stateful wrapper: ``step(cues, dt_s, d_pan_rad) -> (theta, phi)`` head-frame MAP (rad).

    The state lives on ``model``'s table directions, uniform at the start: ``p`` ``(n_el, n_az)``
    the model-averaged posterior, ``p_given`` ``(2, n_el, n_az)`` the posterior under each head
    hypothesis (:data:`HYPOTHESES`), ``hypothesis_probability`` ``(2,)`` their weights.
    """

    #: The head hypotheses, in the order of ``p_given`` and ``hypothesis_probability``.
    HYPOTHESES = ("cues", "folded")

    def __init__(self, model: BinauralSensorModel, config: TrackerConfig | None = None) -> None:
        self.model = model
        self.config = TrackerConfig() if config is None else config
        self._mirror = front_back_mirror(model.azimuth, model.midline_rad)
        self.reset()

    def reset(self) -> None:
        """Back to the uniform state and the prior weights of the head hypotheses (a new head or
        session; a new talker needs no reset, the jump term covers it)."""
        n_el, n_az = self.model.elevation.size, self.model.azimuth.size
        self.p_given = np.full((2, n_el, n_az), 1.0 / (n_el * n_az))
        prior = self.config.front_back_cue_prior
        self.hypothesis_probability = np.array([prior, 1.0 - prior])

    @property
    def p(self) -> NDArray[np.float64]:
        """``(n_el, n_az)``: the model-averaged posterior ``sum_M P(M | Z) p(a | M)``."""
        return np.tensordot(self.hypothesis_probability, self.p_given, axes=1)

    def direction_log_likelihood(self, cues: BinauralCues) -> NDArray[np.float64]:
        """``(n_el, n_az)``: the capped tempered log-ratio, distances marginalised (equal weights)."""
        lr = self.model.capped_log_ratio_table(cues)
        return logsumexp(lr, axis=-1) - math.log(lr.shape[-1])

    def folded(self, log_lik: NDArray[np.float64]) -> NDArray[np.float64]:
        """``log((exp lr(a) + exp lr(pi - a)) / 2)`` along azimuth: the likelihood without its
        front-back information (same mean over the directions, same lateral information)."""
        return np.logaddexp(log_lik, log_lik[:, self._mirror]) - math.log(2.0)

    def front_probability(self) -> float:
        """Posterior mass of the frontal hemisphere, ``P(cos theta > 0)`` (head frame); the exactly
        lateral directions (``theta = +-90 deg``) count half to each side.

        Static cues leave a front-back-symmetric head at 0.5; a head turn between blocks breaks the
        tie (a source in front moves against the pan in the head frame, its mirror image with it).
        """
        c = np.cos(self.model.azimuth)
        side = np.where(np.abs(c) < LATERAL_COS_TOL, 0.5, (c > 0).astype(float))
        return float(np.sum(self.p * side[None, :]))

    def step(self, cues: BinauralCues, dt_s: float, d_pan_rad: float = 0.0) -> tuple[float, float]:
        """One block: predict over ``dt_s`` seconds and the head turn ``d_pan_rad`` since the last
        block (rad, positive to the right, toward +theta: the neck encoders' pan change), then
        update with ``cues``. Returns the head-frame MAP ``(theta, phi)`` rad."""
        if not (math.isfinite(dt_s) and dt_s >= 0):
            raise ValueError(f"dt_s must be >= 0 seconds, got {dt_s}")
        if not math.isfinite(d_pan_rad):
            raise ValueError(f"d_pan_rad must be a finite head turn in radians, got {d_pan_rad}")
        c = self.config
        sigma = c.drift_deg_per_sqrt_s * math.sqrt(dt_s)
        self.p_given = np.stack([predict_direction(p, sigma_deg=sigma, shift_deg=-math.degrees(d_pan_rad),
                                                   jump_probability=c.jump_probability) for p in self.p_given])
        if cues.detected:
            lr = self.direction_log_likelihood(cues)
            with np.errstate(divide="ignore"):  # a hypothesis of prior 0 stays at 0
                log_w = np.log(self.hypothesis_probability)
            for m, lr_m in enumerate((lr, self.folded(lr))):
                if not np.isfinite(log_w[m]):
                    continue
                # Bayes' rule under M, and M's evidence log sum_a p^-(a | M) exp(lr_M(a))
                self.p_given[m], log_ev = update_direction(self.p_given[m], lr_m)
                log_w[m] += log_ev
            self.hypothesis_probability = np.exp(log_w - logsumexp(log_w))
        p = self.p
        i, j = np.unravel_index(int(np.argmax(p)), p.shape)
        return peak_azimuth(p[i], self.model.azimuth, int(j)), float(self.model.elevation[i])
