"""Styling configuration of the figures and the viewer export (one frozen dataclass).

Everything here is presentation: it never changes what is computed, only how it is drawn.
The data-selection threshold lives in the plotting calls (``threshold=``), because it changes
which cells are shown and is part of what a figure means.

>>> cfg = VizConfig(max_points=1000)
>>> VizConfig.from_dict(cfg.to_dict()) == cfg
True
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from bvm._config_io import checked_kwargs

__all__ = ["VizConfig", "OCCUPIED_THRESHOLD", "CELL_STYLES"]

#: Default occupancy threshold: cells with ``P(O=1) > OCCUPIED_THRESHOLD`` are drawn.
OCCUPIED_THRESHOLD = 0.5
#: How occupied cells are drawn in the 3-D panels: ``"faces"``, each cell's near face at its true
#: distance and angular extent (a log-spherical patch); ``"markers"``, a square marker at its centre.
CELL_STYLES = ("faces", "markers")


@dataclass(frozen=True)
class VizConfig:
    """How maps and metrics are drawn.

    Parameters
    ----------
    max_points : int
        Cap on the occupied cells drawn in one 3-D panel or exported per viewer frame. When more
        cells pass the threshold, the ``max_points`` most probable are kept (ties broken by flat
        cell index, so the choice is deterministic); the title then says ``shown/total``.
        A panel with 20,000 markers takes about 0.7 s to PNG with Matplotlib's Agg backend on the
        2-core development machine (``benchmarks/bench_viz.py``).
    marker_size_pt2 : float
        Marker area (points^2) of the largest cell of the grid; smaller cells get
        ``marker_size_pt2 * (V / V_max)^(2/3)`` (area follows the projected size of the cell),
        floored at ``min_marker_fraction * marker_size_pt2`` so that small cells stay visible.
    min_marker_fraction : float
        Floor of the marker area as a fraction of ``marker_size_pt2``, in (0, 1].
    cmap : str
        Matplotlib colour map name for occupancy (and entropy panels).
    dpi : int
        Resolution of saved raster figures (dots per inch).
    panel_size_in : float
        Width and height of one 3-D panel in inches.
    head_size_m : (float, float, float)
        Width, height and depth in metres of the head's box sketch (head frame X, Y, Z).
    camera_baseline_m : float
        Distance between the two camera sketches in metres (IMPEP: about 0.22 m).
    camera_size_m : float
        Side of a camera sketch in metres.
    gaze_length_m : float
        Length of the gaze arrow in metres (1.0 reaches the paper grid's egocentric gap).
    audio_length_m : float
        Length of the auditory direction-of-interest arrow in metres.
    point_radius_fraction : float
        Viewer export: point radius as a fraction of the cell's cube-root volume.
    cell_style : {"faces", "markers"}
        :data:`CELL_STYLES`.
    cutaway_deg : float or None
        3-D panels draw only the cells within this azimuth (degrees, in (0, 180]) of the view's
        horizontal looking direction, so that the cells between the camera and the head do not
        hide the scene in front of it; None draws every cell.
    top_inset : bool
        Add a small top-down view (X right, Z forward) to each 3-D panel: the occupied cells'
        centres and, when a snapshot carries them, the true objects' outlines.
    """

    max_points: int = 20_000
    marker_size_pt2: float = 12.0
    min_marker_fraction: float = 0.1
    cmap: str = "viridis"
    dpi: int = 120
    panel_size_in: float = 5.0
    head_size_m: tuple[float, float, float] = (0.30, 0.12, 0.15)
    camera_baseline_m: float = 0.22
    camera_size_m: float = 0.05
    gaze_length_m: float = 1.0
    audio_length_m: float = 2.0
    point_radius_fraction: float = 0.4
    cell_style: str = "faces"
    cutaway_deg: float | None = None
    top_inset: bool = False

    def __post_init__(self) -> None:
        if isinstance(self.max_points, bool) or not isinstance(self.max_points, int):
            raise TypeError(f"max_points must be an integer, got {self.max_points!r}")
        if self.max_points < 1:
            raise ValueError(f"max_points must be >= 1, got {self.max_points}")
        if isinstance(self.dpi, bool) or not isinstance(self.dpi, int) or self.dpi < 1:
            raise ValueError(f"dpi must be a positive integer, got {self.dpi!r}")
        object.__setattr__(self, "head_size_m", tuple(float(v) for v in self.head_size_m))
        if len(self.head_size_m) != 3:
            raise ValueError(f"head_size_m must be (width, height, depth) in metres, got {self.head_size_m}")
        positive = ("marker_size_pt2", "panel_size_in", "camera_baseline_m", "camera_size_m",
                    "gaze_length_m", "audio_length_m", "point_radius_fraction")
        for name in positive:
            value = float(getattr(self, name))
            if not value > 0 or value == float("inf"):
                raise ValueError(f"{name} must be a finite number > 0, got {getattr(self, name)!r}")
        if any(not (v > 0 and v < float("inf")) for v in self.head_size_m):
            raise ValueError(f"head_size_m entries must be finite and > 0 metres, got {self.head_size_m}")
        if not 0 < self.min_marker_fraction <= 1:
            raise ValueError(f"min_marker_fraction must be in (0, 1], got {self.min_marker_fraction}")
        if not isinstance(self.cmap, str):
            raise TypeError(f"cmap must be a Matplotlib colour map name (str), got {self.cmap!r}")
        if self.cell_style not in CELL_STYLES:
            raise ValueError(f"cell_style must be one of {CELL_STYLES}, got {self.cell_style!r}")
        c = self.cutaway_deg
        if c is not None and (isinstance(c, bool) or not isinstance(c, (int, float)) or not 0.0 < c <= 180.0):
            raise ValueError(f"cutaway_deg must be in (0, 180] degrees or None, got {c!r}")
        if not isinstance(self.top_inset, bool):
            raise TypeError(f"top_inset must be True or False, got {self.top_inset!r}")

    def to_dict(self) -> dict[str, object]:
        d = asdict(self)
        d["head_size_m"] = list(self.head_size_m)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, object]) -> "VizConfig":
        return cls(**checked_kwargs(cls, d))
