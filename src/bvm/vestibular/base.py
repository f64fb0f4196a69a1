"""Base motion from an IMU on the head and the joint encoders: what the base really did.

An IMU riding on the head above the pan/tilt joints measures (IMU frame ``{I}``, mounting
``v_H = R_HI v_I``)::

    Phi = R_HI^T (R_EH^T omega_E + omega_J) + b + noise

with ``omega_E`` the base's (neck frame ``{E}``'s) angular velocity, ``omega_J`` the joints'
own rate in the head frame (``R_EH(t)^T dR_EH/dt = [omega_J]x``) and ``b`` the gyro bias. The
joints are known (encoders), so the residual

    z = Phi - R_HI^T omega_J = b + R_HI^T R_EH^T omega_E + noise

measures the bias whenever the base is still, also during gaze shifts. Per sample ``k`` the
joint rate is the mean over the sample interval, ``log(R_EH[k-1]^T R_EH[k]) / dt``, as the gyro
sample is (:mod:`bvm.vestibular.model`); ``base_model_std_rad_s`` covers what makes them differ
on a real head (encoder quantisation and timing). Over windows of ``T = base_window_s`` the mean
residual ``zbar`` is tested against a still base::

    chi^2 = sum_i (zbar_i - b_i)^2 / (sigma_g^2 / T + P_b,i + sigma_m^2)       (3 dof)

A still window updates the bias (a Kalman filter with random walk ``bias_walk_density``, the
same as :mod:`bvm.vestibular.bias` with ``zbar`` as the measurement, variance
``sigma_g^2 / T + sigma_m^2``). Two windows above ``base_motion_chi2`` in a row, or one above
``base_motion_sure_chi2``, start a base movement (from the start of the first); windows
consistent with a still base for ``base_still_confirm_s`` end it. During a movement the bias
is held. :class:`bvm.loop.egomotion.VestibularEgomotion` applies the vestibular filter's
rotation of the base frame to the map only while the base moves.

Limitation: the first window takes whatever the residual is as bias (within the prior
``initial_bias_std_rad_s``): a base that already turns at start, slower than about 5 deg/s,
is learnt as bias.

>>> import numpy as np
>>> from bvm.vestibular.config import VestibularConfig
>>> base = BaseMotion(VestibularConfig())
>>> events = [base.push(np.array([0.01, 0.0, -0.02]), 0.01) for _ in range(100)]  # 1 s, a biased still gyro
>>> base.mode, np.round(base.bias, 3).tolist()
('still', [0.01, 0.0, -0.02])
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from bvm.vestibular.config import VestibularConfig

__all__ = ["BaseMotion", "joint_rate", "rotation_log", "window_chi2", "bias_window_update", "BASE_MODES"]

#: States of :class:`BaseMotion`: still, one window of evidence for motion, moving.
BASE_MODES = ("still", "pending", "moving")
#: Below this angle (rad) the matrix logarithm uses its Taylor series; within this of pi, SciPy's.
_SMALL_ROTATION_RAD = 1e-4
_NEAR_PI_RAD = 1e-3


def joint_rate(R_EH_prev: NDArray[np.float64], R_EH_now: NDArray[np.float64], dt_s: float | NDArray[np.float64],
               R_head_imu: NDArray[np.float64]) -> NDArray[np.float64]:
    """(…, 3) the joints' mean rate over each step in the IMU frame, ``R_HI^T log(R_EH_prev^T R_EH_now) / dt``
    (rad/s), for poses (…, 3, 3) and steps ``dt_s`` (…) in seconds."""
    rel = np.swapaxes(R_EH_prev, -1, -2) @ R_EH_now
    return (rotation_log(rel) @ R_head_imu) / np.asarray(dt_s)[..., None]


def rotation_log(R: NDArray[np.float64]) -> NDArray[np.float64]:
    """(…, 3) rotation vectors (rad) of rotation matrices (…, 3, 3):
    ``theta / (2 sin theta) vee(R - R^T)``, ``cos theta = (tr R - 1) / 2`` (SciPy near pi, where that is ill-posed).

    >>> from bvm.geometry import rot_y
    >>> np.round(rotation_log(rot_y(0.3)), 12).tolist()
    [0.0, 0.3, 0.0]
    """
    R = np.asarray(R, dtype=np.float64)
    v = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], axis=-1)
    c = np.clip(0.5 * (np.trace(R, axis1=-2, axis2=-1) - 1.0), -1.0, 1.0)
    th = np.arccos(c)
    s = np.sin(th)
    # theta / (2 sin theta) -> 1/2 + theta^2 / 12 for small theta
    k = np.where(th < _SMALL_ROTATION_RAD, 0.5 + th * th / 12.0, th / (2.0 * np.where(s > 0, s, 1.0)))
    out = k[..., None] * v
    near_pi = th > math.pi - _NEAR_PI_RAD
    if np.any(near_pi):
        out[near_pi] = Rotation.from_matrix(R[near_pi]).as_rotvec()
    return out


def _window_var(window_s: float, bias_var: NDArray[np.float64], config: VestibularConfig) -> NDArray[np.float64]:
    return config.gyro_noise_density_rad_s_sqrt_hz**2 / window_s + config.base_model_std_rad_s**2 + bias_var


def window_chi2(mean_residual: NDArray[np.float64], window_s: float, bias: NDArray[np.float64],
                bias_var: NDArray[np.float64], config: VestibularConfig) -> float:
    """``chi^2`` (3 dof) of a window's mean residual against a still base (module doc)."""
    return float(np.sum((mean_residual - bias) ** 2 / _window_var(window_s, bias_var, config)))


