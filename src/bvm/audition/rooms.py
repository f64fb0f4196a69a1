"""Binaural room impulse responses: pyroomacoustics' image-source model heard through HRIRs.

A shoebox room (Allen & Berkley 1979, ``pyroomacoustics.ShoeBox``) with one wall absorption
chosen by Sabine's formula for the wanted RT60 (``pyroomacoustics.inverse_sabine``). Every
image source ``i`` (position ``x_i``, wall damping ``beta_i``) up to :data:`ISM_MAX_ORDER`
reflections is heard from its own head-frame direction ``d_i``::

    h_ear(t) = sum_i beta_i / (4 pi r_i) * hrir_ear(d_i)(t - r_i / c)       (image method)

(nearest measured direction, delay rounded to a sample), with ``r_i = |x_i - listener|``.
Images arriving after the mixing time ``t_mix`` (where a truncated order would start to
miss images) are dropped and replaced by a diffuse tail: uncorrelated noises from
:data:`TAIL_DIRECTIONS` directions spread over the sphere, each heard through its HRIR,
with the energy envelope ``exp(-13.8 t / RT60)`` matched to the image-source energy just
before ``t_mix`` (Polack's statistical model of late reverberation).

The result is scaled so that the direct path is the HRIR itself (an anechoic rendering is
the direct path alone) and an image at ``r_i`` has ``r_0 / r_i`` of its level (``r_0`` the
source distance, metres).
Head frame: X right, Y down, Z forward (docs/conventions.md section 1); room frame: x, y horizontal,
z up; the head looks along ``yaw_rad`` in the room's xy plane.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import fft as sp_fft

from bvm.hrtf import HRIRSet
from bvm.hrtf.sphere import SPEED_OF_SOUND_M_S

__all__ = ["Room", "ImageSources", "image_sources", "diffuse_tail", "random_room", "binaural_room_ir",
           "ISM_MAX_ORDER", "TAIL_DIRECTIONS", "TAIL_RT60S"]

#: Reflection order of the image-source part.
ISM_MAX_ORDER = 12
#: Directions of the diffuse late tail.
TAIL_DIRECTIONS = 24
#: Energy envelope ln(10^6) = 13.8: the level falls 60 dB in one RT60.
_LN_1E6 = math.log(1e6)
#: The tail's level is matched on the image-source energy in this window before the mixing time, s.
_MATCH_WINDOW_S = 0.02
#: The response is cut where the tail is 60 dB down, times this.
TAIL_RT60S = 1.0
#: Sample rate handed to pyroomacoustics for the image positions (which do not depend on it), Hz.
_ISM_FS_HZ = 16000
#: Listener and source keep this far from every wall, metres.
_WALL_CLEARANCE_M = 0.5


@dataclass(frozen=True)
class Room:
    """A shoebox room: ``size_m`` (x, y, z) metres, ``rt60_s`` seconds, the head centre
    ``listener_m`` (room coordinates, metres) and the head's facing ``yaw_rad`` (from +x toward +y)."""

    size_m: tuple[float, float, float]
    rt60_s: float
    listener_m: tuple[float, float, float]
    yaw_rad: float = 0.0

    def __post_init__(self) -> None:
        if len(self.size_m) != 3 or min(self.size_m) <= 0:
            raise ValueError(f"size_m must be three positive lengths in metres, got {self.size_m}")
        if not (np.isfinite(self.rt60_s) and self.rt60_s > 0):
            raise ValueError(f"rt60_s must be > 0 seconds, got {self.rt60_s}")
        if any(not (0.0 < p < s) for p, s in zip(self.listener_m, self.size_m)):
            raise ValueError(f"listener_m {self.listener_m} must lie inside the room {self.size_m}")

    def head_axes(self) -> NDArray[np.float64]:
        """Rows: the head's X (right), Y (down), Z (forward) axes in room coordinates."""
        c, s = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        return np.array([[s, -c, 0.0], [0.0, 0.0, -1.0], [c, s, 0.0]])

    def source_position(self, theta: float, phi: float, distance_m: float) -> NDArray[np.float64]:
        """Room coordinates of a source at head-frame ``(theta, phi)`` rad and ``distance_m``."""
        d = np.array([math.cos(phi) * math.sin(theta), -math.sin(phi), math.cos(phi) * math.cos(theta)])
        return np.asarray(self.listener_m) + distance_m * (d @ self.head_axes())


