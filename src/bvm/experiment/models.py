"""The sensor models a simulated run uses, calibrated for the simulated head.

- Vision: the occlusion-aware model of the rendered pair's intrinsics; ``sigma_min`` from a
  reprojection error of :data:`SIM_REPROJECTION_ERROR_PX` at the map's reach (paper III-C:
  "taken as being equal to the maximum error exhibited by the stereovision system").
- Audition: the binaural model calibrated on the *same* HRIR set the simulated ears render
  with (the paper calibrated its own head), from speech of a different talker than the
  scenarios play (CMU ARCTIC "axb" sentences; the scenarios play "aew"). Calibration takes a
  minute or two, so the model is written once to :func:`calibration_path` and read back after.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from dataclasses import fields, replace
from functools import lru_cache
from pathlib import Path

import numpy as np

from bvm.audition import AuditionConfig, BinauralSensorModel, CalibrationPlan, load_sound
from bvm.datasets import data_dir, data_path
from bvm.experiment.config import EQUATION_SETS
from bvm.hrtf import HRIRSet
from bvm.grid import GridSpec
from bvm.sim.config import EarConfig
from bvm.vision import MatcherConfig, StereoCamera, VisionConfig
from bvm.vision.calibration import sigma_min_from_reprojection

__all__ = ["SIM_REPROJECTION_ERROR_PX", "CALIBRATION_SOUNDS", "vision_config", "front_end_config", "matcher_config", "binaural_model", "calibration_path",
           "shipped_calibration_path", "calibrate_sim_model", "sim_calibration_plan", "SIM_AUDIO_BLOCK_S",
           "RUN_TIME_AUDITION_FIELDS", "run_audition_config", "run_binaural_model", "SIM_MIN_CUES",
           "SIM_MAX_ITD_MISFIT_SD"]

#: Largest stereo error of the simulated pair in pixels (sub-pixel SGBM on rendered images).
SIM_REPROJECTION_ERROR_PX = 0.5
#: Binaural block handed to the front end online and in calibration, seconds.
SIM_AUDIO_BLOCK_S = 0.2
#: Sound detection threshold of the simulated head, dB re 1 Pa at the ear (about 44 dB SPL): the
#: rooms' ambient noise (40 dB SPL at 2.4 m) stays below it, speech and noise bursts exceed it.
SIM_DETECTION_LEVEL_DBFS = -50.0
#: Fewest selected cues in a block the simulator's runs use (bvm equations): from this count on,
#: at most 10 % of the blocks of each octave of cue counts localise more than 25 deg off, on the
#: calibration talker at azimuths between the calibration sites (``benchmarks/bench_audition_gate.py``,
#: :func:`bvm.audition.reliability.min_reliable_cues`). Fewer cues are often front-back mirrored.
SIM_MIN_CUES = 69
#: The ITD-misfit gate derived for the simulator's model, standard deviations: the 99.9th percentile
#: of single-source blocks of the calibration talker at azimuths between the calibration sites
#: (``benchmarks/bench_audition_gate.py``), so that one source's block is refused once in a
#: thousand; a block beyond it is explained by no single direction (two talkers at once). Not on by
#: default (measured in the README): a run selects it with ``audition.max_itd_misfit_sd``.
SIM_MAX_ITD_MISFIT_SD = 3.3
#: Azimuth step of the calibration sites on the measured set, degrees.
SITE_STEP_DEG = 2
#: Speech used to calibrate the binaural model (held out from every scenario).
CALIBRATION_SOUNDS = ("cmu_arctic_us_axb_a0004.wav", "cmu_arctic_us_axb_a0005.wav", "cmu_arctic_us_axb_a0006.wav")
#: ``AuditionConfig`` fields a run may change without recalibrating: the online detection gates
#: (the calibration's clean sounds pass its own, as the simulated head's detection level does
#: today) and how the model uses the table. Any other field recalibrates (:func:`run_binaural_model`).
RUN_TIME_AUDITION_FIELDS = ("detection_level_dbfs", "min_cues", "noise_floor_margin_db", "noise_floor_rise_db_per_s",
                            "min_active_frames", "max_clipped_fraction", "max_log_ratio", "floor_at_broad",
                            "no_source_density", "elevation_margin_deg", "neck_elevation_limit_deg",
                            "max_itd_misfit_sd")
#: Extra disparity search range beyond the nearest map distance (a share of it).
_DISPARITY_MARGIN = 0.1
#: OpenCV SGBM searches disparities in multiples of 16 pixels.
_SGBM_STEP = 16
#: Where calibrated models are cached; override with $BVM_CACHE_DIR.
_CACHE_ENV = "BVM_CACHE_DIR"


def vision_config(spec: GridSpec, camera: StereoCamera, *, equations: str = "bvm",
                  reprojection_error_px: float = SIM_REPROJECTION_ERROR_PX) -> VisionConfig:
    """The vision model's options for ``camera`` on ``spec``: ``sigma_min`` at the map's reach (from the
    pair's largest disparity error, pixels), scaled with the square of the measured distance nearer
    in (``sigma_reference_m``), or, with ``equations="printed"``, the same ``sigma_min`` at every
    distance (eq. 10 as printed)."""
    _check_equations(equations)
    sigma = sigma_min_from_reprojection(camera, reprojection_error_px, rho_m=spec.rho_max)
    return VisionConfig(sigma_min_m=sigma, sigma_reference_m=None if equations == "printed" else spec.rho_max)


def _check_equations(equations: str) -> None:
    if equations not in EQUATION_SETS:
        raise ValueError(f"equations must be one of {EQUATION_SETS}, got {equations!r}")


def matcher_config(spec: GridSpec, camera: StereoCamera) -> MatcherConfig:
    """SGBM options whose disparity range covers the map from ``rho_min`` outward (``d = f b / Z``)."""
    d_max = camera.focal_px * camera.baseline_m / spec.rho_min
    n = int(math.ceil(d_max * (1.0 + _DISPARITY_MARGIN) / _SGBM_STEP)) * _SGBM_STEP
    return MatcherConfig(num_disparities=max(_SGBM_STEP, n))


def front_end_config(model: BinauralSensorModel) -> AuditionConfig:
    """The front end's options: the model's, with the simulated head's detection threshold."""
    return replace(model.config, detection_level_dbfs=SIM_DETECTION_LEVEL_DBFS)


def sim_calibration_plan(block_s: float = SIM_AUDIO_BLOCK_S) -> CalibrationPlan:
    """The calibration plan of the simulated head: blocks as long as the online ones."""
    return CalibrationPlan(block_s=block_s, max_blocks_per_sound=3)


def calibrate_sim_model(ears: EarConfig, *, progress: bool = True,
                        config: AuditionConfig | None = None) -> BinauralSensorModel:
    """Calibrate the binaural model on the HRIRs of ``ears`` every :data:`SITE_STEP_DEG` degrees
    (with ``config``'s front end; None: ``AuditionConfig()``)."""
    from bvm.sim.ears import load_hrirs

    source = load_hrirs(ears.hrtf, ears.sphere_radius_m)
    if isinstance(source, HRIRSet):
        deg = np.rint(np.degrees(source.azimuth)).astype(int)
        source = source.subset(deg % SITE_STEP_DEG == 0)
    sounds = [load_sound(data_path("sounds", name)) for name in CALIBRATION_SOUNDS]
    return BinauralSensorModel.calibrate(source, sounds, config=config, plan=sim_calibration_plan(), progress=progress)


def _model_name(ears: EarConfig) -> str:
    return f"binaural_{ears.hrtf}" if ears.hrtf != "sphere" else f"binaural_sphere_{ears.sphere_radius_m:g}m"


def shipped_calibration_path(ears: EarConfig) -> Path:
    """Where the repository ships the calibrated model (``data/calibration/``)."""
    return data_dir() / "calibration" / f"{_model_name(ears)}.npz"


def calibration_path(ears: EarConfig) -> Path:
    """Cache file for a model calibrated on the fly (when none is shipped)."""
    root = Path(os.environ.get(_CACHE_ENV, Path.home() / ".cache" / "bvm"))
    return root / f"{_model_name(ears)}.npz"


@lru_cache(maxsize=4)
def binaural_model(ears: EarConfig, *, progress: bool = True, equations: str = "bvm") -> BinauralSensorModel:
    """The binaural model of the simulated ``ears``: shipped, cached, or calibrated now (and cached).

    ``equations="printed"``: Fig. 6 as printed for question 1, the broad density for "no source"
    and no elevation limit (docs/design.md, "Departures from the printed equations"), with the
    calibration's cue gate; ``"bvm"``: the gate :data:`SIM_MIN_CUES`.
    """
    _check_equations(equations)
    model = _calibrated_model(ears, progress=progress)
    if equations == "printed":
        return replace(model, config=replace(model.config, no_source_density="broad", elevation_margin_deg=180.0,
                                             neck_elevation_limit_deg=90.0))
    return replace(model, config=replace(model.config, min_cues=SIM_MIN_CUES))


def run_audition_config(audition: AuditionConfig | None, ears: EarConfig, *, equations: str = "bvm") -> AuditionConfig:
    """The audition options of a run (``ExperimentConfig.audition``): ``audition``, or the
    calibrated model's for ``equations`` with the simulated head's detection level."""
    if audition is not None:
        return audition
    return front_end_config(binaural_model(ears, progress=False, equations=equations))


def run_binaural_model(audition: AuditionConfig | None, ears: EarConfig, *, equations: str = "bvm",
                       progress: bool = True) -> BinauralSensorModel:
    """The binaural model of a run: :func:`binaural_model`, with ``audition``'s options when given.

    When ``audition`` differs from the calibrated model's options in a field outside
    :data:`RUN_TIME_AUDITION_FIELDS` (e.g. ``n_bands``), the model is calibrated with it (the
    run-time fields at the calibration's values) once and cached beside :func:`calibration_path`.
    """
    model = binaural_model(ears, progress=progress, equations=equations)
    if audition is None:
        return model
    keep = {name: getattr(model.config, name) for name in RUN_TIME_AUDITION_FIELDS}
    calibration = replace(audition, **keep)
    if calibration != replace(model.config, **keep):
        base = _calibrated_model(ears, progress=progress)
        calibration = replace(audition, **{name: getattr(base.config, name) for name in RUN_TIME_AUDITION_FIELDS})
        model = _calibrated_model(ears, progress=progress, config=calibration)
    return replace(model, config=audition)


def _config_tag(config: AuditionConfig) -> str:
    """A short stable name of a calibration's options (for its cache file)."""
    text = json.dumps({f.name: getattr(config, f.name) for f in fields(config)}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def _calibrated_model(ears: EarConfig, *, progress: bool, config: AuditionConfig | None = None) -> BinauralSensorModel:
    if config is not None:
        path = calibration_path(ears).with_name(f"{_model_name(ears)}_{_config_tag(config)}.npz")
        if path.is_file():
            return BinauralSensorModel.load(path)
        return _calibrate_and_cache(ears, path, progress=progress, config=config)
    for path in (shipped_calibration_path(ears), calibration_path(ears)):
        if path.is_file():
            return BinauralSensorModel.load(path)
    return _calibrate_and_cache(ears, calibration_path(ears), progress=progress, config=None)


def _calibrate_and_cache(ears: EarConfig, path: Path, *, progress: bool, config: AuditionConfig | None
                         ) -> BinauralSensorModel:
    model = calibrate_sim_model(ears, progress=progress, config=config)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(f".{os.getpid()}.tmp.npz")  # concurrent calibrations never share a file
    model.save(tmp)
    os.replace(tmp, path)
    return model


def main() -> None:  # pragma: no cover - regenerates the shipped file
    """``python -m bvm.experiment.models``: rewrite ``data/calibration/binaural_<hrtf>.npz``."""
    ears = EarConfig()
    path = shipped_calibration_path(ears)
    path.parent.mkdir(parents=True, exist_ok=True)
    calibrate_sim_model(ears).save(path)
    print(f"wrote {path}")


if __name__ == "__main__":  # pragma: no cover
    main()
