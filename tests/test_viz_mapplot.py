"""Fig. 11-style 3-D renderings: cell selection, head sketch, gaze arrow, views, files, bad input."""

import math

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from mpl_toolkits.mplot3d import proj3d

from bvm.geometry import angles_to_direction, head_rotation
from bvm.grid import GridSpec
from bvm.viz import MapSnapshot, VizConfig, plot_map_3d, plot_map_grid, plot_map_sequence
from bvm.viz.mapplot import (LABEL_AUDIO, LABEL_CELLS, LABEL_GAZE, LABEL_HEAD, LABEL_TRUTH, look_azimuth, marker_sizes,
                              resolve_view)
from bvm.viz.scene import cell_near_faces, head_sketch_segments, select_occupied, to_plot_coords

SPEC = GridSpec(n_rho=4, d_theta_deg=10.0, d_phi_deg=10.0)  # 4 x 36 x 18 = 2592 cells
#: Markers at the cell centres: their positions can be read back from the scatter.
MARKERS = VizConfig(cell_style="markers")


def random_map(seed=0, spec=SPEC):
    rng = np.random.default_rng(seed)
    return rng.uniform(0.0, 1.0, spec.shape).astype(np.float32)


def speaker_map(theta_deg=-41.0, phi_deg=0.0, rho_m=1.6, spec=SPEC):
    """An empty map with one occupied cell at (rho, theta, phi)."""
    occ = np.full(spec.shape, 0.05, dtype=np.float32)
    idx, inside = spec.spherical_to_index(rho_m, math.radians(theta_deg), math.radians(phi_deg))
    assert inside[0]
    occ[tuple(idx[0])] = 0.95
    return occ


def scatter_of(ax):
    (coll,) = [c for c in ax.collections if c.get_label() == LABEL_CELLS]
    return coll


def line(ax, label):
    (ln,) = [ln for ln in ax.get_lines() if ln.get_label() == label]
    return np.array(ln.get_data_3d()).T  # (n, 3) plot coordinates


# ----------------------------------------------------------------------------- pure core

def test_select_occupied_matches_brute_force():
    occ = random_map(1)
    cells = select_occupied(SPEC, occ, threshold=0.7, max_points=10**6)
    centres = SPEC.cell_centers_cartesian()
    volumes = SPEC.cell_volumes()
    expected = [(i, j, k) for i in range(SPEC.n_rho) for j in range(SPEC.n_theta) for k in range(SPEC.n_phi)
                if occ[i, j, k] > 0.7]
    assert cells.n_above == cells.n_shown == len(expected)
    np.testing.assert_array_equal(cells.index, np.array(expected))
    for row, (i, j, k) in enumerate(expected):
        np.testing.assert_allclose(cells.positions_m[row], centres[:, i, j, k], atol=1e-12)
        assert cells.volume_m3[row] == pytest.approx(volumes[i, j, k], rel=1e-12)
        assert cells.occupancy[row] == occ[i, j, k]


def test_select_occupied_cap_keeps_most_probable_with_index_ties():
    occ = np.zeros(SPEC.shape, dtype=np.float32)
    flat = occ.ravel()
    flat[[5, 50, 500, 900, 1000]] = [0.6, 0.9, 0.9, 0.7, 0.95]
    cells = select_occupied(SPEC, occ, threshold=0.5, max_points=3)
    assert cells.n_above == 5 and cells.n_shown == 3
    kept = np.ravel_multi_index(cells.index.T, SPEC.shape)
    np.testing.assert_array_equal(kept, [50, 500, 1000])
    # A tie at the cap boundary goes to the lower flat index.
    cells = select_occupied(SPEC, occ, threshold=0.5, max_points=2)
    np.testing.assert_array_equal(np.ravel_multi_index(cells.index.T, SPEC.shape), [50, 1000])


def test_head_sketch_follows_the_pose():
    cfg = VizConfig()
    R = head_rotation(math.radians(60.0), math.radians(-20.0))
    seg0 = head_sketch_segments(np.eye(3), head_size_m=cfg.head_size_m, camera_baseline_m=0.2, camera_size_m=0.04)
    seg = head_sketch_segments(R, head_size_m=cfg.head_size_m, camera_baseline_m=0.2, camera_size_m=0.04)
    np.testing.assert_allclose(seg["head"], seg0["head"] @ R.T, atol=1e-12)
    # Camera cubes: centres at x = -+0.1 m on the front face (z = depth/2), pushed forward by half a cube.
    centres = seg0["cameras"].reshape(2, 12, 2, 3).mean(axis=(1, 2))
    np.testing.assert_allclose(centres, [[-0.1, 0, cfg.head_size_m[2] / 2 + 0.02], [0.1, 0, cfg.head_size_m[2] / 2 + 0.02]],
                               atol=1e-12)
    np.testing.assert_allclose(seg["cameras"].reshape(2, 12, 2, 3).mean(axis=(1, 2)), centres @ R.T, atol=1e-12)


