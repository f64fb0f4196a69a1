"""The figures and the viewer export fed by a real BVM (the contract of docs/design.md)."""

import math

import numpy as np
import pytest

from bvm.geometry import head_rotation
from bvm.grid import GridSpec
from bvm.map import BVM
from bvm.viz import plot_map_3d, plot_panorama

SPEC = GridSpec(n_rho=4, d_theta_deg=10.0, d_phi_deg=10.0)


def observed_map():
    """A BVM updated three times with a detection along -41 deg azimuth, 1.6 m."""
    bvm = BVM(SPEC)
    lik = np.ones((2, *SPEC.shape), dtype=np.float32)
    idx, _ = SPEC.spherical_to_index(1.6, math.radians(-41.0), 0.01)
    i, j, k = idx[0]
    lik[1, i, j, k] = 9.0  # P(Z | O=1) / P(Z | O=0) = 9
    lik[0, :i, j, k] = 3.0  # free space in front of it
    for _ in range(3):
        bvm.update(lik)
    return bvm, (i, j, k)


def test_bvm_occupancy_and_entropy_render(tmp_path):
    bvm, (i, j, k) = observed_map()
    occ = bvm.occupancy
    assert occ[i, j, k] > 0.9
    fig = plot_map_3d(SPEC, occ, head_pose=head_rotation(math.radians(-41.0), 0.0))
    (cells,) = [c for c in fig.axes[0].collections if c.get_label() == "occupied cells"]
    assert len(cells.get_facecolor()) == np.count_nonzero(occ > 0.5) == 1
    fig.savefig(tmp_path / "bvm.png")
    fig = plot_panorama(SPEC, occ, entropy=bvm.entropy(), gaze=(math.radians(-41.0), 0.0))
    assert fig.axes[1].images[0].get_array().shape == (SPEC.n_phi, SPEC.n_theta)


def test_bvm_frames_export(tmp_path):
    viewer = pytest.importorskip("bvm.viewer")
    pytest.importorskip("rerun")
    bvm, _ = observed_map()
    frames = [viewer.ViewerFrame(0.1 * n, bvm.occupancy, np.eye(3), metrics={"information_gain": 0.0})
              for n in range(2)]
    path = viewer.export_rerun(tmp_path / "bvm.rrd", frames, spec=SPEC)
    assert {k: v.shape for k, v in viewer.read_rerun_points(path).items()} == {0: (1, 3), 1: (1, 3)}
