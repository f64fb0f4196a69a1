"""What a map rendering shows, as plain arrays: the pure core under the figures and the viewer.

All positions here are in the map frame {E} (X right, Y down, Z forward, metres). The
Matplotlib figures turn them into "Y up for humans" coordinates with :func:`to_plot_coords`;
the rerun export logs them unchanged under a right-down-forward view coordinate system.

>>> from bvm.grid import GridSpec
>>> spec = GridSpec(n_rho=2, d_theta_deg=90.0, d_phi_deg=90.0)
>>> occ = np.full(spec.shape, 0.1, dtype=np.float32)
>>> occ[1, 2, 1] = 0.9                      # one far cell, ahead-right, above the horizon
>>> cells = select_occupied(spec, occ, threshold=0.5, max_points=10)
>>> cells.n_above, cells.positions_m.shape
(1, (1, 3))
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bvm.geometry import angles_to_direction, is_rotation
from bvm.grid import GridSpec

__all__ = [
    "OccupiedCells",
    "check_volume",
    "check_rotation",
    "check_direction",
    "select_occupied",
    "cell_near_faces",
    "check_segments",
    "gaze_vector",
    "head_sketch_segments",
    "camera_centers_head",
    "arrow_segments",
    "to_plot_coords",
]

#: Arrow head length and half-width as fractions of the arrow length.
ARROW_HEAD_FRACTION = 0.12
ARROW_HEAD_HALF_WIDTH_FRACTION = 0.05


@dataclass(frozen=True)
class OccupiedCells:
    """The cells selected for drawing.

    Attributes
    ----------
    index : (n, 3) int64 array of (rho, theta, phi) cell indices.
    positions_m : (n, 3) float64 array of cell centres in {E}, metres.
    occupancy : (n,) float32 array of P(O=1).
    volume_m3 : (n,) float64 array of cell volumes, cubic metres.
    n_above : number of cells above the threshold before the ``max_points`` cap.
    """

    index: NDArray[np.int64]
    positions_m: NDArray[np.float64]
    occupancy: NDArray[np.float32]
    volume_m3: NDArray[np.float64]
    n_above: int

    @property
    def n_shown(self) -> int:
        return int(self.occupancy.shape[0])


#: Rounding slack accepted around [0, 1] for probabilities (float32 sums of 7 terms).
_PROBABILITY_TOL = 1e-5


def check_volume(spec: GridSpec, values: ArrayLike, name: str = "occupancy",
                 *, probability: bool = True) -> NDArray[np.float32]:
    """Validate a per-cell array of shape ``spec.shape``; return it as float32.

    ``probability=True`` also requires values in [0, 1].
    """
    if not isinstance(spec, GridSpec):
        raise TypeError(f"spec must be a bvm.grid.GridSpec, got {type(spec).__name__}")
    arr = np.asarray(values)
    if arr.dtype == object or not (np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)):
        raise TypeError(f"{name} must be a numeric array, got dtype {arr.dtype}")
    if arr.shape != spec.shape:
        raise ValueError(
            f"{name} must have the grid's shape (n_rho, n_theta, n_phi) = {spec.shape}, got {arr.shape}"
        )
    arr = arr.astype(np.float32, copy=False)
    if not np.all(np.isfinite(arr)):
        n_bad = int(np.count_nonzero(~np.isfinite(arr)))
        raise ValueError(f"{name} contains {n_bad} NaN or infinite values; pass finite values")
    if probability:
        if arr.min() < -_PROBABILITY_TOL or arr.max() > 1.0 + _PROBABILITY_TOL:
            raise ValueError(
                f"{name} must be probabilities in [0, 1]; got range [{arr.min():g}, {arr.max():g}]"
            )
        # Marginals summed in float32 may exceed 1 by a rounding step.
        arr = np.clip(arr, 0.0, 1.0)
    return arr


def check_rotation(R_EH: ArrayLike, name: str = "head_pose") -> NDArray[np.float64]:
    """Validate a 3x3 proper rotation (head vectors to map vectors)."""
    R = np.asarray(R_EH, dtype=np.float64)
    if R.shape != (3, 3):
        raise ValueError(f"{name} must be a 3x3 rotation matrix R_EH, got shape {R.shape}")
    if not is_rotation(R):
        raise ValueError(f"{name} is not a proper rotation (orthonormal, det +1); "
                         "build it with bvm.geometry.head_rotation(pan, tilt)")
    return R


def check_direction(direction: object, name: str) -> tuple[float, float]:
    """Validate an (azimuth, elevation) pair in radians."""
    try:
        theta, phi = (float(v) for v in direction)  # type: ignore[union-attr]
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be an (azimuth, elevation) pair in radians, got {direction!r}") from None
    if not (np.isfinite(theta) and np.isfinite(phi)):
        raise ValueError(f"{name} must be finite, got {(theta, phi)}")
    if abs(phi) > np.pi / 2 + 1e-9:
        raise ValueError(f"{name} elevation must be within [-pi/2, pi/2] radians, got {phi}")
    return theta, phi


def _check_threshold(threshold: float) -> float:
    t = float(threshold)
    if not 0.0 <= t < 1.0:
        raise ValueError(f"threshold must be in [0, 1) (cells with P(O=1) > threshold are drawn), got {threshold}")
    return t


def select_occupied(spec: GridSpec, occupancy: ArrayLike, *, threshold: float,
                    max_points: int) -> OccupiedCells:
    """Cells with ``P(O=1) > threshold``, capped at ``max_points``.

    Cap rule: when more cells pass, keep the ``max_points`` with the highest occupancy; ties are
    broken by flat cell index (C order of ``(rho, theta, phi)``), so the result is deterministic.
    The returned cells are in flat-index order. Only the selected cells' centres and volumes are
    computed, so this costs O(n_cells) comparisons plus O(selected) geometry.
    """
    occ = check_volume(spec, occupancy)
    thr = _check_threshold(threshold)
    if isinstance(max_points, bool) or not isinstance(max_points, (int, np.integer)) or max_points < 1:
        raise ValueError(f"max_points must be a positive integer, got {max_points!r}")
    flat = np.flatnonzero(occ.ravel() > thr)
    n_above = int(flat.size)
    if n_above > max_points:
        values = occ.ravel()[flat]
        # Stable sort on -p keeps the lower flat index first among equal probabilities.
        keep = np.argsort(-values, kind="stable")[:max_points]
        flat = np.sort(flat[keep])
    i, j, k = np.unravel_index(flat, spec.shape)
    index = np.stack([i, j, k], axis=1).astype(np.int64)
    rho = spec.rho_centers[i]
    theta = spec.theta_centers[j]
    phi = spec.phi_centers[k]
    positions = rho[:, None] * angles_to_direction(theta, phi).reshape(-1, 3)
    # Cell volume V = (rho_hi^3 - rho_lo^3)/3 * d_theta * (sin phi_hi - sin phi_lo) (grid.cell_volumes).
    r, p = spec.rho_edges, spec.phi_edges
    volume = (r[i + 1] ** 3 - r[i] ** 3) / 3.0 * spec.d_theta * (np.sin(p[k + 1]) - np.sin(p[k]))
    return OccupiedCells(index=index, positions_m=positions, occupancy=occ.ravel()[flat],
                         volume_m3=volume, n_above=n_above)


def cell_near_faces(spec: GridSpec, index: ArrayLike) -> NDArray[np.float64]:
    """The near face of each cell ``(n, 4, 3)`` in {E}, metres: its four corners at the cell's
    inner distance ``rho_lo`` and azimuth / elevation edges, in drawing order.

    >>> spec = GridSpec(n_rho=1, rho_min=1.0, rho_max=2.0, d_theta_deg=90.0, d_phi_deg=90.0)
    >>> f = cell_near_faces(spec, [[0, 2, 1]])     # azimuth 0-90 deg, elevation 0-90 deg
    >>> np.round(f[0], 6).tolist()
    [[0.0, -0.0, 1.0], [1.0, -0.0, 0.0], [0.0, -1.0, 0.0], [0.0, -1.0, 0.0]]
    """
    idx = np.asarray(index, dtype=np.int64).reshape(-1, 3)
    i, j, k = idx[:, 0], idx[:, 1], idx[:, 2]
    r = spec.rho_edges[i][:, None, None]
    th0, th1 = spec.theta_edges[j], spec.theta_edges[j + 1]
    ph0, ph1 = spec.phi_edges[k], spec.phi_edges[k + 1]
    th = np.stack([th0, th1, th1, th0], axis=1)
    ph = np.stack([ph0, ph0, ph1, ph1], axis=1)
    return r * angles_to_direction(th, ph)


def check_segments(segments: ArrayLike, name: str = "outlines") -> NDArray[np.float64]:
    """Validate line segments ``(n, 2, 3)`` (metres, finite)."""
    seg = np.asarray(segments, dtype=np.float64)
    if seg.ndim != 3 or seg.shape[1:] != (2, 3):
        raise ValueError(f"{name} must be line segments of shape (n, 2, 3) in metres, got {seg.shape}")
    if not np.all(np.isfinite(seg)):
        raise ValueError(f"{name} must be finite")
    return seg


def gaze_vector(R_EH: ArrayLike, gaze: tuple[float, float] | None = None) -> NDArray[np.float64]:
    """Unit gaze direction in {E}: from ``gaze = (theta, phi)`` radians, else the head's forward axis.

    >>> from bvm.geometry import head_rotation
    >>> np.round(gaze_vector(head_rotation(np.pi / 2, 0.0)), 6).tolist()
    [1.0, 0.0, 0.0]
    """
    R = check_rotation(R_EH)
    if gaze is None:
        return R[:, 2].copy()
    theta, phi = check_direction(gaze, "gaze")
    return angles_to_direction(theta, phi)


def _box_edges(half: NDArray[np.float64], center: NDArray[np.float64]) -> NDArray[np.float64]:
    """The 12 edges ``(12, 2, 3)`` of an axis-aligned box."""
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=np.float64)
    corners = center + corners * half
    edges = [(a, b) for a in range(8) for b in range(a + 1, 8)
             if np.count_nonzero(np.abs(corners[a] - corners[b]) > 0) == 1]
    return np.array([[corners[a], corners[b]] for a, b in edges])


def camera_centers_head(head_size_m: tuple[float, float, float], camera_baseline_m: float) -> NDArray[np.float64]:
    """Left and right camera centres ``(2, 3)`` in {H}: on the box's front face, ``x = -+baseline/2``."""
    depth = head_size_m[2]
    half_b = camera_baseline_m / 2.0
    return np.array([[-half_b, 0.0, depth / 2.0], [half_b, 0.0, depth / 2.0]])


