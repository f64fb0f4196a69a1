"""The simulated room's reverberation, heard through the robot's head as it turns.

The scene's box room (``bvm.sim.scene.Room``) is a shoebox with one wall absorption chosen by
Sabine's formula for ``EarConfig.rt60_s`` (``bvm.audition.rooms.image_sources``: pyroomacoustics'
image-source model, the same as the calibration's rooms). For a source at ``p_W`` (room frame,
the head's centre at the origin) and the head's rotation ``R_WH``, the room's part of the
response, relative to the direct path that ``bvm.sim.ears`` renders exactly, is::

    h_room(t) = sum_{i: 1 <= order <= N, r_i / c < t_mix} (beta_i r_0 / r_i) g(R_WH^T v_i / r_i)(t - (r_i - r_0) / c)
              + (r_ref / r_0) 4 pi r_0 sum_j e(t) n_j(t) / sqrt(J E(g_j))  *  g_j(t)      (t >= t_mix - r_0 / c)

``N`` = :data:`EARLY_ORDER` and ``t_mix = N min(size) / c`` (every image nearer has at most ``N``
reflections; the calibration's rooms use order 12, the simulator a lower one for speed, the
standard hybrid of early images and a statistical late field); ``g(d)`` the head's HRIR for the head-frame direction ``d`` at the source's distance ``r_0``
(with the simulator's level calibration and 1/r spreading); ``v_i``, ``r_i``, ``beta_i`` the
images' vectors from the head, distances and wall damping; the second line Polack's diffuse
tail (``bvm.audition.rooms.diffuse_tail``: ``J`` noises ``n_j`` from random directions, fixed
in the head frame since the late field is isotropic, with the envelope ``e`` matched on the
images before the mixing time ``t_mix``), each through its direction's HRIR normalised to unit
energy ``E``, scaled from the omni units of the images (a direct path of 1) to the direct
path's free-field level ``r_ref / r_0`` (``r_ref`` = 1 m, the level reference). Delays are
rounded to a sample.

The response is recomputed when the source moves by :data:`POSITION_STEP_M` or the source's
head-frame direction changes by :data:`POSE_STEP_DEG` (the head turning), and cached; the tail
is drawn once per source position, so a turning head hears one room.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray
from scipy import fft as sp_fft

from bvm.audition.rooms import TAIL_DIRECTIONS, TAIL_RT60S, ImageSources, diffuse_tail, image_sources
from bvm.geometry import direction_to_angles
from bvm.hrtf.sphere import SPEED_OF_SOUND_M_S
from bvm.sim.config import MAX_RT60_S, REF_DISTANCE_M
from bvm.sim.scene import Room

if TYPE_CHECKING:
    from bvm.sim.ears import _SpectrumCache

__all__ = ["RoomReverberation", "EARLY_ORDER", "POSE_STEP_DEG", "POSITION_STEP_M"]

#: Reflections rendered as discrete images, each from its own direction; the later, denser ones
#: are the diffuse tail, from the mixing time of this order on (14 ms per order in a 3-m-high room).
EARLY_ORDER = 4
#: The room's part is recomputed when the source's head-frame direction changes by this, degrees.
POSE_STEP_DEG = 2.0
#: ... or when the source moves by this in the room, metres.
POSITION_STEP_M = 0.05
#: Most room responses' spectra kept before the cache is cleared (each about 0.3 MB at 44.1 kHz).
_CACHE_MAX = 256
#: Most reflection HRIRs kept before that cache is cleared.
_HRIR_CACHE_MAX = 4096


class RoomReverberation:
    """The room's part of each source's response (see the module docstring) for ``hrirs``, the
    simulator's HRIR cache (``bvm.sim.ears.MeasuredHrirs`` or ``SphereHrirs``); ``rng`` draws the
    tails' noises."""

    def __init__(self, hrirs: _SpectrumCache, room: Room, *, rt60_s: float, fs_hz: int,
                 rng: np.random.Generator) -> None:
        import pyroomacoustics as pra

        if not (math.isfinite(rt60_s) and 0.0 < rt60_s <= MAX_RT60_S):
            raise ValueError(f"rt60_s must lie in (0, {MAX_RT60_S}] s, got {rt60_s}")
        self._hrirs, self.room, self.rt60_s, self.fs_hz, self._rng = hrirs, room, float(rt60_s), fs_hz, rng
        try:
            pra.inverse_sabine(self.rt60_s, list(room.size_m), c=SPEED_OF_SOUND_M_S)
        except ValueError as e:
            raise ValueError(f"EarConfig.rt60_s {rt60_s} s cannot be reached in the scene's room "
                             f"{room.size_m} m (too short for its size): {e}") from None
        # shoebox coordinates: the room's lower corner at 0; the head's centre is the room frame's origin
        self._corner = np.asarray(room.center_m) - 0.5 * np.asarray(room.size_m)
        t_mix = ImageSources.mixing_time(room.size_m, EARLY_ORDER)
        #: Samples of every room response (its early part, the tail and an HRIR's length).
        self.n_samples = int(math.ceil((t_mix + TAIL_RT60S * self.rt60_s) * fs_hz)) + hrirs.n_taps
        self._sources: dict[tuple, tuple[ImageSources, NDArray[np.float64]]] = {}
        self._spectra: dict[tuple, NDArray[np.complex128]] = {}
        self._g: dict[tuple, NDArray[np.float64]] = {}  # the reflections' HRIRs by their key, at any pose

    def _position_key(self, k: int, p_W: NDArray[np.float64]) -> tuple:
        return (k, *np.rint(p_W / POSITION_STEP_M).astype(int).tolist())

    def spectrum(self, k: int, p_W: NDArray[np.float64], R_WH: NDArray[np.float64], n_fft: int
                 ) -> NDArray[np.complex128]:
        """``(2, n_fft // 2 + 1)`` spectrum of source ``k``'s room part at room-frame ``p_W`` (m)
        with the head's rotation ``R_WH``; ``n_fft`` >= :attr:`n_samples`."""
        theta, phi = direction_to_angles(np.asarray(p_W) @ R_WH)
        step = math.radians(POSE_STEP_DEG)
        key = (self._position_key(k, p_W), int(round(float(theta) / step)), int(round(float(phi) / step)), n_fft)
        if key not in self._spectra:
            if len(self._spectra) > _CACHE_MAX:
                self._spectra.clear()
            self._spectra[key] = sp_fft.rfft(self.response(k, p_W, R_WH), n_fft, axis=-1)
        return self._spectra[key]

    def _source(self, k: int, p_W: NDArray[np.float64]) -> tuple[ImageSources, NDArray[np.float64]]:
        """Source ``k``'s images at ``p_W`` and its diffuse tail ``(2, n_samples)``, computed once per position."""
        key = self._position_key(k, p_W)
        if key not in self._sources:
            if len(self._sources) > _CACHE_MAX:
                self._sources.clear()
            img = image_sources(self.room.size_m, self.rt60_s, np.asarray(p_W) - self._corner, -self._corner,
                                max_order=EARLY_ORDER)
            self._sources[key] = (img, self._tail(img, float(np.linalg.norm(p_W))))
        return self._sources[key]

    def _tail(self, img: ImageSources, r0: float) -> NDArray[np.float64]:
        # the late field is diffuse (isotropic): its directions are drawn in the head frame and kept
        # as the head turns, which leaves its statistics unchanged and spares a tail per pose
        hrirs, fs, n_taps = self._hrirs, self.fs_hz, self._hrirs.n_taps
        i0 = int(round((img.mixing_time_s - r0 / SPEED_OF_SOUND_M_S) * fs))
        u, env, white = diffuse_tail(img, self.rt60_s, fs, self.n_samples - n_taps + 1 - i0, self._rng)
        tu, tp = direction_to_angles(u)
        G = np.stack([hrirs.hrir(float(a), float(b), r0) for a, b in zip(tu, tp)])  # (J, 2, taps)
        e_dir = np.mean(np.sum(G * G, axis=-1), axis=-1)
        noise = env * white / np.sqrt(TAIL_DIRECTIONS * e_dir)[:, None]
        n_t = white.shape[1] + n_taps - 1
        n_fft = sp_fft.next_fast_len(n_t, real=True)
        spec = sp_fft.rfft(noise, n_fft)[:, None, :] * sp_fft.rfft(G, n_fft)  # (J, 2, f)
        level = 4.0 * math.pi * r0 * (REF_DISTANCE_M / r0)  # omni units -> the direct path's free-field level
        h = np.zeros((2, self.n_samples))
        h[:, i0: i0 + n_t] = level * sp_fft.irfft(spec.sum(axis=0), n_fft)[:, :n_t]
        return h

    def response(self, k: int, p_W: NDArray[np.float64], R_WH: NDArray[np.float64]) -> NDArray[np.float64]:
        """``(2, n_samples)`` room part of source ``k``'s response (pascals per pascal at 1 m, like
        the direct path's HRIRs), its sample 0 at the direct path's arrival."""
        img, tail = self._source(k, p_W)
        hrirs, c, fs = self._hrirs, SPEED_OF_SOUND_M_S, self.fs_hz
        r0 = float(np.linalg.norm(p_W))
        r = img.distance_m
        early = img.early() & (img.order > 0)
        h = tail.copy()
        n_taps = hrirs.n_taps
        # early reflections from their head-frame directions, grouped by the HRIR they are heard through
        d_H = (img.vectors_m[early] / r[early, None]) @ R_WH
        th, ph = direction_to_angles(d_H)
        gain = img.amplitude[early] * 4.0 * math.pi * r0  # beta_i r0 / r_i
        delay = np.rint((r[early] - r0) / c * fs).astype(np.intp)
        groups: dict[tuple, list[int]] = {}
        for i, key in enumerate(hrirs.keys(th, ph, r0)):
            groups.setdefault(key, []).append(i)
        for key, members in groups.items():
            g = self._g.get(key)
            if g is None:
                if len(self._g) > _HRIR_CACHE_MAX:
                    self._g.clear()
                g = self._g[key] = hrirs.hrir(float(th[members[0]]), float(ph[members[0]]), r0)
            for i in members:
                h[:, delay[i]: delay[i] + n_taps] += gain[i] * g
        return h
