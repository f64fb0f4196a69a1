"""``Simulator``: the simulated IMPEP head in a scenario, stepped in simulated time.

The thin stateful class over the pure parts (``head``, ``scene``, ``camera_render``,
``ears``, ``imu``, ``groundtruth``). The clock only moves with ``advance(dt)``; sensor reads
(``render_stereo``, ``ear_block``, ``imu_samples``) observe the world at the current time.
All randomness (image noise, microphone noise, IMU noise and biases) comes from one
``numpy.random.Generator`` seeded by ``seed``; the sources' timing and order (where the scenario
lets them vary: ``start_jitter_s``, ``shuffle``) from a second stream of the same seed, so that
a scenario that fixes them draws exactly the sensor noise it drew before.

>>> from bvm.sim.scenario import default_scenario_path, load_scenario
>>> from bvm.sim.config import CameraConfig
>>> sc = load_scenario(default_scenario_path("single_speaker"))
>>> sim = Simulator(sc, seed=0, camera=CameraConfig().with_resolution(64, 48))
>>> sim.command_gaze(-0.7, 0.0)
>>> sim.advance(0.5)
>>> left, right, depth = sim.render_stereo()
>>> left.shape, left.dtype.name, depth.shape
((48, 64, 3), 'uint8', (48, 64))
>>> sim.ear_block(0.1).shape
(2, 4410)
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from bvm.geometry import head_rotation
from bvm.grid import GridSpec
from bvm.sim.camera_render import StereoRenderer
from bvm.sim.config import CameraConfig, SimConfig
from bvm.sim.ears import EarRenderer, SourceTimeline
from bvm.sim.groundtruth import true_occupancy
from bvm.sim.head import PanTiltHead
from bvm.sim.imu import ImuSimulator
from bvm.sim.scenario import Scenario

__all__ = ["Simulator", "SOURCE_STREAM"]

#: Second entropy word of the generator that draws the sources' timing and order (the sensor
#: noise generator is ``default_rng(seed)``, unchanged).
SOURCE_STREAM = 1


class Simulator:
    """The head, its sensors and the scene of ``scenario``.

    Parameters
    ----------
    scenario : Scenario
        What to simulate (``bvm.sim.scenario.load_scenario``).
    seed : int
        Seed of all sensor noise and of the sources' start and order (:meth:`SourceSpec.realise`).
    config : SimConfig, optional
        Replaces ``scenario.sim``.
    camera : CameraConfig, optional
        Replaces the camera part of the configuration (e.g. a smaller image).
    """

    def __init__(self, scenario: Scenario, *, seed: int, config: SimConfig | None = None,
                 camera: CameraConfig | None = None) -> None:
        if not isinstance(scenario, Scenario):
            raise TypeError(f"scenario must be a bvm.sim.Scenario (see load_scenario), got {type(scenario).__name__}")
        cfg = scenario.sim if config is None else config
        if camera is not None:
            cfg = replace(cfg, camera=camera)
        self.scenario, self.config = scenario, cfg
        self._rng = np.random.default_rng(seed)
        self.scene = scenario.build_scene()
        self.head = PanTiltHead(cfg.head, turntable=scenario.turntable)
        self._renderer = StereoRenderer(cfg.camera)
        self._imu = ImuSimulator(cfg.imu, self.head, rng=self._rng)
        source_rng = np.random.default_rng([seed, SOURCE_STREAM])
        #: This run's sources: the scenario's, with the seed's start times and file order.
        self.sources = tuple(s.realise(source_rng) for s in scenario.sources)
        self._ears = EarRenderer(cfg.ears, self.sources, self._source_positions_head, rng=self._rng,
                                 room=self.scene.room, head_rotation=self.head.R_WH)
        self._timelines = {s.name: SourceTimeline(s, cfg.ears.fs_hz) for s in self.sources}
        self._t = 0.0
        self._gt_cache: dict[tuple[GridSpec, int], NDArray[np.float32]] = {}

    # ------------------------------------------------------------------ time and head
    @property
    def t(self) -> float:
        """Simulated time, seconds."""
        return self._t

    def advance(self, dt_s: float) -> None:
        """Move simulated time forward by ``dt_s`` > 0 seconds."""
        if not (math.isfinite(dt_s) and dt_s > 0):
            raise ValueError(f"dt_s must be a finite number of seconds > 0, got {dt_s}")
        self._t += float(dt_s)

    def command_gaze(self, pan_rad: float, tilt_rad: float) -> None:
        """Command the joints (radians, clamped to the limits) from the current time."""
        self.head.command_gaze(pan_rad, tilt_rad, t_now=self._t)

    def head_angles(self) -> tuple[float, float]:
        """True (pan, tilt) in radians now."""
        return self.head.angles(self._t)

    @property
    def R_EH(self) -> NDArray[np.float64]:
        """True head pose in the map frame now, ``head_rotation(pan, tilt)``."""
        return head_rotation(*self.head_angles())

    @property
    def R_WE(self) -> NDArray[np.float64]:
        """True orientation of the map (neck) frame in the room now (the base's turn)."""
        return self.head.R_WE(self._t)

    # ------------------------------------------------------------------ sensors
    @property
    def stereo_camera(self):  # noqa: ANN201 - bvm.vision.StereoCamera
        """The rendered pair's intrinsics as a ``bvm.vision.StereoCamera`` (for the real matcher)."""
        from bvm.vision import StereoCamera

        cam = self.config.camera
        cx, cy = cam.principal_point_px
        return StereoCamera(focal_px=cam.focal_px, cx_px=cx, cy_px=cy, width_px=cam.width_px,
                            height_px=cam.height_px, baseline_m=cam.baseline_m)

    def render_stereo(self) -> tuple[NDArray[np.uint8], NDArray[np.uint8], NDArray[np.float32]]:
        """(left (H, W, 3) uint8, right (H, W, 3) uint8, left-camera depth Z (H, W) float32 m) now."""
        return self._renderer.render(self.scene, self._t, self.head.R_WH(self._t), rng=self._rng)

    @property
    def fs_hz(self) -> int:
        """Sample rate of the ear signals, Hz."""
        return self.config.ears.fs_hz

    def ear_block(self, duration_s: float) -> NDArray[np.float64]:
        """The ``(2, n)`` ear signals (Pa, row 0 left) of the last ``duration_s`` seconds up to now.

        Consecutive calls with ``duration_s`` equal to the time advanced give a seamless stream;
        longer windows overlap the previous ones (up to ``bvm.sim.ears.HISTORY_S``).
        """
        return self._ears.block(self._t, duration_s)

    def imu_samples(self) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """(t (n,), gyro (n, 3) rad/s, accel (n, 3) m/s^2, head frame) sampled since the previous call."""
        return self._imu.samples(self._t)

    # ------------------------------------------------------------------ ground truth (evaluation only)
    def _source_positions_room(self, t: float) -> NDArray[np.float64]:
        return np.array([self.scenario.source_position(s.name, t) for s in self.scenario.sources]).reshape(-1, 3)

    def _source_positions_head(self, t: float) -> NDArray[np.float64]:
        return self._source_positions_room(t) @ self.head.R_WH(t)  # R_WH^T p, row-wise

    def ground_truth_sources(self) -> dict[str, tuple[NDArray[np.float64], bool]]:
        """Per source name: (position (3,) in the map frame {E} now, whether it is sounding now)."""
        p_E = self._source_positions_room(self._t) @ self.R_WE
        return {s.name: (p_E[k], self._timelines[s.name].active(self._t))
                for k, s in enumerate(self.scenario.sources)}

    def ground_truth_occupancy(self, spec: GridSpec, *, samples_per_axis: int = 2) -> NDArray[np.float32]:
        """True occupancy (volume fraction, ``spec.shape``) of the map's cells now; cached when nothing moves."""
        static = self.scene.is_static and self.scenario.turntable.amplitude_deg == 0.0
        key = (spec, samples_per_axis)
        if static and key in self._gt_cache:
            return self._gt_cache[key]
        occ = true_occupancy(self.scene, spec, t=self._t, R_WE=self.R_WE, samples_per_axis=samples_per_axis)
        if static:
            self._gt_cache[key] = occ
        return occ
