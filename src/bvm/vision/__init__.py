"""Stereovision for the BVM: camera, calibration, matcher, cyclopean geometry, sensor model.

Paper sections II-C.1 (sensor model, eq. 10), III-B.1 (vision system) and III-C (calibration,
eq. 11); docs/conventions.md section 4. The pipeline is

``StereoMatcher.compute(left, right) -> (disparity, confidence)``
``VisionSensorModel.likelihood(disparity, confidence, R_EH=...) -> L (2, *spec.shape)``.

``bvm.vision.middlebury`` reads the shipped Middlebury pairs and scores disparity maps.
"""

from bvm.vision.calibration import (
    CalibrationConfig,
    StereoCalibration,
    calibrate_stereo,
    load_stereo_calibration,
    sigma_min_from_reprojection,
)
from bvm.vision.camera import StereoCamera, read_middlebury_calib
from bvm.vision.cyclopean import column_measurements, reproject_cyclopean
from bvm.vision.matcher import MatcherConfig, StereoMatcher
from bvm.vision.sensor_model import (
    VisionConfig,
    VisionSensorModel,
    occlusion_likelihood,
    population_code,
)

__all__ = [
    "StereoCamera",
    "read_middlebury_calib",
    "CalibrationConfig",
    "StereoCalibration",
    "calibrate_stereo",
    "load_stereo_calibration",
    "sigma_min_from_reprojection",
    "MatcherConfig",
    "StereoMatcher",
    "reproject_cyclopean",
    "column_measurements",
    "VisionConfig",
    "VisionSensorModel",
    "population_code",
    "occlusion_likelihood",
]