def bias_window_update(bias: NDArray[np.float64], bias_var: NDArray[np.float64], mean_residual: NDArray[np.float64],
                       window_s: float, config: VestibularConfig) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Kalman update of the bias ``(b, P_b)`` with a still window's mean residual: ``K = P / (P + R)``,
    ``R = sigma_g^2 / T + sigma_m^2``."""
    r = _window_var(window_s, np.zeros(3), config)
    k = bias_var / (bias_var + r)
    return bias + k * (mean_residual - bias), (1.0 - k) * bias_var


class BaseMotion:
    """Streaming base-motion detector and joint-aware gyro bias (module doc).

    Feed one residual ``z = Phi - R_HI^T omega_J`` (rad/s, IMU frame) per sample with
    :meth:`push`; it returns an event when a window completes, or None:

    - ``"still"``: a still window (bias updated); the base frame may be re-anchored here;
    - ``"pending"``: a window with some evidence of motion (nothing decided yet);
    - ``"start"``: a movement starts at the beginning of the previous (``"pending"``) window or,
      with overwhelming evidence, of this one (:attr:`onset` says which: ``"previous"`` / ``"this"``);
    - ``"moving"``: the movement goes on; ``"stop"``: it has ended (this window was still for
      ``base_still_confirm_s``).
    """

    def __init__(self, config: VestibularConfig) -> None:
        self.config = config
        self.bias = np.zeros(3)
        self.bias_var = np.full(3, config.initial_bias_std_rad_s**2)
        self.mode = "still"
        self.onset = "this"
        self.last_chi2 = math.nan
        self._sum = np.zeros(3)
        self._t = 0.0
        self._still_s = 0.0

    def push(self, residual_rad_s: NDArray[np.float64], dt_s: float) -> str | None:
        """Add one sample's residual (3,) held over ``dt_s`` seconds; the event of a completed window or None."""
        c = self.config
        self._sum += residual_rad_s * dt_s
        self._t += dt_s
        if self._t < c.base_window_s - 1e-12:
            return None
        T = self._t
        z = self._sum / T
        self._sum[:] = 0.0
        self._t = 0.0
        self.bias_var = self.bias_var + c.bias_walk_density_rad_s_sqrt_s**2 * T
        chi2 = window_chi2(z, T, self.bias, self.bias_var, c)
        self.last_chi2 = chi2
        still = chi2 <= c.base_motion_chi2
        if self.mode == "moving":
            if not still:
                self._still_s = 0.0
                return "moving"
            self._still_s += T
            if self._still_s + 1e-12 < c.base_still_confirm_s:
                return "moving"
            self.mode, self._still_s = "still", 0.0
            self.bias, self.bias_var = bias_window_update(self.bias, self.bias_var, z, T, c)
            return "stop"
        if still:
            self.mode = "still"
            self.bias, self.bias_var = bias_window_update(self.bias, self.bias_var, z, T, c)
            return "still"
        if self.mode == "pending" or chi2 > c.base_motion_sure_chi2:
            self.onset = "previous" if self.mode == "pending" else "this"
            self.mode, self._still_s = "moving", 0.0
            return "start"
        self.mode = "pending"
        return "pending"
