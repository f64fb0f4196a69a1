"""The perception-action loop over ``typing.Protocol`` interfaces (paper sections II-B.3, IV).

See :mod:`bvm.loop.runner` for the order of a step, :mod:`bvm.loop.attention` for the gaze
arbitration and :mod:`bvm.loop.interfaces` for what sensors, models, head and clock provide.
"""

from bvm.loop.attention import AttentionMemory, GazeDecision, arbitrate, auditory_interest
from bvm.loop.crossmodal import CrossModalAdapter, CrossModalConfig, visual_label
from bvm.loop.config import FUSE_MODES, GAZE_MODES, MODALITIES, LoopConfig
from bvm.loop.diagnostics import STAGES, RunResult, StageTimings, StepDiagnostics
from bvm.loop.egomotion import VestibularEgomotion
from bvm.loop.interfaces import (
    AudioSource,
    AuditionModel,
    AuditoryInterest,
    BinauralFrame,
    Clock,
    Egomotion,
    Head,
    HeadPose,
    InertialSample,
    InertialSource,
    LikelihoodFrame,
    SourcePosterior,
    StereoFrame,
    VisionModel,
    VisionSource,
)
from bvm.loop.runner import OccupancyMap, PerceptionLoop
from bvm.loop.timing import FakeClock, MeasurementBuffer, MonotonicClock, ReplaySource

__all__ = [
    "AttentionMemory", "GazeDecision", "arbitrate", "auditory_interest",
    "FUSE_MODES", "GAZE_MODES", "MODALITIES", "LoopConfig", "CrossModalAdapter", "CrossModalConfig", "visual_label",
    "STAGES", "RunResult", "StageTimings", "StepDiagnostics",
    "AudioSource", "AuditionModel", "AuditoryInterest", "BinauralFrame", "Clock", "Egomotion", "Head",
    "HeadPose", "InertialSample", "InertialSource", "LikelihoodFrame", "SourcePosterior", "StereoFrame", "VisionModel",
    "VisionSource", "OccupancyMap", "PerceptionLoop",
    "FakeClock", "MeasurementBuffer", "MonotonicClock", "ReplaySource", "VestibularEgomotion",
]
