"""``ExperimentConfig``: one closed-loop run of the simulated IMPEP head (defaults defined here only).

>>> cfg = ExperimentConfig(modality="audio", duration_s=5.0)
>>> cfg.modalities
('audition',)
>>> ExperimentConfig.from_dict(cfg.to_dict()) == cfg
True
>>> ExperimentConfig(loop=LoopConfig(gaze="entropy"), rate_hz=8.0).loop_config.rate_hz
8.0
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from typing import Any

from bvm.audition.config import AuditionConfig
from bvm.filter import FilterConfig
from bvm.grid import GridSpec
from bvm.loop.config import LoopConfig
from bvm.loop.crossmodal import CrossModalConfig
from bvm.sim.config import HRTF_CHOICES, MAX_RT60_S
from bvm._config_io import checked_kwargs

__all__ = ["ExperimentConfig", "MODALITY_CHOICES", "MODALITY_SETS", "EQUATION_SETS", "LOOP_FIELDS_SET_BY_EXPERIMENT"]

#: The paper's three re-enactments (Fig. 11 b-d): binaural only, stereovision only, fusion.
MODALITY_SETS: dict[str, tuple[str, ...]] = {
    "audio": ("audition",),
    "vision": ("vision",),
    "fused": ("vision", "audition"),
}
MODALITY_CHOICES = tuple(MODALITY_SETS)
#: ``"bvm"``: the models as this project runs them; ``"printed"``: the paper's equations as
#: printed where bvm departs from them (docs/design.md, "Departures from the printed equations").
EQUATION_SETS = ("bvm", "printed")
#: ``LoopConfig`` fields that the experiment sets from its own fields (loop field -> experiment field).
LOOP_FIELDS_SET_BY_EXPERIMENT: dict[str, str] = {
    "rate_hz": "rate_hz", "modalities": "modality", "egomotion": "egomotion",
    "min_fixation_s": "min_fixation_s", "occlusion_prior": "equations", "explain_away": "equations",
    "entropy_gaze": "equations",
}


@dataclass(frozen=True)
class ExperimentConfig:
    """What one run does.

    Parameters
    ----------
    scenario : str
        A scenario name shipped in ``scenarios/`` (``"single_speaker"``) or a path to a TOML file.
    modality : {"audio", "vision", "fused"}
    duration_s : float
        Simulated seconds (> 0).
    seed : int
        Seed of every random draw (sensor noise).
    rate_hz : float
        Map update rate; the paper's system ran at 6-10 Hz.
    vision_rate_hz : float
        Stereo frame rate (frames are rendered and matched only this often).
    audio_block_s : float
        Length of each binaural block handed to the front end (the window ends at the step).
    image_width_px, image_height_px : int or None
        Rendered image size; ``None`` keeps the scenario's camera (640 x 480 by default).
    snapshot_times_s : tuple of float
        Times at which the map is kept for the Fig. 11 renderings.
    min_fixation_s : float
        Dwell after each gaze shift before the entropy policy moves on (``LoopConfig``).
    fixation_exclusion_deg : float
        The gaze policy's "leave the current fixation" cone (``bvm.exploration`` rule 5), about
        half the camera's horizontal field of view.
    egomotion : bool
        Feed the simulated IMU through the vestibular filter and rotate the map (BVM.rotate).
    viewer_rate_hz : float or None
        Frames per second written to ``run.rrd`` for the rerun viewer (``pip install bvm[viewer]``);
        None writes no recording.
    grid : GridSpec
        The map's grid (the paper's 324,000 cells by default).
    equations : {"bvm", "printed"}
        :data:`EQUATION_SETS`. ``"printed"`` runs eq. 5 with a uniform velocity prior and the
        marginal prediction, Fig. 6 with the broad density for "no source" and no elevation
        limit, eq. 10 with one ``sigma_min`` at every distance and the occlusion model with its
        fixed prior ``u`` for every cell and audition's evidence kept where vision ranges a surface
        (``explain_away="off"``), and the entropy policy moving the head with audition alone
        (``entropy_gaze="always"``; the comparison baseline of ``benchmarks/bench_memory.py``).
    filter : FilterConfig or None
        The Bayesian Occupancy Filter's parameters; None: the equation set's (``FilterConfig()``,
        the still velocity prior and joint prediction chosen by measurement, or
        ``FilterConfig.paper_literal()`` for ``"printed"``).
    loop : LoopConfig or None
        The loop's other options (``fuse``, ``max_age_s``, ``gaze``, ``audio_gaze_threshold``,
        ``inhibition_deg``, ``inhibition_s``); None: ``LoopConfig``'s. The fields of
        :data:`LOOP_FIELDS_SET_BY_EXPERIMENT` come from this config's own fields
        (:attr:`loop_config`) and must stay at ``LoopConfig``'s defaults here.
    audition : AuditionConfig or None
        The binaural front end's and model's options; None: the calibrated model's, with the
        simulated head's detection level (:func:`bvm.experiment.models.run_audition_config`).
        Options the calibration depends on recalibrate the model once, cached
        (:func:`bvm.experiment.models.run_binaural_model`).
    ears_hrtf : str or None
        The simulated ears' head-related impulse responses, one of ``bvm.sim.config.HRTF_CHOICES``
        (the robot's head), replacing the scenario's ``sim.ears.hrtf``; None: the scenario's.
    room_rt60_s : float or None
        The reverberation time of the simulated room, seconds (``bvm.sim.config.EarConfig.rt60_s``:
        0 anechoic, at most ``bvm.sim.config.MAX_RT60_S``), replacing the scenario's; None: the
        scenario's.
    audition_head : str or None
        The head the binaural model was calibrated on, one of ``bvm.sim.config.HRTF_CHOICES``
        (only ``"qu_kemar_3m"`` ships a model; the others are calibrated once and cached); None:
        the simulated ears' own head. Another head than
        the scenario's ``sim.ears.hrtf`` is a robot whose head the model was not calibrated on.
    crossmodal : CrossModalConfig or None
        Vision labels the blocks of the talker it ranges and the loop refits the binaural model
        to the head it runs on (:mod:`bvm.loop.crossmodal`; ``modality="fused"`` only); None: the
        model stays as calibrated.
    """

    scenario: str = "single_speaker"
    modality: str = "fused"
    duration_s: float = 30.0
    seed: int = 0
    rate_hz: float = 10.0
    vision_rate_hz: float = 5.0
    audio_block_s: float = 0.2
    image_width_px: int | None = 320
    image_height_px: int | None = 240
    snapshot_times_s: tuple[float, ...] = (1.5, 5.0, 12.0, 30.0)
    min_fixation_s: float = 0.3
    fixation_exclusion_deg: float = 25.0
    egomotion: bool = True
    viewer_rate_hz: float | None = None
    grid: GridSpec = GridSpec()
    equations: str = "bvm"
    filter: FilterConfig | None = None
    loop: LoopConfig | None = None
    audition: AuditionConfig | None = None
    ears_hrtf: str | None = None
    room_rt60_s: float | None = None
    audition_head: str | None = None
    crossmodal: CrossModalConfig | None = None

    def __post_init__(self) -> None:
        if self.modality not in MODALITY_SETS:
            raise ValueError(f"modality must be one of {MODALITY_CHOICES}, got {self.modality!r}")
        for name in ("duration_s", "rate_hz", "vision_rate_hz", "audio_block_s"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
            object.__setattr__(self, name, float(v))
        if isinstance(self.seed, bool) or not isinstance(self.seed, int):
            raise TypeError(f"seed must be an integer, got {self.seed!r}")
        if (self.image_width_px is None) != (self.image_height_px is None):
            raise ValueError("give both image_width_px and image_height_px, or neither")
        for name in ("image_width_px", "image_height_px"):
            v = getattr(self, name)
            if v is not None and (isinstance(v, bool) or not isinstance(v, int) or v < 16):
                raise ValueError(f"{name} must be an integer >= 16 pixels, got {v!r}")
        times = tuple(float(t) for t in self.snapshot_times_s)
        if any(not (math.isfinite(t) and t >= 0) for t in times):
            raise ValueError(f"snapshot_times_s must be times >= 0 s, got {self.snapshot_times_s}")
        object.__setattr__(self, "snapshot_times_s", times)
        v = self.viewer_rate_hz
        if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0)):
            raise ValueError(f"viewer_rate_hz must be a rate > 0 Hz or None, got {v!r}")
        if not isinstance(self.grid, GridSpec):
            raise TypeError(f"grid must be a GridSpec, got {type(self.grid).__name__}")
        if self.equations not in EQUATION_SETS:
            raise ValueError(f"equations must be one of {EQUATION_SETS}, got {self.equations!r}")
        if self.filter is not None and not isinstance(self.filter, FilterConfig):
            raise TypeError(f"filter must be a FilterConfig or None, got {type(self.filter).__name__}")
        if self.loop is not None:
            if not isinstance(self.loop, LoopConfig):
                raise TypeError(f"loop must be a LoopConfig or None, got {type(self.loop).__name__}")
            default = LoopConfig()
            for name, own in LOOP_FIELDS_SET_BY_EXPERIMENT.items():
                if getattr(self.loop, name) != getattr(default, name):
                    raise ValueError(f"loop.{name} is set by the experiment's {own!r}; set that instead "
                                     f"(leave loop.{name} at {getattr(default, name)!r})")
        if self.audition is not None and not isinstance(self.audition, AuditionConfig):
            raise TypeError(f"audition must be an AuditionConfig or None, got {type(self.audition).__name__}")
        for name in ("ears_hrtf", "audition_head"):
            if getattr(self, name) is not None and getattr(self, name) not in HRTF_CHOICES:
                raise ValueError(f"{name} must be one of {HRTF_CHOICES} or None, got {getattr(self, name)!r}")
        v = self.room_rt60_s
        if v is not None:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and 0 <= v <= MAX_RT60_S):
                raise ValueError(f"room_rt60_s must be a reverberation time in [0, {MAX_RT60_S}] s or None, got {v!r}")
            object.__setattr__(self, "room_rt60_s", float(v))
        if self.crossmodal is not None:
            if not isinstance(self.crossmodal, CrossModalConfig):
                raise TypeError(f"crossmodal must be a CrossModalConfig or None, got {type(self.crossmodal).__name__}")
            if self.modality != "fused":
                raise ValueError(f"crossmodal (vision labelling audition) needs modality 'fused', got {self.modality!r}")

    @property
    def modalities(self) -> tuple[str, ...]:
        """The loop's modality names for this run (``bvm.loop.LoopConfig.modalities``)."""
        return MODALITY_SETS[self.modality]

    @property
    def filter_config(self) -> FilterConfig:
        """The filter's parameters as used: :attr:`filter`, or the equation set's default."""
        if self.filter is not None:
            return self.filter
        return FilterConfig.paper_literal() if self.equations == "printed" else FilterConfig()

    @property
    def loop_config(self) -> LoopConfig:
        """The loop's options as used: :attr:`loop` with the fields this config sets itself."""
        return replace(LoopConfig() if self.loop is None else self.loop, rate_hz=self.rate_hz,
                       modalities=self.modalities, egomotion=self.egomotion, min_fixation_s=self.min_fixation_s,
                       occlusion_prior="fixed" if self.equations == "printed" else "map",
                       explain_away="off" if self.equations == "printed" else "vision",
                       entropy_gaze="always" if self.equations == "printed" else "with_vision")

    @property
    def n_steps(self) -> int:
        return int(round(self.duration_s * self.rate_hz))

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["grid"] = self.grid.to_dict()
        for name in ("filter", "loop", "audition", "crossmodal"):
            sub = getattr(self, name)
            d[name] = None if sub is None else sub.to_dict()
        d["snapshot_times_s"] = list(self.snapshot_times_s)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "ExperimentConfig":
        return cls(**checked_kwargs(cls, d))
