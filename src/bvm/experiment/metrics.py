"""Scores of a run against the simulator's ground truth (evaluation only; the loop never sees it).

Definitions (also in docs/experiments.md):

- *Fixation* of a source at a step: the source's true direction, seen from the head at that
  step's pose, falls inside the left camera's field of view (``|x/z| <= tan(hfov/2)``,
  ``|y/z| <= tan(vfov/2)``, ``z > 0`` in the head frame). *Time to first fixation* is the
  first step time at which that holds after the head has *moved* (a source already in view at
  t = 0 counts at t = 0).
- *Occupancy accuracy*, restricted to the directions (grid columns) some sensor observed:
  a cell is *predicted occupied* when ``P(O=1) > occupied_threshold`` and *truly occupied*
  when any part of it lies inside an object (true volume fraction > 0).
  ``precision`` = truly occupied / predicted occupied; ``surface_recall`` = the share of
  observed columns whose first truly occupied cell (the visible surface) has a predicted
  occupied cell within ``surface_tolerance_cells`` distance cells of it (1 by default:
  stereo depth at the grid's far edge is uncertain by about a cell; ``surface_recall_exact``
  asks for the surface cell itself); ``free_accuracy`` = the share of truly empty cells in
  front of that surface predicted free (``P(O=1) < 0.5``).
- *Memory*: :func:`recall_by_recency` splits the surface recall by the time since each
  direction was last inside the camera's field of view (:func:`columns_in_view`), in the
  bins of :data:`RECENCY_BINS_S`; a map that remembers keeps its recall in the old bins.
- *Auditory scores* (:func:`auditory_scores`): of the cells above ``occupied_threshold``, the
  share within :data:`SOURCE_AZIMUTH_TOL_DEG` of azimuth of a true sound source; of the cells
  farther than :data:`STRAY_AZIMUTH_DEG` from every source's azimuth, the share above
  :data:`STRAY_THRESHOLD` (stray auditory occupancy); and the largest occupancy within
  :data:`BURST_CONE_DEG` of the direction of a given source (the paper's burst, Fig. 11b).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bvm.geometry import angles_to_direction, direction_to_angles
from bvm.grid import GridSpec

__all__ = ["in_field_of_view", "columns_in_view", "first_fixation_time", "occupancy_scores",
           "recall_by_recency", "auditory_scores", "OCCUPIED_THRESHOLD", "RECENCY_BINS_S"]

#: P(O=1) above which a cell counts as occupied in the scores (the prior is 0.5).
OCCUPIED_THRESHOLD = 0.6
#: Distance cells by which a predicted surface may miss the true one and still count.
SURFACE_TOLERANCE_CELLS = 1
#: Bins of the time since a direction was last in the camera's view, seconds: (label, lo, hi],
#: "in view" meaning inside the field of view at the last step.
RECENCY_BINS_S: tuple[tuple[str, float, float], ...] = (
    ("in_view", -math.inf, 0.0), ("0-1s", 0.0, 1.0), ("1-3s", 1.0, 3.0), ("3-6s", 3.0, 6.0),
    (">6s", 6.0, math.inf),
)
#: Auditory scores: azimuth tolerance around a true source, degrees.
SOURCE_AZIMUTH_TOL_DEG = 25.0
#: Auditory scores: cells farther than this from every source's azimuth are "stray", degrees.
STRAY_AZIMUTH_DEG = 45.0
#: Auditory scores: a stray cell above this occupancy counts as raised.
STRAY_THRESHOLD = 0.55
#: Auditory scores: half-angle of the cone around a source's direction searched for its cells, degrees.
BURST_CONE_DEG = 15.0


def in_field_of_view(p_E: ArrayLike, R_EH: ArrayLike, *, hfov_deg: float, vfov_deg: float) -> bool:
    """True when map-frame point ``p_E`` (m) lies in the camera's field of view at pose ``R_EH``."""
    p_H = np.asarray(R_EH, dtype=np.float64).T @ np.asarray(p_E, dtype=np.float64)
    x, y, z = p_H
    if z <= 0:
        return False
    return abs(x / z) <= math.tan(math.radians(hfov_deg) / 2) and abs(y / z) <= math.tan(math.radians(vfov_deg) / 2)


def columns_in_view(directions_E: ArrayLike, R_EH: ArrayLike, *, hfov_deg: float, vfov_deg: float
                    ) -> NDArray[np.bool_]:
    """:func:`in_field_of_view` for many unit directions ``(..., 3)`` (map frame) at once."""
    d_H = np.asarray(directions_E, dtype=np.float64) @ np.asarray(R_EH, dtype=np.float64)  # rows: R^T d
    x, y, z = d_H[..., 0], d_H[..., 1], d_H[..., 2]
    tx, ty = math.tan(math.radians(hfov_deg) / 2), math.tan(math.radians(vfov_deg) / 2)
    return (z > 0) & (np.abs(x) <= tx * z) & (np.abs(y) <= ty * z)


