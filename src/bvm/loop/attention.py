"""Gaze arbitration between the entropy policy and the auditory direction of interest.

The rule (``LoopConfig.gaze``):

- ``"fixed"``: no command.
- ``"entropy"``: always the entropy-gradient target (:func:`bvm.exploration.choose_gaze`).
- ``"explore"`` (default): the auditory MAP direction of interest takes the gaze when its
  posterior ``P(S_C = 1 | Z, C)`` is at least ``audio_gaze_threshold``, it is reachable
  within the pan/tilt limits (clipped with ``limits="clip"``), and it is not *inhibited*:
  no auditory direction within ``inhibition_deg`` (great-circle angle) of it took the gaze
  less than ``inhibition_s`` seconds ago (inhibition of return, so that a talking speaker
  is fixated once, after which the entropy policy explores its surroundings, and again
  only after the inhibition has expired). Otherwise the entropy target.

Without a field of view to direct (``LoopConfig.entropy_gaze = "with_vision"`` and no vision
among the modalities) the entropy rule gives no command (``source = "none"``): the head
finishes its last shift and stays until a sound takes the gaze.

Verifying what was only heard (``LoopConfig.verify_heard = "unseen"``): when no sound takes
the gaze and no fixation holds it, a direction that audition has raised but no camera frame
has covered (``unseen``, from :meth:`bvm.loop.evidence.AuditoryLedger.unseen_heard`) takes it
before the entropy target (``source = "verify"``): the camera then either ranges the source's
surface or sees the direction empty, and vision explains the auditory evidence away either way.
Audition's raises lower the entropy of their cells, so the entropy policy alone would not look
there (a sound source with nothing visible, such as a loudspeaker behind the head, stays a
false positive for good).

Fixations: with ``min_fixation_s > 0`` every gaze shift is followed by a fixation. After a
command the entropy rule repeats it (``source = "hold"``) for the shift's travel time (the
rotation effort from the heading) plus ``min_fixation_s``, so the head dwells where it
arrives (human fixations last a few hundred milliseconds, paper section V); the auditory
direction of interest may still interrupt a fixation.

This reproduces the paper's auditory immediacy (a sound triggers a gaze shift within a
step) without locking the gaze on a persistent source. The only state is the list of
recently attended auditory directions (:class:`AttentionMemory`), returned anew, never
mutated, so a run can be replayed by hand.

>>> from bvm.loop.config import LoopConfig
>>> from bvm.loop.interfaces import AuditoryInterest
>>> from bvm.exploration import ExplorationConfig, GazeTarget, rotation_effort
>>> ent = GazeTarget(pan=0.1, tilt=0.0, theta=0.1, phi=0.0, index=(0, 0, 0), magnitude=1.0, effort_s=0.0, n_candidates=1)
>>> snd = AuditoryInterest(theta=-0.7, phi=0.0, probability=0.9, t=1.0)
>>> d, mem = arbitrate(ent, snd, t=1.0, memory=AttentionMemory(), config=LoopConfig(), exploration=ExplorationConfig())
>>> d.source, d.pan
('audition', -0.7)
>>> d, mem = arbitrate(ent, snd, t=1.1, memory=mem, config=LoopConfig(), exploration=ExplorationConfig())
>>> d.source   # inhibition of return
'entropy'
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from bvm.exploration import ExplorationConfig, GazeTarget, rotation_effort
from bvm.geometry import angles_to_direction
from bvm.loop.config import LoopConfig
from bvm.loop.interfaces import AuditoryInterest, SourcePosterior

__all__ = ["AttentionMemory", "GazeDecision", "arbitrate", "auditory_interest"]


@dataclass(frozen=True)
class AttentionMemory:
    """Auditory directions that took the gaze: ``((t, theta, phi), ...)`` (seconds, radians),
    and the current fixation ``(hold_until_s, pan, tilt)`` (None when not fixating)."""

    attended: tuple[tuple[float, float, float], ...] = ()
    hold: tuple[float, float, float] | None = None
    #: Gaze shifts of the last ``inhibition_s`` seconds, ``(t, pan, tilt)``: the entropy
    #: policy's inhibition of return (``choose_gaze(visited=...)``).
    fixations: tuple[tuple[float, float, float], ...] = ()

    def visited(self) -> tuple[tuple[float, float], ...]:
        """The recent fixations as ``(pan, tilt)`` pairs."""
        return tuple((p, t) for _, p, t in self.fixations)


@dataclass(frozen=True)
class GazeDecision:
    """The commanded gaze: joint angles (radians) and which rule chose them.

    ``source`` is ``"entropy"``, ``"audition"``, ``"verify"`` (an only-heard direction),
    ``"hold"`` (a fixation repeating the last command) or ``"none"`` (no command: gaze ``"fixed"``, or no sound takes the gaze while the
    entropy policy is off, :attr:`LoopConfig.entropy_policy_on`; then the angles are NaN).
    """

    pan: float
    tilt: float
    source: str


def _angle_between(theta1: float, phi1: float, theta2: float, phi2: float) -> float:
    a = angles_to_direction(theta1, phi1)
    b = angles_to_direction(theta2, phi2)
    return float(np.arccos(np.clip(np.dot(a, b), -1.0, 1.0)))


def _reachable(theta: float, phi: float, cfg: ExplorationConfig) -> bool:
    pan_ok = cfg.pan_wraps or cfg.pan_range_deg[0] <= math.degrees(theta) <= cfg.pan_range_deg[1]
    tilt_ok = cfg.tilt_range_deg[0] <= math.degrees(phi) <= cfg.tilt_range_deg[1]
    return pan_ok and tilt_ok


def arbitrate(
    entropy_target: GazeTarget | None,
    interest: AuditoryInterest | None,
    *,
    t: float,
    memory: AttentionMemory,
    config: LoopConfig,
    exploration: ExplorationConfig,
    heading: tuple[float, float] | None = None,
    unseen: AuditoryInterest | None = None,
) -> tuple[GazeDecision, AttentionMemory]:
    """Pick the gaze for time ``t`` (seconds); returns the decision and the updated memory.

    ``heading`` (pan, tilt) in radians gives the travel time of an auditory gaze shift for
    the fixation that follows it (None: no travel time). ``unseen``: a direction heard but not
    yet seen, to verify before exploring (module docstring; None: nothing to verify).
    """
    if config.gaze == "fixed":
        return GazeDecision(math.nan, math.nan, "none"), memory
    recent = tuple(a for a in memory.attended if t - a[0] < config.inhibition_s)
    hold = memory.hold if memory.hold is not None and t < memory.hold[0] else None
    shifts = tuple(f for f in memory.fixations if t - f[0] < config.inhibition_s)
    memory = AttentionMemory(recent, hold, shifts)
    if config.gaze == "explore" and interest is not None and interest.probability >= config.audio_gaze_threshold:
        inhibit = math.radians(config.inhibition_deg)
        inhibited = any(
            _angle_between(interest.theta, interest.phi, th, ph) <= inhibit for _, th, ph in recent
        )
        ok = exploration.limits == "clip" or _reachable(interest.theta, interest.phi, exploration)
        if ok and not inhibited:
            pan, tilt = _clipped(interest.theta, interest.phi, exploration)
            travel = 0.0 if heading is None else float(rotation_effort(heading, pan, tilt, config=exploration))
            return GazeDecision(pan, tilt, "audition"), AttentionMemory(
                recent + ((t, interest.theta, interest.phi),), _fixation(t, travel, pan, tilt, config),
                shifts + ((t, pan, tilt),),
            )
    if not config.entropy_policy_on:  # audition alone: nothing to point, the head stays
        return GazeDecision(math.nan, math.nan, "none"), memory
    if entropy_target is None:
        raise ValueError("gaze mode needs an entropy target")
    if hold is not None:
        return GazeDecision(hold[1], hold[2], "hold"), memory
    if unseen is not None and (exploration.limits == "clip" or _reachable(unseen.theta, unseen.phi, exploration)):
        pan, tilt = _clipped(unseen.theta, unseen.phi, exploration)
        travel = 0.0 if heading is None else float(rotation_effort(heading, pan, tilt, config=exploration))
        return GazeDecision(pan, tilt, "verify"), AttentionMemory(
            recent, _fixation(t, travel, pan, tilt, config), shifts + ((t, pan, tilt),))
    pan, tilt = entropy_target.pan, entropy_target.tilt
    fixation = _fixation(t, entropy_target.effort_s, pan, tilt, config)
    if not shifts or shifts[-1][1:] != (pan, tilt):
        shifts += ((t, pan, tilt),)
    return GazeDecision(pan, tilt, "entropy"), AttentionMemory(recent, fixation, shifts)


def _clipped(theta: float, phi: float, cfg: ExplorationConfig) -> tuple[float, float]:
    """Joint angles that look toward map direction ``(theta, phi)``, within the pan/tilt limits."""
    pan = theta if cfg.pan_wraps else float(np.clip(theta, *np.radians(cfg.pan_range_deg)))
    return pan, float(np.clip(phi, *np.radians(cfg.tilt_range_deg)))


def _fixation(t: float, travel_s: float, pan: float, tilt: float, config: LoopConfig) -> tuple[float, float, float] | None:
    """The fixation after a gaze shift commanded at ``t``: held until arrival plus ``min_fixation_s``."""
    if config.min_fixation_s <= 0.0:
        return None
    return (t + travel_s + config.min_fixation_s, pan, tilt)


def auditory_interest(estimate: SourcePosterior, *, t: float) -> AuditoryInterest | None:
    """The auditory direction of interest from the binaural model's question 2, or None.

    None without a detection; otherwise the MAP direction ``(estimate.theta,
    estimate.phi)`` with its posterior ``max P(S_C = 1 | Z, C)``, stamped ``t`` (seconds).

    >>> from types import SimpleNamespace
    >>> est = SimpleNamespace(prob=np.array([0.1, 0.8]), theta=-0.7, phi=0.0, detected=True)
    >>> auditory_interest(est, t=2.0)
    AuditoryInterest(theta=-0.7, phi=0.0, probability=0.8, t=2.0)
    """
    if not estimate.detected:
        return None
    prob = float(np.max(estimate.prob))
    if not (math.isfinite(estimate.theta) and math.isfinite(estimate.phi) and 0.0 <= prob <= 1.0):
        raise ValueError(
            f"source posterior must give a finite MAP direction and a probability in [0, 1], "
            f"got theta={estimate.theta}, phi={estimate.phi}, max prob={prob}"
        )
    return AuditoryInterest(theta=float(estimate.theta), phi=float(estimate.phi), probability=prob, t=float(t))
