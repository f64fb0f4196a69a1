"""Entropy-driven active exploration: the gaze policy and the exploration metrics.

Paper section IV-A (eqs. 12-13) and docs/conventions.md section 7. Everything here is a pure function
of plain arrays (plus one small accumulator class, :class:`ExplorationSpan`); the entropy
field ``H`` (eq. 12) and its backward-difference gradient (eq. 13) come from the core
(``bvm.filter.entropy`` / ``bvm.filter.entropy_gradient`` or ``BVM.entropy_gradient()``).

Gaze policy (:func:`choose_gaze`), precisely:

1. Magnitude. ``m(c) = ||grad H(c)||`` (eq. 13), from the ``(3, n_rho, n_theta, n_phi)``
   gradient.
2. Reachability. A direction (column ``(j, k)`` of the grid, all ``n_rho`` cells along one
   line of sight) is *reachable* when its centre ``(theta_j, phi_k)`` lies within the head's
   pan and tilt limits. With ``limits="exclude"`` (default) only reachable columns are
   candidates; with ``limits="clip"`` every column is a candidate and the chosen direction
   is clipped into the limits afterwards. (Gaze pan = azimuth, tilt = elevation, because
   ``R_EH = R_y(pan) R_x(tilt)`` points the head's forward axis at ``(pan, tilt)``.)
3. Maxima with a tolerance: ``m* = max m`` over the candidate columns; the candidate set
   is the columns holding a cell with ``m(c) >= (1 - tie_rtol) m*``. ``tie_rtol = 0``
   keeps exact global maxima only (the paper's rule); a small positive value implements
   the paper's refinement "attend to the closest regions of high entropy first":
   nearly-maximal regions count as ties, and the nearest of them wins.
4. Nearest first. Among the candidates the policy picks the least rotation effort, the
   time the pan-tilt unit needs to get there,
   ``effort = max(|d_pan| / pan_speed, |d_tilt| / tilt_speed)`` (the joints move
   simultaneously; ``d_pan`` wraps only when the pan range is the whole circle). Efforts
   within :data:`EFFORT_TIE_S` count as equal and are broken by the nearest distance (the
   smallest ``rho`` index among the column's cells above the threshold), then by the
   lowest ``(theta, phi)`` index, so the choice is deterministic.
5. Leave the current fixation (optional, ``fixation_exclusion_deg > 0``): directions within
   that great-circle angle of the current heading, or of the recent fixations passed as
   ``visited`` (inhibition of return), are not candidates, unless no other
   candidate has a non-zero gradient. A camera's field of view already covers the nearest
   maxima (every visible surface has free space in front and an unobserved region behind),
   so without it the nearest-first rule can hold the gaze in place forever; with it, each
   gaze shift brings new directions into view. Off by default (the paper's rule as printed).

Metrics (paper Fig. 12):

- :func:`information_gain`: the mean, over the updated cells, of the Kullback-Leibler
  divergence ``KL(P_t || P_{t-1}) = sum_s P_t(s) log(P_t(s) / P_{t-1}(s))`` (natural log,
  nats) between each cell's new joint state ``P_t(O, V)`` (after predict and update) and
  its state at the end of the previous step (after the egomotion index shift, which
  relabels cells without adding information). "Updated" ("either due to observations or
  propagation from prediction", Fig. 12) means the cells whose state changed (one of the
  14 probabilities moved by more than ``bvm.filter.STATE_CHANGE_TOL``); ``cells="all"``
  averages over every cell instead.
- Retained span (:func:`retained_columns`, :attr:`ExplorationSpan.retained`): the share of
  the map's directions (same weighting as the span) whose line of sight holds, *now*, a cell
  the map is sure about, ``|P(O=1) - 1/2| > RETAINED_MARGIN`` (0.3: below 0.2 or above 0.8).
  The exploration span only accumulates; the retained span falls when the map forgets, so
  the two side by side show the map's memory.
- Exploration span (:class:`ExplorationSpan`): the share of the map's directions that any
  sensor has observed so far. A direction (column ``(j, k)``) is *observed* once some
  sensor has handed the filter an *informative* likelihood for at least one of its cells,
  i.e. ``|L1 - L0| > informative_rtol * max(L0, L1)`` (the "no detection" likelihood
  ``(1, 1)`` is uninformative). The share is weighted by solid angle
  (``weighting="solid_angle"``, default: the observed fraction of the sphere the grid
  covers) or counts columns (``weighting="columns"``). Directions are the map's own
  ``(theta, phi)`` columns in {E}; the mask is not shifted by egomotion.

>>> import numpy as np
>>> from bvm.grid import GridSpec
>>> spec = GridSpec(n_rho=2, d_theta_deg=90.0, d_phi_deg=90.0)
>>> grad = np.zeros((3, *spec.shape), dtype=np.float32)
>>> grad[1, 0, 3, 1] = 0.5          # one uncertain region at azimuth 135, elevation 45 deg
>>> g = choose_gaze(grad, spec, heading=(0.0, 0.0))
>>> round(float(np.degrees(g.pan)), 1), round(float(np.degrees(g.tilt)), 1), g.index
(135.0, 45.0, (0, 3, 1))
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from collections.abc import Sequence
from typing import Any

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from bvm import filter as bof
from bvm.geometry import angles_to_direction
from bvm.grid import GridSpec, column_directions
from bvm._config_io import checked_kwargs

__all__ = [
    "ExplorationConfig",
    "GazeTarget",
    "LIMIT_MODES",
    "SPAN_WEIGHTINGS",
    "GAIN_CELLS",
    "EFFORT_TIE_S",
    "choose_gaze",
    "column_max_sq",
    "reachable_columns",
    "angle_from_heading",
    "rotation_effort",
    "information_gain",
    "observed_columns",
    "direction_weights",
    "span_of",
    "retained_columns",
    "ExplorationSpan",
    "RETAINED_MARGIN",
]

#: Rotation efforts closer than this (seconds) count as equal in the policy's tie-break.
EFFORT_TIE_S = 1e-9
#: Allowed values of ``ExplorationConfig.limits``.
LIMIT_MODES = ("exclude", "clip")
#: Allowed values of ``information_gain(cells=...)``.
GAIN_CELLS = ("changed", "all")
#: Allowed values of ``ExplorationConfig.span_weighting``.
SPAN_WEIGHTINGS = ("solid_angle", "columns")
#: A direction is *retained* while one of its cells holds ``|P(O=1) - 1/2|`` above this (issue 11).
RETAINED_MARGIN = 0.3


@dataclass(frozen=True)
class ExplorationConfig:
    """Options of the gaze policy and the exploration metrics (defaults live here only).

    Parameters
    ----------
    pan_range_deg, tilt_range_deg : (float, float)
        Joint limits of the pan-tilt unit in degrees (pan = azimuth, tilt = elevation in {E}).
    pan_speed_deg_s, tilt_speed_deg_s : float
        Joint speeds in degrees per second, used for the rotation effort (travel time).
    limits : {"exclude", "clip"}
        ``"exclude"``: unreachable directions are never chosen; ``"clip"``: the best
        direction overall is chosen and clipped into the joint limits.
    tie_rtol : float
        Relative tolerance, in ``[0, 1)``, below the maximum gradient magnitude within
        which directions count as equal maxima (0 = exact maxima only).
    informative_rtol : float
        A likelihood pair is informative when ``|L1 - L0| > informative_rtol * max(L0, L1)``.
    span_weighting : {"solid_angle", "columns"}
        How directions are weighted in the exploration span.
    fixation_exclusion_deg : float
        Half-angle in degrees, in ``[0, 180)``, of the cone around the current heading whose
        directions the policy does not choose (rule 5 of the module docstring; 0 = off).
    """

    pan_range_deg: tuple[float, float] = (-180.0, 180.0)
    tilt_range_deg: tuple[float, float] = (-60.0, 60.0)
    pan_speed_deg_s: float = 120.0
    tilt_speed_deg_s: float = 120.0
    limits: str = "exclude"
    tie_rtol: float = 0.02
    informative_rtol: float = 1e-6
    span_weighting: str = "solid_angle"
    fixation_exclusion_deg: float = 0.0

    def __post_init__(self) -> None:
        for name, lim in (("pan_range_deg", 180.0), ("tilt_range_deg", 90.0)):
            rng = getattr(self, name)
            if len(rng) != 2:
                raise ValueError(f"{name} must be a pair (min, max) in degrees, got {rng!r}")
            lo, hi = float(rng[0]), float(rng[1])
            if not (np.isfinite(lo) and np.isfinite(hi) and -lim <= lo <= hi <= lim):
                raise ValueError(f"{name} must satisfy -{lim:g} <= min <= max <= {lim:g} degrees, got {rng!r}")
            object.__setattr__(self, name, (lo, hi))
        for name in ("pan_speed_deg_s", "tilt_speed_deg_s"):
            v = float(getattr(self, name))
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive finite speed in deg/s, got {v}")
            object.__setattr__(self, name, v)
        if self.limits not in LIMIT_MODES:
            raise ValueError(f"limits must be one of {LIMIT_MODES}, got {self.limits!r}")
        if self.span_weighting not in SPAN_WEIGHTINGS:
            raise ValueError(f"span_weighting must be one of {SPAN_WEIGHTINGS}, got {self.span_weighting!r}")
        if not 0.0 <= float(self.tie_rtol) < 1.0:
            raise ValueError(f"tie_rtol must lie in [0, 1), got {self.tie_rtol}")
        if not 0.0 <= float(self.informative_rtol) < 1.0:
            raise ValueError(f"informative_rtol must lie in [0, 1), got {self.informative_rtol}")
        if not 0.0 <= float(self.fixation_exclusion_deg) < 180.0:
            raise ValueError(f"fixation_exclusion_deg must lie in [0, 180) degrees, got {self.fixation_exclusion_deg}")

    @property
    def pan_wraps(self) -> bool:
        """True when the pan range is the whole circle (continuous rotation)."""
        return self.pan_range_deg[1] - self.pan_range_deg[0] >= 360.0 - 1e-9

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["pan_range_deg"] = list(self.pan_range_deg)
        d["tilt_range_deg"] = list(self.tilt_range_deg)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "ExplorationConfig":
        return cls(**checked_kwargs(cls, d))


@dataclass(frozen=True)
class GazeTarget:
    """The policy's choice. Angles in radians.

    ``pan``/``tilt`` are the joint angles to command (within the limits); ``theta``/``phi``
    the centre of the chosen grid direction (different from pan/tilt only with
    ``limits="clip"``); ``index`` the ``(rho, theta, phi)`` cell that won; ``magnitude`` its
    ``|grad H|``; ``effort_s`` the travel time from the heading; ``n_candidates`` how many
    directions tied.
    """

    pan: float
    tilt: float
    theta: float
    phi: float
    index: tuple[int, int, int]
    magnitude: float
    effort_s: float
    n_candidates: int


# --------------------------------------------------------------------------- kernels
@numba.njit(parallel=True, cache=True, error_model="numpy")
def _column_max_sq_kernel(grad: np.ndarray, out: np.ndarray) -> bool:  # pragma: no cover - numba
    n_rho, n_theta, n_phi = grad.shape[1], grad.shape[2], grad.shape[3]
    # NaN or inf anywhere makes a column's sum non-finite (the selects below drop NaN).
    totals = np.zeros(n_theta)
    for j in numba.prange(n_theta):
        for k in range(n_phi):
            out[j, k] = 0.0
        total = 0.0
        for i in range(n_rho):
            for k in range(n_phi):
                g0 = grad[0, i, j, k]
                g1 = grad[1, i, j, k]
                g2 = grad[2, i, j, k]
                m = g0 * g0 + g1 * g1 + g2 * g2
                total += m
                o = out[j, k]
                out[j, k] = m if m > o else o
        totals[j] = total
    return np.isfinite(totals.sum())


@numba.njit(parallel=True, cache=True, error_model="numpy", fastmath=True)
def _observed_kernel(lik: np.ndarray, rtol: float, out: np.ndarray) -> None:  # pragma: no cover - numba
    n_rho, n_theta, n_phi = lik.shape[1], lik.shape[2], lik.shape[3]
    for j in numba.prange(n_theta):
        for i in range(n_rho):
            for k in range(n_phi):
                a = lik[0, i, j, k]
                b = lik[1, i, j, k]
                d = a - b if a > b else b - a
                top = a if a > b else b
                if d > rtol * top:
                    out[j, k] = True


@numba.njit(parallel=True, cache=True, error_model="numpy")
def _retained_kernel(state: np.ndarray, margin: float, out: np.ndarray) -> None:  # pragma: no cover - numba
    n_rho, n_theta, n_phi = state.shape[2], state.shape[3], state.shape[4]
    for j in numba.prange(n_theta):
        for k in range(n_phi):
            out[j, k] = False
        for i in range(n_rho):
            for k in range(n_phi):
                q = np.float32(0.0)
                for v in range(7):
                    q += state[1, v, i, j, k]
                d = q - np.float32(0.5)
                if d > margin or -d > margin:
                    out[j, k] = True


def _check_field(arr: ArrayLike, spec: GridSpec, lead: int, name: str) -> np.ndarray:
    a = np.asarray(arr)
    want = (lead, *spec.shape)
    if a.shape != want:
        raise ValueError(f"{name} must have shape {want} for this grid, got {a.shape}")
    if not np.issubdtype(a.dtype, np.floating):
        raise TypeError(f"{name} must be a floating-point array, got dtype {a.dtype}")
    return a


def column_max_sq(grad: ArrayLike, spec: GridSpec) -> NDArray[np.floating]:
    """``(n_theta, n_phi)``: the largest ``||grad H||^2`` (eq. 13) along each line of sight.

    ``grad`` is the ``(3, n_rho, n_theta, n_phi)`` backward-difference gradient. One fused
    pass (Numba); squared to avoid a square root per cell. Raises ValueError on NaN or inf.
    """
    g = np.ascontiguousarray(_check_field(grad, spec, 3, "grad"))
    out = np.empty((spec.n_theta, spec.n_phi), dtype=g.dtype)
    if not _column_max_sq_kernel(g, out):
        raise ValueError("grad contains NaN or infinite values")
    return out


def angle_from_heading(spec: GridSpec, *headings: tuple[float, float]) -> NDArray[np.float64]:
    """``(n_theta, n_phi)`` great-circle angle (radians) from each column to the nearest of ``headings`` (pan, tilt)."""
    if not headings:
        raise ValueError("angle_from_heading needs at least one (pan, tilt) heading")
    directions = column_directions(spec)
    cos = directions @ angles_to_direction(*headings[0])
    for pan, tilt in headings[1:]:
        # One heading at a time: a max over a short last axis is slow in NumPy.
        np.maximum(cos, directions @ angles_to_direction(pan, tilt), out=cos)
    return np.arccos(np.clip(cos, -1.0, 1.0))


def reachable_columns(spec: GridSpec, config: ExplorationConfig) -> NDArray[np.bool_]:
    """``(n_theta, n_phi)`` mask of directions whose centre lies within the pan/tilt limits."""
    pan_lo, pan_hi = np.radians(config.pan_range_deg)
    tilt_lo, tilt_hi = np.radians(config.tilt_range_deg)
    th = spec.theta_centers
    ph = spec.phi_centers
    ok_t = np.ones_like(th, dtype=bool) if config.pan_wraps else (th >= pan_lo) & (th <= pan_hi)
    ok_p = (ph >= tilt_lo) & (ph <= tilt_hi)
    return ok_t[:, None] & ok_p[None, :]


def _clip_to_limits(pan: ArrayLike, tilt: ArrayLike, config: ExplorationConfig) -> tuple[np.ndarray, np.ndarray]:
    pan = np.asarray(pan, dtype=np.float64)
    tilt = np.asarray(tilt, dtype=np.float64)
    if not config.pan_wraps:
        pan = np.clip(pan, *np.radians(config.pan_range_deg))
    return pan, np.clip(tilt, *np.radians(config.tilt_range_deg))


def rotation_effort(
    heading: tuple[float, float], pan: ArrayLike, tilt: ArrayLike, *, config: ExplorationConfig
) -> NDArray[np.float64]:
    """Travel time in seconds from ``heading = (pan, tilt)`` (radians) to targets ``(pan, tilt)``.

    ``max(|d_pan| / pan_speed, |d_tilt| / tilt_speed)``: both joints move at once. ``d_pan``
    takes the short way round only when the pan range is the whole circle.

    >>> cfg = ExplorationConfig(pan_speed_deg_s=90.0, tilt_speed_deg_s=45.0)
    >>> rotation_effort((0.0, 0.0), np.radians([90.0, 0.0]), np.radians([0.0, 45.0]), config=cfg).tolist()
    [1.0, 1.0]
    """
    pan = np.asarray(pan, dtype=np.float64)
    tilt = np.asarray(tilt, dtype=np.float64)
    d_pan = pan - float(heading[0])
    if config.pan_wraps:
        d_pan = np.mod(d_pan + math.pi, 2.0 * math.pi) - math.pi
    d_tilt = tilt - float(heading[1])
    return np.maximum(
        np.abs(d_pan) / math.radians(config.pan_speed_deg_s),
        np.abs(d_tilt) / math.radians(config.tilt_speed_deg_s),
    )


def _check_heading(heading: tuple[float, float]) -> tuple[float, float]:
    if len(heading) != 2 or not all(np.isfinite(float(h)) for h in heading):
        raise ValueError(f"heading must be a finite (pan, tilt) pair in radians, got {heading!r}")
    return float(heading[0]), float(heading[1])


def choose_gaze(
    grad: ArrayLike,
    spec: GridSpec,
    *,
    heading: tuple[float, float],
    config: ExplorationConfig | None = None,
    reachable: NDArray[np.bool_] | None = None,
    visited: Sequence[tuple[float, float]] = (),
) -> GazeTarget:
    """The next gaze: the direction of largest ``|grad H|`` (eq. 13), nearest first.

    Parameters
    ----------
    grad : (3, n_rho, n_theta, n_phi) float array
        The entropy gradient (eq. 13), e.g. ``BVM.entropy_gradient()``.
    spec : GridSpec
    heading : (pan, tilt)
        Current head joint angles in radians.
    config : ExplorationConfig, optional
    reachable : (n_theta, n_phi) bool array, optional
        Precomputed :func:`reachable_columns` (the loop caches it).
    visited : sequence of (pan, tilt)
        Recent fixations (radians) that rule 5 also leaves (inhibition of return).

    The rule (maxima within ``tie_rtol``, least rotation effort, then nearest distance,
    then lowest index; pan/tilt limits excluded or clipped) is spelled out in the module
    docstring.
    """
    cfg = ExplorationConfig() if config is None else config
    head = _check_heading(heading)
    g = np.ascontiguousarray(_check_field(grad, spec, 3, "grad"))
    col = column_max_sq(g, spec)
    if cfg.limits == "exclude":
        reach = reachable_columns(spec, cfg) if reachable is None else reachable
        if reach.shape != col.shape:
            raise ValueError(f"reachable must have shape {col.shape}, got {reach.shape}")
        if not reach.any():
            raise ValueError(
                f"no grid direction lies within the pan/tilt limits {cfg.pan_range_deg}/{cfg.tilt_range_deg} deg; "
                "widen the limits or use limits='clip'"
            )
        col = np.where(reach, col, -1.0)
    col = col.astype(np.float64)
    if cfg.fixation_exclusion_deg > 0.0:
        # Rule 5: leave the current fixation (and the recent ones), unless nothing informative
        # lies outside them.
        others = tuple(_check_heading(d) for d in visited)
        away = angle_from_heading(spec, head, *others) > math.radians(cfg.fixation_exclusion_deg)
        if np.any(away & (col > 0.0)):
            col = np.where(away, col, -1.0)
    best_sq = float(col.max())
    # Step 3: the tolerance applies to the magnitude, (1 - rtol) m*, hence squared here.
    thr_sq = best_sq * (1.0 - cfg.tie_rtol) ** 2
    cj, ck = np.nonzero(col >= thr_sq)
    pan_c, tilt_c = _clip_to_limits(spec.theta_centers[cj], spec.phi_centers[ck], cfg)
    effort = rotation_effort(head, pan_c, tilt_c, config=cfg)
    # Step 4: least effort (efforts within EFFORT_TIE_S count as equal, against rounding) ...
    ties = np.nonzero(effort <= effort.min() + EFFORT_TIE_S)[0]
    # ... then the nearest distance: the first rho index along the column above the threshold
    # (|grad H|^2 recomputed exactly as the kernel does, so the column maximum passes) ...
    gc = g[:, :, cj[ties], ck[ties]]
    m = (gc[0] * gc[0] + gc[1] * gc[1] + gc[2] * gc[2]).astype(np.float64)
    above = m >= thr_sq
    rho_first = np.where(above.any(axis=0), np.argmax(above, axis=0), np.argmax(m, axis=0))
    # ... then the lowest (theta, phi) index.
    o = int(np.lexsort((ck[ties], cj[ties], rho_first))[0])
    w = int(ties[o])
    i, j, k = int(rho_first[o]), int(cj[w]), int(ck[w])
    return GazeTarget(
        pan=float(pan_c[w]),
        tilt=float(tilt_c[w]),
        theta=float(spec.theta_centers[j]),
        phi=float(spec.phi_centers[k]),
        index=(i, j, k),
        magnitude=float(math.sqrt(max(float((g[:, i, j, k].astype(np.float64) ** 2).sum()), 0.0))),
        effort_s=float(effort[w]),
        n_candidates=int(cj.size),
    )


# --------------------------------------------------------------------------- metrics
def information_gain(
    new_state: ArrayLike, old_state: ArrayLike, *, cells: str = "changed"
) -> float:
    """Mean Kullback-Leibler divergence (nats) of the updated cells over one step (Fig. 12).

    ``KL(c) = sum over the 14 states s of P_t(s) log(P_t(s) / P_{t-1}(s))`` per cell, from
    the core's kernels. ``cells`` (one of :data:`GAIN_CELLS`) says which cells are
    "updated": ``"changed"`` (default) the cells one of whose 14 probabilities moved by
    more than ``bvm.filter.STATE_CHANGE_TOL`` (``bvm.filter.information_gain``), ``"all"``
    every cell. States are ``(2, 7, n_rho, n_theta, n_phi)`` arrays. Returns 0.0 when no
    cell changed.
    """
    if cells not in GAIN_CELLS:
        raise ValueError(f"cells must be one of {GAIN_CELLS}, got {cells!r}")
    new = np.asarray(new_state)
    old = np.asarray(old_state)
    if new.shape != old.shape or new.ndim != 5 or new.shape[:2] != (2, 7):
        raise ValueError(f"states must both have shape (2, 7, *grid shape), got {new.shape} and {old.shape}")
    if cells == "all":
        return float(bof.kl_divergence(new, old).mean(dtype=np.float64))
    gain, _count = bof.information_gain(new, old)
    return float(gain)


def observed_columns(
    likelihood: ArrayLike, spec: GridSpec, *, informative_rtol: float = ExplorationConfig.informative_rtol
) -> NDArray[np.bool_]:
    """``(n_theta, n_phi)``: directions where ``likelihood`` ``(2, *spec.shape)`` is informative.

    A column is informative when some cell has ``|L1 - L0| > informative_rtol * max(L0, L1)``.

    >>> spec = GridSpec(n_rho=2, d_theta_deg=90.0, d_phi_deg=90.0)
    >>> L = np.ones((2, *spec.shape), dtype=np.float32)
    >>> L[1, 1, 2, 0] = 3.0
    >>> np.argwhere(observed_columns(L, spec)).tolist()
    [[2, 0]]
    """
    lik = np.ascontiguousarray(_check_field(likelihood, spec, 2, "likelihood"))
    out = np.zeros((spec.n_theta, spec.n_phi), dtype=np.bool_)
    _observed_kernel(lik, float(informative_rtol), out)
    return out


def retained_columns(state: ArrayLike, spec: GridSpec, *, margin: float = RETAINED_MARGIN) -> NDArray[np.bool_]:
    """``(n_theta, n_phi)``: directions with a cell whose ``|P(O=1) - 1/2| > margin`` now.

    ``state`` is the filter state ``(2, 7, *spec.shape)`` (occupancy from eq. 9a); ``margin``
    in ``[0, 0.5)``.

    >>> spec = GridSpec(n_rho=2, d_theta_deg=90.0, d_phi_deg=90.0)
    >>> from bvm.filter import uniform_state
    >>> s = uniform_state(spec); s[1, :, 1, 2, 0] *= 1.8; s[0, :, 1, 2, 0] *= 0.2   # P(O=1) = 0.9
    >>> np.argwhere(retained_columns(s, spec)).tolist()
    [[2, 0]]
    """
    if not 0.0 <= float(margin) < 0.5:
        raise ValueError(f"margin must lie in [0, 0.5), got {margin}")
    st = np.ascontiguousarray(np.asarray(state))
    if st.shape != (2, 7, *spec.shape) or st.dtype != np.float32:
        raise ValueError(f"state must be a float32 filter state of shape {(2, 7, *spec.shape)}, "
                         f"got {st.dtype} {st.shape}")
    out = np.empty((spec.n_theta, spec.n_phi), dtype=np.bool_)
    _retained_kernel(st, np.float32(margin), out)
    return out


def direction_weights(spec: GridSpec, *, weighting: str = ExplorationConfig.span_weighting) -> NDArray[np.float64]:
    """``(n_theta, n_phi)`` weights summing to 1: solid angle of each column, or uniform.

    Solid angle of column ``(j, k)``: ``d_theta * (sin phi_hi - sin phi_lo)`` steradians.
    """
    if weighting not in SPAN_WEIGHTINGS:
        raise ValueError(f"weighting must be one of {SPAN_WEIGHTINGS}, got {weighting!r}")
    if weighting == "columns":
        w = np.ones((spec.n_theta, spec.n_phi))
    else:
        pe = spec.phi_edges
        w = np.broadcast_to(spec.d_theta * (np.sin(pe[1:]) - np.sin(pe[:-1]))[None, :], (spec.n_theta, spec.n_phi))
    return w / w.sum()


def span_of(observed: ArrayLike, weights: ArrayLike) -> float:
    """Exploration span: ``sum(weights[observed])`` for an observed mask and direction weights."""
    obs = np.asarray(observed, dtype=bool)
    w = np.asarray(weights, dtype=np.float64)
    if obs.shape != w.shape:
        raise ValueError(f"observed {obs.shape} and weights {w.shape} must have the same shape")
    return float(w[obs].sum())


class ExplorationSpan:
    """Accumulates which directions any sensor has observed; ``value`` is the span in [0, 1].

    >>> spec = GridSpec(n_rho=2, d_theta_deg=90.0, d_phi_deg=90.0)
    >>> span = ExplorationSpan(spec, config=ExplorationConfig(span_weighting="columns"))
    >>> L = np.ones((2, *spec.shape), dtype=np.float32); L[0, :, 0, :] = 0.2
    >>> span.observe(L)
    0.25
    """

    def __init__(self, spec: GridSpec, *, config: ExplorationConfig | None = None) -> None:
        self.spec = spec
        self.config = ExplorationConfig() if config is None else config
        self.weights = direction_weights(spec, weighting=self.config.span_weighting)
        self.observed = np.zeros((spec.n_theta, spec.n_phi), dtype=bool)

    def observe(self, *likelihoods: ArrayLike) -> float:
        """Mark the directions each likelihood informs; return the span so far."""
        for lik in likelihoods:
            self.observed |= observed_columns(lik, self.spec, informative_rtol=self.config.informative_rtol)
        return self.value

    @property
    def value(self) -> float:
        return span_of(self.observed, self.weights)

    def retained(self, state: ArrayLike, *, margin: float = RETAINED_MARGIN) -> float:
        """Retained span of a filter state (module docstring), with this span's weighting."""
        return span_of(retained_columns(state, self.spec, margin=margin), self.weights)

    def reset(self) -> None:
        self.observed[:] = False
