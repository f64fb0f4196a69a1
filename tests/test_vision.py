"""bvm.vision: camera, cyclopean reprojection (eq. 11), population code (eq. 10), occlusion model.

Every kernel is checked against an independent float64 reference written straight from the
paper / docs/conventions.md section 4 (or from first principles: triangulation, enumeration of occupancies).
"""

from __future__ import annotations

import itertools
import math

import cv2
import numpy as np
import pytest
from scipy.stats import norm

from bvm.geometry import head_rotation
from bvm.grid import GridSpec, cartesian_to_spherical
from bvm.vision import (
    MatcherConfig,
    StereoCamera,
    StereoMatcher,
    VisionConfig,
    VisionSensorModel,
    column_measurements,
    occlusion_likelihood,
    population_code,
    reproject_cyclopean,
)
from bvm.vision.cyclopean import fast_atan2, pixel_columns

CAM = StereoCamera(focal_px=200.0, cx_px=79.5, cy_px=59.5, width_px=160, height_px=120,
                   baseline_m=0.2, doffs_px=3.0)
#: A small grid covering the camera's field of view (about 44 x 33 degrees).
SPEC = GridSpec(n_rho=10, rho_min=1.0, rho_max=2.5, theta_range_deg=(-30, 30), d_theta_deg=2.0,
                phi_range_deg=(-24, 24), d_phi_deg=2.0)


# ----------------------------------------------------------------------------- camera
def test_camera_validation_and_roundtrip():
    with pytest.raises(ValueError, match="focal_px"):
        StereoCamera(focal_px=-1, cx_px=0, cy_px=0, width_px=10, height_px=10, baseline_m=0.1)
    with pytest.raises(ValueError, match="baseline_m"):
        StereoCamera(focal_px=1, cx_px=0, cy_px=0, width_px=10, height_px=10, baseline_m=0.0)
    with pytest.raises(ValueError, match="width_px"):
        StereoCamera(focal_px=1, cx_px=0, cy_px=0, width_px=10.5, height_px=10, baseline_m=0.1)
    with pytest.raises(ValueError, match="cx_px"):
        StereoCamera(focal_px=1, cx_px=float("nan"), cy_px=0, width_px=10, height_px=10, baseline_m=0.1)
    assert StereoCamera.from_dict(CAM.to_dict()) == CAM
    assert CAM.scaled(2.0).scaled(0.5) == CAM
    with pytest.raises(ValueError, match="factor"):
        CAM.scaled(0.0)


def test_camera_from_middlebury(tmp_path):
    from bvm.datasets import data_path

    cam = StereoCamera.from_middlebury_calib(data_path("stereo", "middlebury2014q", "Motorcycle", "calib.txt"))
    assert (cam.focal_px, cam.cx_px, cam.cy_px) == (999.421, 294.182, 252.932)
    assert (cam.width_px, cam.height_px) == (741, 497)
    assert cam.baseline_m == pytest.approx(0.193001)
    assert cam.doffs_px == pytest.approx(32.778)
    # Middlebury: Z[mm] = baseline * f / (d + doffs).
    assert cam.depth_from_disparity(40.0) == pytest.approx(193.001 * 999.421 / (40 + 32.778) / 1000)
    assert cam.disparity_from_depth(cam.depth_from_disparity(40.0)) == pytest.approx(40.0)
    # A non-rectified calibration (different principal rows) is refused.
    bad = tmp_path / "calib.txt"
    bad.write_text("cam0=[500 0 100; 0 500 80; 0 0 1]\ncam1=[500 0 110; 0 500 95; 0 0 1]\n"
                   "doffs=10\nbaseline=100\nwidth=200\nheight=160\n")
    with pytest.raises(ValueError, match="rectified"):
        StereoCamera.from_middlebury_calib(bad)
    bad.write_text("cam0=[500 0 100; 0 500 80; 0 0 1]\nbaseline=100\nwidth=200\nheight=160\n")
    with pytest.raises(ValueError, match="cam1"):
        StereoCamera.from_middlebury_calib(bad)


