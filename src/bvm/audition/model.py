"""The Bayesian binaural sensor model (paper Fig. 6, docs/conventions.md section 5).

Variables: cell ``C``, occupancy ``O_C``, sound source ``S_C``, the ITD ``tau`` and the ILDs
``Delta L_k`` of the bands. Decomposition (Fig. 6)::

    P(C O_C S_C tau DL_1..K) = P(C) P(O_C | C) P(S_C | O_C) P(tau | S_C O_C C) prod_k P(DL_k | S_C O_C C)

with the table ``P(S_C = 1 | O_C = 0) = 0``, ``P(S_C = 1 | O_C = 1) = 0.5``. For ``S_C = 1`` the
cue densities are normals learned by calibration, as a function of the head-frame direction
(the ITD, as in the paper, of direction only; the ILDs of direction and distance); for
``S_C = 0`` they are broad: uniform on ``+-max_itd_s`` and ``+-ild_range_db``.

Question 1 (the map's sensor model)::

    P(Z | O_C C) = sum_S P(S_C | O_C) P(tau | S_C O_C C) prod_k P(DL_k | S_C O_C C)
    => P(Z | O=0) = D(Z),   P(Z | O=1) = 0.5 D(Z) + 0.5 N_C(Z)

with ``D = P(Z | S_C = 0)`` the density of the cues when the cell holds no source. So per cell
only the ratio ``P(Z|O=1) / P(Z|O=0) = 0.5 + 0.5 N_C(Z) / D(Z)`` matters; it is returned as the
pair ``(1, 0.5 + 0.5 exp(min(lr, max_log_ratio)))`` with ``lr = log N_C(Z) - log D(Z)``, floored
at ``lr >= 0`` when ``floor_at_broad`` (see :class:`~bvm.audition.config.AuditionConfig`).
The paper leaves ``D`` open; with ``no_source_density="mixture"`` (default) it is "one source,
somewhere else", the table's mixture ``M(Z) = sum_x P(x) N_x(Z)`` (``P(x)`` uniform over the
``n`` table entries), so that ``N_C / M = P(X = C | Z) / P(X = C) = n P(X = C | Z)``: question
2's posterior over the table feeds question 1. With the uniform broad ``B`` ("broad", as
printed) every entry whose normal beats a flat density is raised. Cells whose head-frame
elevation lies more than ``elevation_margin_deg`` outside the calibrated elevations, or whose
map-frame elevation is beyond ``neck_elevation_limit_deg``, get the ratio 1. Question 2:
``P(S_C = 1 | Z C)`` by Bayes' rule with ``P(S_C = 1) = 0.5 P(O_C = 1)``, and its maximum a
posteriori cell.

The ears are fixed in the head frame {H}; the map is in the neck frame {E}: the map
direction ``d_E`` of a cell is heard as the head direction ``d_H = R_EH^T d_E``. The
calibration tables live on a regular head-frame (elevation, azimuth) grid; per update the
log-ratio is computed once per table entry and gathered into the map's cells through an index
map cached per ``(GridSpec, R_EH)``.
"""

from __future__ import annotations

import json
import math
import zipfile
from collections import OrderedDict
from dataclasses import dataclass, field
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import expit, logsumexp

from bvm.audition.binaural import BinauralCues
from bvm.audition.config import AuditionConfig
from bvm.geometry import direction_to_angles, is_rotation
from bvm.grid import GridSpec, column_directions

if TYPE_CHECKING:  # pragma: no cover
    from bvm.audition.calibration import CalibrationPlan
    from bvm.hrtf import HRIRSet, SphereHead

__all__ = ["BinauralSensorModel", "MixtureSensorModel", "SourceEstimate", "P_SOURCE_GIVEN_OCCUPIED",
           "parabolic_peak_azimuth"]

#: Fig. 6 table: P(S_C = 1 | O_C = 1); P(S_C = 1 | O_C = 0) = 0.
P_SOURCE_GIVEN_OCCUPIED = 0.5
#: Index maps kept per model (one per recent (grid, head pose)).
_CACHE_SIZE = 8
_LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)
_FORMAT = "bvm-binaural-model-1"
_MIXTURE_FORMAT = "bvm-binaural-mixture-1"
#: Log-likelihood handicap per radian of map-frame elevation, used only to break exact MAP ties.
_TIE_BREAK = 1e-6


