"""The simulated room's reverberation: early reflections against a hand-enumerated image method,
the decay against the asked RT60, seamless streaming of long responses, and clear errors."""

from __future__ import annotations

import itertools
import math
from dataclasses import replace

import numpy as np
import pytest
from scipy import signal

from bvm.geometry import direction_to_angles, head_rotation
from bvm.hrtf.sphere import SPEED_OF_SOUND_M_S
from bvm.sim import reverberation as rev
from bvm.sim.config import EarConfig
from bvm.sim.ears import EarRenderer, MeasuredHrirs, SourceTimeline, load_hrirs
from bvm.sim.scenario import SourceSpec, default_scenario_path, load_scenario
from bvm.sim.simulator import Simulator
from bvm.sim.scene import Room

ROOM = Room()  # the scenes' default box, 6 x 3 x 6 m, the head near its centre
SPEECH = SourceSpec("speech", ("cmu_arctic_us_aew_a0001.wav",), level_db_spl=62.0, gap_s=0.2)
FS = 44100


@pytest.fixture(scope="module")
def qu_hrirs() -> MeasuredHrirs:
    return MeasuredHrirs(load_hrirs("qu_kemar_3m", 0.0875), FS)


def _early_reference(hrirs: MeasuredHrirs, room: Room, rt60_s: float, p_W: np.ndarray, R_WH: np.ndarray,
                     n: int) -> np.ndarray:
    """The early reflections, written straight from Allen & Berkley's image method: along each axis of
    a room ``[0, L]`` a source at ``x`` has images at ``2 m L + x`` (``2|m|`` reflections) and
    ``2 m L - x`` (``|2m - 1|``); an image of order ``k`` (its reflections over the three axes) has
    the pressure reflection ``sqrt(1 - alpha) ** k``, alpha from Sabine's formula; orders 1 to
    ``EARLY_ORDER``, those arriving before the mixing time (that order's); each heard through the HRIR of its own head-frame direction
    at ``(beta r0 / r)`` of the direct path's level, ``(r - r0) / c`` after it."""
    size = np.asarray(room.size_m)
    corner = np.asarray(room.center_m) - 0.5 * size
    src, lis = np.asarray(p_W) - corner, -corner
    V, S = float(np.prod(size)), 2.0 * (size[0] * size[1] + size[1] * size[2] + size[0] * size[2])
    alpha = 24.0 * math.log(10.0) * V / (SPEED_OF_SOUND_M_S * S * rt60_s)
    beta = math.sqrt(1.0 - alpha)
    n_max = rev.EARLY_ORDER
    t_mix = n_max * float(size.min()) / SPEED_OF_SOUND_M_S
    r0 = float(np.linalg.norm(p_W))
    per_axis = []
    for a in range(3):
        opts = []
        for m in range(-8, 9):
            opts.append((2 * m * size[a] + src[a], 2 * abs(m)))
            opts.append((2 * m * size[a] - src[a], abs(2 * m - 1)))
        per_axis.append(opts)
    h = np.zeros((2, n))
    for (x, kx), (y, ky), (z, kz) in itertools.product(*per_axis):
        order = kx + ky + kz
        v = np.array([x, y, z]) - lis
        r = float(np.linalg.norm(v))
        if not (1 <= order <= n_max) or r / SPEED_OF_SOUND_M_S >= t_mix:
            continue
        th, ph = direction_to_angles((v / r) @ R_WH)
        d = int(np.rint((r - r0) / SPEED_OF_SOUND_M_S * FS))
        h[:, d: d + hrirs.n_taps] += beta**order * r0 / r * hrirs.hrir(float(th), float(ph), r0)
    return h


