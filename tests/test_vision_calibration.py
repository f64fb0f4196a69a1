"""Chessboard stereo calibration on rendered pairs with known intrinsics, and on a real set.

Rendered pairs (``chessboard_views``): known intrinsics, lens distortion, a verged pair with
different right intrinsics, blur and sensor noise; some corners are then deliberately
corrupted (moved by several pixels, as a refinement failure leaves them) or the image around a
corner is displaced (a corner that cannot be refined back). Real set: OpenCV's 13 sample pairs
(data/stereo/opencv_samples, 640 x 480, 9 x 6 inner corners, square size unknown), where the
checks need no ground truth: residuals, row alignment after rectification, and the baseline
from disjoint halves of the views.
"""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest
from chessboard_views import render_board, stereo_views

from bvm.cli import main as cli_main
from bvm.datasets import data_path
from bvm.grid import GridSpec
from bvm.vision import StereoCamera, VisionSensorModel
from bvm.vision.calibration import (
    CalibrationConfig,
    StereoCalibration,
    calibrate_stereo,
    calibrate_stereo_from_corners,
    error_bound_px,
    load_stereo_calibration,
    robust_sigma_px,
    sigma_min_from_reprojection,
)
from bvm.vision.chessboard import chessboard_object_points, detect_board_corners

BOARD = (9, 6)  # inner corners
SQUARE_M = 0.03
SIZE = (640, 480)  # (width, height)
BASELINE_M = 0.12
K1 = np.array([[600.0, 0, 318.2], [0, 600.0, 241.7], [0, 0, 1]])
D1 = np.array([-0.12, 0.05, 0, 0, 0])
K2 = np.array([[606.0, 0, 324.0], [0, 606.0, 236.0], [0, 0, 1]])
D2 = np.array([-0.10, 0.03, 0, 0, 0])
R_LR = cv2.Rodrigues(np.array([0.01, -0.03, 0.015]))[0]
#: Targets of issue 14.
MAX_RESIDUAL_PX = 1.0
SIGMA_RATIO_MAX = 3.0
BASELINE_RTOL = 0.01
#: (pair, corner, shift px) of the corrupted left corners.
CORRUPTED = ((0, 10, (5.5, 0.0)), (3, 40, (0.0, -4.0)), (7, 2, (3.0, 3.0)), (9, 53, (-2.5, 4.5)))


def _views(seed, n=12, **kw):
    rng = np.random.default_rng(seed)
    return stereo_views(rng, K1=K1, D1=D1, K2=K2, D2=D2, R_lr=R_LR, baseline_m=BASELINE_M, n=n, size=SIZE,
                        board_size=BOARD, square_m=SQUARE_M, **kw)


@pytest.fixture(scope="module")
def rendered():
    return _views(3, blur_sigma_px=1.0, noise_std=2.0)


@pytest.fixture(scope="module")
def clean_calibration(rendered):
    lefts, rights = rendered
    return calibrate_stereo(lefts, rights, board_size=BOARD, square_size_m=SQUARE_M)


def _sigma_ratio(calib: StereoCalibration) -> float:
    rms_based = sigma_min_from_reprojection(calib.camera, calib.rms_error_px, rho_m=2.5)
    return calib.sigma_min_m(rho_m=2.5) / rms_based


def test_recovers_known_intrinsics_and_baseline(clean_calibration):
    calib = clean_calibration
    assert calib.used_pairs == tuple(range(12)) and not calib.outliers
    assert calib.camera.baseline_m == pytest.approx(BASELINE_M, rel=BASELINE_RTOL)
    assert calib.K1[0, 0] == pytest.approx(K1[0, 0], rel=0.01)
    assert calib.K2[0, 0] == pytest.approx(K2[0, 0], rel=0.01)
    assert calib.D1[0, 0] == pytest.approx(D1[0], abs=0.02)
    assert calib.max_error_px <= MAX_RESIDUAL_PX
    assert 1.0 < _sigma_ratio(calib) <= SIGMA_RATIO_MAX


