"""Real data: the matcher and the sensor model on the shipped Middlebury pairs (quarter resolution).

The thresholds are regression guards a little above (bad-pixel rates) or below (densities,
percentages) the values measured when this was written; the measured values are in comments.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from bvm.grid import GridSpec, cartesian_to_spherical
from bvm.map import BVM
from bvm.vision import MatcherConfig, StereoMatcher, VisionSensorModel, reproject_cyclopean
from bvm.vision.calibration import sigma_min_from_reprojection
from bvm.vision.confidence import reliability
from bvm.vision.matcher import fit_confidence_calibration
from bvm.vision.middlebury import (
    bad_pixel_rate,
    bad_pixel_rate_at_density,
    load_middlebury2003,
    load_middlebury2014,
    occlusion_mask_from_gt,
    read_pfm,
)
from bvm.datasets import data_path

#: Measured (bad_valid, density) per scene with the default MatcherConfig (one SGBM pass at
#: uniqueness 20), and the guards.
MEASURED = {
    "ArtL": (0.076, 0.785),
    "Motorcycle": (0.034, 0.892),
    "Teddy": (0.040, 0.866),
    "tsukuba": (0.020, 0.971),
    "venus": (0.009, 0.929),
    "teddy": (0.043, 0.862),
}
#: The confidence table was fitted on these; the others are held out.
TUNE_SCENES = ("ArtL", "tsukuba", "venus")
BAD_MARGIN = 0.02  # allowed rise of the bad-pixel rate (absolute)
DENSITY_MARGIN = 0.05  # allowed drop of the density (absolute)
#: Corner error (px) assumed for the Middlebury pairs, which ship no calibration residuals.
ASSUMED_REPROJECTION_ERROR_PX = 0.5


def _num_disparities(max_disparity_px: float) -> int:
    return int(np.ceil(max_disparity_px / 16.0) * 16)


def _load(scene):
    return load_middlebury2014(scene) if scene[0].isupper() else load_middlebury2003(scene)


@pytest.fixture(scope="module")
def matched():
    out = {}
    for scene in MEASURED:
        sc = _load(scene)
        m = StereoMatcher(config=MatcherConfig(num_disparities=_num_disparities(sc.max_disparity_px)))
        out[scene] = (sc, *m.compute(sc.left, sc.right))
    return out


def test_pfm_reader():
    gt = read_pfm(data_path("stereo", "middlebury2014q", "Teddy", "disp0GT.pfm"))
    assert gt.shape == (375, 450) and gt.dtype == np.float32
    finite = gt[np.isfinite(gt)]
    assert finite.size > 0.8 * gt.size
    # calib.txt: vmin=12, vmax=55 bound the ground truth (rows flipped to top-to-bottom: the
    # floor, nearest, is at the bottom and has the largest disparities).
    assert 11 < finite.min() and finite.max() < 56
    assert np.nanmean(gt[-40:]) > np.nanmean(gt[:40])


@pytest.mark.parametrize("scene", list(MEASURED))
def test_bad_pixel_rate_regression_guard(matched, scene):
    sc, disp, conf = matched[scene]
    assert disp.dtype == np.float32 and conf.dtype == np.float32
    assert np.all((conf >= 0) & (conf <= 1))
    np.testing.assert_array_equal(np.isnan(disp), conf == 0)
    r = bad_pixel_rate(disp, sc.gt_disparity_px, sc.nonoccluded)
    bad, density = MEASURED[scene]
    assert r["bad_valid"] < bad + BAD_MARGIN, r
    assert r["density"] > density - DENSITY_MARGIN, r


def test_confidence_ranks_errors(matched):
    """High-confidence pixels are bad less often than low-confidence ones, on every scene."""
    for scene, (sc, disp, conf) in matched.items():
        m = sc.nonoccluded & (conf > 0)
        err = np.abs(disp - sc.gt_disparity_px)[m] > 2.0
        c = conf[m]
        hi, lo = c >= np.median(c), c < np.median(c)
        assert err[hi].mean() < err[lo].mean(), scene


def test_shipped_confidence_table_is_the_fit_on_the_tuning_scenes():
    scenes = [_load(s) for s in TUNE_SCENES]
    cal = fit_confidence_calibration(
        [(sc.left, sc.right, sc.gt_disparity_px, sc.nonoccluded, _num_disparities(sc.max_disparity_px))
         for sc in scenes])
    np.testing.assert_allclose(cal.probability, MatcherConfig().confidence_probability, atol=2e-3)


@pytest.mark.parametrize("scene", [s for s in MEASURED if s not in TUNE_SCENES])
def test_confidence_is_calibrated_on_held_out_scenes(matched, scene):
    """P(correct) agrees with the observed share of correct pixels (measured ECE 0.005-0.012)."""
    sc, disp, conf = matched[scene]
    m = sc.nonoccluded & np.isfinite(sc.gt_disparity_px) & np.isfinite(disp)
    pred, obs, n, ece = reliability(conf[m], np.abs(disp[m] - sc.gt_disparity_px[m]) <= 2.0)
    assert ece < 0.02, (scene, ece)
    full = n > 1000
    assert np.all(np.abs(pred[full] - obs[full]) < 0.1), (pred, obs)


def _plain_sgbm(sc, uniqueness):
    cfg = MatcherConfig(num_disparities=_num_disparities(sc.max_disparity_px))
    area = 3 * cfg.block_size**2
    sgbm = cv2.StereoSGBM_create(
        minDisparity=0, numDisparities=cfg.num_disparities, blockSize=cfg.block_size, P1=cfg.p1_factor * area,
        P2=cfg.p2_factor * area, disp12MaxDiff=-1, preFilterCap=cfg.pre_filter_cap, uniquenessRatio=uniqueness,
        speckleWindowSize=cfg.speckle_window_px, speckleRange=cfg.speckle_range_px,
        mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY)
    raw = sgbm.compute(sc.left, sc.right)
    return np.where(raw >= 0, raw / 16.0, np.nan)


@pytest.mark.parametrize("scene", list(MEASURED))
def test_no_worse_than_one_plain_sgbm_pass_at_matched_density(matched, scene):
    """Issue 14's target: at the density of one plain SGBM pass (uniqueness u = ours, +10, +20,
    +30), our most confident pixels are bad no more often (measured ratios 0.21-1.00002)."""
    sc, disp, conf = matched[scene]
    own = bad_pixel_rate(disp, sc.gt_disparity_px, sc.nonoccluded)["density"]
    u0 = MatcherConfig().uniqueness_ratio
    for u in (u0, u0 + 10, u0 + 20, u0 + 30):
        plain = bad_pixel_rate(_plain_sgbm(sc, u), sc.gt_disparity_px, sc.nonoccluded)
        density = min(own, plain["density"])
        ours = bad_pixel_rate_at_density(disp, conf, sc.gt_disparity_px, sc.nonoccluded, density=density)
        # At u0 the two are the same pass, but for the texture gate (0.002 % of the pixels).
        slack = 1.0001 if u == u0 else 1.0
        assert ours <= plain["bad_valid"] * slack, (scene, u, ours, plain)


def test_occlusion_mask_from_gt_agrees_with_middlebury():
    """The z-buffer occlusion test (used for the 2003 pairs) against Middlebury 2014's own masks."""
    for scene in ("Teddy", "Motorcycle"):
        sc = load_middlebury2014(scene)
        ours = occlusion_mask_from_gt(sc.gt_disparity_px)
        known = np.isfinite(sc.gt_disparity_px)
        agree = np.mean(ours[known] == sc.nonoccluded[known])
        assert agree > 0.95, (scene, agree)  # measured 0.97 (Teddy), 0.97 (Motorcycle)


