"""A bag's streams seen through the loop's interfaces (``bvm.loop.interfaces``): replay, open loop.

The clock is the bag's time (:class:`ReplayClock`, seconds from the bag's origin, advanced by the
loop's sleeps); each source hands the loop the readings whose header stamp has come, and runs the
*real* front ends on them like the simulator's adapters do (``bvm.experiment.adapters``): the
stereo matcher on the recorded image pairs at the vision rate, the binaural front end on the last
``block_s`` of the recorded ear signals, the IMU samples with the joint encoders' pose at each. The
head is the recorded joints: ``pose()`` reads them at the clock's time; ``command()`` only logs
the gaze decision (the recorded head went where it went).

Stamps have nanosecond resolution: a reading stamped within :data:`STAMP_RESOLUTION_S` after the
clock is due now, and a joint state within :data:`JOINT_SNAP_S` of a query is used as is (no
interpolation), so a bvm recording replays bit for bit.
"""

from __future__ import annotations

import bisect
import math
import time

import numpy as np
from numpy.typing import NDArray

from bvm.bags.reader import AudioStream, ImuStream, JointStream, StereoStream
from bvm.experiment.adapters import MAX_HEAD_TURN_PER_BLOCK_DEG, FrontEndTimes
from bvm.geometry import head_rotation
from bvm.loop import BinauralFrame, HeadPose, InertialSample, StereoFrame

__all__ = ["ReplayClock", "RecordedJoints", "ReplayHead", "ReplayVisionSource", "ReplayAudioSource",
           "ReplayInertialSource", "STAMP_RESOLUTION_S", "JOINT_SNAP_S"]

#: The resolution of ROS time stamps, seconds.
STAMP_RESOLUTION_S = 1e-9
#: A joint state stamped this close to a query is taken as the pose then, seconds.
JOINT_SNAP_S = 1e-6


class ReplayClock:
    """The bag's time: ``now()`` in seconds from the origin; ``sleep(s)`` advances it (sleeps shorter
    than a stamp's resolution are ignored, like the simulator's clock)."""

    def __init__(self, start_s: float = 0.0) -> None:
        self._t = float(start_s)

    def now(self) -> float:
        return self._t

    def sleep(self, seconds: float) -> None:
        if seconds > STAMP_RESOLUTION_S:
            self._t += float(seconds)


class RecordedJoints:
    """Pan and tilt at any time: a recorded state within :data:`JOINT_SNAP_S`, else linear interpolation
    between the two around it (held constant before the first and after the last)."""

    def __init__(self, joints: JointStream) -> None:
        self.t = np.asarray(joints.t, dtype=np.float64)
        self.pan = np.asarray(joints.pan, dtype=np.float64)
        self.tilt = np.asarray(joints.tilt, dtype=np.float64)
        self._t_list = self.t.tolist()

    def angles(self, t: float) -> tuple[float, float]:
        ts = self._t_list
        i = bisect.bisect_left(ts, t)
        for k in (i - 1, i):
            if 0 <= k < len(ts) and abs(ts[k] - t) <= JOINT_SNAP_S:
                return float(self.pan[k]), float(self.tilt[k])
        if i == 0:
            return float(self.pan[0]), float(self.tilt[0])
        if i >= len(ts):
            return float(self.pan[-1]), float(self.tilt[-1])
        w = (t - ts[i - 1]) / (ts[i] - ts[i - 1])
        return (float(self.pan[i - 1] + w * (self.pan[i] - self.pan[i - 1])),
                float(self.tilt[i - 1] + w * (self.tilt[i] - self.tilt[i - 1])))

    def R_EH(self, t: float) -> NDArray[np.float64]:
        return head_rotation(*self.angles(t))


class ReplayHead:
    """The recorded head: its pose now, and a log of the loop's gaze commands ``(t, pan, tilt)``."""

    def __init__(self, joints: RecordedJoints, clock: ReplayClock) -> None:
        self.joints, self.clock = joints, clock
        self.commands: list[tuple[float, float, float]] = []

    def pose(self) -> HeadPose:
        return HeadPose(*self.joints.angles(self.clock.now()))

    def command(self, pan: float, tilt: float) -> None:
        self.commands.append((self.clock.now(), float(pan), float(tilt)))


class _Stamped:
    """Releases the indices of a sorted stamp array as the clock passes them."""

    def __init__(self, t: NDArray[np.float64], clock: ReplayClock) -> None:
        self._t = np.asarray(t, dtype=np.float64).tolist()
        self._next = 0
        self.clock = clock

    def due(self) -> range:
        n = bisect.bisect_right(self._t, self.clock.now() + STAMP_RESOLUTION_S)
        out = range(self._next, max(self._next, n))
        self._next = max(self._next, n)
        return out

    def stamp(self, i: int, *, snap: bool) -> float:
        """The reading's time; with ``snap``, a stamp within the resolution of now is now (a reading the
        recorder stamped at the step it was captured in)."""
        t, now = self._t[i], self.clock.now()
        return now if snap and abs(t - now) <= STAMP_RESOLUTION_S else t


