"""Map export (issue 16): PLY / PCD read back with standard readers give the same points and occupancy;
the OctoMap .bt loads in pyoctomap with the same occupied voxels."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from bvm.cli import main
from bvm.export import cell_voxels, export_map, occupied_points
from bvm.grid import GridSpec
from bvm.map import BVM

SPEC = GridSpec(n_rho=4, d_theta_deg=10.0, d_phi_deg=10.0)


@pytest.fixture(scope="module")
def saved_map(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A map with a few dozen occupied cells (a wall ahead) and a few empty ones, saved as map.h5."""
    rng = np.random.default_rng(5)
    bvm = BVM(SPEC)
    L = np.ones((2, *SPEC.shape), np.float32)
    L[1, 2, 16:21, 8:11] = 4.0  # occupied: a patch ahead at the third distance
    L[0, 0, 16:21, 8:11] = 4.0  # free in front of it
    L[1, 3, rng.integers(0, 36, 5), rng.integers(0, 18, 5)] = 3.0
    for _ in range(3):
        bvm.step(L)
    path = tmp_path_factory.mktemp("map") / "map.h5"
    bvm.save(path)
    return path


def _occ(path: Path) -> np.ndarray:
    return BVM.load(path).occupancy


def test_points_are_the_occupied_cell_centres(saved_map: Path) -> None:
    occ = _occ(saved_map)
    pts, p = occupied_points(SPEC, occ, threshold=0.5, frame="bvm")
    idx = np.argwhere(occ > 0.5)
    assert pts.shape == (idx.shape[0], 3) and idx.shape[0] >= 15
    # an independent reference: eq. 1-2 centres, X = rho cos(phi) sin(theta), Y = -rho sin(phi), Z = rho cos(phi) cos(theta)
    for (i, j, k), q, pr in zip(idx, pts, p):
        rho, th, ph = SPEC.rho_centers[i], SPEC.theta_centers[j], SPEC.phi_centers[k]
        ref = [rho * math.cos(ph) * math.sin(th), -rho * math.sin(ph), rho * math.cos(ph) * math.cos(th)]
        np.testing.assert_allclose(q, ref, rtol=1e-6, atol=1e-6)
        assert pr == occ[i, j, k]
    ros, _ = occupied_points(SPEC, occ, threshold=0.5, frame="ros")
    np.testing.assert_array_equal(ros, np.column_stack([pts[:, 2], -pts[:, 0], -pts[:, 1]]))


def test_ply_reads_back_with_plyfile_and_trimesh(saved_map: Path, tmp_path: Path) -> None:
    from plyfile import PlyData
    import trimesh

    out = tmp_path / "map.ply"
    summary = export_map(saved_map, out, fmt="ply", threshold=0.5)
    pts, p = occupied_points(SPEC, _occ(saved_map), threshold=0.5)
    v = PlyData.read(str(out))["vertex"]
    np.testing.assert_array_equal(np.column_stack([v["x"], v["y"], v["z"]]), pts)
    np.testing.assert_array_equal(v["occupancy"], p)
    cloud = trimesh.load(out)
    np.testing.assert_allclose(cloud.vertices, pts, rtol=0, atol=1e-7)
    assert summary["points"] == len(pts)


def _read_pcd_reference(path: Path) -> tuple[list[str], np.ndarray]:
    """PCD v0.7 binary, read by hand from the format's description (header lines, then packed float32)."""
    raw = path.read_bytes()
    header, fields, n = {}, [], 0
    pos = 0
    while True:
        end = raw.index(b"\n", pos)
        line = raw[pos:end].decode()
        pos = end + 1
        key, *vals = line.split()
        header[key] = vals
        if key == "DATA":
            break
    fields, n = header["FIELDS"], int(header["POINTS"][0])
    assert header["DATA"] == ["binary"] and header["TYPE"] == ["F"] * len(fields) and header["SIZE"] == ["4"] * len(fields)
    return fields, np.frombuffer(raw[pos: pos + 4 * len(fields) * n], "<f4").reshape(n, len(fields))


