"""The simulated inertial unit: gyroscope and accelerometer riding on the head.

The unit sits at ``mount_offset_m`` in the head frame {H} with its axes aligned with {H}
(X right, Y down, Z forward). The room frame {W} is inertial; gravity points down, +Y:
``g_W = (0, +g, 0)``.

Kinematics (exact, from the piecewise-quadratic joint profiles of ``bvm.sim.head``): the head
orientation is ``R_WH = R_y(a) R_x(b)`` with ``a = yaw + pan`` (base turn plus pan, both about
the vertical) and ``b = tilt``. Its angular velocity, in {W} and in {H}:

    w_W = a' e_y + b' R_y(a) e_x,      w_H = R_WH^T w_W = a' R_x(b)^T e_y + b' e_x

and its angular acceleration ``w_W' = a'' e_y + b'' R_y(a) e_x + a' b' (e_y x R_y(a) e_x)``.
The mount point ``p = R_WH r`` accelerates with ``acc_W = w_W' x p + w_W x (w_W x p)``.

Measurements (what a real unit outputs):

- gyro ``= log(R_WH(t - dt)^T R_WH(t)) / dt + bias_g + noise`` (rad/s): the mean body rate over
  the sample interval ``dt = 1 / rate_hz`` ending at the sample (the delta angle a MEMS unit
  integrates internally), which is the instantaneous ``w_H`` wherever the rate is constant
- accelerometer: the specific force ``f_H = R_WH^T (acc_W - g_W) + bias_a + noise`` (m/s^2);
  at rest and level it reads ``(0, -g, 0)``: 9.81 m/s^2 pointing up (-Y). This is the
  gravito-inertial term ``F = G - A`` of docs/conventions.md section 6 with the sign of a real sensor.

Noise model (Xsens MTi figures of ``bvm.sim.config.ImuConfig``): white noise of standard
deviation ``density * sqrt(rate_hz)`` per sample; a turn-on bias per axis drawn from
``N(0, bias_sigma^2)``; a bias random walk ``bias += N(0, walk^2 dt)`` per sample.

>>> from bvm.sim.config import HeadConfig, ImuConfig
>>> from bvm.sim.head import PanTiltHead
>>> gyro, acc = imu_truth(PanTiltHead(HeadConfig()).state([0.0]), ImuConfig())
>>> gyro.round(6).tolist(), acc.round(6).tolist()
([[0.0, 0.0, 0.0]], [[0.0, -9.81, 0.0]])
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from bvm.sim.config import HeadConfig, ImuConfig
from bvm.sim.head import HeadState, PanTiltHead, Turntable

__all__ = ["imu_truth", "head_rotations", "mean_body_rate", "ImuSimulator", "GazeSessionStep", "gaze_shift_session"]


def head_rotations(state: HeadState) -> NDArray[np.float64]:
    """``R_WH`` for every time of ``state``: ``(n, 3, 3)``, ``R_y(yaw + pan) R_x(tilt)``."""
    a = state.yaw + state.pan
    b = state.tilt
    ca, sa, cb, sb = np.cos(a), np.sin(a), np.cos(b), np.sin(b)
    z, o = np.zeros_like(a), np.ones_like(a)
    Ry = np.stack([np.stack([ca, z, sa], -1), np.stack([z, o, z], -1), np.stack([-sa, z, ca], -1)], -2)
    Rx = np.stack([np.stack([o, z, z], -1), np.stack([z, cb, -sb], -1), np.stack([z, sb, cb], -1)], -2)
    return Ry @ Rx


def imu_truth(state: HeadState, config: ImuConfig) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Noise-free gyro (rad/s) and specific force (m/s^2), each ``(n, 3)`` in the IMU (= head) frame."""
    a = state.yaw + state.pan
    da = state.yaw_rate + state.pan_rate
    dda = state.yaw_accel + state.pan_accel
    db, ddb = state.tilt_rate, state.tilt_accel
    n = a.shape[0]
    e_y = np.broadcast_to([0.0, 1.0, 0.0], (n, 3))
    ry_ex = np.stack([np.cos(a), np.zeros(n), -np.sin(a)], -1)  # R_y(a) e_x
    w_W = da[:, None] * e_y + db[:, None] * ry_ex
    dw_W = dda[:, None] * e_y + ddb[:, None] * ry_ex + (da * db)[:, None] * np.cross(e_y, ry_ex)
    R = head_rotations(state)
    p = R @ np.asarray(config.mount_offset_m)
    acc_W = np.cross(dw_W, p) + np.cross(w_W, np.cross(w_W, p))
    g_W = np.array([0.0, config.gravity_m_s2, 0.0])
    RT = np.transpose(R, (0, 2, 1))
    gyro = np.einsum("nij,nj->ni", RT, w_W)
    accel = np.einsum("nij,nj->ni", RT, acc_W - g_W)
    return gyro, accel


def mean_body_rate(head: PanTiltHead, t: NDArray[np.float64], dt: float) -> NDArray[np.float64]:
    """(n, 3) rad/s: the head's mean body rate over ``(t - dt, t]``, ``log(R_WH(t - dt)^T R_WH(t)) / dt``."""
    from scipy.spatial.transform import Rotation

    R0 = head_rotations(head.state(t - dt))
    R1 = head_rotations(head.state(t))
    return Rotation.from_matrix(np.transpose(R0, (0, 2, 1)) @ R1).as_rotvec() / dt


