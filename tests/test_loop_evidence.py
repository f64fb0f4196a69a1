"""Vision's ranging explains audition's evidence away (bvm.loop.evidence), against slow references."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bvm import filter as bof
from bvm.grid import GridSpec
from bvm.loop import FakeClock, LikelihoodFrame, LoopConfig, PerceptionLoop, ReplaySource
from bvm.loop.evidence import (
    FREE,
    RANGED_MIN_RATIO,
    UNKNOWN,
    AuditoryLedger,
    newest_finding,
    ranged_surface,
)
from bvm.map import BVM

SPEC = GridSpec(n_rho=5, d_theta_deg=30.0, d_phi_deg=30.0)


def _random_likelihood(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    return rng.uniform(0.05, 1.0, size=(2, *shape)).astype(np.float32)


def _ranged_reference(lik: np.ndarray, min_ratio: float) -> np.ndarray:
    n_rho, n_t, n_p = lik.shape[1:]
    out = np.full((n_t, n_p), UNKNOWN, dtype=np.intp)
    for j in range(n_t):
        for k in range(n_p):
            ratios = [float(lik[1, i, j, k]) / float(lik[0, i, j, k]) for i in range(n_rho)]
            best = max(range(n_rho), key=lambda i: ratios[i])
            if ratios[best] >= min_ratio:
                out[j, k] = best
            elif ratios[best] < 1.0:
                out[j, k] = FREE
    return out


def test_ranged_surface_matches_a_loop_over_columns() -> None:
    rng = np.random.default_rng(0)
    lik = _random_likelihood(rng, (6, 7, 5))
    lik[1, 3, 2, 1] = 40.0  # a clear surface
    lik[0, :, 4, 4], lik[1, :, 4, 4] = 1.0, 0.3  # a column seen free
    got = ranged_surface(lik, min_ratio=RANGED_MIN_RATIO)
    np.testing.assert_array_equal(got, _ranged_reference(lik, RANGED_MIN_RATIO))
    assert got[2, 1] == 3
    assert (got == UNKNOWN).any() and (got == FREE).any() and (got >= 0).sum() > 1  # all cases occur
    assert (ranged_surface(np.ones((2, 6, 7, 5), np.float32)) == -1).all()  # no detection: no surface


def test_take_back_matches_a_loop() -> None:
    """The cells (a found column, not its surface, A > 0, the newest frame's finding per column)
    and the new log-odds l - r with r = min(A, max(l, 0)), cell by cell."""
    rng = np.random.default_rng(1)
    spec = GridSpec(n_rho=6, d_theta_deg=90.0, d_phi_deg=60.0)
    shape = spec.shape
    A = rng.normal(1.0, 2.0, size=shape).astype(np.float32)
    surfaces = [rng.integers(FREE, shape[0], size=shape[1:]) for _ in range(2)]
    m = BVM(spec)
    for _ in range(3):
        m.step(np.stack([np.ones(shape, np.float32), rng.uniform(0.1, 10.0, shape).astype(np.float32)]))
    k6 = np.arange(6)[:, None, None]
    vis = [np.stack([np.ones(shape, np.float32),
                     np.where(k6 == s[None], 5.0, np.where(s[None] == FREE, 0.5, 1.0)).astype(np.float32)])
           for s in surfaces]
    led = AuditoryLedger(shape)
    led.A[...] = A
    led.empty = False
    cells, p_new = led.take_back(vis, m.state)
    occ = m.occupancy.astype(np.float64)
    want_cells, want_p, want_A = [], [], A.astype(np.float64).copy()
    for i in range(shape[0]):
        for j in range(shape[1]):
            for k in range(shape[2]):
                f = surfaces[1][j, k] if surfaces[1][j, k] != UNKNOWN else surfaces[0][j, k]
                if f == UNKNOWN or f == i or A[i, j, k] <= 0:
                    continue
                l = math.log(occ[i, j, k] / (1.0 - occ[i, j, k]))
                r = min(float(A[i, j, k]), max(l, 0.0))
                if r > 0:
                    want_cells.append(np.ravel_multi_index((i, j, k), shape))
                    want_p.append(1.0 / (1.0 + math.exp(-(l - r))))
                    want_A[i, j, k] -= r
    order = np.argsort(cells)
    np.testing.assert_array_equal(cells[order], want_cells)
    np.testing.assert_allclose(p_new[order], want_p, atol=1e-5)
    np.testing.assert_allclose(led.A, want_A, atol=1e-4)
    np.testing.assert_array_equal(led.K, newest_finding(surfaces))
    assert 0 < len(want_cells) < A.size


def test_shift_grid_follows_the_maps_index_shift() -> None:
    rng = np.random.default_rng(2)
    part = GridSpec(n_rho=3, theta_range_deg=(-60.0, 60.0), d_theta_deg=20.0, phi_range_deg=(-40.0, 40.0),
                    d_phi_deg=20.0)
    for spec in (SPEC, part):
        x = rng.normal(size=spec.shape).astype(np.float32)
        for dt, dp in ((1, 0), (-2, 1), (0, -1), (3, 2)):
            got = bof.shift_grid(x, dt, dp, theta_wraps=spec.theta_wraps, fill=0.0)
            n_t, n_p = spec.shape[1:]
            for j in range(n_t):
                for k in range(n_p):
                    jj, kk = j + dt, k + dp
                    if spec.theta_wraps:
                        jj %= n_t
                    inside = 0 <= jj < n_t and 0 <= kk < n_p
                    want = x[:, jj, kk] if inside else np.zeros(spec.shape[0], np.float32)
                    np.testing.assert_array_equal(got[:, j, k], want)


def _column_likelihood(value: float, spec: GridSpec, j: int, k: int, cells: slice = slice(None)) -> np.ndarray:
    L = np.ones((2, *spec.shape), np.float32)
    L[1, cells, j, k] = value
    return L


def test_vision_takes_back_the_raise_behind_and_in_front_but_not_elsewhere() -> None:
    """Audition raises two columns; vision ranges a surface in one: its other cells lose the raise
    (to even odds, not below), the surface keeps it, the unranged column (a burst) keeps all of it."""
    bvm = BVM(SPEC)
    led = AuditoryLedger(SPEC.shape)
    talker, burst = (3, 2), (7, 2)
    for _ in range(4):  # four blocks of strong auditory evidence in both columns
        aud = _column_likelihood(20.0, SPEC, *talker)
        aud[1, :, burst[0], burst[1]] = 20.0
        bvm.step(*led.explain([aud]))
        assert led.take_back([], bvm.state)[0].size == 0  # nothing ranged yet
    raised = bvm.occupancy.copy()
    assert (raised[:, talker[0], talker[1]] > 0.95).all() and (raised[:, burst[0], burst[1]] > 0.95).all()
    vis = np.ones((2, *SPEC.shape), np.float32)
    vis[1, 2, talker[0], talker[1]] = 8.0  # the ranged surface, cell 2 (occluded cells behind: (1, 1))
    bvm.step(vis)
    before = bvm.occupancy
    cells, p_new = led.take_back([vis], bvm.state)
    assert cells.size == SPEC.n_rho - 1
    vel_before = bvm.velocity.reshape(7, -1)[:, cells]
    bvm.revise_occupancy(cells, p_new)
    np.testing.assert_allclose(bvm.velocity.reshape(7, -1)[:, cells], vel_before, atol=1e-6)
    occ = bvm.occupancy
    col = occ[:, talker[0], talker[1]]
    assert col[2] > 0.95  # the surface that explains the sound
    np.testing.assert_allclose(col[[0, 1, 3, 4]], 0.5, atol=1e-4)  # even odds, not below
    touched = np.zeros(SPEC.shape, bool)
    touched.reshape(-1)[cells] = True
    np.testing.assert_array_equal(occ[~touched], before[~touched])  # nothing else changes
    # the ledger keeps what the saturated state no longer held, and the burst's evidence whole
    assert np.all(led.A[[0, 1, 3, 4], talker[0], talker[1]] > 0)
    np.testing.assert_allclose(led.A[:, burst[0], burst[1]], 4 * math.log(20.0), rtol=1e-5)
    # they stay there: the next prediction does not revive the raise, and the next frame only
    # takes back what the prediction carried in from the surface
    bvm.step(vis)
    assert np.all(bvm.occupancy[[0, 1, 3, 4], talker[0], talker[1]] < 0.52)
    bvm.revise_occupancy(*led.take_back([vis], bvm.state))
    np.testing.assert_allclose(bvm.occupancy[[0, 1, 3, 4], talker[0], talker[1]], 0.5, atol=1e-4)


def test_cells_seen_free_keep_their_evidence() -> None:
    """A cell below even odds (vision saw it empty, audition raised it less) is not touched."""
    spec = GridSpec(n_rho=3, d_theta_deg=90.0, d_phi_deg=90.0)
    m = BVM(spec)
    free = np.ones((2, *spec.shape), np.float32)
    free[1, 0] = 0.05  # cell 0 of every column seen free
    m.step(free)
    aud = np.ones((2, *spec.shape), np.float32)
    aud[1] = 3.0
    led = AuditoryLedger(spec.shape)
    m.step(*led.explain([aud]))
    vis = np.ones((2, *spec.shape), np.float32)
    vis[1, 1] = 10.0
    before = m.occupancy.reshape(-1)
    cells, p_new = led.take_back([vis], m.state)
    rho_index = np.unravel_index(cells, spec.shape)[0]
    assert set(rho_index.tolist()) == {2}  # cell 0 (below even odds) untouched, cell 1 the surface
    l_before = np.log(before[cells] / (1 - before[cells]))
    np.testing.assert_allclose(l_before - np.log(p_new / (1 - p_new)), math.log(3.0), rtol=1e-3)


def test_revise_occupancy_against_a_loop() -> None:
    rng = np.random.default_rng(4)
    m = BVM(SPEC)
    m.step(np.stack([np.ones(SPEC.shape, np.float32), rng.uniform(0.2, 5.0, SPEC.shape).astype(np.float32)]))
    cells = rng.choice(int(np.prod(SPEC.shape)), size=40, replace=False)
    p = rng.uniform(0.05, 0.95, size=40)
    s0 = np.array(m.state, dtype=np.float64).reshape(2, 7, -1)
    want = s0.copy()
    for c, pc in zip(cells, p):
        v = s0[0, :, c] + s0[1, :, c]
        v = v / v.sum()
        want[0, :, c] = (1 - pc) * v
        want[1, :, c] = pc * v
    got = bof.revise_occupancy(m.state, cells, p)
    np.testing.assert_allclose(got.reshape(2, 7, -1), want, atol=1e-6)
    m.revise_occupancy(cells, p)
    np.testing.assert_allclose(m.state, got, atol=0)
    np.testing.assert_allclose(m.occupancy.reshape(-1)[cells], p, atol=1e-6)
    np.testing.assert_allclose(bof.entropy_at(m.state, cells), bof.entropy(m.state, backend="numpy").reshape(-1)[cells],
                               rtol=1e-5)
    for bad, msg in (((cells[:2], p), "shape"), ((np.array([0, 0]), np.full(2, 0.5)), "repeat"),
                     ((np.array([10 ** 7]), np.full(1, 0.5)), "index"), ((cells, p + 1.0), r"\(0, 1\)")):
        with pytest.raises(ValueError, match=msg):
            m.revise_occupancy(*bad)


def test_ledger_validation() -> None:
    with pytest.raises(ValueError, match="n_rho, n_theta, n_phi"):
        AuditoryLedger((3, 4))
    with pytest.raises(ValueError, match="ratio > 1"):
        AuditoryLedger((3, 4, 5), min_ratio=0.5)
    with pytest.raises(ValueError, match="explain_away"):
        LoopConfig(explain_away="always")


def _loop(explain_away: str, vision, audition) -> PerceptionLoop:
    clock = FakeClock()
    cfg = LoopConfig(rate_hz=10.0, egomotion=False, gaze="fixed", explain_away=explain_away)
    return PerceptionLoop(SPEC, config=cfg, map=BVM(SPEC), vision=ReplaySource(vision, clock=clock),
                          audition=ReplaySource(audition, clock=clock), clock=clock)


def test_loop_explains_audition_away_only_when_asked() -> None:
    """In the loop: audition for 1 s, then vision ranges the talker's column. With
    ``explain_away="vision"`` the column's other cells fall back to even odds and the diagnostics
    count them; with ``"off"`` they keep the raise (the paper's independent cells)."""
    j, k = 3, 2
    aud = [(0.05 + 0.1 * n, LikelihoodFrame(t=0.05 + 0.1 * n, likelihood=_column_likelihood(5.0, SPEC, j, k)))
           for n in range(10)]
    vis_lik = np.ones((2, *SPEC.shape), np.float32)
    vis_lik[0, :2, j, k] = 3.0  # free in front
    vis_lik[1, 2, j, k] = 8.0   # the surface
    vis = [(1.05 + 0.1 * n, LikelihoodFrame(t=1.05 + 0.1 * n, likelihood=vis_lik)) for n in range(5)]
    runs = {}
    for mode in ("vision", "off"):
        loop = _loop(mode, vis, aud)
        res = loop.run(16)
        runs[mode] = (loop.map.occupancy[:, j, k].copy(), sum(d.retracted_cells for d in res.diagnostics))
    on, n_on = runs["vision"]
    off, n_off = runs["off"]
    assert n_off == 0 and n_on >= 2
    assert on[2] > 0.9 and off[2] > 0.9
    assert np.all(off[3:] > 0.95)          # behind the surface: the raise stays without explaining away
    assert np.all(on[3:] < 0.51)           # and is taken back with it
    assert np.all(on[:2] <= off[:2] + 1e-6)


def test_later_blocks_are_explained_by_what_vision_found() -> None:
    """After vision ranged a surface in one direction and saw another empty, a new block raises the
    first at its surface only, the second nowhere, an unseen third everywhere; the findings follow
    a rotation of the map."""
    led = AuditoryLedger(SPEC.shape)
    vis = np.ones((2, *SPEC.shape), np.float32)
    vis[1, 2, 3, 2] = 8.0           # surface at distance index 2 in direction (3, 2)
    vis[0, :, 5, 2] = 3.0           # direction (5, 2) seen free to the map's reach
    led.take_back([vis], BVM(SPEC).state)
    assert led.K[3, 2] == 2 and led.K[5, 2] == FREE and led.K[7, 2] == UNKNOWN
    aud = np.ones((2, *SPEC.shape), np.float32)
    for j in (3, 5, 7):
        aud[1, :, j, 2] = 6.0
    (got,) = led.explain([aud])
    ratio = got[1] / got[0]
    np.testing.assert_array_equal(ratio[:, 3, 2], [1, 1, 6, 1, 1])
    np.testing.assert_array_equal(ratio[:, 5, 2], 1.0)
    np.testing.assert_array_equal(ratio[:, 7, 2], 6.0)
    np.testing.assert_allclose(led.A[:, 7, 2], math.log(6.0), rtol=1e-6)
    assert np.all(aud[1, :, 3, 2] == 6.0)  # the caller's array is not modified
    led.shift(1, 0, theta_wraps=SPEC.theta_wraps)  # the content moves by minus the head's rotation
    assert led.K[2, 2] == 2 and led.K[4, 2] == FREE and led.K[3, 2] == UNKNOWN
    np.testing.assert_allclose(led.A[:, 6, 2], math.log(6.0), rtol=1e-6)


def test_the_steps_gain_and_entropy_include_the_revision() -> None:
    """In a step that takes evidence back, the diagnostics' information gain and the entropy the
    policy reads are those of the map after the revision (recomputed over the whole map)."""
    j, k = 3, 2
    aud = [(0.05 + 0.1 * n, LikelihoodFrame(t=0.05 + 0.1 * n, likelihood=_column_likelihood(5.0, SPEC, j, k)))
           for n in range(6)]
    vis_lik = np.ones((2, *SPEC.shape), np.float32)
    vis_lik[1, 2, j, k] = 8.0
    vis = [(0.65, LikelihoodFrame(t=0.65, likelihood=vis_lik))]
    loop = _loop("vision", vis, aud)
    loop.run(7)
    old = np.array(loop.map.state)
    (d,) = loop.run(1).diagnostics
    assert d.retracted_cells == SPEC.n_rho - 1
    gain, _ = bof.information_gain(loop.map.state, old, backend="numpy")
    assert d.information_gain == pytest.approx(gain, rel=1e-4)
    np.testing.assert_allclose(loop._H, bof.entropy(loop.map.state, backend="numpy"), rtol=1e-5, atol=1e-6)


def test_the_columns_a_frame_informs_match_a_loop() -> None:
    from bvm.loop.evidence import frame_findings

    rng = np.random.default_rng(4)
    lik = _random_likelihood(rng, (4, 6, 5))
    lik[:, :, 1:3, :] = 1.0  # unseen columns: every pair equal
    lik[0, 2, 2, 3], lik[1, 2, 2, 3] = 0.5, 0.7  # one informative cell makes its column informed
    found, informed = frame_findings(lik, min_ratio=RANGED_MIN_RATIO)
    expected = np.array([[any(lik[1, i, j, k] != lik[0, i, j, k] for i in range(4)) for k in range(5)]
                         for j in range(6)])
    np.testing.assert_array_equal(informed, expected)
    np.testing.assert_array_equal(found, _ranged_reference(lik, RANGED_MIN_RATIO))
    assert informed[2, 3] and not informed[1, 0] and informed[0].all()


def test_unseen_heard_is_the_most_raised_direction_no_camera_covered() -> None:
    """Audition raises two directions; the more raised is the one to verify until a vision frame
    informs it (even without a clear surface) or the head has turned to it; then the other, once
    its raise reaches the threshold; the seen mask follows the map's rotation."""
    led = AuditoryLedger(SPEC.shape)
    aud = _column_likelihood(20.0, SPEC, 3, 2)
    aud[1, :, 7, 2] = 6.0
    led.explain([aud])
    j, k, a = led.unseen_heard(math.log(9.0))
    assert (j, k) == (3, 2) and a == pytest.approx(math.log(20.0), rel=1e-6)
    vis = np.ones((2, *SPEC.shape), np.float32)
    vis[1, 1, 3, 2] = 1.5  # informs the column, no clear surface (ratio < RANGED_MIN_RATIO)
    led.take_back([vis], BVM(SPEC).state)
    assert led.K[3, 2] == UNKNOWN and led.seen[3, 2]
    assert led.unseen_heard(math.log(9.0)) is None  # (7, 2) holds log 6 only
    assert led.unseen_heard(math.log(5.0))[:2] == (7, 2)
    near = np.zeros(SPEC.shape[1:], dtype=bool)
    near[7, 2] = True
    led.mark_looked_at(near)
    assert led.unseen_heard(math.log(2.0)) is None
    led.shift(1, 0, theta_wraps=SPEC.theta_wraps)
    assert led.seen[2, 2] and led.seen[6, 2] and not led.seen[3, 2]


def test_the_head_verifies_a_direction_it_has_only_heard_once() -> None:
    """Fused loop, camera looking ahead: audition raises a direction behind the head. With
    ``verify_heard="unseen"`` the head turns there once (``source="verify"``) and then explores;
    with ``"off"`` it never looks there."""
    from tests.loop_fakes import InstantHead

    spec = GridSpec(n_rho=4, d_theta_deg=30.0, d_phi_deg=30.0)
    j, k = 9, 3  # theta 105 deg, phi 15 deg
    heard = _column_likelihood(30.0, spec, j, k)
    vis_lik = np.ones((2, *spec.shape), np.float32)
    vis_lik[0, :2, 6, 2] = 3.0  # ahead: free, then a surface
    vis_lik[1, 2, 6, 2] = 8.0
    runs = {}
    for mode in ("unseen", "off"):
        clock = FakeClock()
        aud = [(0.05 + 0.1 * n, LikelihoodFrame(t=0.05 + 0.1 * n, likelihood=heard)) for n in range(3)]
        vis = [(0.05 + 0.1 * n, LikelihoodFrame(t=0.05 + 0.1 * n, likelihood=vis_lik)) for n in range(30)]
        cfg = LoopConfig(rate_hz=10.0, egomotion=False, verify_heard=mode)
        loop = PerceptionLoop(spec, config=cfg, map=BVM(spec), vision=ReplaySource(vis, clock=clock),
                              audition=ReplaySource(aud, clock=clock), head=InstantHead(), clock=clock)
        runs[mode] = loop.run(30).diagnostics
    verify = [d for d in runs["unseen"] if d.gaze_source == "verify"]
    assert len(verify) == 1
    assert verify[0].gaze == pytest.approx((spec.theta_centers[j], spec.phi_centers[k]))
    assert not any(d.gaze_source == "verify" for d in runs["off"])
    assert all(d.gaze_source in ("entropy", "hold") for d in runs["off"])