def random_room(rng: np.random.Generator, *, rt60_s: float, theta: float, phi: float, distance_m: float,
                size_range_m: tuple[tuple[float, float], ...] = ((4.0, 8.0), (3.5, 6.5), (2.6, 3.4)),
                max_tries: int = 200) -> Room:
    """A random room (size, listener position and yaw) that holds a source at ``(theta, phi, distance_m)``."""
    for _ in range(max_tries):
        size = tuple(float(rng.uniform(lo, hi)) for lo, hi in size_range_m)
        lo = _WALL_CLEARANCE_M
        listener = (float(rng.uniform(lo, size[0] - lo)), float(rng.uniform(lo, size[1] - lo)),
                    float(rng.uniform(1.1, min(1.7, size[2] - lo))))
        room = Room(size, float(rt60_s), listener, float(rng.uniform(-math.pi, math.pi)))  # type: ignore[arg-type]
        src = room.source_position(theta, phi, distance_m)
        if np.all(src > lo) and np.all(src < np.asarray(size) - lo):
            return room
    raise ValueError(f"no room in {size_range_m} holds a source {distance_m} m away: reduce distance_m")


@dataclass(frozen=True)
class ImageSources:
    """The image sources of one source in a shoebox room, as seen from the listener.

    ``vectors_m`` ``(n, 3)``: from the listener to each image, room coordinates, metres;
    ``amplitude`` ``(n,)``: ``beta_i / (4 pi r_i)``, the wall damping over spherical spreading;
    ``order`` ``(n,)``: reflections per image (0: the direct path); ``mixing_time_s``: the
    time after which the truncated order starts to miss images (the highest order times the
    shortest room dimension over the speed of sound).
    """

    vectors_m: NDArray[np.float64]
    amplitude: NDArray[np.float64]
    order: NDArray[np.intp]
    mixing_time_s: float

    @property
    def distance_m(self) -> NDArray[np.float64]:
        return np.linalg.norm(self.vectors_m, axis=1)

    @staticmethod
    def mixing_time(size_m: tuple[float, float, float], max_order: int = ISM_MAX_ORDER) -> float:
        """Seconds: every image nearer than this has at most ``max_order`` reflections."""
        return max_order * min(size_m) / SPEED_OF_SOUND_M_S

    def early(self) -> NDArray[np.bool_]:
        """Which images arrive before the mixing time (the rest is the diffuse tail's)."""
        return self.distance_m / SPEED_OF_SOUND_M_S < self.mixing_time_s


def image_sources(size_m: tuple[float, float, float], rt60_s: float, source_m: NDArray[np.float64],
                  listener_m: NDArray[np.float64], *, max_order: int = ISM_MAX_ORDER) -> ImageSources:
    """pyroomacoustics' image-source model, up to ``max_order`` reflections, of a shoebox of
    ``size_m`` (metres) whose one wall absorption gives ``rt60_s`` by Sabine's formula, for a
    source and a listener at room coordinates (metres) inside it."""
    import pyroomacoustics as pra

    c = SPEED_OF_SOUND_M_S
    src = np.asarray(source_m, dtype=np.float64)
    if np.any(src <= 0) or np.any(src >= np.asarray(size_m)):
        raise ValueError("the source lies outside the room")
    absorption, _ = pra.inverse_sabine(rt60_s, list(size_m), c=c)
    absorption = float(min(max(absorption, 1e-3), 1.0))
    # the image positions do not depend on the sample rate; pyroomacoustics needs one
    shoebox = pra.ShoeBox(list(size_m), fs=_ISM_FS_HZ, materials=pra.Material(absorption), max_order=max_order)
    shoebox.add_source(src.tolist())
    shoebox.add_microphone(list(listener_m))
    shoebox.image_source_model()
    s = shoebox.sources[0]
    v = s.images.T - np.asarray(listener_m)  # (n_img, 3)
    r = np.linalg.norm(v, axis=1)
    amp = np.asarray(s.damping).reshape(-1, r.size)[0] / (4.0 * math.pi * r)
    return ImageSources(v, amp, np.asarray(s.orders, dtype=np.intp), ImageSources.mixing_time(size_m, max_order))


