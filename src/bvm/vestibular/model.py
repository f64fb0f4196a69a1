"""The vestibular model in continuous time: the pieces shared by the Gaussian filter and the
particle filter.

State (docs/conventions.md section 6, paper Fig. 7, after Laurens & Droulez 2007):

- ``Theta``: orientation of the IMU in the world, a body-to-world unit quaternion. The world
  frame is gravity aligned with ``+z`` up; its heading is the heading at the first sample.
- ``Omega``: angular velocity in the IMU frame (rad/s).
- ``V``: velocity of the IMU in the world (m/s); the linear acceleration is ``A = dV/dt``.

Kinematics: ``Theta(t + dt) = Theta(t) exp(Omega dt)`` (body-frame increment) and
``V(t + dt) = V(t) + (Theta Upsilon - [0, 0, g]) dt``.

Measurements (the sign convention, stated once): the gyro reads ``Phi = Omega + b + noise``
(``b`` the gyro bias, :mod:`bvm.vestibular.bias`); the accelerometer reads the *specific
force* ``Upsilon = Theta^-1 (A + [0, 0, g]) + noise``, **+g upward at rest**: an IMU lying
flat and still reads ``[0, 0, +9.81]``. (In Laurens & Droulez's notation the gravito-inertial
acceleration is ``F = G - A`` and ``Upsilon = -F``.)

Priors, written as processes so that the estimate is the same at any sample rate:

- ``Omega``: with ``omega_model="process"`` an Ornstein-Uhlenbeck process per axis,
  ``dOmega = -Omega / tau dt + sigma_O sqrt(2 / tau) dW``, stationary ``N(0, sigma_O^2)``. Over a
  step: ``Omega | past ~ N(phi m, phi^2 p + sigma_O^2 (1 - phi^2))``, ``phi = exp(-dt / tau)``;
  the gyro then updates it with its white noise, variance ``r_g = sigma_g^2 / dt``:
  ``K = p / (p + r_g)``, ``m += K (Phi - b - m)``, ``p = (1 - K) p`` (:func:`omega_step`). The
  systematic gyro errors are not white and do not discount the reading: the rate-proportional
  scale / misalignment error, the other systematic errors (``orientation_random_walk``,
  ``sigma_d``) and the bias's uncertainty add ``((sigma_s |Phi - b|)^2 + sigma_d^2) / dt + var(b)``
  to the variance that drives the orientation's diffusion (``var dt^2`` per step). With
  ``omega_model="perceptual"`` the prior is redrawn at every step (``phi = 0``), Laurens &
  Droulez's literal model: the shrinkage ``k = sigma_O^2 / (sigma_O^2 + r_g)`` then cuts
  sustained rotations more at higher sample rates (a human-like underestimation, kept as an
  option).
- ``V``: zero mean with a short correlation time, written as a continuous pseudo-measurement
  ``0 = V + n`` with density ``sigma_V`` (per-step variance ``sigma_V^2 / dt``). Gravity does
  not integrate to a bounded velocity, linear accelerations do: this separates tilt from
  translation (the same idea as the accelerometer low-pass in an inertial frame of
  Laidig & Seel's VQF): the centripetal acceleration of a fast rotation, a back-and-forth
  translation and a shock all integrate to (nearly) nothing in the world frame. During
  detected rest the density drops to ``rest_velocity_density`` (a zero-velocity update).

Departures from Laurens & Droulez (the robot needs accuracy, not human-like perception): the
per-step zero-mean priors on Omega and A become the processes above. An i.i.d. prior on A
per step (the old model) lets a sustained acceleration (the centripetal term of a fast
rotation) tilt the estimate; an i.i.d. prior on Omega per step depends on the sample rate.

A saturated gyro reading is a bound, not a measurement: the update of that component is the
prior truncated at the reading (:func:`truncated_normal_moments`). Over a saturated or missing
reading Omega's error is no longer white but persists for about ``tau``: the orientation then
diffuses by ``2 p tau`` per second (``p`` Omega's variance) instead of ``p dt``.

The scalar quaternion helpers are Numba-compiled so both filters' kernels inline them.
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = [
    "qmul", "qexp", "qlog", "gravity_in_body", "rotate_to_world",
    "truncated_normal_moments", "omega_step", "omega_track", "saturation_state",
    "SAT_NONE", "SAT_CLIPPED", "SAT_LEARNT",
]

#: A component at or above this fraction of the range counts as saturated.
SATURATION_FRACTION = 0.999
#: A reading above the learnt level by more than this fraction withdraws the level.
_SATURATION_WITHDRAW = 1.001
#: :func:`omega_step` flags (bit mask).
SAT_NONE, SAT_CLIPPED, SAT_LEARNT = 0, 1, 2
#: A plateau reveals the range only when entered from a reading within this fraction below it
#: (a clip ends a ramp; a step onto a constant reading, as in noise-free synthetic input, is a rate).
_SATURATION_RAMP_FRACTION = 0.2
#: Beyond this normalised distance the truncated-normal hazard uses its asymptotic series.
_MILLS_ASYMPTOTIC = 30.0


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


@numba.njit(cache=True, inline="always")
def rotate_to_world(w, x, y, z, vx, vy, vz):  # pragma: no cover - trivial, tested via the kernels
    """``R(q) v``: a body vector in the world frame, as a 3-tuple."""
    return (
        (1.0 - 2.0 * (y * y + z * z)) * vx + 2.0 * (x * y - w * z) * vy + 2.0 * (x * z + w * y) * vz,
        2.0 * (x * y + w * z) * vx + (1.0 - 2.0 * (x * x + z * z)) * vy + 2.0 * (y * z - w * x) * vz,
        2.0 * (x * z - w * y) * vx + 2.0 * (y * z + w * x) * vy + (1.0 - 2.0 * (x * x + y * y)) * vz,
    )


@numba.njit(cache=True)
def truncated_normal_moments(mu, var, bound, lower):
    """Mean and variance of ``N(mu, var)`` truncated to ``[bound, inf)`` (``lower``) or ``(-inf, bound]``.

    ``alpha = (bound - mu) / s``, hazard ``lam = phi(alpha) / (1 - Phi(alpha))``; mean
    ``mu + s lam``, variance ``var (1 + alpha lam - lam^2)`` (for an upper bound, by symmetry).
    """
    s = math.sqrt(var)
    sign = 1.0 if lower else -1.0  # an upper bound is a lower bound of -X
    a = sign * (bound - mu) / s
    if a > _MILLS_ASYMPTOTIC:
        # far tail, where erfc underflows: lam = a + 1/a - 2/a^3 + 10/a^5, 1 + a lam - lam^2 = 1/a^2 - 6/a^4
        lam = a + 1.0 / a - 2.0 / a**3 + 10.0 / a**5
        return mu + sign * s * lam, var * (1.0 / (a * a) - 6.0 / a**4)
    lam = math.exp(-0.5 * a * a) / math.sqrt(2.0 * math.pi) / (0.5 * math.erfc(a / math.sqrt(2.0)))
    return mu + sign * s * lam, max(var * (1.0 + a * lam - lam * lam), 1e-12 * var)


def saturation_state(known_range_rad_s: float | None) -> np.ndarray:
    """Fresh saturation-tracking state for :func:`omega_step`:
    ``[level, max |reading|, last x3, run length x3, reading before the run x3]``.

    ``level`` is the known range, or 0 (not yet learnt).
    """
    s = np.zeros(11)
    s[0] = 0.0 if known_range_rad_s is None else float(known_range_rad_s)
    s[2:5] = np.nan
    s[8:11] = np.nan
    return s


@numba.njit(cache=True)
def omega_step(m, p, sat, gyro, gyro_ok, dt, bias, bias_var, gyro_density, scale_density, drift_density, prior_std,
               tau, perceptual, known_range, plateau_n, plateau_min, out_mean, out_var):
    """One step of ``P(Omega | Phi)`` (module doc), in place on the state ``m``, ``p`` (3,) and ``sat`` (8,).

    Writes the posterior mean (rad/s, IMU frame) into ``out_mean`` and into ``out_var`` (3,) the
    variance that drives the orientation's diffusion ((rad/s)^2: the posterior's, plus the
    systematic errors when a reading was used), and returns the flags ``SAT_CLIPPED`` (a component was saturated) |
    ``SAT_LEARNT`` (the range was learnt from a plateau at this sample). ``known_range <= 0``:
    learn the range from a plateau: ``plateau_n`` identical readings at ``>= plateau_min``, at
    least the largest so far, entered from a reading less than 20 % below (the end of a ramp).
    A missing reading (``gyro_ok`` False) leaves the prior.
    """
    s2 = prior_std * prior_std
    # Prediction: OU over dt (process) or the prior redrawn (perceptual, phi = 0).
    phi = 0.0 if perceptual else math.exp(-dt / tau)
    for i in range(3):
        m[i] = phi * m[i]
        p[i] = phi * phi * p[i] + s2 * (1.0 - phi * phi)
    flags = SAT_NONE
    if gyro_ok:
        level = sat[0]
        if known_range <= 0.0:
            for i in range(3):
                a = abs(gyro[i])
                if gyro[i] == sat[2 + i]:
                    sat[5 + i] += 1.0
                else:
                    sat[5 + i] = 1.0
                    sat[8 + i] = sat[2 + i]
                sat[2 + i] = gyro[i]
                if level > 0.0 and a > _SATURATION_WITHDRAW * level:
                    level = 0.0  # a reading beyond the level: it was not the range
                before = abs(sat[8 + i])  # NaN (no reading before the run) compares False
                if (level <= 0.0 and sat[5 + i] >= plateau_n and a >= plateau_min and a >= sat[1]
                        and (1.0 - _SATURATION_RAMP_FRACTION) * a <= before < a):
                    level = a
                    flags |= SAT_LEARNT
                if a > sat[1]:
                    sat[1] = a
            sat[0] = level
        rate2 = 0.0
        for i in range(3):
            c = gyro[i] - bias[i]
            rate2 += c * c
        clipped = np.zeros(3, dtype=np.bool_)
        for i in range(3):
            if level > 0.0 and abs(gyro[i]) >= SATURATION_FRACTION * level:
                # Phi_i is a bound: Omega_i >= Phi_i - b_i (or <=); the prior truncated there
                m[i], p[i] = truncated_normal_moments(m[i], p[i], gyro[i] - bias[i], gyro[i] > 0)
                flags |= SAT_CLIPPED
                clipped[i] = True
            else:
                r = gyro_density * gyro_density / dt
                k = p[i] / (p[i] + r)
                m[i] += k * (gyro[i] - bias[i] - m[i])
                p[i] = (1.0 - k) * p[i]
        # Systematic errors (scale, misalignment: rate-proportional; the bias's uncertainty) are not
        # white: they do not discount the reading, they make the orientation diffuse faster.
        extra = (scale_density * scale_density * rate2 + drift_density * drift_density) / dt
        # Without a reading the error of Omega persists for ~tau (the OU correlation time): the
        # angle then diffuses by 2 p tau per second, not p dt (what independent steps would give)
        coherent = 1.0 if perceptual else max(1.0, 2.0 * tau / dt)
        for i in range(3):
            out_mean[i] = m[i]
            out_var[i] = p[i] * (coherent if clipped[i] else 1.0) + extra + bias_var[i]
    else:
        coherent = 1.0 if perceptual else max(1.0, 2.0 * tau / dt)
        for i in range(3):
            out_mean[i] = m[i]
            out_var[i] = p[i] * coherent + drift_density * drift_density / dt
    return flags


@numba.njit(cache=True)
def omega_track(m, p, sat, gyro, gyro_ok, dt, bias, bias_var, gyro_density, scale_density, drift_density,
                prior_std, tau, perceptual, known_range, plateau_n, plateau_min):
    """:func:`omega_step` over ``n`` samples: ``(mean (n,3), var (n,3), flags (n,))``; state in place."""
    n = gyro.shape[0]
    out_m = np.empty((n, 3))
    out_p = np.empty((n, 3))
    flags = np.zeros(n, dtype=np.int64)
    for k in range(n):
        flags[k] = omega_step(m, p, sat, gyro[k], gyro_ok[k], dt[k], bias[k], bias_var[k], gyro_density,
                              scale_density, drift_density, prior_std, tau, perceptual, known_range, plateau_n,
                              plateau_min, out_m[k], out_p[k])
    return out_m, out_p, flags