def test_marker_area_follows_volume():
    cfg = VizConfig(marker_size_pt2=20.0, min_marker_fraction=0.05)
    s = marker_sizes([27.0, 1.0, 1e-6], 27.0, cfg)
    np.testing.assert_allclose(s, [20.0, 20.0 / 9.0, 1.0])


# ----------------------------------------------------------------------------- figures

def test_scatter_has_one_point_per_cell_above_threshold(tmp_path):
    occ = random_map(2)
    fig = plot_map_3d(SPEC, occ, threshold=0.8, head_pose=np.eye(3), title="random", config=MARKERS)
    ax = fig.axes[0]
    coll = scatter_of(ax)
    n_expected = int(np.count_nonzero(occ > 0.8))
    xs, ys, zs = coll._offsets3d
    assert len(xs) == n_expected
    # Colours carry the occupancy values, positions are the plot-frame cell centres.
    cells = select_occupied(SPEC, occ, threshold=0.8, max_points=10**6)
    np.testing.assert_allclose(np.asarray(coll.get_array()), cells.occupancy)
    np.testing.assert_allclose(np.stack([xs, ys, zs], axis=1), to_plot_coords(cells.positions_m), atol=1e-9)
    assert ax.get_title() == "random" and any(f"{n_expected} cells > 0.8" in t.get_text() for t in ax.texts)
    out = tmp_path / "map.png"
    fig.savefig(out)
    assert out.stat().st_size > 10_000 and out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cap_is_reported_in_title():
    occ = random_map(3)
    fig = plot_map_3d(SPEC, occ, head_pose=np.eye(3), config=VizConfig(max_points=100))
    ax = fig.axes[0]
    assert len(scatter_of(ax).get_facecolor()) == 100  # one face per drawn cell
    assert f"100 of {np.count_nonzero(occ > 0.5)} cells" in ax.get_title()


def test_faces_are_the_cells_near_faces_at_their_true_geometry():
    occ = random_map(5)
    cells = select_occupied(SPEC, occ, threshold=0.9, max_points=10**6)
    faces = cell_near_faces(SPEC, cells.index)
    assert faces.shape == (cells.n_shown, 4, 3)
    r = np.linalg.norm(faces, axis=2)
    np.testing.assert_allclose(r, np.broadcast_to(SPEC.rho_edges[cells.index[:, 0]][:, None], r.shape), rtol=1e-12)
    th = np.arctan2(faces[..., 0], faces[..., 2])
    ph = np.arcsin(-faces[..., 1] / r)
    lo_t, hi_t = SPEC.theta_edges[cells.index[:, 1]], SPEC.theta_edges[cells.index[:, 1] + 1]
    lo_p, hi_p = SPEC.phi_edges[cells.index[:, 2]], SPEC.phi_edges[cells.index[:, 2] + 1]
    wrap = lambda a, ref: ref + np.angle(np.exp(1j * (a - ref)))  # noqa: E731
    on_t = np.isclose(wrap(th, lo_t[:, None]), lo_t[:, None]) | np.isclose(wrap(th, hi_t[:, None]), hi_t[:, None])
    on_p = np.isclose(ph, lo_p[:, None]) | np.isclose(ph, hi_p[:, None])
    pole = np.isclose(np.abs(ph), np.pi / 2)  # at a pole the azimuth is undefined
    assert np.all(on_t | pole) and np.all(on_p)
    fig = plot_map_3d(SPEC, occ, threshold=0.9, head_pose=np.eye(3))
    assert len(scatter_of(fig.axes[0]).get_facecolor()) == cells.n_shown


