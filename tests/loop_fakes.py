"""Test doubles for the perception loop: a head, toy sensor models and scripted readings.

They implement the loop's Protocols with simple, fully predictable behaviour so that the
loop's results can be recomputed by hand from the core, the models and the policy.
"""

from __future__ import annotations

import math

import numpy as np

from bvm.audition.model import SourceEstimate
from bvm.geometry import angles_to_direction
from bvm.grid import GridSpec
from bvm.loop import FakeClock, HeadPose

FREE = (1.0, 0.4)       # (P(Z|O=0), P(Z|O=1)) for a cell seen empty
OCCUPIED = (0.4, 1.0)   # for the cell at the measured depth


class InstantHead:
    """Moves to the commanded pose at once; ``busy_s`` advances a fake clock per command (compute time)."""

    def __init__(self, clock: FakeClock | None = None, *, busy_s: float = 0.0) -> None:
        self._pose = HeadPose(0.0, 0.0)
        self.commands: list[tuple[float, float]] = []
        self.clock = clock
        self.busy_s = busy_s

    def pose(self) -> HeadPose:
        return self._pose

    def command(self, pan: float, tilt: float) -> None:
        self.commands.append((pan, tilt))
        self._pose = HeadPose(pan, tilt)
        if self.clock is not None and self.busy_s:
            self.clock.advance(self.busy_s)


class PointVisionModel:
    """"Disparity" is a point (3,) in the head frame (metres): free in front of it, occupied at it."""

    def __init__(self, spec: GridSpec) -> None:
        self.spec = spec

    def likelihood(self, disparity: np.ndarray, confidence: np.ndarray, *, R_EH: np.ndarray,
                   occupancy: np.ndarray | None = None) -> np.ndarray:
        L = np.ones((2, *self.spec.shape), dtype=np.float32)
        p = np.asarray(R_EH) @ np.asarray(disparity, dtype=np.float64)
        idx, inside = self.spec.points_to_index(p[None])
        if inside[0]:
            i, j, k = idx[0]
            c = float(confidence)
            L[0, :i, j, k] = FREE[0]
            L[1, :i, j, k] = FREE[1] ** c
            L[0, i, j, k] = OCCUPIED[0] ** c
            L[1, i, j, k] = OCCUPIED[1]
        return L


class AzimuthAuditionModel:
    """Cues are a head-frame azimuth (radians) at zero elevation: a column of raised occupancy."""

    def likelihood(self, cues: float, spec: GridSpec, *, R_EH: np.ndarray) -> np.ndarray:
        L = np.ones((2, *spec.shape), dtype=np.float32)
        j, k = self._column(cues, spec, R_EH)
        L[0, :, j, k] = 0.7
        return L

    def source_posterior(self, cues: float, spec: GridSpec, *, R_EH: np.ndarray) -> SourceEstimate:
        post = np.full(spec.shape, 0.05, dtype=np.float32)
        j, k = self._column(cues, spec, R_EH)
        post[0, j, k] = 0.9
        return SourceEstimate(post, float(spec.theta_centers[j]), float(spec.phi_centers[k]),
                              float(spec.rho_centers[0]), True)

    @staticmethod
    def _column(cues: float, spec: GridSpec, R_EH: np.ndarray) -> tuple[int, int]:
        d = np.asarray(R_EH) @ angles_to_direction(float(cues), 0.0)
        idx, inside = spec.points_to_index(1.5 * d[None])
        assert inside[0]
        return int(idx[0, 1]), int(idx[0, 2])


def point_at(theta_deg: float, phi_deg: float, rho_m: float) -> np.ndarray:
    """A point (3,) at the given azimuth, elevation (degrees) and distance (metres)."""
    return rho_m * angles_to_direction(math.radians(theta_deg), math.radians(phi_deg))
