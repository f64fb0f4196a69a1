"""Egomotion: turning the base while observing a static scene keeps world-fixed occupancy in place; with
the head's own IMU and joint encoders the map turns only for what the base really did (a still base with
gaze shifts: no rotation; a turntable: its true rotation, from the simulator)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bvm.geometry import rot_y
from bvm.grid import GridSpec
from bvm.loop import FakeClock, InertialSample, LoopConfig, PerceptionLoop, ReplaySource, StereoFrame
from bvm.loop.egomotion import VestibularEgomotion
from bvm.vestibular import STANDARD_GRAVITY_M_S2, VestibularFilter
from loop_fakes import PointVisionModel, point_at

from bvm.map import BVM

SPEC = GridSpec(n_rho=4, d_theta_deg=5.0, d_phi_deg=10.0)
RATE_HZ = 10.0
IMU_HZ = 100.0
YAW_RATE_DEG_S = 60.0       # the base turns right at 60 deg/s: 6 deg (1.2 cells) per step
OBJECT = (22.5, 5.0, 1.6)   # world azimuth, elevation (deg) and distance (m), on a cell centre
SEEN_UNTIL_S = 0.55         # the object is observed until then, then only remembered
FRAMES_PER_STEP = 3
N_STEPS = 10


def _heading_deg(t: float) -> float:
    return YAW_RATE_DEG_S * t


def _scenario(clock: FakeClock):
    world = point_at(*OBJECT)
    frames = []
    # Frames captured just before each step (so that the capture-to-step rotation is
    # negligible), three per step, while the object is in view.
    for t in np.repeat(np.arange(0.0, SEEN_UNTIL_S, 1.0 / RATE_HZ) - 0.002, FRAMES_PER_STEP):
        # The object in the neck frame {E} at capture: world rotated by minus the heading.
        p_E = rot_y(-math.radians(_heading_deg(t))) @ world
        frames.append((t + 0.001, StereoFrame(t=float(t), disparity=p_E, confidence=np.float64(1.0))))
    accel = np.array([0.0, -STANDARD_GRAVITY_M_S2, 0.0])  # at rest the specific force points up (-Y)
    gyro = np.array([0.0, math.radians(YAW_RATE_DEG_S), 0.0])  # +Y (down) axis: a turn to the right
    imu = [(t, InertialSample(t=float(t), gyro=gyro, accel=accel))
           for t in np.arange(-0.2, N_STEPS / RATE_HZ, 1.0 / IMU_HZ)]
    return ReplaySource(frames, clock=clock), ReplaySource(imu, clock=clock)


def _run(egomotion: bool):
    clock = FakeClock(-0.2)
    vision, inertial = _scenario(clock)
    clock.advance(0.2)
    ego = VestibularEgomotion(VestibularFilter(method="gaussian"), imu_on_head=False)
    loop = PerceptionLoop(
        SPEC, config=LoopConfig(rate_hz=RATE_HZ, gaze="fixed", egomotion=egomotion),
        map=BVM(SPEC), vision=vision, inertial=inertial if egomotion else None,
        vision_model=PointVisionModel(SPEC), egomotion=ego if egomotion else None, clock=clock,
    )
    peaks = []
    i_obj = int(np.searchsorted(SPEC.rho_edges, OBJECT[2])) - 1
    k_obj = int(np.argmin(np.abs(np.degrees(SPEC.phi_centers) - OBJECT[1])))

    def progress(d):
        ring = np.asarray(loop.map.occupancy)[i_obj, :, k_obj].astype(np.float64)
        peaks.append(int(np.argmax(ring)))

    res = loop.run(N_STEPS, progress=progress)
    return res, np.array(peaks), np.asarray(loop.map.occupancy)[i_obj, :, k_obj]


def _expected_index(t: float) -> float:
    """Fractional azimuth index of the world-fixed object in the map frame at time t."""
    theta = OBJECT[0] - _heading_deg(t)
    return (theta - SPEC.theta_range_deg[0]) / SPEC.d_theta_deg - 0.5


def test_rotation_keeps_world_fixed_occupancy_in_place() -> None:
    res, peaks, ring = _run(egomotion=True)
    ts = np.array([d.t for d in res.diagnostics])
    err = peaks - np.array([_expected_index(t) for t in ts])
    # Within one cell while observed and while only remembered (after SEEN_UNTIL_S).
    assert np.all(np.abs(err) <= 1.0), err
    assert ring.max() > 0.5  # the remembered object is still there
    # The loop applied the vestibular increments: they add up to the heading change.
    total = math.degrees(sum(d.rotation[0] for d in res.diagnostics))
    assert total == pytest.approx(_heading_deg(ts[-1]) - _heading_deg(0.0), abs=0.5)
    assert all("inertial" in d.sensors for d in res.diagnostics[1:])


def test_without_compensation_the_occupancy_is_left_behind() -> None:
    """Control: the same run without egomotion leaves the remembered object behind."""
    res, peaks, _ = _run(egomotion=False)
    ts = np.array([d.t for d in res.diagnostics])
    err = peaks - np.array([_expected_index(t) for t in ts])
    assert abs(err[-1]) > 3.0, err


def _imu_samples(yaw_rate_deg_s: float, t_end: float) -> list[InertialSample]:
    accel = np.array([0.0, -STANDARD_GRAVITY_M_S2, 0.0])
    gyro = np.array([0.0, math.radians(yaw_rate_deg_s), 0.0])
    return [InertialSample(t=float(t), gyro=gyro, accel=accel) for t in np.arange(0.0, t_end, 1.0 / IMU_HZ)]


def test_vestibular_egomotion_removes_joint_motion() -> None:
    """An IMU on the head sees the pan joint turning; only the base's rotation may rotate the map."""
    from bvm.geometry import head_rotation

    samples = _imu_samples(40.0, 1.0)
    by_step = [[s for s in samples if k / RATE_HZ <= s.t < (k + 1) / RATE_HZ] for k in range(10)]
    on_head = VestibularEgomotion(VestibularFilter(method="gaussian"), imu_on_head=True)
    on_base = VestibularEgomotion(VestibularFilter(method="gaussian"), imu_on_head=False)
    d_head, d_base = [], []
    for k, chunk in enumerate(by_step):
        # The joints pan the head at 40 deg/s: the pose at the step's last sample.
        R = head_rotation(math.radians(40.0 * chunk[-1].t), 0.0)
        d_head.append(on_head.increment(chunk, R_EH=R))
        d_base.append(on_base.increment(chunk, R_EH=R))
    total_head = math.degrees(sum(d[0] for d in d_head))
    total_base = math.degrees(sum(d[0] for d in d_base))
    assert abs(total_head) < 0.5  # joint motion removed: the base did not turn
    # Without removal the whole turn since the first step shows up (the map's frame is the first step's).
    assert total_base == pytest.approx(40.0 * (by_step[-1][-1].t - by_step[0][-1].t), abs=0.5)
    assert d_head[0] == (0.0, 0.0) and d_base[0] == (0.0, 0.0)


