"""Configuration of the simulated IMPEP head (one frozen dataclass per part, grouped in ``SimConfig``).

Defaults live here and nowhere else. Degrees appear only in these user-facing fields
(``*_deg``); the simulator converts to radians once.

Where the numbers come from
---------------------------
- Cameras: IMPEP carries two Allied Vision Guppy IEEE-1394 cameras (paper, section III). The
  Guppy F-033 has a 1/3-inch Sony ICX424 CCD with 7.4 um square pixels and 640 x 480 output;
  with a 4.5 mm lens the focal length is 4.5 mm / 7.4 um = 608 px (horizontal field of view
  55.5 deg). The paper does not state the baseline; 0.22 m matches photographs of the
  platform and the figure sketches of ``bvm.viz`` (so disparities over the map's 1.0-2.5 m
  range are 134-54 px at 640 x 480).
- Joints: the paper gives no joint specifications; the defaults are those of a typical
  commercial pan-tilt unit of the kind (pan +-160 deg, tilt +-45 deg, 120 deg/s, 360 deg/s^2).
- Inertial unit: the Xsens MTi used on IMPEP (paper, section III), "MTi and MTx User Manual and
  Technical Documentation" (Xsens, doc. MT0100P), specifications table, default ranges
  (+-300 deg/s, +-50 m/s^2): rate-gyro noise density 0.05 deg/s/sqrt(Hz), bias stability
  1 deg/s (1 sigma); accelerometer noise density 0.002 m/s^2/sqrt(Hz), bias stability
  0.02 m/s^2 (1 sigma); default output rate 100 Hz.
- Microphones: AKG C417 (paper, section III), equivalent self-noise about 27 dB(A) SPL.

>>> cfg = SimConfig()
>>> SimConfig.from_dict(cfg.to_dict()) == cfg
True
>>> round(cfg.camera.hfov_deg, 1)
55.5
>>> CameraConfig().with_resolution(320, 240).focal_px
304.054054
"""

from __future__ import annotations

import math
import typing
from dataclasses import asdict, dataclass, field, fields, is_dataclass, replace
from typing import Any

__all__ = [
    "HeadConfig",
    "CameraConfig",
    "EarConfig",
    "ImuConfig",
    "SimConfig",
    "HRTF_CHOICES",
    "GUPPY_PIXEL_PITCH_M",
    "DEFAULT_LENS_FOCAL_M",
]

#: Pixel pitch of the Guppy F-033's Sony ICX424 CCD, metres.
GUPPY_PIXEL_PITCH_M = 7.4e-6
#: Focal length of the assumed C-mount lens, metres.
DEFAULT_LENS_FOCAL_M = 4.5e-3
#: Head-related impulse responses the ears can use (see ``bvm.sim.ears``).
#: ``"fabian"`` (TU Berlin's head-and-torso simulator, horizontal plane) has no shipped binaural
#: model: it is the head a model calibrated on another head is tried on (``ExperimentConfig.audition_head``).
HRTF_CHOICES = ("qu_kemar_3m", "mit_kemar", "sphere", "fabian")
#: Longest reverberation time the simulated ears render, seconds (they keep 2 s of history).
MAX_RT60_S = 1.5
#: Distance of the simulated ears' level calibration (the ``level_db_spl`` reference), metres.
REF_DISTANCE_M = 1.0


def _check_positive(obj: Any, *names: str) -> None:
    for name in names:
        value = getattr(obj, name)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise TypeError(f"{type(obj).__name__}.{name} must be a number, got {value!r}")
        if not math.isfinite(value) or value <= 0:
            raise ValueError(f"{type(obj).__name__}.{name} must be a finite number > 0, got {value!r}")


def _check_nonneg(obj: Any, *names: str) -> None:
    for name in names:
        value = getattr(obj, name)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise TypeError(f"{type(obj).__name__}.{name} must be a number, got {value!r}")
        if not math.isfinite(value) or value < 0:
            raise ValueError(f"{type(obj).__name__}.{name} must be a finite number >= 0, got {value!r}")


def _check_range(obj: Any, name: str) -> None:
    value = getattr(obj, name)
    if len(value) != 2 or not all(math.isfinite(v) for v in value) or value[0] >= value[1]:
        raise ValueError(f"{type(obj).__name__}.{name} must be (min, max) with min < max, got {value!r}")