def test_camera_from_opencv_rectify():
    K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
    R = cv2.Rodrigues(np.array([0.0, 0.02, 0.0]))[0]
    T = np.array([[-0.15], [0.001], [0.0]])
    R1, R2, P1, P2, Q, _, _ = cv2.stereoRectify(K, np.zeros(5), K, np.zeros(5), (640, 480), R, T,
                                               flags=cv2.CALIB_ZERO_DISPARITY)
    cam = StereoCamera.from_opencv(P1, P2, image_size=(640, 480))
    assert cam.baseline_m == pytest.approx(np.linalg.norm(T), rel=1e-6)
    assert cam.doffs_px == pytest.approx(0.0, abs=1e-6)
    # The same as OpenCV's Q reprojection: Z = Q[2, 3] / (Q[3, 2] d + Q[3, 3]).
    d = 25.0
    assert cam.depth_from_disparity(d) == pytest.approx(Q[2, 3] / (Q[3, 2] * d + Q[3, 3]), rel=1e-9)
    # A vertical pair or an unrectified pair (different focal lengths) is refused.
    P2v = P1.copy()
    P2v[1, 3] = -0.15 * P1[0, 0]
    with pytest.raises(ValueError, match="rectified"):
        StereoCamera.from_opencv(P1, P2v, image_size=(640, 480))
    P2f = P2.copy()
    P2f[0, 0] *= 1.01
    with pytest.raises(ValueError, match="rectified"):
        StereoCamera.from_opencv(P1, P2f, image_size=(640, 480))
    P2n = P2.copy()
    P2n[0, 3] = -P2[0, 3]  # the "right" camera at -X: the images were swapped
    with pytest.raises(ValueError, match="right camera"):
        StereoCamera.from_opencv(P1, P2n, image_size=(640, 480))


# ------------------------------------------------------------------- eq. 11 reprojection
def test_reproject_cyclopean_matches_triangulation():
    """Known cyclopean points seen by both cameras: their disparity reprojects to them."""
    rng = np.random.default_rng(0)
    b, f = CAM.baseline_m, CAM.focal_px
    r, q = np.unravel_index(rng.choice(CAM.width_px * CAM.height_px, 200, replace=False),
                            (CAM.height_px, CAM.width_px))
    Z = rng.uniform(0.8, 3.0, 200)
    # The point on the left pixel's ray at depth Z, in the cyclopean frame (left camera at -b/2).
    P = np.stack([(q - CAM.cx_px) * Z / f - b / 2, (r - CAM.cy_px) * Z / f, Z], 1)
    u_r = f * (P[:, 0] - b / 2) / P[:, 2] + CAM.cx_px + CAM.doffs_px  # right camera at +b/2
    disp = np.full((CAM.height_px, CAM.width_px), np.nan)
    disp[r, q] = q - u_r  # the matched disparity a matcher reports
    X = reproject_cyclopean(disp, CAM)
    np.testing.assert_allclose(X[r, q], P, rtol=1e-12)
    # Exact check on pixel centres: choose points that project onto integer pixels.
    q, r, Z = 120, 30, 1.7
    D = f * b / Z
    X = np.array([(q - CAM.cx_px) * Z / f - b / 2, (r - CAM.cy_px) * Z / f, Z])
    disp = np.full((CAM.height_px, CAM.width_px), D - CAM.doffs_px)
    np.testing.assert_allclose(reproject_cyclopean(disp, CAM)[r, q], X, rtol=1e-12)
    # Same as OpenCV's reprojectImageTo3D (left-camera frame) shifted by b/2 along X.
    Q = np.array([[1, 0, 0, -CAM.cx_px], [0, 1, 0, -CAM.cy_px], [0, 0, 0, f],
                  [0, 0, 1 / b, CAM.doffs_px / b]])
    cv_pts = cv2.reprojectImageTo3D(disp.astype(np.float32), Q)
    np.testing.assert_allclose(reproject_cyclopean(disp, CAM)[r, q] + [b / 2, 0, 0], cv_pts[r, q], rtol=1e-5)
    # Invalid disparities (NaN or d + doffs <= 0) give NaN points.
    bad = np.array([[np.nan, -CAM.doffs_px, -10.0]])
    assert np.all(np.isnan(reproject_cyclopean(bad, CAM)))


