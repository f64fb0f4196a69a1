"""Fig. 11-style 3-D renderings of the BVM: occupied cells, the head sketch and its gaze arrow.

Figures are built with ``matplotlib.figure.Figure`` (no pyplot state, no display), so they work
headless with the Agg backend; save them with ``fig.savefig(path)``.

Plot axes are (X right, Z forward, -Y up) in metres (see :func:`bvm.viz.scene.to_plot_coords`).
Named views (elevation, azimuth of Matplotlib's camera, degrees):

- ``"front"`` (20, -90): the camera stands behind and slightly above the head, looking along +Z
  the way the head does, so Z points outward into the scene and negative azimuths (the head's
  left, e.g. the paper's speaker at -41 deg) appear on the LEFT of the panel, as in Fig. 11.
- ``"top"`` (90, -90): looking down, forward (+Z) at the top of the panel, right on the right.
- ``"side"`` (0, 0): from the head's right, forward to the right of the panel, up on top.

Any ``(elev_deg, azim_deg)`` pair is accepted too.

>>> from bvm.grid import GridSpec
>>> from bvm.geometry import head_rotation
>>> spec = GridSpec(n_rho=2, d_theta_deg=30.0, d_phi_deg=30.0)
>>> occ = np.zeros(spec.shape, dtype=np.float32); occ[0, 4, 3] = 0.8
>>> fig = plot_map_3d(spec, occ, head_pose=head_rotation(0.0, 0.0))
>>> len(fig.axes)                     # the 3-D panel and its colour bar
2
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from matplotlib import colormaps
from matplotlib.axes import Axes
from matplotlib.colors import Normalize
from matplotlib.figure import Figure
from mpl_toolkits.mplot3d import Axes3D
from mpl_toolkits.mplot3d.art3d import Poly3DCollection
from numpy.typing import ArrayLike, NDArray

from bvm.geometry import angles_to_direction
from bvm.grid import GridSpec
from bvm.viz.config import OCCUPIED_THRESHOLD, VizConfig
from bvm.viz.scene import (
    arrow_segments,
    cell_near_faces,
    check_direction,
    check_segments,
    check_rotation,
    check_volume,
    gaze_vector,
    head_sketch_segments,
    select_occupied,
    to_plot_coords,
)

__all__ = ["VIEWS", "MapSnapshot", "resolve_view", "plot_map_3d", "plot_map_sequence", "plot_map_grid",
           "marker_sizes"]

#: Named camera views: name -> (elevation_deg, azimuth_deg) of Matplotlib's 3-D camera.
VIEWS: dict[str, tuple[float, float]] = {"front": (20.0, -90.0), "top": (90.0, -90.0), "side": (0.0, 0.0)}

#: Artist labels (``artist.get_label()``), so that callers and tests can find what was drawn.
LABEL_CELLS = "occupied cells"
LABEL_GAZE = "gaze"
LABEL_AUDIO = "auditory direction of interest"
LABEL_HEAD = "head"
LABEL_CAMERAS = "cameras"
LABEL_TRUTH = "true objects (outlines)"

#: Zoom of the 3-D box inside its panel (Matplotlib's default leaves wide margins).
BOX_ZOOM = 1.05
#: Drawing order: cells first, then the head sketch and the arrows on top.
ZORDER_CELLS, ZORDER_SKETCH = 1, 5

GAZE_COLOR = "tab:red"
AUDIO_COLOR = "tab:orange"
HEAD_COLOR = "0.15"
CAMERA_COLOR = "tab:blue"
TRUTH_COLOR = "0.35"
#: Where the top-down inset sits in its 3-D panel (axes fraction: x0, y0, width, height).
INSET_BOUNDS = (-0.02, 0.52, 0.34, 0.34)


@dataclass(frozen=True)
class MapSnapshot:
    """One map state to render.

    ``t_s`` seconds since the start; ``occupancy`` P(O=1) of shape ``spec.shape``; ``R_EH`` the
    head pose (3x3); ``gaze`` and ``audio_direction`` optional (azimuth, elevation) in radians;
    ``outlines`` optional ``(n, 2, 3)`` map-frame line segments of the true objects (metres),
    drawn for comparison (e.g. ``Scene.outline_segments`` of the simulator).
    """

    t_s: float
    occupancy: NDArray[np.float32]
    R_EH: NDArray[np.float64]
    gaze: tuple[float, float] | None = None
    audio_direction: tuple[float, float] | None = None
    outlines: NDArray[np.float64] | None = None


def _as_snapshot(item: object) -> MapSnapshot:
    if isinstance(item, MapSnapshot):
        return item
    if isinstance(item, (tuple, list)) and len(item) == 3:
        t_s, occ, R = item
        return MapSnapshot(float(t_s), occ, R)  # type: ignore[arg-type]
    raise TypeError("each snapshot must be a MapSnapshot or a (t_s, occupancy, R_EH) tuple, "
                    f"got {type(item).__name__}")


def resolve_view(view: str | tuple[float, float]) -> tuple[float, float]:
    """``(elev_deg, azim_deg)`` of a named view or an explicit pair.

    >>> resolve_view("top")
    (90.0, -90.0)
    """
    if isinstance(view, str):
        if view not in VIEWS:
            raise ValueError(f"unknown view {view!r}; use one of {sorted(VIEWS)} or an (elev_deg, azim_deg) pair")
        return VIEWS[view]
    try:
        elev, azim = (float(v) for v in view)
    except (TypeError, ValueError):
        raise ValueError(f"view must be one of {sorted(VIEWS)} or an (elev_deg, azim_deg) pair, got {view!r}") from None
    if not (np.isfinite(elev) and np.isfinite(azim)):
        raise ValueError(f"view angles must be finite degrees, got {(elev, azim)}")
    return elev, azim


def marker_sizes(volume_m3: ArrayLike, max_volume_m3: float, config: VizConfig) -> NDArray[np.float64]:
    """Marker areas (points^2): ``s = s_max * (V / V_max)^(2/3)``, floored at ``min_marker_fraction * s_max``.

    >>> marker_sizes([8.0, 1.0], 8.0, VizConfig(marker_size_pt2=10.0, min_marker_fraction=0.1)).tolist()
    [10.0, 2.5]
    """
    v = np.asarray(volume_m3, dtype=np.float64) / float(max_volume_m3)
    return config.marker_size_pt2 * np.maximum(v ** (2.0 / 3.0), config.min_marker_fraction)


def _draw_segments(ax: Axes3D, segments: NDArray[np.float64], *, color: str, label: str, lw: float) -> None:
    """Draw ``(n, 2, 3)`` map-frame segments as one broken polyline (NaN separators)."""
    pts = to_plot_coords(segments)
    n = pts.shape[0]
    line = np.full((n, 3, 3), np.nan)
    line[:, :2] = pts
    line = line.reshape(-1, 3)
    ax.plot(line[:, 0], line[:, 1], line[:, 2], color=color, lw=lw, label=label, zorder=ZORDER_SKETCH)


def _draw_arrow(ax: Axes3D, direction: NDArray[np.float64], *, length_m: float, color: str, label: str,
                linestyle: str) -> None:
    shaft, barbs = arrow_segments(direction, length_m=length_m)
    s = to_plot_coords(shaft)
    ax.plot(s[:, 0], s[:, 1], s[:, 2], color=color, lw=2.2, linestyle=linestyle, label=label,
            zorder=ZORDER_SKETCH)
    for barb in to_plot_coords(barbs):
        ax.plot(barb[:, 0], barb[:, 1], barb[:, 2], color=color, lw=2.2, zorder=ZORDER_SKETCH)


def _setup_axes(ax: Axes3D, spec: GridSpec, view: tuple[float, float]) -> None:
    lim = spec.rho_max
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.set_zlim(-lim, lim)
    ax.set_box_aspect((1.0, 1.0, 1.0), zoom=BOX_ZOOM)
    # The head, its gaze and the auditory arrow sit at the centre of the map; draw them above the
    # cells instead of letting Matplotlib sort whole artists by mean depth (which hides them).
    ax.computed_zorder = False
    ax.set_xlabel("X, right (m)", fontsize=8, labelpad=-4)
    ax.set_ylabel("Z, forward (m)", fontsize=8, labelpad=-4)
    ax.set_zlabel("-Y, up (m)", fontsize=8, labelpad=-4)
    ax.tick_params(labelsize=6, pad=-2)
    ax.view_init(elev=view[0], azim=view[1])


def look_azimuth(view: tuple[float, float]) -> float:
    """Map-frame azimuth (radians) the 3-D camera of ``(elev_deg, azim_deg)`` looks toward.

    Matplotlib's camera sits at plot azimuth ``azim`` (plot x = X, y = Z) and looks at the
    centre, i.e. along ``-(cos azim, sin azim)`` in (X, Z).

    >>> abs(round(float(np.degrees(look_azimuth(VIEWS["front"]))), 6))
    0.0
    """
    a = np.radians(view[1])
    return float(np.arctan2(-np.cos(a), -np.sin(a)))


def _in_cutaway(spec: GridSpec, index: NDArray[np.int64], view: tuple[float, float], cutaway_deg: float | None
                ) -> NDArray[np.bool_]:
    if cutaway_deg is None:
        return np.ones(index.shape[0], dtype=bool)
    d = np.angle(np.exp(1j * (spec.theta_centers[index[:, 1]] - look_azimuth(view))))
    return np.abs(d) <= np.radians(cutaway_deg)


def _draw_cells(ax: Axes3D, spec: GridSpec, cells, keep: NDArray[np.bool_], *, config: VizConfig,
                norm: Normalize) -> object:
    occ = cells.occupancy[keep]
    if config.cell_style == "faces":
        faces = to_plot_coords(cell_near_faces(spec, cells.index[keep]))
        coll = Poly3DCollection(list(faces), facecolors=colormaps[config.cmap](norm(occ)), edgecolors="none",
                                linewidths=0.0, label=LABEL_CELLS, zorder=ZORDER_CELLS)
        coll.set_array(occ)  # for the colour bar
        coll.set_cmap(config.cmap)
        coll.set_norm(norm)
        ax.add_collection3d(coll)
        return coll
    pts = to_plot_coords(cells.positions_m[keep])
    sizes = marker_sizes(cells.volume_m3[keep], float(spec.cell_volumes().max()), config)
    return ax.scatter(pts[:, 0], pts[:, 1], pts[:, 2], c=occ, cmap=config.cmap, norm=norm,
                      s=sizes, marker="s", linewidths=0, depthshade=False, label=LABEL_CELLS,
                      zorder=ZORDER_CELLS)


def _draw_inset(ax: Axes3D, spec: GridSpec, snap: MapSnapshot, cells, *, config: VizConfig, norm: Normalize) -> Axes:
    """Top-down view (X right, Z forward up the inset): cell centres, true outlines, head and gaze."""
    ins = ax.inset_axes(INSET_BOUNDS)
    lim = spec.rho_max
    if snap.outlines is not None and len(snap.outlines):
        seg = snap.outlines
        xs = np.full((seg.shape[0], 3), np.nan)
        zs = np.full((seg.shape[0], 3), np.nan)
        xs[:, :2], zs[:, :2] = seg[:, :, 0], seg[:, :, 2]
        ins.plot(xs.ravel(), zs.ravel(), color=TRUTH_COLOR, lw=0.6, label=LABEL_TRUTH)
    if cells.n_shown:
        p = cells.positions_m
        ins.scatter(p[:, 0], p[:, 2], c=cells.occupancy, cmap=config.cmap, norm=norm, s=1.0, linewidths=0)
    g = gaze_vector(snap.R_EH, snap.gaze) * config.gaze_length_m
    ins.plot([0.0, g[0]], [0.0, g[2]], color=GAZE_COLOR, lw=1.2)
    ins.plot([0.0], [0.0], marker="o", color=HEAD_COLOR, ms=2.5)
    ins.set_xlim(-lim, lim)
    ins.set_ylim(-lim, lim)
    ins.set_aspect("equal")
    ins.set_xticks([])
    ins.set_yticks([])
    ins.set_title("top view", fontsize=6, pad=1.5)
    ins.patch.set_alpha(0.85)
    return ins


def _draw_map(ax: Axes3D, spec: GridSpec, snap: MapSnapshot, *, threshold: float, config: VizConfig,
              norm: Normalize, view: tuple[float, float], title: str | None) -> object:
    cells = select_occupied(spec, snap.occupancy, threshold=threshold, max_points=config.max_points)
    _setup_axes(ax, spec, view)
    keep = _in_cutaway(spec, cells.index, view, config.cutaway_deg)
    mappable = _draw_cells(ax, spec, cells, keep, config=config, norm=norm)
    if snap.outlines is not None and len(snap.outlines):
        _draw_segments(ax, snap.outlines, color=TRUTH_COLOR, label=LABEL_TRUTH, lw=0.7)
    sketch = head_sketch_segments(snap.R_EH, head_size_m=config.head_size_m,
                                  camera_baseline_m=config.camera_baseline_m, camera_size_m=config.camera_size_m)
    _draw_segments(ax, sketch["head"], color=HEAD_COLOR, label=LABEL_HEAD, lw=1.2)
    _draw_segments(ax, sketch["cameras"], color=CAMERA_COLOR, label=LABEL_CAMERAS, lw=1.0)
    _draw_arrow(ax, gaze_vector(snap.R_EH, snap.gaze), length_m=config.gaze_length_m, color=GAZE_COLOR,
                label=LABEL_GAZE, linestyle="-")
    if snap.audio_direction is not None:
        theta, phi = check_direction(snap.audio_direction, "audio_direction")
        _draw_arrow(ax, angles_to_direction(theta, phi), length_m=config.audio_length_m, color=AUDIO_COLOR,
                    label=LABEL_AUDIO, linestyle="--")
    if config.top_inset:
        _draw_inset(ax, spec, snap, cells, config=config, norm=norm)
    shown = (f"{cells.n_shown} cells > {threshold:g}" if cells.n_shown == cells.n_above
             else f"{cells.n_shown} of {cells.n_above} cells > {threshold:g} (most probable)")
    if config.cutaway_deg is not None:
        shown += f"\n{int(keep.sum())} drawn (within {config.cutaway_deg:g} deg of the view)"
    if title is None:
        ax.set_title(shown, fontsize=9)
    else:
        if title:
            ax.set_title(title, fontsize=10)
        ax.text2D(0.0, 0.97, shown, transform=ax.transAxes, fontsize=6.5, color="0.3", va="top")
    return mappable


def _validate_snapshot(spec: GridSpec, snap: MapSnapshot) -> MapSnapshot:
    occ = check_volume(spec, snap.occupancy)
    R = check_rotation(snap.R_EH)
    gaze = None if snap.gaze is None else check_direction(snap.gaze, "gaze")
    audio = None if snap.audio_direction is None else check_direction(snap.audio_direction, "audio_direction")
    outlines = None if snap.outlines is None else check_segments(snap.outlines)
    if not np.isfinite(float(snap.t_s)):
        raise ValueError(f"snapshot time t_s must be finite seconds, got {snap.t_s}")
    return MapSnapshot(float(snap.t_s), occ, R, gaze, audio, outlines)


def _legend(fig: Figure, axes: Sequence[Axes3D]) -> None:
    """One figure legend with the head, gaze and (if drawn anywhere) auditory arrow entries."""
    found: dict[str, object] = {}
    for ax in axes:
        for h in ax.get_lines():
            if h.get_label() in (LABEL_HEAD, LABEL_GAZE, LABEL_AUDIO, LABEL_TRUTH):
                found.setdefault(h.get_label(), h)
    handles = [found[k] for k in (LABEL_HEAD, LABEL_GAZE, LABEL_AUDIO, LABEL_TRUTH) if k in found]
    if handles:
        fig.legend(handles=handles, labels=[h.get_label() for h in handles], loc="upper right",
                   fontsize=8, frameon=False)


def plot_map_3d(spec: GridSpec, occupancy: ArrayLike, *, threshold: float = OCCUPIED_THRESHOLD,
                head_pose: ArrayLike, gaze: tuple[float, float] | None = None,
                audio_direction: tuple[float, float] | None = None,
                outlines: ArrayLike | None = None,
                view: str | tuple[float, float] = "front", ax: Axes | None = None,
                title: str | None = None, config: VizConfig | None = None) -> Figure:
    """Render one map: cells with ``P(O=1) > threshold`` (their near faces at their true geometry,
    or markers at their centres, ``config.cell_style``), the head and its gaze.

    Parameters
    ----------
    spec : the grid. ``occupancy`` : P(O=1), shape ``spec.shape``, finite, in [0, 1].
    threshold : cells strictly above it are drawn, in [0, 1).
    head_pose : ``R_EH`` (3x3 rotation, head to map), orients the head sketch.
    gaze : (azimuth, elevation) radians of the gaze arrow; ``None`` uses the head's forward axis.
    audio_direction : (azimuth, elevation) radians of the auditory direction of interest, drawn
        as a dashed orange arrow; ``None`` draws nothing.
    outlines : ``(n, 2, 3)`` map-frame segments of the true objects (grey), or ``None``.
    view : ``"front"``, ``"top"``, ``"side"`` or ``(elev_deg, azim_deg)`` (module docstring).
    ax : an existing 3-D axes (``projection="3d"``) to draw into; ``None`` makes a new figure
        with a colour bar.
    config : styling, :class:`VizConfig`; the cap on drawn cells is ``config.max_points``.

    Cells are coloured by occupancy (colour bar from ``threshold`` to 1); markers' area
    follows the cell's volume (:func:`marker_sizes`).
    """
    config = VizConfig() if config is None else config
    view_angles = resolve_view(view)
    snap = _validate_snapshot(spec, MapSnapshot(0.0, occupancy, head_pose, gaze, audio_direction, outlines))  # type: ignore[arg-type]
    if ax is not None and not isinstance(ax, Axes3D):
        raise TypeError("ax must be a 3-D axes, e.g. fig.add_subplot(projection='3d')")
    own = ax is None
    if own:
        fig = Figure(figsize=(config.panel_size_in + 1.6, config.panel_size_in + 0.4), dpi=config.dpi)
        ax = fig.add_subplot(projection="3d")
    fig = ax.figure
    norm = Normalize(vmin=float(threshold), vmax=1.0)
    scatter = _draw_map(ax, spec, snap, threshold=threshold, config=config, norm=norm, view=view_angles,
                        title=title)
    if own:
        fig.subplots_adjust(left=0.0, right=0.9, bottom=0.06, top=0.9)
        fig.colorbar(scatter, ax=ax, shrink=0.6, pad=0.08, label="occupancy P(O=1)")
        _legend(fig, [ax])
    return fig


def plot_map_grid(spec: GridSpec, rows: Mapping[str, Sequence[MapSnapshot | tuple]], *,
                  threshold: float = OCCUPIED_THRESHOLD, view: str | tuple[float, float] = "front",
                  config: VizConfig | None = None, out: str | None = None) -> Figure:
    """Fig. 11: one row of panels per run (e.g. audio-only, vision-only, fused), one column per time.

    ``rows`` maps a run name to its snapshots (:class:`MapSnapshot` or ``(t_s, occupancy, R_EH)``);
    all rows must have the same number of snapshots. Each row is labelled with its run name on
    the left, each panel with its time (``"t = <t> s"``) on top and its cell count at its lower
    left; all panels share one occupancy colour bar. ``out``: a path to save the figure to
    (format from its suffix).
    """
    config = VizConfig() if config is None else config
    view_angles = resolve_view(view)
    if not isinstance(rows, Mapping) or not rows:
        raise ValueError("rows must be a non-empty mapping run name -> sequence of snapshots")
    parsed = {str(name): [_validate_snapshot(spec, _as_snapshot(s)) for s in snaps] for name, snaps in rows.items()}
    counts = {len(s) for s in parsed.values()}
    if 0 in counts:
        raise ValueError("every run needs at least one snapshot")
    if len(counts) != 1:
        raise ValueError(f"all runs need the same number of snapshots, got "
                         f"{ {k: len(v) for k, v in parsed.items()} }")
    n_rows, n_cols = len(parsed), counts.pop()
    size = config.panel_size_in * 0.8
    left, right, bottom, top = 0.035, 0.9, 0.02, 0.95
    fig = Figure(figsize=(size * n_cols + 1.6, (size + 0.35) * n_rows + 0.4), dpi=config.dpi)
    norm = Normalize(vmin=float(threshold), vmax=1.0)
    axes = []
    mappable = None
    for r, (name, snaps) in enumerate(parsed.items()):
        for c, snap in enumerate(snaps):
            ax = fig.add_subplot(n_rows, n_cols, r * n_cols + c + 1, projection="3d")
            mappable = _draw_map(ax, spec, snap, threshold=threshold, config=config, norm=norm, view=view_angles,
                                 title=f"t = {snap.t_s:.1f} s")
            axes.append(ax)
        if name:
            y = top - (r + 0.5) * (top - bottom) / n_rows
            fig.text(0.008, y, name, rotation=90, va="center", ha="left", fontsize=13, fontweight="bold")
    fig.subplots_adjust(left=left, right=right, bottom=bottom, top=top, wspace=0.02, hspace=0.12)
    cax = fig.add_axes((0.925, 0.3, 0.015, 0.4))
    fig.colorbar(mappable, cax=cax, label="occupancy P(O=1)")
    _legend(fig, axes)
    if out is not None:
        fig.savefig(out, dpi=config.dpi)
    return fig


def plot_map_sequence(spec: GridSpec, snapshots: Sequence[MapSnapshot | tuple], *,
                      threshold: float = OCCUPIED_THRESHOLD, view: str | tuple[float, float] = "front",
                      label: str = "", config: VizConfig | None = None, out: str | None = None) -> Figure:
    """A row of panels at chosen times (Fig. 11 style); ``label`` prefixes each panel title.

    ``snapshots``: :class:`MapSnapshot` or ``(t_s, occupancy, R_EH)`` tuples. See :func:`plot_map_grid`.
    """
    if isinstance(snapshots, (str, bytes)) or not isinstance(snapshots, Sequence):
        raise TypeError("snapshots must be a sequence of MapSnapshot or (t_s, occupancy, R_EH) tuples")
    return plot_map_grid(spec, {label: snapshots}, threshold=threshold, view=view, config=config, out=out)
