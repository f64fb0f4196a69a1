"""Inertial unit: gravity and zero rate at rest (biases within spec), pan rate, kinematics vs finite differences,
the gyro as the mean rate over each sample interval."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from bvm.sim.config import HeadConfig, ImuConfig
from bvm.sim.head import PanTiltHead, Turntable
from bvm.sim.imu import ImuSimulator, head_rotations, imu_truth

G = 9.81


def test_at_rest_reads_gravity_and_zero_rate_within_spec():
    cfg = ImuConfig()
    imu = ImuSimulator(cfg, PanTiltHead(HeadConfig()), rng=np.random.default_rng(5))
    t, gyro, acc = imu.samples(10.0)
    assert len(t) == 1001 and t[0] == 0.0 and t[-1] == pytest.approx(10.0)
    d2r = math.pi / 180
    # mean: the turn-on bias, drawn with the datasheet's 1-sigma bias stability (allow 4 sigma)
    assert np.all(np.abs(gyro.mean(0)) < 4 * cfg.gyro_bias_sigma_deg_s * d2r)
    assert np.all(np.abs(acc.mean(0) - [0.0, -G, 0.0]) < 4 * cfg.accel_bias_sigma_m_s2 + 0.01)
    # spread: white noise density * sqrt(rate), within 15 % (bias walk is small over 10 s)
    sd_g = cfg.gyro_noise_density_deg_s_rthz * d2r * math.sqrt(cfg.rate_hz)
    np.testing.assert_allclose(gyro.std(0), sd_g, rtol=0.15)
    np.testing.assert_allclose(acc.std(0), cfg.accel_noise_density_m_s2_rthz * math.sqrt(cfg.rate_hz), rtol=0.15)


def test_during_a_pan_the_gyro_reads_the_pan_rate():
    head = PanTiltHead(HeadConfig(pan_max_speed_deg_s=60.0, pan_max_accel_deg_s2=300.0))
    head.command_gaze(math.radians(120.0), 0.0, t_now=0.0)
    imu = ImuSimulator(ImuConfig().noiseless(), head, rng=np.random.default_rng(0))
    t, gyro, acc = imu.samples(1.5)
    cruise = (t > 0.3) & (t < 1.7)  # accel phase 0.2 s; decel starts at 2.0 s
    np.testing.assert_allclose(gyro[cruise], np.tile([0.0, math.radians(60.0), 0.0], (cruise.sum(), 1)), atol=1e-12)
    # with a tilt the pan rate shows on the tilted Y and Z axes: w_H = a' R_x(b)^T e_y
    head2 = PanTiltHead(HeadConfig(pan_max_speed_deg_s=60.0, initial_tilt_deg=30.0))
    head2.command_gaze(math.radians(120.0), math.radians(30.0), t_now=0.0)
    g2, _ = imu_truth(head2.state([1.0]), ImuConfig())
    b = math.radians(30.0)
    np.testing.assert_allclose(g2[0], math.radians(60.0) * np.array([0.0, math.cos(b), -math.sin(b)]), atol=1e-12)


def test_kinematics_against_finite_differences():
    head = PanTiltHead(HeadConfig(), turntable=Turntable(amplitude_deg=25.0, period_s=3.0, start_s=0.2))
    head.command_gaze(math.radians(50.0), math.radians(-20.0), t_now=0.1)
    head.command_gaze(math.radians(-30.0), math.radians(15.0), t_now=0.5)
    cfg = ImuConfig(mount_offset_m=(0.03, -0.1, 0.05))
    h = 1e-4
    ts = np.array([0.35, 0.62, 0.9, 1.3])
    gyro, acc = imu_truth(head.state(ts), cfg)
    for k, t in enumerate(ts):
        Rm, R0, Rp = head_rotations(head.state([t - h, t, t + h]))
        # body rate: R(t)^T R(t + h) = exp([w_H] h)
        w_fd = (Rotation.from_matrix(R0.T @ Rp).as_rotvec() - Rotation.from_matrix(R0.T @ Rm).as_rotvec()) / (2 * h)
        np.testing.assert_allclose(gyro[k], w_fd, atol=1e-6)
        r = np.asarray(cfg.mount_offset_m)
        a_W = (Rp @ r - 2 * R0 @ r + Rm @ r) / h**2
        f_H = R0.T @ (a_W - [0.0, G, 0.0])
        np.testing.assert_allclose(acc[k], f_H, atol=2e-3)


def test_stream_is_continuous_however_sliced():
    imu = ImuSimulator(ImuConfig(), PanTiltHead(HeadConfig()), rng=np.random.default_rng(1))
    times = np.concatenate([imu.samples(t)[0] for t in (0.013, 0.05, 0.05, 0.31, 0.4, 1.0)])
    np.testing.assert_allclose(times, np.arange(101) / 100.0)


def test_the_gyro_reads_the_mean_rate_over_each_sample_interval():
    """Reference: the instantaneous rates (imu_truth) composed over 400 sub-steps of each interval."""
    head = PanTiltHead(HeadConfig(), turntable=Turntable(amplitude_deg=25.0, period_s=3.0, start_s=0.05))
    head.command_gaze(math.radians(80.0), math.radians(-30.0), t_now=0.0)  # pan and tilt accelerate together
    imu = ImuSimulator(ImuConfig().noiseless(), head, rng=np.random.default_rng(0))
    t, gyro, _ = imu.samples(0.6)
    dt = 1.0 / ImuConfig().rate_hz
    for k in (3, 17, 33, 58):  # several phases of the shift (accelerating, braking, cruising)
        sub = np.linspace(t[k] - dt, t[k], 401)
        w, _ = imu_truth(head.state(0.5 * (sub[1:] + sub[:-1])), ImuConfig())
        R = Rotation.identity()
        for wi in w:
            R = R * Rotation.from_rotvec(wi * dt / 400)
        np.testing.assert_allclose(gyro[k], R.as_rotvec() / dt, atol=2e-6)
    assert np.abs(gyro[17] - imu_truth(head.state([t[17]]), ImuConfig())[0][0]).max() > 1e-3  # not the instant rate
