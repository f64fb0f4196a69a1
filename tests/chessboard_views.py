"""Rendered chessboard views with known intrinsics, lens distortion, blur and sensor noise (test helper).

A pixel's ray is found by inverting the lens model (``cv2.undistortPoints``: distorted pixel ->
normalised ray ``(x, y, 1)``) and intersected with the board plane through the plane's
homography ``[r1 r2 t]``: the board point it hits is looked up in a texture of the board
(``cv2.remap``). Rendering is supersampled and area-averaged (anti-aliasing), then blurred,
and Gaussian noise is added. The board frame has its origin at the first inner corner, X along
a row of inner corners, Y down the columns (OpenCV's object-point order), Z into the board.
"""

from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np

#: Texture pixels per board square.
TEX_PX = 48
#: Supersampling factor of the renderer (per axis).
SUPERSAMPLE = 2
#: Grey level of the background (the world behind the board).
BACKGROUND = 110


def board_texture(board_size: tuple[int, int]) -> np.ndarray:
    """The board (``cols + 1`` x ``rows + 1`` squares) with a one-square white margin, uint8."""
    cols, rows = board_size[0] + 1, board_size[1] + 1
    tex = np.full(((rows + 2) * TEX_PX, (cols + 2) * TEX_PX), 235, np.uint8)
    for r in range(rows):
        for c in range(cols):
            if (r + c) % 2 == 0:
                tex[(r + 1) * TEX_PX:(r + 2) * TEX_PX, (c + 1) * TEX_PX:(c + 2) * TEX_PX] = 20
    return tex


@lru_cache(maxsize=8)
def _rays(K: tuple, D: tuple, size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Normalised undistorted ray (x, y) of every supersampled pixel of a (width, height) image."""
    w, h = size
    s = SUPERSAMPLE
    u, v = np.meshgrid((np.arange(w * s) + 0.5) / s - 0.5, (np.arange(h * s) + 0.5) / s - 0.5)
    pts = np.stack([u.ravel(), v.ravel()], -1).reshape(-1, 1, 2)
    xy = cv2.undistortPoints(pts, np.array(K).reshape(3, 3), np.array(D), None, None,
                             criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 1e-10))
    xy = xy.reshape(h * s, w * s, 2)
    return xy[..., 0].copy(), xy[..., 1].copy()


def render_board(K, D, R_cb, t_cb, *, size, board_size, square_m, blur_sigma_px=0.0, noise_std=0.0,
                 rng=None) -> np.ndarray:
    """The board seen by a camera (``K`` 3x3, distortion ``D`` (5,)); ``R_cb``, ``t_cb`` take board
    points (metres) to camera points. ``size`` is (width, height). Returns uint8 (H, W)."""
    x, y = _rays(tuple(np.asarray(K, float).ravel()), tuple(np.asarray(D, float).ravel()), tuple(size))
    R = np.asarray(R_cb, float)
    Hn = np.column_stack([R[:, 0], R[:, 1], np.asarray(t_cb, float).ravel()])
    Hi = np.linalg.inv(Hn)
    den = Hi[2, 0] * x + Hi[2, 1] * y + Hi[2, 2]
    bu = (Hi[0, 0] * x + Hi[0, 1] * y + Hi[0, 2]) / den
    bv = (Hi[1, 0] * x + Hi[1, 1] * y + Hi[1, 2]) / den
    # Board metres -> texture pixels: the first inner corner is two squares from the texture's corner.
    scale = TEX_PX / square_m
    mapx = (bu * scale + 2 * TEX_PX - 0.5).astype(np.float32)
    mapy = (bv * scale + 2 * TEX_PX - 0.5).astype(np.float32)
    behind = den <= 0
    mapx[behind] = -1e6
    tex = board_texture(board_size)
    hi = cv2.remap(tex, mapx, mapy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=BACKGROUND)
    img = cv2.resize(hi.astype(np.float32), tuple(size), interpolation=cv2.INTER_AREA)
    if blur_sigma_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur_sigma_px)
    if noise_std > 0:
        img = img + rng.normal(0.0, noise_std, img.shape)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def random_board_pose(rng, *, distance_m=(0.55, 0.85), tilt_rad=0.35, lateral_m=(-0.12, 0.0),
                      vertical_m=(-0.09, -0.02)):
    """A board pose (R_cb, t_cb) in front of a camera: tilted up to ``tilt_rad``, some roll."""
    angles = rng.uniform(-tilt_rad, tilt_rad, 3) * np.array([1.0, 1.0, 0.3])
    R, _ = cv2.Rodrigues(angles.reshape(3, 1))
    t = np.array([rng.uniform(*lateral_m), rng.uniform(*vertical_m), rng.uniform(*distance_m)])
    return R, t


def stereo_views(rng, *, K1, D1, K2, D2, R_lr, baseline_m, n, size, board_size, square_m,
                 blur_sigma_px=0.0, noise_std=0.0):
    """``n`` pairs of one board; the right camera at ``+baseline_m`` along the left camera's X
    (rotated by ``R_lr``: right = R_lr (left - [b, 0, 0]))."""
    T = -R_lr @ np.array([baseline_m, 0.0, 0.0])
    lefts, rights = [], []
    for _ in range(n):
        R, t = random_board_pose(rng)
        kw = dict(size=size, board_size=board_size, square_m=square_m, blur_sigma_px=blur_sigma_px,
                  noise_std=noise_std, rng=rng)
        lefts.append(render_board(K1, D1, R, t, **kw))
        rights.append(render_board(K2, D2, R_lr @ R, R_lr @ t + T, **kw))
    return lefts, rights