def test_fast_atan2_against_numpy():
    rng = np.random.default_rng(1)
    y = rng.normal(size=20000) * 10.0 ** rng.uniform(-3, 3, 20000)
    x = rng.normal(size=20000) * 10.0 ** rng.uniform(-3, 3, 20000)
    y[:4], x[:4] = [0.0, 1.0, -1.0, 0.0], [1.0, 0.0, 0.0, -1.0]
    got = np.array([fast_atan2(a, b) for a, b in zip(y, x)])
    assert np.max(np.abs(got - np.arctan2(y, x))) < 1e-7


def _reference_pixel_columns(disp, conf, cam, spec, R):
    """NumPy reference: eq. 11 points, rotated, binned with GridSpec's own cell convention."""
    pts = reproject_cyclopean(disp, cam).reshape(-1, 3)
    ok = np.all(np.isfinite(pts), axis=1) & (conf.ravel() > 0)
    pts_e = pts[ok] @ R.T
    rho, theta, phi = cartesian_to_spherical(pts_e)
    idx, inside = spec.spherical_to_index(np.full_like(rho, 0.5 * (spec.rho_min + spec.rho_max)), theta, phi)
    col = np.full(disp.size, -1, np.int64)
    col[np.flatnonzero(ok)[inside]] = idx[inside, 1] * spec.n_phi + idx[inside, 2]
    rho_all = np.full(disp.size, np.nan)
    rho_all[ok] = rho
    # Angular distance of each pixel's direction to the nearest column edge (for tolerance).
    margin = np.full(disp.size, np.inf)
    dt = np.abs(((theta - spec.theta_min) / spec.d_theta + 0.5) % 1.0 - 0.5) * spec.d_theta
    dp = np.abs(((phi - spec.phi_min) / spec.d_phi + 0.5) % 1.0 - 0.5) * spec.d_phi
    margin[ok] = np.minimum(dt, dp)
    return col, rho_all, margin


@pytest.mark.parametrize("pan_deg,tilt_deg", [(0.0, 0.0), (12.0, -7.0), (170.0, 20.0)])
def test_pixel_columns_against_reference(pan_deg, tilt_deg):
    rng = np.random.default_rng(2)
    Z = rng.uniform(0.8, 3.0, (CAM.height_px, CAM.width_px))
    disp = (CAM.disparity_from_depth(Z) + rng.normal(0, 0.3, Z.shape)).astype(np.float32)
    disp[rng.random(Z.shape) < 0.1] = np.nan
    conf = rng.uniform(0, 1, Z.shape).astype(np.float32)
    conf[rng.random(Z.shape) < 0.05] = 0.0
    spec = GridSpec(n_rho=5, rho_min=0.5, rho_max=3.0, d_theta_deg=2.0, d_phi_deg=2.0)  # full sphere
    R = head_rotation(math.radians(pan_deg), math.radians(tilt_deg))
    col, rho = pixel_columns(disp, conf, CAM, spec, R)
    ref_col, ref_rho, margin = _reference_pixel_columns(disp.astype(np.float64), conf, CAM, spec, R)
    clear = margin > 1e-6  # pixels not within 1e-6 rad of a column edge
    assert clear.mean() > 0.99
    np.testing.assert_array_equal(col[clear], ref_col[clear])
    valid = col >= 0
    np.testing.assert_allclose(rho[valid], ref_rho[valid], rtol=1e-5)


