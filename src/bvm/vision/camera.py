"""The rectified stereo pair: intrinsics, baseline and the disparity <-> depth relation.

A :class:`StereoCamera` describes a *rectified* horizontal pair (both image planes coplanar,
rows aligned, same focal length): the focal length ``focal_px`` and principal point
``(cx_px, cy_px)`` of the left camera in pixels, the image size, the baseline in metres and the
disparity offset ``doffs_px = cx_right - cx_left`` (zero for a pair rectified by OpenCV with
``CALIB_ZERO_DISPARITY``; Middlebury 2014 pairs have ``doffs`` in ``calib.txt``).

A matched disparity ``d`` (pixels, left column minus right column) corresponds to the
*effective* disparity ``D = d + doffs_px`` and the depth ``Z = f b / D`` (metres).

>>> cam = StereoCamera(focal_px=500.0, cx_px=319.5, cy_px=239.5, width_px=640, height_px=480,
...                    baseline_m=0.2)
>>> round(cam.depth_from_disparity(50.0), 6)
2.0
>>> cam.scaled(0.5).focal_px, cam.scaled(0.5).width_px
(250.0, 320)
"""

from __future__ import annotations

import math
import re
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bvm._config_io import checked_kwargs

__all__ = ["StereoCamera", "read_middlebury_calib"]

#: Relative tolerance when checking that two cameras of a pair share intrinsics (rectified).
_RECTIFIED_RTOL = 1e-6
#: Absolute tolerance (pixels) on the principal-point row of a rectified pair.
_RECTIFIED_ROW_TOL_PX = 1e-3
#: Millimetres per metre (Middlebury baselines are in mm).
_MM_PER_M = 1000.0


def _positive_finite(name: str, value: float) -> float:
    v = float(value)
    if not math.isfinite(v) or v <= 0:
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    return v