def _gt_column_cells(sc, spec, min_pixels=5):
    """Independent path: eq. 11 on the GT disparity, binned with GridSpec, median per column."""
    pts = reproject_cyclopean(sc.gt_disparity_px, sc.camera).reshape(-1, 3)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    rho, theta, phi = cartesian_to_spherical(pts)
    idx, inside = spec.spherical_to_index(np.full_like(rho, spec.rho_centers[0]), theta, phi)
    col = idx[inside, 1] * spec.n_phi + idx[inside, 2]
    rho = rho[inside]
    order = np.argsort(col, kind="stable")
    cols, starts = np.unique(col[order], return_index=True)
    gt_rho = np.full(spec.n_theta * spec.n_phi, np.nan)
    for c, seg in zip(cols, np.split(rho[order], starts[1:])):
        if seg.size >= min_pixels:
            gt_rho[c] = np.median(seg)
    finite = np.isfinite(gt_rho)
    cell, ok = spec.spherical_to_index(np.where(finite, gt_rho, 0.0), 0.0, 0.0)
    return np.where(ok, cell[:, 0], -1).reshape(spec.n_theta, spec.n_phi)


#: scene -> (grid rho_min, rho_max, N) covering the scene's depths, and the guards on the share
#: of columns within one distance cell, of free cells in front and of near-prior cells behind.
METRIC = {
    "Motorcycle": ((0.8, 5.0, 20), 0.92, 0.95, 0.97),  # measured 0.949, 0.982, 0.998
    "Teddy": ((0.8, 2.5, 12), 0.93, 0.97, 0.90),  # measured 0.949, 0.993, 0.948
}


@pytest.mark.parametrize("scene", list(METRIC))
def test_metric_depth_after_one_update(matched, scene):
    sc, disp, conf = matched[scene]
    (rmin, rmax, n), min_within, min_free, min_prior = METRIC[scene]
    spec = GridSpec(n_rho=n, rho_min=rmin, rho_max=rmax, theta_range_deg=(-30, 30), d_theta_deg=1.0,
                    phi_range_deg=(-20, 20), d_phi_deg=1.0)
    sigma = sigma_min_from_reprojection(sc.camera, ASSUMED_REPROJECTION_ERROR_PX, rho_m=rmax)
    model = VisionSensorModel(spec, sc.camera, sigma_min_m=sigma, prior_occupancy=0.1)
    L = model.likelihood(disp, conf)
    bvm = BVM(spec)
    prior = float(bvm.occupancy[0, 0, 0])
    bvm.update(L)
    occ = bvm.occupancy
    # The map's update is the single Bayes update from its prior.
    ref = L[1] * prior / (L[1] * prior + L[0] * (1 - prior))
    np.testing.assert_allclose(occ, ref, atol=1e-4)

    gt_cell = _gt_column_cells(sc, spec)
    measured = np.any(L[0] != L[1], axis=0)
    cols = (gt_cell >= 0) & measured
    assert cols.sum() > (200 if scene == "Teddy" else 900)  # 236 and 1054 columns
    assert measured[gt_cell >= 0].mean() > 0.7  # share of GT columns the matcher measures
    best = np.argmax(occ, axis=0)
    within = np.mean(np.abs(best - gt_cell)[cols] <= 1)
    assert within > min_within, within
    i = np.arange(spec.n_rho)[:, None, None]
    front = (i < gt_cell[None] - 1) & cols[None]
    behind = (i > gt_cell[None] + 2) & cols[None]
    free = np.mean(occ[front] < prior - 0.1)
    near_prior = np.mean(np.abs(occ[behind] - prior) < 0.1)
    assert free > min_free, free
    assert near_prior > min_prior, near_prior
