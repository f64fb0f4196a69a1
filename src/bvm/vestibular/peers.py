"""Peer orientation filters run the way the benchmark and the accuracy tests run them (6-axis, no magnetometer).

- x-io Fusion (``imufusion``): ENU convention, gain 0.5, 2000 deg/s gyro range, 10 deg
  acceleration rejection with a 5 s recovery timeout, and its gyro-offset corrector;
- the ``ahrs`` package's Madgwick (its default gain 0.033) and Mahony (its defaults k_P 1,
  k_I 0.3), ``updateIMU``, started at the accelerometer's tilt like ours.

The packages are the ``peers`` extra (``pip install -e '.[peers]'``); they are imported when a
peer runs. Inputs as :class:`bvm.vestibular.VestibularFilter` takes them (rad/s, m/s^2 with
+g up at rest, a constant sample rate); outputs ``(n, 4)`` quaternions ``[w, x, y, z]``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from bvm.vestibular import quaternion as Q
from bvm.vestibular.config import STANDARD_GRAVITY_M_S2

__all__ = ["PEERS", "run_peer"]

#: Peer names accepted by :func:`run_peer`.
PEERS = ("imufusion", "madgwick", "mahony")


def _fusion(gyro: NDArray[np.float64], accel: NDArray[np.float64], fs: float) -> NDArray[np.float64]:
    import imufusion

    ahrs = imufusion.Ahrs()
    s = imufusion.AhrsSettings()
    s.convention = imufusion.CONVENTION_ENU
    s.gain = 0.5
    s.sample_rate = fs
    s.gyroscope_range = 2000.0  # deg/s
    s.acceleration_rejection = 10.0  # deg
    s.rejection_timeout = int(5 * fs)  # samples
    ahrs.set_settings(s)
    offset = imufusion.Bias()
    bs = imufusion.BiasSettings()
    bs.sample_rate = fs
    offset.set_settings(bs)
    gd, ag = np.degrees(gyro), accel / STANDARD_GRAVITY_M_S2
    out = np.empty((gyro.shape[0], 4))
    for k in range(gyro.shape[0]):
        ahrs.update_no_magnetometer(offset.update(gd[k]), ag[k])
        out[k] = ahrs.get_quaternion()
    return out


def _ahrs(gyro: NDArray[np.float64], accel: NDArray[np.float64], fs: float, name: str) -> NDArray[np.float64]:
    from ahrs.filters import Madgwick, Mahony

    f = Madgwick(frequency=fs) if name == "madgwick" else Mahony(frequency=fs)
    q = Q.tilt_quaternion(accel[0])
    out = np.empty((gyro.shape[0], 4))
    for k in range(gyro.shape[0]):
        q = f.updateIMU(q, gyro[k], accel[k])
        out[k] = q
    return out


def run_peer(name: str, gyro_rad_s: NDArray[np.float64], accel_m_s2: NDArray[np.float64],
             rate_hz: float) -> NDArray[np.float64]:
    """Run peer ``name`` (one of :data:`PEERS`) on ``(n, 3)`` gyro and accelerometer arrays at ``rate_hz``."""
    if name not in PEERS:
        raise ValueError(f"unknown peer {name!r}; choose from {PEERS}")
    gyro = np.ascontiguousarray(gyro_rad_s, dtype=np.float64)
    accel = np.ascontiguousarray(accel_m_s2, dtype=np.float64)
    if name == "imufusion":
        return _fusion(gyro, accel, rate_hz)
    return _ahrs(gyro, accel, rate_hz, name)
