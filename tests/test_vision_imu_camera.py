"""IMU-to-camera rotation (Lobo & Dias) on simulated static poses with a known mount.

The rig (the simulated head: its camera's intrinsics, an IMU mounted with a known rotation) is
held in static poses in front of a vertical chessboard. Images: ``chessboard_views`` with the
simulator's ``CameraConfig`` intrinsics and image noise. Accelerometer and gyro: the noise model
of the simulator's ``ImuConfig`` (white noise ``density * sqrt(rate)`` per sample, a turn-on bias
``N(0, bias_sigma^2)``, a bias random walk), sampled as ``bvm.sim.imu.ImuSimulator`` does.
"""

from __future__ import annotations

import csv
import json
import math

import cv2
import numpy as np
import pytest
from chessboard_views import render_board
from scipy.spatial.transform import Rotation

from bvm.cli import main as cli_main
from bvm.loop import VestibularEgomotion
from bvm.sim.config import CameraConfig, ImuConfig
from bvm.vestibular import VestibularFilter
from bvm.vestibular.bridge import R_HEAD_IMU_FLU
from bvm.vision.imu_camera import (
    ImuCameraConfig,
    StaticPose,
    calibrate_imu_camera,
    gravity_spread_deg,
    integrate_gyro,
    load_imu_camera_calibration,
    wahba_rotation,
)

BOARD = (9, 6)
SQUARE_M = 0.03
CAM = CameraConfig()
K = np.array([[CAM.focal_px, 0, CAM.principal_point_px[0]], [0, CAM.focal_px, CAM.principal_point_px[1]], [0, 0, 1]])
D = np.zeros(5)
#: The true mount: an x-forward/y-left/z-up IMU, misaligned by a few degrees.
R_HEAD_IMU_TRUE = R_HEAD_IMU_FLU @ Rotation.from_euler("xyz", [2.0, -3.0, 1.5], degrees=True).as_matrix()
#: Issue 14's target.
MAX_ERROR_DEG = 0.5
STATIC_S = 1.0
MOTION_S = 2.0
G_W = np.array([0.0, ImuConfig().gravity_m_s2, 0.0])  # room frame: Y down


class SimImu:
    """Static and moving samples with the noise model of ``ImuConfig`` (as ``ImuSimulator``)."""

    def __init__(self, cfg: ImuConfig, rng):
        self.cfg, self.rng = cfg, rng
        d2r = math.pi / 180
        self.bg = rng.normal(0.0, cfg.gyro_bias_sigma_deg_s * d2r, 3)
        self.ba = rng.normal(0.0, cfg.accel_bias_sigma_m_s2, 3)

    def sample(self, gyro_true, accel_true):
        cfg, rng, n = self.cfg, self.rng, len(gyro_true)
        dt, d2r = 1.0 / cfg.rate_hz, math.pi / 180
        bg = self.bg + np.cumsum(rng.normal(0, cfg.gyro_bias_walk_deg_s_rts * d2r * math.sqrt(dt), (n, 3)), 0)
        ba = self.ba + np.cumsum(rng.normal(0, cfg.accel_bias_walk_m_s2_rts * math.sqrt(dt), (n, 3)), 0)
        self.bg, self.ba = bg[-1], ba[-1]
        gyro = gyro_true + bg + rng.normal(0, cfg.gyro_noise_density_deg_s_rthz * d2r * math.sqrt(cfg.rate_hz), (n, 3))
        accel = accel_true + ba + rng.normal(0, cfg.accel_noise_density_m_s2_rthz * math.sqrt(cfg.rate_hz), (n, 3))
        return gyro, accel


def _board_rotations(rng, n, kind):
    """Board -> camera rotations of ``n`` poses: ``"general"`` tilts about all axes,
    ``"vertical"`` turns about the vertical only, ``"tilt"`` about the camera's X only."""
    if kind == "general":
        rv = rng.uniform(-0.5, 0.5, (n, 3)) * np.array([1.0, 0.8, 0.6])
    elif kind == "vertical":
        rv = np.column_stack([np.zeros(n), rng.uniform(-0.5, 0.5, n), np.zeros(n)])
    else:
        rv = np.column_stack([np.linspace(-0.5, 0.5, n), np.zeros(n), np.zeros(n)])
    return [Rotation.from_rotvec(r).as_matrix() for r in rv]