def test_cutaway_keeps_the_cells_facing_the_view_and_outlines_and_inset_are_drawn():
    occ = np.full(SPEC.shape, 0.05, np.float32)
    occ[1, :, 9] = 0.95  # a ring of cells all around the head
    outlines = np.array([[[-1.0, 0.0, 1.0], [-1.0, -1.0, 1.0]]])
    cfg = VizConfig(cutaway_deg=40.0, top_inset=True)
    fig = plot_map_3d(SPEC, occ, head_pose=np.eye(3), view="front", outlines=outlines, config=cfg)
    ax = fig.axes[0]
    assert look_azimuth(resolve_view("front")) == pytest.approx(0.0, abs=1e-12)
    keep = np.abs(np.degrees(SPEC.theta_centers)) <= 40.0
    assert len(scatter_of(ax).get_facecolor()) == int(keep.sum())
    np.testing.assert_allclose(line(ax, LABEL_TRUTH)[:2], to_plot_coords(outlines[0]))
    assert [a for a in ax.child_axes if a.get_title() == "top view"]


@pytest.mark.parametrize("pan_deg, tilt_deg", [(0.0, 0.0), (-41.0, -5.0), (120.0, 30.0), (-170.0, 60.0)])
def test_gaze_arrow_points_along_the_head_forward_axis(pan_deg, tilt_deg):
    R = head_rotation(math.radians(pan_deg), math.radians(tilt_deg))
    cfg = VizConfig(gaze_length_m=1.3)
    fig = plot_map_3d(SPEC, speaker_map(), head_pose=R, config=cfg)
    shaft = line(fig.axes[0], LABEL_GAZE)
    np.testing.assert_allclose(shaft[0], [0, 0, 0], atol=1e-12)
    expected = to_plot_coords(angles_to_direction(math.radians(pan_deg), math.radians(tilt_deg)))
    np.testing.assert_allclose(shaft[1], 1.3 * expected, atol=1e-9)
    # Plot frame is (X, Z, -Y): a tilt up raises the arrow tip.
    assert np.sign(shaft[1][2]) == np.sign(tilt_deg) or tilt_deg == 0.0


def test_explicit_gaze_and_audio_direction_are_drawn():
    gaze = (math.radians(30.0), math.radians(10.0))
    audio = (math.radians(-41.0), 0.0)
    cfg = VizConfig()
    fig = plot_map_3d(SPEC, speaker_map(), head_pose=np.eye(3), gaze=gaze, audio_direction=audio, config=cfg)
    ax = fig.axes[0]
    np.testing.assert_allclose(line(ax, LABEL_GAZE)[1], cfg.gaze_length_m * to_plot_coords(angles_to_direction(*gaze)),
                               atol=1e-9)
    tip = line(ax, LABEL_AUDIO)[1]
    np.testing.assert_allclose(tip, cfg.audio_length_m * to_plot_coords(angles_to_direction(*audio)), atol=1e-9)
    assert tip[0] < 0  # -41 deg azimuth is to the left (negative X)
    assert line(ax, LABEL_HEAD).shape[0] == 12 * 3  # 12 box edges, NaN-separated


def _screen_x_y(fig, ax, point_plot):
    FigureCanvasAgg(fig).draw()
    x, y, _ = proj3d.proj_transform(*point_plot, ax.get_proj())
    return ax.transData.transform((x, y))


@pytest.mark.parametrize("view", ["front", "top"])
def test_speaker_at_minus_41_deg_appears_on_the_left(view):
    occ = speaker_map(-41.0)
    fig = plot_map_3d(SPEC, occ, head_pose=np.eye(3), view=view, config=MARKERS)
    ax = fig.axes[0]
    speaker = np.asarray(scatter_of(ax)._offsets3d)[:, 0]
    sx, _ = _screen_x_y(fig, ax, speaker)
    ox, _ = _screen_x_y(fig, ax, (0.0, 0.0, 0.0))
    assert sx < ox - 20  # pixels left of the head


def test_named_views_put_forward_and_up_where_people_expect():
    fig = plot_map_3d(SPEC, speaker_map(0.0), head_pose=np.eye(3), view="top")
    ax = fig.axes[0]
    o = _screen_x_y(fig, ax, (0.0, 0.0, 0.0))
    fwd = _screen_x_y(fig, ax, (0.0, 2.0, 0.0))  # plot axes (X, Z, -Y): +Z forward
    assert fwd[1] > o[1] + 20 and abs(fwd[0] - o[0]) < 5  # forward is up on the page
    fig = plot_map_3d(SPEC, speaker_map(0.0), head_pose=np.eye(3), view="side")
    ax = fig.axes[0]
    o = _screen_x_y(fig, ax, (0.0, 0.0, 0.0))
    assert _screen_x_y(fig, ax, (0.0, 2.0, 0.0))[0] > o[0] + 20  # forward to the right
    assert _screen_x_y(fig, ax, (0.0, 0.0, 2.0))[1] > o[1] + 20  # up is up
    assert resolve_view((10, 20)) == (10.0, 20.0)


