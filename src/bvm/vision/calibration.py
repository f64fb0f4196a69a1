"""Chessboard stereo calibration (the role of Bouguet's toolbox in the paper, section III-C).

:func:`calibrate_stereo` finds the inner corners of a chessboard in each image pair
(``cv2.findChessboardCorners``), refines them with ``cv2.cornerSubPix`` in a window scaled to
the board's square size *in pixels* in that image (:mod:`bvm.vision.chessboard`),
calibrates each camera (``cv2.calibrateCamera``), then the pair (``cv2.stereoCalibrateExtended``)
and rectifies it (``cv2.stereoRectify`` with ``CALIB_ZERO_DISPARITY``).

Outliers. After the fit every corner's reprojection residual (pixels, both cameras) is compared
with ``outlier_sigmas`` robust standard deviations (see below). Each outlying corner is refined
again, starting from where the fitted model projects it; a view where that still leaves an
outlier is dropped and the pair calibrated again (at most ``max_rounds`` rounds). Every outlier
and what was done with it is returned (:class:`CornerOutlier`), by image and by corner.

``sigma_min`` (eq. 10) from calibration, "taken as being equal to the maximum error exhibited
by the stereovision system" (section III-C). The *sample* maximum is no estimate of that: it
grows with the number of corners and is set by the single worst detection (one failed corner
of 2,700 made it 5.5 px and ``sigma_min`` 1 m). The statistic used instead is a robust bound:

- corner errors are modelled as isotropic Gaussian with per-axis deviation ``s``, so the error
  norm ``r`` is Rayleigh distributed and ``median(r) = s sqrt(2 ln 2)``: ``s`` is estimated from
  the *median* residual norm (:func:`robust_sigma_px`), which a few failed corners cannot move;
- the error bound is the Rayleigh quantile ``e = s sqrt(-2 ln(1 - p))`` that a share
  ``p = bound_coverage`` (default 0.997, the "3 sigma" share) of corners stay within
  (:func:`error_bound_px`; ``e = 3.41 s = 2.41 x RMS`` for Gaussian errors). It bounds the
  paper's maximum error in the sense that matters for eq. (10): all but 0.3 % of the system's
  corner errors are smaller, whatever the number of corners.

A corner error of ``e`` pixels in each image gives a disparity error of up to
``delta_d = sqrt(2) e`` (independent errors in the two images add in quadrature), and since
``Z = f b / d`` the depth error is ``|dZ/dd| delta_d = Z^2 delta_d / (f b)``. It grows with
depth, so its maximum over a grid is at the grid's reach::

    sigma_min = rho_max^2 * sqrt(2) * e / (f * b)      (metres; f in px, b in m)

:func:`sigma_min_from_reprojection` computes it (on the optical axis, where rho = Z).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from bvm._config_io import read_format_json
from bvm.vision.camera import StereoCamera
from bvm.vision.chessboard import (
    MAX_HALF_WINDOW_PX,
    MIN_HALF_WINDOW_PX,
    WINDOW_SHARE_OF_SQUARE,
    BoardCorners,
    chessboard_object_points,
    detect_board_corners,
    grey_image,
    refine_again,
)

__all__ = [
    "CalibrationConfig",
    "CornerOutlier",
    "StereoCalibration",
    "calibrate_stereo",
    "calibrate_stereo_from_corners",
    "error_bound_px",
    "load_stereo_calibration",
    "robust_sigma_px",
    "sigma_min_from_reprojection",
]

_STEREO_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 200, 1e-9)
#: Fewest pairs with the board found in both images for a calibration.
MIN_PAIRS = 3
#: Disparity error per unit image-point error: independent errors in two images (sqrt 2).
_DISPARITY_ERROR_GAIN = math.sqrt(2.0)
#: median(r) / s of a Rayleigh-distributed error norm r (isotropic 2-D Gaussian, per-axis s).
_RAYLEIGH_MEDIAN = math.sqrt(2.0 * math.log(2.0))
#: Format tag of the JSON that ``bvm calibrate-stereo`` writes (:func:`load_stereo_calibration`).
CALIBRATION_FORMAT = "bvm-stereo-calibration/2"
SIDES = ("left", "right")


@dataclass(frozen=True)
class CalibrationConfig:
    """Options of :func:`calibrate_stereo` (saved with every calibration).

    window_share_of_square : float
        ``cornerSubPix`` half window as a share of the board's square side in pixels, in
        (0, 0.5): the window then holds the corner's four edges but no neighbouring corner.
    min_half_window_px, max_half_window_px : int
        Bounds of that half window in pixels (>= 2).
    outlier_sigmas : float
        A corner whose residual exceeds ``outlier_sigmas`` robust per-axis deviations
        (:func:`robust_sigma_px`) is an outlier, > 0 (5: a clean Gaussian set of 3,000 corners
        has a 1 % chance of one false alarm).
    min_outlier_px : float
        ... and exceeds this many pixels (a floor for near-perfect synthetic sets), >= 0.
    max_rounds : int
        Outlier rounds (refine again / drop views, recalibrate), >= 0.
    bound_coverage : float
        Share ``p`` of corner errors the ``sigma_min`` error bound covers, in (0.5, 1).
    fix_aspect_ratio, zero_tangential : bool
        Fix ``fx/fy`` and set tangential distortion to zero (usual for good lenses).
    """

    window_share_of_square: float = WINDOW_SHARE_OF_SQUARE
    min_half_window_px: int = MIN_HALF_WINDOW_PX
    max_half_window_px: int = MAX_HALF_WINDOW_PX
    outlier_sigmas: float = 5.0
    min_outlier_px: float = 0.5
    max_rounds: int = 3
    bound_coverage: float = 0.997
    fix_aspect_ratio: bool = True
    zero_tangential: bool = True

    def __post_init__(self) -> None:
        if not 0.0 < self.window_share_of_square < 0.5:
            raise ValueError(f"window_share_of_square must lie in (0, 0.5), got {self.window_share_of_square}")
        if not 2 <= self.min_half_window_px <= self.max_half_window_px:
            raise ValueError("need 2 <= min_half_window_px <= max_half_window_px, got "
                             f"{self.min_half_window_px}, {self.max_half_window_px}")
        if not self.outlier_sigmas > 0 or not self.min_outlier_px >= 0:
            raise ValueError("outlier_sigmas must be > 0 and min_outlier_px >= 0 pixels")
        if isinstance(self.max_rounds, bool) or not isinstance(self.max_rounds, int) or self.max_rounds < 0:
            raise ValueError(f"max_rounds must be an integer >= 0, got {self.max_rounds!r}")
        if not 0.5 < self.bound_coverage < 1.0:
            raise ValueError(f"bound_coverage must lie in (0.5, 1), got {self.bound_coverage}")

    def to_dict(self) -> dict[str, object]:
        return asdict(self)


@dataclass(frozen=True)
class CornerOutlier:
    """One outlying corner: image, board position, residual and what was done with it.

    ``action`` is ``"refined again"`` (its new residual is below the threshold) or
    ``"view dropped"`` (the pair was left out of the calibration).
    """

    pair: int
    side: str  # "left" or "right"
    image: str
    corner: int  # index in OpenCV's row-major order
    board_row: int
    board_col: int
    residual_px: float
    threshold_px: float
    action: str

    def message(self) -> str:
        return (f"{self.image}: corner {self.corner} (board row {self.board_row}, col {self.board_col}) "
                f"is {self.residual_px:.2f} px from the fitted model (threshold {self.threshold_px:.2f} px): "
                f"{self.action}")


def robust_sigma_px(residuals_px: NDArray[np.floating]) -> float:
    """Per-axis corner error ``s`` from the median residual norm: ``median(r) / sqrt(2 ln 2)``.

    >>> r = np.hypot(*np.random.default_rng(0).normal(0.0, 0.2, (2, 20000)))
    >>> round(robust_sigma_px(r), 2)
    0.2
    """
    r = np.asarray(residuals_px, dtype=np.float64)
    if r.size == 0 or not np.all(np.isfinite(r)):
        raise ValueError("residuals_px must be a non-empty array of finite pixel errors")
    return float(np.median(r)) / _RAYLEIGH_MEDIAN


def error_bound_px(residuals_px: NDArray[np.floating], *, coverage: float) -> float:
    """Rayleigh bound ``s sqrt(-2 ln(1 - coverage))`` on the corner error norm (module doc).

    >>> r = np.hypot(*np.random.default_rng(0).normal(0.0, 0.2, (2, 20000)))
    >>> round(error_bound_px(r, coverage=0.997), 2), round(float(np.quantile(r, 0.997)), 2)
    (0.68, 0.68)
    """
    if not 0.0 < coverage < 1.0:
        raise ValueError(f"coverage must lie in (0, 1), got {coverage}")
    return robust_sigma_px(residuals_px) * math.sqrt(-2.0 * math.log(1.0 - coverage))


def sigma_min_from_reprojection(
    camera: StereoCamera, reprojection_error_px: float, *, rho_m: float
) -> float:
    """``sigma_min`` in metres: ``rho^2 sqrt(2) e / (f b)``, the depth error at ``rho_m`` (module doc).

    >>> cam = StereoCamera(focal_px=500.0, cx_px=320.0, cy_px=240.0, width_px=640, height_px=480,
    ...                    baseline_m=0.2)
    >>> round(sigma_min_from_reprojection(cam, 0.5, rho_m=2.5), 4)
    0.0442
    """
    e = float(reprojection_error_px)
    if not (math.isfinite(e) and e > 0):
        raise ValueError(f"reprojection_error_px must be > 0 pixels, got {reprojection_error_px!r}")
    if not (math.isfinite(rho_m) and rho_m > 0):
        raise ValueError(f"rho_m must be > 0 metres, got {rho_m!r}")
    return rho_m**2 * _DISPARITY_ERROR_GAIN * e / (camera.focal_px * camera.baseline_m)


@dataclass(frozen=True)
class StereoCalibration:
    """Result of :func:`calibrate_stereo` (OpenCV conventions; lengths in metres).

    ``used_pairs`` are the indices of the pairs in the final fit; ``rms_error_px`` /
    ``max_error_px`` / ``median_error_px`` summarise their per-corner residual norms (both
    cameras), ``error_bound_px`` is the robust bound behind :meth:`sigma_min_m` (module doc).
    """

    camera: StereoCamera
    image_size: tuple[int, int]  # (width, height) px
    K1: NDArray[np.float64]
    D1: NDArray[np.float64]
    K2: NDArray[np.float64]
    D2: NDArray[np.float64]
    R: NDArray[np.float64]
    T: NDArray[np.float64]
    R1: NDArray[np.float64]
    R2: NDArray[np.float64]
    P1: NDArray[np.float64]
    P2: NDArray[np.float64]
    Q: NDArray[np.float64]
    rms_error_px: float
    max_error_px: float
    median_error_px: float
    error_bound_px: float
    n_pairs: int
    used_pairs: tuple[int, ...]
    board_size: tuple[int, int] = (0, 0)
    square_size_m: float = 0.0
    outliers: tuple[CornerOutlier, ...] = ()
    dropped: tuple[tuple[int, str], ...] = ()  # (pair, reason) of pairs left out
    config: CalibrationConfig = field(default_factory=CalibrationConfig)

    def rectification_maps(self) -> tuple[NDArray[np.float32], ...]:
        """``(map1x, map1y, map2x, map2y)`` for ``cv2.remap`` of the left and right images."""
        m1 = cv2.initUndistortRectifyMap(self.K1, self.D1, self.R1, self.P1, self.image_size, cv2.CV_32FC1)
        m2 = cv2.initUndistortRectifyMap(self.K2, self.D2, self.R2, self.P2, self.image_size, cv2.CV_32FC1)
        return m1[0], m1[1], m2[0], m2[1]

    def rectify(self, left: NDArray[np.uint8], right: NDArray[np.uint8]) -> tuple[NDArray, NDArray]:
        """Rectify one raw pair with :meth:`rectification_maps` (bilinear)."""
        m1x, m1y, m2x, m2y = self.rectification_maps()
        return (
            cv2.remap(left, m1x, m1y, cv2.INTER_LINEAR),
            cv2.remap(right, m2x, m2y, cv2.INTER_LINEAR),
        )

    def sigma_min_m(self, *, rho_m: float) -> float:
        """``sigma_min`` at distance ``rho_m`` from the robust corner-error bound (module doc)."""
        return sigma_min_from_reprojection(self.camera, self.error_bound_px, rho_m=rho_m)

    def vision_model(self, spec, *, prior_occupancy: float | None = None, outlier_floor: float | None = None):
        """The :class:`~bvm.vision.sensor_model.VisionSensorModel` of this pair on grid ``spec``:
        ``sigma_min`` at the grid's reach ``spec.rho_max``, scaled with the square of the measured
        distance nearer in (``sigma_reference_m = spec.rho_max``); other options: ``VisionConfig``'s defaults."""
        from bvm.vision.sensor_model import VisionConfig, VisionSensorModel

        d = VisionConfig()
        return VisionSensorModel(
            spec, self.camera, sigma_min_m=self.sigma_min_m(rho_m=spec.rho_max),
            prior_occupancy=d.prior_occupancy if prior_occupancy is None else prior_occupancy,
            outlier_floor=d.outlier_floor if outlier_floor is None else outlier_floor,
            sigma_reference_m=spec.rho_max,
        )

    def to_dict(self) -> dict[str, object]:
        out: dict[str, object] = {"camera": self.camera.to_dict(), "image_size": list(self.image_size)}
        for name in _MATRICES:
            out[name] = np.asarray(getattr(self, name)).tolist()
        out.update(rms_error_px=self.rms_error_px, max_error_px=self.max_error_px,
                   median_error_px=self.median_error_px, error_bound_px=self.error_bound_px,
                   n_pairs=self.n_pairs, used_pairs=list(self.used_pairs), board_size=list(self.board_size),
                   square_size_m=self.square_size_m, outliers=[asdict(o) for o in self.outliers],
                   dropped=[list(d) for d in self.dropped], config=self.config.to_dict())
        return out

    @classmethod
    def from_dict(cls, d: dict[str, object]) -> "StereoCalibration":
        arrays = {n: np.asarray(d[n], dtype=np.float64) for n in _MATRICES}
        w, h = d["image_size"]  # type: ignore[misc]
        return cls(
            camera=StereoCamera.from_dict(d["camera"]), image_size=(int(w), int(h)),  # type: ignore[arg-type]
            rms_error_px=float(d["rms_error_px"]), max_error_px=float(d["max_error_px"]),  # type: ignore[arg-type]
            median_error_px=float(d["median_error_px"]), error_bound_px=float(d["error_bound_px"]),  # type: ignore[arg-type]
            n_pairs=int(d["n_pairs"]), used_pairs=tuple(int(i) for i in d["used_pairs"]),  # type: ignore[arg-type, union-attr]
            board_size=tuple(int(v) for v in d["board_size"]),  # type: ignore[arg-type, union-attr]
            square_size_m=float(d["square_size_m"]),  # type: ignore[arg-type]
            outliers=tuple(CornerOutlier(**o) for o in d["outliers"]),  # type: ignore[arg-type, union-attr]
            dropped=tuple((int(p), str(r)) for p, r in d["dropped"]),  # type: ignore[misc, union-attr]
            config=CalibrationConfig(**d["config"]),  # type: ignore[arg-type]
            **arrays,
        )

    def save(self, path: str | Path, **extra: object) -> None:
        """Write the JSON that :func:`load_stereo_calibration` reads (``extra``: more top-level entries)."""
        out = {"format": CALIBRATION_FORMAT, "calibration": self.to_dict(), **extra}
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(json.dumps(out, indent=2))


