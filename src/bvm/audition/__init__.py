"""Binaural audition: cochlear and binaural units and the Bayesian binaural sensor model (Fig. 6).

Pipeline: :func:`render_binaural` (or real ear signals) -> :class:`BinauralFrontEnd`
(gammatone filterbank, inner hair cells, Faller & Merimaa cues) -> :class:`BinauralCues` ->
:class:`BinauralSensorModel` (question 1: per-cell likelihood pair for the map; question 2:
P(S_C | Z) and the auditory direction of interest). The model is calibrated by
:func:`calibrate` from sources at known positions. :class:`DirectionTracker` integrates the
direction over blocks and head turns (a turn settles front-back). :func:`fit_adaptation` and
:func:`adapt_model` fit a model to the head it runs on from blocks of known direction.
"""

from bvm.audition.adaptation import AdaptationConfig, HeadAdaptation, adapt_model, fit_adaptation
from bvm.audition.binaural import BinauralCues, BinauralFrontEnd, CueFrames
from bvm.audition.calibration import CalibrationPlan, calibrate, calibrate_default
from bvm.audition.cochlea import Cochlea, erb_space
from bvm.audition.config import AuditionConfig
from bvm.audition.model import BinauralSensorModel, MixtureSensorModel, SourceEstimate
from bvm.audition.synthesis import (BinauralSource, add_sensor_noise, load_binaural, load_sound, render_binaural,
                                    render_mixture)
from bvm.audition.tracker import WANDERING_TRACKER, DirectionTracker, TrackerConfig

__all__ = [
    "AdaptationConfig",
    "AuditionConfig",
    "BinauralCues",
    "BinauralFrontEnd",
    "BinauralSensorModel",
    "BinauralSource",
    "CalibrationPlan",
    "Cochlea",
    "CueFrames",
    "DirectionTracker",
    "HeadAdaptation",
    "MixtureSensorModel",
    "SourceEstimate",
    "TrackerConfig",
    "WANDERING_TRACKER",
    "adapt_model",
    "add_sensor_noise",
    "calibrate",
    "calibrate_default",
    "erb_space",
    "fit_adaptation",
    "load_binaural",
    "load_sound",
    "render_binaural",
    "render_mixture",
]
