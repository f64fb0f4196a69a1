"""Unit quaternions on the rotation group, vectorised over leading axes.

Convention: scalar first, ``q = [w, x, y, z]``, Hamilton product. A quaternion ``q`` that
describes the orientation of a body (the IMU) in the world maps body vectors to world
vectors: ``v_world = rotate(q, v_body)`` (the same as ``quat_to_matrix(q) @ v_body``).
Body-frame increments compose on the right: ``q_t = q_{t-1} * exp(omega dt)`` with
``omega`` the angular velocity in the body frame (docs/conventions.md section 6).

Every function accepts arrays of shape ``(..., 4)`` / ``(..., 3)`` and broadcasts.
The tests check them against :class:`scipy.spatial.transform.Rotation`.

>>> import numpy as np
>>> q = from_rotvec([0.0, 0.0, np.pi / 2])  # 90 deg about +z
>>> np.round(rotate(q, [1.0, 0.0, 0.0]), 12).tolist()
[0.0, 1.0, 0.0]
>>> round(float(np.degrees(angle(q))), 9)
90.0
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "IDENTITY",
    "normalize",
    "conj",
    "multiply",
    "from_rotvec",
    "to_rotvec",
    "rotate",
    "rotate_inverse",
    "quat_to_matrix",
    "matrix_to_quat",
    "angle",
    "relative_angle",
    "tilt_quaternion",
    "weighted_mean",
]

#: The identity rotation ``[w, x, y, z]``.
IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])

#: Below this rotation angle (rad) ``exp``/``log`` use their Taylor series.
_SMALL_ANGLE_RAD = 1e-8


def _q(q: ArrayLike) -> NDArray[np.float64]:
    arr = np.asarray(q, dtype=np.float64)
    if arr.shape[-1:] != (4,):
        raise ValueError(f"quaternions must have shape (..., 4) as [w, x, y, z]; got {arr.shape}")
    return arr


def _v(v: ArrayLike) -> NDArray[np.float64]:
    arr = np.asarray(v, dtype=np.float64)
    if arr.shape[-1:] != (3,):
        raise ValueError(f"vectors must have shape (..., 3); got {arr.shape}")
    return arr


def normalize(q: ArrayLike) -> NDArray[np.float64]:
    """``q / |q|``; raises on a zero quaternion."""
    q = _q(q)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(n == 0):
        raise ValueError("cannot normalise a zero quaternion")
    return q / n


def conj(q: ArrayLike) -> NDArray[np.float64]:
    """Conjugate ``[w, -x, -y, -z]``: the inverse rotation of a unit quaternion."""
    q = _q(q)
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def multiply(p: ArrayLike, q: ArrayLike) -> NDArray[np.float64]:
    """Hamilton product ``p * q`` (apply ``q`` first, then ``p``)."""
    p, q = _q(p), _q(q)
    pw, px, py, pz = np.moveaxis(p, -1, 0)
    qw, qx, qy, qz = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            pw * qw - px * qx - py * qy - pz * qz,
            pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx,
            pw * qz + px * qy - py * qx + pz * qw,
        ],
        axis=-1,
    )


def from_rotvec(r: ArrayLike) -> NDArray[np.float64]:
    """Exponential map: rotation vector ``r`` (axis * angle, rad) -> unit quaternion.

    ``exp(r) = [cos(|r|/2), sin(|r|/2) r/|r|]``.
    """
    r = _v(r)
    theta = np.linalg.norm(r, axis=-1, keepdims=True)
    half = 0.5 * theta
    small = theta < _SMALL_ANGLE_RAD
    # sin(t/2)/t -> 1/2 - t^2/48 for small t
    safe = np.where(small, 1.0, theta)
    k = np.where(small, 0.5 - theta**2 / 48.0, np.sin(half) / safe)
    return np.concatenate([np.cos(half), k * r], axis=-1)


def to_rotvec(q: ArrayLike) -> NDArray[np.float64]:
    """Logarithm map: unit quaternion -> rotation vector (rad), angle in ``[0, pi]``."""
    q = _q(q)
    q = np.where(q[..., :1] < 0, -q, q)  # the shorter of the two equivalent rotations
    v = q[..., 1:]
    s = np.linalg.norm(v, axis=-1, keepdims=True)
    theta = 2.0 * np.arctan2(s, q[..., :1])
    small = s < _SMALL_ANGLE_RAD
    k = np.where(small, 2.0 / np.maximum(q[..., :1], _SMALL_ANGLE_RAD), theta / np.where(small, 1.0, s))
    return k * v


def rotate(q: ArrayLike, v: ArrayLike) -> NDArray[np.float64]:
    """Rotate vectors ``v`` by unit quaternions ``q``: ``q * [0, v] * conj(q)``."""
    q, v = _q(q), _v(v)
    w = q[..., :1]
    u = q[..., 1:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def rotate_inverse(q: ArrayLike, v: ArrayLike) -> NDArray[np.float64]:
    """Rotate vectors by the inverse of ``q`` (world -> body for an orientation ``q``)."""
    return rotate(conj(q), v)


def quat_to_matrix(q: ArrayLike) -> NDArray[np.float64]:
    """Rotation matrices ``(..., 3, 3)`` of unit quaternions (normalised first)."""
    qn = normalize(q)
    w, x, y, z = qn[..., 0], qn[..., 1], qn[..., 2], qn[..., 3]
    R = np.empty(qn.shape[:-1] + (3, 3))
    R[..., 0, 0] = 1 - 2 * (y * y + z * z)
    R[..., 0, 1] = 2 * (x * y - w * z)
    R[..., 0, 2] = 2 * (x * z + w * y)
    R[..., 1, 0] = 2 * (x * y + w * z)
    R[..., 1, 1] = 1 - 2 * (x * x + z * z)
    R[..., 1, 2] = 2 * (y * z - w * x)
    R[..., 2, 0] = 2 * (x * z - w * y)
    R[..., 2, 1] = 2 * (y * z + w * x)
    R[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return R


def matrix_to_quat(R: ArrayLike) -> NDArray[np.float64]:
    """Unit quaternion (``w >= 0``) of rotation matrices ``(..., 3, 3)``.

    Uses SciPy's robust conversion (Shepperd's method).
    """
    from scipy.spatial.transform import Rotation

    R = np.asarray(R, dtype=np.float64)
    if R.shape[-2:] != (3, 3):
        raise ValueError(f"rotation matrices must have shape (..., 3, 3); got {R.shape}")
    flat = R.reshape(-1, 3, 3)
    q = Rotation.from_matrix(flat).as_quat(scalar_first=True)
    q = np.where(q[:, :1] < 0, -q, q)
    return q.reshape(R.shape[:-2] + (4,))


def angle(q: ArrayLike) -> NDArray[np.float64]:
    """Rotation angle in ``[0, pi]`` (rad) of unit quaternions: ``2 atan2(|v|, |w|)``."""
    q = _q(q)
    return 2.0 * np.arctan2(np.linalg.norm(q[..., 1:], axis=-1), np.abs(q[..., 0]))


def relative_angle(p: ArrayLike, q: ArrayLike) -> NDArray[np.float64]:
    """Angle (rad) of the rotation taking ``p`` to ``q``: ``angle(conj(p) * q)``."""
    return angle(multiply(conj(p), q))


def tilt_quaternion(f_body: ArrayLike) -> NDArray[np.float64]:
    """Orientation with zero heading whose body-frame "up" is along the specific force ``f_body``.

    Returns the smallest rotation taking the body-frame unit vector ``f/|f|`` to world ``+z``,
    as a body-to-world quaternion: ``rotate(q, f/|f|) == [0, 0, 1]``. Undefined for
    ``f`` anti-parallel to ``+z`` (upside down): that case rotates about body x.
    """
    f = _v(f_body)
    n = np.linalg.norm(f, axis=-1, keepdims=True)
    if np.any(n == 0):
        raise ValueError("cannot derive a tilt from a zero specific force")
    u = f / n
    # q = normalise([1 + u.z, u x z]) with z = [0, 0, 1]: u x z = [u_y, -u_x, 0]
    w = 1.0 + u[..., 2:3]
    axis = np.concatenate([u[..., 1:2], -u[..., 0:1], np.zeros_like(w)], axis=-1)
    q = np.concatenate([w, axis], axis=-1)
    flipped = (w[..., 0] < 1e-12)
    q = np.where(flipped[..., None], np.array([0.0, 1.0, 0.0, 0.0]), q)
    return normalize(q)


def weighted_mean(q: ArrayLike, w: ArrayLike | None = None) -> NDArray[np.float64]:
    """Weighted mean orientation of quaternions ``(n, 4)``: the principal eigenvector of
    ``sum_i w_i q_i q_i^T`` (Markley et al. 2007), sign ``w >= 0``.
    """
    q = _q(q)
    if q.ndim != 2:
        raise ValueError(f"weighted_mean takes quaternions of shape (n, 4); got {q.shape}")
    w = np.full(q.shape[0], 1.0 / q.shape[0]) if w is None else np.asarray(w, dtype=np.float64)
    M = (q * w[:, None]).T @ q
    vals, vecs = np.linalg.eigh(M)
    m = vecs[:, -1]
    return m if m[0] >= 0 else -m