def test_rectification_aligns_rows(rendered, clean_calibration):
    lefts, rights = rendered
    rl, rr = clean_calibration.rectify(lefts[0], rights[0])
    ok_l, cl = cv2.findChessboardCorners(rl, BOARD)
    ok_r, cr = cv2.findChessboardCorners(rr, BOARD)
    assert ok_l and ok_r
    cl, cr = cl.reshape(-1, 2), cr.reshape(-1, 2)
    assert np.median(np.abs(cl[:, 1] - cr[:, 1])) < 0.5
    assert np.all(cl[:, 0] - cr[:, 0] > 0)  # left-minus-right disparity is positive (right camera at +X)


def test_corrupted_corners_are_refined_again(rendered):
    """Corners moved by 3-6 px (a refinement failure): found, named, refined back; targets met."""
    lefts, rights = rendered
    cl = [detect_board_corners(g, BOARD) for g in lefts]
    cr = [detect_board_corners(g, BOARD) for g in rights]
    for pair, corner, shift in CORRUPTED:
        cl[pair].corners[corner] += np.array(shift, np.float32)
    names = [(f"left{i:02d}.png", f"right{i:02d}.png") for i in range(len(lefts))]
    # Without outlier handling the worst corner sets the "maximum error" (the 999 mm).
    raw = calibrate_stereo_from_corners(lefts, rights, cl, cr, board_size=BOARD, square_size_m=SQUARE_M,
                                        config=CalibrationConfig(max_rounds=0), names=names)
    assert raw.max_error_px > 3.0
    calib = calibrate_stereo_from_corners(lefts, rights, cl, cr, board_size=BOARD, square_size_m=SQUARE_M,
                                          names=names)
    found = {(o.image, o.corner) for o in calib.outliers}
    assert found == {(f"left{p:02d}.png", c) for p, c, _ in CORRUPTED}
    assert all(o.action == "refined again" for o in calib.outliers)
    o = next(o for o in calib.outliers if o.corner == 40)
    assert (o.board_row, o.board_col) == (4, 4) and "left03.png: corner 40 (board row 4, col 4)" in o.message()
    assert calib.used_pairs == tuple(range(12))
    assert calib.max_error_px <= MAX_RESIDUAL_PX
    assert 1.0 < _sigma_ratio(calib) <= SIGMA_RATIO_MAX
    assert calib.camera.baseline_m == pytest.approx(BASELINE_M, rel=BASELINE_RTOL)


def test_a_corner_that_cannot_be_refined_drops_its_view(rendered):
    """The image around a corner displaced by 7 px (a bump on the board): its view is dropped."""
    lefts, rights = [list(x) for x in rendered]
    c = detect_board_corners(lefts[5], BOARD).corners[22]
    x, y = int(round(c[0])), int(round(c[1]))
    img = lefts[5].copy()
    img[y - 16:y + 17, x - 16:x + 17] = lefts[5][y - 16 - 6:y + 17 - 6, x - 16 - 6:x + 17 - 6]
    lefts[5] = img
    calib = calibrate_stereo(lefts, rights, board_size=BOARD, square_size_m=SQUARE_M)
    assert 5 not in calib.used_pairs and len(calib.used_pairs) == 11
    assert any(o.pair == 5 and o.action == "view dropped" for o in calib.outliers)
    assert any(p == 5 and "refining them again" in reason for p, reason in calib.dropped)
    assert calib.max_error_px <= MAX_RESIDUAL_PX
    assert calib.camera.baseline_m == pytest.approx(BASELINE_M, rel=BASELINE_RTOL)


