"""Egomotion from the vestibular filter: the map's rotation increment per loop step.

:class:`VestibularEgomotion` implements the loop's :class:`~bvm.loop.interfaces.Egomotion`
protocol with ``bvm.vestibular``: it feeds every inertial sample of a step to a
``VestibularFilter`` (``dt`` = the gap to the previous sample) and returns
``bvm.vestibular.rotation_increment(q_at_previous_step, q_now)``, the ``(d_theta, d_phi)``
that ``BVM.rotate`` takes. When the IMU rides on the head above the pan/tilt joints, the
head poses ``R_EH`` at the two steps are passed along so that the joints' own motion is
removed and only the base's rotation (the map frame {E}) remains.

Until the filter has its first orientation (it initialises from the accelerometer) the
increment is ``(0, 0)``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bvm.loop.interfaces import InertialSample

__all__ = ["VestibularEgomotion"]


class VestibularEgomotion:
    """Adapter: vestibular filter -> per-step map rotation increments.

    Parameters
    ----------
    vestibular : bvm.vestibular.VestibularFilter
        Any object with ``update(gyro_rad_s, accel_m_s2, dt_s)`` returning an estimate with
        ``orientation`` (quaternion ``[w, x, y, z]``) and ``initialized``.
    R_head_imu : (3, 3) array
        IMU-to-head mounting rotation (``bvm.vestibular.rotation_increment``); from a
        calibration file with :meth:`from_calibration`.
    imu_on_head : bool
        True when the IMU turns with the pan/tilt joints (then their motion is removed).
    """

    def __init__(self, vestibular: Any, *, R_head_imu: ArrayLike = np.eye(3), imu_on_head: bool = True) -> None:
        self.vestibular = vestibular
        self.R_head_imu = np.asarray(R_head_imu, dtype=np.float64)
        self.imu_on_head = bool(imu_on_head)
        self._t_last: float | None = None
        self._q_step: NDArray[np.float64] | None = None
        self._R_EH_step: NDArray[np.float64] | None = None

    @classmethod
    def from_calibration(cls, vestibular: Any, path: str | Path, *, imu_on_head: bool = True) -> "VestibularEgomotion":
        """The adapter with ``R_head_imu`` from a ``bvm calibrate-imu-camera`` result file
        (:func:`bvm.vision.imu_camera.load_imu_camera_calibration`)."""
        from bvm.vision.imu_camera import load_imu_camera_calibration

        return cls(vestibular, R_head_imu=load_imu_camera_calibration(path), imu_on_head=imu_on_head)

    def increment(self, samples: Sequence[InertialSample], *, R_EH: NDArray[np.float64]) -> tuple[float, float]:
        from bvm.vestibular import rotation_increment

        q_now = None
        for s in samples:
            # The very first sample only starts the clock (no dt); repeated stamps are ignored.
            if self._t_last is not None and s.t > self._t_last:
                est = self.vestibular.update(s.gyro, s.accel, s.t - self._t_last)
                if est.initialized:
                    q_now = np.asarray(est.orientation, dtype=np.float64)
            if self._t_last is None or s.t > self._t_last:
                self._t_last = s.t
        if q_now is None:
            return 0.0, 0.0
        R_now = np.asarray(R_EH, dtype=np.float64)
        if self._q_step is None:
            self._q_step, self._R_EH_step = q_now, R_now
            return 0.0, 0.0
        if self.imu_on_head:
            d = rotation_increment(self._q_step, q_now, R_head_imu=self.R_head_imu,
                                   R_EH_prev=self._R_EH_step, R_EH_now=R_now)
        else:
            d = rotation_increment(self._q_step, q_now, R_head_imu=self.R_head_imu)
        self._q_step, self._R_EH_step = q_now, R_now
        d_theta, d_phi = float(d[0]), float(d[1])
        if not (math.isfinite(d_theta) and math.isfinite(d_phi)):
            return 0.0, 0.0
        return d_theta, d_phi
