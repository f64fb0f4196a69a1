"""Chessboard corners: detection and sub-pixel refinement in windows scaled to the squares.

``cv2.findChessboardCorners`` finds the inner corners; ``cv2.cornerSubPix`` refines each in a half
window of ``window_share`` (0.35) x the distance to its nearest grid neighbour *in that image*
(:func:`corner_spacing_px`), between 2 and 30 px: large enough to reach a corner the detector
left several pixels off on big squares, small enough to keep out the neighbouring corners and
the board's edge where the board is foreshortened (a fixed 5 px window, as before, left corners
5 px off; one as large as the median square reached past the foreshortened ones).
:func:`refine_again` re-refines an outlying corner from a model's prediction and checks that it
is a real corner.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "BoardCorners",
    "MAX_HALF_WINDOW_PX",
    "MIN_HALF_WINDOW_PX",
    "WINDOW_SHARE_OF_SQUARE",
    "chessboard_object_points",
    "corner_spacing_px",
    "detect_board_corners",
    "grey_image",
    "refine_again",
    "refine_corners",
    "refinement_half_window_px",
]

_SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4)
#: Refinement half window as a share of the distance to the nearest neighbouring corner.
WINDOW_SHARE_OF_SQUARE = 0.35
#: Bounds of the refinement half window, pixels.
MIN_HALF_WINDOW_PX = 2
MAX_HALF_WINDOW_PX = 30


def chessboard_object_points(board_size: tuple[int, int], square_size_m: float) -> NDArray[np.float32]:
    """``(cols * rows, 3)`` inner-corner coordinates on the board plane (Z = 0), metres, row-major."""
    cols, rows = board_size
    if cols < 2 or rows < 2:
        raise ValueError(f"board_size must count at least 2x2 inner corners, got {board_size}")
    if not (math.isfinite(square_size_m) and square_size_m > 0):
        raise ValueError(f"square_size_m must be > 0 metres, got {square_size_m}")
    grid = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2).astype(np.float32)
    return np.hstack([grid * np.float32(square_size_m), np.zeros((grid.shape[0], 1), np.float32)])


def corner_spacing_px(corners: NDArray[np.floating], board_size: tuple[int, int]) -> NDArray[np.float64]:
    """``(n,)`` distance in pixels from each inner corner to its nearest grid neighbour (up, down,
    left or right): the local square size, shortened where the board is foreshortened.

    >>> c = chessboard_object_points((4, 3), 1.0)[:, :2] * np.array([30.0, 20.0], np.float32)
    >>> corner_spacing_px(c, (4, 3)).tolist()[:4]
    [20.0, 20.0, 20.0, 20.0]
    """
    cols, rows = board_size
    p = np.asarray(corners, dtype=np.float64).reshape(rows, cols, 2)
    near = np.full((rows, cols), np.inf)
    dv = np.linalg.norm(np.diff(p, axis=0), axis=-1)  # (rows - 1, cols)
    dh = np.linalg.norm(np.diff(p, axis=1), axis=-1)  # (rows, cols - 1)
    near[:-1] = np.minimum(near[:-1], dv)
    near[1:] = np.minimum(near[1:], dv)
    near[:, :-1] = np.minimum(near[:, :-1], dh)
    near[:, 1:] = np.minimum(near[:, 1:], dh)
    return near.ravel()


def refinement_half_window_px(spacing_px: ArrayLike, *, window_share: float = WINDOW_SHARE_OF_SQUARE,
                              min_px: int = MIN_HALF_WINDOW_PX, max_px: int = MAX_HALF_WINDOW_PX
                              ) -> NDArray[np.int64]:
    """``cornerSubPix`` half windows (px) for corners whose nearest neighbours are ``spacing_px`` away:
    ``window_share`` of it, so the window holds the corner's own four edges and no neighbouring
    corner or board edge, within ``[min_px, max_px]``.

    >>> refinement_half_window_px([40.0, 4.0, 200.0]).tolist()
    [14, 2, 30]
    """
    w = np.floor(window_share * np.asarray(spacing_px, dtype=np.float64)).astype(np.int64)
    return np.clip(w, min_px, max_px)


def refine_corners(grey: NDArray[np.uint8], corners: NDArray[np.floating], half_windows: NDArray[np.int64]
            ) -> NDArray[np.float32]:
    """``cornerSubPix`` of each corner in its own half window (one call per distinct window)."""
    pts = np.ascontiguousarray(corners, np.float32).reshape(-1, 2).copy()
    for w in np.unique(half_windows):
        sel = np.flatnonzero(half_windows == w)
        pts[sel] = cv2.cornerSubPix(grey, pts[sel].reshape(-1, 1, 2).copy(), (int(w), int(w)), (-1, -1),
                                    _SUBPIX_CRITERIA).reshape(-1, 2)
    return pts


@dataclass(frozen=True)
class BoardCorners:
    """Corners of one image: ``(n, 2)`` float32 pixels (row-major board order) and the ``(n,)``
    refinement half windows used (pixels)."""

    corners: NDArray[np.float32]
    half_windows_px: NDArray[np.int64]


def grey_image(img: object, name: str) -> NDArray[np.uint8]:
    if img is None:
        raise ValueError(f"{name}: the image could not be read (missing, empty or not an image file)")
    if not isinstance(img, np.ndarray) or img.dtype != np.uint8 or img.ndim not in (2, 3) or img.size == 0:
        desc = f"{img.dtype} {img.shape}" if isinstance(img, np.ndarray) else type(img).__name__
        raise ValueError(f"{name}: calibration images must be uint8 (H, W) or (H, W, 3) arrays, got {desc}")
    return img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)


def detect_board_corners(
    grey: NDArray[np.uint8], board_size: tuple[int, int], *, window_share: float = WINDOW_SHARE_OF_SQUARE,
    min_half_window_px: int = MIN_HALF_WINDOW_PX, max_half_window_px: int = MAX_HALF_WINDOW_PX,
) -> BoardCorners | None:
    """The board's inner corners in one grey image, refined in a window scaled to its squares; None if not found."""
    found, corners = cv2.findChessboardCorners(
        grey, board_size, flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    )
    if not found:
        return None
    corners = corners.reshape(-1, 2)
    w = refinement_half_window_px(corner_spacing_px(corners, board_size), window_share=window_share,
                                  min_px=min_half_window_px, max_px=max_half_window_px)
    return BoardCorners(refine_corners(grey, corners, w), w)


