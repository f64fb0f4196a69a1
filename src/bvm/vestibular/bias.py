"""Gyro bias: a per-axis Kalman filter updated by zero-angular-velocity evidence during stillness.

The bias ``b`` is *not* a particle state (without a magnetometer the heading component of
``b`` is only observable when the head is still, and sampling it would need many more
particles). Instead, a causal estimator runs ahead of the orientation filters:

- prediction: ``P_b += q_b^2 dt`` (random walk, ``bias_walk_density_rad_s_sqrt_s``);
- stillness: ``|Phi - b| < rest_gyro_threshold`` and ``| |Upsilon| - g | <
  rest_accel_threshold`` continuously for ``rest_min_duration_s``;
- when still, the gyro measures the bias: ``Phi = b + n``, ``n ~ N(0, sigma_g^2 / dt +
  sigma_rest^2)``; Kalman update ``K = P_b / (P_b + R)``, ``b += K (Phi - b)``,
  ``P_b = (1 - K) P_b``.

The orientation filters subtract ``b`` and add its variance ``P_b`` to the gyro's
measurement variance, so the bias uncertainty enters the orientation uncertainty. When the
bias comes from elsewhere (an IMU above pan/tilt joints: :mod:`bvm.vestibular.base`), the
same test still detects rest (``learn=False``) for the filters' zero-velocity update.
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["bias_step", "bias_track"]


@numba.njit(cache=True)
def bias_step(b, p, timer, gyro, gyro_valid, accel_norm, accel_valid, dt,
              g, q_walk, gyro_density, rest_std, gyro_thr, accel_thr, min_still_s, learn=True):
    """One causal step of the bias estimator, in place.

    ``b`` (3,) bias rad/s, ``p`` (3,) its variance, ``timer`` (1,) seconds of continuous
    stillness so far; ``gyro`` (3,) rad/s, ``accel_norm`` m/s^2, ``dt`` s. Returns True
    when the sample counts as stillness (and, with ``learn``, was used as a measurement of
    the bias; without, ``b`` and ``p`` are left as they are).
    """
    if learn:
        for i in range(3):
            p[i] += q_walk * q_walk * dt
    if not (gyro_valid and accel_valid):
        timer[0] = 0.0
        return False
    n2 = 0.0
    for i in range(3):
        d = gyro[i] - b[i]
        n2 += d * d
    if math.sqrt(n2) < gyro_thr and abs(accel_norm - g) < accel_thr:
        timer[0] += dt
    else:
        timer[0] = 0.0
        return False
    if timer[0] < min_still_s:
        return False
    if not learn:
        return True
    r = gyro_density * gyro_density / dt + rest_std * rest_std
    for i in range(3):
        k = p[i] / (p[i] + r)
        b[i] += k * (gyro[i] - b[i])
        p[i] = (1.0 - k) * p[i]
    return True


@numba.njit(cache=True)
def bias_track(b0, p0, timer, gyro, gyro_valid, accel_norm, accel_valid, dt,
               g, q_walk, gyro_density, rest_std, gyro_thr, accel_thr, min_still_s, learn=True):
    """Run :func:`bias_step` over ``n`` samples: returns ``(bias (n,3), var (n,3), still (n,))``,
    the state *after* each sample (causal); ``timer`` (1,) is updated in place.
    """
    n = gyro.shape[0]
    b = b0.copy()
    p = p0.copy()
    out_b = np.empty((n, 3))
    out_p = np.empty((n, 3))
    still = np.zeros(n, dtype=np.bool_)
    for k in range(n):
        still[k] = bias_step(b, p, timer, gyro[k], gyro_valid[k], accel_norm[k], accel_valid[k], dt[k],
                             g, q_walk, gyro_density, rest_std, gyro_thr, accel_thr, min_still_s, learn)
        out_b[k] = b
        out_p[k] = p
    return out_b, out_p, still