def front_back_mirror(azimuth: NDArray[np.float64], midline_rad: float = 0.0) -> NDArray[np.intp]:
    """Index of the front-back mirror ``2 m + pi - theta`` of every azimuth of a regular grid starting at
    -pi, reflected in the ears' acoustic midline at azimuth ``m = midline_rad`` (the nearest grid azimuth
    when the mirror is not on it).

    >>> az = np.radians(np.arange(-180.0, 180.0, 10.0))
    >>> [int(round(math.degrees(az[i]))) for i in front_back_mirror(az)[[18, 20]]]  # 0 -> 180, 20 -> 160
    [-180, 160]
    >>> int(round(math.degrees(az[front_back_mirror(az, math.radians(-10.0))[20]])))  # 20 -> 140
    140
    """
    n = azimuth.size
    d = 2.0 * math.pi / n
    return np.mod(np.rint((2.0 * midline_rad + math.pi - azimuth + math.pi) / d).astype(np.intp), n)


def front_back_term(lr_ild: NDArray[np.float64], mirror: NDArray[np.intp], axis: int = 1) -> NDArray[np.float64]:
    """``log 2 - log(1 + exp(L(mirror) - L))`` along the azimuth ``axis`` of the ILD log-ratios ``L``:
    log of twice the ILDs' posterior of this entry against its front-back mirror (<= log 2)."""
    return math.log(2.0) - np.logaddexp(0.0, np.take(lr_ild, mirror, axis=axis) - lr_ild)


class _IndexMap(NamedTuple):
    """Where a head pose puts the map's cells in the calibration table.

    ``flat`` ``(n_rho, n_theta, n_phi)``: each cell's flat table entry, ``direction * n_dist +
    distance``; ``heard``: the same with the columns that audition does not inform
    (head-frame elevation more than ``elevation_margin_deg`` outside the calibrated ones, or
    map-frame elevation beyond ``neck_elevation_limit_deg``) at the extra entry ``n_entries``;
    ``direction`` ``(n_theta, n_phi)``: each column's (elevation, azimuth) entry; ``distance``
    ``(n_rho,)``: each shell's distance entry.
    """

    flat: NDArray[np.intp]
    heard: NDArray[np.intp]
    direction: NDArray[np.intp]
    distance: NDArray[np.intp]