def first_fixation_time(times_s: ArrayLike, in_view: ArrayLike) -> float:
    """First time at which ``in_view`` holds; NaN if never."""
    t = np.asarray(times_s, dtype=np.float64)
    v = np.asarray(in_view, dtype=bool)
    if t.shape != v.shape:
        raise ValueError(f"times_s {t.shape} and in_view {v.shape} differ in shape")
    hits = np.flatnonzero(v)
    return float(t[hits[0]]) if hits.size else math.nan


def _check_maps(occupancy: ArrayLike, truth_fraction: ArrayLike, observed_columns: ArrayLike
                ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    occ = np.asarray(occupancy, dtype=np.float64)
    truth = np.asarray(truth_fraction, dtype=np.float64)
    seen = np.asarray(observed_columns, dtype=bool)
    if occ.shape != truth.shape or occ.ndim != 3 or seen.shape != occ.shape[1:]:
        raise ValueError(
            f"occupancy {occ.shape}, truth {truth.shape} and observed_columns {seen.shape} must be "
            "(n_rho, n_theta, n_phi), (n_rho, n_theta, n_phi) and (n_theta, n_phi)"
        )
    if not (np.all(np.isfinite(occ)) and np.all(np.isfinite(truth))):
        raise ValueError("occupancy and truth must be finite")
    return occ, truth, seen


def _surface_hits(occ: NDArray[np.float64], occupied_true: NDArray[np.bool_], threshold: float,
                  tolerance_cells: int) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """Per column ``(n_theta, n_phi)``: has a true surface; a predicted occupied cell lies
    within ``tolerance_cells`` distance cells of the first truly occupied one."""
    n_rho = occ.shape[0]
    has_surface = occupied_true.any(axis=0)
    first = np.argmax(occupied_true, axis=0)  # index of the first occupied cell per column
    i = np.arange(n_rho)[:, None, None]
    near = np.abs(i - first[None]) <= tolerance_cells
    hit = ((occ > threshold) & near).any(axis=0) & has_surface
    return has_surface, hit


def occupancy_scores(
    occupancy: ArrayLike, truth_fraction: ArrayLike, observed_columns: ArrayLike, *,
    occupied_threshold: float = OCCUPIED_THRESHOLD, surface_tolerance_cells: int = SURFACE_TOLERANCE_CELLS,
) -> dict[str, float]:
    """Precision, surface recall and free-space accuracy of a map against the true occupancy.

    ``occupancy`` and ``truth_fraction`` have the grid's shape ``(n_rho, n_theta, n_phi)``;
    ``observed_columns`` is ``(n_theta, n_phi)`` bool. Scores are NaN where undefined.

    >>> occ = np.full((3, 1, 2), 0.5); truth = np.zeros((3, 1, 2))
    >>> truth[1:, 0, :] = 1.0; occ[2, 0, 0] = 0.9; occ[0, 0, 0] = 0.1   # surface at cell 1
    >>> s = occupancy_scores(occ, truth, np.array([[True, False]]))
    >>> s["precision"], s["surface_recall"], s["surface_recall_exact"], s["free_accuracy"]
    (1.0, 1.0, 0.0, 1.0)
    """
    occ, truth, seen = _check_maps(occupancy, truth_fraction, observed_columns)
    occupied_true = truth > 0.0
    pred = (occ > occupied_threshold) & seen[None]
    n_pred = int(pred.sum())
    precision = float((pred & occupied_true).sum() / n_pred) if n_pred else math.nan

    has_surface, hit = _surface_hits(occ, occupied_true, occupied_threshold, surface_tolerance_cells)
    _, hit_exact = _surface_hits(occ, occupied_true, occupied_threshold, 0)
    has_surface &= seen
    first = np.argmax(occupied_true, axis=0)
    n_surface = int(has_surface.sum())
    surface_recall = float(hit[has_surface].mean()) if n_surface else math.nan
    surface_recall_exact = float(hit_exact[has_surface].mean()) if n_surface else math.nan

    n_rho = occ.shape[0]
    depth = np.where(has_surface, first, n_rho)  # columns with no surface: the whole ray is free
    in_front = (np.arange(n_rho)[:, None, None] < depth[None]) & seen[None] & ~occupied_true
    n_free = int(in_front.sum())
    free_accuracy = float(np.mean(occ[in_front] < 0.5)) if n_free else math.nan
    return {
        "precision": precision,
        "surface_recall": surface_recall,
        "surface_recall_exact": surface_recall_exact,
        "free_accuracy": free_accuracy,
        # The precision a map guessing at random would reach: the share of truly occupied cells.
        "occupied_base_rate": float(occupied_true[:, seen].mean()) if seen.any() else math.nan,
        "n_predicted_occupied": float(n_pred),
        "n_observed_columns": float(seen.sum()),
    }


def recall_by_recency(
    occupancy: ArrayLike, truth_fraction: ArrayLike, observed_columns: ArrayLike, age_s: ArrayLike, *,
    occupied_threshold: float = OCCUPIED_THRESHOLD, surface_tolerance_cells: int = SURFACE_TOLERANCE_CELLS,
    bins: tuple[tuple[str, float, float], ...] = RECENCY_BINS_S,
) -> dict[str, dict[str, float]]:
    """Surface recall (as in :func:`occupancy_scores`) per bin of the time since each direction
    was last in the camera's view.

    ``age_s`` ``(n_theta, n_phi)``: seconds since the column was last inside the field of view
    (0 = in view at the end, ``inf`` = never; never-seen columns fall in no bin). Returns
    ``{label: {"recall": r, "n_columns": n}}`` (``r`` NaN for an empty bin).

    >>> occ = np.full((2, 3, 1), 0.5); truth = np.zeros((2, 3, 1)); truth[1] = 1.0
    >>> occ[1, 0, 0] = occ[1, 2, 0] = 0.9
    >>> r = recall_by_recency(occ, truth, np.ones((3, 1), bool), np.array([[0.0], [2.0], [8.0]]),
    ...                       surface_tolerance_cells=0)
    >>> [(k, v["recall"]) for k, v in r.items() if v["n_columns"]]
    [('in_view', 1.0), ('1-3s', 0.0), ('>6s', 1.0)]
    """
    occ, truth, seen = _check_maps(occupancy, truth_fraction, observed_columns)
    age = np.asarray(age_s, dtype=np.float64)
    if age.shape != seen.shape or np.any(np.isnan(age)) or np.any(age < 0):
        raise ValueError(f"age_s must be (n_theta, n_phi) = {seen.shape} seconds >= 0 (inf = never), got {age.shape}")
    has_surface, hit = _surface_hits(occ, truth > 0.0, occupied_threshold, surface_tolerance_cells)
    has_surface &= seen
    out: dict[str, dict[str, float]] = {}
    for label, lo, hi in bins:
        sel = has_surface & (age > lo) & (age <= hi) & np.isfinite(age)
        n = int(sel.sum())
        out[label] = {"recall": float(hit[sel].mean()) if n else math.nan, "n_columns": float(n)}
    return out


def _azimuth_distance(theta: NDArray[np.float64], theta_s: float) -> NDArray[np.float64]:
    return np.abs((theta - theta_s + math.pi) % (2.0 * math.pi) - math.pi)


def auditory_scores(
    occupancy: ArrayLike, spec: GridSpec, source_directions_E: ArrayLike, *,
    marked_source: int | None = None, occupied_threshold: float = OCCUPIED_THRESHOLD,
) -> dict[str, float]:
    """How well auditory occupancy stays where sounds are (module docstring).

    ``source_directions_E`` ``(n_sources, 3)``: the true sources' positions (or directions) in
    the map frame; ``marked_source`` indexes the one whose direction's largest occupancy is
    reported as ``marked_source_max`` (the paper's noise burst).

    >>> from bvm.grid import GridSpec
    >>> spec = GridSpec(n_rho=1, d_theta_deg=10.0, d_phi_deg=30.0)
    >>> occ = np.full(spec.shape, 0.5); occ[0, 13, :] = 0.9          # azimuth -45 deg
    >>> s = auditory_scores(occ, spec, [[-1.0, 0.0, 1.0]], marked_source=0)
    >>> s["share_near_sources"], s["stray_raised_share"], s["marked_source_max"]
    (1.0, 0.0, 0.9)
    """
    occ = np.asarray(occupancy, dtype=np.float64)
    if occ.shape != spec.shape or not np.all(np.isfinite(occ)):
        raise ValueError(f"occupancy must be a finite array of shape {spec.shape}, got {occ.shape}")
    src = np.atleast_2d(np.asarray(source_directions_E, dtype=np.float64))
    if src.ndim != 2 or src.shape[1] != 3 or src.shape[0] == 0 or not np.all(np.isfinite(src)):
        raise ValueError(f"source_directions_E must be (n_sources >= 1, 3) finite vectors, got {src.shape}")
    theta_s, phi_s = direction_to_angles(src)
    theta_s, phi_s = np.atleast_1d(theta_s), np.atleast_1d(phi_s)
    dist = np.min([_azimuth_distance(spec.theta_centers, float(t)) for t in theta_s], axis=0)  # (n_theta,)
    near = np.degrees(dist) <= SOURCE_AZIMUTH_TOL_DEG
    stray = np.degrees(dist) > STRAY_AZIMUTH_DEG
    raised = occ > occupied_threshold
    n_raised = int(raised.sum())
    stray_cells = occ[:, stray, :]
    out = {
        "n_cells_above_threshold": float(n_raised),
        "share_near_sources": float(raised[:, near, :].sum() / n_raised) if n_raised else math.nan,
        "stray_raised_share": float(np.mean(stray_cells > STRAY_THRESHOLD)) if stray_cells.size else math.nan,
    }
    if marked_source is not None:
        d = angles_to_direction(*np.meshgrid(spec.theta_centers, spec.phi_centers, indexing="ij"))
        u = angles_to_direction(theta_s[marked_source], phi_s[marked_source])
        cone = np.degrees(np.arccos(np.clip(d @ u, -1.0, 1.0))) <= BURST_CONE_DEG
        out["marked_source_max"] = float(occ[:, cone].max()) if cone.any() else math.nan
    return out