def head_sketch_segments(R_EH: ArrayLike, *, head_size_m: tuple[float, float, float],
                         camera_baseline_m: float, camera_size_m: float) -> dict[str, NDArray[np.float64]]:
    """Line segments of the head sketch in {E}: ``{"head": (12, 2, 3), "cameras": (24, 2, 3)}``.

    The head is a box centred on the cyclopean point; each camera is a small cube on its front
    face. Head-frame points ``p_H`` are mapped by ``p_E = R_EH p_H``.
    """
    R = check_rotation(R_EH)
    size = np.asarray(head_size_m, dtype=np.float64)
    head = _box_edges(size / 2.0, np.zeros(3))
    cam_half = np.full(3, camera_size_m / 2.0)
    cams = np.concatenate([_box_edges(cam_half, c + [0.0, 0.0, camera_size_m / 2.0])
                           for c in camera_centers_head(head_size_m, camera_baseline_m)])
    return {"head": head @ R.T, "cameras": cams @ R.T}


def arrow_segments(direction: ArrayLike, *, length_m: float,
                   origin: ArrayLike = (0.0, 0.0, 0.0)) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """An arrow in {E}: the shaft ``(2, 3)`` and two head barbs ``(2, 2, 3)``.

    The barbs lie in the plane spanned by the arrow and the vertical (or X when the arrow is
    vertical), so they read well from the frontal and side views.
    """
    d = np.asarray(direction, dtype=np.float64)
    d = d / np.linalg.norm(d)
    o = np.asarray(origin, dtype=np.float64)
    tip = o + length_m * d
    side = np.cross(d, [0.0, 1.0, 0.0])
    if np.linalg.norm(side) < 1e-6:
        side = np.cross(d, [1.0, 0.0, 0.0])
    side = np.cross(side, d)
    side /= np.linalg.norm(side)
    back = tip - ARROW_HEAD_FRACTION * length_m * d
    w = ARROW_HEAD_HALF_WIDTH_FRACTION * length_m
    barbs = np.array([[tip, back + w * side], [tip, back - w * side]])
    return np.array([o, tip]), barbs


def to_plot_coords(points_e: ArrayLike) -> NDArray[np.float64]:
    """Map-frame points ``(..., 3)`` (X right, Y down, Z forward) to plot axes (X, Z, -Y).

    Matplotlib's 3-D axes draw their third axis vertically, so the plot's axes are
    (right, forward, up).

    >>> to_plot_coords([1.0, 2.0, 3.0]).tolist()
    [1.0, 3.0, -2.0]
    """
    p = np.asarray(points_e, dtype=np.float64)
    return np.stack([p[..., 0], p[..., 2], -p[..., 1]], axis=-1)
