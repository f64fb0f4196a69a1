"""``read_bag``: a ROS 2 (or ROS 1) bag's sensor streams as time-sorted arrays, checked against a topics file.

Any bag ``rosbags`` reads: one ``.mcap`` or ``.db3`` file, a rosbag2 folder, a ROS 1 ``.bag``. Each
stream is sorted by its messages' *header stamps* (not by the order they were logged), in seconds
from the bag's origin (the earliest header stamp of the streams read), so multi-rate streams line up
by capture time. Bad bags get one ``ValueError`` line naming the topic (or the byte offset):
missing topics, wrong message types, unknown image encodings or audio formats, an audio layout that
does not fit the data, a missing ``CameraInfo``, a header clock that jumps back by more than
``TopicsConfig.max_reorder_s``, a damaged or truncated file.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from bvm.bags import messages as m
from bvm.bags.topics import TopicsConfig
from bvm.vision import StereoCamera

__all__ = ["BagStreams", "StereoStream", "AudioStream", "ImuStream", "JointStream", "read_bag",
           "STEREO_PAIR_TOLERANCE_NS", "AUDIO_CONTIGUITY_TOLERANCE_S"]

#: Left and right images whose stamps differ by at most this are one stereo pair (ns).
STEREO_PAIR_TOLERANCE_NS = 1_000_000
#: An audio chunk stamped within this of where the previous one ended continues it seamlessly;
#: farther away it starts after a gap (missing samples), seconds.
AUDIO_CONTIGUITY_TOLERANCE_S = 0.005


@dataclass(frozen=True)
class StereoStream:
    """Stereo pairs: ``t`` (n,) seconds, ``left``/``right`` uint8 images, the pair's ``camera``."""

    t: NDArray[np.float64]
    left: list[NDArray[np.uint8]]
    right: list[NDArray[np.uint8]]
    camera: StereoCamera
    n_unpaired: int = 0


@dataclass(frozen=True)
class AudioStream:
    """The ear signals as one stream: ``samples`` (2, n) pascals (row 0 left), sample ``i`` at
    ``(first_index + i) / fs_hz`` seconds; ``present`` (n,) is False in gaps (missing chunks)."""

    fs_hz: int
    first_index: int
    samples: NDArray[np.float64]
    present: NDArray[np.bool_]
    sample_format: str


@dataclass(frozen=True)
class ImuStream:
    """IMU samples in the IMU's frame: ``t`` (n,) s, ``gyro`` (n, 3) rad/s, ``accel`` (n, 3) m/s^2."""

    t: NDArray[np.float64]
    gyro: NDArray[np.float64]
    accel: NDArray[np.float64]


@dataclass(frozen=True)
class JointStream:
    """Pan and tilt in bvm's convention (radians) at ``t`` (n,) seconds."""

    t: NDArray[np.float64]
    pan: NDArray[np.float64]
    tilt: NDArray[np.float64]


@dataclass(frozen=True)
class BagStreams:
    """What :func:`read_bag` returns. ``origin_ns``: the bag time of ``t = 0``; ``commands``: the
    recorded gaze commands (None without a command topic); ``run_config``: a bvm recording's
    ``config.json`` (None for other bags)."""

    path: Path
    origin_ns: int
    joints: JointStream
    stereo: StereoStream | None
    audio: AudioStream | None
    imu: ImuStream | None
    commands: JointStream | None
    run_config: dict[str, Any] | None
    topics_found: tuple[str, ...] = field(default=())

    @property
    def duration_s(self) -> float:
        ends = [self.joints.t[-1]]
        if self.stereo is not None and self.stereo.t.size:
            ends.append(self.stereo.t[-1])
        if self.imu is not None and self.imu.t.size:
            ends.append(self.imu.t[-1])
        return float(max(ends))


def _open(path: Path) -> Any:
    from rosbags.highlevel import AnyReader

    try:
        reader = AnyReader([path], default_typestore=m.typestore())
        reader.open()
    except FileNotFoundError:
        raise FileNotFoundError(f"bag {path} not found") from None
    except Exception as exc:  # rosbags raises its own error types for damaged files
        where = _mcap_damage(path) if path.suffix == ".mcap" else None
        if where is not None:
            raise ValueError(f"bag {path} is truncated or damaged: {where} ({type(exc).__name__}: {exc}); "
                             "`mcap recover` (Foxglove's mcap CLI) can salvage the complete chunks") from None
        raise ValueError(f"bag {path} cannot be opened ({type(exc).__name__}: {exc}); "
                         f"is it a complete ROS bag ({_size(path)})?") from None
    return reader