class _DictMixin:
    """``to_dict()`` / ``from_dict()`` for flat or nested frozen dataclasses of numbers, strings, tuples."""

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)  # type: ignore[call-overload]

    @classmethod
    def from_dict(cls, data: dict[str, Any]):  # noqa: ANN206 - returns cls
        if not isinstance(data, dict):
            raise TypeError(f"{cls.__name__}.from_dict needs a dict, got {type(data).__name__}")
        known = {f.name: f for f in fields(cls) if f.init}  # type: ignore[arg-type]
        unknown = sorted(set(data) - set(known))
        if unknown:
            raise ValueError(f"{cls.__name__}: unknown key(s) {unknown}; allowed: {sorted(known)}")
        hints = typing.get_type_hints(cls)
        kwargs: dict[str, Any] = {}
        for name, value in data.items():
            hint = hints[name]
            if isinstance(hint, type) and is_dataclass(hint) and isinstance(value, dict):
                value = hint.from_dict(value)  # type: ignore[attr-defined]
            elif typing.get_origin(hint) is tuple and isinstance(value, (list, tuple)):
                value = tuple(value)
            elif hint is float and isinstance(value, int) and not isinstance(value, bool):
                value = float(value)
            kwargs[name] = value
        return cls(**kwargs)


@dataclass(frozen=True)
class HeadConfig(_DictMixin):
    """Pan-tilt joints: limits (deg), maximum speeds (deg/s) and accelerations (deg/s^2).

    Each joint follows a time-optimal trapezoidal velocity profile toward its commanded
    angle (``bvm.sim.head``). ``initial_*_deg`` is the pose at t = 0.
    """

    pan_limits_deg: tuple[float, float] = (-160.0, 160.0)
    tilt_limits_deg: tuple[float, float] = (-45.0, 45.0)
    pan_max_speed_deg_s: float = 120.0
    tilt_max_speed_deg_s: float = 120.0
    pan_max_accel_deg_s2: float = 360.0
    tilt_max_accel_deg_s2: float = 360.0
    initial_pan_deg: float = 0.0
    initial_tilt_deg: float = 0.0

    def __post_init__(self) -> None:
        for name in ("pan_limits_deg", "tilt_limits_deg"):
            object.__setattr__(self, name, tuple(float(v) for v in getattr(self, name)))
            _check_range(self, name)
        _check_positive(self, "pan_max_speed_deg_s", "tilt_max_speed_deg_s",
                        "pan_max_accel_deg_s2", "tilt_max_accel_deg_s2")
        for name, lim in (("initial_pan_deg", self.pan_limits_deg), ("initial_tilt_deg", self.tilt_limits_deg)):
            value = getattr(self, name)
            if not (lim[0] <= value <= lim[1]):
                raise ValueError(f"HeadConfig.{name} = {value} is outside the joint limits {lim}")


