"""Input problems the vestibular filter reports, each once, from robust statistics of its input.

A single odd sample is never enough (fast rotations dip ``|accel|`` below g for a sample or
two, a tap spikes it): each finding rests on a window of samples or on a sustained run.

- ``"g"``: the median ``|accel|`` over a window of :data:`CHECK_WINDOW_SAMPLES` samples lies in
  ``(0.5, 1.5)``: the accelerometer looks like it reports g, not m/s^2.
- ``"deg"``: at least :data:`MIN_EVIDENCE_SAMPLES` gyro readings of a window exceed
  ``max_plausible_rate_rad_s`` (2000 deg/s): deg/s passed where rad/s is expected.
- ``"free_fall"``: ``|accel|`` below ``free_fall_accel_m_s2`` for ``free_fall_min_s`` in a row:
  a free fall, or a dead / all-zero accelerometer (no tilt information meanwhile).

>>> import numpy as np
>>> from bvm.vestibular.config import VestibularConfig
>>> acc = np.tile([0.0, 0.0, 1.0], (300, 1))  # in g
>>> sorted(batch_findings(np.zeros((300, 3)), acc, np.full(300, 0.01), VestibularConfig()))
['g']
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from bvm.vestibular.config import VestibularConfig

__all__ = ["CHECK_WINDOW_SAMPLES", "MIN_EVIDENCE_SAMPLES", "G_UNITS_NORM_RANGE", "InputMonitor",
           "batch_findings", "window_findings", "free_fall_message"]

#: Samples per check window.
CHECK_WINDOW_SAMPLES = 256
#: Readings beyond the plausible range needed in one window before "deg/s?" is reported.
MIN_EVIDENCE_SAMPLES = 3
#: An accelerometer whose median norm is in this range looks like it reports g, not m/s^2.
G_UNITS_NORM_RANGE = (0.5, 1.5)


def window_findings(gyro_absmax: NDArray[np.float64], accel_norm: NDArray[np.float64],
                    config: VestibularConfig) -> dict[str, str]:
    """Findings ``{key: message}`` of one window: ``gyro_absmax`` (m,) the largest |component| per
    sample, ``accel_norm`` (m,) ``|accel|`` (NaN for missing samples)."""
    out: dict[str, str] = {}
    n = accel_norm[np.isfinite(accel_norm)]
    lo, hi = G_UNITS_NORM_RANGE
    if n.size and lo < float(np.median(n)) < hi:
        out["g"] = (f"median accelerometer norm {float(np.median(n)):.3g} m/s^2 over {n.size} samples: is it in "
                    f"g? Pass m/s^2 (multiply by {config.gravity_m_s2})")
    g = gyro_absmax[np.isfinite(gyro_absmax)]
    big = int(np.sum(g > config.max_plausible_rate_rad_s))
    if big >= MIN_EVIDENCE_SAMPLES:
        out["deg"] = (f"{big} gyro readings in {g.size} exceed {config.max_plausible_rate_rad_s:.3g} rad/s "
                      f"(2000 deg/s; largest {g.max():.3g}): is it in deg/s? Pass rad/s (np.radians)")
    return out


def free_fall_message(t_start_s: float, config: VestibularConfig) -> str:
    """The ``"free_fall"`` message for a run starting ``t_start_s`` seconds after the first sample."""
    return (f"accelerometer |a| < {config.free_fall_accel_m_s2:g} m/s^2 for >= {config.free_fall_min_s:g} s "
            f"from t = {t_start_s:.3f} s: a free fall, or a dead / all-zero accelerometer. No tilt "
            f"information meanwhile (gyro only); before a first sample within {config.accel_gate_m_s2:g} m/s^2 "
            f"of g the orientation is NaN")


def batch_findings(gyro: NDArray[np.float64], accel: NDArray[np.float64], dt: NDArray[np.float64],
                   config: VestibularConfig) -> dict[str, str]:
    """Findings over a whole recording (windows of :data:`CHECK_WINDOW_SAMPLES`, or one window when shorter).

    ``gyro``, ``accel`` (n, 3) with NaN for missing samples; ``dt`` (n,) the step before each sample.
    """
    monitor = InputMonitor(config)
    out = monitor.push(gyro, accel, dt)
    if gyro.shape[0] < CHECK_WINDOW_SAMPLES:
        out.update({k: v for k, v in monitor.flush().items() if k not in out})
    return out


class InputMonitor:
    """Streaming findings: feed chunks of samples, get each finding once (:func:`batch_findings` for a record)."""

    def __init__(self, config: VestibularConfig) -> None:
        self.config = config
        self._absmax = np.empty(CHECK_WINDOW_SAMPLES)  # the window being filled, and how full it is
        self._norm = np.empty(CHECK_WINDOW_SAMPLES)
        self._fill = 0
        self._low_s = 0.0
        self._low_start = 0.0
        self._t: float | None = None
        self.reported: set[str] = set()

    def push(self, gyro: NDArray[np.float64], accel: NDArray[np.float64], dt: NDArray[np.float64]) -> dict[str, str]:
        """Findings not reported before, after these samples (``gyro``, ``accel`` (n, 3); ``dt`` (n,) s)."""
        c = self.config
        new: dict[str, str] = {}
        absmax = np.max(np.abs(gyro), axis=1)  # NaN for a missing sample
        norm = np.sqrt(np.sum(accel * accel, axis=1))
        w, k = CHECK_WINDOW_SAMPLES, 0
        while k < norm.shape[0]:
            m = min(w - self._fill, norm.shape[0] - k)
            self._absmax[self._fill:self._fill + m] = absmax[k:k + m]
            self._norm[self._fill:self._fill + m] = norm[k:k + m]
            self._fill += m
            k += m
            if self._fill == w:
                for key, msg in window_findings(self._absmax, self._norm, c).items():
                    new.setdefault(key, msg)
                self._fill = 0
        # seconds since the first sample, per sample
        t0 = -dt[0] if self._t is None else self._t
        t = t0 + np.cumsum(dt)
        self._t = float(t[-1])
        # sustained runs of |a| below the free-fall level (a run may continue from the previous chunk)
        low = norm < c.free_fall_accel_m_s2  # False for NaN
        if low.any():
            n = norm.shape[0]
            ld = np.where(low, dt, 0.0)
            cs = np.cumsum(ld)
            start = low & ~np.concatenate([[self._low_s > 0.0], low[:-1]])
            s0 = np.maximum.accumulate(np.where(start, np.arange(n), -1))  # -1: the run carried in
            si = np.maximum(s0, 0)
            run = np.where(s0 >= 0, cs - cs[si] + ld[si], self._low_s + cs)
            begin = np.where(s0 >= 0, t[si], self._low_start)
            hit = np.flatnonzero(low & (run >= c.free_fall_min_s))
            if hit.size:
                new.setdefault("free_fall", free_fall_message(float(begin[hit[0]]), c))
            self._low_s, self._low_start = (float(run[-1]), float(begin[-1])) if low[-1] else (0.0, 0.0)
        else:
            self._low_s = 0.0
        if not new:
            return new
        new = {k: v for k, v in new.items() if k not in self.reported}
        self.reported.update(new)
        return new

    def flush(self) -> dict[str, str]:
        """Findings of the samples still waiting for a full window (a recording shorter than one)."""
        if not self._fill:
            return {}
        new = {k: v for k, v in window_findings(self._absmax[:self._fill], self._norm[:self._fill],
                                                self.config).items() if k not in self.reported}
        self.reported.update(new)
        return new
