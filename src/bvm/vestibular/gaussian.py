"""Gaussian approximation of the vestibular model: an error-state (multiplicative) Kalman filter.

Same model as the particle filter (:mod:`bvm.vestibular.model`). The posterior is
approximated by ``Theta = exp(delta) q_hat`` (``delta`` a world-frame rotation error) and the
velocity ``V = v_hat + e``, with ``x = (delta, e) ~ N(0, P)``, ``P`` 6x6 (rad^2, (m/s)^2).
For ``dt``, the posterior ``N(omega_hat, s^2)`` of Omega (:func:`bvm.vestibular.model.omega_step`)
and the specific force ``Upsilon``:

Prediction::

    q_hat <- q_hat exp(omega_hat dt),          f = R(q_hat) Upsilon   (world frame)
    v_hat <- v_hat + (f - [0, 0, g]) dt
    F = [[I, 0], [-[f]x dt, I]]                (a tilt error leaks gravity into the velocity)
    P <- F P F^T + diag(R diag(s^2) R^T dt^2, sigma_a^2 dt I)

A missing accelerometer sample keeps ``v_hat`` and adds ``(g dt)^2`` to the velocity variance.

Update with the velocity prior, the pseudo-measurement ``0 = V + n``, ``n ~ N(0, r I)``,
``r = sigma_V^2 / dt`` (``rest_velocity_density`` at rest), ``H = [0, I]``::

    y = -v_hat,  K = P H^T (P_vv + r I)^-1,  x = K y,  q_hat <- exp(x_delta) q_hat,  v_hat += x_e
    P <- (I - K H) P (I - K H)^T + r K K^T      (Joseph form)

Outputs: the orientation covariance in the IMU frame ``R^T P_delta R`` and the linear
acceleration ``A = Upsilon - R^T [0, 0, g]`` (IMU frame). The tests compare the filter with the
particle filter on the same inputs and with a slow NumPy transcription (:func:`eskf_step_reference`).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from bvm.vestibular.model import gravity_in_body, qexp, qmul, rotate_to_world

__all__ = ["eskf_init", "eskf_step", "eskf_run", "eskf_step_reference"]


def eskf_init(q0: np.ndarray, tilt_std_rad: float, velocity_std_m_s: float):
    """Initial ``(q, v, P)``: ``q0``, zero velocity, world-frame tilt variance on x and y
    (heading exact by definition) and ``velocity_std_m_s^2`` on each velocity component.
    """
    P = np.zeros((6, 6))
    P[0, 0] = P[1, 1] = tilt_std_rad**2
    P[3, 3] = P[4, 4] = P[5, 5] = velocity_std_m_s**2
    return np.array(q0, dtype=np.float64), np.zeros(3), P


@numba.njit(cache=True)
def _rotmat(w, x, y, z):
    R = np.empty((3, 3))
    R[0, 0] = 1 - 2 * (y * y + z * z)
    R[0, 1] = 2 * (x * y - w * z)
    R[0, 2] = 2 * (x * z + w * y)
    R[1, 0] = 2 * (x * y + w * z)
    R[1, 1] = 1 - 2 * (x * x + z * z)
    R[1, 2] = 2 * (y * z - w * x)
    R[2, 0] = 2 * (x * z - w * y)
    R[2, 1] = 2 * (y * z + w * x)
    R[2, 2] = 1 - 2 * (x * x + y * y)
    return R


@numba.njit(cache=True)
def _normalise(q):
    inv = 1.0 / math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    for i in range(4):
        q[i] *= inv


@numba.njit(cache=True)
def eskf_step(q, v, P, omega_mean, omega_var, dt, accel, accel_ok, rest, g, accel_density, velocity_density,
              rest_density, a_out, cov_out):
    """One predict + update in place on ``q (4,)``, ``v (3,)``, ``P (6,6)``; writes ``A`` (IMU frame) into
    ``a_out (3,)`` and the IMU-frame orientation covariance into ``cov_out (3,3)``.
    """
    # --- prediction: Theta <- Theta exp(omega dt)
    ew, ex, ey, ez = qexp(omega_mean[0] * dt, omega_mean[1] * dt, omega_mean[2] * dt)
    a, b, c, d = qmul(q[0], q[1], q[2], q[3], ew, ex, ey, ez)
    q[0], q[1], q[2], q[3] = a, b, c, d
    _normalise(q)
    R = _rotmat(q[0], q[1], q[2], q[3])
    if accel_ok:
        fx, fy, fz = rotate_to_world(q[0], q[1], q[2], q[3], accel[0], accel[1], accel[2])
        v[0] += fx * dt
        v[1] += fy * dt
        v[2] += (fz - g) * dt
        # P <- F P F^T with F = [[I, 0], [B, I]], B = -[f]x dt
        B = np.array([[0.0, fz * dt, -fy * dt], [-fz * dt, 0.0, fx * dt], [fy * dt, -fx * dt, 0.0]])
        Ptt = P[:3, :3].copy()
        Ptv = P[:3, 3:].copy()
        BPtt = B @ Ptt
        P[3:, 3:] += BPtt @ B.T + B @ Ptv + Ptv.T @ B.T
        P[3:, :3] += BPtt
        P[:3, 3:] = P[3:, :3].T
        qv = accel_density * accel_density * dt
    else:
        qv = g * g * dt * dt  # the acceleration over a missing sample: anything of the order of g
    for i in range(3):
        P[3 + i, 3 + i] += qv
    # orientation diffusion from Omega's uncertainty, rotated to the world: R diag(s^2) R^T dt^2
    for r_ in range(3):
        for c_ in range(3):
            acc = 0.0
            for k in range(3):
                acc += R[r_, k] * omega_var[k] * R[c_, k]
            P[r_, c_] += acc * dt * dt
    # --- update with the velocity prior: 0 = V + n
    dens = rest_density if rest else velocity_density
    r = dens * dens / dt
    S = P[3:, 3:].copy()
    for i in range(3):
        S[i, i] += r
    y = np.array([-v[0], -v[1], -v[2]])
    PHt = P[:, 3:].copy()  # (6, 3)
    K = np.linalg.solve(S, PHt.T).T  # P H^T S^-1 (S symmetric)
    dx = K @ y
    ew, ex, ey, ez = qexp(dx[0], dx[1], dx[2])
    a, b, c, d = qmul(ew, ex, ey, ez, q[0], q[1], q[2], q[3])
    q[0], q[1], q[2], q[3] = a, b, c, d
    _normalise(q)
    for i in range(3):
        v[i] += dx[3 + i]
    IKH = np.eye(6)
    IKH[:, 3:] -= K
    P[:, :] = IKH @ P @ IKH.T + r * (K @ K.T)
    P[:, :] = 0.5 * (P + P.T)
    # --- outputs
    R = _rotmat(q[0], q[1], q[2], q[3])
    cov_out[:, :] = R.T @ P[:3, :3] @ R
    if accel_ok:
        hx, hy, hz = gravity_in_body(q[0], q[1], q[2], q[3], g)
        a_out[0] = accel[0] - hx
        a_out[1] = accel[1] - hy
        a_out[2] = accel[2] - hz
    else:
        a_out[:] = np.nan


@numba.njit(cache=True)
def eskf_run(q, v, P, omega_mean, omega_var, dt, accel, accel_ok, rest, g, accel_density, velocity_density,
             rest_density):
    """:func:`eskf_step` over ``n`` samples; returns ``(q (n,4), cov (n,3,3), A (n,3))``."""
    n = dt.shape[0]
    out_q = np.empty((n, 4))
    out_c = np.empty((n, 3, 3))
    out_a = np.empty((n, 3))
    for k in range(n):
        eskf_step(q, v, P, omega_mean[k], omega_var[k], dt[k], accel[k], accel_ok[k], rest[k], g, accel_density,
                  velocity_density, rest_density, out_a[k], out_c[k])
        out_q[k] = q
    return out_q, out_c, out_a


def eskf_step_reference(q, v, P, omega_mean, omega_var, dt, accel, accel_ok, rest, g, accel_density,
                        velocity_density, rest_density):
    """Slow obvious NumPy transcription of the module doc (for tests): returns new ``(q, v, P)``."""
    from bvm.vestibular import quaternion as Q

    q = Q.normalize(Q.multiply(q, Q.from_rotvec(np.asarray(omega_mean) * dt)))
    R = Q.quat_to_matrix(q)
    F = np.eye(6)
    Qn = np.zeros((6, 6))
    v = np.array(v, dtype=np.float64)
    if accel_ok:
        f = R @ accel
        v = v + (f - [0.0, 0.0, g]) * dt
        fx = np.array([[0.0, -f[2], f[1]], [f[2], 0.0, -f[0]], [-f[1], f[0], 0.0]])
        F[3:, :3] = -fx * dt
        Qn[3:, 3:] = accel_density**2 * dt * np.eye(3)
    else:
        Qn[3:, 3:] = (g * dt) ** 2 * np.eye(3)
    Qn[:3, :3] = R @ np.diag(omega_var) @ R.T * dt**2
    P = F @ P @ F.T + Qn
    H = np.hstack([np.zeros((3, 3)), np.eye(3)])
    r = (rest_density if rest else velocity_density) ** 2 / dt
    y = -v
    S = H @ P @ H.T + r * np.eye(3)
    K = P @ H.T @ np.linalg.inv(S)
    dx = K @ y
    q = Q.normalize(Q.multiply(Q.from_rotvec(dx[:3]), q))
    v = v + dx[3:]
    IKH = np.eye(6) - K @ H
    P = IKH @ P @ IKH.T + r * K @ K.T
    return q, v, 0.5 * (P + P.T)
