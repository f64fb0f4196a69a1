"""Gaze policy and exploration metrics (docs/conventions.md section 7) on hand-made maps with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bvm.exploration import (
    ExplorationConfig,
    ExplorationSpan,
    choose_gaze,
    column_max_sq,
    direction_weights,
    observed_columns,
    reachable_columns,
    rotation_effort,
)
from bvm.grid import GridSpec

# A small grid: 4 distances, 10 deg azimuth over the full circle, 10 deg elevation.
SPEC = GridSpec(n_rho=4, d_theta_deg=10.0, d_phi_deg=10.0)
OPEN = ExplorationConfig(tilt_range_deg=(-90.0, 90.0), tie_rtol=0.0)


def _entropy_gradient_ref(H: np.ndarray) -> np.ndarray:
    """Eq. (13) straight from the paper, float64 loops: H(c) - H(c_alpha-), unit edges.

    The first cell along rho and phi has no backward neighbour (difference 0); theta wraps.
    """
    R, T, P = H.shape
    g = np.zeros((3, R, T, P))
    for i in range(R):
        for j in range(T):
            for k in range(P):
                g[0, i, j, k] = H[i, j, k] - H[i - 1, j, k] if i > 0 else 0.0
                g[1, i, j, k] = H[i, j, k] - H[i, (j - 1) % T, k]
                g[2, i, j, k] = H[i, j, k] - H[i, j, k - 1] if k > 0 else 0.0
    return g


def _deg(x: float) -> float:
    return round(math.degrees(x), 6)


def _cell(theta_deg: float, phi_deg: float) -> tuple[int, int]:
    j = int(np.argmin(np.abs(np.degrees(SPEC.theta_centers) - theta_deg)))
    k = int(np.argmin(np.abs(np.degrees(SPEC.phi_centers) - phi_deg)))
    return j, k


def test_single_uncertain_region_is_chosen() -> None:
    # A certain map (H = 0) with one uncertain blob: the gradient peaks at the blob's border.
    H = np.zeros(SPEC.shape)
    j, k = _cell(-85.0, 25.0)
    H[2, j, k] = 1.0
    grad = _entropy_gradient_ref(H).astype(np.float32)
    g = choose_gaze(grad, SPEC, heading=(0.0, 0.0), config=OPEN)
    # Cells with |grad| = sqrt(3) (the blob itself: it differs from all three backward
    # neighbours) beat the neighbours (|grad| = 1).
    assert g.index == (2, j, k)
    assert (_deg(g.pan), _deg(g.tilt)) == (-85.0, 25.0)
    assert g.magnitude == pytest.approx(math.sqrt(3.0), rel=1e-6)
    assert g.n_candidates == 1


def test_equal_maxima_pick_least_rotation() -> None:
    grad = np.zeros((3, *SPEC.shape), dtype=np.float32)
    for theta, phi in ((-125.0, 5.0), (45.0, -15.0), (155.0, 45.0)):
        j, k = _cell(theta, phi)
        grad[1, 1, j, k] = 0.7
    g = choose_gaze(grad, SPEC, heading=(math.radians(20.0), 0.0), config=OPEN)
    assert (_deg(g.theta), _deg(g.phi)) == (45.0, -15.0)
    assert g.n_candidates == 3
    # From a heading near the back, the wrap-around makes -125 the nearest (pan wraps).
    g = choose_gaze(grad, SPEC, heading=(math.radians(175.0), math.radians(40.0)), config=OPEN)
    assert (_deg(g.theta), _deg(g.phi)) == (155.0, 45.0)
    g = choose_gaze(grad, SPEC, heading=(math.radians(-170.0), 0.0), config=OPEN)
    assert (_deg(g.theta), _deg(g.phi)) == (-125.0, 5.0)


def test_effort_uses_joint_speeds() -> None:
    # Two maxima: 40 deg of pan away, or 30 deg of tilt away; a slow tilt makes the pan target nearer.
    grad = np.zeros((3, *SPEC.shape), dtype=np.float32)
    for theta, phi in ((45.0, 5.0), (5.0, 35.0)):
        j, k = _cell(theta, phi)
        grad[0, 0, j, k] = 1.0
    fast_tilt = ExplorationConfig(tilt_range_deg=(-90.0, 90.0), tie_rtol=0.0)
    slow_tilt = ExplorationConfig(tilt_range_deg=(-90.0, 90.0), tie_rtol=0.0, tilt_speed_deg_s=30.0)
    head = (math.radians(5.0), math.radians(5.0))
    assert _deg(choose_gaze(grad, SPEC, heading=head, config=fast_tilt).tilt) == 35.0
    assert _deg(choose_gaze(grad, SPEC, heading=head, config=slow_tilt).pan) == 45.0
    eff = rotation_effort((0.0, 0.0), [math.radians(60.0)], [math.radians(-30.0)], config=slow_tilt)
    assert eff[0] == pytest.approx(max(60.0 / 120.0, 30.0 / 30.0))


def test_tolerance_prefers_near_high_entropy_region() -> None:
    # The far maximum is only 1 % larger: within tie_rtol the nearer region wins; with 0 it does not.
    grad = np.zeros((3, *SPEC.shape), dtype=np.float32)
    jf, kf = _cell(-155.0, 5.0)
    jn, kn = _cell(15.0, 5.0)
    grad[1, 3, jf, kf] = 1.01
    grad[1, 3, jn, kn] = 1.0
    head = (0.0, 0.0)
    assert choose_gaze(grad, SPEC, heading=head, config=OPEN).index[1] == jf
    near = ExplorationConfig(tilt_range_deg=(-90.0, 90.0), tie_rtol=0.02)
    assert choose_gaze(grad, SPEC, heading=head, config=near).index[1] == jn


def test_equal_effort_prefers_nearer_distance() -> None:
    grad = np.zeros((3, *SPEC.shape), dtype=np.float32)
    j1, k1 = _cell(35.0, 5.0)
    j2, k2 = _cell(-35.0, 5.0)
    grad[2, 3, j1, k1] = 0.5  # far cell, right
    grad[2, 1, j2, k2] = 0.5  # near cell, left: same rotation effort from straight ahead
    g = choose_gaze(grad, SPEC, heading=(0.0, math.radians(5.0)), config=OPEN)
    assert g.index == (1, j2, k2)


def test_pan_tilt_limits_are_honoured() -> None:
    grad = np.zeros((3, *SPEC.shape), dtype=np.float32)
    jb, kb = _cell(175.0, 5.0)     # behind: the largest, unreachable for a +-90 deg pan
    ju, ku = _cell(25.0, 85.0)     # straight up: second, unreachable for a +-45 deg tilt
    jr, kr = _cell(-65.0, -25.0)   # reachable, smallest
    grad[1, 0, jb, kb] = 3.0
    grad[1, 0, ju, ku] = 2.0
    grad[1, 0, jr, kr] = 1.0
    excl = ExplorationConfig(pan_range_deg=(-90.0, 90.0), tilt_range_deg=(-45.0, 45.0), tie_rtol=0.0)
    g = choose_gaze(grad, SPEC, heading=(0.0, 0.0), config=excl)
    assert (g.index[1], g.index[2]) == (jr, kr)
    assert (_deg(g.pan), _deg(g.tilt)) == (-65.0, -25.0)
    clip = ExplorationConfig(
        pan_range_deg=(-90.0, 90.0), tilt_range_deg=(-45.0, 45.0), tie_rtol=0.0, limits="clip"
    )
    g = choose_gaze(grad, SPEC, heading=(0.0, 0.0), config=clip)
    assert (g.index[1], g.index[2]) == (jb, kb)  # the best direction overall ...
    assert (_deg(g.pan), _deg(g.tilt)) == (90.0, 5.0)  # ... commanded at the joint limit
    mask = reachable_columns(SPEC, excl)
    th = np.degrees(SPEC.theta_centers)[:, None]
    ph = np.degrees(SPEC.phi_centers)[None, :]
    np.testing.assert_array_equal(mask, (np.abs(th) <= 90.0) & (np.abs(ph) <= 45.0))


def test_uniform_map_keeps_the_heading() -> None:
    grad = np.zeros((3, *SPEC.shape), dtype=np.float32)
    g = choose_gaze(grad, SPEC, heading=(math.radians(44.0), math.radians(-16.0)), config=OPEN)
    assert (_deg(g.theta), _deg(g.phi)) == (45.0, -15.0)
    assert g.n_candidates == SPEC.n_theta * SPEC.n_phi


def test_random_map_matches_brute_force() -> None:
    """The policy against an obvious float64 enumeration of every cell."""
    rng = np.random.default_rng(7)
    cfg = ExplorationConfig(pan_range_deg=(-120.0, 150.0), tilt_range_deg=(-30.0, 60.0), tie_rtol=0.05)
    for trial in range(5):
        grad = rng.normal(size=(3, *SPEC.shape)).astype(np.float32)
        head = (float(rng.uniform(-2, 2)), float(rng.uniform(-0.5, 0.5)))
        g = choose_gaze(grad, SPEC, heading=head, config=cfg)
        mag = np.sqrt((grad.astype(np.float64) ** 2).sum(axis=0))
        best = None
        th, ph = SPEC.theta_centers, SPEC.phi_centers
        lo_p, hi_p = np.radians(cfg.pan_range_deg)
        lo_t, hi_t = np.radians(cfg.tilt_range_deg)
        reach = [(j, k) for j in range(SPEC.n_theta) for k in range(SPEC.n_phi)
                 if lo_p <= th[j] <= hi_p and lo_t <= ph[k] <= hi_t]
        m_star = max(mag[i, j, k] for j, k in reach for i in range(SPEC.n_rho))
        for j, k in reach:
            near = [i for i in range(SPEC.n_rho) if mag[i, j, k] >= (1 - cfg.tie_rtol) * m_star * (1 - 1e-6)]
            if not near:
                continue
            effort = max(abs(th[j] - head[0]) / math.radians(120.0), abs(ph[k] - head[1]) / math.radians(120.0))
            key = (effort, near[0], j, k)
            if best is None or key < best:
                best = key
        assert g.index == (best[1], best[2], best[3]), trial
        assert g.effort_s == pytest.approx(best[0])


def test_column_max_matches_numpy() -> None:
    rng = np.random.default_rng(3)
    grad = rng.normal(size=(3, *SPEC.shape)).astype(np.float32)
    ref = (grad.astype(np.float64) ** 2).sum(axis=0).max(axis=0)
    np.testing.assert_allclose(column_max_sq(grad, SPEC), ref, rtol=1e-5)


def test_policy_rejects_bad_input() -> None:
    grad = np.zeros((3, *SPEC.shape), dtype=np.float32)
    with pytest.raises(ValueError, match="shape"):
        choose_gaze(grad[:, :-1], SPEC, heading=(0.0, 0.0))
    with pytest.raises(ValueError, match="heading"):
        choose_gaze(grad, SPEC, heading=(0.0, float("nan")))
    bad = grad.copy()
    bad[0, 0, 0, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        choose_gaze(bad, SPEC, heading=(0.0, 0.0), config=OPEN)
    narrow = GridSpec(n_rho=2, theta_range_deg=(100.0, 180.0), d_theta_deg=10.0, d_phi_deg=10.0)
    with pytest.raises(ValueError, match="limits"):
        choose_gaze(np.zeros((3, *narrow.shape), np.float32), narrow, heading=(0.0, 0.0),
                    config=ExplorationConfig(pan_range_deg=(-90.0, 90.0)))
    with pytest.raises(ValueError, match="limits must be one of"):
        ExplorationConfig(limits="wrap")
    with pytest.raises(ValueError, match="tie_rtol"):
        ExplorationConfig(tie_rtol=1.5)
    with pytest.raises(ValueError, match="pan_range_deg"):
        ExplorationConfig(pan_range_deg=(-200.0, 0.0))


def test_config_round_trip() -> None:
    cfg = ExplorationConfig(pan_range_deg=(-100.0, 100.0), limits="clip", span_weighting="columns")
    assert ExplorationConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ValueError, match="unknown"):
        ExplorationConfig.from_dict({"pan_limit": 3})


# --------------------------------------------------------------------------- span
def test_observed_columns_and_span() -> None:
    L = np.ones((2, *SPEC.shape), dtype=np.float32)
    j, k = _cell(5.0, 5.0)
    L[0, 0, j, k] = 0.3                  # one informative cell: its column is observed
    L[:, 2, j + 1, k] = 0.25             # equal pair (scaled "no detection"): not observed
    obs = observed_columns(L, SPEC)
    assert np.argwhere(obs).tolist() == [[j, k]]
    span = ExplorationSpan(SPEC, config=ExplorationConfig(span_weighting="columns"))
    assert span.observe(L) == pytest.approx(1.0 / (SPEC.n_theta * SPEC.n_phi))
    # Observing the same column again (another sensor) does not count twice.
    assert span.observe(L, L) == pytest.approx(1.0 / (SPEC.n_theta * SPEC.n_phi))
    span.reset()
    assert span.value == 0.0


def test_span_solid_angle_weights() -> None:
    w = direction_weights(SPEC, weighting="solid_angle")
    assert w.sum() == pytest.approx(1.0)
    # The full upper hemisphere is half of the sphere.
    span = ExplorationSpan(SPEC)
    L = np.ones((2, *SPEC.shape), dtype=np.float32)
    L[1, 0, :, SPEC.phi_centers > 0] = 2.0
    assert span.observe(L) == pytest.approx(0.5)
    # A band of elevations 0..10 deg weighs sin(10 deg) / 2 of the sphere.
    span = ExplorationSpan(SPEC)
    L = np.ones((2, *SPEC.shape), dtype=np.float32)
    k = int(np.argmin(np.abs(SPEC.phi_centers - math.radians(5.0))))
    L[1, 3, :, k] = 0.5
    assert span.observe(L) == pytest.approx(math.sin(math.radians(10.0)) / 2.0)
    with pytest.raises(ValueError, match="weighting"):
        direction_weights(SPEC, weighting="area")


# --------------------------------------------------------------------------- information gain
def _random_state(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    s = rng.uniform(0.01, 1.0, size=(2, 7, *shape))
    return (s / s.sum(axis=(0, 1), keepdims=True)).astype(np.float32)


def test_information_gain_against_float64_reference() -> None:
    from bvm.exploration import information_gain

    spec = GridSpec(n_rho=3, d_theta_deg=30.0, d_phi_deg=30.0)
    rng = np.random.default_rng(11)
    old = _random_state(rng, spec.shape)
    new = old.copy()
    changed = np.zeros(spec.shape, dtype=bool)
    changed[1, 2:5, 1] = True
    changed[0, 7, 4] = True
    fresh = _random_state(rng, spec.shape)
    new[:, :, changed] = fresh[:, :, changed]
    p, q = new.astype(np.float64), old.astype(np.float64)
    kl = (p * np.log(p / q)).sum(axis=(0, 1))  # KL(new || old) per cell, nats
    assert information_gain(new, old) == pytest.approx(kl[changed].mean(), rel=1e-4)
    assert information_gain(new, old, cells="all") == pytest.approx(kl.mean(), rel=1e-4)
    assert information_gain(old, old) == 0.0
    with pytest.raises(ValueError, match="cells"):
        information_gain(new, old, cells="some")
    with pytest.raises(ValueError, match="shape"):
        information_gain(new[:, :, :1], old)


def test_fixation_exclusion_moves_the_gaze_out_of_the_current_view():
    # Two equal maxima: one straight ahead (in view), one at 60 deg. Rule 5 (leave the current
    # fixation) picks the one outside the 20 deg cone; without it the nearer one wins.
    from bvm.exploration import ExplorationConfig, angle_from_heading, choose_gaze

    spec = GridSpec(n_rho=2, d_theta_deg=10.0, d_phi_deg=10.0)
    grad = np.zeros((3, *spec.shape), dtype=np.float32)
    j0 = int(np.argmin(np.abs(spec.theta_centers - np.radians(5.0))))
    j1 = int(np.argmin(np.abs(spec.theta_centers - np.radians(65.0))))
    k = int(np.argmin(np.abs(spec.phi_centers - np.radians(5.0))))
    grad[1, 0, j0, k] = 1.0
    grad[1, 0, j1, k] = 1.0
    near = choose_gaze(grad, spec, heading=(0.0, 0.0))
    assert near.index[1] == j0
    far = choose_gaze(grad, spec, heading=(0.0, 0.0), config=ExplorationConfig(fixation_exclusion_deg=20.0))
    assert far.index[1] == j1
    # With nothing outside the cone, the rule falls back to the plain policy.
    grad[1, 0, j1, k] = 0.0
    assert choose_gaze(grad, spec, heading=(0.0, 0.0),
                       config=ExplorationConfig(fixation_exclusion_deg=20.0)).index[1] == j0
    ang = angle_from_heading(spec, (0.0, 0.0))
    assert ang.shape == (spec.n_theta, spec.n_phi)
    assert np.degrees(ang[j1, k]) > 50.0 and np.degrees(ang[j0, k]) < 10.0
    with pytest.raises(ValueError, match="fixation_exclusion_deg"):
        ExplorationConfig(fixation_exclusion_deg=-1.0)


def test_fixation_exclusion_also_leaves_recent_fixations():
    from bvm.exploration import ExplorationConfig, choose_gaze

    spec = GridSpec(n_rho=2, d_theta_deg=10.0, d_phi_deg=10.0)
    grad = np.zeros((3, *spec.shape), dtype=np.float32)
    k = int(np.argmin(np.abs(spec.phi_centers - np.radians(5.0))))
    cols = [int(np.argmin(np.abs(spec.theta_centers - np.radians(a)))) for a in (45.0, 95.0)]
    for j in cols:
        grad[1, 0, j, k] = 1.0
    cfg = ExplorationConfig(fixation_exclusion_deg=20.0)
    assert choose_gaze(grad, spec, heading=(0.0, 0.0), config=cfg).index[1] == cols[0]
    # Having just looked at 45 deg, inhibition of return sends the gaze to 95 deg.
    visited = [(np.radians(45.0), np.radians(5.0))]
    assert choose_gaze(grad, spec, heading=(0.0, 0.0), config=cfg, visited=visited).index[1] == cols[1]
