"""Egomotion from the vestibular filter: the map's rotation increment per loop step.

:class:`VestibularEgomotion` implements the loop's :class:`~bvm.loop.interfaces.Egomotion`
protocol with ``bvm.vestibular``. For every inertial sample of a step it

1. forms the residual of the gyro against the joints' own rate (encoders: the sample's
   ``R_EH``, or the step's pose with the joints moving uniformly between steps), which
   :class:`bvm.vestibular.base.BaseMotion` tests for base motion and, while the base is still,
   averages into the gyro bias, during gaze shifts too;
2. feeds the sample to a ``VestibularFilter`` with that bias (``dt`` = the gap to the previous
   sample), giving the IMU's orientation in the world and so the base (neck, map) frame's,
   ``R_WE = R_WH R_EH^T``.

The map is rotated only for what the base really did: while the base is still the base frame
is re-anchored at every still window and the increment is ``(0, 0)``, whatever the filter's
heading drifts; once a movement is detected the increment is the rotation of the base frame
from the anchor (the start of the movement: one window, 0.1 s by default, late) to now, as
``bvm.vestibular.increment_from_rotation`` gives it to ``BVM.rotate``. Until the filter has its
first orientation (it initialises from the accelerometer) the increment is ``(0, 0)``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation, Slerp

from bvm.loop.interfaces import InertialSample
from bvm.vestibular import increment_from_rotation
from bvm.vestibular.quaternion import quat_to_matrix
from bvm.vestibular.base import BaseMotion, joint_rate

__all__ = ["VestibularEgomotion"]


class VestibularEgomotion:
    """Adapter: vestibular filter + base-motion test -> per-step map rotation increments.

    Parameters
    ----------
    vestibular : bvm.vestibular.VestibularFilter
        Its ``update_batch(gyro, accel, dt, gyro_bias_rad_s=, gyro_bias_var_rad2_s2=)`` gives the
        orientation at each sample; its ``config`` sets the base-motion test.
    R_head_imu : (3, 3) array
        IMU-to-head mounting rotation (``bvm.vestibular.rotation_increment``).
    imu_on_head : bool
        True when the IMU turns with the pan/tilt joints (then their motion is removed);
        False for an IMU on the base (the joints play no part).
    """

    def __init__(self, vestibular: Any, *, R_head_imu: ArrayLike = np.eye(3), imu_on_head: bool = True) -> None:
        self.vestibular = vestibular
        self.base = BaseMotion(vestibular.config)
        self.R_head_imu = np.asarray(R_head_imu, dtype=np.float64)
        self.imu_on_head = bool(imu_on_head)
        self._t_last: float | None = None
        self._J_last = np.eye(3)
        self._R_WE: NDArray[np.float64] | None = None  # base frame at the latest sample with an estimate
        self._anchor: NDArray[np.float64] | None = None  # base frame the map was last aligned to
        self._map_started = False  # the map's frame is the base's at the end of the first step with an estimate

    def _joints(self, t: NDArray[np.float64], samples: Sequence[InertialSample],
                R_EH: NDArray[np.float64]) -> NDArray[np.float64]:
        """(n, 3, 3) the joint pose at each sample: its own ``R_EH``, else interpolated from the last
        one to the step's (the identity for an IMU on the base)."""
        n = t.shape[0]
        if not self.imu_on_head:
            return np.broadcast_to(np.eye(3), (n, 3, 3))
        if all(s.R_EH is not None for s in samples):
            return np.stack([np.asarray(s.R_EH, dtype=np.float64) for s in samples])
        if self._t_last is None or t[-1] <= self._t_last:
            return np.broadcast_to(R_EH, (n, 3, 3))
        t0, t1 = self._t_last, t[-1]
        slerp = Slerp([t0, t1], Rotation.from_matrix(np.stack([self._J_last, R_EH])))
        return slerp(np.clip(t, t0, t1)).as_matrix()

    def _base_frame(self, q: NDArray[np.float64], J: NDArray[np.float64], k: int,
                    ok: NDArray[np.bool_]) -> NDArray[np.float64] | None:
        """The base (map) frame in the world at sample ``k``, ``R_WE = R(q) R_HI^T J^T``, or None before
        the filter's first estimate."""
        if not ok[k]:
            return None
        return quat_to_matrix(q[k]) @ self.R_head_imu.T @ J[k].T

    def _segment(self, moved: NDArray[np.float64], R_WE: NDArray[np.float64] | None) -> NDArray[np.float64]:
        """Compose the base rotation from the anchor to ``R_WE`` onto ``moved``; re-anchor there."""
        if R_WE is None:
            return moved
        if self._anchor is not None:
            moved = moved @ (self._anchor.T @ R_WE)
        self._anchor = R_WE
        return moved

    def increment(self, samples: Sequence[InertialSample], *, R_EH: NDArray[np.float64]) -> tuple[float, float]:
        R_EH = np.asarray(R_EH, dtype=np.float64)
        # The very first sample only starts the clock (no dt); repeated or older stamps are ignored.
        fresh: list[InertialSample] = []
        for s in samples:
            last = fresh[-1].t if fresh else self._t_last
            if last is None:
                self._t_last = s.t
                self._J_last = np.asarray(s.R_EH, dtype=np.float64) if s.R_EH is not None else R_EH
            elif s.t > last:
                fresh.append(s)
        if fresh:
            t = np.array([s.t for s in fresh])
            dt = np.diff(np.concatenate([[self._t_last], t]))
            gyro = np.array([s.gyro for s in fresh], dtype=np.float64)
            accel = np.array([s.accel for s in fresh], dtype=np.float64)
            J = self._joints(t, fresh, R_EH)
            # the gyro minus the joints' rate: bias + the base's rotation (bvm.vestibular.base)
            J_prev = np.concatenate([self._J_last[None], J[:-1]])
            w_joint = joint_rate(J_prev, J, dt, self.R_head_imu) if self.imu_on_head else np.zeros_like(gyro)
            residual = gyro - w_joint
            track = self.vestibular.update_batch(gyro, accel, dt, gyro_bias_rad_s=self.base.bias,
                                                 gyro_bias_var_rad2_s2=self.base.bias_var)
            ok = np.all(np.isfinite(track.orientation), axis=1)
            valid = np.all(np.isfinite(residual), axis=1)
            moved = np.eye(3)
            for k in range(t.shape[0]):
                event = self.base.push(residual[k], float(dt[k])) if valid[k] else None
                if event in ("still", "stop"):
                    R_WE = self._base_frame(track.orientation, J, k, ok)
                    if event == "still":
                        self._anchor = R_WE if R_WE is not None else self._anchor  # drop the filter's drift
                    else:
                        moved = self._segment(moved, R_WE)
            last = self._base_frame(track.orientation, J, t.shape[0] - 1, ok)
            self._R_WE = last if last is not None else self._R_WE
            self._t_last, self._J_last = float(t[-1]), J[-1]
        else:
            moved = np.eye(3)
        if not self._map_started:
            self._map_started = self._R_WE is not None
            self._anchor = self._R_WE
            return 0.0, 0.0
        if self.base.mode == "moving":
            moved = self._segment(moved, self._R_WE)
        d_theta, d_phi = increment_from_rotation(moved)
        if not (math.isfinite(d_theta) and math.isfinite(d_phi)):
            return 0.0, 0.0
        return d_theta, d_phi
