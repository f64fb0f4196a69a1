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

import math
import os
from dataclasses import replace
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
           "shipped_calibration_path", "calibrate_sim_model", "sim_calibration_plan", "SIM_AUDIO_BLOCK_S"]

#: Largest stereo error of the simulated pair in pixels (sub-pixel SGBM on rendered images).
SIM_REPROJECTION_ERROR_PX = 0.5
#: Binaural block handed to the front end online and in calibration, seconds.
SIM_AUDIO_BLOCK_S = 0.2
#: Sound detection threshold of the simulated head, dB re 1 Pa at the ear (about 44 dB SPL): the
#: rooms' ambient noise (40 dB SPL at 2.4 m) stays below it, speech and noise bursts exceed it.
SIM_DETECTION_LEVEL_DBFS = -50.0
#: Azimuth step of the calibration sites on the measured set, degrees.
SITE_STEP_DEG = 2
#: Speech used to calibrate the binaural model (held out from every scenario).
CALIBRATION_SOUNDS = ("cmu_arctic_us_axb_a0004.wav", "cmu_arctic_us_axb_a0005.wav", "cmu_arctic_us_axb_a0006.wav")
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


def calibrate_sim_model(ears: EarConfig, *, progress: bool = True) -> BinauralSensorModel:
    """Calibrate the binaural model on the HRIRs of ``ears`` every :data:`SITE_STEP_DEG` degrees."""
    from bvm.sim.ears import load_hrirs

    source = load_hrirs(ears.hrtf, ears.sphere_radius_m)
    if isinstance(source, HRIRSet):
        deg = np.rint(np.degrees(source.azimuth)).astype(int)
        source = source.subset(deg % SITE_STEP_DEG == 0)
    sounds = [load_sound(data_path("sounds", name)) for name in CALIBRATION_SOUNDS]
    return BinauralSensorModel.calibrate(source, sounds, plan=sim_calibration_plan(), progress=progress)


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
    and no elevation limit (docs/design.md, "Departures from the printed equations").
    """
    _check_equations(equations)
    model = _calibrated_model(ears, progress=progress)
    if equations == "printed":
        model = replace(model, config=replace(model.config, no_source_density="broad", elevation_margin_deg=180.0))
    return model


def _calibrated_model(ears: EarConfig, *, progress: bool) -> BinauralSensorModel:
    for path in (shipped_calibration_path(ears), calibration_path(ears)):
        if path.is_file():
            return BinauralSensorModel.load(path)
    model = calibrate_sim_model(ears, progress=progress)
    path = calibration_path(ears)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.npz")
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
