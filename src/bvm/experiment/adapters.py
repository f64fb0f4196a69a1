"""The simulator seen through the loop's interfaces (``bvm.loop.interfaces``).

Each adapter turns one part of :class:`bvm.sim.Simulator` into a loop protocol: the clock is
simulated time (``sleep`` advances the world), the head is the pan-tilt unit, and the sources
run the *real* front ends on the simulated signals: the stereo matcher on rendered images, the
binaural front end on rendered ear signals, the inertial samples as the IMU produced them.
Per-stage wall times are accumulated in :class:`FrontEndTimes` for the real-time figures.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from bvm.audition import BinauralFrontEnd
from bvm.geometry import head_rotation
from bvm.loop import BinauralFrame, HeadPose, InertialSample, StereoFrame
from bvm.sim.simulator import Simulator
from bvm.vision import StereoMatcher

__all__ = ["FrontEndTimes", "SimClock", "SimHead", "SimVisionSource", "SimAudioSource", "SimInertialSource"]

#: Largest head turn within one binaural block before the block is dropped, degrees.
MAX_HEAD_TURN_PER_BLOCK_DEG = 5.0
#: Slack when comparing simulated times, seconds (steps are scheduled by float sums).
_TIME_EPS_S = 1e-9


@dataclass
class FrontEndTimes:
    """Wall-clock seconds spent per front-end stage, summed over a run, and call counts."""

    seconds: dict[str, float] = field(default_factory=dict)
    calls: dict[str, int] = field(default_factory=dict)

    def add(self, stage: str, seconds: float) -> None:
        self.seconds[stage] = self.seconds.get(stage, 0.0) + seconds
        self.calls[stage] = self.calls.get(stage, 0) + 1

    def mean_ms(self) -> dict[str, float]:
        return {k: 1e3 * v / max(1, self.calls[k]) for k, v in self.seconds.items()}


class SimClock:
    """Simulated time: ``now()`` reads it, ``sleep(s)`` advances the simulated world by ``s``."""

    def __init__(self, sim: Simulator) -> None:
        self.sim = sim

    def now(self) -> float:
        return self.sim.t

    def sleep(self, seconds: float) -> None:
        if seconds > _TIME_EPS_S:
            self.sim.advance(seconds)


class SimHead:
    """The simulated pan-tilt unit: true joint angles (encoders) and gaze commands."""

    def __init__(self, sim: Simulator) -> None:
        self.sim = sim

    def pose(self) -> HeadPose:
        pan, tilt = self.sim.head_angles()
        return HeadPose(pan, tilt)

    def command(self, pan: float, tilt: float) -> None:
        self.sim.command_gaze(pan, tilt)


class SimVisionSource:
    """Renders the stereo pair at ``rate_hz`` and runs the real matcher on it."""

    def __init__(self, sim: Simulator, matcher: StereoMatcher, *, rate_hz: float, times: FrontEndTimes) -> None:
        self.sim, self.matcher, self.times = sim, matcher, times
        self.period_s = 1.0 / rate_hz
        self._next_t = 0.0
        #: The newest rendered left and right images (for the viewer and recordings), None before the first frame.
        self.last_left: np.ndarray | None = None
        self.last_right: np.ndarray | None = None

    def poll(self) -> list[StereoFrame]:
        t = self.sim.t
        if t + _TIME_EPS_S < self._next_t:
            return []
        self._next_t = t + self.period_s
        c0 = time.perf_counter()
        left, right, _depth = self.sim.render_stereo()
        c1 = time.perf_counter()
        disparity, confidence = self.matcher.compute(left, right)
        c2 = time.perf_counter()
        self.last_left, self.last_right = left, right
        self.times.add("render", c1 - c0)
        self.times.add("stereo_matching", c2 - c1)
        return [StereoFrame(t=t, disparity=disparity, confidence=confidence, R_EH=self.sim.R_EH)]


class SimAudioSource:
    """Hands the binaural front end the ear signals of the last ``block_s`` seconds at each poll.

    Saccadic suppression: a block during which the head turned by more than
    ``max_head_turn_deg`` is dropped, since its cues mix directions and no single pose
    ``R_EH`` maps them into the map (the frame would smear the source along the gaze shift).
    """

    def __init__(self, sim: Simulator, front_end: BinauralFrontEnd, *, block_s: float, times: FrontEndTimes,
                 max_head_turn_deg: float = MAX_HEAD_TURN_PER_BLOCK_DEG) -> None:
        self.sim, self.front_end, self.block_s, self.times = sim, front_end, block_s, times
        self.max_head_turn_rad = math.radians(max_head_turn_deg)
        self._last_t: float | None = None
        self.n_suppressed = 0

    def poll(self) -> list[BinauralFrame]:
        t = self.sim.t
        if self._last_t is not None and t <= self._last_t + _TIME_EPS_S:
            return []
        if t + _TIME_EPS_S < self.block_s:
            return []  # not a whole block of sound yet
        self._last_t = t
        pan0, tilt0 = self.sim.head.angles(t - self.block_s)
        pan1, tilt1 = self.sim.head_angles()
        if max(abs(pan1 - pan0), abs(tilt1 - tilt0)) > self.max_head_turn_rad:
            self.n_suppressed += 1
            return []
        c0 = time.perf_counter()
        block = self.sim.ear_block(self.block_s)
        c1 = time.perf_counter()
        cues = self.front_end.process(block, self.sim.fs_hz)
        c2 = time.perf_counter()
        self.times.add("ear_render", c1 - c0)
        self.times.add("binaural_front_end", c2 - c1)
        return [BinauralFrame(t=t, cues=cues, R_EH=self.sim.R_EH)]


class SimInertialSource:
    """The IMU samples produced since the previous poll, each with the joint encoders' pose at its time."""

    def __init__(self, sim: Simulator) -> None:
        self.sim = sim

    def poll(self) -> list[InertialSample]:
        t, gyro, accel = self.sim.imu_samples()
        if t.shape[0] == 0:
            return []
        joints = self.sim.head.state(t)
        return [InertialSample(t=float(t[i]), gyro=np.asarray(gyro[i]), accel=np.asarray(accel[i]),
                               R_EH=head_rotation(float(joints.pan[i]), float(joints.tilt[i])))
                for i in range(t.shape[0])]
