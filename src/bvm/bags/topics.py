"""``TopicsConfig``: how a robot's bag maps onto bvm's sensors (the topics file, TOML).

One section per sensor; a missing section means the bag has no such sensor (``[head]`` is required).
Frames: bvm's head frame {H} is X right, Y down, Z forward (docs/conventions.md section 1, the camera
convention), at pan = tilt = 0 aligned with the base (map) frame {E}. The mounting rotations say how a
sensor's frame sits in {H}: ``R_head_camera`` maps the left camera's optical frame (X right, Y down,
Z forward, ROS's ``*_optical_frame``) into {H}; ``R_head_imu`` maps the IMU's frame (often REP 103: X
forward, Y left, Z up) into {H}. Rotations are 3x3 row lists.

``topics/sim_impep.toml`` is the simulator's file, and the example to copy for another head
(README, "Run on your robot's bag").

>>> cfg = load_topics(default_topics_path())
>>> cfg.stereo.left_image, cfg.head.pan_joint, cfg.audio.block_s
('/stereo/left/image_raw', 'pan', 0.2)
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from bvm._config_io import checked_kwargs
from bvm.bags.messages import AUDIO_FORMATS

__all__ = ["StereoTopics", "AudioTopics", "ImuTopics", "HeadTopics", "TopicsConfig", "load_topics",
           "default_topics_path", "IDENTITY"]

IDENTITY: tuple[tuple[float, ...], ...] = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
#: Largest deviation from orthonormality accepted in a mounting rotation.
_ROTATION_TOL = 1e-6


def _rotation(name: str, rows: Any) -> tuple[tuple[float, ...], ...]:
    R = np.asarray(rows, dtype=np.float64)
    if R.shape != (3, 3) or not np.all(np.isfinite(R)):
        raise ValueError(f"{name} must be a 3x3 rotation (three rows of three numbers), got {rows!r}")
    if np.abs(R @ R.T - np.eye(3)).max() > _ROTATION_TOL or np.linalg.det(R) < 0:
        raise ValueError(f"{name} is not a rotation (R R^T != I or det < 0): {rows!r}")
    return tuple(tuple(float(v) for v in row) for row in R)


def _topic(section: str, name: str, value: Any, *, optional: bool = False) -> str:
    if value is None and optional:
        return ""
    if not isinstance(value, str) or not value.startswith("/"):
        raise ValueError(f"[{section}] {name} must be a topic name starting with '/', got {value!r}")
    return value


def _positive(section: str, name: str, value: Any) -> float:
    v = float(value)
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"[{section}] {name} must be a finite number > 0, got {value!r}")
    return v


@dataclass(frozen=True)
class StereoTopics:
    """A rectified stereo pair: ``sensor_msgs/Image`` (rgb8, bgr8, rgba8, bgra8, mono8) and ``CameraInfo``.

    ``reprojection_error_px``: the pair's largest disparity error, which sets the vision model's
    ``sigma_min`` (``bvm.experiment.models.vision_config``).
    """

    left_image: str = "/stereo/left/image_raw"
    right_image: str = "/stereo/right/image_raw"
    left_info: str = "/stereo/left/camera_info"
    right_info: str = "/stereo/right/camera_info"
    left_frame: str = "left_camera_optical"
    right_frame: str = "right_camera_optical"
    R_head_camera: tuple[tuple[float, ...], ...] = IDENTITY
    reprojection_error_px: float = 0.5

    def __post_init__(self) -> None:
        for name in ("left_image", "right_image", "left_info", "right_info"):
            _topic("stereo", name, getattr(self, name))
        object.__setattr__(self, "R_head_camera", _rotation("[stereo] R_head_camera", self.R_head_camera))
        object.__setattr__(self, "reprojection_error_px",
                           _positive("stereo", "reprojection_error_px", self.reprojection_error_px))


@dataclass(frozen=True)
class AudioTopics:
    """Binaural audio as ``audio_common_msgs/AudioDataStamped`` chunks (interleaved PCM, stamp = first sample).

    The layout comes from the ``info`` topic (``AudioInfo``) when the bag has one, else from
    ``channels``, ``sample_rate_hz`` and ``sample_format`` here (both given: they must agree).
    ``left_channel``/``right_channel``: which interleaved channels are the ears. ``full_scale_pa``:
    the pressure (Pa) of sample value 1.0 (integer formats are scaled to +-1 first). ``model``:
    ``"sim"`` (the simulated head's shipped binaural model) or the path of a ``bvm calibrate-audio``
    or ``bvm adapt-audio`` file. ``block_s``: the window handed to the binaural front end at each step.
    ``detection_level_dbfs``: the front end's sound-detection threshold (dB re 1 Pa).
    """

    topic: str = "/audio/audio_stamped"
    info: str = "/audio/audio_info"
    frame: str = "head"
    channels: int | None = None
    sample_rate_hz: int | None = None
    sample_format: str | None = None
    left_channel: int = 0
    right_channel: int = 1
    full_scale_pa: float = 1.0
    model: str = "sim"
    block_s: float = 0.2
    detection_level_dbfs: float = -50.0

    def __post_init__(self) -> None:
        _topic("audio", "topic", self.topic)
        object.__setattr__(self, "info", _topic("audio", "info", self.info or None, optional=True))
        if self.sample_format is not None and self.sample_format not in AUDIO_FORMATS:
            raise ValueError(f"[audio] sample_format must be one of {sorted(AUDIO_FORMATS)}, "
                             f"got {self.sample_format!r}")
        if self.channels is not None and (not isinstance(self.channels, int) or self.channels < 2):
            raise ValueError(f"[audio] channels must be an integer >= 2 (two ears), got {self.channels!r}")
        if self.sample_rate_hz is not None and (not isinstance(self.sample_rate_hz, int) or self.sample_rate_hz < 1):
            raise ValueError(f"[audio] sample_rate_hz must be a positive integer, got {self.sample_rate_hz!r}")
        for name in ("left_channel", "right_channel"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 0:
                raise ValueError(f"[audio] {name} must be a channel index >= 0, got {v!r}")
        if self.left_channel == self.right_channel:
            raise ValueError("[audio] left_channel and right_channel must differ")
        if not self.info and None in (self.channels, self.sample_rate_hz, self.sample_format):
            raise ValueError("[audio] without an info topic, give channels, sample_rate_hz and sample_format")
        for name in ("full_scale_pa", "block_s"):
            object.__setattr__(self, name, _positive("audio", name, getattr(self, name)))


@dataclass(frozen=True)
class ImuTopics:
    """``sensor_msgs/Imu``: angular velocity (rad/s) and linear acceleration (specific force, m/s^2).

    ``on_head``: the IMU turns with the pan/tilt joints (the simulator's and IMPEP's); False for
    one on the base.
    """

    topic: str = "/imu/data"
    frame: str = "imu"
    R_head_imu: tuple[tuple[float, ...], ...] = IDENTITY
    on_head: bool = True

    def __post_init__(self) -> None:
        _topic("imu", "topic", self.topic)
        object.__setattr__(self, "R_head_imu", _rotation("[imu] R_head_imu", self.R_head_imu))
        if not isinstance(self.on_head, bool):
            raise ValueError(f"[imu] on_head must be true or false, got {self.on_head!r}")


@dataclass(frozen=True)
class HeadTopics:
    """The pan-tilt joints: ``sensor_msgs/JointState`` (radians), their limits and speeds.

    ``pan = pan_sign * position[pan_joint] + pan_offset_rad`` (and the same for tilt) gives bvm's
    angles (pan positive to the right, tilt positive down: ``R_EH = R_y(pan) R_x(tilt)``).
    ``command``: optional topic of the gaze commands the robot received (a JointState with the
    target positions): replay compares its own gaze decisions with them.
    """

    joint_states: str = "/joint_states"
    pan_joint: str = "pan"
    tilt_joint: str = "tilt"
    pan_sign: float = 1.0
    tilt_sign: float = 1.0
    pan_offset_rad: float = 0.0
    tilt_offset_rad: float = 0.0
    command: str = "/head/command"
    base_frame: str = "bvm_base"
    head_frame: str = "head"
    pan_limits_deg: tuple[float, float] = (-160.0, 160.0)
    tilt_limits_deg: tuple[float, float] = (-45.0, 45.0)
    pan_max_speed_deg_s: float = 120.0
    tilt_max_speed_deg_s: float = 120.0

    def __post_init__(self) -> None:
        _topic("head", "joint_states", self.joint_states)
        object.__setattr__(self, "command", _topic("head", "command", self.command or None, optional=True))
        for name in ("pan_sign", "tilt_sign"):
            if getattr(self, name) not in (1, -1, 1.0, -1.0):
                raise ValueError(f"[head] {name} must be 1 or -1, got {getattr(self, name)!r}")
        for name in ("pan_limits_deg", "tilt_limits_deg"):
            lo, hi = (float(v) for v in getattr(self, name))
            if not lo < hi:
                raise ValueError(f"[head] {name} must be (min, max) with min < max, got {getattr(self, name)!r}")
            object.__setattr__(self, name, (lo, hi))
        for name in ("pan_max_speed_deg_s", "tilt_max_speed_deg_s"):
            object.__setattr__(self, name, _positive("head", name, getattr(self, name)))


@dataclass(frozen=True)
class TopicsConfig:
    """A robot's topics file: which topics carry what, in which frames (module doc).

    ``max_reorder_s``: header stamps on one topic may run backwards by up to this much (late or
    out-of-order messages, sorted by stamp); a larger jump back is a broken clock and an error.
    ``ground_truth``: topic prefix of the simulator's ground truth (ignored by replay).
    """

    head: HeadTopics = field(default_factory=HeadTopics)
    stereo: StereoTopics | None = None
    audio: AudioTopics | None = None
    imu: ImuTopics | None = None
    name: str = ""
    max_reorder_s: float = 0.5
    ground_truth: str = "/ground_truth"
    run_config: str = "/bvm/run_config"

    def __post_init__(self) -> None:
        object.__setattr__(self, "max_reorder_s", _positive("topics", "max_reorder_s", self.max_reorder_s))

    @property
    def R_head_camera(self) -> NDArray[np.float64]:
        return np.array(self.stereo.R_head_camera if self.stereo else IDENTITY)

    @property
    def R_head_imu(self) -> NDArray[np.float64]:
        return np.array(self.imu.R_head_imu if self.imu else IDENTITY)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "TopicsConfig":
        """Read a topics table; each section through the checked reader (unknown keys are named)."""
        rest = dict(d)
        sections: dict[str, Any] = {}
        for key, sub in (("head", HeadTopics), ("stereo", StereoTopics), ("audio", AudioTopics), ("imu", ImuTopics)):
            if rest.get(key) is not None:
                table = rest.pop(key)
                if not isinstance(table, dict):
                    raise ValueError(f"[{key}] must be a table of keys, got {table!r}")
                sections[key] = sub(**checked_kwargs(sub, table))
        return cls(**checked_kwargs(cls, rest), **sections)


def load_topics(path: str | Path) -> TopicsConfig:
    """Read a topics file; ValueError naming the file and the bad key."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"topics file {p} not found (see topics/sim_impep.toml for an example)")
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
        return TopicsConfig.from_dict(data)
    except (tomllib.TOMLDecodeError, ValueError, TypeError) as exc:
        raise ValueError(f"topics file {p}: {exc}") from None


def default_topics_path() -> Path:
    """The simulator's topics file, ``topics/sim_impep.toml`` at the repository root."""
    from bvm.datasets import data_dir

    return data_dir().parent / "topics" / "sim_impep.toml"
