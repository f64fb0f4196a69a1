"""The bridge from the vestibular estimate to the map: rotation increments for ``BVM.rotate``.

Frames: the vestibular filter gives ``q``, the IMU's orientation in a gravity-aligned world
(body-to-world). The head frame {H} of docs/conventions.md section 1 is X right, Y down, Z forward. The
IMU is mounted on the head with the fixed rotation ``R_head_imu`` taking IMU-frame vectors to
head-frame vectors (``v_H = R_head_imu @ v_IMU``); the default identity means the IMU's axes
are the head's axes. :data:`R_HEAD_IMU_FLU` is the mounting of an IMU whose axes are
x forward, y left, z up (the usual body convention). The head's orientation in the world is
``R_WH = R(q) @ R_head_imu.T``.

Sign convention of the increments (the one ``BVM.rotate`` takes): ``d_theta`` and ``d_phi``
are the azimuth and elevation, in the *previous* head frame, of the *new* forward axis:
``f = R_WH_prev^T R_WH_now [0, 0, 1]``, ``d_theta = atan2(f_x, f_z)``,
``d_phi = atan2(-f_y, hypot(f_x, f_z))``. Turning the head right by ``+a`` gives
``d_theta = +a``; pitching it up by ``+b`` gives ``d_phi = +b``. World-fixed content then sits
at ``theta - d_theta`` (and ``phi - d_phi``) in the head-fixed map, so
``BVM.rotate(d_theta, d_phi)`` shifts the map's content by ``-d_theta`` and ``-d_phi``.
Roll about the line of sight cannot be expressed as an index shift and is left out.

>>> import numpy as np
>>> from bvm.vestibular import quaternion as Q
>>> q0 = Q.IDENTITY
>>> q1 = Q.from_rotvec([0.0, np.radians(10.0), 0.0])  # +10 deg about head Y (down): a turn to the right
>>> [round(float(np.degrees(a)), 6) + 0.0 for a in rotation_increment(q0, q1)]
[10.0, 0.0]
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bvm.geometry import is_rotation
from bvm.vestibular import quaternion as Q

__all__ = ["rotation_increment", "increment_from_rotation", "head_orientation_relative", "head_in_world",
           "R_HEAD_IMU_FLU"]

#: Mounting of an IMU with axes x forward, y left, z up: head X (right) = -y, Y (down) = -z, Z (forward) = x.
R_HEAD_IMU_FLU = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])


def _mounting(R_head_imu: ArrayLike) -> NDArray[np.float64]:
    R = np.asarray(R_head_imu, dtype=np.float64)
    if not is_rotation(R):
        raise ValueError(f"R_head_imu must be a 3x3 proper rotation (IMU vectors -> head vectors); got {R!r}")
    return R


def head_in_world(q: ArrayLike, *, R_head_imu: ArrayLike = np.eye(3)) -> NDArray[np.float64]:
    """``R_WH = R(q) @ R_head_imu.T`` (…, 3, 3): head-frame vectors to world vectors."""
    return Q.quat_to_matrix(q) @ _mounting(R_head_imu).T


def head_orientation_relative(q_start: ArrayLike, q: ArrayLike, *,
                              R_head_imu: ArrayLike = np.eye(3)) -> NDArray[np.float64]:
    """The head's orientation relative to its starting pose, ``R_WH_start^T R_WH`` (…, 3, 3):
    takes current head-frame vectors to the start head frame. With the map frame fixed at
    the start pose, this is the ``R_EH`` the sensor models take.

    >>> import numpy as np
    >>> from bvm.geometry import head_rotation
    >>> from bvm.vestibular import quaternion as Q
    >>> R = head_orientation_relative(Q.IDENTITY, Q.matrix_to_quat(head_rotation(0.3, 0.1)))
    >>> bool(np.allclose(R, head_rotation(0.3, 0.1)))
    True
    """
    R0 = head_in_world(q_start, R_head_imu=R_head_imu)
    R1 = head_in_world(q, R_head_imu=R_head_imu)
    return np.swapaxes(R0, -1, -2) @ R1


def rotation_increment(q_prev: ArrayLike, q_now: ArrayLike, *, R_head_imu: ArrayLike = np.eye(3),
                       R_EH_prev: ArrayLike | None = None, R_EH_now: ArrayLike | None = None):
    """``(d_theta, d_phi)`` radians: the head's rotation from ``q_prev`` to ``q_now`` as azimuth
    and elevation increments in the previous head frame (see the module doc for the sign:
    a turn to the right by ``+a`` gives ``d_theta = +a``; ``BVM.rotate`` shifts content by ``-a``).

    ``q_prev``, ``q_now``: IMU orientations (…, 4) from the vestibular filter (broadcast).
    ``R_head_imu``: IMU-to-head mounting rotation (3, 3).
    ``R_EH_prev``, ``R_EH_now``: if the IMU rides on the head above pan/tilt joints, pass the
    joints' head poses ``R_EH`` at both times: the increment is then the rotation of the neck
    frame {E} (the map frame), i.e. the base egomotion alone, ``R_WE = R_WH R_EH^T``.
    Returns floats for single quaternions, arrays otherwise.
    """
    Rp = head_in_world(q_prev, R_head_imu=R_head_imu)
    Rn = head_in_world(q_now, R_head_imu=R_head_imu)
    if (R_EH_prev is None) != (R_EH_now is None):
        raise ValueError("give both R_EH_prev and R_EH_now (the joint poses at both times) or neither")
    if R_EH_prev is not None:
        Ep, En = np.asarray(R_EH_prev, dtype=np.float64), np.asarray(R_EH_now, dtype=np.float64)
        if Ep.shape[-2:] != (3, 3) or En.shape[-2:] != (3, 3):
            raise ValueError(f"R_EH_prev and R_EH_now must be (..., 3, 3); got {Ep.shape}, {En.shape}")
        Rp = Rp @ np.swapaxes(Ep, -1, -2)
        Rn = Rn @ np.swapaxes(En, -1, -2)
    # forward axis now, in the previous frame: f = R_prev^T R_now e_z
    return increment_from_rotation(np.swapaxes(Rp, -1, -2) @ Rn)


def increment_from_rotation(dR: ArrayLike):
    """``(d_theta, d_phi)`` radians of a head-frame rotation ``dR`` (…, 3, 3) from a previous pose
    to the current one (``R_prev^T R_now``): the azimuth and elevation of the new forward axis
    ``dR [0, 0, 1]`` in the previous frame (the sign convention of the module doc).

    >>> from bvm.geometry import head_rotation
    >>> [round(float(np.degrees(a)), 6) + 0.0 for a in increment_from_rotation(head_rotation(0.2, 0.0))]
    [11.459156, 0.0]
    """
    dR = np.asarray(dR, dtype=np.float64)
    f = dR[..., :, 2]
    d_theta = np.arctan2(f[..., 0], f[..., 2])
    d_phi = np.arctan2(-f[..., 1], np.hypot(f[..., 0], f[..., 2]))
    if d_theta.ndim == 0:
        return float(d_theta), float(d_phi)
    return d_theta, d_phi