_MATRICES = ("K1", "D1", "K2", "D2", "R", "T", "R1", "R2", "P1", "P2", "Q")


def load_stereo_calibration(path: str | Path) -> StereoCalibration:
    """Read a calibration written by ``bvm calibrate-stereo`` (or :meth:`StereoCalibration.save`).

    ``load_stereo_calibration(p).camera`` is the :class:`StereoCamera`;
    ``load_stereo_calibration(p).vision_model(spec)`` the sensor model with its ``sigma_min``.
    """
    p = Path(path)
    d = read_format_json(p, fmt=CALIBRATION_FORMAT, what="calibration",
                         remedy="re-run bvm calibrate-stereo to write one")
    try:
        return StereoCalibration.from_dict(d["calibration"])
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"{p}: truncated or malformed calibration ({type(exc).__name__}: {exc})") from None


@dataclass
class _Fit:
    K1: NDArray
    D1: NDArray
    K2: NDArray
    D2: NDArray
    R: NDArray
    T: NDArray
    residuals: list[NDArray]  # per used pair: (2, n) residual norms (left, right)
    projections: list[NDArray]  # per used pair: (2, n, 2) model projections


def _fit(obj, pts_l, pts_r, image_size, config: CalibrationConfig) -> _Fit:
    objs = [obj] * len(pts_l)
    flags = cv2.CALIB_FIX_K3
    if config.fix_aspect_ratio:
        flags |= cv2.CALIB_FIX_ASPECT_RATIO
    if config.zero_tangential:
        flags |= cv2.CALIB_ZERO_TANGENT_DIST
    pl = [p.reshape(-1, 1, 2) for p in pts_l]
    pr = [p.reshape(-1, 1, 2) for p in pts_r]
    _, K1, D1, _, _ = cv2.calibrateCamera(objs, pl, image_size, None, None, flags=flags)
    _, K2, D2, _, _ = cv2.calibrateCamera(objs, pr, image_size, None, None, flags=flags)
    _, K1, D1, K2, D2, R, T, _, _, rvecs, tvecs, _ = cv2.stereoCalibrateExtended(
        objs, pl, pr, K1, D1, K2, D2, image_size, np.eye(3), np.zeros((3, 1)),
        flags=flags | cv2.CALIB_USE_INTRINSIC_GUESS, criteria=_STEREO_CRITERIA,
    )
    residuals, projections = [], []
    for rv, tv, a, b in zip(rvecs, tvecs, pts_l, pts_r):
        proj_l, _ = cv2.projectPoints(obj, rv, tv, K1, D1)
        Rl, _ = cv2.Rodrigues(rv)
        rv_r, _ = cv2.Rodrigues(R @ Rl)
        proj_r, _ = cv2.projectPoints(obj, rv_r, R @ tv + T, K2, D2)
        proj = np.stack([proj_l.reshape(-1, 2), proj_r.reshape(-1, 2)])
        residuals.append(np.linalg.norm(proj - np.stack([a, b]), axis=-1))
        projections.append(proj)
    return _Fit(K1, D1, K2, D2, R, T, residuals, projections)