def diffuse_tail(images: ImageSources, rt60_s: float, fs_hz: float, n: int, rng: np.random.Generator
                 ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Polack's late tail from the mixing time on: ``(directions (TAIL_DIRECTIONS, 3)`` unit vectors
    in room coordinates, ``envelope (n,)`` its amplitude per sample (omni, the images' units),
    ``white (TAIL_DIRECTIONS, n)`` standard normal noises), the energy density matched on the
    images in the window before the mixing time. The tail heard through direction ``j``'s HRIR
    ``g_j`` is ``envelope * white_j / sqrt(TAIL_DIRECTIONS * E(g_j))`` convolved with ``g_j``
    (``E``: its energy, mean over the ears), summed over ``j``."""
    t_i = images.distance_m / SPEED_OF_SOUND_M_S
    t_mix = images.mixing_time_s
    win = (t_i >= t_mix - _MATCH_WINDOW_S) & (t_i < t_mix)
    density = float(np.sum(images.amplitude[win] ** 2)) / _MATCH_WINDOW_S  # energy per second at t_mix (omni)
    t = np.arange(n) / fs_hz
    env = np.sqrt(density / fs_hz * np.exp(-_LN_1E6 * t / rt60_s))
    u = rng.standard_normal((TAIL_DIRECTIONS, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    return u, env, rng.standard_normal((TAIL_DIRECTIONS, n))


def binaural_room_ir(hrirs: HRIRSet, room: Room, *, theta: float, phi: float, distance_m: float,
                     rng: np.random.Generator) -> NDArray[np.float64]:
    """``(2, n)`` binaural room impulse response at ``hrirs.fs_hz`` for a source at head-frame
    ``(theta, phi)`` rad, ``distance_m`` metres (see the module docstring); ``rng`` draws the tail."""
    fs = hrirs.fs_hz
    c = SPEED_OF_SOUND_M_S
    img = image_sources(room.size_m, room.rt60_s, room.source_position(theta, phi, distance_m),
                        np.asarray(room.listener_m))
    r, amp, t_mix = img.distance_m, img.amplitude, img.mixing_time_s
    keep = img.early()
    d_head = (img.vectors_m[keep] / r[keep, None]) @ room.head_axes().T
    idx = hrirs.nearest_indices(d_head)
    delay = np.rint(r[keep] / c * fs).astype(np.intp)
    n_tail = int(math.ceil(TAIL_RT60S * room.rt60_s * fs))
    n = int(delay.max()) + hrirs.n_taps + n_tail
    h = np.zeros((2, n))
    taps = np.arange(hrirs.n_taps)
    for ear in range(2):
        np.add.at(h[ear], delay[:, None] + taps[None, :], amp[keep, None] * hrirs.ir[idx, ear])
    # diffuse tail (Polack) from t_mix on
    i0 = int(round(t_mix * fs))
    u, env, white = diffuse_tail(img, room.rt60_s, fs, n - i0, rng)
    tail_idx = hrirs.nearest_indices(u)
    # normalise each direction's HRIR energy (mean over ears) so the tail carries the omni energy
    e_dir = np.mean(np.sum(hrirs.ir[tail_idx] ** 2, axis=-1), axis=-1)
    noise = env * white / np.sqrt(TAIL_DIRECTIONS * e_dir)[:, None]
    n_fft = sp_fft.next_fast_len(n - i0 + hrirs.n_taps - 1, real=True)
    spec = sp_fft.rfft(noise, n_fft)[:, None, :] * sp_fft.rfft(hrirs.ir[tail_idx], n_fft)  # (k, 2, f)
    h[:, i0:] += sp_fft.irfft(spec.sum(axis=0), n_fft)[:, : n - i0]
    # the direct path is the HRIR itself (its measured level); an image at r is r0 / r of it
    return h * (4.0 * math.pi * distance_m)