@dataclass(frozen=True)
class StereoCamera:
    """A rectified horizontal stereo pair (left camera = reference).

    Parameters
    ----------
    focal_px : float
        Focal length in pixels (same for both rectified cameras), > 0.
    cx_px, cy_px : float
        Principal point of the left camera in pixels (column, row; pixel centres at integers).
    width_px, height_px : int
        Image size in pixels.
    baseline_m : float
        Distance between the optical centres in metres, > 0 (right camera at +X).
    doffs_px : float
        Disparity offset ``cx_right - cx_left`` in pixels (Middlebury ``doffs``); default 0.
    """

    focal_px: float
    cx_px: float
    cy_px: float
    width_px: int
    height_px: int
    baseline_m: float
    doffs_px: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "focal_px", _positive_finite("focal_px", self.focal_px))
        object.__setattr__(self, "baseline_m", _positive_finite("baseline_m", self.baseline_m))
        for name in ("width_px", "height_px"):
            value = getattr(self, name)
            if isinstance(value, bool) or not float(value).is_integer() or value < 1:
                raise ValueError(f"{name} must be a positive integer number of pixels, got {value!r}")
            object.__setattr__(self, name, int(value))
        for name in ("cx_px", "cy_px", "doffs_px"):
            v = float(getattr(self, name))
            if not math.isfinite(v):
                raise ValueError(f"{name} must be finite, got {v}")
            object.__setattr__(self, name, v)

    # --------------------------------------------------------------- geometry
    @property
    def fov_deg(self) -> tuple[float, float]:
        """Horizontal and vertical field of view of the left camera, degrees."""
        fx = math.atan((self.cx_px + 0.5) / self.focal_px) + math.atan(
            (self.width_px - 0.5 - self.cx_px) / self.focal_px
        )
        fy = math.atan((self.cy_px + 0.5) / self.focal_px) + math.atan(
            (self.height_px - 0.5 - self.cy_px) / self.focal_px
        )
        return math.degrees(fx), math.degrees(fy)

    def depth_from_disparity(self, disparity_px: ArrayLike) -> NDArray[np.float64] | float:
        """Depth ``Z = f b / (d + doffs)`` in metres; NaN where ``d + doffs <= 0`` or d is NaN."""
        d = np.asarray(disparity_px, dtype=np.float64) + self.doffs_px
        with np.errstate(divide="ignore", invalid="ignore"):
            z = np.where(d > 0, self.focal_px * self.baseline_m / d, np.nan)
        return float(z) if z.ndim == 0 else z

    def disparity_from_depth(self, depth_m: ArrayLike) -> NDArray[np.float64] | float:
        """Matched disparity ``d = f b / Z - doffs`` in pixels for depths in metres."""
        z = np.asarray(depth_m, dtype=np.float64)
        with np.errstate(divide="ignore"):
            d = self.focal_px * self.baseline_m / z - self.doffs_px
        return float(d) if d.ndim == 0 else d

    def scaled(self, factor: float) -> "StereoCamera":
        """The same pair with images resized by ``factor`` (e.g. 0.25 for quarter resolution).

        Uses OpenCV's pixel-centre convention ``x' = (x + 0.5) s - 0.5``; focal length and
        ``doffs`` scale by ``s``; the size is rounded to whole pixels.
        """
        s = _positive_finite("factor", factor)
        return StereoCamera(
            focal_px=self.focal_px * s,
            cx_px=(self.cx_px + 0.5) * s - 0.5,
            cy_px=(self.cy_px + 0.5) * s - 0.5,
            width_px=max(1, round(self.width_px * s)),
            height_px=max(1, round(self.height_px * s)),
            baseline_m=self.baseline_m,
            doffs_px=self.doffs_px * s,
        )

    # ------------------------------------------------------------ constructors
    @classmethod
    def from_middlebury_calib(cls, path: str | Path) -> "StereoCamera":
        """Read a Middlebury 2014 ``calib.txt`` (``cam0``, ``cam1``, ``doffs``, ``baseline`` mm, size)."""
        c = read_middlebury_calib(path)
        k0, k1 = c["cam0"], c["cam1"]
        if not (
            np.isclose(k0[0, 0], k1[0, 0], rtol=_RECTIFIED_RTOL)
            and np.isclose(k0[1, 1], k1[1, 1], rtol=_RECTIFIED_RTOL)
            and np.isclose(k0[0, 0], k0[1, 1], rtol=_RECTIFIED_RTOL)
            and abs(k0[1, 2] - k1[1, 2]) <= _RECTIFIED_ROW_TOL_PX
        ):
            raise ValueError(
                f"{path}: cam0 and cam1 do not describe a rectified pair (focal lengths "
                f"{k0[0, 0]}/{k1[0, 0]}, principal rows {k0[1, 2]}/{k1[1, 2]} must agree)"
            )
        doffs = float(c.get("doffs", k1[0, 2] - k0[0, 2]))
        return cls(
            focal_px=float(k0[0, 0]), cx_px=float(k0[0, 2]), cy_px=float(k0[1, 2]),
            width_px=int(c["width"]), height_px=int(c["height"]),
            baseline_m=float(c["baseline"]) / _MM_PER_M, doffs_px=doffs,
        )

    @classmethod
    def from_opencv(
        cls, P1: ArrayLike, P2: ArrayLike, *, image_size: tuple[int, int]
    ) -> "StereoCamera":
        """From the rectified projection matrices of ``cv2.stereoRectify``.

        ``P1 = [[f, 0, cx1, 0], [0, f, cy, 0], [0, 0, 1, 0]]`` and ``P2`` the same with
        ``cx2`` and ``P2[0, 3] = Tx f`` (``Tx = -baseline``, in the calibration's length unit,
        which must be metres). ``image_size`` is ``(width, height)`` in pixels, as OpenCV
        takes it. A vertical or non-rectified pair raises ``ValueError``.
        """
        P1 = np.asarray(P1, dtype=np.float64)
        P2 = np.asarray(P2, dtype=np.float64)
        if P1.shape != (3, 4) or P2.shape != (3, 4):
            raise ValueError(f"P1 and P2 must be 3x4 projection matrices, got {P1.shape}, {P2.shape}")
        f = P1[0, 0]
        ok = (
            np.isclose(P1[1, 1], f, rtol=_RECTIFIED_RTOL)
            and np.isclose(P2[0, 0], f, rtol=_RECTIFIED_RTOL)
            and np.isclose(P2[1, 1], f, rtol=_RECTIFIED_RTOL)
            and abs(P1[1, 2] - P2[1, 2]) <= _RECTIFIED_ROW_TOL_PX
            and abs(P1[0, 3]) <= _RECTIFIED_RTOL * abs(f)
            and abs(P2[1, 3]) <= _RECTIFIED_RTOL * abs(P2[0, 3])
        )
        if not ok:
            raise ValueError(
                "P1/P2 are not the projections of a rectified horizontal pair (equal focal "
                "lengths, equal principal rows, a purely horizontal baseline); rectify with "
                "cv2.stereoRectify first (a vertical pair is not supported)"
            )
        baseline = -P2[0, 3] / f
        if baseline <= 0:
            raise ValueError(
                f"baseline from P2 is {baseline:g}: the right camera must be at +X of the left one "
                "(pass the left camera's P as P1)"
            )
        width, height = image_size
        return cls(
            focal_px=float(f), cx_px=float(P1[0, 2]), cy_px=float(P1[1, 2]),
            width_px=int(width), height_px=int(height), baseline_m=float(baseline),
            doffs_px=float(P2[0, 2] - P1[0, 2]),
        )

    @classmethod
    def from_calibration_file(cls, path: str | Path) -> "StereoCamera":
        """The rectified pair saved by ``bvm calibrate-stereo`` (:func:`bvm.vision.load_stereo_calibration`)."""
        from bvm.vision.calibration import load_stereo_calibration

        return load_stereo_calibration(path).camera

    def to_dict(self) -> dict[str, float | int]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, float | int]) -> "StereoCamera":
        """Inverse of :meth:`to_dict`; unknown, missing or mistyped keys are named (``bvm._config_io``)."""
        return cls(**checked_kwargs(cls, d))


_NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"


def read_middlebury_calib(path: str | Path) -> dict[str, object]:
    """Parse a Middlebury ``calib.txt`` (irregular white space) into a dict.

    ``cam0``/``cam1`` become 3x3 float arrays; every other ``key=value`` a float.
    """
    text = Path(path).read_text()
    out: dict[str, object] = {}
    for m in re.finditer(r"(\w+)\s*=\s*(\[[^\]]*\]|\S+)", text):
        key, value = m.group(1), m.group(2)
        if value.startswith("["):
            nums = [float(x) for x in re.findall(_NUMBER, value)]
            if len(nums) != 9:
                raise ValueError(f"{path}: {key} must hold a 3x3 matrix, got {len(nums)} numbers")
            out[key] = np.array(nums).reshape(3, 3)
        else:
            out[key] = float(value)
    for key in ("cam0", "cam1", "baseline", "width", "height"):
        if key not in out:
            raise ValueError(f"{path}: missing '{key}' in Middlebury calib file")
    return out
