"""The Bayesian vestibular model of Laurens & Droulez (2007) for inertial sensors: the
closed-form pieces shared by the particle filter and its Gaussian approximation.

State ``xi^t = (Theta^t, Omega^t, A^t)`` (docs/conventions.md section 6, paper Fig. 7):

- ``Theta``: orientation of the IMU in the world, a body-to-world unit quaternion. The world
  frame is gravity aligned with ``+z`` up; its heading is the heading at the first sample.
- ``Omega``: angular velocity in the IMU frame (rad/s), prior ``N(0, sigma_Omega^2 I)`` at
  every step.
- ``A``: linear acceleration of the IMU in the IMU frame (m/s^2), prior
  ``N(0, (sigma_A_density^2 / dt) I)`` at every step.

Kinematics: ``Theta^t = Theta^(t-1) exp(Omega^t dt)`` (body-frame increment).

Measurements (the sign convention, stated once): the gyro reads ``Phi = Omega + b + noise``
(``b`` the gyro bias, see :mod:`bvm.vestibular.bias`); the accelerometer reads the *specific
force*, which at rest is **+g upward**: ``Upsilon = A - G(Theta) + noise`` where
``G(Theta) = Theta^-1 [0, 0, -g]`` is gravity (pointing down) in the IMU frame. In the
notation of Laurens & Droulez the gravito-inertial acceleration is ``F = G - A`` and the
accelerometer measures ``Upsilon = -F + noise``: an IMU lying flat and still reads
``[0, 0, +9.81]``.

Because the A prior is independent across steps, ``A`` can be marginalised in closed form
(the filters are Rao-Blackwellised in A):
``P(Upsilon | Theta) = N(Upsilon; Theta^-1 [0, 0, g], (sigma_a^2 + sigma_A^2) / dt I)``, and
``E[A | Theta, Upsilon] = (Upsilon - Theta^-1 [0, 0, g]) sigma_A^2 / (sigma_A^2 + sigma_a^2)``.
Likewise ``P(Omega | Phi)`` is the product of the prior and the gyro likelihood (per axis):
``k = s_O^2 / (s_O^2 + r_g)``, mean ``k (Phi - b)``, variance ``k r_g``, with
``r_g = (sigma_g^2 + (sigma_s |Phi - b|)^2) / dt + var(b)`` (white noise, rate-proportional
scale/misalignment error, bias uncertainty).

Optional scale mixture on A (``VestibularConfig.accel_norm_scale_m_s2``): the per-step
variance of ``Upsilon | Theta`` is widened by ``1 + (d / scale)^2`` with ``d = |Upsilon| - g``, the evidence of a
large linear acceleration in the sample itself (a heavy-tailed prior, in the spirit of a
Student-t written as a Gaussian whose variance is inferred).

The scalar quaternion helpers are Numba-compiled so both filters' kernels inline them.
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["omega_posterior", "accel_posterior_gain", "step_inputs", "qmul", "qexp", "qlog", "gravity_in_body"]


@numba.njit(cache=True, inline="always")
def accel_posterior_gain(accel_noise_density: float, accel_prior_density: float) -> float:
    """``E[A | Theta, Upsilon] = gain * (Upsilon - Theta^-1 [0, 0, g])`` with
    ``gain = sigma_A^2 / (sigma_A^2 + sigma_a^2)``.
    """
    a = accel_prior_density * accel_prior_density
    return a / (a + accel_noise_density * accel_noise_density)


@numba.njit(cache=True, inline="always")
def qmul(aw, ax, ay, az, bw, bx, by, bz):  # pragma: no cover - trivial, tested via the kernels
    """Hamilton product of two scalar quaternions, as a 4-tuple."""
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


@numba.njit(cache=True, inline="always")
def qexp(rx, ry, rz):  # pragma: no cover - trivial, tested via the kernels
    """Exponential map of a rotation vector (rad) to a unit quaternion 4-tuple."""
    t = math.sqrt(rx * rx + ry * ry + rz * rz)
    if t < 1e-8:
        k = 0.5 - t * t / 48.0
        return math.cos(0.5 * t), k * rx, k * ry, k * rz
    k = math.sin(0.5 * t) / t
    return math.cos(0.5 * t), k * rx, k * ry, k * rz


@numba.njit(cache=True, inline="always")
def qlog(w, x, y, z):  # pragma: no cover - trivial, tested via the kernels
    """Logarithm map of a unit quaternion to a rotation vector (rad), shorter rotation."""
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    s = math.sqrt(x * x + y * y + z * z)
    if s < 1e-8:
        k = 2.0 / max(w, 1e-8)
    else:
        k = 2.0 * math.atan2(s, w) / s
    return k * x, k * y, k * z


@numba.njit(cache=True, inline="always")
def gravity_in_body(w, x, y, z, g):  # pragma: no cover - trivial, tested via the kernels
    """``Theta^-1 [0, 0, g]``: the accelerometer's reading at rest for orientation ``q``.

    Third row of the body-to-world matrix, times g.
    """
    return 2.0 * (x * z - w * y) * g, 2.0 * (y * z + w * x) * g, (1.0 - 2.0 * (x * x + y * y)) * g


def omega_posterior(gyro_corrected: np.ndarray, meas_var: np.ndarray, prior_std: float):
    """Posterior (mean, variance) of Omega per component given the bias-corrected gyro reading.

    Product of the prior ``N(0, prior_std^2)`` and the likelihood ``N(gyro, meas_var)``:
    ``k = prior^2 / (prior^2 + meas_var)``; mean ``k gyro``; variance ``k meas_var``.
    A missing reading is ``meas_var = inf``: the prior ``(0, prior_std^2)``. Arrays broadcast.
    """
    p = prior_std**2
    missing = np.isinf(meas_var)
    r = np.where(missing, 0.0, meas_var)
    k = p / (p + r)
    return np.where(missing, 0.0, k * gyro_corrected), np.where(missing, p, k * r)


@numba.njit(cache=True)
def step_inputs(gyro, accel, dt, bias, bias_var, gyro_density, scale_density, prior_std, sat_range, sat_std,
                g, gate, accel_density2, norm_scale, omega_mean, omega_var):
    """One sample's kernel inputs (the scalar twin of ``VestibularFilter._inputs``, for ``update``).

    Writes ``P(Omega | Phi)`` into ``omega_mean``, ``omega_var`` (3,) and returns
    ``(use_accel, r_acc, saturated)``. ``sat_range <= 0``: no saturation check;
    ``norm_scale <= 0``: plain normal A prior. ``accel_density2 = sigma_a^2 + sigma_A^2``.
    """
    gyro_ok = math.isfinite(gyro[0]) and math.isfinite(gyro[1]) and math.isfinite(gyro[2])
    accel_ok = math.isfinite(accel[0]) and math.isfinite(accel[1]) and math.isfinite(accel[2])
    p = prior_std * prior_std
    saturated = False
    if gyro_ok:
        rate2 = 0.0
        for i in range(3):
            c = gyro[i] - bias[i]
            rate2 += c * c
        for i in range(3):
            r = (gyro_density * gyro_density + scale_density * scale_density * rate2) / dt + bias_var[i]
            if sat_range > 0 and abs(gyro[i]) >= 0.999 * sat_range:
                r += (sat_std * sat_range) ** 2
                saturated = True
            k = p / (p + r)
            omega_mean[i] = k * (gyro[i] - bias[i])
            omega_var[i] = k * r
    else:
        for i in range(3):
            omega_mean[i] = 0.0
            omega_var[i] = p
    use = False
    r_acc = accel_density2 / dt
    if accel_ok:
        norm = math.sqrt(accel[0] * accel[0] + accel[1] * accel[1] + accel[2] * accel[2])
        use = abs(norm - g) <= gate
        if norm_scale > 0:
            d = (norm - g) / norm_scale
            r_acc *= 1.0 + d * d
    return use, r_acc, saturated
