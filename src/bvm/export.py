"""A map's occupied cells in standard formats: PLY and PCD point clouds, OctoMap ``.bt``.

- **PLY** (binary little endian, ``plyfile``) and **PCD** (binary, ``pypcd4``; PCL's format): one point
  per cell with ``P(O=1) > threshold`` at the cell's centre, with float32 fields ``x y z`` (metres)
  and ``occupancy`` (``P(O=1)``); they open in CloudCompare, Open3D, PCL and RViz (via PointCloud2).
- **OctoMap** ``.bt`` (``pyoctomap``, the ``peers`` extra): each occupied cell is filled with the
  Cartesian voxels (``resolution_m``) whose centres a lattice inside the cell reaches
  (:func:`cell_voxels`), marked occupied; ``.bt`` stores occupied/free only (octovis, RViz's
  OctoMap plugin).

Frames (``frame``): ``"ros"`` (default): REP 103, x forward, y left, z up, so z-up viewers show the
map upright; ``"bvm"``: the map's own frame {E}, X right, Y down, Z forward (docs/conventions.md section 1).
Origin at the cyclopean point either way.

>>> from bvm.grid import GridSpec
>>> spec = GridSpec(n_rho=2, d_theta_deg=90.0, d_phi_deg=90.0)
>>> occ = np.zeros(spec.shape, np.float32); occ[0, 2, 1] = 0.9  # 45 deg right, 45 deg up, rho 1.257 m
>>> pts, p = occupied_points(spec, occ, threshold=0.5, frame="ros")  # x forward, y left, z up
>>> [round(float(v), 3) for v in pts[0]], round(float(p[0]), 3)
([0.629, -0.629, 0.889], 0.9)
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bvm.grid import GridSpec

__all__ = ["EXPORT_FORMATS", "FRAMES", "R_ROS_BVM", "occupied_points", "cell_voxels", "write_ply", "write_pcd",
           "write_bt", "export_map", "DEFAULT_VOXEL_M"]

EXPORT_FORMATS = ("ply", "pcd", "bt")
FRAMES = ("ros", "bvm")
#: OctoMap voxel edge, metres (about the paper grid's azimuth step at 2.5 m).
DEFAULT_VOXEL_M = 0.05
#: Lattice steps per voxel edge when filling a cell with voxels (cell_voxels).
LATTICE_STEPS_PER_VOXEL = 4
#: {E} (X right, Y down, Z forward) -> REP 103 (x forward, y left, z up): x = Z, y = -X, z = -Y.
R_ROS_BVM = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def _check(spec: GridSpec, occupancy: ArrayLike, threshold: float, frame: str) -> NDArray[np.float32]:
    from bvm.viz.scene import check_volume

    if frame not in FRAMES:
        raise ValueError(f"frame must be one of {FRAMES}, got {frame!r}")
    if not (0.0 <= threshold < 1.0):
        raise ValueError(f"threshold must be a probability in [0, 1), got {threshold}")
    return check_volume(spec, occupancy)


def _to_frame(p_E: NDArray[np.float64], frame: str) -> NDArray[np.float64]:
    return p_E @ R_ROS_BVM.T if frame == "ros" else p_E


def occupied_points(spec: GridSpec, occupancy: ArrayLike, *, threshold: float, frame: str = "ros"
                    ) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """``(points (n, 3) float32 m, occupancy (n,) float32)``: the centres of the cells with
    ``P(O=1) > threshold``, in flat cell order, in ``frame``."""
    from bvm.viz.scene import select_occupied

    occ = _check(spec, occupancy, threshold, frame)
    cells = select_occupied(spec, occ, threshold=threshold, max_points=spec.n_cells)
    return _to_frame(cells.positions_m, frame).astype(np.float32), cells.occupancy.astype(np.float32)


def cell_voxels(spec: GridSpec, occupancy: ArrayLike, *, threshold: float, resolution_m: float,
                frame: str = "ros") -> NDArray[np.int64]:
    """Integer voxel indices ``floor(p / resolution_m)`` (unique, (m, 3)) covering the occupied cells.

    Each occupied cell is sampled at the centres of equal sub-cells with edges of at most
    ``resolution_m / LATTICE_STEPS_PER_VOXEL`` (arcs at the cell's far distance): a voxel is marked
    when it holds a lattice point, so only voxels that overlap the cell by a sliver thinner than half a
    step are left out (99.9 % of a cell's volume is covered, ``tests/test_export.py``), and every
    marked voxel holds part of the cell.
    """
    if not (math.isfinite(resolution_m) and resolution_m > 0):
        raise ValueError(f"resolution_m must be a length > 0 metres, got {resolution_m}")
    occ = _check(spec, occupancy, threshold, frame)
    idx = np.argwhere(occ > threshold)
    if idx.size == 0:
        return np.zeros((0, 3), dtype=np.int64)
    r, th, ph = spec.rho_edges, spec.theta_edges, spec.phi_edges
    step = resolution_m / LATTICE_STEPS_PER_VOXEL
    out = []
    for i in np.unique(idx[:, 0]):
        cells = idx[idx[:, 0] == i]
        n_r = max(1, math.ceil((r[i + 1] - r[i]) / step))
        n_t = max(1, math.ceil(r[i + 1] * spec.d_theta / step))
        n_p = max(1, math.ceil(r[i + 1] * spec.d_phi / step))
        fr, ft, fp = ((np.arange(n) + 0.5) / n for n in (n_r, n_t, n_p))
        rho = r[i] + (r[i + 1] - r[i]) * fr
        # (cells, n_r, n_t, n_p) samples in spherical coordinates, then {E} (grid.py's convention)
        theta = th[cells[:, 1], None] + spec.d_theta * ft[None, :]
        phi = ph[cells[:, 2], None] + spec.d_phi * fp[None, :]
        R, T, P = np.broadcast_arrays(rho[None, :, None, None], theta[:, None, :, None], phi[:, None, None, :])
        cp = np.cos(P)
        p_E = np.stack([R * cp * np.sin(T), -R * np.sin(P), R * cp * np.cos(T)], axis=-1).reshape(-1, 3)
        out.append(np.unique(_pack(np.floor(_to_frame(p_E, frame) / resolution_m).astype(np.int64))))
    return _unpack(np.unique(np.concatenate(out)))


#: Bits per axis when three voxel indices are packed into one int64 (|index| < 2^20: 52 km at 5 cm).
_KEY_BITS = 21
_KEY_OFFSET = 1 << (_KEY_BITS - 1)


def _pack(idx: NDArray[np.int64]) -> NDArray[np.int64]:
    """(n, 3) voxel indices -> (n,) int64 keys (np.unique on 1-D keys is far faster than on rows)."""
    u = idx + _KEY_OFFSET
    return (u[:, 0] << (2 * _KEY_BITS)) | (u[:, 1] << _KEY_BITS) | u[:, 2]


def _unpack(keys: NDArray[np.int64]) -> NDArray[np.int64]:
    mask = (1 << _KEY_BITS) - 1
    return np.stack([keys >> (2 * _KEY_BITS), (keys >> _KEY_BITS) & mask, keys & mask], axis=1) - _KEY_OFFSET


def _header_comments(spec: GridSpec, threshold: float, frame: str) -> list[str]:
    return [f"bvm map: cells with P(O=1) > {threshold:g}, centres in metres", f"frame: {frame}",
            f"grid: {spec.to_dict()}"]


def write_ply(path: str | os.PathLike[str], points: NDArray[np.float32], occupancy: NDArray[np.float32], *,
              comments: list[str] = ()) -> Path:  # type: ignore[assignment]
    """Binary little-endian PLY with a ``vertex`` element of float32 ``x y z occupancy``."""
    from plyfile import PlyData, PlyElement

    rec = np.empty(points.shape[0], dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("occupancy", "<f4")])
    rec["x"], rec["y"], rec["z"] = points.T
    rec["occupancy"] = occupancy
    p = Path(path)
    _atomic(p, lambda tmp: PlyData([PlyElement.describe(rec, "vertex")], text=False, byte_order="<",
                                   comments=list(comments)).write(str(tmp)))
    return p


def write_pcd(path: str | os.PathLike[str], points: NDArray[np.float32], occupancy: NDArray[np.float32]) -> Path:
    """Binary PCD (v0.7) with float32 fields ``x y z occupancy``."""
    from pypcd4 import Encoding, PointCloud

    cloud = PointCloud.from_points(np.column_stack([points, occupancy]).astype(np.float32),
                                   ("x", "y", "z", "occupancy"), (np.float32,) * 4)
    p = Path(path)
    _atomic(p, lambda tmp: cloud.save(tmp, encoding=Encoding.BINARY))
    return p


def write_bt(path: str | os.PathLike[str], voxels: NDArray[np.int64], *, resolution_m: float) -> Path:
    """An OctoMap ``.bt`` with the voxels ``floor(p / resolution_m) = voxels`` marked occupied."""
    try:
        import pyoctomap
    except ImportError as exc:  # pragma: no cover - the peers extra is in dev
        raise ValueError("OctoMap export needs pyoctomap: pip install 'bvm[peers]'") from exc
    tree = pyoctomap.OcTree(float(resolution_m))
    centres = (voxels.astype(np.float64) + 0.5) * resolution_m
    for c in centres:
        tree.updateNode(c, True)
    tree.updateInnerOccupancy()
    p = Path(path)

    def write(tmp: Path) -> None:
        if not tree.writeBinary(str(tmp)):
            raise ValueError(f"pyoctomap could not write {tmp}")

    _atomic(p, write)
    return p


def export_map(map_path: str | os.PathLike[str], out: str | os.PathLike[str], *, fmt: str, threshold: float,
               frame: str = "ros", resolution_m: float = DEFAULT_VOXEL_M) -> dict[str, object]:
    """Export a saved map (``map.h5``) to ``out`` in ``fmt`` (:data:`EXPORT_FORMATS`); returns a summary."""
    from bvm.map import BVM

    if fmt not in EXPORT_FORMATS:
        raise ValueError(f"format must be one of {EXPORT_FORMATS}, got {fmt!r}")
    bvm = BVM.load(map_path)
    spec, occ = bvm.spec, bvm.occupancy
    summary: dict[str, object] = {"map": str(map_path), "out": str(out), "format": fmt, "frame": frame,
                                  "threshold": threshold}
    if fmt == "bt":
        vox = cell_voxels(spec, occ, threshold=threshold, resolution_m=resolution_m, frame=frame)
        write_bt(out, vox, resolution_m=resolution_m)
        summary.update(voxels=int(vox.shape[0]), resolution_m=resolution_m,
                       cells=int(np.count_nonzero(occ > threshold)))
        return summary
    pts, p = occupied_points(spec, occ, threshold=threshold, frame=frame)
    if fmt == "ply":
        write_ply(out, pts, p, comments=_header_comments(spec, threshold, frame))
    else:
        write_pcd(out, pts, p)
    summary["points"] = int(pts.shape[0])
    return summary


def _atomic(path: Path, write: "object") -> None:
    """Write through ``<path>.partial`` and move into place, so ``path`` is never half written."""
    tmp = path.with_name(path.name + ".partial" + path.suffix)
    try:
        write(tmp)  # type: ignore[operator]
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
