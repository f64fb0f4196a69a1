"""Vision teaches audition: the loop adapts its binaural model to the head it runs on (an addition).

A binaural model calibrated on other heads misreads a new head systematically: its acoustic midline
can be turned from the head frame, its ITDs scaled (:mod:`bvm.audition.adaptation`). A robot can
measure both without a calibration session, because its cameras see the talker it hears. This
module turns what the loop already has into labels for :func:`bvm.audition.fit_adaptation`:

1. **The visual label** (:func:`visual_label`). The newest vision frame (at most
   ``max_frame_age_s`` old) ranges surfaces column by column (:func:`bvm.loop.evidence.frame_findings`:
   a distance index, *free* or *unknown*, and whether it informed the column at all). Around the
   direction a block is heard from (the current model's MAP, head frame), the nearest ranged
   surface within ``search_radius_deg`` seeds a *foreground blob*: the 4-connected columns ranged
   within ``depth_margin_cells`` distance cells behind the seed. A talker stands in front of what
   is behind it, so the blob is the talker. Where something nearer stands beside the talker, in
   the search cone, that rule labels it instead; ``label_seed="angle"`` seeds the blob at the
   ranged column nearest in *angle* to the heard direction, the blob then spanning
   ``depth_margin_cells`` on either side of it (it needs the heard direction to fall on the talker;
   docs/audition-benchmark.md, audition12); ``label_seed="angle_then_depth"`` takes the angle
   seed's label and, where that is refused (the heard direction on what stands behind the talker),
   the depth seed's (audition13). The blob's label is the azimuth of its mean
   direction, in the head frame (``d_H = R_EH^T d_E``). The label is refused when the blob is
   smaller than ``min_columns``, wider than ``max_width_deg`` of azimuth (a wall, a table top), or
   when on one of its elevation rows the frame informs no column within ``side_view_deg`` beside
   it on either side (the view may end there, and the centre of what is seen would not be the
   talker's; a silhouette's own stereo dropouts are narrower).
2. **The gate.** The block is kept when its heard azimuth lies within ``gate_deg`` of the label:
   the label is the direction of *something* in front, the gate ties it to the block's sound (a
   block heard from the back, or from a loudspeaker beside the talker, is not a label of it).
   The fit's outlier term absorbs the gated blocks that still belong to another sound.
3. **The fit.** After ``min_labels`` kept blocks and every ``refit_every`` new ones, the *base*
   model (the one the loop started with) is adapted on the newest ``max_labels`` blocks
   (:func:`bvm.audition.fit_adaptation` with ``adaptation``, then :func:`bvm.audition.adapt_model`)
   and the loop hears through the adapted model from the next step on. Fitting the base model
   each time, not the last adapted one, keeps one bad batch from compounding. By default the
   fit is the midline alone (:data:`LOOP_ADAPTATION`): the head turns to look at what it hears,
   so the labels bunch within a few degrees of the front (10th-90th percentile -4.5 to +5.6 deg
   on the calibration head, ``summary()["label_azimuth_deg"]``), where the ITD scale, a slope,
   is not identified; fitted there it wandered to 0.83-0.92 anechoic and 1.13-1.15 in a room on
   the calibration head, whose true scale is 1 (docs/audition-benchmark.md, audition10).

Limits: the label is the blob's azimuthal centre, taken as the mouth's (a person is left-right
symmetric to within a few degrees); only the azimuth is labelled (the models are horizontal-plane);
the fit runs inside the step that completes a batch (0.2-1.2 s for the simulator's single-table
model on 2 cores, 6-7 s for a mixture over 24 blocks: the step is late by that much, which the
simulated clock does not see and a real-time loop would).

>>> import numpy as np
>>> from bvm.grid import GridSpec
>>> from bvm.loop.evidence import FREE
>>> spec = GridSpec(n_rho=4, d_theta_deg=2.0, d_phi_deg=2.0)
>>> found = np.full(spec.shape[1:], FREE)          # a frame that sees everything free...
>>> j = np.abs(np.degrees(spec.theta_centers) - 20.0) < 5.0
>>> k = np.abs(np.degrees(spec.phi_centers)) < 9.0
>>> found[np.ix_(j, k)] = 2                        # ...but a blob 10 deg wide ranged at cell 2, at +20 deg
>>> in_view = np.ones(spec.shape[1:], bool)
>>> label = visual_label(found, in_view, spec, np.eye(3), heard_azimuth_rad=np.radians(14.0))
>>> round(float(np.degrees(label)), 3)
20.0
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from bvm._config_io import checked_kwargs
from bvm.audition import (AdaptationConfig, BinauralCues, BinauralSensorModel, HeadAdaptation, adapt_model,
                          fit_adaptation)
from bvm.geometry import direction_to_angles
from bvm.grid import GridSpec, column_directions

__all__ = ["CrossModalConfig", "LABEL_SEEDS", "visual_label", "LabelledBlock", "AdaptationFit", "CrossModalAdapter", "LOOP_ADAPTATION"]

#: The loop's fit: the midline alone (module docstring, step 3); ``AdaptationConfig()`` adds the ITD scale.
LOOP_ADAPTATION = AdaptationConfig(n_itd_scales=1)
#: Where a visual label's blob starts (:class:`CrossModalConfig` ``label_seed``).
LABEL_SEEDS = ("depth", "angle", "angle_then_depth")
#: 4-connectivity of the blob (columns sharing an edge in azimuth or elevation).
_FOUR_CONNECTED = ndimage.generate_binary_structure(2, 1)


@dataclass(frozen=True)
class CrossModalConfig:
    """Options of :class:`CrossModalAdapter` (the module docstring's steps).

    ``search_radius_deg``: how far from the heard direction the blob's seed may lie (great
    circle), degrees; it must cover the error of the model being adapted. ``depth_margin_cells``:
    distance cells by which the blob's columns may lie behind the seed (a person's front is
    rounded). ``min_columns``: the smallest blob. ``max_width_deg``: the widest blob, azimuth,
    degrees. ``gate_deg``: the largest |heard - label| azimuth of a kept block, degrees.
    ``side_view_deg``: on each elevation row of the blob, how far beside it (azimuth, degrees) the
    frame must inform some column on both sides (else the talker may go on out of view).
    ``max_frame_age_s``: the oldest vision frame a block may be labelled with, seconds.
    ``min_labels``, ``refit_every``, ``max_labels``: kept blocks before the first fit, between
    fits, and the most a fit uses (the newest). ``adaptation``: the fit's priors and grid
    (default :data:`LOOP_ADAPTATION`, the midline alone; ``AdaptationConfig()`` also fits the ITD scale).
    ``label_seed``: where the blob starts, one of :data:`LABEL_SEEDS`: ``"depth"`` (the nearest
    ranged column in the search cone, the default), ``"angle"`` (the ranged column nearest the
    heard direction) or ``"angle_then_depth"`` (the angle seed, and the depth seed where the angle
    seed's blob is refused; module docstring, step 1).
    """

    search_radius_deg: float = 20.0
    depth_margin_cells: int = 1
    min_columns: int = 6
    max_width_deg: float = 30.0
    gate_deg: float = 20.0
    side_view_deg: float = 8.0
    max_frame_age_s: float = 0.3
    min_labels: int = 12
    refit_every: int = 12
    max_labels: int = 120
    adaptation: AdaptationConfig = LOOP_ADAPTATION
    label_seed: str = "depth"

    def __post_init__(self) -> None:
        if self.label_seed not in LABEL_SEEDS:
            raise ValueError(f"label_seed must be one of {LABEL_SEEDS}, got {self.label_seed!r}")
        if isinstance(self.max_frame_age_s, bool) or not (isinstance(self.max_frame_age_s, (int, float))
                                                           and 0.0 <= self.max_frame_age_s < math.inf):
            raise ValueError(f"max_frame_age_s must be a number of seconds >= 0, got {self.max_frame_age_s!r}")
        for name in ("search_radius_deg", "max_width_deg", "gate_deg", "side_view_deg"):
            v = getattr(self, name)
            if isinstance(v, bool) or not (isinstance(v, (int, float)) and 0.0 < v <= 180.0):
                raise ValueError(f"{name} must be an angle in (0, 180] degrees, got {v!r}")
        for name, lo in (("depth_margin_cells", 0), ("min_columns", 1), ("min_labels", 1), ("refit_every", 1),
                         ("max_labels", 1)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < lo:
                raise ValueError(f"{name} must be an integer >= {lo}, got {v!r}")
        if self.max_labels < self.min_labels:
            raise ValueError(f"max_labels ({self.max_labels}) must be at least min_labels ({self.min_labels})")
        if not isinstance(self.adaptation, AdaptationConfig):
            raise TypeError(f"adaptation must be an AdaptationConfig, got {type(self.adaptation).__name__}")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "CrossModalConfig":
        return cls(**checked_kwargs(cls, d))


def _head_angles(spec: GridSpec, R_EH: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Head-frame azimuth and elevation ``(n_theta, n_phi)`` of every column's centre."""
    return direction_to_angles(column_directions(spec) @ R_EH)  # rows are d_H^T = d_E^T R_EH


def visual_label(found: NDArray[np.integer], informed: NDArray[np.bool_], spec: GridSpec, R_EH: NDArray[np.float64],
                 *, heard_azimuth_rad: float, heard_elevation_rad: float = 0.0,
                 config: CrossModalConfig | None = None) -> float | None:
    """Head-frame azimuth (rad) of the foreground blob a vision frame ranged near a heard direction.

    ``found``, ``informed``: ``(n_theta, n_phi)`` what the frame found per column and whether it
    informed it at all (:func:`bvm.loop.evidence.frame_findings`: a distance index, ``FREE`` or
    ``UNKNOWN``); ``R_EH``: the head pose of the frame (head-to-map); ``heard_*``: the block's
    heard direction, head frame, radians. ``None`` when no blob passes the module docstring's tests.
    """
    config = CrossModalConfig() if config is None else config
    found, informed = np.asarray(found), np.asarray(informed, dtype=bool)
    if found.shape != spec.shape[1:] or informed.shape != spec.shape[1:]:
        raise ValueError(f"found and informed must have the grid's column shape {spec.shape[1:]}, "
                         f"got {found.shape} and {informed.shape}")
    if not (math.isfinite(heard_azimuth_rad) and math.isfinite(heard_elevation_rad)):
        raise ValueError(f"the heard direction must be finite, got ({heard_azimuth_rad}, {heard_elevation_rad})")
    th, ph = _head_angles(spec, np.asarray(R_EH, dtype=np.float64))
    cos_angle = (np.cos(ph) * math.cos(heard_elevation_rad) * np.cos(th - heard_azimuth_rad)
                 + np.sin(ph) * math.sin(heard_elevation_rad))
    near = (cos_angle >= math.cos(math.radians(config.search_radius_deg))) & (found >= 0)
    if not near.any():
        return None
    if config.label_seed == "angle_then_depth":  # the angle seed where it labels, else the depth seed
        got = _blob_label(found, informed, spec, th, ph, cos_angle, near, by_depth=False, config=config)
        return got if got is not None else _blob_label(found, informed, spec, th, ph, cos_angle, near,
                                                       by_depth=True, config=config)
    return _blob_label(found, informed, spec, th, ph, cos_angle, near, by_depth=config.label_seed == "depth",
                       config=config)


def _blob_label(found: NDArray[np.integer], informed: NDArray[np.bool_], spec: GridSpec, th: NDArray[np.float64],
                ph: NDArray[np.float64], cos_angle: NDArray[np.float64], near: NDArray[np.bool_], *, by_depth: bool,
                config: CrossModalConfig) -> float | None:
    """The label of the blob seeded by depth or by angle in the cone ``near`` (:func:`visual_label`);
    ``th``, ``ph``: the columns' head-frame angles, ``cos_angle``: their cosine to the heard direction."""
    # the seed: by depth, the column at the nearest depth closest to the heard direction, the blob
    # reaching behind it; by angle, the ranged column closest to the heard direction, the blob
    # reaching both ways in depth
    candidates = near & (found == int(found[near].min())) if by_depth else near
    seed = np.unravel_index(int(np.argmax(np.where(candidates, cos_angle, -np.inf))), found.shape)
    d, margin = int(found[seed]), config.depth_margin_cells
    lo, hi = (d, d + margin) if by_depth else (max(d - margin, 0), d + margin)
    labels, _ = ndimage.label((found >= lo) & (found <= hi), structure=_FOUR_CONNECTED)
    blob = labels == labels[seed]
    if int(blob.sum()) < config.min_columns or not _in_view_beside(blob, informed, spec, config.side_view_deg):
        return None
    blob_th = th[blob]
    # the mean direction's azimuth (head frame), and the width about it
    mean_az = math.atan2(float(np.sum(np.cos(ph[blob]) * np.sin(blob_th))),
                         float(np.sum(np.cos(ph[blob]) * np.cos(blob_th))))
    spread = np.degrees(np.angle(np.exp(1j * (blob_th - mean_az))))
    if float(spread.max() - spread.min()) > config.max_width_deg:
        return None
    return mean_az


def _in_view_beside(blob: NDArray[np.bool_], informed: NDArray[np.bool_], spec: GridSpec, side_deg: float) -> bool:
    """Whether, on every elevation row of the blob, the frame informs some column within ``side_deg``
    of azimuth to each side of it (the view goes on beyond the blob; a silhouette's own dropouts
    are narrower)."""
    n_theta = spec.shape[1]
    w = max(1, int(math.ceil(side_deg / spec.d_theta_deg)))
    for k in np.flatnonzero(blob.any(axis=0)):
        j = np.flatnonzero(blob[:, k])
        lo, hi = int(j.min()), int(j.max())
        left, right = np.arange(lo - w, lo), np.arange(hi + 1, hi + 1 + w)
        if spec.theta_wraps:
            left, right = left % n_theta, right % n_theta
        elif lo - w < 0 or hi + w >= n_theta:
            return False
        if not (informed[left, k].any() and informed[right, k].any()):
            return False
    return True


@dataclass(frozen=True)
class LabelledBlock:
    """One detected block the adapter considered: time ``t`` (s), heard azimuth (head frame, rad,
    through the model in use then), the visual label (rad, NaN when refused), whether it was kept,
    and the azimuth the base model (as calibrated) hears in the same block (rad; a diagnostic: after
    a fit, the paired comparison of the fit on the very same blocks)."""

    t: float
    heard_azimuth_rad: float
    label_azimuth_rad: float
    kept: bool
    unadapted_azimuth_rad: float


@dataclass(frozen=True)
class AdaptationFit:
    """One refit: at time ``t`` (s), what :func:`bvm.audition.fit_adaptation` found on the kept
    blocks (``result``: offset, ITD scale, their sds, log-score gain, the scale's log evidence
    ratio, blocks used) and the fit's wall time ``fit_s`` (s)."""

    t: float
    result: HeadAdaptation
    fit_s: float


def _fit_summary(f: AdaptationFit) -> dict[str, Any]:
    """One fit for ``metrics.json`` (:meth:`CrossModalAdapter.summary`), angles in degrees."""
    r = f.result
    return {"t_s": f.t, "n_blocks": r.n_blocks, "offset_deg": math.degrees(r.offset_rad),
            "offset_sd_deg": math.degrees(r.offset_sd_rad), "itd_scale": r.itd_scale, "itd_scale_sd": r.itd_scale_sd,
            "log_score_gain_nats": r.log_score_gain, "log_evidence_ratio_nats": r.log_evidence_ratio,
            "scale_fitted": r.scale_fitted, "fit_s": f.fit_s}


class CrossModalAdapter:
    """The loop's teacher of audition (module docstring): give it each step's vision findings and
    detected blocks (:meth:`observe`), read :attr:`model` after :meth:`refit_due` / :meth:`refit`."""

    def __init__(self, model: BinauralSensorModel, spec: GridSpec, *, config: CrossModalConfig | None = None
                 ) -> None:
        if not isinstance(model, BinauralSensorModel):
            raise TypeError(f"model must be a BinauralSensorModel, got {type(model).__name__}")
        self.config = CrossModalConfig() if config is None else config
        if not isinstance(self.config, CrossModalConfig):
            raise TypeError(f"config must be a CrossModalConfig, got {type(self.config).__name__}")
        self.base_model, self.model, self.spec = model, model, spec
        self._cues: list[BinauralCues] = []
        self._labels: list[float] = []
        self._since_fit = 0
        self.blocks: list[LabelledBlock] = []
        self.fits: list[AdaptationFit] = []

    @property
    def n_kept(self) -> int:
        """Kept (labelled) blocks so far."""
        return sum(b.kept for b in self.blocks)

    def observe(self, t: float, cues: BinauralCues, frame: tuple[NDArray[np.intp], NDArray[np.bool_]] | None,
                R_EH: NDArray[np.float64]) -> LabelledBlock | None:
        """Consider one block heard at ``t`` (s) with the head at ``R_EH``; ``frame``: the newest vision
        frame's ``(found, informed)`` (:func:`bvm.loop.evidence.frame_findings`) if one is recent
        enough (``max_frame_age_s``), else None. Returns its record (None if not detected)."""
        if not cues.detected:
            return None
        heard, heard_el, _ = self.model.localise(cues)
        label = math.nan
        if frame is not None:
            got = visual_label(*frame, self.spec, R_EH, heard_azimuth_rad=heard, heard_elevation_rad=heard_el,
                               config=self.config)
            label = math.nan if got is None else got
        diff = abs(math.remainder(heard - label, 2.0 * math.pi)) if math.isfinite(label) else math.inf
        kept = diff <= math.radians(self.config.gate_deg)
        if kept:
            self._cues.append(cues)
            self._labels.append(label)
            self._since_fit += 1
            if len(self._labels) > self.config.max_labels:  # keep the newest
                del self._cues[0], self._labels[0]
        unadapted = self.base_model.localise(cues)[0] if self.fits else heard
        rec = LabelledBlock(t=float(t), heard_azimuth_rad=float(heard), label_azimuth_rad=float(label), kept=kept,
                            unadapted_azimuth_rad=float(unadapted))
        self.blocks.append(rec)
        return rec

    def refit_due(self) -> bool:
        """Whether enough new labels arrived for a (re)fit."""
        need = self.config.min_labels if not self.fits else self.config.refit_every
        return len(self._labels) >= self.config.min_labels and self._since_fit >= need

    def summary(self) -> dict[str, Any]:
        """What the adapter did, for ``metrics.json``: blocks considered, given a visual label, and
        kept (the heard azimuth within the gate of the label), and every fit
        (time, blocks, midline offset and its sd in degrees, ITD scale and its sd, log-score gain
        in nats, the log evidence ratio of the ITD scale in nats and whether it was fitted, wall time
        in seconds); and where the kept labels lie (head-frame azimuth, degrees: 10th percentile,
        median, 90th percentile; None before the first): the ITD scale is a slope, which labels
        bunched near the front, where the head turns to look at a talker, hardly constrain."""
        kept = np.degrees([b.label_azimuth_rad for b in self.blocks if b.kept])
        spread = (dict(zip(("p10", "median", "p90"), np.percentile(kept, (10.0, 50.0, 90.0)).tolist()))
                  if kept.size else None)
        return {
            "n_blocks": len(self.blocks),
            "n_visual_labels": sum(math.isfinite(b.label_azimuth_rad) for b in self.blocks),
            "n_labelled": self.n_kept,
            "label_azimuth_deg": spread,
            "fits": [_fit_summary(f) for f in self.fits],
        }

    def refit(self, t: float) -> AdaptationFit:
        """Fit the base model on the kept blocks and hear through the result from now on."""
        c0 = time.perf_counter()
        fit = fit_adaptation(self.base_model, self._cues, self._labels, config=self.config.adaptation)
        self.model = adapt_model(self.base_model, offset_rad=fit.offset_rad, itd_scale=fit.itd_scale)
        rec = AdaptationFit(t=float(t), result=fit, fit_s=time.perf_counter() - c0)
        self.fits.append(rec)
        self._since_fit = 0
        return rec