# ------------------------------------------------------------------ the simulated head: IMU + joint encoders
def _simulated_head(seed: int, *, turntable=None, joints_per_sample: bool = True):
    """bvm.sim.imu.gaze_shift_session (random gaze shifts every 0.5-2 s, up to 120 deg of pan and 30 of
    tilt; the IMU's turn-on bias ~1 deg/s, noise, bias walk) fed to the egomotion at 10 Hz as the loop
    feeds it. Returns the per-step increments (deg), the true base yaw (deg) at each step and the egomotion."""
    from bvm.geometry import head_rotation
    from bvm.sim.imu import gaze_shift_session

    ego = VestibularEgomotion(VestibularFilter())
    increments, yaw = [], []
    for st in gaze_shift_session(seed, duration_s=30.0, step_rate_hz=RATE_HZ, turntable=turntable):
        samples = [InertialSample(float(st.sample_t_s[i]), st.gyro_rad_s[i], st.accel_m_s2[i],
                                  head_rotation(st.pan_rad[i], st.tilt_rad[i]) if joints_per_sample else None)
                   for i in range(st.sample_t_s.shape[0])]
        increments.append(np.degrees(ego.increment(samples, R_EH=head_rotation(*st.step_pan_tilt_rad))))
        yaw.append(math.degrees(st.base_yaw_rad))
    return np.array(increments), np.array(yaw), ego


@pytest.mark.parametrize("seed", range(10))
def test_still_base_with_gaze_shifts_keeps_the_map_still(seed) -> None:
    """Issue 13's target: accumulated map rotation <= 0.5 deg over 30 s on every seed 0-9 (the base never moves)."""
    inc, _, ego = _simulated_head(seed)
    total = np.abs(inc.sum(axis=0))
    assert total.max() <= 0.5, total
    assert np.abs(inc).sum() <= 0.5  # not even transiently
    assert ego.base.mode == "still"