def test_column_measurements_against_reference():
    rng = np.random.default_rng(4)
    Z = np.where(np.arange(CAM.width_px)[None, :] < 70, 1.4, 2.2) * np.ones((CAM.height_px, 1))
    disp = (CAM.disparity_from_depth(Z) + rng.normal(0, 0.5, Z.shape)).astype(np.float32)
    conf = rng.uniform(0.1, 1.0, Z.shape).astype(np.float32)
    conf[rng.random(Z.shape) < 0.2] = 0.0
    disp[conf == 0] = np.nan
    R = head_rotation(math.radians(5.0), math.radians(3.0))
    rho_hat, lam = column_measurements(disp, conf, CAM, SPEC, R_EH=R, min_pixels=3)
    col, rho, _ = _reference_pixel_columns(disp.astype(np.float64), conf, CAM, SPEC, R)
    # pixel_columns equals the reference away from edges (tested above); here use the kernel's
    # assignment so that the summary itself is compared exactly.
    col, _ = pixel_columns(disp, conf, CAM, SPEC, R)
    half = 0.5 * math.log(SPEC.b)
    ref_rho = np.full(SPEC.n_theta * SPEC.n_phi, np.nan)
    ref_lam = np.zeros(SPEC.n_theta * SPEC.n_phi)
    cflat = conf.ravel().astype(np.float64)
    for c in np.unique(col[col >= 0]):
        sel = col == c
        if sel.sum() < 3:
            continue
        med = np.median(rho[sel])
        agree = np.abs(np.log(rho[sel] / med)) <= half
        ref_rho[c] = med
        ref_lam[c] = cflat[sel][agree].sum() / sel.sum()
    np.testing.assert_allclose(rho_hat.ravel(), ref_rho, rtol=1e-5, equal_nan=True)
    np.testing.assert_allclose(lam.ravel(), ref_lam, rtol=1e-4, atol=1e-6)
    # Columns straddling the depth edge have lower confidence than those on one surface.
    assert np.nanmin(lam[lam > 0]) < 0.8 * np.nanmedian(lam[lam > 0])