def _mcap_damage(path: Path) -> str | None:
    """Where an MCAP file stops making sense: the byte offset after its last complete record."""
    from mcap.stream_reader import StreamReader

    size = path.stat().st_size
    with path.open("rb") as fh:
        last_ok = 0
        try:
            for _ in StreamReader(fh, emit_chunks=True).records:
                last_ok = fh.tell()
        except Exception as exc:
            return (f"the file ({size} bytes) ends or breaks inside the record at byte offset {last_ok} "
                    f"({type(exc).__name__})")
    return None


def _size(path: Path) -> str:
    if path.is_file():
        return f"{path.stat().st_size} bytes"
    return "a folder"


def _messages(reader: Any, path: Path, topic: str, msgtype: str | tuple[str, ...]) -> list[Any]:
    """All messages on ``topic`` (deserialised), checking the type; [] if the topic is absent."""
    conns = [c for c in reader.connections if c.topic == topic]
    if not conns:
        return []
    allowed = (msgtype,) if isinstance(msgtype, str) else msgtype
    for c in conns:
        if c.msgtype not in allowed:
            raise ValueError(f"bag {path}: topic {topic} carries {c.msgtype}, expected {' or '.join(allowed)}")
    out = []
    n = 0
    try:
        for conn, _log_ns, raw in reader.messages(connections=conns):
            n += 1
            out.append(reader.deserialize(raw, conn.msgtype))
    except Exception as exc:
        raise ValueError(f"bag {path}: reading {topic} failed after {n} messages ({type(exc).__name__}: {exc}); "
                         f"the file looks damaged or truncated ({_size(path)})") from None
    return out


def _need(msgs: list[Any], path: Path, topic: str, what: str, available: tuple[str, ...]) -> None:
    if not msgs:
        raise ValueError(f"bag {path}: no messages on {topic} ({what}); the bag has {', '.join(available) or 'none'} "
                         "- fix the topic name in the topics file")


def _sorted_stamps(stamps: list[int], path: Path, topic: str, max_reorder_ns: int) -> NDArray[np.int64]:
    """Indices that sort the messages by stamp; ValueError when the clock jumps back too far."""
    s = np.asarray(stamps, dtype=np.int64)
    if s.size > 1:
        running_max = np.maximum.accumulate(s)
        back = running_max - s
        if back.max() > max_reorder_ns:
            i = int(np.argmax(back > max_reorder_ns))
            raise ValueError(f"bag {path}: non-monotonic header stamps on {topic}: message {i} is stamped "
                             f"{back[i] / 1e9:.3f} s before an earlier one (more than max_reorder_s = "
                             f"{max_reorder_ns / 1e9:g} s)")
    return np.argsort(s, kind="stable")


def read_bag(path: str | os.PathLike[str], topics: TopicsConfig, *, vision: bool = True, audition: bool = True,
             inertial: bool = True) -> BagStreams:
    """Read the streams of ``path`` that ``topics`` names (``vision``/``audition``/``inertial``: which
    sensors are needed; a needed sensor without a section or without messages is an error)."""
    p = Path(path)
    reader = _open(p)
    try:
        found = tuple(sorted({c.topic for c in reader.connections}))
        reorder = int(round(topics.max_reorder_s * 1e9))
        for name, wanted, section in (("stereo", vision, topics.stereo), ("audio", audition, topics.audio),
                                      ("imu", inertial, topics.imu)):
            if wanted and section is None:
                raise ValueError(f"the topics file has no [{name}] section; add one or leave that sensor out")
        h = topics.head
        joint_msgs = _messages(reader, p, h.joint_states, m.MSG["joint_state"])
        _need(joint_msgs, p, h.joint_states, "sensor_msgs/JointState", found)
        raw_joints = _joints(joint_msgs, p, h.joint_states, topics, reorder)
        commands = None
        if h.command:
            cmd_msgs = _messages(reader, p, h.command, m.MSG["joint_state"])
            commands = _joints(cmd_msgs, p, h.command, topics, reorder) if cmd_msgs else None
        stereo = _stereo(reader, p, topics, reorder, found) if vision else None
        audio = _audio(reader, p, topics, reorder, found) if audition else None
        imu = _imu(reader, p, topics, reorder, found) if inertial else None
        run_cfg = None
        cfg_msgs = _messages(reader, p, topics.run_config, m.MSG["string"])
        if cfg_msgs:
            try:
                run_cfg = json.loads(cfg_msgs[0].data)
            except json.JSONDecodeError as exc:
                raise ValueError(f"bag {p}: {topics.run_config} is not JSON ({exc})") from None
    finally:
        reader.close()

    firsts = [raw_joints[0][0]]
    if stereo is not None:
        firsts.append(stereo[0][0])
    if imu is not None:
        firsts.append(imu[0][0])
    if audio is not None:
        firsts.append(audio[0])
    origin = int(min(firsts))

    def sec(ns: NDArray[np.int64]) -> NDArray[np.float64]:
        return (ns - origin) / 1e9

    joints = JointStream(sec(raw_joints[0]), raw_joints[1], raw_joints[2])
    cmd = None if commands is None else JointStream(sec(commands[0]), commands[1], commands[2])
    st = None
    if stereo is not None:
        st = StereoStream(sec(stereo[0]), stereo[1], stereo[2], stereo[3], stereo[4])
    im = None if imu is None else ImuStream(sec(imu[0]), imu[1], imu[2])
    au = None
    if audio is not None:
        start_ns, fs, samples, present, fmt = audio
        au = AudioStream(fs_hz=fs, first_index=int(round((start_ns - origin) * fs / 1e9)), samples=samples,
                         present=present, sample_format=fmt)
    return BagStreams(path=p, origin_ns=origin, joints=joints, stereo=st, audio=au, imu=im, commands=cmd,
                      run_config=run_cfg, topics_found=found)