def test_early_reflections_match_the_image_method_written_out(qu_hrirs, monkeypatch):
    real_tail = rev.diffuse_tail

    def silent_tail(img, rt60_s, fs_hz, n, rng):  # the early part alone
        u, env, white = real_tail(img, rt60_s, fs_hz, n, rng)
        return u, np.zeros_like(env), white

    monkeypatch.setattr(rev, "diffuse_tail", silent_tail)
    room_part = rev.RoomReverberation(qu_hrirs, ROOM, rt60_s=0.4, fs_hz=FS, rng=np.random.default_rng(0))
    p_W = np.array([0.9, 0.1, 2.1])
    R_WH = head_rotation(math.radians(-20.0), math.radians(8.0))
    h = room_part.response(0, p_W, R_WH)
    ref = _early_reference(qu_hrirs, ROOM, 0.4, p_W, R_WH, h.shape[1])
    assert np.abs(ref).max() > 0
    # pyroomacoustics keeps the images in float32: a delay or nearest direction rounded the other
    # way moves one image by a sample (measured 0.7 % rms); a wrong rotation, level or order is tens of %
    assert np.sqrt(np.sum((h - ref) ** 2) / np.sum(ref**2)) < 0.02


def _t30_s(h: np.ndarray, fs: int) -> float:
    """Schroeder's backward integral, the -5 to -35 dB slope extrapolated to 60 dB."""
    e = np.sum(h * h, axis=0)
    edc = np.cumsum(e[::-1])[::-1]
    db = 10.0 * np.log10(edc / edc[0])
    t = np.arange(db.size) / fs
    sel = (db <= -5.0) & (db >= -35.0)
    slope = np.polyfit(t[sel], db[sel], 1)[0]
    return -60.0 / slope


@pytest.mark.parametrize("rt60_s", [0.3, 0.6])
def test_the_room_decays_in_the_asked_reverberation_time(qu_hrirs, rt60_s):
    room_part = rev.RoomReverberation(qu_hrirs, ROOM, rt60_s=rt60_s, fs_hz=FS, rng=np.random.default_rng(1))
    p_W = np.array([-0.5, 0.0, 1.8])
    R = np.eye(3)
    direct = qu_hrirs.hrir(*[float(a) for a in direction_to_angles(p_W)], float(np.linalg.norm(p_W)))
    h = room_part.response(0, p_W, R)
    h[:, : direct.shape[1]] += direct
    assert _t30_s(h, FS) == pytest.approx(rt60_s, rel=0.1)


@pytest.mark.parametrize("rt60_s", [0.3, 0.6])
def test_direct_to_reverberant_ratio_follows_the_diffuse_field_theory(qu_hrirs, rt60_s):
    """Sabine's diffuse field: reverberant over direct energy ``16 pi r^2 / A`` with the absorption
    area ``A = 24 ln(10) V / (c RT60)``, so the ratio is ``20 log10(r_c / r)`` dB, ``r_c = sqrt(A / 16 pi)``."""
    room_part = rev.RoomReverberation(qu_hrirs, ROOM, rt60_s=rt60_s, fs_hz=FS, rng=np.random.default_rng(5))
    r = 1.6
    p_W = np.array([0.0, 0.0, r])  # straight ahead, where the HRIRs' level is the free field's
    direct = qu_hrirs.hrir(0.0, 0.0, r)
    h = room_part.response(0, p_W, np.eye(3))
    drr_db = 10.0 * math.log10(np.sum(direct**2) / np.sum(h**2))
    V = float(np.prod(ROOM.size_m))
    A = 24.0 * math.log(10.0) * V / (SPEED_OF_SOUND_M_S * rt60_s)
    theory_db = 20.0 * math.log10(math.sqrt(A / (16.0 * math.pi)) / r)
    assert drr_db == pytest.approx(theory_db, abs=1.5)


def test_more_reverberation_means_a_louder_room_and_the_cache_follows_the_head(qu_hrirs):
    p_W = 2.0 * np.array([math.sin(math.radians(10.0)), 0.0, math.cos(math.radians(10.0))])  # on a pose step
    e = {}
    for rt in (0.3, 0.6):
        room_part = rev.RoomReverberation(qu_hrirs, ROOM, rt60_s=rt, fs_hz=FS, rng=np.random.default_rng(2))
        e[rt] = float(np.sum(room_part.response(0, p_W, np.eye(3)) ** 2))
    assert e[0.6] > 1.5 * e[0.3]
    # the same pose within the step reuses the response; a turn beyond it recomputes it
    room_part = rev.RoomReverberation(qu_hrirs, ROOM, rt60_s=0.3, fs_hz=FS, rng=np.random.default_rng(2))
    a = room_part.spectrum(0, p_W, np.eye(3), 32768)
    assert room_part.spectrum(0, p_W, head_rotation(math.radians(0.4), 0.0), 32768) is a
    b = room_part.spectrum(0, p_W, head_rotation(math.radians(30.0), 0.0), 32768)
    assert b is not a and not np.allclose(a, b)


