"""Measured HRIR sets (SOFA, MIT KEMAR, SoundScape Renderer WAV) converted to the project's angle convention.

Project convention (docs/conventions.md section 1): head frame X right, Y down, Z forward; azimuth
``theta = atan2(X, Z)`` in ``(-pi, pi]``, positive to the RIGHT; elevation positive up;
receiver 0 is the LEFT ear. The shipped sets use a counter-clockwise azimuth (90 deg =
left), so ``theta_project = -azimuth_set``, wrapped into ``(-pi, pi]``. The conversion is
checked on the data itself in ``tests/test_hrtf.py`` (a source on the right reaches the
right ear first and louder).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bvm.geometry import angles_to_direction

__all__ = ["HRIRSet", "load_sofa", "load_mit_kemar", "load_ssr_wav", "ccw_deg_to_project_rad"]

#: Number of measured directions blended by :meth:`HRIRSet.interpolate`.
_N_INTERP = 3
#: Angles below this count as the measured direction itself, radians (arccos precision).
_SAME_DIRECTION_RAD = 1e-6


def ccw_deg_to_project_rad(azimuth_ccw_deg: ArrayLike) -> NDArray[np.float64]:
    """Counter-clockwise azimuth in degrees (90 = left) -> project azimuth in radians (+ = right).

    >>> [round(math.degrees(float(a)), 6) for a in ccw_deg_to_project_rad([0.0, 90.0, 270.0, 180.0])]
    [0.0, -90.0, 90.0, 180.0]
    """
    theta = -np.radians(np.asarray(azimuth_ccw_deg, dtype=np.float64))
    theta = np.mod(theta + math.pi, 2.0 * math.pi) - math.pi  # [-pi, pi)
    return np.where(theta <= -math.pi + 1e-12, math.pi, theta) + 0.0


@dataclass(frozen=True, eq=False)
class HRIRSet:
    """A measured HRIR set in the project convention.

    Attributes
    ----------
    ir : float64 array ``(n_dirs, 2, n_taps)``
        Impulse responses; receiver 0 = LEFT ear, 1 = RIGHT ear.
    azimuth, elevation : float64 arrays ``(n_dirs,)``
        Head-frame source directions in radians (azimuth positive to the right).
    distance_m : float64 array ``(n_dirs,)``
        Source distance of each measurement in metres.
    fs_hz : float
        Sampling rate of ``ir`` in Hz.
    name : str
        Where the set came from (for reports).
    """

    ir: NDArray[np.float64]
    azimuth: NDArray[np.float64]
    elevation: NDArray[np.float64]
    distance_m: NDArray[np.float64]
    fs_hz: float
    name: str = ""

    def __post_init__(self) -> None:
        ir = np.asarray(self.ir, dtype=np.float64)
        if ir.ndim != 3 or ir.shape[1] != 2 or ir.shape[0] < 1 or ir.shape[2] < 1:
            raise ValueError(f"ir must have shape (n_dirs, 2, n_taps), got {ir.shape}")
        n = ir.shape[0]
        arrays = {}
        for name in ("azimuth", "elevation", "distance_m"):
            a = np.broadcast_to(np.asarray(getattr(self, name), dtype=np.float64), (n,)).copy()
            if not np.all(np.isfinite(a)):
                raise ValueError(f"{name} contains NaN or infinite values")
            a.setflags(write=False)
            arrays[name] = a
        if not np.all(np.isfinite(ir)):
            raise ValueError("ir contains NaN or infinite values")
        if not (np.isfinite(self.fs_hz) and self.fs_hz > 0):
            raise ValueError(f"fs_hz must be a positive sampling rate in Hz, got {self.fs_hz}")
        ir.setflags(write=False)
        object.__setattr__(self, "ir", ir)
        object.__setattr__(self, "fs_hz", float(self.fs_hz))
        for name, a in arrays.items():
            object.__setattr__(self, name, a)
        object.__setattr__(self, "_dirs", angles_to_direction(arrays["azimuth"], arrays["elevation"]))

    @property
    def n_dirs(self) -> int:
        return int(self.ir.shape[0])

    @property
    def n_taps(self) -> int:
        return int(self.ir.shape[2])

    def _cosines(self, theta: float, phi: float) -> NDArray[np.float64]:
        if not (np.isfinite(theta) and np.isfinite(phi)):
            raise ValueError(f"direction must be finite, got theta={theta}, phi={phi}")
        d = angles_to_direction(float(theta), float(phi))
        return self._dirs @ d  # type: ignore[attr-defined]

    def nearest_index(self, theta: float, phi: float) -> int:
        """Index of the measured direction closest (great-circle) to head-frame ``(theta, phi)`` rad."""
        return int(np.argmax(self._cosines(theta, phi)))

    def nearest_indices(self, directions: NDArray[np.float64]) -> NDArray[np.intp]:
        """Index of the measured direction closest to each head-frame unit vector ``(n, 3)``."""
        d = np.asarray(directions, dtype=np.float64)
        if d.ndim != 2 or d.shape[1] != 3 or not np.all(np.isfinite(d)):
            raise ValueError(f"directions must be finite unit vectors (n, 3), got shape {d.shape}")
        return np.argmax(d @ self._dirs.T, axis=1)  # type: ignore[attr-defined]

    def nearest(self, theta: float, phi: float) -> NDArray[np.float64]:
        """``(2, n_taps)`` HRIR of the measured direction nearest to ``(theta, phi)`` (radians)."""
        return self.ir[self.nearest_index(theta, phi)]

    def interpolate(self, theta: float, phi: float) -> NDArray[np.float64]:
        """``(2, n_taps)`` HRIR blended from the 3 nearest directions, inverse-angle weighted.

        An exact measured direction returns its own HRIR. (Plain time-domain blending; with the
        shipped sets' 1-6 deg spacing the comb artefacts stay small.)
        """
        cos = np.clip(self._cosines(theta, phi), -1.0, 1.0)
        k = min(_N_INTERP, self.n_dirs)
        idx = np.argpartition(-cos, k - 1)[:k]
        ang = np.arccos(cos[idx])
        if ang.min() < _SAME_DIRECTION_RAD:
            return self.ir[idx[np.argmin(ang)]]
        w = 1.0 / ang
        w /= w.sum()
        return np.tensordot(w, self.ir[idx], axes=1)

    def subset(self, mask: ArrayLike) -> "HRIRSet":
        """The set restricted to the directions where ``mask`` (bool ``(n_dirs,)``) is True."""
        m = np.asarray(mask, dtype=bool)
        if m.shape != (self.n_dirs,) or not m.any():
            raise ValueError(f"mask must be a bool array of shape ({self.n_dirs},) with a True entry")
        return HRIRSet(self.ir[m], self.azimuth[m], self.elevation[m], self.distance_m[m],
                       self.fs_hz, self.name)


def load_sofa(path: str | Path) -> HRIRSet:
    """Read a SOFA ``SimpleFreeFieldHRIR`` file (HDF5) into the project convention.

    ``SourcePosition`` must be spherical (azimuth deg counter-clockwise, elevation deg,
    distance m); receiver 0 is taken as the left ear (checked on the shipped data; the
    file's ``ReceiverPosition`` sign is wrong, see data/SOURCES.md).
    """
    import h5py

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"SOFA file not found: {path}")
    try:
        with h5py.File(path, "r") as f:
            conv = f.attrs.get("SOFAConventions", b"")
            conv = conv.decode() if isinstance(conv, bytes) else str(conv)
            if conv != "SimpleFreeFieldHRIR":
                raise ValueError(f"{path}: SOFAConventions is {conv!r}; only 'SimpleFreeFieldHRIR' is supported")
            ir = np.asarray(f["Data.IR"], dtype=np.float64)
            fs = float(np.ravel(f["Data.SamplingRate"])[0])
            pos = np.asarray(f["SourcePosition"], dtype=np.float64)
            ptype = f["SourcePosition"].attrs.get("Type", b"spherical")
            ptype = ptype.decode() if isinstance(ptype, bytes) else str(ptype)
    except (OSError, KeyError, IndexError, TypeError) as exc:  # not HDF5, truncated, a field missing
        raise ValueError(f"{path} is not a readable SOFA file ({type(exc).__name__}: {exc})") from exc
    if ptype != "spherical":
        raise ValueError(f"{path}: SourcePosition type {ptype!r} is not supported (need 'spherical')")
    if ir.ndim != 3 or ir.shape[1] != 2:
        raise ValueError(f"{path}: Data.IR must be (M, 2, N), got {ir.shape}")
    pos = np.broadcast_to(pos, (ir.shape[0], 3))
    return HRIRSet(ir, ccw_deg_to_project_rad(pos[:, 0]), np.radians(pos[:, 1]), pos[:, 2], fs, path.name)


def load_mit_kemar(path: str | Path) -> HRIRSet:
    """Read the MIT KEMAR ``.npz`` (arrays ``ir`` (n, 2, taps), ``source_position`` (n, 3), ``fs``)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"MIT KEMAR npz not found: {path}")
    with np.load(path) as d:
        missing = {"ir", "source_position", "fs"} - set(d.files)
        if missing:
            raise ValueError(f"{path}: missing arrays {sorted(missing)}")
        ir = np.asarray(d["ir"], dtype=np.float64)
        pos = np.asarray(d["source_position"], dtype=np.float64)
        fs = float(d["fs"])
    return HRIRSet(ir, ccw_deg_to_project_rad(pos[:, 0]), np.radians(pos[:, 1]), pos[:, 2], fs, path.name)


#: SoundScape Renderer HRIR files: one horizontal ring, this many degrees apart, counter-clockwise.
SSR_STEP_DEG = 1.0


def load_ssr_wav(path: str | Path, *, distance_m: float) -> HRIRSet:
    """Read a SoundScape Renderer HRIR file: a horizontal-plane set as one multichannel WAV.

    Layout (SSR manual, "Binaural Renderer"): 720 channels, two per direction, the left ear first,
    for sources at 0, 1, ..., 359 deg counter-clockwise (90 deg = left; checked on the shipped
    FABIAN set: at 90 deg the left ear leads by 28 samples and is 18 dB louder), elevation 0.
    The format stores no distance, so the caller gives ``distance_m`` (metres, > 0). Integer
    samples are scaled to [-1, 1).
    """
    import struct

    from scipy.io import wavfile

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"SSR HRIR file not found: {path}")
    if not (math.isfinite(distance_m) and distance_m > 0):
        raise ValueError(f"distance_m must be a positive distance in metres, got {distance_m}")
    try:
        fs, x = wavfile.read(path)
    except (ValueError, EOFError, struct.error) as exc:  # not a WAV, truncated
        raise ValueError(f"{path} is not a readable WAV file ({exc})") from exc
    n_dirs = round(360.0 / SSR_STEP_DEG)
    if x.ndim != 2 or x.shape[1] != 2 * n_dirs or x.shape[0] < 1:
        raise ValueError(f"{path}: an SSR HRIR file has {2 * n_dirs} channels (two per degree), "
                         f"got shape {x.shape}")
    if np.issubdtype(x.dtype, np.integer):
        x = x / float(-np.iinfo(x.dtype).min)
    ir = np.ascontiguousarray(np.asarray(x, dtype=np.float64).T.reshape(n_dirs, 2, -1))
    az = ccw_deg_to_project_rad(SSR_STEP_DEG * np.arange(n_dirs))
    return HRIRSet(ir, az, np.zeros(n_dirs), np.full(n_dirs, float(distance_m)), float(fs), path.name)