def _joints(msgs: list[Any], path: Path, topic: str, topics: TopicsConfig, reorder: int
            ) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]:
    h = topics.head
    stamps, pan, tilt = [], [], []
    for i, msg in enumerate(msgs):
        names = list(msg.name)
        pos = np.asarray(msg.position, dtype=np.float64)
        for joint in (h.pan_joint, h.tilt_joint):
            if joint not in names:
                raise ValueError(f"bag {path}: {topic} message {i} has no joint {joint!r} (names: {names}); "
                                 "set pan_joint / tilt_joint in the topics file")
        if pos.size != len(names):
            raise ValueError(f"bag {path}: {topic} message {i} has {pos.size} positions for {len(names)} joints")
        stamps.append(m.stamp_ns(msg.header))
        pan.append(h.pan_sign * pos[names.index(h.pan_joint)] + h.pan_offset_rad)
        tilt.append(h.tilt_sign * pos[names.index(h.tilt_joint)] + h.tilt_offset_rad)
    order = _sorted_stamps(stamps, path, topic, reorder)
    t = np.asarray(stamps, dtype=np.int64)[order]
    p, q = np.asarray(pan)[order], np.asarray(tilt)[order]
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(q))):
        raise ValueError(f"bag {path}: {topic} has NaN or infinite joint positions")
    keep = np.concatenate([[True], np.diff(t) > 0])  # one state per stamp (the first)
    return t[keep], p[keep], q[keep]


def _stereo(reader: Any, path: Path, topics: TopicsConfig, reorder: int, found: tuple[str, ...]) -> tuple[Any, ...]:
    s = topics.stereo
    assert s is not None
    infos = []
    for topic in (s.left_info, s.right_info):
        msgs = _messages(reader, path, topic, m.MSG["camera_info"])
        if not msgs:
            raise ValueError(f"bag {path}: no CameraInfo on {topic}: bvm needs the rectified intrinsics and the "
                             "baseline (right P[0, 3] = -f * baseline); record the camera_info topics")
        infos.append(msgs[0])
    camera = m.stereo_camera_from_info(infos[0], infos[1], topics=(s.left_info, s.right_info))
    sides = []
    for topic in (s.left_image, s.right_image):
        msgs = _messages(reader, path, topic, m.MSG["image"])
        _need(msgs, path, topic, "sensor_msgs/Image", found)
        stamps = [m.stamp_ns(x.header) for x in msgs]
        order = _sorted_stamps(stamps, path, topic, reorder)
        sides.append(([stamps[i] for i in order], [msgs[i] for i in order], topic))
    (tl, ml, topic_l), (tr, mr, topic_r) = sides
    tr_arr = np.asarray(tr, dtype=np.int64)
    t, left, right = [], [], []
    for ts, msg in zip(tl, ml):
        j = int(np.searchsorted(tr_arr, ts))
        best = min((k for k in (j - 1, j) if 0 <= k < tr_arr.size), key=lambda k: abs(int(tr_arr[k]) - ts),
                   default=None)
        if best is None or abs(int(tr_arr[best]) - ts) > STEREO_PAIR_TOLERANCE_NS:
            continue
        if t and ts == t[-1]:
            continue  # one pair per stamp
        img_l = m.image_to_array(msg, topic=topic_l)
        img_r = m.image_to_array(mr[best], topic=topic_r)
        if img_l.shape[:2] != (camera.height_px, camera.width_px) or img_r.shape != img_l.shape:
            raise ValueError(f"bag {path}: {topic_l}/{topic_r} images of {img_l.shape[1]}x{img_l.shape[0]} and "
                             f"{img_r.shape[1]}x{img_r.shape[0]} px do not match CameraInfo's "
                             f"{camera.width_px}x{camera.height_px}")
        t.append(ts)
        left.append(img_l)
        right.append(img_r)
    if not t:
        raise ValueError(f"bag {path}: no left/right image pairs within {STEREO_PAIR_TOLERANCE_NS / 1e6:g} ms on "
                         f"{topic_l} and {topic_r}")
    return np.asarray(t, dtype=np.int64), left, right, camera, len(tl) - len(t)