@dataclass(frozen=True)
class CameraConfig(_DictMixin):
    """Rectified stereo pair fixed in the head frame {H}, centred on the cyclopean point.

    Parameters
    ----------
    width_px, height_px : int
        Image size (default 640 x 480, the Guppy F-033's).
    focal_px : float
        Focal length in pixels (same for both cameras and axes: rectified, square pixels).
    cx_px, cy_px : float or None
        Principal point in pixels; ``None`` means the image centre ``((W - 1) / 2, (H - 1) / 2)``.
    baseline_m : float
        Distance between the optical centres; left camera at ``x = -baseline/2`` in {H}.
    light_azimuth_deg, light_elevation_deg : float
        Direction the scene's light comes from (world frame), for Lambert shading.
    ambient : float
        Ambient share of the shading, in [0, 1].
    image_noise_std : float
        Standard deviation of additive Gaussian sensor noise in 8-bit grey levels.
    """

    width_px: int = 640
    height_px: int = 480
    focal_px: float = DEFAULT_LENS_FOCAL_M / GUPPY_PIXEL_PITCH_M
    cx_px: float | None = None
    cy_px: float | None = None
    baseline_m: float = 0.22
    light_azimuth_deg: float = 30.0
    light_elevation_deg: float = 60.0
    ambient: float = 0.35
    image_noise_std: float = 1.0

    def __post_init__(self) -> None:
        for name in ("width_px", "height_px"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 2:
                raise ValueError(f"CameraConfig.{name} must be an integer >= 2, got {value!r}")
        _check_positive(self, "focal_px", "baseline_m")
        _check_nonneg(self, "image_noise_std")
        if not 0.0 <= self.ambient <= 1.0:
            raise ValueError(f"CameraConfig.ambient must be in [0, 1], got {self.ambient}")

    @property
    def principal_point_px(self) -> tuple[float, float]:
        cx = (self.width_px - 1) / 2.0 if self.cx_px is None else float(self.cx_px)
        cy = (self.height_px - 1) / 2.0 if self.cy_px is None else float(self.cy_px)
        return cx, cy

    @property
    def hfov_deg(self) -> float:
        return math.degrees(2.0 * math.atan(self.width_px / (2.0 * self.focal_px)))

    @property
    def vfov_deg(self) -> float:
        return math.degrees(2.0 * math.atan(self.height_px / (2.0 * self.focal_px)))

    def with_resolution(self, width_px: int, height_px: int) -> CameraConfig:
        """The same optics at another resolution (focal length scaled with the width)."""
        scale = width_px / self.width_px
        return replace(self, width_px=width_px, height_px=height_px,
                       focal_px=round(self.focal_px * scale, 6), cx_px=None, cy_px=None)


@dataclass(frozen=True)
class EarConfig(_DictMixin):
    """Binaural rendering: which HRIRs, the sample rate and the microphones' self-noise.

    Signals are sound pressure in pascals at the ear canals. ``hrtf`` is one of
    ``HRTF_CHOICES``; ``sphere_radius_m`` applies to the sphere model only. ``rt60_s``: the
    reverberation time of the scene's room, seconds; 0 renders the direct path alone (an
    anechoic room), above 0 the room's reflections and diffuse tail too
    (:mod:`bvm.sim.reverberation`), at most :data:`MAX_RT60_S`.
    """

    hrtf: str = "qu_kemar_3m"
    fs_hz: int = 44100
    mic_noise_db_spl: float = 27.0
    sphere_radius_m: float = 0.0875
    rt60_s: float = 0.0

    def __post_init__(self) -> None:
        if self.hrtf not in HRTF_CHOICES:
            raise ValueError(f"EarConfig.hrtf must be one of {HRTF_CHOICES}, got {self.hrtf!r}")
        if isinstance(self.fs_hz, bool) or not isinstance(self.fs_hz, int) or self.fs_hz < 8000:
            raise ValueError(f"EarConfig.fs_hz must be an integer >= 8000 Hz, got {self.fs_hz!r}")
        _check_positive(self, "sphere_radius_m")
        _check_nonneg(self, "rt60_s")
        if self.rt60_s > MAX_RT60_S:
            raise ValueError(f"EarConfig.rt60_s must be at most {MAX_RT60_S} s, got {self.rt60_s}")


@dataclass(frozen=True)
class ImuConfig(_DictMixin):
    """Inertial unit fixed in the head (axes aligned with {H}), Xsens MTi figures by default.

    Noise densities are white-noise amplitude spectral densities; a sample at ``rate_hz``
    gets ``sigma = density * sqrt(rate_hz)`` (the Allan-variance convention: averaging
    over tau seconds leaves ``density / sqrt(tau)``). Turn-on biases are drawn once per
    run from normals with the stated ``*_bias_sigma``; a bias random walk of
    ``*_bias_walk`` per sqrt(s) drifts them slowly.
    """

    rate_hz: float = 100.0
    gyro_noise_density_deg_s_rthz: float = 0.05
    gyro_bias_sigma_deg_s: float = 1.0
    gyro_bias_walk_deg_s_rts: float = 0.001
    accel_noise_density_m_s2_rthz: float = 0.002
    accel_bias_sigma_m_s2: float = 0.02
    accel_bias_walk_m_s2_rts: float = 0.0002
    mount_offset_m: tuple[float, float, float] = (0.0, -0.08, 0.0)
    gravity_m_s2: float = 9.81

    def __post_init__(self) -> None:
        object.__setattr__(self, "mount_offset_m", tuple(float(v) for v in self.mount_offset_m))
        if len(self.mount_offset_m) != 3:
            raise ValueError(f"ImuConfig.mount_offset_m must be (x, y, z) metres, got {self.mount_offset_m}")
        _check_positive(self, "rate_hz", "gravity_m_s2")
        _check_nonneg(self, "gyro_noise_density_deg_s_rthz", "gyro_bias_sigma_deg_s",
                      "gyro_bias_walk_deg_s_rts", "accel_noise_density_m_s2_rthz",
                      "accel_bias_sigma_m_s2", "accel_bias_walk_m_s2_rts")

    def noiseless(self) -> ImuConfig:
        """The same unit with all noise and biases switched off (for tests and ground truth)."""
        return replace(self, gyro_noise_density_deg_s_rthz=0.0, gyro_bias_sigma_deg_s=0.0,
                       gyro_bias_walk_deg_s_rts=0.0, accel_noise_density_m_s2_rthz=0.0,
                       accel_bias_sigma_m_s2=0.0, accel_bias_walk_m_s2_rts=0.0)


@dataclass(frozen=True)
class SimConfig(_DictMixin):
    """All of the simulated head: joints, cameras, ears and inertial unit."""

    head: HeadConfig = field(default_factory=HeadConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    ears: EarConfig = field(default_factory=EarConfig)
    imu: ImuConfig = field(default_factory=ImuConfig)

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            expected = typing.get_type_hints(type(self))[f.name]
            if not isinstance(value, expected):
                raise TypeError(f"SimConfig.{f.name} must be a {expected.__name__}, got {type(value).__name__}")