# -------------------------------------------------------------- eq. 10 and the occlusion model
@pytest.mark.parametrize("rho_ref", [None, 2.5])
def test_population_code_against_scipy(rho_ref):
    """Eq. 10; with a reference distance the depth error grows as rho_hat^2 (triangulation)."""
    rng = np.random.default_rng(5)
    edges = SPEC.rho_edges
    rho = rng.uniform(0.9, 2.8, 40)
    lam = rng.uniform(0.05, 1.0, 40)
    P = population_code(rho, lam, edges, sigma_min_m=0.04, outlier_floor=0.02, sigma_reference_m=rho_ref)
    for i in range(40):
        sigma = 0.04 / lam[i] * (1.0 if rho_ref is None else (rho[i] / rho_ref) ** 2)
        dist = norm(loc=rho[i], scale=sigma)
        ref = [dist.cdf(edges[1])] + [dist.cdf(edges[k + 1]) - dist.cdf(edges[k]) for k in range(1, 10)]
        ref.append(dist.sf(edges[-1]))
        ref = 0.98 * np.array(ref) + 0.02 / 11
        np.testing.assert_allclose(P[i], ref, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(P.sum(axis=1), 1.0)


def _occlusion_direct(P, u):
    """The two sums of docs/conventions.md section 4 written term by term (cells c = 1..n)."""
    n = P.shape[0] - 1
    out = np.zeros((2, n))
    for c in range(1, n + 1):
        front = sum(u * (1 - u) ** (k - 1) * P[k - 1] for k in range(1, c))
        out[1, c - 1] = front + (1 - u) ** (c - 1) * P[c - 1]
        out[0, c - 1] = (front + sum(u * (1 - u) ** (k - 2) * P[k - 1] for k in range(c + 1, n + 1))
                         + (1 - u) ** (n - 1) * P[n])
    return out


def _occlusion_enumerated(P, u):
    """First principles: P(Z | O_c) = sum over the other cells' occupancies (prior u each) of
    P_{first occupied cell}(Z)."""
    n = P.shape[0] - 1
    out = np.zeros((2, n))
    for c in range(n):
        for o_c in (0, 1):
            total = 0.0
            others = [i for i in range(n) if i != c]
            for occ in itertools.product((0, 1), repeat=n - 1):
                cells = np.zeros(n, int)
                cells[others] = occ
                cells[c] = o_c
                prior = np.prod([u if o else 1 - u for o in occ])
                first = np.flatnonzero(cells)
                total += prior * P[first[0] if first.size else n]
            out[o_c, c] = total
    return out


def test_occlusion_model_against_direct_sums():
    rng = np.random.default_rng(6)
    for n in (1, 2, 5, 10, 25, 40):
        P = rng.random((30, n + 1))
        for u in (0.01, 0.1, 0.5, 0.9):
            got = occlusion_likelihood(P, prior_occupancy=u)
            ref = np.stack([_occlusion_direct(P[i], u) for i in range(30)], axis=1)
            np.testing.assert_allclose(got, ref, rtol=1e-10, atol=1e-15)


def test_occlusion_model_against_enumeration():
    rng = np.random.default_rng(7)
    for n in (1, 3, 6):
        for u in (0.2, 0.6):
            P = rng.random(n + 1)
            np.testing.assert_allclose(occlusion_likelihood(P[None], prior_occupancy=u)[:, 0],
                                       _occlusion_enumerated(P, u), rtol=1e-12)


def _occlusion_enumerated_per_cell(P, u):
    """As :func:`_occlusion_enumerated` with a prior u_i of its own for every other cell."""
    n = P.shape[0] - 1
    out = np.zeros((2, n))
    for c in range(n):
        others = [i for i in range(n) if i != c]
        for o_c in (0, 1):
            for occ in itertools.product((0, 1), repeat=n - 1):
                cells = np.zeros(n, int)
                cells[others] = occ
                cells[c] = o_c
                prior = np.prod([u[i] if o else 1 - u[i] for i, o in zip(others, occ)])
                first = np.flatnonzero(cells)
                out[o_c, c] += prior * P[first[0] if first.size else n]
    return out


def test_occlusion_model_with_per_cell_priors_against_enumeration():
    rng = np.random.default_rng(8)
    for n in (1, 3, 6):
        P = rng.random((4, n + 1))
        u = rng.uniform(0.01, 0.99, (4, n))
        got = occlusion_likelihood(P, prior_occupancy=u)
        want = np.stack([_occlusion_enumerated_per_cell(P[r], u[r]) for r in range(4)], axis=1)
        np.testing.assert_allclose(got, want, rtol=1e-11)
        # A constant array is the scalar prior.
        np.testing.assert_allclose(occlusion_likelihood(P, prior_occupancy=np.full((4, n), 0.3)),
                                   occlusion_likelihood(P, prior_occupancy=0.3), rtol=1e-13)
    with pytest.raises(ValueError, match="per-cell prior_occupancy"):
        occlusion_likelihood(np.ones((2, 4)), prior_occupancy=np.full((2, 3), 1.0))


def test_map_prior_explains_the_reading_by_the_known_surface():
    """A surface just behind a cell edge, with the map sure of it: the cell in front is no longer
    pushed occupied frame after frame, and cells in front raised by another sensor are cleared."""
    model = VisionSensorModel(SPEC, CAM, sigma_min_m=0.06, prior_occupancy=0.1)
    k = 5
    edge = SPEC.rho_edges[k]
    rho = np.full((SPEC.n_theta, SPEC.n_phi), np.nan, np.float32)
    lam = np.zeros_like(rho)
    rho[10, 4], lam[10, 4] = edge + 0.01, 1.0  # 1 cm behind the front edge of cell k
    ratio = lambda L: L[1, :, 10, 4] / L[0, :, 10, 4]  # noqa: E731
    fixed = ratio(model.likelihood_from_columns(rho, lam))
    assert fixed[k - 1] > 1.0  # the constant prior: the spill in front reads as occupied
    occ = np.full(SPEC.shape, 0.5, np.float32)
    occ[k, 10, 4] = 0.99
    occ[:k - 1, 10, 4] = 0.97  # raised by audition, in front of the surface
    known = ratio(model.likelihood_from_columns(rho, lam, occupancy=occ))
    assert known[k - 1] < 1.0  # explained by the surface the map holds
    assert np.all(known[:k - 1] < 0.3)  # free space in front still carved
    assert known[k] > 1.0  # the surface itself still occupied
    assert np.all(np.abs(np.log(known[k + 2:])) < 0.05)  # occluded: untouched
    with pytest.raises(ValueError, match="occupancy"):
        model.likelihood_from_columns(rho, lam, occupancy=occ[:, :, :-1])


def test_occlusion_model_shape_free_occupied_occluded():
    k = 6
    P = population_code(SPEC.rho_centers[k:k + 1], np.array([1.0]), SPEC.rho_edges, sigma_min_m=0.02,
                        outlier_floor=0.01)
    L = occlusion_likelihood(P, prior_occupancy=0.1)[:, 0]
    ratio = L[1] / L[0]
    assert np.all(ratio[:k] < 0.2)  # free in front
    assert ratio[k] > 5.0  # occupied at the surface
    assert np.all(np.abs(np.log(ratio[k + 2:])) < 0.15)  # nearly uninformed behind


# ------------------------------------------------------------------------- the sensor model
def _single_update(L, u):
    """One Bayes update of a fresh map with prior u: P(O=1|Z) = L1 u / (L1 u + L0 (1-u))."""
    return L[1] * u / (L[1] * u + L[0] * (1 - u))


def _plane(depth_m):
    disp = np.full((CAM.height_px, CAM.width_px), CAM.disparity_from_depth(depth_m), np.float32)
    return disp, np.ones_like(disp)


@pytest.mark.parametrize("depth_m", [1.3, 1.9])
def test_fronto_parallel_plane(depth_m):
    model = VisionSensorModel(SPEC, CAM, sigma_min_m=0.03, prior_occupancy=0.1)
    L = model.likelihood(*_plane(depth_m))
    assert L.shape == (2, *SPEC.shape) and L.dtype == np.float32
    assert np.all(np.isfinite(L)) and np.all(L >= 0) and np.all(L.max(axis=0) > 0)
    post = _single_update(L, 0.5)
    measured = np.any(L[0] != L[1], axis=0)
    # Columns whose centre direction sees the plane (inside the image) are measured. The
    # cyclopean ray of left pixel u is (u - cx - D/2, v - cy, f): shift by half the disparity D.
    th, ph = np.meshgrid(SPEC.theta_centers, SPEC.phi_centers, indexing="ij")
    d = np.stack([np.cos(ph) * np.sin(th), -np.sin(ph), np.cos(ph) * np.cos(th)], -1)
    D = CAM.focal_px * CAM.baseline_m / depth_m
    u = CAM.focal_px * d[..., 0] / d[..., 2] + CAM.cx_px + D / 2
    v = CAM.focal_px * d[..., 1] / d[..., 2] + CAM.cy_px
    in_view = (u > 2) & (u < CAM.width_px - 3) & (v > 2) & (v < CAM.height_px - 3)
    assert in_view.sum() > 200 and np.all(measured[in_view])
    # The plane's distance along each column's centre ray: rho = Z / (cos phi cos theta).
    rho_plane = depth_m / (np.cos(ph) * np.cos(th))
    expected, inside = SPEC.spherical_to_index(rho_plane.ravel(), th.ravel(), ph.ravel())
    expected_i = np.where(inside, expected[:, 0], -1).reshape(th.shape)
    best = np.argmax(post, axis=0)
    cols = in_view & (expected_i >= 0)
    assert np.mean(best[cols] == expected_i[cols]) > 0.95
    assert np.all(np.abs(best[cols] - expected_i[cols]) <= 1)
    # Free in front of the plane, occupied at it.
    for j, k in zip(*np.nonzero(cols)):
        i = expected_i[j, k]
        assert np.all(post[: max(i - 1, 0), j, k] < 0.2)
        assert post[i, j, k] > 0.5 or post[best[j, k], j, k] > 0.5
    # Unmeasured columns are "no detection".
    np.testing.assert_array_equal(L[0][:, ~measured], L[1][:, ~measured])


def test_head_pose_rotates_the_measurement():
    spec = GridSpec(n_rho=6, rho_min=1.0, rho_max=2.5, d_theta_deg=2.0, d_phi_deg=2.0)
    model = VisionSensorModel(spec, CAM, sigma_min_m=0.03, prior_occupancy=0.1)
    disp, conf = _plane(1.6)
    L0 = model.likelihood(disp, conf)
    L30 = model.likelihood(disp, conf, R_EH=head_rotation(math.radians(30.0), 0.0))
    # Panning by 30 deg = 15 columns of 2 deg: the measurement moves by exactly that many columns.
    shifted = np.roll(L0, 15, axis=2)
    assert np.mean(np.isclose(shifted, L30, rtol=1e-4, atol=1e-6)) > 0.995
    # The head's forward column after the pan is measured.
    j = int(np.searchsorted(spec.theta_edges, math.radians(31.0))) - 1
    assert np.any(L30[0, :, j, spec.n_phi // 2] != L30[1, :, j, spec.n_phi // 2])


def test_no_detection_cases():
    model = VisionSensorModel(SPEC, CAM, sigma_min_m=0.03, prior_occupancy=0.1)
    disp, conf = _plane(1.6)
    # No valid disparity at all, or zero confidence everywhere.
    assert np.all(model.likelihood(np.full_like(disp, np.nan), conf) == 1.0)
    assert np.all(model.likelihood(disp, np.zeros_like(conf)) == 1.0)
    # A surface inside the egocentric gap occludes the whole grid.
    assert np.all(model.likelihood(*_plane(0.6)) == 1.0)
    # A field of view that misses the grid: the grid looks right, the head looks left.
    side = GridSpec(n_rho=4, rho_min=1.0, rho_max=2.5, theta_range_deg=(60, 120), d_theta_deg=2.0,
                    phi_range_deg=(-20, 20), d_phi_deg=2.0)
    L = VisionSensorModel(side, CAM, sigma_min_m=0.03, prior_occupancy=0.1).likelihood(disp, conf)
    assert np.all(L == 1.0)
    # A surface beyond the reach: the whole ray comes out free (nothing within range).
    L = model.likelihood(*_plane(4.0))
    assert np.all(L[1][:, 15, 12] < L[0][:, 15, 12])


def test_bad_input_is_refused():
    model = VisionSensorModel(SPEC, CAM, sigma_min_m=0.03, prior_occupancy=0.1)
    disp, conf = _plane(1.6)
    with pytest.raises(ValueError, match="confidence shape"):
        model.likelihood(disp, conf[:, :-1])
    with pytest.raises(ValueError, match="camera"):
        model.likelihood(disp[:, :-1], conf[:, :-1])
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        model.likelihood(disp, conf * 1.5)
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        model.likelihood(disp, np.where(conf > 0, np.nan, conf))
    with pytest.raises(ValueError, match="non-empty"):
        model.likelihood(np.zeros((0, 0)), np.zeros((0, 0)))
    with pytest.raises(ValueError, match="infinite"):
        model.likelihood(np.where(disp > 0, np.inf, disp), conf)
    with pytest.raises(ValueError, match="rotation"):
        model.likelihood(disp, conf, R_EH=np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(TypeError, match="GridSpec"):
        VisionSensorModel("grid", CAM, sigma_min_m=0.03, prior_occupancy=0.1)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="prior_occupancy"):
        VisionSensorModel(SPEC, CAM, sigma_min_m=0.03, prior_occupancy=1.0)
    with pytest.raises(ValueError, match="sigma_min_m"):
        VisionSensorModel(SPEC, CAM, sigma_min_m=0.0, prior_occupancy=0.1)
    with pytest.raises(ValueError, match="outlier_floor"):
        VisionSensorModel(SPEC, CAM, sigma_min_m=0.03, prior_occupancy=0.1, outlier_floor=1.0)
    with pytest.raises(ValueError, match="prior_occupancy"):
        occlusion_likelihood(np.ones((1, 3)), prior_occupancy=0.0)


def test_matcher_bad_input_and_config():
    m = StereoMatcher(config=MatcherConfig(num_disparities=16))
    a = np.zeros((40, 80), np.uint8)
    with pytest.raises(ValueError, match="differ in size"):
        m.compute(a, np.zeros((40, 81), np.uint8))
    with pytest.raises(TypeError, match="uint8"):
        m.compute(a.astype(np.float32), a.astype(np.float32))
    with pytest.raises(ValueError, match="narrower"):
        m.compute(a[:, :10], a[:, :10])
    with pytest.raises(ValueError, match="multiple of 16"):
        MatcherConfig(num_disparities=20)
    with pytest.raises(ValueError, match="mode"):
        MatcherConfig(mode="bm")
    # A textureless pair gives no valid pixel: NaN disparity and zero confidence everywhere.
    disp, conf = m.compute(np.full((40, 80), 90, np.uint8), np.full((40, 80), 90, np.uint8))
    assert np.all(np.isnan(disp)) and np.all(conf == 0)


def test_configs_roundtrip():
    cfg = VisionConfig(sigma_min_m=0.02, prior_occupancy=0.2, matcher=MatcherConfig(block_size=7))
    assert VisionConfig.from_dict(cfg.to_dict()) == cfg
    model = VisionSensorModel.from_config(SPEC, CAM, cfg)
    assert (model.sigma_min_m, model.prior_occupancy, model.outlier_floor) == (0.02, 0.2, cfg.outlier_floor)
    with pytest.raises(ValueError, match="min_pixels_per_column"):
        VisionConfig(min_pixels_per_column=0)


def test_likelihood_from_columns_and_out():
    model = VisionSensorModel(SPEC, CAM, sigma_min_m=0.03, prior_occupancy=0.1)
    rng = np.random.default_rng(8)
    Z = rng.uniform(1.1, 2.4, (CAM.height_px, CAM.width_px))
    disp = CAM.disparity_from_depth(Z).astype(np.float32)
    conf = rng.uniform(0.0, 1.0, Z.shape).astype(np.float32)
    R = head_rotation(math.radians(4.0), math.radians(-2.0))
    L = model.likelihood(disp, conf, R_EH=R)
    rho_hat, lam = model.column_measurements(disp, conf, R_EH=R)
    np.testing.assert_array_equal(model.likelihood_from_columns(rho_hat, lam), L)
    out = np.zeros((2, *SPEC.shape), np.float32)
    assert model.likelihood(disp, conf, R_EH=R, out=out) is out
    np.testing.assert_array_equal(out, L)
    # The per-column helper agrees with the free function.
    r2, l2 = column_measurements(disp, conf, CAM, SPEC, R_EH=R)
    np.testing.assert_array_equal(r2, rho_hat)
    np.testing.assert_array_equal(l2, lam)
    with pytest.raises(ValueError, match="out must be"):
        model.likelihood(disp, conf, out=np.zeros((2, *SPEC.shape), np.float64))
    with pytest.raises(ValueError, match="shape"):
        model.likelihood_from_columns(rho_hat[:-1], lam[:-1])
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        model.likelihood_from_columns(rho_hat, lam + 2.0)