def _audio(reader: Any, path: Path, topics: TopicsConfig, reorder: int, found: tuple[str, ...]) -> tuple[Any, ...]:
    a = topics.audio
    assert a is not None
    channels, fs, fmt = a.channels, a.sample_rate_hz, a.sample_format
    if a.info:
        infos = _messages(reader, path, a.info, m.MSG["audio_info"])
        if infos:
            info = infos[0]
            got = (int(info.channels), int(info.sample_rate), str(info.sample_format))
            for name, mine, theirs in (("channels", channels, got[0]), ("sample_rate_hz", fs, got[1]),
                                       ("sample_format", fmt, got[2])):
                if mine is not None and mine != theirs:
                    raise ValueError(f"bag {path}: {a.info} says {name} = {theirs!r} but the topics file says "
                                     f"{mine!r}")
            if str(info.coding_format).lower() not in ("wave", "pcm", "raw", ""):
                raise ValueError(f"bag {path}: {a.info}: coding_format {info.coding_format!r} is compressed audio; "
                                 "bvm reads raw interleaved PCM ('wave')")
            channels, fs, fmt = got
        elif None in (channels, fs, fmt):
            raise ValueError(f"bag {path}: no AudioInfo on {a.info}; give channels, sample_rate_hz and "
                             "sample_format in the topics file's [audio] section")
    assert channels is not None and fs is not None and fmt is not None
    if fmt not in m.AUDIO_FORMATS:
        raise ValueError(f"bag {path}: {a.topic}: unknown audio sample format {fmt!r}; bvm reads "
                         f"{sorted(m.AUDIO_FORMATS)}")
    if max(a.left_channel, a.right_channel) >= channels:
        raise ValueError(f"bag {path}: {a.topic} has {channels} channels; left_channel = {a.left_channel} and "
                         f"right_channel = {a.right_channel} must be below that")
    msgs = _messages(reader, path, a.topic, m.MSG["audio"])
    _need(msgs, path, a.topic, "audio_common_msgs/AudioDataStamped", found)
    stamps = [m.stamp_ns(x.header) for x in msgs]
    order = _sorted_stamps(stamps, path, a.topic, reorder)
    chunks = []
    for i in order:
        x = m.audio_from_bytes(msgs[i].audio.data, channels=channels, sample_format=fmt, topic=a.topic)
        chunks.append((stamps[i], x[[a.left_channel, a.right_channel]] * a.full_scale_pa))
    start_ns = chunks[0][0]
    tol = int(round(AUDIO_CONTIGUITY_TOLERANCE_S * fs))
    placed, cursor = [], 0
    for ns, x in chunks:
        at = int(round((ns - start_ns) * fs / 1e9))
        if abs(at - cursor) <= tol or at < cursor:
            at = cursor  # continues the stream (stamp jitter); an overlap is the next samples too
        placed.append((at, x))
        cursor = at + x.shape[1]
    samples = np.zeros((2, cursor))
    present = np.zeros(cursor, dtype=bool)
    for at, x in placed:
        samples[:, at: at + x.shape[1]] = x
        present[at: at + x.shape[1]] = True
    if not np.all(np.isfinite(samples)):
        raise ValueError(f"bag {path}: {a.topic} has NaN or infinite samples")
    return start_ns, fs, samples, present, fmt


def _imu(reader: Any, path: Path, topics: TopicsConfig, reorder: int, found: tuple[str, ...]) -> tuple[Any, ...]:
    i = topics.imu
    assert i is not None
    msgs = _messages(reader, path, i.topic, m.MSG["imu"])
    _need(msgs, path, i.topic, "sensor_msgs/Imu", found)
    stamps = [m.stamp_ns(x.header) for x in msgs]
    order = _sorted_stamps(stamps, path, i.topic, reorder)
    gyro = np.array([[msgs[k].angular_velocity.x, msgs[k].angular_velocity.y, msgs[k].angular_velocity.z]
                     for k in order])
    accel = np.array([[msgs[k].linear_acceleration.x, msgs[k].linear_acceleration.y, msgs[k].linear_acceleration.z]
                      for k in order])
    t = np.asarray(stamps, dtype=np.int64)[order]
    if not (np.all(np.isfinite(gyro)) and np.all(np.isfinite(accel))):
        raise ValueError(f"bag {path}: {i.topic} has NaN or infinite samples")
    keep = np.concatenate([[True], np.diff(t) > 0])
    return t[keep], gyro[keep], accel[keep]
