"""Dense stereo matching with a per-pixel probability of a correct disparity (OpenCV SGBM).

:class:`StereoMatcher` runs OpenCV's semi-global matching **once** (left image as reference) and
returns the disparity map with a confidence in [0, 1]: the probability that the disparity is
within 2 px of the truth, ``P(correct)``, from the local consistency of the map
(``c_smooth * c_support`` over a ``confidence_window_px`` window, :mod:`bvm.vision.confidence`)
through a monotone calibration table (``MatcherConfig.confidence_probability``) fitted on the
Middlebury scenes ArtL, tsukuba and venus (:func:`fit_confidence_calibration`; ``make bench``
shows its reliability curve on the held-out Motorcycle and both Teddys).

Pixels whose matching block is flat (RMS horizontal gradient below ``min_texture``, grey levels
per pixel: no information to match at all, where SGBM still reports disparities) are invalid.
The gate is set low (0.05): on the Middlebury scenes the nearly flat pixels SGBM reports are
right slightly *more* often than the rest (a gate at 0.2 removed 0.2 % of them and raised the
bad-pixel rate by 0.1-0.2 %; at 0.05 it removes 0.002 % on Motorcycle and none elsewhere).
SGBM's own uniqueness test
(``uniqueness_ratio``: the best matching cost must beat the second best by that percentage) and
speckle filter remove ambiguous pixels first; every invalid pixel gets disparity NaN and
confidence exactly 0.

Why one pass (measured by ``benchmarks/bench_vision.py``, issue 14): the previous matcher ran
SGBM a second time on the mirrored pair for a left-right consistency check. That doubled the
matching time, and at matched density its disparities were no better than one pass with a
higher uniqueness ratio. One pass ranked by local consistency is no worse than a plain pass at
every density a higher uniqueness ratio reaches, on the six shipped scenes (docs/design.md).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace

import cv2
import numpy as np
from numpy.typing import NDArray

from bvm._config_io import checked_kwargs
from bvm.vision.confidence import CORRECT_THRESHOLD_PX, ConfidenceCalibration, local_consistency

__all__ = ["MatcherConfig", "StereoMatcher", "MATCHER_MODES", "CONFIDENCE_KNOTS", "fit_confidence_calibration"]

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
#: Raw local-consistency scores at which the calibration table gives P(correct).
CONFIDENCE_KNOTS: tuple[float, ...] = tuple(round(0.1 * i, 1) for i in range(11))
#: P(correct) at CONFIDENCE_KNOTS, fitted on Middlebury ArtL, tsukuba, venus with the defaults
#: below (``fit_confidence_calibration``; tests/test_vision_middlebury.py refits and compares).
DEFAULT_CONFIDENCE_PROBABILITY: tuple[float, ...] = (0.639, 0.654, 0.732, 0.781, 0.781, 0.813, 0.893, 0.893, 0.932, 0.972,
                                                    0.995)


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
        SGBM uniqueness margin in percent (0 disables it). 20: chosen on the tuning scenes, where
        one pass at 10 ranked by confidence down to the density of a pass at 20 was worse
        than that pass (tsukuba 1.03x), and below it better (``make bench``).
    speckle_window_px, speckle_range_px : int
        Speckle filter: blobs smaller than the window (pixels) varying by more than the range are
        removed; window 0 disables it.
    pre_filter_cap : int
        SGBM prefilter clip (grey levels).
    mode : str
        One of ``MATCHER_MODES``: ``"sgbm"``, ``"sgbm_3way"``, ``"hh"``, ``"hh4"``.
    smoothness_scale_px : float
        Local disparity standard deviation (px) at which ``c_smooth`` is one half, > 0.
    confidence_window_px : int
        Odd side (px) of the window of ``c_smooth`` and ``c_support``.
    min_texture : float
        RMS horizontal gradient (grey levels per pixel) over the block below which a pixel is
        invalid, >= 0 (0 disables the gate).
    confidence_probability : tuple of float
        ``P(correct)`` at the raw scores ``CONFIDENCE_KNOTS`` (0, 0.1, ..., 1): the calibration
        table (non-decreasing, in (0, 1]); the default is the fit of :func:`fit_confidence_calibration`.
    """

    num_disparities: int = 64
    min_disparity_px: int = 0
    block_size: int = 5
    p1_factor: int = 8
    p2_factor: int = 32
    uniqueness_ratio: int = 20
    speckle_window_px: int = 100
    speckle_range_px: int = 2
    pre_filter_cap: int = 63
    mode: str = "sgbm_3way"
    smoothness_scale_px: float = 1.0
    confidence_window_px: int = 5
    min_texture: float = 0.05
    confidence_probability: tuple[float, ...] = DEFAULT_CONFIDENCE_PROBABILITY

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
        if not self.smoothness_scale_px > 0:
            raise ValueError(f"smoothness_scale_px must be > 0 pixels, got {self.smoothness_scale_px}")
        if not self.min_texture >= 0:
            raise ValueError(f"min_texture must be >= 0 grey levels per pixel, got {self.min_texture}")
        w = self.confidence_window_px
        if isinstance(w, bool) or not isinstance(w, int) or w < 1 or w % 2 == 0:
            raise ValueError(f"confidence_window_px must be an odd integer >= 1, got {w!r}")
        object.__setattr__(self, "confidence_probability", tuple(float(v) for v in self.confidence_probability))
        if len(self.confidence_probability) != len(CONFIDENCE_KNOTS):
            raise ValueError(f"confidence_probability must give {len(CONFIDENCE_KNOTS)} values (at raw scores "
                             f"{CONFIDENCE_KNOTS}), got {len(self.confidence_probability)}")
        self.calibration  # validates the table

    @property
    def calibration(self) -> ConfidenceCalibration:
        """The raw score -> ``P(correct)`` map."""
        return ConfidenceCalibration(knots=CONFIDENCE_KNOTS, probability=self.confidence_probability)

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
    """One pass of semi-global matching with a calibrated per-pixel ``P(correct)`` (module doc).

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
        self._calibration = config.calibration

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
        self, left: NDArray[np.uint8], right: NDArray[np.uint8], *, calibrated: bool = True
    ) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        """Disparity (px, float32, NaN = invalid) and confidence (float32 in [0, 1], 0 = invalid).

        ``left`` and ``right`` are a rectified pair, uint8, (H, W) or (H, W, 3), same size. The
        confidence is ``P(correct)`` (module doc), or the raw local-consistency score with
        ``calibrated=False`` (what :func:`fit_confidence_calibration` fits).
        """
        c = self.config
        _check_images(left, right, c.min_disparity_px + c.num_disparities)
        channels = 1 if left.ndim == 2 else left.shape[2]
        raw = self._sgbm(channels).compute(left, right)
        ok = raw > (c.min_disparity_px - 1) * _SGBM_FIXED_POINT
        if c.min_texture > 0:
            grey = left if left.ndim == 2 else cv2.cvtColor(left, cv2.COLOR_BGR2GRAY)
            gx = cv2.Sobel(grey, cv2.CV_32F, 1, 0, ksize=3) / np.float32(_SOBEL_GAIN)
            g2 = cv2.boxFilter(gx * gx, cv2.CV_32F, (c.block_size, c.block_size))
            ok &= g2 >= np.float32(c.min_texture**2)
        disparity = np.where(ok, raw.astype(np.float32) / np.float32(_SGBM_FIXED_POINT), np.nan).astype(np.float32)
        score = local_consistency(disparity, window_px=c.confidence_window_px,
                                  smoothness_scale_px=c.smoothness_scale_px)
        conf = self._calibration(score) if calibrated else score
        return disparity, np.clip(conf, 0.0, 1.0)


def fit_confidence_calibration(
    pairs: Sequence[tuple[NDArray[np.uint8], NDArray[np.uint8], NDArray[np.floating], NDArray[np.bool_], int]],
    *,
    config: MatcherConfig = MatcherConfig(),
) -> ConfidenceCalibration:
    """Fit the raw score -> ``P(correct)`` table on pairs with ground truth.

    ``pairs``: ``(left, right, gt_disparity_px (NaN = unknown), mask, num_disparities)`` with
    ``mask`` the pixels to score (e.g. non-occluded); each pair is matched with ``config`` and
    its own disparity range. A pixel is correct when ``|d - gt| <= 2 px``.
    """
    scores, correct = [], []
    for left, right, gt, mask, n_disp in pairs:
        matcher = StereoMatcher(config=replace(config, num_disparities=int(n_disp)))
        d, s = matcher.compute(left, right, calibrated=False)
        m = mask & np.isfinite(gt) & np.isfinite(d)
        scores.append(s[m])
        correct.append(np.abs(d[m] - gt[m]) <= CORRECT_THRESHOLD_PX)
    return ConfidenceCalibration.fit(np.concatenate(scores), np.concatenate(correct), knots=CONFIDENCE_KNOTS)
