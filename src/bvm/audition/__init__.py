"""Binaural audition: cochlear and binaural units and the Bayesian binaural sensor model (Fig. 6).

Pipeline: :func:`render_binaural` (or real ear signals) -> :class:`BinauralFrontEnd`
(gammatone filterbank, inner hair cells, Faller & Merimaa cues) -> :class:`BinauralCues` ->
:class:`BinauralSensorModel` (question 1: per-cell likelihood pair for the map; question 2:
P(S_C | Z) and the auditory direction of interest). The model is calibrated by
:func:`calibrate` from sources at known positions. :class:`DirectionTracker` integrates the
direction over blocks and head turns (a turn settles front-back).
"""

from bvm.audition.binaural import BinauralCues, BinauralFrontEnd, CueFrames
from bvm.audition.calibration import CalibrationPlan, calibrate, calibrate_default
from bvm.audition.cochlea import Cochlea, erb_space
from bvm.audition.config import AuditionConfig
from bvm.audition.model import BinauralSensorModel, MixtureSensorModel, SourceEstimate
from bvm.audition.synthesis import BinauralSource, add_sensor_noise, load_sound, render_binaural, render_mixture
from bvm.audition.tracker import DirectionTracker, TrackerConfig

__all__ = [
    "AuditionConfig",
    "BinauralCues",
    "BinauralFrontEnd",
    "BinauralSensorModel",
    "BinauralSource",
    "CalibrationPlan",
    "Cochlea",
    "CueFrames",
    "DirectionTracker",
    "MixtureSensorModel",
    "SourceEstimate",
    "TrackerConfig",
    "add_sensor_noise",
    "calibrate",
    "calibrate_default",
    "erb_space",
    "load_sound",
    "render_binaural",
    "render_mixture",
]