class ImuSimulator:
    """Samples the unit at ``config.rate_hz`` (sample k at ``t = k / rate_hz``), with noise and biases.

    ``samples(t_end)`` returns every sample after the previous call up to ``t_end`` (inclusive),
    so the stream is continuous however the caller slices time.
    """

    def __init__(self, config: ImuConfig, head: PanTiltHead, *, rng: np.random.Generator) -> None:
        self.config, self.head, self._rng = config, head, rng
        d2r = math.pi / 180.0
        self.gyro_bias = rng.normal(0.0, config.gyro_bias_sigma_deg_s * d2r, 3)
        self.accel_bias = rng.normal(0.0, config.accel_bias_sigma_m_s2, 3)
        self._next = 0  # index of the next sample

    def samples(self, t_end: float) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """(t (n,), gyro (n, 3) rad/s, accel (n, 3) m/s^2) of the samples in ``(previous t_end, t_end]``."""
        cfg = self.config
        last = int(math.floor(t_end * cfg.rate_hz + 1e-9))
        k = np.arange(self._next, last + 1)
        self._next = last + 1 if len(k) else self._next
        t = k / cfg.rate_hz
        if len(k) == 0:
            return t, np.zeros((0, 3)), np.zeros((0, 3))
        dt = 1.0 / cfg.rate_hz
        _, accel = imu_truth(self.head.state(t), cfg)
        gyro = mean_body_rate(self.head, t, dt)
        d2r = math.pi / 180.0
        rng = self._rng
        # bias random walk, then white noise: sigma = density * sqrt(rate)
        walk_g = np.cumsum(rng.normal(0.0, cfg.gyro_bias_walk_deg_s_rts * d2r * math.sqrt(dt), (len(k), 3)), 0)
        walk_a = np.cumsum(rng.normal(0.0, cfg.accel_bias_walk_m_s2_rts * math.sqrt(dt), (len(k), 3)), 0)
        bg = self.gyro_bias + walk_g
        ba = self.accel_bias + walk_a
        self.gyro_bias, self.accel_bias = bg[-1].copy(), ba[-1].copy()
        gyro = gyro + bg + rng.normal(0.0, cfg.gyro_noise_density_deg_s_rthz * d2r * math.sqrt(cfg.rate_hz), gyro.shape)
        accel = accel + ba + rng.normal(0.0, cfg.accel_noise_density_m_s2_rthz * math.sqrt(cfg.rate_hz), accel.shape)
        return t, gyro, accel


@dataclass(frozen=True)
class GazeSessionStep:
    """One loop step of :func:`gaze_shift_session`: the IMU samples since the previous step with the joint
    angles at their times (the encoders), the joint pose at the step; and, as ground truth, the base
    yaw (rad) and the gyro's bias (rad/s) at the step."""

    t_s: float
    sample_t_s: NDArray[np.float64]
    gyro_rad_s: NDArray[np.float64]
    accel_m_s2: NDArray[np.float64]
    pan_rad: NDArray[np.float64]
    tilt_rad: NDArray[np.float64]
    step_pan_tilt_rad: tuple[float, float]
    base_yaw_rad: float
    gyro_bias_rad_s: NDArray[np.float64]


def gaze_shift_session(seed: int, *, duration_s: float = 30.0, step_rate_hz: float = 10.0,
                       turntable: Turntable | None = None, imu: ImuConfig | None = None,
                       head: HeadConfig | None = None, max_pan_deg: float = 120.0, max_tilt_deg: float = 30.0,
                       shift_interval_s: tuple[float, float] = (0.5, 2.0)) -> Iterator[GazeSessionStep]:
    """The simulated head making random gaze shifts (a new target every ``shift_interval_s`` seconds,
    uniform within +-``max_pan_deg`` / +-``max_tilt_deg``), its IMU sampled, one step per
    ``1 / step_rate_hz`` seconds: what a perception loop's egomotion sees, without rendering.

    >>> steps = list(gaze_shift_session(0, duration_s=1.0))
    >>> len(steps), steps[5].gyro_rad_s.shape
    (10, (10, 3))
    """
    rng = np.random.default_rng(seed)
    kin = PanTiltHead(HeadConfig() if head is None else head, turntable=turntable)
    unit = ImuSimulator(ImuConfig() if imu is None else imu, kin, rng=np.random.default_rng(1000 + seed))
    next_shift = 0.3
    for k in range(int(round(duration_s * step_rate_hz))):
        t_k = k / step_rate_hz
        t, gyro, accel = unit.samples(t_k)
        joints = kin.state(t)
        yield GazeSessionStep(t_k, t, gyro, accel, joints.pan, joints.tilt, kin.angles(t_k),
                              float(kin.state([t_k]).yaw[0]), unit.gyro_bias.copy())
        if t_k >= next_shift:
            kin.command_gaze(math.radians(rng.uniform(-max_pan_deg, max_pan_deg)),
                             math.radians(rng.uniform(-max_tilt_deg, max_tilt_deg)), t_now=t_k)
            next_shift = t_k + rng.uniform(*shift_interval_s)
