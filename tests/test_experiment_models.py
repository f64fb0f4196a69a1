"""The sensor models of the simulated head: the shipped binaural calibration is what it claims to be."""

import json
import math

import numpy as np

from bvm.audition import BinauralFrontEnd, BinauralSensorModel, load_sound, render_binaural
from bvm.datasets import data_path
from bvm.experiment.models import (
    CALIBRATION_SOUNDS,
    SITE_STEP_DEG,
    matcher_config,
    shipped_calibration_path,
    sim_calibration_plan,
)
from bvm.grid import GridSpec
from bvm.sim.config import CameraConfig, EarConfig
from bvm.sim.ears import load_hrirs
from bvm.vision import StereoCamera


def _shipped() -> BinauralSensorModel:
    return BinauralSensorModel.load(shipped_calibration_path(EarConfig()))


def test_shipped_model_records_its_plan_and_sounds():
    prov = json.loads(_shipped().provenance)
    assert prov["n_sites"] == 360 // SITE_STEP_DEG
    assert prov["plan"]["block_s"] == sim_calibration_plan().block_s
    assert prov["n_sounds"] == len(CALIBRATION_SOUNDS)


def test_shipped_model_matches_a_fresh_calibration_of_two_directions():
    # Recalibrate two of the shipped sites with the same plan: the learned ITD means agree.
    hrirs = load_hrirs("qu_kemar_3m", EarConfig().sphere_radius_m)
    deg = np.rint(np.degrees(hrirs.azimuth)).astype(int)
    sites = (-60, 30)
    shipped = _shipped()
    fresh = BinauralSensorModel.calibrate(
        hrirs.subset(np.isin(deg, sites)), [load_sound(data_path("sounds", CALIBRATION_SOUNDS[0]))],
        plan=sim_calibration_plan(), config=shipped.config,
    )
    for a in sites:
        j = int(np.argmin(np.abs(np.degrees(shipped.azimuth) - a)))
        jf = int(np.argmin(np.abs(np.degrees(fresh.azimuth) - a)))
        assert abs(shipped.itd_mean_s[0, j] - fresh.itd_mean_s[0, jf]) < 20e-6


def test_shipped_model_localises_the_scenario_talker_at_held_out_directions():
    # The scenarios' talker ("aew") is not the calibration talker; odd azimuths are not sites.
    model = _shipped()
    fe = BinauralFrontEnd(model.config)
    hrirs = load_hrirs("qu_kemar_3m", EarConfig().sphere_radius_m)
    speech, fs = load_sound(data_path("sounds", "cmu_arctic_us_aew_a0001.wav"))
    block = speech[int(0.5 * fs): int(0.9 * fs)]
    errors = []
    rng = np.random.default_rng(0)
    for az in (-41.0, -13.0, 27.0, 71.0):
        x = render_binaural(block, fs, theta=math.radians(az), phi=0.0, distance_m=1.6, hrirs=hrirs,
                            noise_db=30.0, rng=rng)
        cues = fe.process(x, fs)
        assert cues.detected
        theta, _phi, _rho = model.localise(cues)
        errors.append(abs(math.degrees(theta) - az))
    assert max(errors) <= 4.0, errors


def test_matcher_range_covers_the_egocentric_gap():
    cam = CameraConfig().with_resolution(320, 240)
    stereo = StereoCamera(focal_px=cam.focal_px, cx_px=159.5, cy_px=119.5, width_px=320, height_px=240,
                          baseline_m=cam.baseline_m)
    spec = GridSpec()
    n = matcher_config(spec, stereo).num_disparities
    assert n % 16 == 0
    assert n >= stereo.focal_px * stereo.baseline_m / spec.rho_min
