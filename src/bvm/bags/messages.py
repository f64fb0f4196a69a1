"""ROS 2 message types of a bvm bag: the type store, the audio layout, and numpy <-> message conversions.

Standard types come from ``rosbags``' ROS 2 Humble store (``sensor_msgs``, ``std_msgs``,
``geometry_msgs``, ``tf2_msgs``). Binaural audio uses ``audio_common_msgs`` (ros-drivers/audio_common),
registered here from its message definitions since no ROS install is needed:

- ``audio_common_msgs/msg/AudioInfo``: ``channels``, ``sample_rate`` (Hz), ``sample_format``
  (GStreamer names: ``S16LE``, ``S32LE``, ``F32LE``, ``F64LE``), ``bitrate``, ``coding_format``
  (``wave``: raw interleaved PCM);
- ``audio_common_msgs/msg/AudioDataStamped``: ``header`` (stamp = time of the chunk's *first*
  sample) and ``audio.data`` (``uint8[]``: the interleaved samples, little endian).

Times are integer nanoseconds in messages (``builtin_interfaces/Time``) and float seconds in bvm.

>>> ns = seconds_to_ns(1.25); ns, stamp_ns(header(ns, "base"))
(1250000000, 1250000000)
>>> a = np.arange(6, dtype=np.float64).reshape(2, 3)
>>> np.array_equal(audio_from_bytes(audio_to_bytes(a, "F64LE"), channels=2, sample_format="F64LE"), a)
True
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from rosbags.typesys import Stores, get_typestore, get_types_from_msg

from bvm.vision import StereoCamera

__all__ = [
    "typestore", "AUDIO_FORMATS", "IMAGE_ENCODINGS", "seconds_to_ns", "ns_to_seconds", "header", "stamp_ns",
    "image_msg", "image_to_array", "camera_info_msg", "stereo_camera_from_info", "imu_msg", "joint_state_msg",
    "tf_msg", "quaternion_from_matrix", "matrix_from_quaternion", "audio_info_msg", "audio_msg", "audio_to_bytes",
    "audio_from_bytes", "point_msg", "bool_msg", "string_msg", "point_cloud_msg", "MSG",
]

#: Message type names used in bvm bags.
MSG = {
    "image": "sensor_msgs/msg/Image",
    "camera_info": "sensor_msgs/msg/CameraInfo",
    "imu": "sensor_msgs/msg/Imu",
    "joint_state": "sensor_msgs/msg/JointState",
    "tf": "tf2_msgs/msg/TFMessage",
    "audio": "audio_common_msgs/msg/AudioDataStamped",
    "audio_info": "audio_common_msgs/msg/AudioInfo",
    "point": "geometry_msgs/msg/PointStamped",
    "bool": "std_msgs/msg/Bool",
    "string": "std_msgs/msg/String",
    "point_cloud": "sensor_msgs/msg/PointCloud2",
}

#: audio_common_msgs (ros-drivers/audio_common, ROS 2 branch), as published there.
AUDIO_COMMON_MSGS = {
    "audio_common_msgs/msg/AudioInfo": (
        "uint8 channels\nuint32 sample_rate\nstring sample_format\nuint32 bitrate\nstring coding_format\n"
    ),
    "audio_common_msgs/msg/AudioData": "uint8[] data\n",
    "audio_common_msgs/msg/AudioDataStamped": "std_msgs/Header header\naudio_common_msgs/AudioData audio\n",
}

#: Sample formats (GStreamer names) -> numpy little-endian dtypes.
AUDIO_FORMATS: dict[str, str] = {"S16LE": "<i2", "S32LE": "<i4", "F32LE": "<f4", "F64LE": "<f8"}
#: Image encodings (sensor_msgs/image_encodings) -> (numpy dtype, channels); colour is converted to RGB.
IMAGE_ENCODINGS: dict[str, tuple[str, int]] = {
    "rgb8": ("u1", 3), "bgr8": ("u1", 3), "rgba8": ("u1", 4), "bgra8": ("u1", 4), "mono8": ("u1", 1),
}


@lru_cache(maxsize=1)
def typestore() -> Any:
    """The ROS 2 Humble type store with ``audio_common_msgs`` registered (built once)."""
    store = get_typestore(Stores.ROS2_HUMBLE)
    types: dict[str, Any] = {}
    for name, text in AUDIO_COMMON_MSGS.items():
        types.update(get_types_from_msg(text, name))
    store.register(types)
    return store


def _t(name: str) -> Any:
    return typestore().types[name]


# ------------------------------------------------------------------ time
def seconds_to_ns(t_s: float) -> int:
    """Seconds -> integer nanoseconds (nearest); ValueError for NaN, inf or negative times."""
    if not (math.isfinite(t_s) and t_s >= 0):
        raise ValueError(f"time stamps must be finite seconds >= 0, got {t_s}")
    return int(round(t_s * 1e9))


def ns_to_seconds(ns: int) -> float:
    """Integer nanoseconds -> seconds (correctly rounded: ``k / rate`` times come back bit for bit)."""
    return int(ns) / 1e9


def header(ns: int, frame_id: str) -> Any:
    sec, nsec = divmod(int(ns), 1_000_000_000)
    return _t("std_msgs/msg/Header")(stamp=_t("builtin_interfaces/msg/Time")(sec=sec, nanosec=nsec),
                                     frame_id=frame_id)


def stamp_ns(h: Any) -> int:
    """A ``std_msgs/Header``'s stamp in nanoseconds."""
    return int(h.stamp.sec) * 1_000_000_000 + int(h.stamp.nanosec)


