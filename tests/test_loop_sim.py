"""The loop driving the simulator (through ``bvm.experiment.adapters``) with the real matcher,
vision model and vestibular filter."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bvm.experiment.adapters import FrontEndTimes, SimClock, SimHead, SimInertialSource, SimVisionSource
from bvm.grid import GridSpec
from bvm.loop import LoopConfig, PerceptionLoop
from bvm.loop.egomotion import VestibularEgomotion
from bvm.map import BVM
from bvm.sim import CameraConfig, Simulator, default_scenario_path, load_scenario
from bvm.vestibular import VestibularFilter
from bvm.vision.matcher import StereoMatcher
from bvm.vision.sensor_model import VisionConfig, VisionSensorModel

SPEC = GridSpec(n_rho=10, d_theta_deg=4.0, d_phi_deg=4.0)
SMALL = CameraConfig().with_resolution(160, 120)
RATE_HZ = 10.0


@pytest.fixture(scope="module")
def run():
    sim = Simulator(load_scenario(default_scenario_path("single_speaker")), seed=3, camera=SMALL)
    loop = PerceptionLoop(
        SPEC,
        config=LoopConfig(rate_hz=RATE_HZ, modalities=("vision",)),
        map=BVM(SPEC),
        vision=SimVisionSource(sim, StereoMatcher(), rate_hz=RATE_HZ, times=FrontEndTimes()),
        inertial=SimInertialSource(sim),
        vision_model=VisionSensorModel.from_config(SPEC, sim.stereo_camera, VisionConfig()),
        egomotion=VestibularEgomotion(VestibularFilter(method="gaussian", seed=0), imu_on_head=True),
        head=SimHead(sim),
        clock=SimClock(sim),
    )
    return sim, loop, loop.run(12)


def test_steps_follow_simulated_time(run):
    sim, loop, res = run
    ts = np.array([d.t for d in res.diagnostics])
    np.testing.assert_allclose(np.diff(ts), 1.0 / RATE_HZ, atol=1e-9)
    assert sim.t == pytest.approx(ts[-1])


def test_vision_explores_and_the_head_follows(run):
    sim, loop, res = run
    assert sum("vision" in d.sensors for d in res.diagnostics) >= 10
    spans = [d.span for d in res.diagnostics]
    assert spans[0] > 0 and spans[-1] > spans[0]  # gaze shifts bring new directions into view
    assert np.all(np.diff(spans) >= 0)
    pans = {round(d.heading[0], 3) for d in res.diagnostics}
    assert len(pans) > 2  # the head moved under the entropy policy
    assert all(d.gaze_source == "entropy" for d in res.diagnostics)


def test_joint_motion_does_not_rotate_the_map(run):
    """The base stands still in this scenario: the IMU on the head sees only the pan/tilt joints.

    What remains is the simulated gyro bias (1 deg/s sigma), not yet learnt by the
    vestibular filter in a run this short: a few degrees at most, against tens of degrees
    of joint motion.
    """
    sim, loop, res = run
    total_theta = math.degrees(sum(d.rotation[0] for d in res.diagnostics))
    pans = np.array([d.heading[0] for d in res.diagnostics])
    moved = math.degrees(float(np.abs(np.diff(pans)).sum()))  # the joints' whole travel in pan
    assert moved > 20.0
    assert abs(total_theta) < 0.1 * moved
    assert np.all(np.isfinite(loop.map.state))
