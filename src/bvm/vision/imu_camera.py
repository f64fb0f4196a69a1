"""Rotation between the inertial unit and the cameras (paper section III-C; Lobo & Dias 2007).

The paper calibrates it with the InerVis toolbox: the rig is held still in ``N`` poses in front
of a chessboard hung **vertically**; at each pose the camera sees the vertical (a board axis,
from the board's pose, ``cv2.solvePnP``) and the accelerometer senses gravity (the mean of the
specific force ``f`` at rest points *up*, so the IMU's "down" is ``u = -f / |f|``). With
``v_i`` the board's downward axis in the camera frame, the rotation solves

    v_i = R_cam_imu u_i   for all poses i   (Wahba's problem, least squares)

in closed form: with ``B = sum_i w_i v_i u_i^T = U S V^T``, ``R = U diag(1, 1, det(U V^T)) V^T``
(the SVD form of Horn's quaternion solution Lobo & Dias use). The residual of pose ``i`` is the
angle between ``R u_i`` and ``v_i``.

Degenerate pose sets: if the IMU's gravity directions ``u_i`` are (nearly) parallel, e.g. all
poses turned about the vertical only, the rotation about that direction is unobservable. The
spread ``sqrt(1 - c_1)`` (``c_1`` the largest eigenvalue of ``mean(u u^T)``: the RMS sine of the
angle to the main direction) must reach ``sin(min_spread_deg)``. Poses about *one horizontal*
axis keep the rotation determined (gravity sweeps a plane); they are accepted for gravity
alignment, but they are degenerate for the hand-eye refinement below.

Checks: a pose whose accelerometer varied (``accel_std`` above ``max_accel_std_m_s2``), whose
gyro (minus the median over poses: the bias) exceeds ``max_gyro_deg_s``, or whose ``|f|`` is off
``g`` by more than ``max_gravity_error_m_s2`` is not static: warned about and left out. After the
fit a pose whose residual exceeds ``max(nonvertical_factor * median, min_nonvertical_deg)`` most
likely saw a board that is not vertical (or misdetected): warned about and left out, and the
rotation is fitted again.

Optional hand-eye refinement (``refine_hand_eye``): between two static poses the gyro, integrated
(bias from the static intervals removed), gives the IMU's rotation ``B``; the board poses give the
camera's rotation ``A = R_cb,j R_cb,i^T``; ``A = R B R^T``, i.e. ``rotvec(A) = R rotvec(B)`` (Park &
Martin), another set of vector pairs solved in the same weighted Wahba problem with the
gravity pairs. It needs rotations about at least two axes.

Frames: ``R_cam_imu`` takes IMU vectors to the frame of the camera that took the images. The
head frame {H} of the map is the *rectified* left camera's (X right, Y down, Z forward), so with
the raw left camera and its stereo calibration ``R_head_imu = R1 R_cam_imu`` (``R1`` from
``cv2.stereoRectify``); with rectified images, ``R_head_imu = R_cam_imu``. The result file
(:data:`IMU_CAMERA_FORMAT`, JSON) is read by :func:`load_imu_camera_calibration` and by
``bvm.loop.VestibularEgomotion.from_calibration``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

from bvm._config_io import read_format_json
from bvm.geometry import is_rotation
from bvm.vision.chessboard import chessboard_object_points, detect_board_corners

__all__ = [
    "IMU_CAMERA_FORMAT",
    "ImuCameraConfig",
    "StaticPose",
    "PoseResult",
    "ImuCameraCalibration",
    "wahba_rotation",
    "gravity_spread_deg",
    "board_pose",
    "integrate_gyro",
    "calibrate_imu_camera",
    "load_imu_camera_calibration",
]

IMU_CAMERA_FORMAT = "bvm-imu-camera/1"
_BOARD_AXES = {"x": 0, "y": 1}


@dataclass(frozen=True)
class ImuCameraConfig:
    """Options of :func:`calibrate_imu_camera` (saved with every result).

    board_vertical_axis : str
        The board axis that hangs vertically: ``"y"`` (down the columns of inner corners, the
        usual landscape board) or ``"x"`` (along the rows). Its sign is fixed so that it points
        down in the image (cameras within 90 deg of upright).
    min_spread_deg : float
        Smallest spread of the gravity directions (module doc), degrees, > 0.
    max_accel_std_m_s2, max_gyro_deg_s, max_gravity_error_m_s2 : float
        Static-pose checks (module doc), > 0.
    gravity_m_s2 : float
        Local gravity, m/s^2.
    nonvertical_factor, min_nonvertical_deg : float
        Residual outlier test of the board's verticality (module doc).
    min_poses : int
        Fewest usable poses, >= 2.
    hand_eye_weight : float
        Weight of a relative-rotation pair against a gravity pair in the joint fit, per radian of
        rotation, >= 0.
    """

    board_vertical_axis: str = "y"
    min_spread_deg: float = 10.0
    max_accel_std_m_s2: float = 0.1
    max_gyro_deg_s: float = 1.0
    max_gravity_error_m_s2: float = 0.3
    gravity_m_s2: float = 9.81
    nonvertical_factor: float = 4.0
    min_nonvertical_deg: float = 1.0
    min_poses: int = 3
    hand_eye_weight: float = 1.0

    def __post_init__(self) -> None:
        if self.board_vertical_axis not in _BOARD_AXES:
            raise ValueError(f"board_vertical_axis must be one of {sorted(_BOARD_AXES)}, got {self.board_vertical_axis!r}")
        for name in ("min_spread_deg", "max_accel_std_m_s2", "max_gyro_deg_s", "max_gravity_error_m_s2",
                     "gravity_m_s2", "nonvertical_factor", "min_nonvertical_deg"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
        if not self.hand_eye_weight >= 0:
            raise ValueError(f"hand_eye_weight must be >= 0, got {self.hand_eye_weight}")
        if isinstance(self.min_poses, bool) or not isinstance(self.min_poses, int) or self.min_poses < 2:
            raise ValueError(f"min_poses must be an integer >= 2, got {self.min_poses!r}")

    def to_dict(self) -> dict[str, object]:
        return asdict(self)


@dataclass(frozen=True)
class StaticPose:
    """One static pose: the camera image and the IMU's readings while it was taken.

    ``accel_mean_m_s2`` (3,) is the mean specific force in the IMU frame (at rest it points up);
    ``accel_std_m_s2`` the standard deviation of its norm over the interval (None: unknown);
    ``gyro_mean_rad_s`` (3,) the mean gyro (None: unknown).
    """

    name: str
    image: NDArray[np.uint8]
    accel_mean_m_s2: NDArray[np.float64]
    accel_std_m_s2: float | None = None
    gyro_mean_rad_s: NDArray[np.float64] | None = None


@dataclass(frozen=True)
class PoseResult:
    """Per pose: used or why not, the residual (deg) and the two vertical directions."""

    name: str
    used: bool
    residual_deg: float  # NaN where the board was not found
    note: str
    v_camera: tuple[float, float, float] | None
    u_imu: tuple[float, float, float]


@dataclass(frozen=True)
class ImuCameraCalibration:
    """The IMU-to-camera rotation, per-pose diagnostics and warnings (see the module doc for frames)."""

    R_cam_imu: NDArray[np.float64]
    R_head_imu: NDArray[np.float64]
    head_frame: str  # "rectified left camera (R1 applied)" or "the imaging camera"
    poses: tuple[PoseResult, ...]
    rms_residual_deg: float
    spread_deg: float
    warnings: tuple[str, ...]
    hand_eye: dict[str, object] | None
    config: ImuCameraConfig = field(default_factory=ImuCameraConfig)

    def to_dict(self) -> dict[str, object]:
        return {
            "format": IMU_CAMERA_FORMAT,
            "R_head_imu": np.asarray(self.R_head_imu).tolist(),
            "R_cam_imu": np.asarray(self.R_cam_imu).tolist(),
            "head_frame": self.head_frame,
            "rms_residual_deg": self.rms_residual_deg,
            "spread_deg": self.spread_deg,
            "poses": [asdict(p) for p in self.poses],
            "warnings": list(self.warnings),
            "hand_eye": self.hand_eye,
            "config": self.config.to_dict(),
        }

    def save(self, path: str | Path) -> None:
        """Write the JSON of :data:`IMU_CAMERA_FORMAT` (what :func:`load_imu_camera_calibration` reads)."""
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(json.dumps(self.to_dict(), indent=2))


def load_imu_camera_calibration(path: str | Path) -> NDArray[np.float64]:
    """``R_head_imu`` (3, 3) from a file written by ``bvm calibrate-imu-camera``.

    The file is JSON with ``"format": "bvm-imu-camera/1"`` and ``"R_head_imu"``, a proper
    rotation as three rows (IMU-frame vectors -> head-frame vectors, ``v_H = R v_IMU``); the
    rest (per-pose residuals, warnings, options) documents how it was obtained.
    """
    p = Path(path)
    d = read_format_json(p, fmt=IMU_CAMERA_FORMAT, what="IMU-camera calibration",
                         remedy="write one with bvm calibrate-imu-camera")
    try:
        R = np.asarray(d["R_head_imu"], dtype=np.float64)
    except (KeyError, TypeError, ValueError):
        raise ValueError(f"{p}: R_head_imu missing or not numeric") from None
    if R.shape != (3, 3) or not is_rotation(R, atol=1e-6):
        raise ValueError(f"{p}: R_head_imu must be a 3x3 proper rotation, got {R.tolist()}")
    return R


def wahba_rotation(v: ArrayLike, u: ArrayLike, w: ArrayLike | None = None) -> NDArray[np.float64]:
    """The rotation ``R`` minimising ``sum_i w_i |v_i - R u_i|^2`` (SVD solution, module doc).

    >>> R = wahba_rotation([[0, 1, 0], [0, 0, 1]], [[1, 0, 0], [0, 1, 0]])
    >>> R.round(6).tolist()
    [[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]
    """
    v = np.asarray(v, dtype=np.float64)
    u = np.asarray(u, dtype=np.float64)
    w = np.ones(len(v)) if w is None else np.asarray(w, dtype=np.float64)
    if v.shape != u.shape or v.ndim != 2 or v.shape[1] != 3 or w.shape != (len(v),):
        raise ValueError(f"v and u must both be (n, 3) and w (n,), got {v.shape}, {u.shape}, {w.shape}")
    B = (w[:, None] * v).T @ u
    U, _, Vt = np.linalg.svd(B)
    d = np.sign(np.linalg.det(U @ Vt)) or 1.0
    return U @ np.diag([1.0, 1.0, d]) @ Vt


def gravity_spread_deg(u: ArrayLike) -> float:
    """Spread of unit vectors about their main direction: ``asin(sqrt(1 - c_1))`` in degrees.

    >>> round(gravity_spread_deg([[0, 1, 0], [0, 1, 0]]), 6)
    0.0
    >>> a = np.radians(20.0)
    >>> round(gravity_spread_deg([[0, np.cos(a), np.sin(a)], [0, np.cos(a), -np.sin(a)]]), 6)
    20.0
    """
    u = np.asarray(u, dtype=np.float64)
    c1 = float(np.linalg.eigvalsh(u.T @ u / len(u))[-1])
    return math.degrees(math.asin(math.sqrt(min(1.0, max(0.0, 1.0 - c1)))))


def _angle_deg(a: NDArray, b: NDArray) -> NDArray[np.float64]:
    return np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.sum(a * b, axis=-1)))


def board_pose(image: NDArray[np.uint8], *, K: ArrayLike, D: ArrayLike, board_size: tuple[int, int]
               ) -> NDArray[np.float64] | None:
    """The board's rotation ``R_cb`` (board -> camera, (3, 3)) in one image, or None if not found."""
    grey = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    found = detect_board_corners(grey, board_size)
    if found is None:
        return None
    obj = chessboard_object_points(board_size, 1.0)  # the rotation does not depend on the scale
    ok, rvec, _ = cv2.solvePnP(obj, found.corners.reshape(-1, 1, 2), np.asarray(K, np.float64),
                               np.asarray(D, np.float64), flags=cv2.SOLVEPNP_ITERATIVE)
    if not ok:
        return None
    return cv2.Rodrigues(rvec)[0]


def integrate_gyro(gyro_rad_s: ArrayLike, dt_s: ArrayLike, *, bias_rad_s: ArrayLike) -> NDArray[np.float64]:
    """``B`` (3, 3): how a world-fixed vector's IMU coordinates change over the samples,
    ``x_end = B x_start``; ``B = (prod_k exp([(w_k - bias) dt_k]x))^T`` (body rates, in order)."""
    w = np.asarray(gyro_rad_s, dtype=np.float64) - np.asarray(bias_rad_s, dtype=np.float64)
    dt = np.asarray(dt_s, dtype=np.float64)
    if w.ndim != 2 or w.shape[1] != 3 or dt.shape != (len(w),):
        raise ValueError(f"gyro must be (n, 3) rad/s and dt (n,) s, got {w.shape}, {dt.shape}")
    R = Rotation.identity()
    for r in Rotation.from_rotvec(w * dt[:, None]):
        R = R * r
    return R.as_matrix().T


def _downward_axis(R_cb: NDArray[np.float64], axis: str) -> NDArray[np.float64]:
    v = R_cb[:, _BOARD_AXES[axis]].copy()
    return v if v[1] >= 0 else -v  # point down in the image (camera +Y)


def calibrate_imu_camera(
    poses: Sequence[StaticPose],
    *,
    K: ArrayLike,
    D: ArrayLike,
    board_size: tuple[int, int],
    R_head_cam: ArrayLike | None = None,
    motions: Sequence[tuple[int, int, NDArray[np.float64]]] = (),
    config: ImuCameraConfig = ImuCameraConfig(),
) -> ImuCameraCalibration:
    """The IMU-to-camera rotation from static poses (module doc).

    Parameters
    ----------
    poses : the static poses (image + accelerometer mean, optionally its spread and the gyro mean).
    K, D : the imaging camera's intrinsics (3, 3) and distortion (OpenCV order).
    board_size : inner corners (cols, rows) of the vertical board.
    R_head_cam : camera -> head-frame rotation (e.g. the stereo calibration's ``R1`` for raw
        left images); None: the camera frame is the head frame.
    motions : hand-eye refinement: ``(i, j, B_ij)`` with ``B_ij`` the IMU rotation from pose ``i``
        to pose ``j`` (:func:`integrate_gyro`); empty: gravity alignment only.
    config : ImuCameraConfig

    Raises ``ValueError`` (naming the poses) for too few usable poses or a degenerate set.
    """
    if len(poses) < config.min_poses:
        raise ValueError(f"need at least {config.min_poses} static poses, got {len(poses)}")
    warnings: list[str] = []
    notes: dict[int, str] = {}
    u_all = np.zeros((len(poses), 3))
    gyro = [p.gyro_mean_rad_s for p in poses if p.gyro_mean_rad_s is not None]
    gyro_bias = np.median(np.asarray(gyro), axis=0) if gyro else None
    for i, p in enumerate(poses):
        f = np.asarray(p.accel_mean_m_s2, dtype=np.float64)
        if f.shape != (3,) or not np.all(np.isfinite(f)) or not np.linalg.norm(f) > 0:
            raise ValueError(f"{p.name}: accel_mean_m_s2 must be 3 finite numbers (m/s^2), not all 0, got {f}")
        u_all[i] = -f / np.linalg.norm(f)
        reasons = []
        if abs(np.linalg.norm(f) - config.gravity_m_s2) > config.max_gravity_error_m_s2:
            reasons.append(f"|accel| = {np.linalg.norm(f):.2f} m/s^2, not g = {config.gravity_m_s2:g}")
        if p.accel_std_m_s2 is not None and p.accel_std_m_s2 > config.max_accel_std_m_s2:
            reasons.append(f"accelerometer varied by {p.accel_std_m_s2:.3f} m/s^2 (std)")
        if p.gyro_mean_rad_s is not None and gyro_bias is not None:
            rate = math.degrees(float(np.linalg.norm(np.asarray(p.gyro_mean_rad_s) - gyro_bias)))
            if rate > config.max_gyro_deg_s:
                reasons.append(f"turning at {rate:.2f} deg/s")
        if reasons:
            notes[i] = "not static: " + "; ".join(reasons)
            warnings.append(f"{p.name}: {notes[i]}; left out")
    K = np.asarray(K, dtype=np.float64)
    D = np.asarray(D, dtype=np.float64)
    R_cb: dict[int, NDArray[np.float64]] = {}
    for i, p in enumerate(poses):
        if not isinstance(p.image, np.ndarray) or p.image.dtype != np.uint8 or p.image.ndim not in (2, 3):
            raise ValueError(f"{p.name}: the image must be a uint8 (H, W) or (H, W, 3) array")
        R = board_pose(p.image, K=K, D=D, board_size=board_size)
        if R is None:
            notes.setdefault(i, f"the {board_size[0]}x{board_size[1]} chessboard was not found")
            warnings.append(f"{poses[i].name}: the {board_size[0]}x{board_size[1]} chessboard was not found; left out")
        else:
            R_cb[i] = R
    v_all = {i: _downward_axis(R, config.board_vertical_axis) for i, R in R_cb.items()}
    use = [i for i in range(len(poses)) if i in v_all and i not in notes]
    _require(use, poses, config)
    spread = gravity_spread_deg(u_all[use])
    if spread < config.min_spread_deg:
        raise ValueError(
            f"degenerate poses: the IMU's gravity directions of {len(use)} poses span only {spread:.1f} deg "
            f"(need {config.min_spread_deg:g}); the rig was turned about the vertical only (or hardly "
            "turned). Tilt it forward/back and sideways between poses (up to 30-45 deg about two axes)"
        )
    R = wahba_rotation(np.array([v_all[i] for i in use]), u_all[use])
    res = _angle_deg(u_all @ R.T, np.array([v_all.get(i, np.full(3, np.nan)) for i in range(len(poses))]))
    limit = max(config.nonvertical_factor * float(np.median(res[use])), config.min_nonvertical_deg)
    bad = [i for i in use if res[i] > limit]
    if bad:
        for i in bad:
            notes[i] = f"residual {res[i]:.2f} deg > {limit:.2f} deg: board not vertical or misdetected"
            warnings.append(f"{poses[i].name}: {notes[i]}; left out")
        use = [i for i in use if i not in bad]
        _require(use, poses, config)
        R = wahba_rotation(np.array([v_all[i] for i in use]), u_all[use])
        res = _angle_deg(u_all @ R.T, np.array([v_all.get(i, np.full(3, np.nan)) for i in range(len(poses))]))
    hand_eye = None
    if motions:
        R, hand_eye = _refine_hand_eye(R, motions, R_cb, v_all, u_all, use, poses, config, warnings)
        res = _angle_deg(u_all @ R.T, np.array([v_all.get(i, np.full(3, np.nan)) for i in range(len(poses))]))
    H = np.eye(3) if R_head_cam is None else np.asarray(R_head_cam, dtype=np.float64)
    if not is_rotation(H):
        raise ValueError("R_head_cam must be a 3x3 proper rotation (camera -> head frame)")
    results = tuple(
        PoseResult(name=p.name, used=i in use, residual_deg=float(res[i]), note=notes.get(i, ""),
                   v_camera=tuple(float(x) for x in v_all[i]) if i in v_all else None,
                   u_imu=tuple(float(x) for x in u_all[i]))
        for i, p in enumerate(poses))
    return ImuCameraCalibration(
        R_cam_imu=R, R_head_imu=H @ R,
        head_frame="the imaging camera" if R_head_cam is None else "rectified left camera (R_head_cam applied)",
        poses=results, rms_residual_deg=float(np.sqrt(np.mean(res[use] ** 2))), spread_deg=spread,
        warnings=tuple(warnings), hand_eye=hand_eye, config=config,
    )


def _require(use: list[int], poses: Sequence[StaticPose], config: ImuCameraConfig) -> None:
    if len(use) < config.min_poses:
        raise ValueError(f"only {len(use)} usable static poses of {len(poses)} (need {config.min_poses}); "
                         "see the warnings for why the others were left out")


def _refine_hand_eye(R, motions, R_cb, v_all, u_all, use, poses, config, warnings):
    """Joint weighted Wahba fit of gravity pairs and relative-rotation pairs (module doc)."""
    a_vecs, b_vecs, names = [], [], []
    for i, j, B in motions:
        if i in R_cb and j in R_cb and i in use and j in use:
            A = R_cb[j] @ R_cb[i].T
            a_vecs.append(Rotation.from_matrix(A).as_rotvec())
            b_vecs.append(Rotation.from_matrix(np.asarray(B, np.float64)).as_rotvec())
            names.append(f"{poses[i].name}->{poses[j].name}")
    if len(a_vecs) < 2:
        warnings.append("hand-eye refinement skipped: fewer than 2 motions between usable poses")
        return R, {"used": False, "reason": "fewer than 2 motions between usable poses"}
    a, b = np.array(a_vecs), np.array(b_vecs)
    angles = np.linalg.norm(b, axis=1)
    axes = b / np.maximum(angles[:, None], 1e-12)
    axis_spread = gravity_spread_deg(axes)
    if axis_spread < config.min_spread_deg:
        msg = (f"hand-eye refinement skipped: the {len(b)} motions turn about one axis (axes span "
               f"{axis_spread:.1f} deg < {config.min_spread_deg:g}); turn the rig about two axes")
        warnings.append(msg)
        return R, {"used": False, "reason": msg}
    # Unit vectors with weights: gravity pairs weight 1, rotation pairs hand_eye_weight * angle (rad).
    v = np.vstack([np.array([v_all[i] for i in use]), a / np.maximum(np.linalg.norm(a, axis=1)[:, None], 1e-12)])
    u = np.vstack([u_all[use], axes])
    w = np.concatenate([np.ones(len(use)), config.hand_eye_weight * angles])
    R2 = wahba_rotation(v, u, w)
    rot_res = _angle_deg(b @ R2.T, a)
    change = float(np.degrees(Rotation.from_matrix(R2 @ R.T).magnitude()))
    return R2, {"used": True, "motions": names, "rotation_axis_residual_deg": [float(x) for x in rot_res],
                "change_from_gravity_only_deg": change, "axis_spread_deg": axis_spread}