@pytest.mark.parametrize("seed", range(4))
def test_turntable_rotation_is_compensated(seed) -> None:
    """The base oscillates by 30 deg (period 10 s) from t = 5 s while the head makes gaze shifts: the map
    turns by the simulator's true base rotation (error bounded by the bias learnt in the first 5 s)."""
    from bvm.sim.head import Turntable

    inc, yaw, _ = _simulated_head(seed, turntable=Turntable(amplitude_deg=30.0, period_s=10.0, start_s=5.0))
    err = np.cumsum(inc[:, 0]) - yaw
    assert np.abs(err).max() < 1.5, np.abs(err).max()
    assert np.sqrt(np.mean(err**2)) < 0.8
    assert np.abs(np.cumsum(inc[:, 1])).max() < 1.0  # the base does not pitch


def test_a_sudden_base_turn_is_caught_within_two_windows() -> None:
    """20 deg/s from t = 3 s, head still: nothing before, the whole turn after (one window late)."""
    samples = []
    for i in range(600):  # sample i covers ((i - 1) / IMU_HZ, i / IMU_HZ]
        rate = math.radians(20.0) if i > 300 else 0.0
        samples.append(InertialSample(i / IMU_HZ, np.array([0.0, rate, 0.0]) + [0.01, -0.02, 0.015],
                                      np.array([0.0, -STANDARD_GRAVITY_M_S2, 0.0]), np.eye(3)))
    ego = VestibularEgomotion(VestibularFilter())
    out = [ego.increment(samples[10 * k:10 * k + 10], R_EH=np.eye(3)) for k in range(60)]
    total = np.degrees(np.cumsum([d[0] for d in out]))
    t_step = (10 * np.arange(60) + 9) / IMU_HZ  # the last sample of each step
    assert np.all(total[t_step <= 3.0] == 0.0)
    late = t_step >= 3.2
    assert total[late] == pytest.approx(20.0 * (t_step[late] - 3.0), abs=0.05)


def test_base_window_statistics_by_hand() -> None:
    from bvm.vestibular import VestibularConfig
    from bvm.vestibular.base import bias_window_update, window_chi2

    cfg = VestibularConfig()
    z, b, P, T = np.array([0.02, 0.0, -0.01]), np.array([0.015, 0.001, -0.01]), np.full(3, 1e-6), 0.1
    s2 = cfg.gyro_noise_density_rad_s_sqrt_hz**2 / T + cfg.base_model_std_rad_s**2
    assert window_chi2(z, T, b, P, cfg) == pytest.approx(float(np.sum((z - b) ** 2 / (s2 + P))))
    b1, P1 = bias_window_update(b, P, z, T, cfg)
    assert np.allclose(b1, b + P / (P + s2) * (z - b)) and np.allclose(P1, P * s2 / (P + s2))


def test_sim_inertial_source_stamps_each_sample_with_the_joint_encoders() -> None:
    from bvm.experiment.adapters import SimInertialSource
    from bvm.geometry import head_rotation
    from bvm.sim.scenario import default_scenario_path, load_scenario
    from bvm.sim.simulator import Simulator

    sim = Simulator(load_scenario(default_scenario_path("single_speaker")), seed=0)
    sim.command_gaze(math.radians(60.0), math.radians(10.0))
    sim.advance(0.25)
    samples = SimInertialSource(sim).poll()
    assert len(samples) == 26
    for s in samples[::5]:
        assert np.allclose(s.R_EH, head_rotation(*sim.head.angles(s.t)), atol=1e-12)


def test_the_bias_is_learnt_from_the_gyro_minus_the_joint_rate_during_gaze_shifts() -> None:
    """BaseMotion on the residuals of a session with a shift every 0.5-2 s: the bias to < 0.05 deg/s in 10 s
    (the turn-on bias is ~1 deg/s), against the simulator's true bias."""
    from bvm.geometry import head_rotation
    from bvm.sim.imu import gaze_shift_session
    from bvm.vestibular import VestibularConfig
    from bvm.vestibular.base import BaseMotion, joint_rate

    base = BaseMotion(VestibularConfig())
    J_prev, t_prev, events = np.eye(3), 0.0, []
    for st in gaze_shift_session(3, duration_s=10.0):
        for i in range(st.sample_t_s.shape[0]):
            J = head_rotation(st.pan_rad[i], st.tilt_rad[i])
            dt = st.sample_t_s[i] - t_prev
            if dt > 0:
                events.append(base.push(st.gyro_rad_s[i] - joint_rate(J_prev, J, dt, np.eye(3)), dt))
            J_prev, t_prev = J, st.sample_t_s[i]
    assert np.degrees(np.abs(base.bias - st.gyro_bias_rad_s)).max() < 0.05
    assert np.degrees(np.abs(st.gyro_bias_rad_s)).max() > 0.3  # there was a bias to learn
    assert "start" not in events and events.count("still") >= 95