def calibrate_stereo(
    left_images: Sequence[NDArray[np.uint8]],
    right_images: Sequence[NDArray[np.uint8]],
    *,
    board_size: tuple[int, int],
    square_size_m: float,
    config: CalibrationConfig = CalibrationConfig(),
    names: Sequence[tuple[str, str]] | None = None,
) -> StereoCalibration:
    """Calibrate and rectify a stereo pair from chessboard image pairs.

    Parameters
    ----------
    left_images, right_images : sequences of uint8 images
        The same views of a chessboard seen by the left and the right camera, all one size.
    board_size : (int, int)
        Inner corners per row and per column (OpenCV's ``patternSize``), e.g. (9, 6).
    square_size_m : float
        Side of a square in metres (sets the unit of the baseline).
    config : CalibrationConfig
        Corner refinement, outlier handling, lens model.
    names : sequence of (str, str), optional
        The images' file names, for messages and errors (default ``left[i]`` / ``right[i]``).

    Pairs where the board is not found in both images are skipped (``dropped`` says why);
    fewer than ``MIN_PAIRS`` usable pairs raise ``ValueError``.
    """
    if len(left_images) != len(right_images):
        raise ValueError(f"got {len(left_images)} left and {len(right_images)} right images; pass pairs")
    names = _check_names(names, len(left_images))
    greys_l = [grey_image(img, names[i][0]) for i, img in enumerate(left_images)]
    greys_r = [grey_image(img, names[i][1]) for i, img in enumerate(right_images)]
    corners_l: list[BoardCorners | None] = []
    corners_r: list[BoardCorners | None] = []
    for gl, gr in zip(greys_l, greys_r):
        cl = _detect(gl, board_size, config)
        corners_l.append(cl)
        corners_r.append(_detect(gr, board_size, config) if cl is not None else None)
    return calibrate_stereo_from_corners(greys_l, greys_r, corners_l, corners_r, board_size=board_size,
                                         square_size_m=square_size_m, config=config, names=names)