def test_refinement_window_scales_with_the_squares():
    """A close, blurred board (squares ~70 px): a fixed 5 px half window leaves corners off;
    the window scaled to the squares refines them to the true projections."""
    rng = np.random.default_rng(11)
    obj = chessboard_object_points(BOARD, SQUARE_M)
    R = cv2.Rodrigues(np.array([0.2, -0.25, 0.05]))[0]
    t = np.array([-0.13, -0.08, 0.3])
    img = render_board(K1, D1, R, t, size=SIZE, board_size=BOARD, square_m=SQUARE_M, blur_sigma_px=3.0,
                       noise_std=2.0, rng=rng)
    truth = cv2.projectPoints(obj, cv2.Rodrigues(R)[0], t, K1, D1)[0].reshape(-1, 2)
    found = detect_board_corners(img, BOARD)
    assert found is not None and found.half_windows_px.min() > 5
    err_scaled = np.linalg.norm(found.corners - truth, axis=1)
    ok, raw = cv2.findChessboardCorners(img, BOARD, flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
    fixed = cv2.cornerSubPix(img, raw, (5, 5), (-1, -1), (3, 50, 1e-4)).reshape(-1, 2)
    err_fixed = np.linalg.norm(fixed - truth, axis=1)
    assert err_scaled.max() < 0.3
    assert err_scaled.max() < err_fixed.max()


def test_robust_statistics_against_rayleigh():
    rng = np.random.default_rng(0)
    s = 0.17
    r = np.hypot(*rng.normal(0.0, s, (2, 50000)))
    assert robust_sigma_px(r) == pytest.approx(s, rel=0.02)
    # The bound is the Rayleigh quantile s sqrt(-2 ln(1 - p)): compare with the sample quantile.
    assert error_bound_px(r, coverage=0.997) == pytest.approx(np.quantile(r, 0.997), rel=0.05)
    # ... and is insensitive to a few gross outliers, unlike the maximum.
    r_bad = np.concatenate([r, [6.0, 9.0]])
    assert error_bound_px(r_bad, coverage=0.997) == pytest.approx(error_bound_px(r, coverage=0.997), rel=1e-3)
    with pytest.raises(ValueError, match="finite"):
        robust_sigma_px(np.array([0.1, np.nan]))


def test_sigma_min_formula(clean_calibration):
    calib = clean_calibration
    cam = calib.camera
    e = calib.error_bound_px
    expected = 2.5**2 * math.sqrt(2.0) * e / (cam.focal_px * cam.baseline_m)
    assert calib.sigma_min_m(rho_m=2.5) == pytest.approx(expected)
    # ... against a numerical derivative of Z(d) = f b / d at Z = 2.5 m.
    d = cam.disparity_from_depth(2.5) + cam.doffs_px
    dd = math.sqrt(2.0) * e
    numeric = (cam.focal_px * cam.baseline_m) * (1 / (d - dd / 2) - 1 / (d + dd / 2))
    assert sigma_min_from_reprojection(cam, e, rho_m=2.5) == pytest.approx(numeric, rel=1e-3)


def test_save_and_load_in_one_call(clean_calibration, tmp_path):
    path = tmp_path / "calib.json"
    clean_calibration.save(path)
    again = load_stereo_calibration(path)
    assert again.camera == clean_calibration.camera
    np.testing.assert_allclose(again.Q, clean_calibration.Q)
    assert StereoCamera.from_calibration_file(path) == clean_calibration.camera
    spec = GridSpec()
    model = VisionSensorModel.from_calibration(spec, path)
    assert model.camera == clean_calibration.camera
    assert model.sigma_min_m == pytest.approx(clean_calibration.sigma_min_m(rho_m=spec.rho_max))
    assert model.sigma_reference_m == spec.rho_max
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "bvm-stereo-calibration/2", "calibration": {"camera": {}}}')
    with pytest.raises(ValueError, match="bad.json: truncated or malformed"):
        load_stereo_calibration(bad)
    bad.write_text("{not json")
    with pytest.raises(ValueError, match="bad.json: not a JSON"):
        load_stereo_calibration(bad)


def test_swapped_images_say_swap(rendered):
    lefts, rights = rendered
    with pytest.raises(ValueError, match="swap left and right"):
        calibrate_stereo(rights[:6], lefts[:6], board_size=BOARD, square_size_m=SQUARE_M)


