"""Temporal integration of the auditory direction: a discrete Bayes filter over the table's directions.

One block's direction posterior is broad on a head it was not calibrated on (tens of degrees
within a few nats), so its MAP jumps from block to block. A source moves slowly compared
with 0.2-0.5 s blocks; the filter (an HMM on the model's head-frame azimuth grid, per
elevation row) integrates the blocks::

    speed:    P(v_t = v | v_{t-1} = u) = (1 - r) [v = u] + r pi(v),   r = 1 - exp(-dt / tau)
    predict:  p_t^-(a, v) = (1 - eps) sum_a' K_sigma(a - a' - v dt) sum_u P(v | u) p_{t-1}(a', u)
                            + eps pi(v) / N                                   (motion + jumps)
    update:   p_t(a, v)  ~ p_t^-(a, v) exp(lr(a)),   lr = the model's capped, tempered log-ratio
              (the ratio to the broad density: the same evidence question 2 uses), summed over distance

an exact HMM on the product of the azimuth grid and a few angular speeds ``v``
(``TrackerConfig.speeds_deg_per_s``, prior ``pi``: ``still_probability`` on 0, the rest shared):
a talker standing still, or walking at a steady angular speed, which it changes (to a speed drawn
from ``pi``) once every ``speed_hold_s = tau`` seconds on average. ``K_sigma`` is a wrapped normal
of ``sigma = drift_deg_per_sqrt_s sqrt(dt)`` in azimuth (the sway about that motion) and
``eps = jump_probability`` (a new talker anywhere). A head turn of ``d_pan_rad`` between blocks
shifts the state by ``-d_pan_rad`` (head-frame azimuths of a fixed source move against the pan).
Blocks without a detection only predict. With the speed 0 alone this is the random walk of
earlier versions; a single random walk must choose between integrating a still talker's blocks
(small ``sigma``) and following a walking one (large ``sigma``), the speeds do both
(``benchmarks/bench_audition_turns.py``, docs/audition-benchmark.md, audition11). A talker who
has just started walking is neither: until a speed is identified, the still mode lags behind.
An optional wandering mode (``wander_probability > 0``) is one more motion mode of speed 0 and a
broad sway ``wander_drift_deg_per_sqrt_s`` (the earlier random walk, now beside the speeds):
it follows such a talker in the meantime, at a small cost to a still one (:data:`WANDERING_TRACKER`;
docs/audition-benchmark.md, audition14).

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

__all__ = ["WANDERING_TRACKER", "DirectionTracker", "TrackerConfig", "predict_direction", "predict_motion",
           "update_direction"]

#: Angular speeds of the default motion modes, deg/s: still, and walking past at up to 40 deg/s (a
#: talker walking at about 1 m/s, 1.5 m away) in steps of 10 deg/s.
DEFAULT_SPEEDS_DEG_PER_S = (-40.0, -30.0, -20.0, -10.0, 0.0, 10.0, 20.0, 30.0, 40.0)


@dataclass(frozen=True)
class TrackerConfig:
    """``drift_deg_per_sqrt_s``: random-walk spread of a source's azimuth about its motion (deg per
    sqrt(s)); ``speeds_deg_per_s``: the angular speeds a source may move at (deg/s, positive toward
    +theta; must hold 0); ``still_probability``: prior probability of the speed 0, the other speeds
    sharing the rest equally (no effect with the speed 0 alone); ``speed_hold_s``: mean time a
    source keeps its speed (s); ``jump_probability``: per block, the chance that the source is anywhere (a new talker);
    ``front_back_cue_prior``: prior probability that the head's static front-back cues hold
    (module docstring; 0.5 = no opinion, 1.0 = always trusted: a single filter on the likelihood
    as it is, the earlier tracker; 0.0 = front-back from head turns alone);
    ``wander_probability``: prior probability of the wandering mode (speed 0, sway
    ``wander_drift_deg_per_sqrt_s`` deg per sqrt(s); 0 = no such mode), taken beside
    ``still_probability`` from the moving speeds' share (with the speed 0 alone, from the still
    mode's).

    How the defaults were chosen (docs/audition-benchmark.md, audition11): the drift among 2, 3, 5
    and 10 deg per sqrt(s) on the five design heads' turning trials of ``bench_audition_turns.py``
    (a still talker); the still prior between 0.9 and 0.7 on three design heads' walking trials
    (0.7 finds a slow walker sooner and costs a still talker nothing). The speeds (a walker at up to
    about 1 m/s, 1.5 m away) and the hold were set beforehand. On synthetic blocks
    (``tests/test_audition_robust.py``) a mirror image moving at twice a head turn's rate then stays
    less likely than a still source (with a still prior of 0.5 it is not). The blind head (FABIAN)
    was only reported.
    ``TrackerConfig(drift_deg_per_sqrt_s=10.0, speeds_deg_per_s=(0.0,))`` is the tracker of
    audition5-10; :data:`WANDERING_TRACKER` adds the wandering mode (audition14).
    """

    drift_deg_per_sqrt_s: float = 3.0
    speeds_deg_per_s: tuple[float, ...] = DEFAULT_SPEEDS_DEG_PER_S
    still_probability: float = 0.7
    speed_hold_s: float = 10.0
    jump_probability: float = 0.02
    front_back_cue_prior: float = 0.5
    wander_probability: float = 0.0
    wander_drift_deg_per_sqrt_s: float = 10.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.drift_deg_per_sqrt_s) and self.drift_deg_per_sqrt_s > 0):
            raise ValueError(f"drift_deg_per_sqrt_s must be > 0, got {self.drift_deg_per_sqrt_s}")
        sp = tuple(float(v) for v in self.speeds_deg_per_s)
        if (len(sp) == 0 or not all(math.isfinite(v) for v in sp) or 0.0 not in sp
                or len(set(sp)) != len(sp)):
            raise ValueError(f"speeds_deg_per_s must be distinct finite speeds (deg/s) that include 0, "
                             f"got {self.speeds_deg_per_s!r}")
        object.__setattr__(self, "speeds_deg_per_s", sp)
        if not 0.0 < self.still_probability <= 1.0:
            raise ValueError(f"still_probability must be a probability in (0, 1], got {self.still_probability}")
        if not 0.0 <= self.wander_probability < 1.0:
            raise ValueError(f"wander_probability must be in [0, 1), got {self.wander_probability}")
        if len(sp) > 1 and self.still_probability + self.wander_probability > 1.0:
            raise ValueError(f"still_probability + wander_probability must be <= 1 (the moving speeds share the "
                             f"rest), got {self.still_probability} + {self.wander_probability}")
        if not (math.isfinite(self.wander_drift_deg_per_sqrt_s) and self.wander_drift_deg_per_sqrt_s > 0):
            raise ValueError(f"wander_drift_deg_per_sqrt_s must be > 0, got {self.wander_drift_deg_per_sqrt_s}")
        if not (math.isfinite(self.speed_hold_s) and self.speed_hold_s > 0):
            raise ValueError(f"speed_hold_s must be > 0 seconds, got {self.speed_hold_s}")
        if not 0.0 <= self.jump_probability < 1.0:
            raise ValueError(f"jump_probability must be in [0, 1), got {self.jump_probability}")
        if not 0.0 <= self.front_back_cue_prior <= 1.0:
            raise ValueError(f"front_back_cue_prior must be a probability in [0, 1], got {self.front_back_cue_prior}")

    @property
    def wanders(self) -> bool:
        """Whether the motion modes include the wandering one (``wander_probability > 0``)."""
        return self.wander_probability > 0.0

    def mode_speeds(self) -> NDArray[np.float64]:
        """Angular speed of every motion mode, deg/s: :attr:`speeds_deg_per_s`, then 0 for the
        wandering mode when there is one."""
        sp = np.asarray(self.speeds_deg_per_s)
        return np.append(sp, 0.0) if self.wanders else sp

    def mode_drifts(self) -> NDArray[np.float64]:
        """Random-walk spread of every motion mode (deg per sqrt(s)): ``drift_deg_per_sqrt_s`` for the
        speeds, ``wander_drift_deg_per_sqrt_s`` for the wandering mode."""
        n = len(self.speeds_deg_per_s)
        d = np.full(n, self.drift_deg_per_sqrt_s)
        return np.append(d, self.wander_drift_deg_per_sqrt_s) if self.wanders else d

    def speed_prior(self) -> NDArray[np.float64]:
        """``pi(v)`` over the motion modes (:meth:`mode_speeds`): ``still_probability`` on the speed 0,
        ``wander_probability`` on the wandering mode, the other speeds sharing the rest equally."""
        sp = np.asarray(self.speeds_deg_per_s)
        wander = (self.wander_probability,) if self.wanders else ()
        if sp.size == 1:
            return np.array([1.0 - self.wander_probability, *wander])
        moving = (1.0 - self.still_probability - self.wander_probability) / (sp.size - 1)
        return np.append(np.where(sp == 0.0, self.still_probability, moving), wander)


#: The default tracker with the wandering mode (audition14): still 0.4, wandering 0.3 (sway 10 deg per
#: sqrt(s), the earlier random walk), the moving speeds sharing 0.3 as in the default. A talker who
#: starts walking is followed sooner (``bench_audition_turns.py``, walking, four real design heads,
#: 10 deg/s after 3 s: 4.8 deg against the default's 6.9 anechoic, 10.0 against 12.3 at RT60 0.3 s);
#: a still talker heard while the head turns integrates a little less (lateral error after 4 blocks,
#: 30 dB, mean over the five design heads 1.38 against 1.33 deg; the sphere 1.38 against 1.21).
#: Not the default: the turning figures are issue 12's, the walker's first seconds are not.
WANDERING_TRACKER = TrackerConfig(still_probability=0.4, wander_probability=0.3)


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
    q = _blur_and_shift(p, sigma_deg, np.asarray(shift_deg))
    q /= q.sum()
    return (1.0 - jump_probability) * q + jump_probability / q.size


def _blur_and_shift(p: NDArray[np.float64], sigma_deg: float | NDArray[np.float64], shift_deg: NDArray[np.float64]
                    ) -> NDArray[np.float64]:
    """Circular convolution of ``p`` along its last axis (a regular periodic azimuth grid) with a wrapped
    normal of ``sigma_deg`` centred ``shift_deg`` away (each a scalar, or one value per slice of the
    first axis), clipped at 0; not renormalised."""
    n = p.shape[-1]
    k = np.fft.rfftfreq(n, d=360.0 / n)  # cycles per degree

    def per_slice(v: NDArray[np.float64]) -> NDArray[np.float64]:
        return v.reshape(v.shape + (1,) * (p.ndim - v.ndim))

    shift, sigma = per_slice(np.asarray(shift_deg)), per_slice(np.asarray(sigma_deg, dtype=np.float64))
    # wrapped normal's Fourier coefficients exp(-2 pi^2 k^2 s^2), shift -> exp(-2 pi i k shift)
    kern = np.exp(-2.0 * math.pi ** 2 * (k * sigma) ** 2 - 2j * math.pi * k * shift)
    return np.maximum(np.fft.irfft(np.fft.rfft(p, axis=-1) * kern, n=n, axis=-1), 0.0)


def predict_motion(p: NDArray[np.float64], *, config: TrackerConfig, dt_s: float, shift_deg: float
                   ) -> NDArray[np.float64]:
    """Prediction of the joint ``p`` ``(n_modes, n_el, n_az)`` of motion mode (``config.mode_speeds()``:
    the speeds, then the wandering mode if any) and direction (sums to 1) over ``dt_s`` seconds, every
    state also shifted by ``shift_deg`` (minus the head turn): the module docstring's speed and
    predict lines.

    Per mode ``v`` after the mode transition, what :func:`predict_direction` does with the shift
    ``shift_deg + v dt_s``, the mode's drift (``config.mode_drifts()``) and no jumps (all modes in
    one FFT), keeping that mode's mass; then the jump mixture, the new talker's mode drawn from
    ``pi`` (:meth:`TrackerConfig.speed_prior`).

    >>> cfg = TrackerConfig(speeds_deg_per_s=(0.0, 20.0), drift_deg_per_sqrt_s=1e-6, jump_probability=0.0)
    >>> p = np.zeros((2, 1, 360)); p[1, 0, 100] = 1.0          # at index 100, moving at +20 deg/s
    >>> q = predict_motion(p, config=cfg, dt_s=0.5, shift_deg=0.0)
    >>> int(np.argmax(q[1, 0])), round(float(q.sum()), 6)     # 10 deg on (1-deg grid)
    (110, 1.0)
    """
    speeds = config.mode_speeds()
    if p.ndim != 3 or p.shape[0] != speeds.size:
        raise ValueError(f"p must have shape (n_modes={speeds.size}, n_el, n_az), got {p.shape}")
    if not (math.isfinite(dt_s) and dt_s >= 0):
        raise ValueError(f"dt_s must be >= 0 seconds, got {dt_s}")
    prior = config.speed_prior()
    # P(v | u) = (1 - r) [v = u] + r pi(v), r = 1 - exp(-dt / tau)
    r = -math.expm1(-dt_s / config.speed_hold_s)
    mixed = (1.0 - r) * p + r * prior[:, None, None] * p.sum(axis=0)[None]
    sigma = config.mode_drifts() * math.sqrt(dt_s)
    out = _blur_and_shift(mixed, sigma, shift_deg + speeds * dt_s)  # every mode in one FFT
    mass, got = mixed.sum(axis=(1, 2)), out.sum(axis=(1, 2))
    out *= np.divide(mass, got, out=np.zeros_like(mass), where=got > 0)[:, None, None]  # each mode keeps its mass
    eps = config.jump_probability
    return (1.0 - eps) * out + eps * prior[:, None, None] / (p.shape[1] * p.shape[2])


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

    The state lives on ``model``'s table directions and the config's motion modes, the directions
    uniform and the modes at their prior at the start: ``p_joint`` ``(2, n_modes, n_el, n_az)`` the
    joint of motion mode (:meth:`TrackerConfig.mode_speeds`) and direction under each head
    hypothesis (:data:`HYPOTHESES`), ``hypothesis_probability`` ``(2,)`` their weights; ``p_given``
    ``(2, n_el, n_az)`` and ``p`` ``(n_el, n_az)`` (the model-averaged posterior) marginalise it.
    """

    #: The head hypotheses, in the order of ``p_given`` and ``hypothesis_probability``.
    HYPOTHESES = ("cues", "folded")

    def __init__(self, model: BinauralSensorModel, config: TrackerConfig | None = None) -> None:
        self.model = model
        self.config = TrackerConfig() if config is None else config
        self._mirror = front_back_mirror(model.azimuth, model.midline_rad)
        self.reset()

    def reset(self) -> None:
        """Back to the uniform state, the speeds' prior and the prior weights of the head hypotheses
        (a new head or session; a new talker needs no reset, the jump term covers it)."""
        n_el, n_az = self.model.elevation.size, self.model.azimuth.size
        start = self.config.speed_prior()[:, None, None] * np.ones((n_el, n_az)) / (n_el * n_az)
        self.p_joint = np.stack([start, start.copy()])
        prior = self.config.front_back_cue_prior
        self.hypothesis_probability = np.array([prior, 1.0 - prior])

    @property
    def p_given(self) -> NDArray[np.float64]:
        """``(2, n_el, n_az)``: the posterior of the direction under each head hypothesis."""
        return self.p_joint.sum(axis=1)

    @property
    def p(self) -> NDArray[np.float64]:
        """``(n_el, n_az)``: the model-averaged posterior ``sum_M P(M | Z) p(a | M)``."""
        return np.tensordot(self.hypothesis_probability, self.p_given, axes=1)

    def speed_deg_per_s(self) -> float:
        """Posterior mean angular speed of the source, deg/s (positive toward +theta, head frame)."""
        p_v = np.tensordot(self.hypothesis_probability, self.p_joint.sum(axis=(2, 3)), axes=1)
        return float(np.dot(p_v, self.config.mode_speeds()))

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
        self.p_joint = np.stack([predict_motion(p, config=self.config, dt_s=dt_s, shift_deg=-math.degrees(d_pan_rad))
                                 for p in self.p_joint])
        if cues.detected:
            lr = self.direction_log_likelihood(cues)
            with np.errstate(divide="ignore"):  # a hypothesis of prior 0 stays at 0
                log_w = np.log(self.hypothesis_probability)
            for m, lr_m in enumerate((lr, self.folded(lr))):
                if not np.isfinite(log_w[m]):
                    continue
                # Bayes' rule under M (every speed alike), and M's evidence log sum_{a,v} p^-(a, v | M) exp(lr_M(a))
                self.p_joint[m], log_ev = update_direction(self.p_joint[m], lr_m)
                log_w[m] += log_ev
            self.hypothesis_probability = np.exp(log_w - logsumexp(log_w))
        p = self.p
        i, j = np.unravel_index(int(np.argmax(p)), p.shape)
        return peak_azimuth(p[i], self.model.azimuth, int(j)), float(self.model.elevation[i])
