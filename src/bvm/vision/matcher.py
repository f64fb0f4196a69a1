"""Dense stereo matching with a per-pixel confidence (OpenCV semi-global matching).

:class:`StereoMatcher` runs OpenCV's SGBM twice, left-to-right and right-to-left (the latter on
the mirrored pair), and returns the left disparity map with a confidence ``lambda`` in [0, 1]:

``lambda = c_LR * c_smooth * c_support``, where, over a ``confidence_window_px`` square window:

- ``c_LR = 1 - |d_L(x) - d_R(x - d_L(x))| / lr_max_diff_px`` is the left-right consistency: 1
  when both matchings agree, falling linearly to 0 at ``lr_max_diff_px``; pixels that disagree
  by more are invalid (occlusions, mismatches).
- ``c_smooth = 1 / (1 + var_w(d) / smoothness_scale_px^2)``, with ``var_w(d)`` the variance of
  the valid disparities in the window: low near depth discontinuities (where SGBM's errors
  concentrate: edge fattening) and on noisy, ambiguous matches.
- ``c_support`` = the share of valid pixels in the window: isolated survivors of the checks
  are unreliable.

Pixels whose matching block is flat (RMS horizontal gradient below ``min_texture``, grey
levels per pixel: no information to match at all) are invalid. SGBM's own uniqueness test (``uniqueness_ratio``: the best matching cost must beat the second
best by that percentage) and speckle filter remove ambiguous pixels first; every invalid pixel
gets disparity NaN and confidence exactly 0. (A texture term, the local intensity gradient, was
tried and rejected: on the Middlebury pairs it *anti*-correlates with errors, since SGBM fills
textureless areas well and errs at depth edges, which are strongly textured.)
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from bvm._config_io import checked_kwargs

__all__ = ["MatcherConfig", "StereoMatcher", "MATCHER_MODES"]

#: SGBM variants of OpenCV (name -> cv2 constant).
MATCHER_MODES: dict[str, int] = {
    "sgbm": cv2.STEREO_SGBM_MODE_SGBM,
    "sgbm_3way": cv2.STEREO_SGBM_MODE_SGBM_3WAY,
    "hh": cv2.STEREO_SGBM_MODE_HH,
    "hh4": cv2.STEREO_SGBM_MODE_HH4,
}
#: OpenCV returns disparities in fixed point with 4 fractional bits.
_SGBM_FIXED_POINT = 16.0
#: The 3x3 Sobel x-derivative of a unit ramp (1 grey level per pixel) is 8.
_SOBEL_GAIN = 8.0


@dataclass(frozen=True)
class MatcherConfig:
    """Options of :class:`StereoMatcher` (OpenCV SGBM plus the confidence measure).

    num_disparities : int
        Disparity search range in pixels, a positive multiple of 16.
    min_disparity_px : int
        Smallest disparity searched.
    block_size : int
        Odd matching block side, 1..11 pixels.
    p1_factor, p2_factor : int
        SGBM smoothness penalties ``P = factor * channels * block_size^2``; ``p2 > p1``.
    uniqueness_ratio : int
        SGBM uniqueness margin in percent (0 disables it).
    speckle_window_px, speckle_range_px : int
        Speckle filter: blobs smaller than the window (pixels) varying by more than the range are
        removed; window 0 disables it.
    pre_filter_cap : int
        SGBM prefilter clip (grey levels).
    mode : str
        One of ``MATCHER_MODES``: ``"sgbm"``, ``"sgbm_3way"``, ``"hh"``, ``"hh4"``.
    lr_max_diff_px : float
        Left-right consistency threshold in pixels, > 0.
    smoothness_scale_px : float
        Local disparity standard deviation (px) at which ``c_smooth`` is one half, > 0.
    confidence_window_px : int
        Odd side (px) of the window of ``c_smooth`` and ``c_support``.
    min_texture : float
        RMS horizontal gradient (grey levels per pixel) over the block below which a pixel is
        invalid, >= 0 (0 disables the gate).
    """

    num_disparities: int = 64
    min_disparity_px: int = 0
    block_size: int = 5
    p1_factor: int = 8
    p2_factor: int = 32
    uniqueness_ratio: int = 10
    speckle_window_px: int = 100
    speckle_range_px: int = 2
    pre_filter_cap: int = 63
    mode: str = "sgbm_3way"
    lr_max_diff_px: float = 1.5
    smoothness_scale_px: float = 1.0
    confidence_window_px: int = 5
    min_texture: float = 0.2

    def __post_init__(self) -> None:
        if self.num_disparities < 16 or self.num_disparities % 16:
            raise ValueError(f"num_disparities must be a positive multiple of 16, got {self.num_disparities}")
        if not (1 <= self.block_size <= 11 and self.block_size % 2 == 1):
            raise ValueError(f"block_size must be odd and in 1..11, got {self.block_size}")
        if not 0 < self.p1_factor < self.p2_factor:
            raise ValueError(f"need 0 < p1_factor < p2_factor, got {self.p1_factor}, {self.p2_factor}")
        if self.mode not in MATCHER_MODES:
            raise ValueError(f"mode must be one of {sorted(MATCHER_MODES)}, got {self.mode!r}")
        if not 0 <= self.uniqueness_ratio <= 100:
            raise ValueError(f"uniqueness_ratio must be a percentage 0..100, got {self.uniqueness_ratio}")
        if self.speckle_window_px < 0 or self.speckle_range_px < 0:
            raise ValueError("speckle_window_px and speckle_range_px must be >= 0")
        if not 1 <= self.pre_filter_cap <= 63:
            raise ValueError(f"pre_filter_cap must be in 1..63, got {self.pre_filter_cap}")
        if not self.lr_max_diff_px > 0:
            raise ValueError(f"lr_max_diff_px must be > 0 pixels, got {self.lr_max_diff_px}")
        if not self.smoothness_scale_px > 0:
            raise ValueError(f"smoothness_scale_px must be > 0 pixels, got {self.smoothness_scale_px}")
        if not self.min_texture >= 0:
            raise ValueError(f"min_texture must be >= 0 grey levels per pixel, got {self.min_texture}")
        w = self.confidence_window_px
        if isinstance(w, bool) or not isinstance(w, int) or w < 1 or w % 2 == 0:
            raise ValueError(f"confidence_window_px must be an odd integer >= 1, got {w!r}")

    def to_dict(self) -> dict[str, object]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, object]) -> "MatcherConfig":
        """Inverse of :meth:`to_dict`; unknown keys and wrong types are named (``bvm._config_io``)."""
        return cls(**checked_kwargs(cls, d))


def _check_images(left: NDArray, right: NDArray, min_width: int) -> None:
    for name, img in (("left", left), ("right", right)):
        if not isinstance(img, np.ndarray):
            raise TypeError(f"{name} image must be a numpy array, got {type(img).__name__}")
        if img.ndim not in (2, 3) or (img.ndim == 3 and img.shape[2] not in (1, 3)):
            raise ValueError(f"{name} image must be (H, W) grey or (H, W, 3) colour, got {img.shape}")
        if img.dtype != np.uint8:
            raise TypeError(f"{name} image must be uint8, got {img.dtype}; convert with cv2.convertScaleAbs")
        if img.size == 0:
            raise ValueError(f"{name} image is empty")
    if left.shape != right.shape:
        raise ValueError(
            f"left and right images differ in size ({left.shape} vs {right.shape}); a rectified "
            "pair must have the same size"
        )
    if left.shape[1] <= min_width:
        raise ValueError(
            f"images are {left.shape[1]} px wide, narrower than the disparity search "
            f"(min_disparity + num_disparities = {min_width}); reduce num_disparities"
        )


class StereoMatcher:
    """Semi-global matching with a left-right consistency and local smoothness confidence.

    >>> rng = np.random.default_rng(0)
    >>> right = (rng.random((40, 96)) * 255).astype(np.uint8)
    >>> left = np.roll(right, 7, axis=1)  # every pixel 7 px to the right in the left image
    >>> disp, conf = StereoMatcher(config=MatcherConfig(num_disparities=16)).compute(left, right)
    >>> round(float(np.nanmedian(disp)), 2), bool(conf.max() <= 1.0)
    (7.0, True)
    """

    def __init__(self, *, config: MatcherConfig = MatcherConfig()) -> None:
        if not isinstance(config, MatcherConfig):
            raise TypeError(f"config must be a MatcherConfig, got {type(config).__name__}")
        self.config = config

    def _sgbm(self, channels: int) -> cv2.StereoSGBM:
        c = self.config
        area = channels * c.block_size**2
        return cv2.StereoSGBM_create(
            minDisparity=c.min_disparity_px, numDisparities=c.num_disparities,
            blockSize=c.block_size, P1=c.p1_factor * area, P2=c.p2_factor * area,
            disp12MaxDiff=-1, preFilterCap=c.pre_filter_cap, uniquenessRatio=c.uniqueness_ratio,
            speckleWindowSize=c.speckle_window_px, speckleRange=c.speckle_range_px,
            mode=MATCHER_MODES[c.mode],
        )

    def compute(
        self, left: NDArray[np.uint8], right: NDArray[np.uint8]
    ) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        """Disparity (px, float32, NaN = invalid) and confidence (float32 in [0, 1], 0 = invalid).

        ``left`` and ``right`` are a rectified pair, uint8, (H, W) or (H, W, 3), same size.
        """
        c = self.config
        _check_images(left, right, c.min_disparity_px + c.num_disparities)
        channels = 1 if left.ndim == 2 else left.shape[2]
        sgbm = self._sgbm(channels)
        invalid_raw = (c.min_disparity_px - 1) * _SGBM_FIXED_POINT
        d_left = sgbm.compute(left, right).astype(np.float32)
        # Right-image disparities: match the mirrored pair (right becomes the reference).
        d_right = np.fliplr(
            sgbm.compute(np.ascontiguousarray(np.fliplr(right)), np.ascontiguousarray(np.fliplr(left)))
        ).astype(np.float32)
        valid_l = d_left > invalid_raw
        valid_r = d_right > invalid_raw
        dl = d_left / _SGBM_FIXED_POINT
        dr = np.where(valid_r, d_right / _SGBM_FIXED_POINT, np.nan)

        h, w = dl.shape
        xr = np.rint(np.arange(w, dtype=np.float32)[None, :] - np.where(valid_l, dl, 0.0)).astype(np.int64)
        inside = valid_l & (xr >= 0) & (xr < w)
        rows = np.broadcast_to(np.arange(h)[:, None], (h, w))
        d_back = np.full((h, w), np.nan, dtype=np.float32)
        d_back[inside] = dr[rows[inside], xr[inside]]
        with np.errstate(invalid="ignore"):
            lr_diff = np.abs(dl - d_back)
            c_lr = 1.0 - lr_diff / np.float32(c.lr_max_diff_px)
        ok = inside & np.isfinite(c_lr) & (c_lr > 0)
        if c.min_texture > 0:
            grey = left if left.ndim == 2 else cv2.cvtColor(left, cv2.COLOR_BGR2GRAY)
            gx = cv2.Sobel(grey, cv2.CV_32F, 1, 0, ksize=3) / np.float32(_SOBEL_GAIN)
            g2 = cv2.boxFilter(gx * gx, cv2.CV_32F, (c.block_size, c.block_size))
            ok &= g2 >= np.float32(c.min_texture**2)

        # Local statistics of the surviving disparities over the window.
        win = (c.confidence_window_px, c.confidence_window_px)
        okf = ok.astype(np.float32)
        dz = np.where(ok, dl, 0.0).astype(np.float32)
        n = cv2.boxFilter(okf, cv2.CV_32F, win, normalize=False, borderType=cv2.BORDER_CONSTANT)
        s1 = cv2.boxFilter(dz, cv2.CV_32F, win, normalize=False, borderType=cv2.BORDER_CONSTANT)
        s2 = cv2.boxFilter(dz * dz, cv2.CV_32F, win, normalize=False, borderType=cv2.BORDER_CONSTANT)
        n_safe = np.maximum(n, 1.0)
        mean = s1 / n_safe
        var = np.maximum(s2 / n_safe - mean * mean, 0.0)
        c_smooth = 1.0 / (1.0 + var / np.float32(c.smoothness_scale_px**2))
        c_support = n / np.float32(win[0] * win[1])

        conf = np.where(ok, c_lr * c_smooth * c_support, 0.0).astype(np.float32)
        ok &= conf > 0
        disparity = np.where(ok, dl, np.nan).astype(np.float32)
        conf[~ok] = 0.0
        return disparity, np.clip(conf, 0.0, 1.0)