def test_bad_calibration_input(rendered):
    lefts, rights = [list(x[:3]) for x in rendered]
    with pytest.raises(ValueError, match="pairs"):
        calibrate_stereo(lefts, rights[:2], board_size=BOARD, square_size_m=SQUARE_M)
    blank = [np.full((480, 640), 128, np.uint8)] * 3
    with pytest.raises(ValueError, match=r"chessboard was found.*l0.png: the 9x6 chessboard was not found"):
        calibrate_stereo(blank, blank, board_size=BOARD, square_size_m=SQUARE_M,
                         names=[(f"l{i}.png", f"r{i}.png") for i in range(3)])
    small = [cv2.resize(r, (320, 240)) for r in rights]
    names = [(f"l{i}.png", f"r{i}.png") for i in range(3)]
    with pytest.raises(ValueError, match=r"same size.*r0.png"):
        calibrate_stereo(lefts, small, board_size=BOARD, square_size_m=SQUARE_M, names=names)
    with pytest.raises(ValueError, match="l1.png: the image could not be read"):
        calibrate_stereo([lefts[0], None, lefts[2]], rights, board_size=BOARD, square_size_m=SQUARE_M, names=names)
    with pytest.raises(ValueError, match="r2.png: calibration images must be uint8"):
        calibrate_stereo(lefts, [rights[0], rights[1], rights[2].astype(np.float32)], board_size=BOARD,
                         square_size_m=SQUARE_M, names=names)
    with pytest.raises(ValueError, match="square_size_m"):
        chessboard_object_points(BOARD, 0.0)
    cam = StereoCamera(focal_px=500, cx_px=1, cy_px=1, width_px=3, height_px=3, baseline_m=0.1)
    with pytest.raises(ValueError, match="reprojection_error_px"):
        sigma_min_from_reprojection(cam, float("nan"), rho_m=2.0)
    with pytest.raises(ValueError, match="window_share_of_square"):
        CalibrationConfig(window_share_of_square=0.6)


def _write_pairs(folder, lefts, rights, left_name, right_name):
    for i, (a, b) in enumerate(zip(lefts, rights)):
        for name, img in ((left_name(i), a), (right_name(i), b)):
            p = folder / name
            p.parent.mkdir(parents=True, exist_ok=True)
            cv2.imwrite(str(p), img)


@pytest.mark.parametrize("left_name, right_name", [
    (lambda i: f"left{i + 1:02d}.png", lambda i: f"right{i + 1:02d}.png"),
    (lambda i: f"left_{i + 1:02d}.png", lambda i: f"right_{i + 1:02d}.png"),
    (lambda i: f"L/{i + 1:04d}.png", lambda i: f"R/{i + 1:04d}.png"),
    (lambda i: f"L_{i + 1:04d}.png", lambda i: f"R_{i + 1:04d}.png"),
])
def test_cli_naming_patterns(tmp_path, rendered, left_name, right_name, capsys):
    lefts, rights = (x[:6] for x in rendered)
    folder = tmp_path / "pairs"
    _write_pairs(folder, lefts, rights, left_name, right_name)
    out = tmp_path / "calib.json"
    rc = cli_main(["calibrate-stereo", str(folder), "--out", str(out), "--square-mm", "30", "--rho-max", "2.5"])
    printed = capsys.readouterr().out
    assert rc == 0, printed
    assert "6 pairs" in printed and "sigma_min(2.5 m)" in printed and "from the corner-error bound" in printed
    saved = json.loads(out.read_text())
    assert saved["calibration"]["camera"]["baseline_m"] == pytest.approx(BASELINE_M, rel=BASELINE_RTOL)
    cam = StereoCamera.from_calibration_file(out)
    assert saved["sigma_min_m"] == pytest.approx(load_stereo_calibration(out).sigma_min_m(rho_m=2.5))
    assert cam.baseline_m == pytest.approx(BASELINE_M, rel=BASELINE_RTOL)