class ReplayVisionSource:
    """The recorded stereo pairs through the real matcher, at most one per ``1 / rate_hz`` (the newest
    pair that has come; older ones are skipped as a live camera's would be)."""

    def __init__(self, stereo: StereoStream, matcher: object, joints: RecordedJoints, clock: ReplayClock, *,
                 rate_hz: float, R_head_camera: NDArray[np.float64], times: FrontEndTimes) -> None:
        self.stereo, self.matcher, self.joints, self.times = stereo, matcher, joints, times
        self.period_s = 1.0 / rate_hz
        self.R_head_camera = np.asarray(R_head_camera, dtype=np.float64)
        self._identity_mount = bool(np.array_equal(self.R_head_camera, np.eye(3)))
        self._stream = _Stamped(stereo.t, clock)
        self._next_t = -math.inf
        self.clock = clock
        self.n_skipped = 0

    def poll(self) -> list[StereoFrame]:
        due = self._stream.due()
        if not due:
            return []
        t_now = self.clock.now()
        if t_now + STAMP_RESOLUTION_S < self._next_t:
            self.n_skipped += len(due)
            return []
        i = due[-1]
        self.n_skipped += len(due) - 1
        self._next_t = t_now + self.period_s
        t = self._stream.stamp(i, snap=True)
        c0 = time.perf_counter()
        disparity, confidence = self.matcher.compute(self.stereo.left[i], self.stereo.right[i])  # type: ignore[attr-defined]
        self.times.add("stereo_matching", time.perf_counter() - c0)
        R = self.joints.R_EH(t)
        if not self._identity_mount:
            R = R @ self.R_head_camera  # camera -> head -> map
        return [StereoFrame(t=t, disparity=disparity, confidence=confidence, R_EH=R)]


class ReplayAudioSource:
    """At each poll, the last ``block_s`` of the recorded ear signals through the binaural front end.

    As on the simulator (``SimAudioSource``): nothing until a whole block has been recorded; a block
    during which the head turned by more than ``max_head_turn_deg`` is dropped (saccadic
    suppression); a block with missing samples (a gap in the bag) is dropped too.
    """

    def __init__(self, audio: AudioStream, front_end: object, joints: RecordedJoints, clock: ReplayClock, *,
                 block_s: float, times: FrontEndTimes, max_head_turn_deg: float = MAX_HEAD_TURN_PER_BLOCK_DEG) -> None:
        self.audio, self.front_end, self.joints, self.clock, self.times = audio, front_end, joints, clock, times
        self.block_s = float(block_s)
        self.n_block = int(round(block_s * audio.fs_hz))
        self.max_head_turn_rad = math.radians(max_head_turn_deg)
        self._start_s = audio.first_index / audio.fs_hz
        self._last_t: float | None = None
        self.n_suppressed = 0
        self.n_gaps = 0

    def poll(self) -> list[BinauralFrame]:
        t = self.clock.now()
        if self._last_t is not None and t <= self._last_t + STAMP_RESOLUTION_S:
            return []
        if t + STAMP_RESOLUTION_S < self._start_s + self.block_s:
            return []
        self._last_t = t
        pan0, tilt0 = self.joints.angles(t - self.block_s)
        pan1, tilt1 = self.joints.angles(t)
        if max(abs(pan1 - pan0), abs(tilt1 - tilt0)) > self.max_head_turn_rad:
            self.n_suppressed += 1
            return []
        a = self.audio
        end = int(round(t * a.fs_hz)) - a.first_index
        start = end - self.n_block
        if start < 0 or end > a.present.size or not a.present[start:end].all():
            self.n_gaps += 1
            return []
        c0 = time.perf_counter()
        cues = self.front_end.process(a.samples[:, start:end], a.fs_hz)  # type: ignore[attr-defined]
        self.times.add("binaural_front_end", time.perf_counter() - c0)
        return [BinauralFrame(t=t, cues=cues, R_EH=head_rotation(pan1, tilt1))]


class ReplayInertialSource:
    """The recorded IMU samples that have come, each with the joint encoders' pose at its stamp."""

    def __init__(self, imu: ImuStream, joints: RecordedJoints, clock: ReplayClock) -> None:
        self.imu, self.joints = imu, joints
        self._stream = _Stamped(imu.t, clock)

    def poll(self) -> list[InertialSample]:
        out = []
        for i in self._stream.due():
            t = self._stream.stamp(i, snap=False)
            out.append(InertialSample(t=t, gyro=self.imu.gyro[i], accel=self.imu.accel[i], R_EH=self.joints.R_EH(t)))
        return out
