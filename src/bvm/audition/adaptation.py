"""Adapting a calibrated binaural model to the head it runs on, from blocks of known direction.

A model calibrated on other heads misreads a new head in two systematic ways that a few
labelled blocks reveal (docs/audition-benchmark.md, audition7): the new head's acoustic
midline can be turned from the frame its directions are given in (FABIAN's ITDs cross zero
3 deg to the right of its labelled front; a robot's ears, however the head was mounted), and its
ITDs are scaled by its size. The labels come from another sense, e.g. the cameras' direction of a talker they
see. Two parameters, ``delta`` (the head-frame azimuth of the new head's acoustic midline, rad)
and ``s`` (its ITD scale), give the adapted tables, for every elevation, distance and band::

    mu_ITD'(theta) = s mu_ITD(theta - delta)     sd_ITD'(theta) = s sd_ITD(theta - delta)
    mu_ILD'(theta) =   mu_ILD(theta - delta)     sd_ILD'(theta) =   sd_ILD(theta - delta)

(the new head hears a source at ``theta`` as the calibrated heads hear one at ``theta - delta``,
with the ITD ``tau' = s tau``, so its normal scales with it), the tables interpolated linearly
on their periodic azimuth grid, and the front-back mirror reflected in the moved midline
(``midline_rad``: the ILDs' front-back term and the tracker's fold pair ``theta`` with
``2 delta + pi - theta``).

Fit (:func:`fit_adaptation`), the maximum a posteriori ``(delta, s)`` on a grid::

    log P(delta, s | Z, labels) = sum_b log P(Z_b | label_b; delta, s)
                                  + log N(delta; 0, sd_delta) + log N(log s; 0, sd_s) + const
    P(Z | label; delta, s) / B(Z) = (1 - eps) sum_j w_j(label - delta) exp(lr_s(a_j; Z)) + eps

the cue density at the labelled direction (relative to the broad density ``B``, which does not
depend on the parameters): ``lr_s(a_j; Z)`` the log-ratio of the model scaled by ``s``
(``delta = 0``) at its table azimuth ``a_j`` on the label's elevation row, tempered as the model
is and averaged over its distances (uniform); ``w_j(x)`` the weights of a wrapped normal of
``sd_label`` at ``a_j - x`` (summing to 1: where the source is, given its label); ``eps`` the
probability that a labelled block is misheard (another sound, a strong reflection) or
mislabelled, whose cues then follow ``B``: without it one such block would pull the fit as far as
it likes. The shifted model's log-ratio at ``a_j + delta`` is ``lr_s(a_j)``, so one table per
scale serves every offset. (The conditional ``P(label | Z)``, the posterior at the label, is
biased here: it normalises over every direction while the labels come from a narrow field of
view, and on synthetic blocks it inflated the ITD scale, 1.15-1.2 for a true 1.08.)

Whether the labels support a scale at all (``itd_scale_choice="evidence"``): the marginal
likelihoods of the two models on the same grid, the priors normalised over their grid points,

    log E_s = logsumexp_{delta, s} [ L(delta, s) + log p(delta) + log p(s) ]     (offset and scale)
    log E_1 = logsumexp_{delta}    [ L(delta, 1) + log p(delta) ]                (offset alone)

(``L`` the summed label scores above), and the scale is fitted only when ``log E_s > log E_1``
(even prior odds). The ratio pays for the scale's freedom (Occam's factor: a scale the labels
leave as loose as its prior costs nothing; one they pull away from 1 only a little costs the
prior mass it leaves). It counts the blocks as independent, as ``L`` does: where their errors
are shared (one talker's place in one room, its reflections in every block) it is overconfident,
and in the simulated loop it bought the room's scale in every fit (docs/audition-benchmark.md,
audition10, where it is measured; offline it was no better a guide than fitting the scale
always or never).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import logsumexp

from bvm.audition.binaural import BinauralCues
from bvm.audition.model import BinauralSensorModel, MixtureSensorModel

__all__ = ["AdaptationConfig", "HeadAdaptation", "adapt_model", "fit_adaptation", "ITD_SCALE_CHOICES"]

#: How :func:`fit_adaptation` decides on the ITD scale (:class:`AdaptationConfig`).
ITD_SCALE_CHOICES = ("always", "evidence")


@dataclass(frozen=True)
class AdaptationConfig:
    """Priors and search grid of :func:`fit_adaptation`.

    ``offset_prior_sd_deg``: sd of the normal prior on the midline offset (a head mounted or
    measured a few degrees off), degrees; ``max_offset_deg``, ``offset_step_deg``: the offsets
    searched, ``-max .. +max`` in steps, degrees. ``itd_scale_prior_sd``: sd of the normal prior
    on ``log s`` (adult heads' ITDs spread by about 10 %); ``max_itd_scale``, ``n_itd_scales``:
    the scales searched, ``n`` log-spaced from ``1 / max`` to ``max``. ``label_sd_deg``: the
    labels' own error (e.g. a camera's direction of a face), degrees. ``outlier_probability``:
    that a labelled block was misheard or mislabelled (``eps`` of the module docstring).
    """

    offset_prior_sd_deg: float = 5.0
    max_offset_deg: float = 15.0
    offset_step_deg: float = 0.25
    itd_scale_prior_sd: float = 0.1
    max_itd_scale: float = 1.3
    n_itd_scales: int = 27
    label_sd_deg: float = 1.0
    outlier_probability: float = 0.05
    itd_scale_choice: str = "always"

    def __post_init__(self) -> None:
        for name in ("offset_prior_sd_deg", "max_offset_deg", "offset_step_deg", "itd_scale_prior_sd",
                     "label_sd_deg"):
            v = getattr(self, name)
            if isinstance(v, bool) or not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive finite number, got {v!r}")
        eps = self.outlier_probability
        if isinstance(eps, bool) or not (isinstance(eps, (int, float)) and 0.0 < eps < 1.0):
            raise ValueError(f"outlier_probability must lie in (0, 1), got {eps!r}")
        if self.max_offset_deg >= 90.0:
            raise ValueError(f"max_offset_deg must be < 90 deg (a midline turned further swaps front and back), "
                             f"got {self.max_offset_deg}")
        if not (isinstance(self.max_itd_scale, (int, float)) and math.isfinite(self.max_itd_scale)
                and self.max_itd_scale > 1.0):
            raise ValueError(f"max_itd_scale must be a finite number > 1, got {self.max_itd_scale!r}")
        if isinstance(self.n_itd_scales, bool) or not isinstance(self.n_itd_scales, int) or self.n_itd_scales < 1:
            raise ValueError(f"n_itd_scales must be an integer >= 1, got {self.n_itd_scales!r}")
        if self.itd_scale_choice not in ITD_SCALE_CHOICES:
            raise ValueError(f"itd_scale_choice must be one of {ITD_SCALE_CHOICES}, got {self.itd_scale_choice!r}")

    def offsets_rad(self) -> NDArray[np.float64]:
        """The searched midline offsets, radians (0 among them)."""
        k = int(math.floor(self.max_offset_deg / self.offset_step_deg + 1e-9))
        return np.radians(self.offset_step_deg * np.arange(-k, k + 1))

    def itd_scales(self) -> NDArray[np.float64]:
        """The searched ITD scales (1 among them when ``n_itd_scales`` is odd)."""
        if self.n_itd_scales == 1:
            return np.ones(1)
        return np.geomspace(1.0 / self.max_itd_scale, self.max_itd_scale, self.n_itd_scales)


@dataclass(frozen=True)
class HeadAdaptation:
    """What :func:`fit_adaptation` found: the MAP ``offset_rad`` (the acoustic midline's head-frame
    azimuth) and ``itd_scale``; their posterior sds on the grid (``offset_sd_rad``, ``itd_scale_sd``);
    ``log_score_gain``: mean ``log P(Z | label)`` per block at the MAP minus that of the model as it
    is (nats; how much better the adapted model explains the labelled blocks); ``n_blocks``: the
    detected labelled blocks used; ``log_evidence_ratio``: ``log E_s - log E_1``, the labels' log
    marginal likelihood with the scale minus without it (nats, module docstring; 0 when only
    ``s = 1`` is searched); ``scale_fitted``: whether the scale was fitted (else ``itd_scale`` is 1)."""

    offset_rad: float
    itd_scale: float
    offset_sd_rad: float
    itd_scale_sd: float
    log_score_gain: float
    n_blocks: int
    log_evidence_ratio: float
    scale_fitted: bool


def _shift_azimuth(table: NDArray[np.float64], delta_rad: float) -> NDArray[np.float64]:
    """``T'(theta_j) = T(theta_j - delta)`` along axis 1 (a regular periodic azimuth grid), linear
    interpolation between the two neighbouring grid azimuths."""
    n = table.shape[1]
    u = delta_rad / (2.0 * math.pi / n)
    k = math.floor(u)
    f = u - k
    # T(theta_j - delta) = (1 - f) T[j - k] + f T[j - k - 1]
    return (1.0 - f) * np.roll(table, k, axis=1) + f * np.roll(table, k + 1, axis=1)


def _adapt_one(m: BinauralSensorModel, offset_rad: float, itd_scale: float) -> dict[str, object]:
    return {"itd_mean_s": itd_scale * _shift_azimuth(m.itd_mean_s, offset_rad),
            "itd_sd_s": itd_scale * _shift_azimuth(m.itd_sd_s, offset_rad),
            "ild_mean_db": _shift_azimuth(m.ild_mean_db, offset_rad),
            "ild_sd_db": _shift_azimuth(m.ild_sd_db, offset_rad),
            "midline_rad": m.midline_rad + offset_rad}


def adapt_model(model: BinauralSensorModel, *, offset_rad: float, itd_scale: float) -> BinauralSensorModel:
    """The model for a head whose acoustic midline lies ``offset_rad`` (head-frame azimuth, rad) from
    the model's and whose ITDs are ``itd_scale`` times the model's (see the module docstring); a
    :class:`~bvm.audition.model.MixtureSensorModel` gives a mixture with every component adapted.

    >>> from bvm.datasets import data_path
    >>> m = BinauralSensorModel.load(data_path("calibration", "binaural_qu_kemar_3m.npz"))
    >>> a = adapt_model(m, offset_rad=math.radians(10.0), itd_scale=1.1)
    >>> j0, j10 = int(np.argmin(np.abs(m.azimuth))), int(np.argmin(np.abs(m.azimuth - math.radians(10.0))))
    >>> bool(np.allclose(a.itd_mean_s[:, j10], 1.1 * m.itd_mean_s[:, j0])), round(math.degrees(a.midline_rad), 6)
    (True, 10.0)
    """
    if not isinstance(model, BinauralSensorModel):
        raise TypeError(f"model must be a BinauralSensorModel, got {type(model).__name__}")
    for name, v in (("offset_rad", offset_rad), ("itd_scale", itd_scale)):
        if isinstance(v, bool) or not (isinstance(v, (int, float)) and math.isfinite(v)):
            raise ValueError(f"{name} must be a finite number, got {v!r}")
    if itd_scale <= 0:
        raise ValueError(f"itd_scale must be > 0, got {itd_scale}")
    if abs(model.midline_rad + offset_rad) >= math.pi / 2:
        raise ValueError(f"offset_rad {offset_rad} puts the midline beyond +-pi/2 (front and back would swap)")
    offset_rad, itd_scale = float(offset_rad), float(itd_scale)
    if isinstance(model, MixtureSensorModel):
        comps = tuple(dataclasses.replace(c, **_adapt_one(c, offset_rad, itd_scale)) for c in model.components)
        return dataclasses.replace(model, **_adapt_one(model, offset_rad, itd_scale), components=comps)
    return dataclasses.replace(model, **_adapt_one(model, offset_rad, itd_scale))


def _check_labels(model: BinauralSensorModel, cues: Sequence[BinauralCues], azimuth_rad: ArrayLike,
                  elevation_rad: ArrayLike | None) -> tuple[list[BinauralCues], NDArray[np.float64], NDArray[np.intp]]:
    cues = list(cues)
    if not all(isinstance(c, BinauralCues) for c in cues):
        raise TypeError("cues must be a sequence of BinauralCues (BinauralFrontEnd(model.config).process)")
    az = np.asarray(azimuth_rad, dtype=np.float64).reshape(-1)
    el = np.zeros_like(az) if elevation_rad is None else np.asarray(elevation_rad, dtype=np.float64).reshape(-1)
    if az.size != len(cues) or el.size != len(cues):
        raise ValueError(f"one label per block: {len(cues)} blocks, {az.size} azimuths, {el.size} elevations")
    if not (np.all(np.isfinite(az)) and np.all(np.isfinite(el))):
        raise ValueError("labels must be finite (radians)")
    if np.any(np.abs(el) > math.pi / 2):
        raise ValueError("label elevations must lie within +-pi/2 rad")
    keep = [i for i, c in enumerate(cues) if c.detected]
    if not keep:
        raise ValueError("no labelled block was detected: adaptation needs heard blocks of known direction")
    rows = np.array([int(np.argmin(np.abs(model.elevation - el[i]))) for i in keep], dtype=np.intp)
    return [cues[i] for i in keep], az[keep], rows


#: A searched ITD scale this close to 1 is the unscaled model (``geomspace`` rounds its middle point).
_UNIT_SCALE_TOL = 1e-9
#: The label kernel is truncated at this many of its sds (the mass beyond, 6e-5, is left out).
_KERNEL_SDS = 4.0


def _label_kernels(model: BinauralSensorModel, az: NDArray[np.float64], offsets: NDArray[np.float64],
                   label_sd_rad: float) -> list[tuple[NDArray[np.intp], NDArray[np.float64]]]:
    """Per block: the table azimuths ``j`` ``(n_offsets, K)`` within :data:`_KERNEL_SDS` label sds of
    ``label - delta`` and their log weights ``log w_j`` (a wrapped normal, normalised over them)."""
    n = model.azimuth.size
    step = 2.0 * math.pi / n
    half = max(1, int(math.ceil(_KERNEL_SDS * label_sd_rad / step)))
    out = []
    for a in az:
        centre = a - offsets  # label - delta, per offset
        j0 = np.rint((centre + math.pi) / step).astype(np.intp)
        j = np.mod(j0[:, None] + np.arange(-half, half + 1)[None, :], n)
        # a_j - (label - delta), wrapped to [-pi, pi)
        d = (model.azimuth[j] - centre[:, None] + math.pi) % (2.0 * math.pi) - math.pi
        log_w = -0.5 * (d / label_sd_rad) ** 2
        out.append((j, log_w - logsumexp(log_w, axis=1, keepdims=True)))
    return out


def _label_log_scores(model: BinauralSensorModel, cues: list[BinauralCues], rows: NDArray[np.intp],
                      kernels: list[tuple[NDArray[np.intp], NDArray[np.float64]]], outlier_probability: float
                      ) -> NDArray[np.float64]:
    """``log P(Z_b | label_b; delta) - log B(Z_b)`` ``(n_offsets, n_blocks)`` for the (scaled) ``model``."""
    out = np.empty((kernels[0][0].shape[0], len(cues)))
    n_dist = model.distance_m.size
    for b, (c, (j, log_w)) in enumerate(zip(cues, kernels)):
        lr = model.log_ratio_table(c)[rows[b]]  # (n_az, n_dist)
        lr_dir = logsumexp(lr, axis=1) - math.log(n_dist)  # distance uniform
        # log[(1 - eps) sum_j w_j exp(lr_j) + eps]
        out[:, b] = np.logaddexp(math.log1p(-outlier_probability) + logsumexp(lr_dir[j] + log_w, axis=1),
                                 math.log(outlier_probability))
    return out


def fit_adaptation(model: BinauralSensorModel, cues: Sequence[BinauralCues], azimuth_rad: ArrayLike, *,
                   elevation_rad: ArrayLike | None = None, config: AdaptationConfig | None = None
                   ) -> HeadAdaptation:
    """MAP midline offset and ITD scale of the head that heard ``cues`` (see the module docstring).

    ``cues``: labelled blocks (:meth:`BinauralFrontEnd.process` with ``model.config``; blocks
    without a detection are skipped); ``azimuth_rad`` (and ``elevation_rad``, default 0): each
    block's true head-frame direction, radians, as another sense gave it. Apply the result with
    :func:`adapt_model`. Labels from a narrow field of view (a camera's +-30 deg) fix the offset
    and the scale through the ITD's slope there; they say nothing about the head's cues behind it,
    and a head whose ITD curve has another shape than the calibration heads' (a rigid sphere under
    a model of real heads) gets a scale that holds in front only (``AdaptationConfig(n_itd_scales=1)``
    fits the offset alone).
    """
    if not isinstance(model, BinauralSensorModel):
        raise TypeError(f"model must be a BinauralSensorModel, got {type(model).__name__}")
    config = AdaptationConfig() if config is None else config
    if not isinstance(config, AdaptationConfig):
        raise TypeError(f"config must be an AdaptationConfig, got {type(config).__name__}")
    cues, az, rows = _check_labels(model, cues, azimuth_rad, elevation_rad)
    offsets, scales = config.offsets_rad(), config.itd_scales()
    label_sd, eps = math.radians(config.label_sd_deg), config.outlier_probability
    sd_off = math.radians(config.offset_prior_sd_deg)
    # log posterior on the grid (n_scales, n_offsets): summed label scores + log priors
    kernels = _label_kernels(model, az, offsets, label_sd)
    loglik = np.empty((scales.size, offsets.size))  # L(delta, s), summed over the blocks
    for i, s in enumerate(scales):
        scaled = model if s == 1.0 else adapt_model(model, offset_rad=0.0, itd_scale=float(s))
        loglik[i] = _label_log_scores(scaled, cues, rows, kernels, eps).sum(axis=1)
    unit = np.flatnonzero(np.abs(scales - 1.0) <= _UNIT_SCALE_TOL)
    loglik_1 = loglik[unit[0]] if unit.size else _label_log_scores(model, cues, rows, kernels, eps).sum(axis=1)
    # the priors normalised over their grid points (the evidences below compare two grids)
    log_p_off = -0.5 * (offsets / sd_off) ** 2
    log_p_off -= logsumexp(log_p_off)
    log_p_s = -0.5 * (np.log(scales) / config.itd_scale_prior_sd) ** 2
    log_p_s -= logsumexp(log_p_s)
    post = loglik + log_p_s[:, None] + log_p_off[None, :]
    # log E_s - log E_1 (module docstring)
    log_evidence_ratio = float(logsumexp(post) - logsumexp(loglik_1 + log_p_off))
    scale_fitted = scales.size > 1 and (config.itd_scale_choice == "always" or log_evidence_ratio > 0.0)
    if not scale_fitted:
        scales, post = np.ones(1), (loglik_1 + log_p_off)[None, :]
    i, j = np.unravel_index(int(np.argmax(post)), post.shape)
    w = np.exp(post - logsumexp(post))
    p_off, p_s = w.sum(axis=0), w.sum(axis=1)
    mean_off, mean_s = float(p_off @ offsets), float(p_s @ scales)
    at_zero = _label_kernels(model, az, np.zeros(1), label_sd)
    base = _label_log_scores(model, cues, rows, at_zero, eps)[0]
    best_model = adapt_model(model, offset_rad=float(offsets[j]), itd_scale=float(scales[i]))
    best = _label_log_scores(best_model, cues, rows, at_zero, eps)[0]
    return HeadAdaptation(offset_rad=float(offsets[j]), itd_scale=float(scales[i]),
                          offset_sd_rad=float(np.sqrt(p_off @ (offsets - mean_off) ** 2)),
                          itd_scale_sd=float(np.sqrt(p_s @ (scales - mean_s) ** 2)),
                          log_score_gain=float(np.mean(best - base)), n_blocks=len(cues),
                          log_evidence_ratio=log_evidence_ratio, scale_fitted=bool(scale_fitted))
