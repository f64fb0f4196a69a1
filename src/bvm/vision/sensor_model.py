"""The occlusion-aware vision sensor model (paper eq. 10, Yguel et al.; docs/conventions.md section 4).

Pure functional core:

- :func:`population_code` (eq. 10): per line of sight, ``P_k(Z)`` for ``k = 1..n`` (the first
  occupied cell is ``k``) and ``P_{n+1}(Z)`` (nothing within range): the normal
  ``N(rho_hat, sigma)`` with ``sigma = sigma_min / lambda`` discretised over the distance cells
  (metres), plus a uniform outlier floor. With a reference distance ``rho_ref`` the depth error
  follows stereo triangulation, ``sigma = sigma_min (rho_hat / rho_ref)^2 / lambda``
  (``sigma_min`` being the error at ``rho_ref``; the paper's eq. 10 makes ``sigma_rho`` "a
  function of the cell index k" and takes ``sigma_min`` as the system's largest error).
- :func:`occlusion_likelihood`: the per-cell pair ``(P(Z | O_c = 0), P(Z | O_c = 1))`` from the
  ``P_k`` and the prior occupancy ``u`` of the other cells, in O(n) per ray with cumulative sums.

:class:`VisionSensorModel` is the thin class over them: disparity + confidence -> cyclopean
column measurements (:mod:`bvm.vision.cyclopean`) -> likelihood ``(2, *spec.shape)``.

>>> import numpy as np
>>> P = population_code(np.array([1.75]), np.array([1.0]), np.array([1.0, 1.5, 2.0, 2.5]),
...                     sigma_min_m=0.1, outlier_floor=0.01)
>>> L = occlusion_likelihood(P, prior_occupancy=0.2)
>>> (L[1, 0] / L[0, 0]).round(2).tolist()  # P(Z|O=1) / P(Z|O=0): free, occupied, ~uninformed
[0.04, 166.75, 1.02]
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import ndtr

from bvm._config_io import checked_kwargs
from bvm.grid import GridSpec
from bvm.vision.camera import StereoCamera
from bvm.vision.cyclopean import ColumnWorkspace, check_rotation, column_measurements
from bvm.vision.matcher import MatcherConfig

if TYPE_CHECKING:
    from bvm.vision.calibration import StereoCalibration

__all__ = ["VisionConfig", "VisionSensorModel", "population_code", "occlusion_likelihood", "OCCUPANCY_CLIP"]

#: The map's occupancy used as the other cells' prior is clipped into [this, 1 - this].
OCCUPANCY_CLIP = 1e-3


@dataclass(frozen=True)
class VisionConfig:
    """Options of the vision pipeline (matcher + sensor model).

    sigma_min_m : float
        Smallest depth standard deviation of eq. (10), metres (> 0); from calibration, see
        :func:`bvm.vision.calibration.sigma_min_from_reprojection`.
    prior_occupancy : float
        ``u``, the prior occupancy of the cells along a ray, in (0, 1).
    outlier_floor : float
        Probability ``eps`` in [0, 1) of an outlier measurement, spread uniformly over the
        ``n + 1`` hypotheses: ``P_k <- (1 - eps) P_k + eps / (n + 1)``.
    min_pixels_per_column : int
        Fewest valid pixels a grid column needs to count as measured (>= 1).
    sigma_reference_m : float or None
        Distance (metres, > 0) at which ``sigma_min_m`` holds; the depth error then scales with
        the square of the measured distance, as stereo triangulation's does
        (``Z = f b / d``: ``dZ = Z^2 dd / (f b)``). None: ``sigma_min_m`` at every distance
        (eq. 10 read literally), which spreads a near surface over its neighbours: repeated
        views then make the free cell in front of it occupied.
    matcher : MatcherConfig
        The stereo matcher's options.
    """

    sigma_min_m: float = 0.05
    prior_occupancy: float = 0.1
    outlier_floor: float = 0.01
    min_pixels_per_column: int = 1
    sigma_reference_m: float | None = None
    matcher: MatcherConfig = field(default_factory=MatcherConfig)

    def __post_init__(self) -> None:
        _check_model_params(self.sigma_min_m, self.prior_occupancy, self.outlier_floor, self.sigma_reference_m)
        m = self.min_pixels_per_column
        if isinstance(m, bool) or not isinstance(m, (int, np.integer)) or m < 1:
            raise ValueError(f"min_pixels_per_column must be an integer >= 1, got {m!r}")
        if not isinstance(self.matcher, MatcherConfig):
            raise TypeError(f"matcher must be a MatcherConfig, got {type(self.matcher).__name__}")

    def to_dict(self) -> dict[str, object]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, object]) -> "VisionConfig":
        """Inverse of :meth:`to_dict` (``matcher`` a nested table); unknown keys and wrong types are named."""
        return cls(**checked_kwargs(cls, d))


def _check_model_params(sigma_min_m: float, prior_occupancy: float, outlier_floor: float,
                        sigma_reference_m: float | None = None) -> None:
    if sigma_reference_m is not None and not (np.isfinite(sigma_reference_m) and sigma_reference_m > 0):
        raise ValueError(f"sigma_reference_m must be a distance > 0 metres or None, got {sigma_reference_m!r}")
    if not (np.isfinite(sigma_min_m) and sigma_min_m > 0):
        raise ValueError(f"sigma_min_m must be a finite depth error > 0 metres, got {sigma_min_m!r}")
    if not 0.0 < prior_occupancy < 1.0:
        raise ValueError(f"prior_occupancy must lie strictly between 0 and 1, got {prior_occupancy!r}")
    if not 0.0 <= outlier_floor < 1.0:
        raise ValueError(f"outlier_floor must lie in [0, 1), got {outlier_floor!r}")


def population_code(
    rho_hat_m: NDArray[np.floating],
    confidence: NDArray[np.floating],
    rho_edges_m: NDArray[np.floating],
    *,
    sigma_min_m: float,
    outlier_floor: float,
    sigma_reference_m: float | None = None,
) -> NDArray[np.float64]:
    """Eq. (10) for ``m`` rays: ``(m,)`` distances and confidences -> ``(m, n + 1)`` ``P_k(Z)``.

    ``P_k = Phi((r_k - rho_hat) / s) - Phi((r_{k-1} - rho_hat) / s)`` with ``s = sigma_min /
    lambda`` (times ``(rho_hat / sigma_reference_m)^2`` when a reference distance is given) and
    ``r`` the ``n + 1`` distance edges; the lower tail (below ``rho_min``) is
    lumped into cell 1 and ``P_{n+1} = 1 - Phi((rho_max - rho_hat) / s)`` (nothing within range),
    so each row sums to 1 before the outlier floor ``P <- (1 - eps) P + eps / (n + 1)``.
    ``lambda`` must be in (0, 1].
    """
    rho = np.asarray(rho_hat_m, dtype=np.float64)[:, None]
    lam = np.asarray(confidence, dtype=np.float64)[:, None]
    edges = np.asarray(rho_edges_m, dtype=np.float64)
    # Eq. (10): mu = rho_hat(delta_hat), sigma = sigma_min / lambda; with a reference distance,
    # sigma_min (rho_hat / rho_ref)^2 / lambda (triangulation: dZ = Z^2 dd / (f b)).
    sigma = sigma_min_m / lam
    if sigma_reference_m is not None:
        sigma = sigma * (rho / sigma_reference_m) ** 2
    cdf = ndtr((edges[None, 1:] - rho) / sigma)  # (m, n): Phi at the far edge of each cell
    n = edges.size - 1
    P = np.empty((rho.shape[0], n + 1))
    P[:, 0] = cdf[:, 0]
    P[:, 1:n] = np.diff(cdf, axis=1)
    P[:, n] = 1.0 - cdf[:, -1]
    return (1.0 - outlier_floor) * P + outlier_floor / (n + 1)


def occlusion_likelihood(P: NDArray[np.floating], *, prior_occupancy: float | NDArray[np.floating]
                         ) -> NDArray[np.float64]:
    """Per-cell likelihoods ``(2, m, n)`` of ``m`` rays from their ``(m, n + 1)`` ``P_k(Z)``.

    docs/conventions.md section 4 (Yguel et al.), cells ``c = 1..n``, ``u`` the prior occupancy::

        P(Z | O_c = 1) = sum_{k<c} u (1-u)^(k-1) P_k + (1-u)^(c-1) P_c
        P(Z | O_c = 0) = sum_{k<c} u (1-u)^(k-1) P_k + sum_{k>c} u (1-u)^(k-2) P_k
                         + (1-u)^(n-1) P_{n+1}

    ``prior_occupancy`` is one ``u`` for every cell, or a ``(m, n)`` array of per-cell priors
    ``u_j`` in (0, 1) (e.g. the map's current occupancy). The other cells are then integrated
    out over their own priors, with ``W_k = prod_{j<k} (1 - u_j)`` and ``w_k = u_k W_k``::

        P(Z | O_c = 1) = sum_{k<c} w_k P_k + W_c P_c
        P(Z | O_c = 0) = sum_{k<c} w_k P_k + [sum_{k>c} w_k P_k + W_{n+1} P_{n+1}] / (1 - u_c)

    (equal to the constant-``u`` sums above when all ``u_j = u``). Both sums for all ``c``
    come from one prefix and one suffix cumulative sum: O(n) per ray. ``[0]`` is ``P(Z | O=0)``.
    """
    P = np.asarray(P, dtype=np.float64)
    if P.ndim != 2 or P.shape[1] < 2:
        raise ValueError(f"P must be (rays, n + 1) with n >= 1, got {P.shape}")
    m, n = P.shape[0], P.shape[1] - 1
    u = np.asarray(prior_occupancy, dtype=np.float64)
    if u.ndim == 0:
        if not 0.0 < float(u) < 1.0:
            raise ValueError(f"prior_occupancy must lie strictly between 0 and 1, got {float(u)!r}")
        u = np.full((m, n), float(u))
    elif u.shape != (m, n) or not (np.all(u > 0.0) and np.all(u < 1.0)):
        raise ValueError(f"per-cell prior_occupancy must be a ({m}, {n}) array strictly inside (0, 1), "
                         f"got shape {u.shape}")
    clear = np.cumprod(1.0 - u, axis=1)  # W_{k+1} = prod_{j<=k} (1 - u_j)
    W = np.empty((m, n + 1))
    W[:, 0] = 1.0
    W[:, 1:] = clear
    a = u * W[:, :n] * P[:, :n]  # w_k P_k
    before = np.cumsum(a, axis=1) - a  # sum_{k<c}
    after = np.cumsum(a[:, ::-1], axis=1)[:, ::-1] - a  # sum_{k>c} w_k P_k
    out = np.empty((2, m, n))
    out[1] = before + W[:, :n] * P[:, :n]
    out[0] = before + (after + W[:, n : n + 1] * P[:, n : n + 1]) / (1.0 - u)
    return out


def _ray_priors(occupancy: NDArray[np.floating], rho_hat_m: NDArray[np.floating], rho_edges_m: NDArray[np.floating],
                u: float) -> NDArray[np.float64]:
    """Per-cell priors ``(m, n)`` of the other cells along ``m`` rays: the constant ``u`` in
    front of the cell holding the measured distance, the map's belief (clipped) from it outward.

    In front of the measured depth the reading itself tests the cells (the map's belief there,
    possibly raised by another sensor, must not shield them from its free-space evidence); from
    it outward the map's belief says which surface explains the reading.
    """
    k_hat = np.clip(np.searchsorted(rho_edges_m, rho_hat_m) - 1, 0, occupancy.shape[1] - 1)
    q = np.clip(np.asarray(occupancy, dtype=np.float64), OCCUPANCY_CLIP, 1.0 - OCCUPANCY_CLIP)
    return np.where(np.arange(occupancy.shape[1])[None, :] >= k_hat[:, None], q, u)


class VisionSensorModel:
    """Disparity + confidence -> per-cell likelihood ``(2, *spec.shape)`` (docs/conventions.md section 4).

    Parameters
    ----------
    spec : GridSpec
        The map's grid.
    camera : StereoCamera
        The rectified pair, fixed in the head frame {H} (the cyclopean frame).
    sigma_min_m, prior_occupancy, outlier_floor, min_pixels_per_column, sigma_reference_m
        See :class:`VisionConfig`.
    """

    def __init__(
        self,
        spec: GridSpec,
        camera: StereoCamera,
        *,
        sigma_min_m: float,
        prior_occupancy: float,
        outlier_floor: float = VisionConfig.outlier_floor,
        min_pixels_per_column: int = VisionConfig.min_pixels_per_column,
        sigma_reference_m: float | None = VisionConfig.sigma_reference_m,
    ) -> None:
        if not isinstance(spec, GridSpec):
            raise TypeError(f"spec must be a GridSpec, got {type(spec).__name__}")
        if not isinstance(camera, StereoCamera):
            raise TypeError(f"camera must be a StereoCamera, got {type(camera).__name__}")
        _check_model_params(sigma_min_m, prior_occupancy, outlier_floor, sigma_reference_m)
        self.spec = spec
        self.camera = camera
        self.sigma_min_m = float(sigma_min_m)
        self.prior_occupancy = float(prior_occupancy)
        self.outlier_floor = float(outlier_floor)
        self.sigma_reference_m = None if sigma_reference_m is None else float(sigma_reference_m)
        if isinstance(min_pixels_per_column, bool) or min_pixels_per_column < 1:
            raise ValueError(f"min_pixels_per_column must be an integer >= 1, got {min_pixels_per_column!r}")
        self.min_pixels_per_column = int(min_pixels_per_column)
        self._workspace = ColumnWorkspace(camera.width_px * camera.height_px, spec.n_theta * spec.n_phi)

    @classmethod
    def from_config(cls, spec: GridSpec, camera: StereoCamera, config: VisionConfig) -> "VisionSensorModel":
        return cls(
            spec, camera, sigma_min_m=config.sigma_min_m, prior_occupancy=config.prior_occupancy,
            outlier_floor=config.outlier_floor, min_pixels_per_column=config.min_pixels_per_column,
            sigma_reference_m=config.sigma_reference_m,
        )

    @classmethod
    def from_calibration(
        cls,
        spec: GridSpec,
        calibration: "StereoCalibration | str | Path",
        *,
        prior_occupancy: float = VisionConfig.prior_occupancy,
        outlier_floor: float = VisionConfig.outlier_floor,
    ) -> "VisionSensorModel":
        """The model of a calibrated pair: a :class:`~bvm.vision.calibration.StereoCalibration` or
        the JSON file ``bvm calibrate-stereo`` wrote; ``sigma_min`` is its bound at ``spec.rho_max``."""
        from bvm.vision.calibration import StereoCalibration, load_stereo_calibration

        calib = calibration if isinstance(calibration, StereoCalibration) else load_stereo_calibration(calibration)
        return calib.vision_model(spec, prior_occupancy=prior_occupancy, outlier_floor=outlier_floor)

    def column_measurements(
        self, disparity_px: ArrayLike, confidence: ArrayLike, *, R_EH: ArrayLike | None = None
    ) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        """Per-column ``(rho_hat (m), lambda)``, each ``(n_theta, n_phi)``; NaN / 0 where unmeasured."""
        rho_hat, lam = self._measure(disparity_px, confidence, R_EH)
        return rho_hat.copy(), lam.copy()

    def _measure(self, disparity_px, confidence, R_EH):
        # Views of the reused workspace: valid until the next call.
        return column_measurements(
            disparity_px, confidence, self.camera, self.spec, R_EH=R_EH,
            min_pixels=self.min_pixels_per_column, workspace=self._workspace,
        )

    def likelihood(
        self,
        disparity_px: ArrayLike,
        confidence: ArrayLike,
        *,
        R_EH: ArrayLike | None = None,
        occupancy: ArrayLike | None = None,
        out: NDArray[np.float32] | None = None,
    ) -> NDArray[np.float32]:
        """``L`` float32 ``(2, n_rho, n_theta, n_phi)``: ``L[0] = P(Z|O=0)``, ``L[1] = P(Z|O=1)``.

        ``disparity_px`` (H, W) matched disparities (NaN = invalid) and ``confidence`` (H, W) in
        [0, 1] come from :class:`~bvm.vision.matcher.StereoMatcher` on the camera's images;
        ``R_EH`` is the head pose (identity when None). Columns outside the field of view, with
        no valid pixel, or whose surface lies inside the egocentric gap (``rho_hat <= rho_min``:
        every cell of the ray is occluded) get "no detection" (1, 1).
        ``occupancy`` (``spec.shape``, the map's current ``P(O=1)``): from the cell holding the
        measured distance outward, the other cells of each ray are integrated out over the map's
        belief (clipped into ``[OCCUPANCY_CLIP, 1 - OCCUPANCY_CLIP]``) instead of the constant
        ``prior_occupancy``, which stays the prior of the cells in front of it
        (:func:`occlusion_likelihood` with per-cell priors). A surface the map already holds then
        explains the measurement, so the free cell in front of it is not pushed occupied frame
        after frame (with a constant prior ``u`` it gets the ratio ``P_{k-1} / (u P_k)``, above 1
        whenever a tenth of the depth's mass falls in front of the surface cell), while the
        cells in front stay open to the reading's free-space evidence whatever the map holds.
        ``out``, a C-contiguous float32 array of that shape, receives the result (saves the
        allocation per frame); a new array is returned otherwise.
        """
        R = check_rotation(R_EH)
        prior = self._check_occupancy(occupancy)
        rho_hat, lam = self._measure(disparity_px, confidence, R)
        return self._column_likelihood(rho_hat.ravel(), lam.ravel(), out, prior)

    def _check_occupancy(self, occupancy: ArrayLike | None) -> NDArray[np.floating] | None:
        if occupancy is None:
            return None
        prior = np.asarray(occupancy)
        if prior.shape != self.spec.shape or not np.all(np.isfinite(prior)):
            raise ValueError(f"occupancy must be a finite array of shape {self.spec.shape} (the map's P(O=1)), "
                             f"got shape {prior.shape}")
        return prior

    def likelihood_from_columns(
        self,
        rho_hat_m: ArrayLike,
        confidence: ArrayLike,
        *,
        occupancy: ArrayLike | None = None,
        out: NDArray[np.float32] | None = None,
    ) -> NDArray[np.float32]:
        """The likelihood from per-column measurements already in the map frame.

        ``rho_hat_m`` (metres, NaN = no measurement) and ``confidence`` (in [0, 1]) have shape
        ``(n_theta, n_phi)``, e.g. from :meth:`column_measurements` or a simulator casting one
        ray per column; the rest (``occupancy``, ``out``) is as in :meth:`likelihood`.
        """
        spec = self.spec
        rho = np.asarray(rho_hat_m, dtype=np.float32)
        lam = np.asarray(confidence, dtype=np.float32)
        cols = (spec.n_theta, spec.n_phi)
        if rho.shape != cols or lam.shape != cols:
            raise ValueError(f"rho_hat_m and confidence must have shape {cols}, got {rho.shape}, {lam.shape}")
        if not (np.all(lam >= 0.0) and np.all(lam <= 1.0)):
            raise ValueError("confidence must lie in [0, 1] (0 = no measurement)")
        if np.any(np.isinf(rho)) or np.any(rho[np.isfinite(rho)] < 0):
            raise ValueError("rho_hat_m must be >= 0 metres or NaN (no measurement)")
        return self._column_likelihood(rho.ravel(), lam.ravel(), out, self._check_occupancy(occupancy))

    def _column_likelihood(self, rho_flat, lam_flat, out, occupancy=None):
        spec = self.spec
        shape = (2, *spec.shape)
        if out is not None and (out.shape != shape or out.dtype != np.float32 or not out.flags.c_contiguous):
            raise ValueError(f"out must be a C-contiguous float32 array of shape {shape}")
        with np.errstate(invalid="ignore"):
            measured = np.flatnonzero((lam_flat > 0) & (rho_flat > spec.rho_min))
        if out is None:
            out = np.empty(shape, dtype=np.float32)
        out.fill(1.0)
        L = out.reshape(2, spec.n_rho, spec.n_theta * spec.n_phi)
        if measured.size:
            P = population_code(
                rho_flat[measured], lam_flat[measured], spec.rho_edges,
                sigma_min_m=self.sigma_min_m, outlier_floor=self.outlier_floor,
                sigma_reference_m=self.sigma_reference_m,
            )
            u: float | NDArray[np.float64] = self.prior_occupancy
            if occupancy is not None:
                u = _ray_priors(occupancy.reshape(spec.n_rho, -1)[:, measured].T, rho_flat[measured],
                                spec.rho_edges, self.prior_occupancy)
            Lm = occlusion_likelihood(P, prior_occupancy=u)  # (2, m, n)
            # Scale each ray so its largest value is 1 (only per-cell ratios matter) to keep
            # float32 far from underflow.
            Lm /= Lm.max(axis=(0, 2), keepdims=True)
            L[:, :, measured] = Lm.transpose(0, 2, 1)
        return out