def test_pcd_reads_back_with_pypcd4_and_by_hand(saved_map: Path, tmp_path: Path) -> None:
    from pypcd4 import PointCloud

    out = tmp_path / "map.pcd"
    export_map(saved_map, out, fmt="pcd", threshold=0.5)
    pts, p = occupied_points(SPEC, _occ(saved_map), threshold=0.5)
    pc = PointCloud.from_path(out)
    assert tuple(pc.fields) == ("x", "y", "z", "occupancy")
    np.testing.assert_array_equal(pc.numpy(("x", "y", "z")), pts)
    np.testing.assert_array_equal(pc.numpy(("occupancy",)).ravel(), p)
    fields, data = _read_pcd_reference(out)
    assert fields == ["x", "y", "z", "occupancy"]
    np.testing.assert_array_equal(data, np.column_stack([pts, p]))


def test_bt_loads_in_pyoctomap_with_the_same_voxels(saved_map: Path, tmp_path: Path) -> None:
    pyoctomap = pytest.importorskip("pyoctomap")
    out = tmp_path / "map.bt"
    res = 0.05
    summary = export_map(saved_map, out, fmt="bt", threshold=0.5, resolution_m=res)
    vox = cell_voxels(SPEC, _occ(saved_map), threshold=0.5, resolution_m=res)
    assert summary["voxels"] == len(vox) > 100
    tree = pyoctomap.OcTree(str(out).encode())
    assert tree.getResolution() == pytest.approx(res)
    for c in (vox + 0.5) * res:
        node = tree.search(c)
        assert node is not None and tree.isNodeOccupied(node)
    # and nothing else: the occupied leaves (pruned ones cover 8^d voxels) add up to the same volume
    occupied = 0.0
    for leaf in tree.begin_leafs():
        node = tree.search(np.array(leaf.getCoordinate()))
        if tree.isNodeOccupied(node):
            occupied += leaf.getSize() ** 3
    assert occupied == pytest.approx(len(vox) * res**3, rel=1e-6)


def test_cell_voxels_cover_the_cell() -> None:
    """One cell, a dense random sample of points inside it (the reference): every sampled point's voxel is
    among the exported ones but for slivers (> 99.5 % of the volume), and every exported voxel holds points
    of the cell."""
    occ = np.zeros(SPEC.shape, np.float32)
    occ[1, 20, 9] = 0.9
    res = 0.05
    vox = {tuple(v) for v in cell_voxels(SPEC, occ, threshold=0.5, resolution_m=res, frame="bvm")}
    rng = np.random.default_rng(0)
    r0, r1 = SPEC.rho_edges[1:3]
    t0, p0 = SPEC.theta_edges[20], SPEC.phi_edges[9]
    n = 200_000
    rho = np.cbrt(rng.uniform(r0**3, r1**3, n))
    th = t0 + SPEC.d_theta * rng.uniform(size=n)
    ph = np.arcsin(rng.uniform(math.sin(p0), math.sin(p0 + SPEC.d_phi), n))
    P = np.column_stack([rho * np.cos(ph) * np.sin(th), -rho * np.sin(ph), rho * np.cos(ph) * np.cos(th)])
    keys = [tuple(k) for k in np.floor(P / res).astype(np.int64)]
    covered = np.mean([k in vox for k in keys])
    assert covered > 0.995
    assert vox <= set(keys)


def test_export_cli(saved_map: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["export", str(saved_map), "--format", "ply", "--out", str(tmp_path / "m.ply"), "--frame", "bvm"])
    assert rc == 0 and json.loads(capsys.readouterr().out)["frame"] == "bvm"
    assert (tmp_path / "m.ply").is_file()
    rc = main(["export", str(tmp_path / "none.h5"), "--format", "pcd"])
    assert rc == 2 and "not found" in capsys.readouterr().err
    rc = main(["export", str(saved_map), "--format", "ply", "--threshold", "1.5"])
    assert rc == 2 and "threshold must be a probability" in capsys.readouterr().err
