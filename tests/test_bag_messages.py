"""Unit tests of the bag layer: message conversions, the topics file, the writer, the replay sources."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from bvm.bags import BagWriter, load_topics
from bvm.bags import messages as m
from bvm.bags.reader import AudioStream, JointStream, StereoStream
from bvm.bags.sources import (
    RecordedJoints,
    ReplayAudioSource,
    ReplayClock,
    ReplayInertialSource,
    ReplayVisionSource,
)
from bvm.bags.reader import ImuStream
from bvm.bags.topics import TopicsConfig, default_topics_path
from bvm.experiment.adapters import FrontEndTimes
from bvm.geometry import head_rotation
from bvm.vision import StereoCamera


def _roundtrip(msg, msgtype):
    store = m.typestore()
    return store.deserialize_cdr(store.serialize_cdr(msg, msgtype), msgtype)


# ------------------------------------------------------------------ messages
def test_times_round_trip_bit_for_bit() -> None:
    for k in range(0, 100_000, 7):
        t = k / 100
        assert m.ns_to_seconds(m.seconds_to_ns(t)) == t
    with pytest.raises(ValueError, match="finite seconds >= 0"):
        m.seconds_to_ns(float("nan"))


@pytest.mark.parametrize("enc", sorted(m.IMAGE_ENCODINGS))
def test_image_encodings_with_row_padding(enc: str) -> None:
    rng = np.random.default_rng(1)
    rgb = rng.integers(0, 256, (5, 7, 3), dtype=np.uint8)
    ch = m.IMAGE_ENCODINGS[enc][1]
    pix = {"rgb8": rgb, "bgr8": rgb[:, :, ::-1], "mono8": rgb[:, :, 0],
           "rgba8": np.dstack([rgb, np.full((5, 7), 9, np.uint8)]),
           "bgra8": np.dstack([rgb[:, :, ::-1], np.full((5, 7), 9, np.uint8)])}[enc]
    step = 7 * ch + 3  # padded rows
    rows = np.zeros((5, step), np.uint8)
    rows[:, : 7 * ch] = pix.reshape(5, -1)
    msg = replace(m.image_msg(rgb, 0, "cam"), encoding=enc, step=step, data=rows.reshape(-1))
    out = m.image_to_array(_roundtrip(msg, m.MSG["image"]), topic="/cam")
    np.testing.assert_array_equal(out, rgb[:, :, 0] if enc == "mono8" else rgb)


def test_image_too_short_is_an_error() -> None:
    msg = m.image_msg(np.zeros((4, 4, 3), np.uint8), 0, "cam")
    with pytest.raises(ValueError, match="/cam: image data of 47 bytes"):
        m.image_to_array(replace(msg, data=msg.data[:-1]), topic="/cam")


@pytest.mark.parametrize("fmt", sorted(m.AUDIO_FORMATS))
def test_audio_formats(fmt: str) -> None:
    x = np.random.default_rng(2).uniform(-0.9, 0.9, (2, 50))
    back = m.audio_from_bytes(m.audio_to_bytes(x, fmt), channels=2, sample_format=fmt)
    tol = {"S16LE": 1 / 32767, "S32LE": 1e-9, "F32LE": 1e-7, "F64LE": 0.0}[fmt]
    np.testing.assert_allclose(back, x, rtol=0, atol=tol)
    # interleaved: frame k holds left then right
    raw = m.audio_to_bytes(x, "F64LE").view("<f8")
    assert raw[0] == x[0, 0] and raw[1] == x[1, 0]


def test_camera_info_round_trip() -> None:
    cam = StereoCamera(focal_px=321.5, cx_px=160.2, cy_px=119.7, width_px=320, height_px=240, baseline_m=0.12,
                       doffs_px=1.5)
    left = _roundtrip(m.camera_info_msg(cam, 5, "l", right=False), m.MSG["camera_info"])
    right = _roundtrip(m.camera_info_msg(cam, 5, "r", right=True), m.MSG["camera_info"])
    back = m.stereo_camera_from_info(left, right, topics=("/l", "/r"))
    for f in ("focal_px", "cx_px", "cy_px", "width_px", "height_px", "baseline_m", "doffs_px"):
        assert getattr(back, f) == pytest.approx(getattr(cam, f), abs=1e-12)
    with pytest.raises(ValueError, match="/l: CameraInfo P has no focal length"):
        m.stereo_camera_from_info(replace(left, p=np.zeros(12)), right, topics=("/l", "/r"))


def test_tf_and_quaternions() -> None:
    R = head_rotation(0.4, -0.2)
    msg = _roundtrip(m.tf_msg([("base", "head", R, (1.0, 2.0, 3.0))], 7), m.MSG["tf"])
    tr = msg.transforms[0]
    assert (tr.header.frame_id, tr.child_frame_id, m.stamp_ns(tr.header)) == ("base", "head", 7)
    np.testing.assert_allclose(m.matrix_from_quaternion(tr.transform.rotation), R, atol=1e-12)
    assert tr.transform.translation.z == 3.0


def test_point_cloud_layout() -> None:
    pts = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]], np.float32)
    msg = _roundtrip(m.point_cloud_msg(pts, np.array([0.7, 0.9], np.float32), 0, "base"), m.MSG["point_cloud"])
    rec = np.frombuffer(np.asarray(msg.data).tobytes(), dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("o", "<f4")])
    assert [f.name for f in msg.fields] == ["x", "y", "z", "occupancy"] and msg.point_step == 16
    np.testing.assert_array_equal(rec["z"], [3.0, 6.0])
    np.testing.assert_allclose(rec["o"], [0.7, 0.9], rtol=1e-7)


# ------------------------------------------------------------------ topics file
def test_topics_file_errors(tmp_path: Path) -> None:
    base = TopicsConfig().to_dict()
    assert TopicsConfig.from_dict(base) == TopicsConfig()
    for text, match in (
        ("[head]\njoint_states = 'joints'\n", r"\[head\] joint_states must be a topic name"),
        ("[imu]\nR_head_imu = [[1, 0, 0], [0, 1, 0], [0, 0, 2]]\n", r"\[imu\] R_head_imu is not a rotation"),
        ("[audio]\ninfo = ''\n", r"without an info topic, give channels"),
        ("[audio]\nleft_channel = 1\n", r"left_channel and right_channel must differ"),
        ("[stereo]\nleft_imge = '/x'\n", r"unknown StereoTopics keys \['left_imge'\]"),
        ("[head]\npan_sign = 2\n", r"pan_sign must be 1 or -1"),
    ):
        p = tmp_path / "t.toml"
        p.write_text(text)
        with pytest.raises(ValueError, match=match):
            load_topics(p)
    with pytest.raises(FileNotFoundError, match="sim_impep.toml for an example"):
        load_topics(tmp_path / "missing.toml")


def test_shipped_topics_file_matches_the_simulator() -> None:
    from bvm.sim.config import HeadConfig

    t = load_topics(default_topics_path())
    h = HeadConfig()
    assert t.head.pan_limits_deg == h.pan_limits_deg and t.head.tilt_limits_deg == h.tilt_limits_deg
    assert t.head.pan_max_speed_deg_s == h.pan_max_speed_deg_s


# ------------------------------------------------------------------ writer
def test_writer_is_atomic(tmp_path: Path) -> None:
    path = tmp_path / "b.mcap"
    w = BagWriter(path)
    w.write("/s", m.MSG["string"], m.string_msg("x"), 0)
    assert not path.exists() and (tmp_path / "b.mcap.partial").exists()
    w.abort()
    assert list(tmp_path.iterdir()) == []
    BagWriter(path).close()
    with pytest.raises(FileExistsError, match="--overwrite"):
        BagWriter(path)
    with pytest.raises(ValueError, match="already carries"):
        with BagWriter(path, overwrite=True) as w2:
            w2.write("/s", m.MSG["string"], m.string_msg("x"), 0)
            w2.write("/s", m.MSG["bool"], m.bool_msg(True), 1)
    assert path.exists()  # the old bag is left as it was


# ------------------------------------------------------------------ replay sources
def _joints() -> RecordedJoints:
    t = np.array([0.0, 0.1, 0.2, 0.3])
    return RecordedJoints(JointStream(t, np.array([0.0, 0.1, 0.3, 0.3]), np.array([0.0, -0.1, -0.1, 0.0])))


def test_recorded_joints_snap_and_interpolate() -> None:
    j = _joints()
    assert j.angles(0.1 + 1e-9) == (0.1, -0.1)  # within a microsecond: the recorded state itself
    pan, tilt = j.angles(0.15)
    assert pan == pytest.approx(0.2) and tilt == pytest.approx(-0.1)
    assert j.angles(-1.0) == (0.0, 0.0) and j.angles(9.0) == (0.3, 0.0)


class _Matcher:
    def compute(self, left, right):
        return left.astype(np.float32), np.ones(left.shape, np.float32)


def test_vision_source_rate_newest_pair_and_mount() -> None:
    clock = ReplayClock()
    imgs = [np.full((2, 2), k, np.uint8) for k in range(6)]
    stereo = StereoStream(np.array([0.0, 0.03, 0.06, 0.1, 0.2, 0.4]), imgs, imgs,
                          StereoCamera(focal_px=1, cx_px=0, cy_px=0, width_px=2, height_px=2, baseline_m=0.1))
    mount = head_rotation(0.05, 0.0)
    src = ReplayVisionSource(stereo, _Matcher(), _joints(), clock, rate_hz=5.0, R_head_camera=mount,
                             times=FrontEndTimes())
    got = []
    for _ in range(5):
        got.append([(f.t, int(f.disparity[0, 0])) for f in src.poll()])
        clock.sleep(0.1)
    # t = 0: pair 0; 0.1: not yet (5 Hz), pairs 1-3 wait; 0.2: the newest (pair 4); 0.3: none; 0.4: pair 5
    assert got == [[(0.0, 0)], [], [(0.2, 4)], [], [(0.4, 5)]]
    assert src.n_skipped == 3
    clock2 = ReplayClock()
    src2 = ReplayVisionSource(stereo, _Matcher(), _joints(), clock2, rate_hz=5.0, R_head_camera=mount,
                              times=FrontEndTimes())
    clock2.sleep(0.1)
    fr = src2.poll()[0]
    np.testing.assert_allclose(fr.R_EH, head_rotation(0.1, -0.1) @ mount)


def test_audio_source_blocks_gaps_and_suppression() -> None:
    fs = 100
    present = np.ones(100, bool)
    present[55:60] = False
    audio = AudioStream(fs_hz=fs, first_index=0, samples=np.arange(200.0).reshape(2, 100), present=present,
                        sample_format="F64LE")

    class FE:
        def process(self, block, fs_hz):
            return block.copy()

    still = RecordedJoints(JointStream(np.array([0.0, 1.0]), np.zeros(2), np.zeros(2)))
    clock = ReplayClock()
    src = ReplayAudioSource(audio, FE(), still, clock, block_s=0.2, times=FrontEndTimes())
    out = []
    for _ in range(8):
        out.append(src.poll())
        clock.sleep(0.1)
    lengths = [len(o) for o in out]
    assert lengths == [0, 0, 1, 1, 1, 1, 0, 0]  # a whole block from 0.2 s; the gap at 0.55-0.6 s drops 0.6, 0.7
    np.testing.assert_array_equal(out[2][0].cues[0], np.arange(0, 20))
    assert src.n_gaps == 2
    turning = RecordedJoints(JointStream(np.array([0.0, 1.0]), np.array([0.0, 1.0]), np.zeros(2)))  # 57 deg/s
    clock = ReplayClock(0.3)
    src = ReplayAudioSource(audio, FE(), turning, clock, block_s=0.2, times=FrontEndTimes())
    assert src.poll() == [] and src.n_suppressed == 1


def test_inertial_source_releases_by_stamp() -> None:
    clock = ReplayClock()
    imu = ImuStream(np.array([0.0, 0.01, 0.02, 0.03]), np.arange(12.0).reshape(4, 3), np.zeros((4, 3)))
    src = ReplayInertialSource(imu, _joints(), clock)
    assert [s.t for s in src.poll()] == [0.0]
    clock.sleep(0.02)
    got = src.poll()
    assert [s.t for s in got] == [0.01, 0.02] and got[1].gyro.tolist() == [6.0, 7.0, 8.0]
    assert src.poll() == []