def simulate_session(seed, n=10, kind="general", R_head_imu=R_HEAD_IMU_TRUE):
    """Static poses (images + IMU statistics), the IMU stream and the motions between poses.

    The board hangs vertically (its Y axis along the room's down); the head is the camera; a
    pose's board rotation R_cb gives the head's orientation R_WH = R_cb^T, the IMU's
    R_WI = R_WH R_head_imu.
    """
    rng = np.random.default_rng(seed)
    imu = SimImu(ImuConfig(), rng)
    rate = ImuConfig().rate_hz
    poses, stream, intervals, motions = [], [], [], []
    t = 0.0
    R_cbs = _board_rotations(rng, n, kind)
    for i, R_cb in enumerate(R_cbs):
        R_WI = R_cb.T @ R_head_imu
        m = int(STATIC_S * rate)
        f_true = np.tile(R_WI.T @ (-G_W), (m, 1))  # specific force at rest: up
        gyro, accel = imu.sample(np.zeros((m, 3)), f_true)
        ts = t + np.arange(m) / rate
        stream.append(np.column_stack([ts, gyro, accel]))
        intervals.append((ts[0], ts[-1]))
        t = ts[-1] + 1.0 / rate
        img = render_board(K, D, R_cb, np.array([-0.12, -0.075, 0.75]), size=(CAM.width_px, CAM.height_px),
                           board_size=BOARD, square_m=SQUARE_M, blur_sigma_px=0.7,
                           noise_std=CAM.image_noise_std, rng=rng)
        poses.append(StaticPose(name=f"pose{i:02d}.png", image=img, accel_mean_m_s2=accel.mean(0),
                                accel_std_m_s2=float(np.linalg.norm(accel, axis=1).std()),
                                gyro_mean_rad_s=gyro.mean(0)))
        if i + 1 < n:  # turn to the next pose at a constant body rate
            R_next = R_cbs[i + 1].T @ R_head_imu
            w_body = Rotation.from_matrix(R_WI.T @ R_next).as_rotvec() / MOTION_S
            k = int(MOTION_S * rate)
            Rs = [R_WI @ Rotation.from_rotvec(w_body * (j / rate)).as_matrix() for j in range(k)]
            f_move = np.array([R.T @ (-G_W) for R in Rs])
            gyro, accel = imu.sample(np.tile(w_body, (k, 1)), f_move)
            ts = t + np.arange(k) / rate
            stream.append(np.column_stack([ts, gyro, accel]))
            t = ts[-1] + 1.0 / rate
    return poses, np.vstack(stream), intervals


def _motions(poses, stream, intervals):
    bias = np.median([p.gyro_mean_rad_s for p in poses], axis=0)
    out = []
    for i in range(len(intervals) - 1):
        sel = (stream[:, 0] > intervals[i][1]) & (stream[:, 0] <= intervals[i + 1][0])
        dt = np.full(int(sel.sum()), 1.0 / ImuConfig().rate_hz)
        out.append((i, i + 1, integrate_gyro(stream[sel, 1:4], dt, bias_rad_s=bias)))
    return out


def _error_deg(R):
    return float(np.degrees(Rotation.from_matrix(R @ R_HEAD_IMU_TRUE.T).magnitude()))


@pytest.fixture(scope="module")
def session():
    return simulate_session(7)


