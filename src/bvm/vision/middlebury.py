"""Readers and the standard error measure for the shipped Middlebury stereo pairs.

``data/stereo/middlebury2014q/{ArtL,Teddy,Motorcycle}`` (quarter resolution, metric calibration)
and ``data/stereo/middlebury2003/{tsukuba,venus,teddy}`` (no calibration); see ``data/SOURCES.md``.
Ground-truth disparities are returned as float32 pixels with NaN where unknown.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from bvm.datasets import data_path
from bvm.vision.camera import StereoCamera, read_middlebury_calib

__all__ = [
    "StereoScene",
    "read_pfm",
    "load_middlebury2014",
    "load_middlebury2003",
    "occlusion_mask_from_gt",
    "bad_pixel_rate",
    "bad_pixel_rate_at_density",
    "MIDDLEBURY2014_SCENES",
    "MIDDLEBURY2003_SCENES",
]

MIDDLEBURY2014_SCENES: tuple[str, ...] = ("ArtL", "Motorcycle", "Teddy")
#: 2003 scenes: (left image, right image, ground truth, ground-truth scale: stored value / px).
_M2003 = {
    "tsukuba": ("im3.png", "im4.png", "disp3.pgm", 16.0),
    "venus": ("im2.png", "im6.png", "disp2.pgm", 8.0),
    "teddy": ("im2.png", "im6.png", "disp2.png", 4.0),
}
MIDDLEBURY2003_SCENES: tuple[str, ...] = tuple(_M2003)
#: Middlebury 2014 ``mask0nocc.png`` value of non-occluded pixels.
_NONOCC_VALUE = 255
#: Disparity error (px) above which a pixel counts as bad (Middlebury's "bad 2.0").
BAD_THRESHOLD_PX = 2.0


@dataclass(frozen=True)
class StereoScene:
    """A rectified pair with ground truth. ``camera`` is None when there is no metric calibration."""

    name: str
    left: NDArray[np.uint8]
    right: NDArray[np.uint8]
    gt_disparity_px: NDArray[np.float32]
    nonoccluded: NDArray[np.bool_]
    camera: StereoCamera | None
    max_disparity_px: float


def read_pfm(path: str | Path) -> NDArray[np.float32]:
    """Read a greyscale PFM (``Pf``) image: rows flipped to top-to-bottom, ``inf`` -> NaN."""
    raw = Path(path).read_bytes()
    parts = raw.split(b"\n", 3)
    if len(parts) < 4 or parts[0].strip() != b"Pf":
        raise ValueError(f"{path}: not a greyscale PFM file (header must start with 'Pf')")
    width, height = (int(v) for v in parts[1].split())
    scale = float(parts[2])
    dtype = "<f4" if scale < 0 else ">f4"
    data = np.frombuffer(parts[3], dtype=dtype, count=width * height)
    img = np.flipud(data.reshape(height, width)).astype(np.float32)
    img[~np.isfinite(img)] = np.nan
    return img


def _imread(path: Path, flags: int = cv2.IMREAD_COLOR) -> NDArray[np.uint8]:
    img = cv2.imread(str(path), flags)
    if img is None:
        raise FileNotFoundError(f"could not read image {path}")
    return img


def load_middlebury2014(scene: str) -> StereoScene:
    """One quarter-resolution Middlebury 2014 scene (``ArtL``, ``Motorcycle``, ``Teddy``)."""
    if scene not in MIDDLEBURY2014_SCENES:
        raise ValueError(f"scene must be one of {MIDDLEBURY2014_SCENES}, got {scene!r}")
    folder = data_path("stereo", "middlebury2014q", scene)
    camera = StereoCamera.from_middlebury_calib(folder / "calib.txt")
    calib_ndisp = float(read_middlebury_calib(folder / "calib.txt")["ndisp"])  # type: ignore[arg-type]
    gt = read_pfm(folder / "disp0GT.pfm")
    mask = _imread(folder / "mask0nocc.png", cv2.IMREAD_GRAYSCALE)
    return StereoScene(
        name=scene, left=_imread(folder / "im0.png"), right=_imread(folder / "im1.png"),
        gt_disparity_px=gt, nonoccluded=(mask == _NONOCC_VALUE) & np.isfinite(gt),
        camera=camera, max_disparity_px=calib_ndisp,
    )


def load_middlebury2003(scene: str) -> StereoScene:
    """One Middlebury 2003 pair (``tsukuba``, ``venus``, ``teddy``); occlusions derived from GT."""
    if scene not in _M2003:
        raise ValueError(f"scene must be one of {MIDDLEBURY2003_SCENES}, got {scene!r}")
    left_name, right_name, gt_name, gt_scale = _M2003[scene]
    folder = data_path("stereo", "middlebury2003", scene)
    raw = _imread(folder / gt_name, cv2.IMREAD_GRAYSCALE).astype(np.float32)
    gt = np.where(raw > 0, raw / gt_scale, np.nan).astype(np.float32)
    return StereoScene(
        name=scene, left=_imread(folder / left_name), right=_imread(folder / right_name),
        gt_disparity_px=gt, nonoccluded=occlusion_mask_from_gt(gt), camera=None,
        max_disparity_px=float(np.nanmax(gt)),
    )


def occlusion_mask_from_gt(gt_disparity_px: NDArray[np.floating]) -> NDArray[np.bool_]:
    """Non-occluded left pixels, from a dense left ground-truth disparity (z-buffer test).

    Each left pixel ``(x, y)`` lands at column ``round(x - d)`` of the right image; it is
    occluded when another left pixel of the same row lands there with a disparity larger by
    more than one pixel (a nearer surface hides it). Pixels landing outside the right image and
    pixels with unknown (NaN) ground truth are excluded too.
    """
    gt = np.asarray(gt_disparity_px, dtype=np.float64)
    h, w = gt.shape
    valid = np.isfinite(gt)
    d = np.where(valid, gt, -np.inf)
    xr = np.rint(np.arange(w)[None, :] - np.where(valid, gt, 0.0)).astype(np.int64)
    inside = valid & (xr >= 0) & (xr < w)
    zbuf = np.full((h, w), -np.inf)
    rows = np.broadcast_to(np.arange(h)[:, None], (h, w))
    np.maximum.at(zbuf, (rows[inside], xr[inside]), d[inside])
    visible = np.zeros((h, w), dtype=bool)
    visible[inside] = d[inside] >= zbuf[rows[inside], xr[inside]] - 1.0
    return visible


def bad_pixel_rate(
    disparity_px: NDArray[np.floating],
    gt_disparity_px: NDArray[np.floating],
    mask: NDArray[np.bool_],
    *,
    threshold_px: float = BAD_THRESHOLD_PX,
) -> dict[str, float]:
    """Middlebury's bad-pixel measure on the pixels of ``mask`` (e.g. non-occluded).

    Returns ``bad_valid`` (share of masked pixels *with an estimate* whose error exceeds
    ``threshold_px``), ``density`` (share of masked pixels with an estimate) and ``bad_all``
    (holes counted as bad, Middlebury's stricter figure), all in [0, 1].
    """
    d = np.asarray(disparity_px, dtype=np.float64)
    gt = np.asarray(gt_disparity_px, dtype=np.float64)
    if d.shape != gt.shape or mask.shape != gt.shape:
        raise ValueError(f"shapes differ: disparity {d.shape}, gt {gt.shape}, mask {mask.shape}")
    m = mask & np.isfinite(gt)
    n = int(m.sum())
    if n == 0:
        raise ValueError("the mask selects no pixel with ground truth")
    est = m & np.isfinite(d)
    bad = est & (np.abs(d - gt) > threshold_px)
    n_est = int(est.sum())
    return {
        "bad_valid": float(bad.sum() / n_est) if n_est else float("nan"),
        "density": n_est / n,
        "bad_all": float((bad.sum() + (n - n_est)) / n),
    }


def bad_pixel_rate_at_density(
    disparity_px: NDArray[np.floating],
    confidence: NDArray[np.floating],
    gt_disparity_px: NDArray[np.floating],
    mask: NDArray[np.bool_],
    *,
    density: float,
    threshold_px: float = BAD_THRESHOLD_PX,
) -> float:
    """``bad_valid`` of the most confident pixels that make up ``density`` of the masked pixels.

    The matched-density comparison of two matchers: keep, in order of decreasing confidence
    (ties in image order), as many pixels as a share ``density`` of the pixels with ground
    truth in ``mask``. ``density`` must not exceed the map's own density.
    """
    d = np.asarray(disparity_px, dtype=np.float64)
    gt = np.asarray(gt_disparity_px, dtype=np.float64)
    m = mask & np.isfinite(gt)
    n = int(m.sum())
    est = m & np.isfinite(d)
    k = int(round(density * n))
    if not 0 < k <= int(est.sum()):
        raise ValueError(f"density {density:.3f} is outside (0, {est.sum() / max(n, 1):.3f}] (the map's own density)")
    c = np.asarray(confidence, dtype=np.float64)[est]
    err = np.abs(d[est] - gt[est]) > threshold_px
    order = np.argsort(-c, kind="stable")[:k]
    return float(err[order].mean())