def _detect(grey: NDArray[np.uint8], board_size: tuple[int, int], config: CalibrationConfig) -> BoardCorners | None:
    return detect_board_corners(grey, board_size, window_share=config.window_share_of_square,
                                min_half_window_px=config.min_half_window_px,
                                max_half_window_px=config.max_half_window_px)


def _check_names(names, n: int) -> list[tuple[str, str]]:
    if names is None:
        return [(f"left[{i}]", f"right[{i}]") for i in range(n)]
    names = [(str(a), str(b)) for a, b in names]
    if len(names) != n:
        raise ValueError(f"names must give one (left, right) name per pair: {len(names)} names for {n} pairs")
    return names


def calibrate_stereo_from_corners(
    left_images: Sequence[NDArray[np.uint8]],
    right_images: Sequence[NDArray[np.uint8]],
    left_corners: Sequence[BoardCorners | None],
    right_corners: Sequence[BoardCorners | None],
    *,
    board_size: tuple[int, int],
    square_size_m: float,
    config: CalibrationConfig = CalibrationConfig(),
    names: Sequence[tuple[str, str]] | None = None,
) -> StereoCalibration:
    """:func:`calibrate_stereo` from corners already detected (e.g. by another detector).

    The images (uint8 grey or colour) are needed to refine outlying corners again; a ``None``
    corner entry means the board was not found in that image.
    """
    n = len(left_images)
    if not (len(right_images) == len(left_corners) == len(right_corners) == n):
        raise ValueError("left/right images and corners must all count the same pairs, got "
                         f"{n}, {len(right_images)}, {len(left_corners)}, {len(right_corners)}")
    names = _check_names(names, n)
    if n < MIN_PAIRS:
        raise ValueError(f"need at least {MIN_PAIRS} image pairs, got {n}")
    greys = [[grey_image(img, names[i][s]) for i, img in enumerate(imgs)]
             for s, imgs in enumerate((left_images, right_images))]
    shapes = {g.shape for side in greys for g in side}
    if len(shapes) != 1:
        by_shape = {}
        for s in range(2):
            for i, g in enumerate(greys[s]):
                by_shape.setdefault(g.shape, names[i][s])
        listing = ", ".join(f"{w}x{h} (e.g. {nm})" for (h, w), nm in by_shape.items())
        raise ValueError(f"all calibration images must have the same size, got {listing}")
    h, w = greys[0][0].shape
    image_size = (w, h)
    obj = chessboard_object_points(board_size, square_size_m)
    dropped: list[tuple[int, str]] = []
    pts: dict[int, list[NDArray[np.float32]]] = {}
    windows: dict[int, tuple[NDArray, NDArray]] = {}
    for i, (cl, cr) in enumerate(zip(left_corners, right_corners)):
        if cl is None or cr is None:
            side = names[i][0] if cl is None else names[i][1]
            dropped.append((i, f"{side}: the {board_size[0]}x{board_size[1]} chessboard was not found"))
            continue
        for s, c in ((0, cl), (1, cr)):
            if c.corners.shape != (obj.shape[0], 2):
                raise ValueError(f"{names[i][s]}: {c.corners.shape[0]} corners for a "
                                 f"{board_size[0]}x{board_size[1]} board ({obj.shape[0]} expected)")
        pts[i] = [cl.corners.astype(np.float32).copy(), cr.corners.astype(np.float32).copy()]
        windows[i] = (np.asarray(cl.half_windows_px), np.asarray(cr.half_windows_px))
    _require_pairs(pts, board_size, dropped)
    outliers: list[CornerOutlier] = []
    fit = None
    for round_ in range(config.max_rounds + 1):
        used = sorted(pts)
        fit = _fit(obj, [pts[i][0] for i in used], [pts[i][1] for i in used], image_size, config)
        if round_ == config.max_rounds:
            break
        all_r = np.concatenate([r.ravel() for r in fit.residuals])
        threshold = max(config.outlier_sigmas * robust_sigma_px(all_r), config.min_outlier_px)
        changed = False
        for k, i in enumerate(used):
            bad = np.argwhere(fit.residuals[k] > threshold)
            if bad.size == 0:
                continue
            changed = True
            keep_view = True
            found = []
            for s, j in bad:
                again, ok = refine_again(greys[s][i], fit.projections[k][s, j], int(windows[i][s][j]),
                                         threshold_px=threshold, min_half_window_px=config.min_half_window_px)
                keep_view &= ok
                found.append((s, j, again))
            for s, j, again in found:
                action = "refined again" if keep_view else "view dropped"
                outliers.append(CornerOutlier(
                    pair=i, side=SIDES[s], image=names[i][s], corner=int(j), board_row=int(j) // board_size[0],
                    board_col=int(j) % board_size[0], residual_px=float(fit.residuals[k][s, j]),
                    threshold_px=float(threshold), action=action))
                if keep_view:
                    pts[i][s][j] = again
            if not keep_view:
                del pts[i]
                dropped.append((i, f"{names[i][0]} / {names[i][1]}: corners still off the model after "
                                   "refining them again"))
        if not changed:
            break
        _require_pairs(pts, board_size, dropped, after_outliers=True)
    assert fit is not None
    used = sorted(pts)
    R1, R2, P1, P2, Q, _, _ = cv2.stereoRectify(
        fit.K1, fit.D1, fit.K2, fit.D2, image_size, fit.R, fit.T, flags=cv2.CALIB_ZERO_DISPARITY, alpha=0
    )
    if abs(P2[1, 3]) > abs(P2[0, 3]):
        raise ValueError("the calibrated pair is vertical (one camera above the other); only "
                         "horizontal pairs with the right camera at +X are supported")
    if P2[0, 3] > 0:
        raise ValueError(
            f"the 'right' camera sits {abs(fit.T[0, 0]) * 1000:.1f} mm to the LEFT of the 'left' one: the "
            f"images look swapped (e.g. {names[used[0]][0]} shows the right camera's view); swap left and "
            "right (bvm calibrate-stereo --swap)"
        )
    camera = StereoCamera.from_opencv(P1, P2, image_size=image_size)
    r = np.concatenate([x.ravel() for x in fit.residuals])
    return StereoCalibration(
        camera=camera, image_size=image_size, K1=fit.K1, D1=fit.D1, K2=fit.K2, D2=fit.D2, R=fit.R, T=fit.T,
        R1=R1, R2=R2, P1=P1, P2=P2, Q=Q, rms_error_px=float(np.sqrt(np.mean(r**2))),
        max_error_px=float(r.max()), median_error_px=float(np.median(r)),
        error_bound_px=error_bound_px(r, coverage=config.bound_coverage), n_pairs=n, used_pairs=tuple(used),
        board_size=(int(board_size[0]), int(board_size[1])), square_size_m=float(square_size_m),
        outliers=tuple(outliers), dropped=tuple(sorted(dropped)), config=config,
    )


def _require_pairs(pts: dict, board_size: tuple[int, int], dropped: list[tuple[int, str]], *,
                   after_outliers: bool = False) -> None:
    if len(pts) >= MIN_PAIRS:
        return
    why = "; ".join(reason for _, reason in dropped[:4]) + ("; ..." if len(dropped) > 4 else "")
    if after_outliers:
        raise ValueError(f"only {len(pts)} pairs are left after dropping views with outlying corners "
                         f"(need {MIN_PAIRS}): {why}; retake those views")
    raise ValueError(
        f"the {board_size[0]}x{board_size[1]} chessboard was found in both images of only "
        f"{len(pts)} pairs (need {MIN_PAIRS}): {why}; check board_size (inner corners) and the images"
    )
