"""Per-step diagnostics of the perception loop (frozen records, saved next to a run's results)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from typing import Any

__all__ = ["StageTimings", "StepDiagnostics", "RunResult", "STAGES"]

#: The stages of one step, in execution order (see :class:`bvm.loop.PerceptionLoop`).
STAGES = (
    "poll", "rotate", "vision", "audition", "filter",
    "span", "gradient", "policy", "command",
)


@dataclass(frozen=True)
class StageTimings:
    """Compute time of each stage of one step, seconds (``time.perf_counter``, not the loop clock).

    ``vision`` and ``audition`` are the sensor front ends (likelihood computation);
    ``filter`` is prediction + update, with the entropy (eq. 12) and the information gain
    computed in the same pass. The loop's own overhead is :attr:`overhead_s`
    (everything but the front ends).
    """

    poll: float = 0.0
    rotate: float = 0.0
    vision: float = 0.0
    audition: float = 0.0
    filter: float = 0.0
    span: float = 0.0
    gradient: float = 0.0
    policy: float = 0.0
    command: float = 0.0

    @property
    def total_s(self) -> float:
        return sum(getattr(self, s) for s in STAGES)

    @property
    def overhead_s(self) -> float:
        return self.total_s - self.vision - self.audition


@dataclass(frozen=True)
class StepDiagnostics:
    """What one step did.

    Attributes
    ----------
    step : int
        Step index ``k`` (0-based).
    t : float
        The step's scheduled time ``t0 + k / rate_hz`` on the loop clock (seconds); the step
        fuses readings stamped in ``]t - max_age_s, t]`` not used before.
    started : float
        Loop-clock time when the step actually began (``started - t`` is its lateness).
    sensors : tuple of str
        Modalities whose likelihoods entered the update (``"vision"``, ``"audition"``),
        plus ``"inertial"`` when a rotation increment was applied.
    n_readings : tuple of (str, int)
        Readings used per modality (vision, audition, inertial).
    n_stale : tuple of (str, int)
        Readings dropped as older than ``max_age_s`` per modality.
    rotation : (float, float)
        ``(d_theta, d_phi)`` passed to ``BVM.rotate`` (radians).
    information_gain : float
        Mean KL divergence of the updated cells over this step (nats).
    span : float
        Exploration span after this step, in [0, 1] (accumulated: it never decreases).
    retained_span : float
        Retained span after this step, in [0, 1]: the share of directions (same weighting)
        whose line of sight holds a cell with ``|P(O=1) - 1/2| > 0.3`` now
        (:func:`bvm.exploration.retained_columns`); it falls when the map forgets.
    heading : (float, float)
        Head (pan, tilt) at the step (radians), used for the policy and default ``R_EH``.
    gaze : (float, float)
        Commanded (pan, tilt) (radians; NaN when the gaze is fixed).
    gaze_source : str
        ``"entropy"``, ``"audition"``, ``"verify"`` (an only-heard direction), ``"hold"`` (fixating
        after a shift) or ``"none"``.
    target_index : tuple of int
        The entropy policy's winning cell ``(rho, theta, phi)`` (``(-1, -1, -1)`` when the gaze is fixed).
    timings : StageTimings
    retracted_cells : int
        Cells whose auditory evidence this step took back because vision ranged a surface in
        their direction (``LoopConfig.explain_away``, :mod:`bvm.loop.evidence`).
    audio_labels : int
        Blocks of this step that vision labelled for the audition adapter (:mod:`bvm.loop.crossmodal`).
    audio_refit : bool
        Whether the adapter refitted the binaural model in this step (heard through from the next).
    """

    step: int
    t: float
    started: float
    sensors: tuple[str, ...]
    n_readings: tuple[tuple[str, int], ...]
    n_stale: tuple[tuple[str, int], ...]
    rotation: tuple[float, float]
    information_gain: float
    span: float
    retained_span: float
    heading: tuple[float, float]
    gaze: tuple[float, float]
    gaze_source: str
    target_index: tuple[int, int, int]
    timings: StageTimings
    retracted_cells: int = 0
    audio_labels: int = 0
    audio_refit: bool = False

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["n_readings"] = dict(self.n_readings)
        d["n_stale"] = dict(self.n_stale)
        d["timings"] = {f.name: getattr(self.timings, f.name) for f in fields(StageTimings)}
        return d


@dataclass(frozen=True)
class RunResult:
    """What :meth:`PerceptionLoop.run` returns: the diagnostics of the steps it completed.

    ``interrupted`` is True when the run stopped on Ctrl-C (KeyboardInterrupt); the map then
    holds the state after the last completed stage and ``diagnostics`` every completed step.
    """

    diagnostics: tuple[StepDiagnostics, ...]
    interrupted: bool