def test_reverberant_blocks_join_without_seams_and_match_one_long_convolution():
    cfg = EarConfig(hrtf="qu_kemar_3m", mic_noise_db_spl=-40.0, rt60_s=0.3)
    p_H = np.array([[1.2, 0.0, 1.6]])
    ears = EarRenderer(cfg, (SPEECH,), lambda t: p_H, rng=np.random.default_rng(0), room=ROOM,
                       head_rotation=lambda t: np.eye(3))
    t_edges = [0.0, 0.013, 0.05, 0.21, 0.4, 0.77, 1.0]
    streamed = np.concatenate([ears.block(b, b - a) for a, b in zip(t_edges[:-1], t_edges[1:])], axis=1)
    th, ph = direction_to_angles(p_H[0])
    brir = ears.reverberation.response(0, p_H[0], np.eye(3))
    brir[:, : ears.hrirs.n_taps] += ears.hrirs.hrir(float(th), float(ph), float(np.linalg.norm(p_H[0])))
    x = SourceTimeline(SPEECH, cfg.fs_hz).samples(0, cfg.fs_hz)
    ref = np.stack([signal.fftconvolve(x, brir[e])[: x.size] for e in range(2)])
    err = np.sqrt(np.mean((streamed - ref) ** 2)) / np.sqrt(np.mean(ref**2))
    assert err < 1e-3


def test_an_anechoic_room_renders_the_direct_path_alone():
    cfg = EarConfig(hrtf="qu_kemar_3m")
    p_H = np.array([[0.5, 0.0, 1.5]])
    a = EarRenderer(cfg, (SPEECH,), lambda t: p_H, rng=np.random.default_rng(4)).block(0.6, 0.5)
    b = EarRenderer(cfg, (SPEECH,), lambda t: p_H, rng=np.random.default_rng(4), room=ROOM,
                    head_rotation=lambda t: np.eye(3)).block(0.6, 0.5)
    np.testing.assert_array_equal(a, b)
    c = EarRenderer(EarConfig(hrtf="qu_kemar_3m", rt60_s=0.3), (SPEECH,), lambda t: p_H,
                    rng=np.random.default_rng(4), room=ROOM, head_rotation=lambda t: np.eye(3)).block(0.6, 0.5)
    assert np.sqrt(np.mean(c**2)) > 1.1 * np.sqrt(np.mean(a**2))


def test_the_simulator_hears_its_scene_room():
    scenario = load_scenario(default_scenario_path("single_speaker"))
    level = {}
    for rt in (0.0, 0.5):
        cfg = replace(scenario.sim, ears=replace(scenario.sim.ears, rt60_s=rt))
        sim = Simulator(scenario, seed=0, config=cfg)
        sim.advance(2.0)
        level[rt] = float(np.sqrt(np.mean(sim.ear_block(1.5) ** 2)))
    # a 6 x 3 x 6 m room at RT60 0.5 s carries about as much energy as the direct path at 2 m
    assert level[0.5] > 1.2 * level[0.0], level


def test_bad_rooms_get_clear_errors(qu_hrirs):
    with pytest.raises(ValueError, match="rt60_s"):
        EarConfig(rt60_s=-0.1)
    with pytest.raises(ValueError, match="at most"):
        EarConfig(rt60_s=3.0)
    with pytest.raises(ValueError, match="needs the scene's room"):
        EarRenderer(EarConfig(rt60_s=0.3), (SPEECH,), lambda t: np.zeros((1, 3)) + 1.0, rng=np.random.default_rng(0))
    with pytest.raises(ValueError, match="cannot be reached"):
        rev.RoomReverberation(qu_hrirs, ROOM, rt60_s=0.05, fs_hz=FS, rng=np.random.default_rng(0))
