"""``SimRecorder``: a simulated run's sensor streams as a ROS 2 bag (``bvm run --record``).

It wraps the loop's sources and head (``bvm.experiment.runner.RunRecorder``) and writes what passes
through them, on the topics of a :class:`~bvm.bags.topics.TopicsConfig` (``topics/sim_impep.toml``):

=============================  ===================================  ======================================
topic                          type                                 when
=============================  ===================================  ======================================
stereo left/right image, info  ``sensor_msgs/Image`` (rgb8),        each rendered pair (the matcher's input)
                               ``sensor_msgs/CameraInfo``
audio                          ``audio_common_msgs/AudioDataStamped``  the ear signals, F64LE pascals, as one
                               (+ ``AudioInfo`` once)               seamless stream in chunks
imu                            ``sensor_msgs/Imu``                  every IMU sample
joint states                   ``sensor_msgs/JointState`` (pan,     every IMU sample and every loop step
                               tilt; position, velocity)            (the head pose the loop read)
head command                   ``sensor_msgs/JointState``           each gaze command the loop sent
``/tf``, ``/tf_static``        ``tf2_msgs/TFMessage``               base -> head at each step; head ->
                                                                    cameras, IMU once
``/ground_truth/tf``           ``tf2_msgs/TFMessage``               world -> base (the turntable) per step
``/ground_truth/sources/<n>``  ``geometry_msgs/PointStamped``,      each source's position (base frame) and
(``/active``)                  ``std_msgs/Bool``                    whether it sounds, per step
``/bvm/run_config``            ``std_msgs/String`` (JSON)           once: the run's ``config.json``
=============================  ===================================  ======================================

Nothing is recorded that the run did not compute anyway: the recorder reads the images the
matcher got, the ear signals the front end already rendered, the IMU samples the filter got, so
a recorded run is the same run as an unrecorded one. Header stamps are the simulated times.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from bvm.bags import messages as m
from bvm.bags.topics import TopicsConfig, default_topics_path, load_topics
from bvm.bags.writer import BagWriter

__all__ = ["SimRecorder", "AUDIO_SAMPLE_FORMAT"]

#: The simulator's ear signals are float64 pascals; written losslessly.
AUDIO_SAMPLE_FORMAT = "F64LE"


class SimRecorder:
    """Write a simulated run to the bag ``path`` (``.mcap`` file or rosbag2 folder, :class:`BagWriter`).

    Pass it to ``run_experiment(..., recorder=SimRecorder(path))``. An existing ``path`` is refused at
    once (unless ``overwrite``); the bag is created when the run starts (:meth:`wrap`), so a run
    refused before that leaves nothing behind.
    """

    def __init__(self, path: str | os.PathLike[str], *, topics: TopicsConfig | None = None,
                 overwrite: bool = False) -> None:
        self.topics = load_topics(default_topics_path()) if topics is None else topics
        if self.topics.stereo is None or self.topics.audio is None or self.topics.imu is None:
            raise ValueError("recording a simulated run needs [stereo], [audio] and [imu] sections in the topics file")
        self.path = Path(path)
        if self.path.exists() and not overwrite:
            raise FileExistsError(f"bag {self.path} exists; pass --overwrite to replace it")
        self.overwrite = overwrite
        self.writer: BagWriter | None = None
        self._joints: dict[int, tuple[float, float, float, float]] = {}
        self._audio_next: int | None = None  # index of the next ear sample to write
        self._fs = 0  # the ear signals' sample rate; 0 when the run does not listen
        self.n_messages = 0
        #: Wall seconds spent recording (serialising and writing, the ear signals' copy): the overhead.
        self.seconds = 0.0

    # ------------------------------------------------------------------ RunRecorder
    def wrap(self, sim: Any, configs: dict[str, Any], vision: Any, audition: Any, inertial: Any,
             head: Any) -> tuple[Any, Any, Any, Any]:
        tp = self.topics
        self.writer = BagWriter(self.path, overwrite=self.overwrite)
        self._fs = int(sim.fs_hz) if audition is not None else 0
        self._write(tp.run_config, m.MSG["string"], m.string_msg(json.dumps(configs, default=str)), 0)
        cam = sim.stereo_camera
        half = 0.5 * cam.baseline_m
        statics = [(tp.head.head_frame, tp.stereo.left_frame, tp.R_head_camera, (-half, 0.0, 0.0)),
                   (tp.head.head_frame, tp.stereo.right_frame, tp.R_head_camera, (half, 0.0, 0.0)),
                   (tp.head.head_frame, tp.imu.frame, tp.R_head_imu, (0.0, 0.0, 0.0))]
        self._write("/tf_static", m.MSG["tf"], m.tf_msg(statics, 0), 0)
        if self._fs:
            self._write(tp.audio.info, m.MSG["audio_info"],
                        m.audio_info_msg(channels=2, sample_rate_hz=self._fs, sample_format=AUDIO_SAMPLE_FORMAT), 0)
        return (None if vision is None else _Vision(self, vision, cam),
                None if audition is None else _Audio(self, audition, sim),
                None if inertial is None else _Inertial(self, inertial, sim),
                _Head(self, head, sim))

    def step(self, sim: Any, diag: Any) -> None:
        """After each step: the joint states of the step (in stamp order), tf and the ground truth."""
        tp = self.topics
        ns = m.seconds_to_ns(sim.t)
        self._flush_joints()
        self._write("/tf", m.MSG["tf"], m.tf_msg([(tp.head.base_frame, tp.head.head_frame, sim.R_EH, None)], ns), ns)
        gt = tp.ground_truth
        self._write(f"{gt}/tf", m.MSG["tf"], m.tf_msg([("world", tp.head.base_frame, sim.R_WE, None)], ns), ns)
        for name, (p_E, active) in sim.ground_truth_sources().items():
            self._write(f"{gt}/sources/{name}", m.MSG["point"], m.point_msg(p_E, ns, tp.head.base_frame), ns)
            self._write(f"{gt}/sources/{name}/active", m.MSG["bool"], m.bool_msg(active), ns)

    def close(self, sim: Any) -> None:
        """Write the ear signals not yet written (up to the end of the run) and finish the bag."""
        if self.writer is None:
            return
        if self._fs:
            self.audio_until(sim)
        self._flush_joints()
        c0 = time.perf_counter()
        self.writer.close()
        self.seconds += time.perf_counter() - c0

    def abort(self) -> None:
        """Drop the partial bag (after an error)."""
        if self.writer is not None:
            self.writer.abort()

    # ------------------------------------------------------------------ helpers
    def _write(self, topic: str, msgtype: str, msg: Any, ns: int) -> None:
        assert self.writer is not None, "the recorder writes only once the run has started (wrap)"
        c0 = time.perf_counter()
        self.writer.write(topic, msgtype, msg, ns)
        self.n_messages += 1
        self.seconds += time.perf_counter() - c0

    def joints(self, t_s: float, pan: float, tilt: float, pan_rate: float, tilt_rate: float, *,
               loop_pose: bool = False) -> None:
        """Queue a joint state (written in stamp order at the end of the step; one per stamp, the pose
        the loop read winning over an IMU sample's at the same nanosecond)."""
        ns = m.seconds_to_ns(t_s)
        if loop_pose or ns not in self._joints:
            self._joints[ns] = (pan, tilt, pan_rate, tilt_rate)

    def _flush_joints(self) -> None:
        h = self.topics.head
        for ns in sorted(self._joints):
            pan, tilt, pr, tr = self._joints[ns]
            self._write(h.joint_states, m.MSG["joint_state"],
                        m.joint_state_msg([h.pan_joint, h.tilt_joint], (pan, tilt), ns, velocity=(pr, tr)), ns)
        self._joints.clear()

    def audio_until(self, sim: Any) -> None:
        """Write the ear samples from the last written one up to now (already rendered by the front end's
        block; at most the renderer's history, older samples are a gap in the stream)."""
        from bvm.sim.ears import HISTORY_S

        end = int(round(sim.t * self._fs))
        start = 0 if self._audio_next is None else self._audio_next
        start = max(start, end - int(round(HISTORY_S * self._fs)))
        if end <= start:
            return
        c0 = time.perf_counter()
        block = sim.ear_block((end - start) / self._fs)
        self.seconds += time.perf_counter() - c0
        ns = m.seconds_to_ns(start / self._fs)
        a = self.topics.audio
        self._write(a.topic, m.MSG["audio"], m.audio_msg(block, ns, a.frame, sample_format=AUDIO_SAMPLE_FORMAT), ns)
        self._audio_next = end


class _Head:
    """Records the pose the loop reads at each step and the gaze commands it sends."""

    def __init__(self, rec: SimRecorder, head: Any, sim: Any) -> None:
        self.rec, self.head, self.sim = rec, head, sim

    def pose(self) -> Any:
        pose = self.head.pose()
        st = self.sim.head.state(self.sim.t)
        self.rec.joints(self.sim.t, pose.pan, pose.tilt, float(st.pan_rate[0]), float(st.tilt_rate[0]),
                        loop_pose=True)
        return pose

    def command(self, pan: float, tilt: float) -> None:
        self.head.command(pan, tilt)
        h = self.rec.topics.head
        if h.command:
            ns = m.seconds_to_ns(self.sim.t)
            self.rec._write(h.command, m.MSG["joint_state"],
                            m.joint_state_msg([h.pan_joint, h.tilt_joint], (pan, tilt), ns), ns)


class _Vision:
    """Records each stereo pair the matcher gets, with its CameraInfo."""

    def __init__(self, rec: SimRecorder, src: Any, camera: Any) -> None:
        self.rec, self.src, self.camera = rec, src, camera

    def poll(self) -> Any:
        frames = self.src.poll()
        s = self.rec.topics.stereo
        for fr in frames:
            ns = m.seconds_to_ns(fr.t)
            for topic, info, frame, image, right in (
                (s.left_image, s.left_info, s.left_frame, self.src.last_left, False),
                (s.right_image, s.right_info, s.right_frame, self.src.last_right, True),
            ):
                self.rec._write(topic, m.MSG["image"], m.image_msg(image, ns, frame), ns)
                self.rec._write(info, m.MSG["camera_info"], m.camera_info_msg(self.camera, ns, frame, right=right), ns)
        return frames


class _Audio:
    """Records the ear signals whenever the front end has rendered a block."""

    def __init__(self, rec: SimRecorder, src: Any, sim: Any) -> None:
        self.rec, self.src, self.sim = rec, src, sim

    def poll(self) -> Any:
        frames = self.src.poll()
        if frames:
            self.rec.audio_until(self.sim)
        return frames


class _Inertial:
    """Records each IMU sample and the joint encoders at its time."""

    def __init__(self, rec: SimRecorder, src: Any, sim: Any) -> None:
        self.rec, self.src, self.sim = rec, src, sim

    def poll(self) -> Any:
        samples = self.src.poll()
        if not samples:
            return samples
        t = np.array([s.t for s in samples])
        st = self.sim.head.state(t)
        i = self.rec.topics.imu
        R_imu = self.rec.topics.R_head_imu
        for k, s in enumerate(samples):
            ns = m.seconds_to_ns(s.t)
            # the message is in the IMU's frame: v_imu = R_head_imu^T v_head
            self.rec._write(i.topic, m.MSG["imu"], m.imu_msg(R_imu.T @ s.gyro, R_imu.T @ s.accel, ns, i.frame), ns)
            self.rec.joints(s.t, float(st.pan[k]), float(st.tilt[k]), float(st.pan_rate[k]), float(st.tilt_rate[k]))
        return samples
