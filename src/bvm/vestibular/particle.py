"""Particle filter on the rotation group for the vestibular model (after Laurens & Droulez 2007).

Each particle ``i`` carries an orientation ``q_i`` (body-to-world unit quaternion), the
angular velocity ``Omega_i`` it was moved with and the mean ``v_i`` of its velocity: given a
particle's orientation history the velocity is linear-Gaussian, so it is marginalised in
closed form (a Rao-Blackwellised particle filter); its variance ``p_v`` (isotropic) is the
same for every particle. One step, for ``dt`` and readings ``(Phi, Upsilon)``
(model: :mod:`bvm.vestibular.model`):

1. Proposal = the posterior of Omega given the gyro, ``Omega_i ~ N(omega_hat, s^2)`` per axis,
   with the draw's component about the world vertical removed: without a magnetometer the
   heading is unobservable, and sampling it would only make the cloud's mean heading wander
   (Monte Carlo noise); its variance ``p_h += u^T diag(s^2) u dt^2`` (``u`` the vertical in the
   IMU frame) is carried analytically and added to the reported covariance.
2. Kinematics: ``q_i <- q_i exp(Omega_i dt)``, renormalised;
   ``v_i <- v_i + (R(q_i) Upsilon - [0, 0, g]) dt``, ``p_v += sigma_a^2 dt`` (a missing
   accelerometer sample: ``v_i`` kept, ``p_v += (g dt)^2``).
3. Velocity prior ``0 = V + n``, ``n ~ N(0, r I)``, ``r = sigma_V^2 / dt`` (``rest_velocity_density``
   at rest): weights ``w_i <- w_i N(0; v_i, (p_v + r) I)`` (log domain, max subtracted), then the
   Kalman update ``v_i <- (1 - K) v_i``, ``p_v <- (1 - K) p_v``, ``K = p_v / (p_v + r)``.
4. Estimate (before resampling): the weighted mean quaternion (sign-aligned to the previous
   estimate, normalised; equal to the Markley eigenvector mean to second order in the
   spread), the weighted covariance of ``log(mean^-1 q_i)`` (rad^2, IMU frame), the weighted
   mean/covariance of ``Omega_i`` and ``A = Upsilon - R(mean)^T [0, 0, g]``. (The covariance uses
   the first-order logarithm ``2 vec(mean^-1 q_i)``.)
5. Systematic resampling when ``ESS = 1 / sum w_i^2 < resample_ess_fraction * N`` (particles
   keep their ``v_i``), followed by the Liu & West (2001) kernel shrinkage move on the
   orientations (``VestibularConfig.jitter_discount``): without it the cloud cannot leave the
   support of its initial particles (the process noise of good gyros is tiny).

Default ``N = 256`` particles (``VestibularConfig.n_particles``); ``benchmarks/bench_vestibular.py``
tabulates particles vs accuracy vs speed.

The kernels are Numba (``cache=True``). The per-step ones take their standard normal and
uniform draws as arrays (passing a ``numpy.random.Generator`` into Numba costs ~0.1 ms per
call); the batch :func:`particle_run` draws them from the Generator in the same order.
:func:`particle_step_reference` is the slow obvious NumPy version the tests compare them with.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from bvm.vestibular import quaternion as Q
from bvm.vestibular.model import gravity_in_body, qexp, qlog, qmul, rotate_to_world

__all__ = [
    "particle_init",
    "particle_propagate_weight",
    "particle_summary",
    "add_heading_variance",
    "particle_resample",
    "liu_west_coefficients",
    "particle_run",
    "particle_step_reference",
]


def particle_init(q0: np.ndarray, tilt_std_rad: float, velocity_std_m_s: float, n: int, rng: np.random.Generator):
    """``n`` particles ``exp([dx, dy, 0]) q0`` with world-frame tilt noise ``dx, dy ~ N(0, std^2)``
    (heading 0 is the definition of the world's heading), uniform weights, zero velocity means.

    Returns ``(q (n,4), w (n,), omega (n,3), v (n,3), pv (2,))``, ``pv`` the velocity variance
    (isotropic, (m/s)^2) and the heading variance (rad^2, zero: heading 0 is exact at the start).
    """
    d = np.zeros((n, 3))
    d[:, :2] = tilt_std_rad * rng.standard_normal((n, 2))
    q = Q.multiply(Q.from_rotvec(d), q0[None, :])
    return (np.ascontiguousarray(q), np.full(n, 1.0 / n), np.zeros((n, 3)), np.zeros((n, 3)),
            np.array([velocity_std_m_s**2, 0.0]))


@numba.njit(cache=True)
def particle_propagate_weight(q, w, omega, vel, pv, omega_mean, omega_var, dt, accel, accel_ok, rest, g,
                              accel_density, velocity_density, rest_density, eps):
    """Steps 1-3 in place on ``q (N,4)``, ``w (N,)``, ``omega (N,3)``, ``vel (N,3)``, ``pv (2,)``.

    ``eps`` (N, 3): standard normal draws (``rng.standard_normal((N, 3))``) for the proposal.
    Returns the effective sample size.
    """
    n = q.shape[0]
    s0 = math.sqrt(omega_var[0])
    s1 = math.sqrt(omega_var[1])
    s2 = math.sqrt(omega_var[2])
    uh = 0.0
    for i in range(n):
        # 1. Omega_i ~ P(Omega | Phi), its spread kept in the tilt plane: the heading (the rotation
        # about the world vertical u, in the IMU frame) is unobservable, sampling it would only add
        # Monte Carlo noise to the mean; its variance is carried analytically in pv[1]
        ux, uy, uz = gravity_in_body(q[i, 0], q[i, 1], q[i, 2], q[i, 3], 1.0)
        d0 = s0 * eps[i, 0]
        d1 = s1 * eps[i, 1]
        d2 = s2 * eps[i, 2]
        along = d0 * ux + d1 * uy + d2 * uz
        o0 = omega_mean[0] + d0 - along * ux
        o1 = omega_mean[1] + d1 - along * uy
        o2 = omega_mean[2] + d2 - along * uz
        uh += w[i] * (omega_var[0] * ux * ux + omega_var[1] * uy * uy + omega_var[2] * uz * uz)
        omega[i, 0] = o0
        omega[i, 1] = o1
        omega[i, 2] = o2
        # 2. Theta^t = Theta^(t-1) exp(Omega^t dt), V^t = V^(t-1) + (R Upsilon - g) dt
        ew, ex, ey, ez = qexp(o0 * dt, o1 * dt, o2 * dt)
        a, b, c, d = qmul(q[i, 0], q[i, 1], q[i, 2], q[i, 3], ew, ex, ey, ez)
        inv = 1.0 / math.sqrt(a * a + b * b + c * c + d * d)
        a *= inv
        b *= inv
        c *= inv
        d *= inv
        q[i, 0] = a
        q[i, 1] = b
        q[i, 2] = c
        q[i, 3] = d
        if accel_ok:
            fx, fy, fz = rotate_to_world(a, b, c, d, accel[0], accel[1], accel[2])
            vel[i, 0] += fx * dt
            vel[i, 1] += fy * dt
            vel[i, 2] += (fz - g) * dt
    pv[1] += uh * dt * dt
    if accel_ok:
        pv[0] += accel_density * accel_density * dt
    else:
        pv[0] += g * g * dt * dt
    # 3. the velocity prior 0 = V + n
    dens = rest_density if rest else velocity_density
    r = dens * dens / dt
    tot = pv[0] + r
    lmax = -np.inf
    loglik = np.empty(n)
    for i in range(n):
        ll = -(vel[i, 0] * vel[i, 0] + vel[i, 1] * vel[i, 1] + vel[i, 2] * vel[i, 2]) / (2.0 * tot)
        loglik[i] = ll
        if ll > lmax:
            lmax = ll
    total = 0.0
    for i in range(n):
        w[i] *= math.exp(loglik[i] - lmax)
        total += w[i]
    kg = pv[0] / tot
    ss = 0.0
    for i in range(n):
        w[i] /= total
        ss += w[i] * w[i]
        for k in range(3):
            vel[i, k] *= 1.0 - kg
    pv[0] *= 1.0 - kg
    return 1.0 / ss


@numba.njit(cache=True)
def particle_summary(q, w, omega, accel, accel_ok, g, ref, q_out, cov_out, omega_out, omega_cov_out, a_out):
    """Step 4: weighted estimates written into the ``*_out`` arrays (see module doc); ``cov_out`` is
    the cloud's (the heading variance is added by :func:`add_heading_variance` after resampling).

    ``ref`` (4,): the previous estimate, for sign alignment.
    """
    n = q.shape[0]
    mw = 0.0
    mx = 0.0
    my = 0.0
    mz = 0.0
    for i in range(n):
        s = 1.0 if (q[i, 0] * ref[0] + q[i, 1] * ref[1] + q[i, 2] * ref[2] + q[i, 3] * ref[3]) >= 0 else -1.0
        mw += s * w[i] * q[i, 0]
        mx += s * w[i] * q[i, 1]
        my += s * w[i] * q[i, 2]
        mz += s * w[i] * q[i, 3]
    inv = 1.0 / math.sqrt(mw * mw + mx * mx + my * my + mz * mz)
    mw *= inv
    mx *= inv
    my *= inv
    mz *= inv
    if mw < 0:
        mw, mx, my, mz = -mw, -mx, -my, -mz
    q_out[0] = mw
    q_out[1] = mx
    q_out[2] = my
    q_out[3] = mz
    for r in range(3):
        omega_out[r] = 0.0
        for c in range(3):
            cov_out[r, c] = 0.0
            omega_cov_out[r, c] = 0.0
    for i in range(n):
        for r in range(3):
            omega_out[r] += w[i] * omega[i, r]
    e = np.empty(3)
    o = np.empty(3)
    for i in range(n):
        # e_i = log(mean^-1 q_i) ~= 2 sign(w) vec(mean^-1 q_i), in the IMU frame (first order in
        # the spread: relative error |e|^2 / 24, below 1e-4 for a 3 deg spread)
        a, b, c, d = qmul(mw, -mx, -my, -mz, q[i, 0], q[i, 1], q[i, 2], q[i, 3])
        s2 = 2.0 if a >= 0 else -2.0
        e[0] = s2 * b
        e[1] = s2 * c
        e[2] = s2 * d
        for r in range(3):
            o[r] = omega[i, r] - omega_out[r]
        for r in range(3):
            for c2 in range(3):
                cov_out[r, c2] += w[i] * e[r] * e[c2]
                omega_cov_out[r, c2] += w[i] * o[r] * o[c2]
    if accel_ok:
        fx, fy, fz = gravity_in_body(mw, mx, my, mz, g)
        a_out[0] = accel[0] - fx
        a_out[1] = accel[1] - fy
        a_out[2] = accel[2] - fz
    else:
        for r in range(3):
            a_out[r] = np.nan


@numba.njit(cache=True)
def add_heading_variance(cov, q, ph):
    """``cov += ph u u^T`` in place, ``u = R(q)^T [0, 0, 1]`` the world vertical in the IMU frame."""
    ux, uy, uz = gravity_in_body(q[0], q[1], q[2], q[3], 1.0)
    u = (ux, uy, uz)
    for r in range(3):
        for c in range(3):
            cov[r, c] += ph * u[r] * u[c]


def liu_west_coefficients(discount: float) -> tuple[float, float]:
    """Shrinkage ``a`` and kernel width ``h`` of Liu & West (2001) for a discount ``delta`` in (0, 1]:
    ``a = (3 delta - 1) / (2 delta)``, ``h^2 = 1 - a^2`` (mean and covariance preserved).
    """
    if not (0.5 < discount <= 1.0):
        raise ValueError(f"jitter discount must be in (0.5, 1]; got {discount!r}")
    a = (3.0 * discount - 1.0) / (2.0 * discount)
    return a, math.sqrt(max(0.0, 1.0 - a * a))


@numba.njit(cache=True)
def particle_resample(q, w, omega, vel, mean, cov, a, h, u01, z):
    """Step 5 in place (the caller decides: ``ess < resample_ess_fraction * N``).

    Systematic resampling with the uniform draw ``u01`` in [0, 1) (orientations, angular
    velocities and velocity means travel together), then the Liu-West kernel move in the
    tangent space at the weighted mean ``mean`` (4,): ``e_i = log(mean^-1 q_i)``,
    ``e_i <- a e_i + h L eps_i`` with ``L L^T = cov`` (the pre-resampling weighted covariance),
    ``q_i = mean exp(e_i)``, ``eps_i = z[i]`` (N, 3) standard normal draws. This keeps the cloud's mean and covariance but regenerates
    distinct particles, so the cloud can follow a posterior that drifts beyond its support
    instead of collapsing onto a few copies.
    """
    n = q.shape[0]
    u = u01 / n
    idx = np.empty(n, dtype=np.int64)
    cum = w[0]
    j = 0
    for i in range(n):
        target = u + i / n
        while cum < target and j < n - 1:
            j += 1
            cum += w[j]
        idx[i] = j
    q_new = q[idx]
    o_new = omega[idx]
    v_new = vel[idx]
    for i in range(n):
        for r in range(4):
            q[i, r] = q_new[i, r]
        for r in range(3):
            omega[i, r] = o_new[i, r]
            vel[i, r] = v_new[i, r]
        w[i] = 1.0 / n
    if h > 0.0:
        vals, vecs = np.linalg.eigh(cov)
        L = np.empty((3, 3))
        for c in range(3):
            s = math.sqrt(max(vals[c], 0.0))
            for r in range(3):
                L[r, c] = vecs[r, c] * s
        mw, mx, my, mz = mean[0], mean[1], mean[2], mean[3]
        for i in range(n):
            a0, a1, a2, a3 = qmul(mw, -mx, -my, -mz, q[i, 0], q[i, 1], q[i, 2], q[i, 3])
            e0, e1, e2 = qlog(a0, a1, a2, a3)
            z0 = z[i, 0]
            z1 = z[i, 1]
            z2 = z[i, 2]
            e0 = a * e0 + h * (L[0, 0] * z0 + L[0, 1] * z1 + L[0, 2] * z2)
            e1 = a * e1 + h * (L[1, 0] * z0 + L[1, 1] * z1 + L[1, 2] * z2)
            e2 = a * e2 + h * (L[2, 0] * z0 + L[2, 1] * z1 + L[2, 2] * z2)
            b0, b1, b2, b3 = qexp(e0, e1, e2)
            c0, c1, c2, c3 = qmul(mw, mx, my, mz, b0, b1, b2, b3)
            q[i, 0] = c0
            q[i, 1] = c1
            q[i, 2] = c2
            q[i, 3] = c3


@numba.njit(cache=True)
def particle_run(q, w, omega, vel, pv, ref, omega_mean, omega_var, dt, accel, accel_ok, rest, g, accel_density,
                 velocity_density, rest_density, ess_fraction, a, h, rng):
    """Steps 1-5 over ``n`` samples (arrays ``(n, 3)`` / ``(n,)``), state arrays in place.

    Returns ``(q (n,4), cov (n,3,3), omega (n,3), omega_cov (n,3,3), A (n,3), ess (n,),
    resampled (n,))``.
    """
    n = dt.shape[0]
    out_q = np.empty((n, 4))
    out_cov = np.empty((n, 3, 3))
    out_o = np.empty((n, 3))
    out_ocov = np.empty((n, 3, 3))
    out_a = np.empty((n, 3))
    out_ess = np.empty(n)
    out_rs = np.zeros(n, dtype=np.bool_)
    r = ref.copy()
    npart = q.shape[0]
    eps = np.empty((npart, 3))
    z = np.empty((npart, 3))
    for k in range(n):
        for i in range(npart):
            for c in range(3):
                eps[i, c] = rng.standard_normal()
        ess = particle_propagate_weight(q, w, omega, vel, pv, omega_mean[k], omega_var[k], dt[k], accel[k],
                                        accel_ok[k], rest[k], g, accel_density, velocity_density, rest_density, eps)
        particle_summary(q, w, omega, accel[k], accel_ok[k], g, r, out_q[k], out_cov[k], out_o[k], out_ocov[k],
                         out_a[k])
        r[:] = out_q[k]
        out_ess[k] = ess
        if ess < ess_fraction * npart:
            u01 = rng.random()
            if h > 0.0:
                for i in range(npart):
                    for c in range(3):
                        z[i, c] = rng.standard_normal()
            particle_resample(q, w, omega, vel, out_q[k], out_cov[k], a, h, u01, z)
            out_rs[k] = True
        add_heading_variance(out_cov[k], out_q[k], pv[1])
    return out_q, out_cov, out_o, out_ocov, out_a, out_ess, out_rs


def particle_step_reference(q, w, vel, pv, omega_mean, omega_var, dt, accel, accel_ok, rest, g, accel_density,
                            velocity_density, rest_density, ess_fraction, a, h, ref, rng):
    """Slow obvious float64 NumPy version of steps 1-5 (for tests); ``pv`` (2,) as the kernels'. Returns new
    ``(q, w, omega, vel, pv, ess, resampled, mean, cov)``; draws the same random numbers in the
    same order as the Numba kernels.
    """
    n = q.shape[0]
    eps = rng.standard_normal((n, 3))
    u = Q.rotate_inverse(q, np.array([0.0, 0.0, 1.0]))
    d = np.sqrt(omega_var)[None, :] * eps
    d = d - np.sum(d * u, axis=1, keepdims=True) * u
    ph = pv[1] + float(w @ (u**2 @ omega_var)) * dt**2
    omega = omega_mean[None, :] + d
    q = Q.normalize(Q.multiply(q, Q.from_rotvec(omega * dt)))
    pv = pv[0]
    if accel_ok:
        vel = vel + (Q.rotate(q, accel) - np.array([0.0, 0.0, g])) * dt
        pv = pv + accel_density**2 * dt
    else:
        pv = pv + (g * dt) ** 2
    r = (rest_density if rest else velocity_density) ** 2 / dt
    loglik = -np.sum(vel**2, axis=1) / (2.0 * (pv + r))
    w = w * np.exp(loglik - loglik.max())
    w = w / w.sum()
    kg = pv / (pv + r)
    vel, pv = vel * (1.0 - kg), pv * (1.0 - kg)
    ess = 1.0 / np.sum(w**2)
    sign = np.where(q @ ref >= 0, 1.0, -1.0)
    mean = Q.normalize(np.sum((w * sign)[:, None] * q, axis=0))
    mean = mean if mean[0] >= 0 else -mean
    d = Q.multiply(Q.conj(mean)[None], q)
    e = 2.0 * np.where(d[:, 0] >= 0, 1.0, -1.0)[:, None] * d[:, 1:]
    cov = (w[:, None] * e).T @ e
    resampled = ess < ess_fraction * n
    if resampled:
        positions = (rng.random() + np.arange(n)) / n
        idx = np.minimum(np.searchsorted(np.cumsum(w), positions), n - 1)
        q, omega, vel, w = q[idx], omega[idx], vel[idx], np.full(n, 1.0 / n)
        if h > 0:
            vals, vecs = np.linalg.eigh(cov)
            L = vecs * np.sqrt(np.maximum(vals, 0.0))[None, :]
            e = Q.to_rotvec(Q.multiply(Q.conj(mean)[None], q))
            e = a * e + h * rng.standard_normal((n, 3)) @ L.T
            q = Q.multiply(mean[None], Q.from_rotvec(e))
    um = Q.rotate_inverse(mean, np.array([0.0, 0.0, 1.0]))
    cov = cov + ph * np.outer(um, um)  # reported with the heading variance, resampled without
    return q, w, omega, vel, np.array([pv, ph]), ess, resampled, mean, cov