def refine_again(grey: NDArray[np.uint8], predicted: NDArray, half_window: int, *, threshold_px: float,
                 min_half_window_px: int = MIN_HALF_WINDOW_PX) -> tuple[NDArray[np.float32], bool]:
    """Refine an outlying corner again from where the fitted model puts it, in its window and
    then in half of it (clutter or the board's edge inside the window pulls corners off).

    The refinement starts from the prediction and from four points around it (a third of the
    window away): only a real corner pulls all five starts to one point; on a flat patch the
    starts stay where they were. Returns the corner (the mean of the five) and whether they
    agree within ``threshold_px`` and lie within it of the prediction.
    """
    p = np.asarray(predicted, np.float64)
    again = p.astype(np.float32)
    for w in dict.fromkeys((half_window, max(min_half_window_px, half_window // 2))):
        d = max(1.0, w / 3.0)
        starts = (p + np.array([[0, 0], [d, d], [-d, d], [d, -d], [-d, -d]])).astype(np.float32)
        ends = refine_corners(grey, starts, np.full(len(starts), w))
        again = ends.mean(axis=0).astype(np.float32)
        spread = float(np.linalg.norm(ends - again, axis=1).max())
        if spread <= threshold_px and float(np.linalg.norm(again - p)) <= threshold_px:
            return again, True
    return again, False