# ------------------------------------------------------------------ images
def image_msg(image: NDArray[np.uint8], ns: int, frame_id: str) -> Any:
    """``sensor_msgs/Image`` of an (H, W, 3) RGB uint8 image (``rgb8``) or (H, W) grey one (``mono8``)."""
    img = np.ascontiguousarray(image)
    if img.dtype != np.uint8 or img.ndim not in (2, 3) or (img.ndim == 3 and img.shape[2] != 3):
        raise ValueError(f"images must be (H, W) or (H, W, 3) uint8, got {img.shape} {img.dtype}")
    enc = "rgb8" if img.ndim == 3 else "mono8"
    h, w = img.shape[:2]
    return _t(MSG["image"])(header=header(ns, frame_id), height=h, width=w, encoding=enc, is_bigendian=0,
                            step=img.strides[0], data=img.reshape(-1))


def image_to_array(msg: Any, *, topic: str) -> NDArray[np.uint8]:
    """An Image message as (H, W, 3) RGB (colour encodings) or (H, W) uint8 (``mono8``); rows honour ``step``."""
    enc = str(msg.encoding)
    if enc not in IMAGE_ENCODINGS:
        raise ValueError(f"{topic}: unknown image encoding {enc!r}; bvm reads {sorted(IMAGE_ENCODINGS)}")
    _, ch = IMAGE_ENCODINGS[enc]
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    data = np.asarray(msg.data, dtype=np.uint8)
    if h < 1 or w < 1 or step < w * ch or data.size < step * h:
        raise ValueError(f"{topic}: image data of {data.size} bytes does not hold {h} rows of step {step} "
                         f"for a {w}x{h} {enc} image")
    rows = data[: step * h].reshape(h, step)[:, : w * ch]
    img = rows.reshape(h, w, ch) if ch > 1 else rows.reshape(h, w)
    if enc.startswith("bgr"):
        img = img[:, :, 2::-1]
    elif enc == "rgba8":
        img = img[:, :, :3]
    return np.ascontiguousarray(img)


