"""Loader for BROAD benchmark trials (Laidig, Caruso, Cereatti, Seel, Data 6(7), 2021), by name or by path.

Each trial is a MAT v5 file: ``imu_gyr`` (N,3) rad/s, ``imu_acc`` (N,3) m/s^2 (+g up at rest,
the convention of :mod:`bvm.vestibular`), ``opt_quat`` (N,4) optical ground-truth orientation
``[w, x, y, z]`` of the IMU relative to East-North-Up, ``movement`` (N,) the samples to
score, ``sampling_rate`` 285.714 Hz. Rows where the optical markers were lost are NaN in
``opt_quat`` (the IMU data stay valid). Licence CC BY 4.0 (``data/imu/broad/LICENSE_CC-BY-4.0.txt``).

The project ships five trials in ``data/imu/broad/`` (:data:`BROAD_TRIALS`); any other trial of
the benchmark loads by path.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from bvm.datasets import data_path

__all__ = ["BroadTrial", "load_broad_trial", "broad_trial_names", "BROAD_TRIALS"]

#: The trials shipped with the project.
BROAD_TRIALS = (
    "01_undisturbed_slow_rotation_A",
    "06_undisturbed_fast_rotation_A",
    "10_undisturbed_slow_translation_A",
    "15_undisturbed_fast_translation_A",
    "24_disturbed_tapping_A",
)

#: Fields a BROAD MAT file must hold.
_FIELDS = ("imu_gyr", "imu_acc", "opt_quat", "movement", "sampling_rate")


@dataclass(frozen=True)
class BroadTrial:
    """One BROAD trial: IMU data, optical ground truth and the scoring mask."""

    name: str
    gyro_rad_s: NDArray[np.float64]
    accel_m_s2: NDArray[np.float64]
    quat_true: NDArray[np.float64]
    movement: NDArray[np.bool_]
    sampling_rate_hz: float
    description: str

    @property
    def t_s(self) -> NDArray[np.float64]:
        """Sample times in seconds from 0 at ``sampling_rate_hz``."""
        return np.arange(self.gyro_rad_s.shape[0]) / self.sampling_rate_hz

    @property
    def n(self) -> int:
        """Number of samples."""
        return int(self.gyro_rad_s.shape[0])


def broad_trial_names() -> tuple[str, ...]:
    """Names of the shipped trials."""
    return BROAD_TRIALS


def _description(path: Path, name: str) -> str:
    """The trial's description from a ``trials.json`` beside the file, else from the shipped one."""
    for meta in (path.parent / "trials.json", data_path("imu", "broad", "trials.json")):
        if meta.is_file():
            try:
                desc = json.loads(meta.read_text()).get("trials", {}).get(name, {}).get("description")
            except (json.JSONDecodeError, AttributeError):
                continue
            if desc:
                return str(desc)
    return ""


def load_broad_trial(name_or_path: str | Path) -> BroadTrial:
    """Load a BROAD trial: a shipped one by name (:data:`BROAD_TRIALS`) or any trial's ``.mat`` file by path.

    Raises ``FileNotFoundError`` for a missing file and ``ValueError`` for a file that is not
    a readable BROAD trial (truncated, missing fields, inconsistent shapes).
    """
    import scipy.io

    if str(name_or_path) in BROAD_TRIALS:
        path = data_path("imu", "broad", f"{name_or_path}.mat")
    else:
        path = Path(name_or_path)
        if path.suffix != ".mat":
            raise ValueError(f"unknown BROAD trial {str(name_or_path)!r}: give a shipped name {BROAD_TRIALS} "
                             f"or the path of a trial's .mat file")
        if not path.is_file():
            raise FileNotFoundError(f"BROAD trial file {path} does not exist")
    try:
        d = scipy.io.loadmat(path, squeeze_me=True)
    except Exception as exc:  # scipy raises several types for truncated / non-MAT files
        raise ValueError(f"cannot read {path} as a MAT file (truncated or not a BROAD trial?): {exc}") from exc
    missing = [f for f in _FIELDS if f not in d]
    if missing:
        raise ValueError(f"{path} is not a BROAD trial: fields {missing} are missing (needs {list(_FIELDS)})")
    gyro = np.ascontiguousarray(d["imu_gyr"], dtype=np.float64)
    accel = np.ascontiguousarray(d["imu_acc"], dtype=np.float64)
    quat = np.ascontiguousarray(d["opt_quat"], dtype=np.float64)
    movement = np.asarray(d["movement"]).astype(bool)
    n = gyro.shape[0] if gyro.ndim == 2 else -1
    if gyro.shape != (n, 3) or accel.shape != (n, 3) or quat.shape != (n, 4) or movement.shape != (n,) or n < 1:
        raise ValueError(f"{path}: inconsistent shapes imu_gyr {gyro.shape}, imu_acc {accel.shape}, "
                         f"opt_quat {quat.shape}, movement {movement.shape} (need (N,3), (N,3), (N,4), (N,))")
    rate = float(d["sampling_rate"])
    if not (np.isfinite(rate) and rate > 0):
        raise ValueError(f"{path}: sampling_rate must be a positive number of Hz; got {rate!r}")
    name = path.stem
    return BroadTrial(name=name, gyro_rad_s=gyro, accel_m_s2=accel, quat_true=quat, movement=movement,
                      sampling_rate_hz=rate, description=_description(path, name))
