"""What the perception loop talks to: sensors, sensor models, the head and the clock.

Everything is a :class:`typing.Protocol`, so the same loop drives the simulator, a replayed
recording or real hardware; the loop never looks into an implementation. Times are seconds
on the loop's :class:`Clock`; angles radians; a likelihood is the float32 ``(2, *spec.shape)``
array of docs/design.md.

A *source* is polled once per step and never blocks: ``poll()`` returns every reading that
has arrived since the previous call (possibly none), each stamped with its capture time
``t``. Vision and audition readings are either raw measurements (:class:`StereoFrame`,
:class:`BinauralFrame`, turned into likelihoods by the loop's sensor models) or ready-made
likelihoods (:class:`LikelihoodFrame`, e.g. from a recording).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from bvm.geometry import head_rotation
from bvm.grid import GridSpec

__all__ = [
    "HeadPose",
    "StereoFrame",
    "BinauralFrame",
    "LikelihoodFrame",
    "InertialSample",
    "AuditoryInterest",
    "Clock",
    "Head",
    "VisionSource",
    "AudioSource",
    "InertialSource",
    "VisionModel",
    "AuditionModel",
    "SourcePosterior",
    "Egomotion",
]


# ------------------------------------------------------------------------ readings
@dataclass(frozen=True)
class HeadPose:
    """Pan and tilt joint angles (radians); ``R_EH = R_y(pan) R_x(tilt)`` (bvm.geometry)."""

    pan: float
    tilt: float

    @property
    def R_EH(self) -> NDArray[np.float64]:
        return head_rotation(self.pan, self.tilt)


@dataclass(frozen=True)
class StereoFrame:
    """A disparity map and its confidence (the vision model's inputs), captured at ``t``.

    ``R_EH`` is the head pose at capture; None means "use the head pose at the step".
    """

    t: float
    disparity: NDArray[Any]
    confidence: NDArray[Any]
    R_EH: NDArray[np.float64] | None = None


@dataclass(frozen=True)
class BinauralFrame:
    """Binaural cues (whatever the audition model takes), captured at ``t``; ``R_EH`` as above."""

    t: float
    cues: Any
    R_EH: NDArray[np.float64] | None = None


@dataclass(frozen=True)
class LikelihoodFrame:
    """A ready-made likelihood ``(2, *spec.shape)`` for time ``t`` (recordings, simulators).

    For audition, ``interest`` may carry the auditory direction of interest.
    """

    t: float
    likelihood: NDArray[np.float32]
    interest: "AuditoryInterest | None" = None


@dataclass(frozen=True)
class InertialSample:
    """One IMU sample at ``t``: angular velocity ``gyro`` (rad/s) and specific force ``accel`` (m/s^2), head frame.

    ``R_EH``: the joints' head pose read from the encoders at ``t``, if the source has it (it
    lets the egomotion learn the gyro bias during gaze shifts; without it the head pose at
    the step is used and the joints are taken to move uniformly between steps).
    """

    t: float
    gyro: NDArray[np.float64]
    accel: NDArray[np.float64]
    R_EH: NDArray[np.float64] | None = None


@dataclass(frozen=True)
class AuditoryInterest:
    """The auditory direction of interest: the MAP direction of ``P(S_C = 1 | Z, C)`` (Fig. 6, question 2).

    ``theta``/``phi`` in radians (map frame), ``probability`` its posterior, ``t`` the cue time.
    """

    theta: float
    phi: float
    probability: float
    t: float


# ------------------------------------------------------------------------ protocols
@runtime_checkable
class Clock(Protocol):
    """Seconds on a monotonic time base; ``sleep`` blocks (or, for a fake clock, advances time)."""

    def now(self) -> float: ...

    def sleep(self, seconds: float) -> None: ...


@runtime_checkable
class Head(Protocol):
    """The pan-tilt unit: its current pose and a gaze command (joint angles, radians)."""

    def pose(self) -> HeadPose: ...

    def command(self, pan: float, tilt: float) -> None: ...


@runtime_checkable
class VisionSource(Protocol):
    def poll(self) -> Sequence[StereoFrame | LikelihoodFrame]: ...


@runtime_checkable
class AudioSource(Protocol):
    def poll(self) -> Sequence[BinauralFrame | LikelihoodFrame]: ...


@runtime_checkable
class InertialSource(Protocol):
    def poll(self) -> Sequence[InertialSample]: ...


@runtime_checkable
class VisionModel(Protocol):
    """Stereo sensor model (eqs. 10-11): disparity + confidence -> likelihood in the map's index space.

    ``occupancy`` is the map's current ``P(O=1)`` (``spec.shape``), handed in when
    ``LoopConfig.occlusion_prior == "map"``: the prior of the cells that may occlude or be
    occluded along each ray (``bvm.vision.VisionSensorModel.likelihood``); None otherwise.
    """

    def likelihood(self, disparity: NDArray[Any], confidence: NDArray[Any], *, R_EH: NDArray[np.float64],
                   occupancy: NDArray[np.float32] | None = None) -> NDArray[np.float32]: ...


class SourcePosterior(Protocol):
    """Question 2 of the binaural model (``bvm.audition.model.SourceEstimate``).

    ``prob``: ``P(S_C = 1 | Z, C)`` per cell (``spec.shape``); ``theta``, ``phi``: the MAP
    cell's direction (radians, map frame); ``detected``: False when no sound was detected.
    """

    @property
    def prob(self) -> NDArray[np.floating]: ...

    @property
    def theta(self) -> float: ...

    @property
    def phi(self) -> float: ...

    @property
    def detected(self) -> bool: ...


@runtime_checkable
class AuditionModel(Protocol):
    """Binaural sensor model (Fig. 6), e.g. ``bvm.audition.BinauralSensorModel``: question 1
    (the likelihood) and question 2 (the source posterior and its MAP direction)."""

    def likelihood(self, cues: Any, spec: GridSpec, *, R_EH: NDArray[np.float64]) -> NDArray[np.float32]: ...

    def source_posterior(self, cues: Any, spec: GridSpec, *, R_EH: NDArray[np.float64]) -> SourcePosterior: ...


@runtime_checkable
class Egomotion(Protocol):
    """Turns inertial samples into the map's rotation increment since the previous call.

    Returns ``(d_theta, d_phi)`` in radians, to be passed to ``BVM.rotate`` unchanged (the
    vestibular estimate of the *base* rotation, joint motion removed; section II-B.2).
    ``R_EH`` is the head's joint pose at the step (for an IMU riding on the joints).
    """

    def increment(self, samples: Sequence[InertialSample], *, R_EH: NDArray[np.float64]) -> tuple[float, float]: ...