def _map_cell(raw: NDArray[np.float64], capped: NDArray[np.float64], index: _IndexMap, spec: GridSpec, *,
              n_dist: int) -> tuple[int, int, int]:
    """Question 2's MAP cell ``(i_rho, j_theta, k_phi)`` from the flat table log-ratios, raw and capped.

    Among the cells at the capped maximum, the largest uncapped evidence; directions the cues
    cannot tell apart (the elevations along one head-frame meridian, for a horizontal-only
    calibration) resolve toward the map's horizontal plane: the neck is level, and a talker's
    mouth is near it wherever the head happens to be tilted. Exact ties: the first cell in C
    order (what ``argmax`` over the cells gives). Only the columns that reach a top entry are
    scored, a few meridians rather than the whole grid.
    """
    n_theta, n_phi = index.direction.shape
    reached_dirs = np.zeros(raw.size // n_dist, dtype=bool)
    reached_dirs[index.direction.ravel()] = True
    dists = np.unique(index.distance)
    per_dir = capped.reshape(-1, n_dist)[:, dists]  # (n_directions, reached distances)
    top_value = per_dir[reached_dirs].max()
    top = capped == top_value  # per flat entry
    top_dirs = top.reshape(-1, n_dist)[:, dists].any(axis=1)
    cand = np.flatnonzero(top_dirs[index.direction.ravel()])  # candidate columns j * n_phi + k
    entries = index.direction.ravel()[cand][None, :] * n_dist + index.distance[:, None]  # (n_rho, n_cand)
    abs_el = np.abs(spec.phi_centers)[cand % n_phi]
    key = np.where(top[entries], raw[entries], -np.inf) - _TIE_BREAK * abs_el[None, :]
    rows, cols = np.nonzero(key == key.max())
    first = int(np.argmin(rows * (n_theta * n_phi) + cand[cols]))
    j, k = divmod(int(cand[cols[first]]), n_phi)
    return int(rows[first]), j, k


@dataclass(frozen=True)
class SourceEstimate:
    """Question 2: ``prob`` = P(S_C = 1 | Z C) per map cell (float32, ``spec.shape``) and the MAP cell
    centre ``(theta, phi, rho)`` (map frame, rad / m; NaN without a detection)."""

    prob: NDArray[np.float32]
    theta: float
    phi: float
    rho: float
    detected: bool


def parabolic_peak_azimuth(y: NDArray[np.float64], azimuth: NDArray[np.float64], j: int) -> float:
    """Azimuth (rad, in [-pi, pi)) of the peak ``j`` of log-domain values ``y`` on a regular periodic
    azimuth grid, refined by the vertex of the parabola through ``y[j - 1], y[j], y[j + 1]``
    (at most half a cell; none where the three are not concave).

    >>> az = np.radians(np.arange(-180.0, 180.0, 5.0))
    >>> y = -0.5 * ((np.degrees(az) - 21.0) / 8.0) ** 2
    >>> round(math.degrees(parabolic_peak_azimuth(y, az, int(np.argmax(y)))), 6)
    21.0
    """
    n = azimuth.size
    ym, y0, yp = float(y[(j - 1) % n]), float(y[j]), float(y[(j + 1) % n])
    den = ym - 2.0 * y0 + yp
    delta = float(np.clip(0.5 * (ym - yp) / den, -0.5, 0.5)) if den < 0 else 0.0
    theta = float(azimuth[j]) + delta * 2.0 * math.pi / n
    return (theta + math.pi) % (2.0 * math.pi) - math.pi


@dataclass(frozen=True, eq=False)
class BinauralSensorModel:
    """Calibrated cue normals on a head-frame direction grid (see the module docstring).

    Arrays: ``azimuth`` ``(n_az,)`` regular, starting at -pi; ``elevation`` ``(n_el,)``
    increasing; ``distance_m`` ``(n_dist,)`` increasing; ``itd_mean_s``/``itd_sd_s``
    ``(n_el, n_az)``; ``ild_mean_db``/``ild_sd_db`` ``(n_el, n_az, n_dist, n_bands)``;
    ``centre_frequencies_hz`` ``(n_bands,)``. ``provenance``: free text (JSON) on how it was made.
    ``itd_weight``, ``ild_weight``: tempering of the ITD term and of the sum of the ILD terms
    of the log-ratio (1 = the bands taken as independent; fitted by
    :func:`bvm.audition.multicondition.fit_tempering`). ``fb_weight``: weight of the ILDs'
    front-back term (0, the default, leaves it out; fitted by
    :func:`bvm.audition.multicondition.fit_tempering_fb`): with ``L(theta)`` the summed ILD
    log-ratio of an entry and ``L(pi - theta)`` that of its front-back mirror (same elevation
    and distance, same lateral angle),

        lr = w_itd lr_ITD + w_ild L(theta) + w_fb [log 2 - log(1 + exp(L(pi - theta) - L(theta)))],

    the bracket being ``log 2 P(this hemisphere | ILDs)`` of the mirror pair: bounded above by
    ``log 2``, equal for the two mirror images when the ILDs cannot tell them apart, so it
    decides front from back without pulling the lateral angle (left to the ITD, and to the
    ``w_ild`` term, which may then be small). ``midline_rad``: the head-frame azimuth of the ears'
    acoustic midline, in which that mirror (and the tracker's front-back fold) reflects: 0 for a
    calibrated model; :func:`bvm.audition.adaptation.adapt_model` moves it with the tables.
    """

    config: AuditionConfig
    azimuth: NDArray[np.float64]
    elevation: NDArray[np.float64]
    distance_m: NDArray[np.float64]
    itd_mean_s: NDArray[np.float64]
    itd_sd_s: NDArray[np.float64]
    ild_mean_db: NDArray[np.float64]
    ild_sd_db: NDArray[np.float64]
    centre_frequencies_hz: NDArray[np.float64]
    provenance: str = ""
    itd_weight: float = 1.0
    ild_weight: float = 1.0
    fb_weight: float = 0.0
    midline_rad: float = 0.0
    # per instance (not copied by dataclasses.replace): its index maps depend on the config
    _cache: OrderedDict = field(default_factory=OrderedDict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        n_az, n_el, n_d = self.azimuth.size, self.elevation.size, self.distance_m.size
        nb = self.config.n_bands
        shapes = {"itd_mean_s": (n_el, n_az), "itd_sd_s": (n_el, n_az),
                  "ild_mean_db": (n_el, n_az, n_d, nb), "ild_sd_db": (n_el, n_az, n_d, nb),
                  "centre_frequencies_hz": (nb,)}
        for name, shape in shapes.items():
            a = np.asarray(getattr(self, name), dtype=np.float64)
            if a.shape != shape:
                raise ValueError(f"{name} must have shape {shape}, got {a.shape}")
            if not np.all(np.isfinite(a)):
                raise ValueError(f"{name} contains NaN or infinite values")
            object.__setattr__(self, name, a)
        for name in ("itd_weight", "ild_weight"):
            w = getattr(self, name)
            if not (isinstance(w, (int, float)) and math.isfinite(w) and w > 0):
                raise ValueError(f"{name} must be a positive finite number, got {w!r}")
            object.__setattr__(self, name, float(w))
        w = self.fb_weight
        if isinstance(w, bool) or not (isinstance(w, (int, float)) and math.isfinite(w) and w >= 0):
            raise ValueError(f"fb_weight must be a finite number >= 0, got {w!r}")
        object.__setattr__(self, "fb_weight", float(w))
        m = self.midline_rad
        if isinstance(m, bool) or not (isinstance(m, (int, float)) and math.isfinite(m) and abs(m) < math.pi / 2):
            raise ValueError(f"midline_rad must be a finite azimuth within +-pi/2 rad, got {m!r}")
        object.__setattr__(self, "midline_rad", float(m))
        if np.any(self.itd_sd_s <= 0) or np.any(self.ild_sd_db <= 0):
            raise ValueError("calibrated standard deviations must be > 0")
        d_az = 2.0 * math.pi / n_az
        if n_az < 1 or not np.allclose(self.azimuth, -math.pi + d_az * np.arange(n_az), atol=1e-9):
            raise ValueError("azimuth must be the regular grid -pi + k 2pi / n_az")
        if np.any(np.diff(self.elevation) <= 0) or np.any(np.diff(self.distance_m) <= 0):
            raise ValueError("elevation and distance_m must be strictly increasing")
        if np.any(self.distance_m <= 0):
            raise ValueError("distance_m must be > 0 metres")
        # Quadratic-form terms of the ILD normals, per table entry (rows) and band (columns):
        # sum_k (x_k - mu_k)^2 / sd_k^2 + 2 log sd_k = x^2 . W - 2 x . A + (C . mask)
        nb = self.config.n_bands
        w = 1.0 / self.ild_sd_db.reshape(-1, nb) ** 2
        mu = self.ild_mean_db.reshape(-1, nb)
        object.__setattr__(self, "_ild_w", np.ascontiguousarray(w))
        object.__setattr__(self, "_ild_a", np.ascontiguousarray(mu * w))
        object.__setattr__(self, "_ild_c", np.ascontiguousarray(mu * mu * w + 2.0 * np.log(self.ild_sd_db.reshape(-1, nb))))

    # ------------------------------------------------------------------ cues
    def _check_cues(self, cues: BinauralCues) -> None:
        if not isinstance(cues, BinauralCues):
            raise TypeError(f"cues must be BinauralCues, got {type(cues).__name__}")
        if cues.fs_hz != self.config.fs_hz or cues.n_bands != self.config.n_bands or not np.allclose(
                cues.centre_frequencies_hz, self.centre_frequencies_hz):
            raise ValueError(
                f"cues come from a front end unlike the calibrated one (fs {cues.fs_hz} Hz, "
                f"{cues.n_bands} bands vs {self.config.fs_hz} Hz, {self.config.n_bands} bands): "
                "use BinauralFrontEnd(model.config)")

    def log_ratio_table(self, cues: BinauralCues) -> NDArray[np.float64]:
        """``lr = log N_C(Z) - log B(Z)`` per table entry ``(n_el, n_az, n_dist)`` (detected cues only)."""
        self._check_cues(cues)
        if not cues.detected:
            raise ValueError("log_ratio_table needs detected cues")
        c = self.config
        # ITD term: log N(tau; mu, sd) - log U(tau), U = 1 / (2 max_itd)
        tau = float(np.clip(cues.itd_s, -c.max_itd_s, c.max_itd_s))
        zt = (tau - self.itd_mean_s) / self.itd_sd_s
        lr_dir = -0.5 * zt * zt - np.log(self.itd_sd_s) - _LOG_SQRT_2PI + math.log(2.0 * c.max_itd_s)
        # ILD terms of the selected bands: sum_k [log N(DL_k; mu, sd) - log U(DL_k)], evaluated as
        # -0.5 sum_k [(x_k - mu_k)^2 / sd_k^2 + 2 log sd_k] through matrix-vector products
        m = cues.mask.astype(np.float64)
        x = np.where(cues.mask, np.clip(np.nan_to_num(cues.ild_db), -c.ild_range_db, c.ild_range_db), 0.0)
        quad = self._ild_w @ (x * x) - 2.0 * (self._ild_a @ x) + self._ild_c @ m  # type: ignore[attr-defined]
        lr_ild = -0.5 * quad + m.sum() * (math.log(2.0 * c.ild_range_db) - _LOG_SQRT_2PI)
        # tempered sum (the bands are not independent): w_itd lr_ITD + w_ild sum_k lr_ILD,k
        lr_ild = lr_ild.reshape(self.ild_mean_db.shape[:3])
        out = self.itd_weight * lr_dir[:, :, None] + self.ild_weight * lr_ild
        if self.fb_weight > 0.0:  # + w_fb [log 2 - log(1 + exp(L(pi - theta) - L(theta)))]
            out = out + self.fb_weight * front_back_term(lr_ild, front_back_mirror(self.azimuth, self.midline_rad))
        return out

    def itd_misfit_sd(self, cues: BinauralCues) -> float:
        """``|tau - mu_ITD(x*)| / sd_ITD(x*)`` at the table entry ``x*`` of largest log-ratio: how many of
        that entry's standard deviations the block's ITD lies from it (detected cues only).

        A single source's block sits within about 3.3 (the 99.9th percentile on the simulator's
        calibration sounds, ``benchmarks/bench_audition_gate.py``); two sources at once can give
        ILDs that favour a direction whose ITD the measured one contradicts.
        """
        return self._itd_misfit(cues, self.log_ratio_table(cues))

    def _itd_misfit(self, cues: BinauralCues, lr: NDArray[np.float64]) -> float:
        # |tau - mu_ITD(x*)| / sd_ITD(x*), x* = argmax_x lr(x): the table entry the whole cue set favours
        i, j, _ = np.unravel_index(int(np.argmax(lr)), lr.shape)
        c = self.config
        tau = float(np.clip(cues.itd_s, -c.max_itd_s, c.max_itd_s))
        return abs(tau - float(self.itd_mean_s[i, j])) / float(self.itd_sd_s[i, j])

    def _unexplained(self, cues: BinauralCues, lr: NDArray[np.float64]) -> bool:
        """Whether no single direction explains the cues (``config.max_itd_misfit_sd``)."""
        m = self.config.max_itd_misfit_sd
        return m is not None and self._itd_misfit(cues, lr) > m

    def capped_log_ratio_table(self, cues: BinauralCues) -> NDArray[np.float64]:
        """:meth:`log_ratio_table` clipped to ``+-config.max_log_ratio``: the evidence every question uses."""
        cap = self.config.max_log_ratio
        return np.clip(self.log_ratio_table(cues), -cap, cap)

    def localise(self, cues: BinauralCues) -> tuple[float, float, float]:
        """Head-frame MAP ``(theta, phi, distance_m)`` over the calibration table (NaN if no detection).

        The maximum of the capped log-ratio (ties within the cap broken by the uncapped value),
        its azimuth refined by a parabola through the neighbouring table azimuths (periodic).
        """
        if not cues.detected:
            self._check_cues(cues)
            return math.nan, math.nan, math.nan
        lr = self.log_ratio_table(cues)
        cap = self.config.max_log_ratio
        capped = np.clip(lr, -cap, cap)
        top = capped == capped.max()
        i, j, k = np.unravel_index(int(np.argmax(np.where(top, lr, -np.inf))), lr.shape)
        theta = parabolic_peak_azimuth(capped[i, :, k], self.azimuth, int(j))
        return theta, float(self.elevation[i]), float(self.distance_m[k])

    # ------------------------------------------------------------- map side
    def _index_map(self, spec: GridSpec, R_EH: NDArray[np.float64]) -> "_IndexMap":
        """Table entry of every map cell for a head pose (cached per ``(GridSpec, R_EH)``)."""
        key = (spec, R_EH.tobytes())
        hit = self._cache.get(key)
        if hit is not None:
            self._cache.move_to_end(key)
            return hit
        th, ph = direction_to_angles(column_directions(spec) @ R_EH)  # rows are d_H^T = d_E^T R_EH
        n_az = self.azimuth.size
        j = np.mod(np.rint((th + math.pi) / (2.0 * math.pi / n_az)).astype(np.intp), n_az)
        el = self.elevation
        if el.size > 1:
            mids = 0.5 * (el[1:] + el[:-1])
            i = np.searchsorted(mids, ph)
        else:
            i = np.zeros_like(j)
        lr = np.log(self.distance_m)
        mids_r = 0.5 * (lr[1:] + lr[:-1])
        k = np.searchsorted(mids_r, np.log(spec.rho_centers)).astype(np.intp)
        n_d = self.distance_m.size
        direction = (i * n_az + j).astype(np.intp, copy=False)  # (n_theta, n_phi)
        flat = direction[None, :, :] * n_d + k[:, None, None]
        c = self.config
        margin = math.radians(c.elevation_margin_deg)
        outside = (ph < el[0] - margin) | (ph > el[-1] + margin)  # (n_theta, n_phi)
        if c.neck_elevation_limit_deg < 90.0:  # and far from the map's horizontal plane
            outside = outside | (np.abs(spec.phi_centers)[None, :] > math.radians(c.neck_elevation_limit_deg))
        heard = np.where(outside[None, :, :], n_d * self.azimuth.size * el.size, flat)
        self._cache[key] = _IndexMap(flat, heard, direction, k)
        if len(self._cache) > _CACHE_SIZE:
            self._cache.popitem(last=False)
        return self._cache[key]

    @staticmethod
    def _check_pose(R_EH: ArrayLike | None) -> NDArray[np.float64]:
        R = np.eye(3) if R_EH is None else np.ascontiguousarray(R_EH, dtype=np.float64)
        if not is_rotation(R):
            raise ValueError("R_EH must be a 3x3 rotation matrix (head-to-map), see bvm.geometry.head_rotation")
        return R

    def likelihood(self, cues: BinauralCues, spec: GridSpec, *, R_EH: ArrayLike | None = None
                   ) -> NDArray[np.float32]:
        """Question 1: ``float32 (2, *spec.shape)``, ``[0] = P(Z|O=0)``, ``[1] = P(Z|O=1)`` up to a factor.

        ``R_EH``: head pose (head-to-map rotation, default identity). No detection, or cues no
        single direction explains (``config.max_itd_misfit_sd``), give the uninformative pair (1, 1)
        everywhere.
        """
        self._check_cues(cues)
        R = self._check_pose(R_EH)
        out = np.ones((2, *spec.shape), dtype=np.float32)
        if not cues.detected:
            return out
        c = self.config
        lr = self.log_ratio_table(cues)  # log N_C - log B per table entry
        if self._unexplained(cues, lr):
            return out
        if c.no_source_density == "mixture":
            # log N_C / M = log N_C / B - log sum_x P(x) N_x / B, P(x) = 1 / n:
            # = log P(X = C | Z) - log P(X = C)
            lr = lr - (logsumexp(lr) - math.log(lr.size))
        lo = 0.0 if c.floor_at_broad else -c.max_log_ratio
        # P(Z|O=1) / P(Z|O=0) = P(S=0|O=1) + P(S=1|O=1) N_C / D   (Fig. 6 table, question 1)
        ratio = ((1.0 - P_SOURCE_GIVEN_OCCUPIED)
                 + P_SOURCE_GIVEN_OCCUPIED * np.exp(np.clip(lr, lo, c.max_log_ratio))).astype(np.float32)
        # the columns nobody calibrated (or beyond the neck's limit) read the extra entry, ratio 1
        np.take(np.append(ratio.ravel(), np.float32(1.0)), self._index_map(spec, R).heard, out=out[1])
        return out

    def source_posterior(self, cues: BinauralCues, spec: GridSpec, *, R_EH: ArrayLike | None = None,
                         occupancy_prior: float = 0.5) -> SourceEstimate:
        """Question 2: P(S_C = 1 | Z C) per map cell and the MAP cell (map frame).

        ``P(S=1|Z,C) = N_C P(S=1) / (N_C P(S=1) + B P(S=0))`` with ``P(S=1) = 0.5 occupancy_prior``, with
        ``log N_C / B`` capped at ``+-config.max_log_ratio`` as in question 1. Cues no single
        direction explains (``config.max_itd_misfit_sd``) count as no detection, as in question 1.
        """
        self._check_cues(cues)
        R = self._check_pose(R_EH)
        if not 0.0 < occupancy_prior < 1.0:
            raise ValueError(f"occupancy_prior must be in (0, 1), got {occupancy_prior}")
        p_s = P_SOURCE_GIVEN_OCCUPIED * occupancy_prior
        table = self.log_ratio_table(cues) if cues.detected else None
        if table is None or self._unexplained(cues, table):
            return SourceEstimate(np.full(spec.shape, p_s, np.float32), math.nan, math.nan, math.nan, False)
        index = self._index_map(spec, R)
        cap = self.config.max_log_ratio
        raw = table.ravel()
        capped = np.clip(raw, -cap, cap)
        # P(S=1|Z,C) per table entry, then gathered into the cells (expit is elementwise: the same
        # numbers as per cell, without 324,000 exponentials)
        prob = np.take(expit(capped + math.log(p_s / (1.0 - p_s))).astype(np.float32), index.flat)
        i, j, k = _map_cell(raw, capped, index, spec, n_dist=self.distance_m.size)
        return SourceEstimate(prob, float(spec.theta_centers[j]), float(spec.phi_centers[k]),
                              float(spec.rho_centers[i]), True)

    # ----------------------------------------------------------- persistence
    _ARRAYS = ("azimuth", "elevation", "distance_m", "itd_mean_s", "itd_sd_s", "ild_mean_db",
               "ild_sd_db", "centre_frequencies_hz")

    def save(self, path: str | Path) -> Path:
        """Write the model to an ``.npz`` file (arrays + config JSON)."""
        path = Path(path)
        meta = json.dumps({"format": _FORMAT, "config": self.config.to_dict(), "provenance": self.provenance,
                           "itd_weight": self.itd_weight, "ild_weight": self.ild_weight,
                           "fb_weight": self.fb_weight, "midline_rad": self.midline_rad})
        with path.open("wb") as f:
            np.savez_compressed(f, meta=np.array(meta), **{k: getattr(self, k) for k in self._ARRAYS})
        return path

    @classmethod
    def load(cls, path: str | Path) -> "BinauralSensorModel":
        """Read a model written by :meth:`save`."""
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"binaural model file not found: {path} (make one with bvm calibrate-audio)")
        try:
            with np.load(path, allow_pickle=False) as d:
                if "meta" not in d.files:
                    raise ValueError(f"{path} is not a bvm binaural model file (no 'meta' entry)")
                meta = json.loads(str(d["meta"]))
                if isinstance(meta, dict) and meta.get("format") == _MIXTURE_FORMAT:
                    is_mixture = True
                elif not isinstance(meta, dict) or meta.get("format") != _FORMAT:
                    found = meta.get("format") if isinstance(meta, dict) else meta
                    raise ValueError(f"{path}: unknown format {found!r}, expected {_FORMAT!r}")
                else:
                    is_mixture = False
                arrays = {k: np.asarray(d[k]) for k in cls._ARRAYS}
                comp_arrays = [{k: np.asarray(d[f"c{i}_{k}"]) for k in cls._ARRAYS[3:7]}
                               for i in range(int(meta.get("n_components", 0)))] if is_mixture else []
            cfg = dict(meta["config"])
            cfg.setdefault("itd_method", "summary")  # files written before the option: the summary ITD
            config = AuditionConfig.from_dict(cfg)
            w = {"itd_weight": float(meta.get("itd_weight", 1.0)), "ild_weight": float(meta.get("ild_weight", 1.0)),
                 "fb_weight": float(meta.get("fb_weight", 0.0))}
            midline = float(meta.get("midline_rad", 0.0))  # files written before adaptation: 0
            if is_mixture:  # a mixture file read through either class gives the mixture
                grid = {k: arrays[k] for k in ("azimuth", "elevation", "distance_m", "centre_frequencies_hz")}
                comps = tuple(BinauralSensorModel(config=config, **grid, **ca, **cw, midline_rad=midline)
                              for ca, cw in zip(comp_arrays, meta["component_weights"]))
                return MixtureSensorModel(config=config, provenance=meta["provenance"], **w, **arrays,
                                          midline_rad=midline, components=comps, log_prior=tuple(meta["log_prior"]))
            return cls(config=config, provenance=meta["provenance"], **w, **arrays, midline_rad=midline)
        except (EOFError, OSError, KeyError, TypeError, ValueError, zipfile.BadZipFile) as exc:
            # empty, truncated or damaged files, missing arrays, bad JSON, a config out of range
            if isinstance(exc, ValueError) and str(path) in str(exc):
                raise
            raise ValueError(f"{path} is not a readable bvm binaural model file ({type(exc).__name__}: {exc}); "
                             "make a new one with bvm calibrate-audio") from exc

    @classmethod
    def calibrate(cls, source: "HRIRSet | SphereHead", sounds: "Sequence[tuple[NDArray[np.float64], float]]",
                  *, config: AuditionConfig | None = None, plan: "CalibrationPlan | None" = None,
                  progress: bool = False) -> "BinauralSensorModel":
        """Calibrate by descriptive statistical learning; see :func:`bvm.audition.calibration.calibrate`."""
        from bvm.audition.calibration import calibrate

        return calibrate(source, sounds, config=config, plan=plan, progress=progress)


@dataclass(frozen=True, eq=False)
class MixtureSensorModel(BinauralSensorModel):
    """A mixture of calibrated cue tables (a hierarchical model over calibration groups).

    The arrays of the class itself are component 0 (the pooled table of every head and
    condition); ``components`` are the ``K`` group tables (e.g. one per calibration head, or per
    head and anechoic / reverberant condition), each a :class:`BinauralSensorModel` on the same
    azimuth, elevation, distance grid and front end, with its own tempering weights.
    ``log_prior``: ``log pi_k`` of the ``K + 1`` components (pooled first; normalised here;
    empty: uniform). With ``lr_k = log N_{C,k}(Z) - log B(Z)`` the (tempered) log-ratio of
    component ``k`` (:meth:`BinauralSensorModel.log_ratio_table`), the mixture density of the cues
    is ``N_C(Z) = sum_k pi_k N_{C,k}(Z)``, so

        lr = log N_C(Z) - log B(Z) = logsumexp_k (log pi_k + lr_k).

    On a head of the calibration, its own group's table (its means, its spreads) dominates the
    sum; on a head the calibration did not see, the best-fitting group or the pooled table does.
    Every question (``likelihood``, ``source_posterior``, ``localise``, the tracker) goes through
    :meth:`log_ratio_table` and so uses the mixture, capped as for one table.
    """

    components: tuple[BinauralSensorModel, ...] = ()
    log_prior: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        super().__post_init__()
        comps = tuple(self.components)
        if len(comps) == 0:
            raise ValueError("MixtureSensorModel needs at least one component besides the pooled table")
        for i, c in enumerate(comps):
            if type(c) is not BinauralSensorModel:
                raise TypeError(f"components[{i}] must be a BinauralSensorModel (not a mixture), "
                                f"got {type(c).__name__}")
            if c.config != self.config:
                raise ValueError(f"components[{i}] has another AuditionConfig than the pooled table")
            for name in ("azimuth", "elevation", "distance_m", "centre_frequencies_hz"):
                if not np.array_equal(getattr(c, name), getattr(self, name)):
                    raise ValueError(f"components[{i}].{name} differs from the pooled table's")
            if c.midline_rad != self.midline_rad:
                raise ValueError(f"components[{i}].midline_rad differs from the pooled table's")
        object.__setattr__(self, "components", comps)
        lp = np.zeros(len(comps) + 1) if len(self.log_prior) == 0 else np.asarray(self.log_prior, dtype=np.float64)
        if lp.shape != (len(comps) + 1,) or not np.all(np.isfinite(lp)):
            raise ValueError(f"log_prior must hold {len(comps) + 1} finite log weights (pooled first), "
                             f"got {self.log_prior!r}")
        # pi_k = exp(log_prior_k) / sum_j exp(log_prior_j)
        object.__setattr__(self, "log_prior", tuple(float(v) for v in lp - logsumexp(lp)))

    def log_ratio_table(self, cues: BinauralCues) -> NDArray[np.float64]:
        """``logsumexp_k (log pi_k + lr_k)`` per table entry ``(n_el, n_az, n_dist)`` (see the class docstring)."""
        lrs = [BinauralSensorModel.log_ratio_table(self, cues)] + [c.log_ratio_table(cues) for c in self.components]
        lp = np.asarray(self.log_prior)[:, None, None, None]
        return logsumexp(np.stack(lrs) + lp, axis=0)

    def save(self, path: str | Path) -> Path:
        """Write the pooled table, the components and their weights to one ``.npz`` file
        (read back by :meth:`BinauralSensorModel.load` or :meth:`MixtureSensorModel.load`)."""
        path = Path(path)
        meta = json.dumps({"format": _MIXTURE_FORMAT, "config": self.config.to_dict(), "provenance": self.provenance,
                           "itd_weight": self.itd_weight, "ild_weight": self.ild_weight, "fb_weight": self.fb_weight,
                           "midline_rad": self.midline_rad, "n_components": len(self.components), "log_prior": list(self.log_prior),
                           "component_weights": [{"itd_weight": c.itd_weight, "ild_weight": c.ild_weight,
                                                  "fb_weight": c.fb_weight} for c in self.components]})
        arrays = {k: getattr(self, k) for k in self._ARRAYS}
        for i, c in enumerate(self.components):
            arrays.update({f"c{i}_{k}": getattr(c, k) for k in self._ARRAYS[3:7]})
        with path.open("wb") as f:
            np.savez_compressed(f, meta=np.array(meta), **arrays)
        return path