def test_wahba_against_scipy_align_vectors():
    rng = np.random.default_rng(1)
    R_true = Rotation.random(random_state=3).as_matrix()
    u = rng.normal(size=(12, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    v = u @ R_true.T + rng.normal(0, 0.01, u.shape)
    w = rng.uniform(0.5, 2.0, 12)
    ref, _ = Rotation.align_vectors(v, u, weights=w)
    np.testing.assert_allclose(wahba_rotation(v, u, w), ref.as_matrix(), atol=1e-9)


def test_integrate_gyro_constant_rate():
    w = np.array([0.2, -0.1, 0.3])
    B = integrate_gyro(np.tile(w + 0.01, (200, 1)), np.full(200, 0.01), bias_rad_s=[0.01, 0.01, 0.01])
    np.testing.assert_allclose(B, Rotation.from_rotvec(2.0 * w).as_matrix().T, atol=1e-12)


def test_rotation_from_ten_static_poses(session):
    poses, _, _ = session
    calib = calibrate_imu_camera(poses, K=K, D=D, board_size=BOARD)
    assert all(p.used for p in calib.poses) and not calib.warnings
    assert _error_deg(calib.R_head_imu) <= MAX_ERROR_DEG
    assert len(calib.poses) == 10 and all(p.residual_deg < 1.0 for p in calib.poses)
    assert calib.spread_deg > 10.0


def test_hand_eye_refinement(session):
    poses, stream, intervals = session
    calib = calibrate_imu_camera(poses, K=K, D=D, board_size=BOARD, motions=_motions(poses, stream, intervals))
    assert calib.hand_eye["used"] is True and len(calib.hand_eye["motions"]) == 9
    assert _error_deg(calib.R_head_imu) <= MAX_ERROR_DEG
    assert max(calib.hand_eye["rotation_axis_residual_deg"]) < 2.0


def test_degenerate_poses_about_the_vertical_are_refused():
    poses, _, _ = simulate_session(8, kind="vertical")
    assert gravity_spread_deg([-p.accel_mean_m_s2 / np.linalg.norm(p.accel_mean_m_s2) for p in poses]) < 1.0
    with pytest.raises(ValueError, match="degenerate poses.*turned about the vertical only"):
        calibrate_imu_camera(poses, K=K, D=D, board_size=BOARD)


def test_poses_about_one_horizontal_axis_skip_hand_eye():
    """Gravity sweeps a plane: the rotation is still determined; the hand-eye part is not."""
    poses, stream, intervals = simulate_session(9, kind="tilt")
    calib = calibrate_imu_camera(poses, K=K, D=D, board_size=BOARD, motions=_motions(poses, stream, intervals))
    assert calib.hand_eye["used"] is False and "one axis" in calib.hand_eye["reason"]
    assert any("hand-eye refinement skipped" in w for w in calib.warnings)
    assert _error_deg(calib.R_head_imu) <= 1.0


def test_non_static_pose_and_tilted_board_are_warned_and_left_out(session):
    poses, _, _ = [list(x) if isinstance(x, list) else x for x in session]
    poses = list(poses)
    p = poses[2]
    poses[2] = StaticPose(p.name, p.image, p.accel_mean_m_s2 + np.array([0.5, 0.0, 0.0]), accel_std_m_s2=0.4,
                          gyro_mean_rad_s=p.gyro_mean_rad_s + np.radians([0, 5.0, 0]))
    # Pose 5's board hung 4 deg off vertical: the camera's vertical is off, the IMU's is not.
    q = poses[5]
    R_tilt = Rotation.from_euler("z", 4.0, degrees=True).as_matrix()
    f = R_tilt @ q.accel_mean_m_s2  # the same as seeing a board tilted by 4 deg
    poses[5] = StaticPose(q.name, q.image, f, accel_std_m_s2=q.accel_std_m_s2, gyro_mean_rad_s=q.gyro_mean_rad_s)
    calib = calibrate_imu_camera(poses, K=K, D=D, board_size=BOARD)
    by_name = {r.name: r for r in calib.poses}
    assert not by_name["pose02.png"].used and "not static" in by_name["pose02.png"].note
    assert "turning at" in by_name["pose02.png"].note and "varied" in by_name["pose02.png"].note
    assert not by_name["pose05.png"].used and "not vertical" in by_name["pose05.png"].note
    assert any(w.startswith("pose05.png: residual") for w in calib.warnings)
    assert _error_deg(calib.R_head_imu) <= MAX_ERROR_DEG


def test_bad_input(session):
    poses, _, _ = session
    with pytest.raises(ValueError, match="at least 3"):
        calibrate_imu_camera(poses[:2], K=K, D=D, board_size=BOARD)
    blank = [StaticPose(p.name, np.full_like(p.image, 128), p.accel_mean_m_s2) for p in poses[:4]]
    with pytest.raises(ValueError, match="only 0 usable"):
        calibrate_imu_camera(blank, K=K, D=D, board_size=BOARD)
    bad = [StaticPose("p.png", poses[0].image, np.array([np.nan, 0, 0]))] + list(poses[1:4])
    with pytest.raises(ValueError, match="p.png: accel_mean_m_s2"):
        calibrate_imu_camera(bad, K=K, D=D, board_size=BOARD)
    with pytest.raises(ValueError, match="board_vertical_axis"):
        ImuCameraConfig(board_vertical_axis="z")


def test_result_file_feeds_the_vestibular_bridge(session, tmp_path):
    poses, _, _ = session
    calib = calibrate_imu_camera(poses, K=K, D=D, board_size=BOARD)
    path = tmp_path / "imu_camera.json"
    calib.save(path)
    R = load_imu_camera_calibration(path)
    np.testing.assert_allclose(R, calib.R_head_imu)
    ego = VestibularEgomotion.from_calibration(VestibularFilter(), path)
    np.testing.assert_allclose(ego.R_head_imu, calib.R_head_imu)
    d = json.loads(path.read_text())
    d["R_head_imu"] = (2 * np.eye(3)).tolist()
    path.write_text(json.dumps(d))
    with pytest.raises(ValueError, match="proper rotation"):
        load_imu_camera_calibration(path)
    path.write_text("{}")
    with pytest.raises(ValueError, match="not a bvm-imu-camera/1 file"):
        load_imu_camera_calibration(path)


def test_cli_calibrate_imu_camera(session, tmp_path, capsys):
    poses, stream, intervals = session
    folder = tmp_path / "session"
    folder.mkdir()
    for p in poses:
        cv2.imwrite(str(folder / p.name), p.image)
    with (folder / "imu.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["t_s", "gx", "gy", "gz", "ax", "ay", "az"])
        w.writerows(stream.tolist())
    with (folder / "poses.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["image", "t_start_s", "t_end_s"])
        for p, (a, b) in zip(poses, intervals):
            w.writerow([p.name, a, b])
    intr = tmp_path / "intrinsics.json"
    intr.write_text(json.dumps({"K": K.tolist(), "D": D.tolist()}))
    out = tmp_path / "imu_camera.json"
    rc = cli_main(["calibrate-imu-camera", str(folder / "poses.csv"), "--imu", str(folder / "imu.csv"),
                   "--intrinsics", str(intr), "--board", "9x6", "--hand-eye", "--out", str(out)])
    printed = capsys.readouterr()
    assert rc == 0, printed.err
    assert "pose00.png" in printed.out and "residual" in printed.out
    assert _error_deg(load_imu_camera_calibration(out)) <= MAX_ERROR_DEG
    # Accelerometer means in the poses file instead of a stream.
    with (folder / "means.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["image", "ax", "ay", "az"])
        for p in poses:
            w.writerow([p.name, *p.accel_mean_m_s2])
    rc = cli_main(["calibrate-imu-camera", str(folder / "means.csv"), "--intrinsics", str(intr), "--out", str(out)])
    assert rc == 0
    assert _error_deg(load_imu_camera_calibration(out)) <= MAX_ERROR_DEG
    # Errors name the file.
    (folder / "pose03.png").write_bytes(b"junk")
    assert cli_main(["calibrate-imu-camera", str(folder / "means.csv"), "--intrinsics", str(intr),
                     "--out", str(out)]) == 2
    assert "pose03.png: the image could not be read" in capsys.readouterr().err
    # Degenerate poses are refused with the reason.
    vposes, _, _ = simulate_session(8, kind="vertical", R_head_imu=R_HEAD_IMU_TRUE)
    for p in vposes:
        cv2.imwrite(str(folder / p.name), p.image)
    with (folder / "means.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["image", "ax", "ay", "az"])
        for p in vposes:
            w.writerow([p.name, *p.accel_mean_m_s2])
    assert cli_main(["calibrate-imu-camera", str(folder / "means.csv"), "--intrinsics", str(intr),
                     "--out", str(out)]) == 2
    assert "degenerate poses" in capsys.readouterr().err