def test_draw_into_existing_axes():
    fig = Figure()
    ax = fig.add_subplot(projection="3d")
    assert plot_map_3d(SPEC, speaker_map(), head_pose=np.eye(3), ax=ax) is fig
    assert len(fig.axes) == 1  # no colour bar added to a caller's figure


def test_map_grid_and_sequence(tmp_path):
    occ_a, occ_b = speaker_map(-41.0), random_map(4)
    R = head_rotation(math.radians(-41.0), 0.0)
    out = tmp_path / "fig11.png"
    rows = {"audio": [(1.6, occ_a, R), MapSnapshot(10.0, occ_b, np.eye(3), audio_direction=(-0.7, 0.0))],
            "fused": [(1.6, occ_b, R), (10.0, occ_a, np.eye(3))]}
    fig = plot_map_grid(SPEC, rows, threshold=0.6, out=out)
    panels = [ax for ax in fig.axes if ax.name == "3d"]
    assert len(panels) == 4
    assert panels[1].get_title() == "t = 10.0 s"
    assert [t.get_text() for t in fig.texts] == ["audio", "fused"]  # row labels, left of the rows
    assert len(scatter_of(panels[2]).get_facecolor()) == np.count_nonzero(occ_b > 0.6)
    assert out.stat().st_size > 10_000
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert LABEL_AUDIO in labels  # drawn in one panel only, still in the legend
    fig = plot_map_sequence(SPEC, [(0.0, occ_a, R), (5.0, occ_a, R), (9.5, occ_a, R)], label="vision")
    assert [ax.get_title() for ax in fig.axes if ax.name == "3d"] == ["t = 0.0 s", "t = 5.0 s", "t = 9.5 s"]
    assert [t.get_text() for t in fig.texts] == ["vision"]


# ----------------------------------------------------------------------------- bad input

@pytest.mark.parametrize("bad, err, match", [
    (np.zeros((4, 36, 17), np.float32), ValueError, "grid's shape"),
    (np.full(SPEC.shape, np.nan, np.float32), ValueError, "NaN"),
    (np.full(SPEC.shape, 1.5, np.float32), ValueError, r"\[0, 1\]"),
    (np.full(SPEC.shape, "a"), TypeError, "numeric"),
])
def test_bad_occupancy_is_refused(bad, err, match):
    with pytest.raises(err, match=match):
        plot_map_3d(SPEC, bad, head_pose=np.eye(3))


def test_bad_options_are_refused():
    occ = speaker_map()
    with pytest.raises(ValueError, match="unknown view 'back'"):
        plot_map_3d(SPEC, occ, head_pose=np.eye(3), view="back")
    with pytest.raises(ValueError, match="elev_deg"):
        plot_map_3d(SPEC, occ, head_pose=np.eye(3), view=(1.0, 2.0, 3.0))
    with pytest.raises(ValueError, match="3x3"):
        plot_map_3d(SPEC, occ, head_pose=np.eye(4))
    with pytest.raises(ValueError, match="proper rotation"):
        plot_map_3d(SPEC, occ, head_pose=2 * np.eye(3))
    with pytest.raises(ValueError, match="gaze"):
        plot_map_3d(SPEC, occ, head_pose=np.eye(3), gaze=(0.0, 2.0))
    with pytest.raises(ValueError, match="threshold"):
        plot_map_3d(SPEC, occ, head_pose=np.eye(3), threshold=1.0)
    with pytest.raises(TypeError, match="3-D axes"):
        plot_map_3d(SPEC, occ, head_pose=np.eye(3), ax=Figure().add_subplot())
    with pytest.raises(TypeError, match="GridSpec"):
        plot_map_3d(SPEC.to_dict(), occ, head_pose=np.eye(3))
    with pytest.raises(ValueError, match="same number"):
        plot_map_grid(SPEC, {"a": [(0, occ, np.eye(3))], "b": [(0, occ, np.eye(3))] * 2})
    with pytest.raises(TypeError, match="snapshot"):
        plot_map_sequence(SPEC, [occ])
    with pytest.raises(ValueError, match="max_points"):
        VizConfig(max_points=0)
    with pytest.raises(ValueError, match="unknown VizConfig keys"):
        VizConfig.from_dict({"max_pts": 3})
