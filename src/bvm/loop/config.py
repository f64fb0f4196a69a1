"""``LoopConfig``: the perception loop's options (defaults defined here only).

>>> cfg = LoopConfig(rate_hz=8.0, modalities=("audition",))
>>> cfg.period_s, cfg.modalities
(0.125, ('audition',))
>>> LoopConfig.from_dict(cfg.to_dict()) == cfg
True
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any
from bvm._config_io import checked_kwargs

__all__ = ["LoopConfig", "MODALITIES", "FUSE_MODES", "GAZE_MODES", "ENTROPY_GAZE", "OCCLUSION_PRIORS", "EXPLAIN_AWAY",
           "VERIFY_HEARD", "VERIFY_MIN_LOG_RATIO"]

#: Modalities that contribute likelihoods (the inertial stream is ``egomotion``).
MODALITIES = ("vision", "audition")
#: How several readings of one modality within a step are fused.
FUSE_MODES = ("all", "latest")
#: ``"explore"``: entropy policy plus auditory attention; ``"entropy"``: entropy only;
#: ``"fixed"``: the head is never commanded.
GAZE_MODES = ("explore", "entropy", "fixed")
#: When the entropy policy may move the head: ``"with_vision"``, only when vision is among the
#: modalities (the policy points the camera's field of view at uncertain regions; audition hears
#: every direction from any pose, so with audition alone a shift informs nothing new and costs
#: the blocks heard during it, which saccadic suppression drops); ``"always"``: whatever the
#: modalities (the paper's). Auditory attention may move the head in both.
ENTROPY_GAZE = ("with_vision", "always")
#: ``"map"``: the vision model integrates the occluding / occluded cells of each ray over the
#: map's current occupancy; ``"fixed"``: over the model's constant prior (Yguel et al.).
OCCLUSION_PRIORS = ("map", "fixed")
#: ``"vision"``: a surface vision ranges in a direction explains audition's evidence there, which
#: the loop takes back from the column's other cells (:mod:`bvm.loop.evidence`); ``"off"``: the
#: cells keep every block's evidence (the paper's independent cells).
EXPLAIN_AWAY = ("vision", "off")
#: Whether the head also turns to verify what it has only heard (:mod:`bvm.loop.attention`):
#: "unseen" looks at the direction audition has raised most among those no camera frame has
#: covered, once the raise reaches ``verify_min_log_ratio``; "off" never does.
VERIFY_HEARD = ("unseen", "off")
#: Default ``verify_min_log_ratio`` (nats): a raise that takes a cell from even odds to P = 0.9.
VERIFY_MIN_LOG_RATIO = math.log(9.0)


@dataclass(frozen=True)
class LoopConfig:
    """Options of :class:`bvm.loop.PerceptionLoop`.

    Parameters
    ----------
    rate_hz : float
        Map update rate; step ``k`` is due at ``t0 + k / rate_hz`` seconds.
    modalities : tuple of {"vision", "audition"}
        Modalities that may contribute (audio-only, vision-only, fused); others are ignored.
    egomotion : bool
        Apply the vestibular rotation increment (``BVM.rotate``) before each prediction.
    fuse : {"all", "latest"}
        Within one step, multiply the likelihoods of all of a modality's readings, or use
        only its latest one.
    max_age_s : float
        Readings older than this at their step are dropped as stale (never waited for).
    gaze : {"explore", "entropy", "fixed"}
        Gaze arbitration (see :mod:`bvm.loop.attention`).
    audio_gaze_threshold : float
        Smallest posterior ``P(S_C = 1 | Z, C)`` of the auditory MAP direction that takes the gaze.
    inhibition_deg, inhibition_s : float
        Inhibition of return: an auditory direction within ``inhibition_deg`` of one
        attended less than ``inhibition_s`` seconds ago does not take the gaze again.
    min_fixation_s : float
        Dwell after each gaze shift, seconds (>= 0; 0 = none): the entropy policy holds the
        last command for its travel time plus this (see :mod:`bvm.loop.attention`).
    entropy_gaze : {"with_vision", "always"}
        When the entropy policy may move the head (:data:`ENTROPY_GAZE`); without it, under
        ``"explore"`` the head turns to sounds and holds between them, under ``"entropy"`` it holds.
    occlusion_prior : {"map", "fixed"}
        Prior occupancy of the other cells along a stereo ray (:data:`OCCLUSION_PRIORS`).
    explain_away : {"vision", "off"}
        Whether vision's ranged surfaces explain audition's evidence away from the other cells
        of their directions (:data:`EXPLAIN_AWAY`, :mod:`bvm.loop.evidence`).
    verify_heard : {"unseen", "off"}
        With vision explaining audition away and the entropy policy on, whether the head turns
        to look at a direction it has only heard (:data:`VERIFY_HEARD`).
    verify_min_log_ratio : float
        Log-ratio (nats, > 0) that audition must have given a direction's most raised cell
        before the head goes to verify it (default :data:`VERIFY_MIN_LOG_RATIO`).
    """

    rate_hz: float = 10.0
    modalities: tuple[str, ...] = MODALITIES
    egomotion: bool = True
    fuse: str = "all"
    max_age_s: float = 0.5
    gaze: str = "explore"
    audio_gaze_threshold: float = 0.5
    inhibition_deg: float = 10.0
    inhibition_s: float = 5.0
    min_fixation_s: float = 0.0
    entropy_gaze: str = "with_vision"
    occlusion_prior: str = "map"
    explain_away: str = "vision"
    verify_heard: str = "unseen"
    verify_min_log_ratio: float = VERIFY_MIN_LOG_RATIO

    def __post_init__(self) -> None:
        rate = float(self.rate_hz)
        if not (math.isfinite(rate) and rate > 0):
            raise ValueError(f"rate_hz must be a positive finite rate, got {self.rate_hz}")
        object.__setattr__(self, "rate_hz", rate)
        mods = (self.modalities,) if isinstance(self.modalities, str) else tuple(self.modalities)
        bad = [m for m in mods if m not in MODALITIES]
        if bad:
            raise ValueError(f"modalities must be a subset of {MODALITIES}, got {bad}")
        # Canonical order, no duplicates, so that equal configs compare equal.
        object.__setattr__(self, "modalities", tuple(m for m in MODALITIES if m in mods))
        if not isinstance(self.egomotion, bool):
            raise TypeError(f"egomotion must be True or False, got {self.egomotion!r}")
        for name, allowed in (("fuse", FUSE_MODES), ("gaze", GAZE_MODES), ("occlusion_prior", OCCLUSION_PRIORS),
                              ("explain_away", EXPLAIN_AWAY), ("entropy_gaze", ENTROPY_GAZE),
                              ("verify_heard", VERIFY_HEARD)):
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name} must be one of {allowed}, got {getattr(self, name)!r}")
        for name in ("max_age_s", "inhibition_s"):
            v = float(getattr(self, name))
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive number of seconds, got {v}")
        if not 0.0 <= float(self.audio_gaze_threshold) <= 1.0:
            raise ValueError(f"audio_gaze_threshold must be a probability in [0, 1], got {self.audio_gaze_threshold}")
        if not (math.isfinite(float(self.min_fixation_s)) and float(self.min_fixation_s) >= 0.0):
            raise ValueError(f"min_fixation_s must be a number of seconds >= 0, got {self.min_fixation_s}")
        if not (math.isfinite(float(self.verify_min_log_ratio)) and float(self.verify_min_log_ratio) > 0.0):
            raise ValueError(f"verify_min_log_ratio must be a log-ratio > 0 nats, got {self.verify_min_log_ratio}")
        if not 0.0 <= float(self.inhibition_deg) <= 180.0:
            raise ValueError(f"inhibition_deg must lie in [0, 180] degrees, got {self.inhibition_deg}")

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz

    @property
    def entropy_policy_on(self) -> bool:
        """Whether the entropy policy chooses gazes (``gaze`` and :attr:`entropy_gaze` with the modalities).

        >>> LoopConfig(modalities=("audition",)).entropy_policy_on, LoopConfig().entropy_policy_on
        (False, True)
        """
        if self.gaze not in ("explore", "entropy"):
            return False
        return self.entropy_gaze == "always" or "vision" in self.modalities

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["modalities"] = list(self.modalities)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "LoopConfig":
        return cls(**checked_kwargs(cls, d))