def camera_info_msg(camera: StereoCamera, ns: int, frame_id: str, *, right: bool) -> Any:
    """``sensor_msgs/CameraInfo`` of a rectified pair: K, identity R, and P with ``P[0, 3] = -f b`` on the right."""
    f, cx, cy = camera.focal_px, camera.cx_px, camera.cy_px
    cx_r = cx + camera.doffs_px if right else cx
    tx = -f * camera.baseline_m if right else 0.0
    K = np.array([f, 0.0, cx_r, 0.0, f, cy, 0.0, 0.0, 1.0])
    P = np.array([f, 0.0, cx_r, tx, 0.0, f, cy, 0.0, 0.0, 0.0, 1.0, 0.0])
    roi = _t("sensor_msgs/msg/RegionOfInterest")(x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
    return _t(MSG["camera_info"])(
        header=header(ns, frame_id), height=camera.height_px, width=camera.width_px, distortion_model="plumb_bob",
        d=np.zeros(5), k=K, r=np.eye(3).reshape(-1), p=P, binning_x=0, binning_y=0, roi=roi)


def stereo_camera_from_info(left: Any, right: Any, *, topics: tuple[str, str]) -> StereoCamera:
    """The rectified pair of two CameraInfo messages (baseline ``b = -P_right[0, 3] / f``)."""
    P_l = np.asarray(left.p, dtype=np.float64).reshape(3, 4)
    P_r = np.asarray(right.p, dtype=np.float64).reshape(3, 4)
    f = P_l[0, 0]
    if not (math.isfinite(f) and f > 0):
        raise ValueError(f"{topics[0]}: CameraInfo P has no focal length (P[0, 0] = {f}); "
                         "publish the rectified projection matrix")
    if abs(P_r[0, 0] - f) > 1e-6 * f:
        raise ValueError(f"{topics[1]}: rectified focal lengths differ ({P_r[0, 0]} vs {f} px)")
    baseline = -P_r[0, 3] / P_r[0, 0]
    if not (math.isfinite(baseline) and baseline > 0):
        raise ValueError(f"{topics[1]}: CameraInfo P[0, 3] = {P_r[0, 3]} gives no positive stereo baseline "
                         "(expected P[0, 3] = -f * baseline on the right camera)")
    if (left.width, left.height) != (right.width, right.height):
        raise ValueError(f"{topics[1]}: image size {right.width}x{right.height} differs from the left "
                         f"camera's {left.width}x{left.height}")
    return StereoCamera(focal_px=f, cx_px=P_l[0, 2], cy_px=P_l[1, 2], width_px=int(left.width),
                        height_px=int(left.height), baseline_m=baseline, doffs_px=P_r[0, 2] - P_l[0, 2])


# ------------------------------------------------------------------ IMU, joints, tf
def _vec3(v: ArrayLike) -> Any:
    x, y, z = (float(c) for c in np.asarray(v, dtype=np.float64).reshape(3))
    return _t("geometry_msgs/msg/Vector3")(x=x, y=y, z=z)


def imu_msg(gyro: ArrayLike, accel: ArrayLike, ns: int, frame_id: str) -> Any:
    """``sensor_msgs/Imu`` with angular velocity (rad/s) and specific force (m/s^2); no orientation
    (``orientation_covariance[0] = -1``, REP 145)."""
    cov_none = np.zeros(9)
    cov_none[0] = -1.0
    q = _t("geometry_msgs/msg/Quaternion")(x=0.0, y=0.0, z=0.0, w=1.0)
    return _t(MSG["imu"])(header=header(ns, frame_id), orientation=q, orientation_covariance=cov_none,
                          angular_velocity=_vec3(gyro), angular_velocity_covariance=np.zeros(9),
                          linear_acceleration=_vec3(accel), linear_acceleration_covariance=np.zeros(9))


def joint_state_msg(names: list[str], position: ArrayLike, ns: int, *, velocity: ArrayLike | None = None) -> Any:
    pos = np.asarray(position, dtype=np.float64).reshape(-1)
    vel = np.zeros(0) if velocity is None else np.asarray(velocity, dtype=np.float64).reshape(-1)
    return _t(MSG["joint_state"])(header=header(ns, ""), name=list(names), position=pos, velocity=vel,
                                  effort=np.zeros(0))


def quaternion_from_matrix(R: ArrayLike) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation matrix (scipy's convention, w >= 0)."""
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(np.asarray(R, dtype=np.float64)).as_quat()
    return (float(x), float(y), float(z), float(w)) if w >= 0 else (-float(x), -float(y), -float(z), -float(w))


def matrix_from_quaternion(q: Any) -> NDArray[np.float64]:
    """The rotation matrix of a ``geometry_msgs/Quaternion`` (normalised first)."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_quat([q.x, q.y, q.z, q.w]).as_matrix()


def tf_msg(transforms: list[tuple[str, str, ArrayLike, ArrayLike | None]], ns: int) -> Any:
    """``tf2_msgs/TFMessage``: ``(parent, child, R_parent_child, translation_m or None)`` each."""
    out = []
    for parent, child, R, translation in transforms:
        x, y, z, w = quaternion_from_matrix(R)
        tr = _t("geometry_msgs/msg/Transform")(translation=_vec3((0.0, 0.0, 0.0) if translation is None else translation),
                                               rotation=_t("geometry_msgs/msg/Quaternion")(x=x, y=y, z=z, w=w))
        out.append(_t("geometry_msgs/msg/TransformStamped")(header=header(ns, parent), child_frame_id=child,
                                                            transform=tr))
    return _t(MSG["tf"])(transforms=out)


# ------------------------------------------------------------------ audio
def audio_info_msg(*, channels: int, sample_rate_hz: int, sample_format: str) -> Any:
    if sample_format not in AUDIO_FORMATS:
        raise ValueError(f"sample_format must be one of {sorted(AUDIO_FORMATS)}, got {sample_format!r}")
    bits = np.dtype(AUDIO_FORMATS[sample_format]).itemsize * 8
    return _t(MSG["audio_info"])(channels=channels, sample_rate=int(sample_rate_hz), sample_format=sample_format,
                                 bitrate=int(sample_rate_hz) * channels * bits, coding_format="wave")


def audio_to_bytes(samples: NDArray[np.floating], sample_format: str) -> NDArray[np.uint8]:
    """(channels, n) samples -> interleaved little-endian bytes (integer formats: full scale = 1.0)."""
    dt = np.dtype(AUDIO_FORMATS[sample_format])
    x = np.asarray(samples, dtype=np.float64).T
    if dt.kind == "i":
        full = float(np.iinfo(dt).max)
        x = np.clip(np.rint(x * full), np.iinfo(dt).min, full)
    return np.ascontiguousarray(x.astype(dt)).view(np.uint8).reshape(-1)


def audio_msg(samples: NDArray[np.floating], ns: int, frame_id: str, *, sample_format: str) -> Any:
    """``AudioDataStamped`` of (channels, n) samples; the stamp is the first sample's time."""
    data = _t("audio_common_msgs/msg/AudioData")(data=audio_to_bytes(samples, sample_format))
    return _t(MSG["audio"])(header=header(ns, frame_id), audio=data)


def audio_from_bytes(data: ArrayLike, *, channels: int, sample_format: str, topic: str = "audio"
                     ) -> NDArray[np.float64]:
    """Interleaved bytes -> (channels, n) float64 samples (integer formats scaled to full scale 1.0)."""
    if sample_format not in AUDIO_FORMATS:
        raise ValueError(f"{topic}: unknown audio sample format {sample_format!r}; bvm reads {sorted(AUDIO_FORMATS)}")
    dt = np.dtype(AUDIO_FORMATS[sample_format])
    raw = np.asarray(data, dtype=np.uint8)
    frame = dt.itemsize * channels
    if raw.size % frame:
        raise ValueError(f"{topic}: {raw.size} bytes is not a whole number of {channels}-channel {sample_format} "
                         f"frames ({frame} bytes each); check the audio layout (channels, sample_format)")
    x = raw.view(dt).reshape(-1, channels).T.astype(np.float64)
    if dt.kind == "i":
        x /= float(np.iinfo(dt).max)
    return x


# ------------------------------------------------------------------ ground truth, metadata, maps
def point_msg(p: ArrayLike, ns: int, frame_id: str) -> Any:
    x, y, z = (float(c) for c in np.asarray(p, dtype=np.float64).reshape(3))
    return _t(MSG["point"])(header=header(ns, frame_id), point=_t("geometry_msgs/msg/Point")(x=x, y=y, z=z))


def bool_msg(value: bool) -> Any:
    return _t(MSG["bool"])(data=bool(value))


def string_msg(text: str) -> Any:
    return _t(MSG["string"])(data=text)


def point_cloud_msg(points: NDArray[np.float32], occupancy: NDArray[np.float32], ns: int, frame_id: str) -> Any:
    """``sensor_msgs/PointCloud2`` with float32 fields x, y, z (m) and ``occupancy`` (P(O=1))."""
    n = int(points.shape[0])
    rec = np.empty(n, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("occupancy", "<f4")])
    rec["x"], rec["y"], rec["z"] = points[:, 0], points[:, 1], points[:, 2]
    rec["occupancy"] = occupancy
    PF = _t("sensor_msgs/msg/PointField")
    fields = [PF(name=name, offset=4 * i, datatype=PF.FLOAT32, count=1)
              for i, name in enumerate(("x", "y", "z", "occupancy"))]
    return _t(MSG["point_cloud"])(header=header(ns, frame_id), height=1, width=n, fields=fields, is_bigendian=False,
                                  point_step=16, row_step=16 * n, data=rec.view(np.uint8).reshape(-1),
                                  is_dense=True)
