"""Rotations and head kinematics shared by the sensor models, the simulator and the loop.

Frames (docs/conventions.md section 1, docs/design.md):

- {E}, the egocentric map frame: origin at the cyclopean point, fixed to the head's
  *neck* (the base of the pan-tilt unit), X right, Y down, Z forward. The map lives here;
  the paper's Fig. 11 measures azimuth "relative to the Z axis, which defines the frontal
  heading respective to the IMPEP neck".
- {H}, the head frame: the same origin, rotated by the pan and tilt joints. The cameras
  and the ears are fixed in {H}.

A head pose is the rotation matrix ``R_EH`` taking head-frame vectors to {E}:
``R_EH = R_y(pan) @ R_x(tilt)`` (pan first about the neck's vertical axis, then tilt),
so that the head's forward axis points at azimuth ``pan`` and elevation ``tilt``.

>>> import numpy as np
>>> R = head_rotation(np.radians(30.0), np.radians(10.0))
>>> [round(float(np.degrees(a)), 6) for a in direction_to_angles(R @ [0.0, 0.0, 1.0])]
[30.0, 10.0]
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "rot_x",
    "rot_y",
    "rot_z",
    "head_rotation",
    "head_angles",
    "direction_to_angles",
    "angles_to_direction",
    "is_rotation",
]


def rot_x(angle: float) -> NDArray[np.float64]:
    """Rotation about X by ``angle`` radians; positive turns +Z toward -Y (tilt up)."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(angle: float) -> NDArray[np.float64]:
    """Rotation about Y by ``angle`` radians; positive turns +Z toward +X (pan right)."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(angle: float) -> NDArray[np.float64]:
    """Rotation about Z (the line of sight) by ``angle`` radians; positive turns +X toward +Y."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def head_rotation(pan: float, tilt: float) -> NDArray[np.float64]:
    """``R_EH`` for pan and tilt joint angles in radians: ``R_y(pan) @ R_x(tilt)``."""
    return rot_y(pan) @ rot_x(tilt)


def head_angles(R_EH: ArrayLike) -> tuple[float, float]:
    """(pan, tilt) in radians of the head's forward axis ``R_EH @ [0, 0, 1]``."""
    R = np.asarray(R_EH, dtype=np.float64)
    theta, phi = direction_to_angles(R[:, 2])
    return float(theta), float(phi)


def direction_to_angles(v: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Azimuth and elevation (radians) of vectors ``(..., 3)``: ``atan2(X, Z)``, ``atan2(-Y, hypot(X, Z))``."""
    v = np.asarray(v, dtype=np.float64)
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    theta = np.arctan2(x, z)
    theta = np.where(theta <= -math.pi, math.pi, theta)
    return theta, np.arctan2(-y, np.hypot(x, z))


def angles_to_direction(theta: ArrayLike, phi: ArrayLike) -> NDArray[np.float64]:
    """Unit vectors ``(..., 3)`` for azimuth/elevation arrays in radians."""
    theta = np.asarray(theta, dtype=np.float64)
    phi = np.asarray(phi, dtype=np.float64)
    c = np.cos(phi)
    return np.stack([c * np.sin(theta), -np.sin(phi), c * np.cos(theta)], axis=-1)


def is_rotation(R: ArrayLike, *, atol: float = 1e-6) -> bool:
    """True when ``R`` is a 3x3 proper rotation (orthonormal, determinant +1)."""
    R = np.asarray(R, dtype=np.float64)
    if R.shape != (3, 3) or not np.all(np.isfinite(R)):
        return False
    return bool(np.allclose(R @ R.T, np.eye(3), atol=atol) and abs(np.linalg.det(R) - 1.0) < atol)