def test_cli_swap_and_errors(tmp_path, rendered, capsys):
    lefts, rights = (x[:6] for x in rendered)
    folder = tmp_path / "pairs"
    # Swapped on disk: the files named left hold the right camera's views.
    _write_pairs(folder, rights, lefts, lambda i: f"left{i:02d}.jpg", lambda i: f"right{i:02d}.jpg")
    out = tmp_path / "calib.json"
    args = ["calibrate-stereo", str(folder), "--out", str(out), "--square-mm", "30"]
    assert cli_main(args) == 2
    assert "--swap" in capsys.readouterr().err
    assert cli_main(args + ["--swap"]) == 0
    assert json.loads(out.read_text())["swapped"] is True
    # No square size: refused by argparse (exit code 2) rather than silently assumed.
    assert cli_main(["calibrate-stereo", str(folder), "--out", str(out)]) == 2
    assert "--square-mm" in capsys.readouterr().err
    # An unreadable image is named.
    (folder / "left03.jpg").write_bytes(b"not an image")
    assert cli_main(args + ["--swap"]) == 2
    assert "left03.jpg: the image could not be read" in capsys.readouterr().err
    # A folder with no pairs says what it saw and which names it understands.
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "img1.png").write_bytes(b"")
    assert cli_main(["calibrate-stereo", str(empty), "--out", str(out), "--square-mm", "30"]) == 2
    err = capsys.readouterr().err
    assert "img1.png" in err and "left01.jpg/right01.jpg" in err


# ---------------------------------------------------------------- real set

@pytest.fixture(scope="module")
def opencv_samples():
    folder = data_path("stereo", "opencv_samples")
    from bvm.vision.image_pairs import find_image_pairs

    pairs = find_image_pairs(folder).pairs
    lefts = [cv2.imread(str(a), cv2.IMREAD_GRAYSCALE) for a, _ in pairs]
    rights = [cv2.imread(str(b), cv2.IMREAD_GRAYSCALE) for _, b in pairs]
    return pairs, lefts, rights


def test_real_opencv_samples(opencv_samples):
    pairs, lefts, rights = opencv_samples
    assert len(pairs) == 13
    names = [(a.name, b.name) for a, b in pairs]
    calib = calibrate_stereo(lefts, rights, board_size=BOARD, square_size_m=1.0, names=names)
    # Measured: 12 of 13 pairs (left08.jpg corner 45 stays 0.83 px off: dropped), rms 0.19 px,
    # max 0.61 px, bound 0.45 px; the old fixed 5 px window gave max 0.74 px.
    assert len(calib.used_pairs) >= 11
    assert calib.max_error_px <= MAX_RESIDUAL_PX
    assert 1.0 < _sigma_ratio(calib) <= SIGMA_RATIO_MAX
    for o in calib.outliers:
        assert o.image.endswith(".jpg") and o.residual_px > o.threshold_px
    # Rectified rows agree for the board corners of a pair.
    rl, rr = calib.rectify(lefts[calib.used_pairs[0]], rights[calib.used_pairs[0]])
    ok_l, cl = cv2.findChessboardCorners(rl, BOARD)
    ok_r, cr = cv2.findChessboardCorners(rr, BOARD)
    assert ok_l and ok_r
    assert np.median(np.abs(cl.reshape(-1, 2)[:, 1] - cr.reshape(-1, 2)[:, 1])) < 0.5


def test_real_opencv_samples_baseline_is_stable_across_halves(opencv_samples):
    """No ground truth: the baseline (in squares) from disjoint halves of the views agrees within 1 %."""
    _, lefts, rights = opencv_samples
    halves = [calibrate_stereo(lefts[k::2], rights[k::2], board_size=BOARD, square_size_m=1.0) for k in (0, 1)]
    b0, b1 = (h.camera.baseline_m for h in halves)
    assert b0 == pytest.approx(b1, rel=BASELINE_RTOL)
