"""Tests of the filter core (bvm.filter) against the slow loop reference and known answers."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from reference_bof import (
    entropy_ref,
    gradient_ref,
    kl_ref,
    predict_ref,
    random_likelihood,
    random_state,
    update_ref,
)

from bvm import filter as bof
from bvm.filter import FilterConfig
from bvm.grid import GridSpec

ATOL = 1e-6
BACKENDS = ("numba", "numpy")

# Small grids: full azimuth circle (wraps) and a partial azimuth range (outside antecedents).
FULL = GridSpec(n_rho=3, rho_min=1.0, rho_max=2.0, theta_range_deg=(-180.0, 180.0), d_theta_deg=45.0,
                phi_range_deg=(-10.0, 10.0), d_phi_deg=4.0)
PARTIAL = GridSpec(n_rho=2, rho_min=1.0, rho_max=2.0, theta_range_deg=(-30.0, 30.0), d_theta_deg=10.0,
                   phi_range_deg=(0.0, 8.0), d_phi_deg=2.0)
FLAT = GridSpec(n_rho=1, theta_range_deg=(-180.0, 180.0), d_theta_deg=60.0,
                phi_range_deg=(0.0, 2.0), d_phi_deg=2.0)  # one distance layer, one elevation cell
GRIDS = {"full": FULL, "partial": PARTIAL, "flat": FLAT}
CONFIGS = {
    # eq. (5) as printed (uniform velocity prior) and the joint option, each with a still prior
    "marginal": dataclasses.replace(FilterConfig.paper_literal(), eps=0.03, eps_v=0.05, outside_prior=0.2),
    "marginal_still": FilterConfig(eps=0.03, eps_v=0.05, outside_prior=0.2, prediction="marginal", p_still=0.8),
    "joint": FilterConfig(eps=0.03, eps_v=0.05, outside_prior=0.7, prediction="joint", p_still=1.0 / 7.0),
    "joint_still": FilterConfig(eps=0.03, eps_v=0.05, outside_prior=0.7, prediction="joint", p_still=0.9),
    "decay": FilterConfig(eps=0.01, eps_v=0.2, outside_prior=0.4, decay=0.05, prior_occupancy=0.3, p_still=0.6),
    "default": FilterConfig(),
}


def _ref_kwargs(cfg: FilterConfig) -> dict:
    return dict(eps=cfg.eps, eps_v=cfg.eps_v, outside_prior=cfg.outside_prior, decay=cfg.decay,
                prior_occupancy=cfg.prior_occupancy, prediction=cfg.prediction, p_still=cfg.p_still)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("cfg_name", CONFIGS)
@pytest.mark.parametrize("grid", GRIDS)
def test_predict_matches_loop_reference(grid, cfg_name, backend):
    spec, cfg = GRIDS[grid], CONFIGS[cfg_name]
    rng = np.random.default_rng(1)
    s = random_state(rng, spec.shape)
    got = bof.predict(s, spec, cfg, backend=backend)
    want = predict_ref(s, spec.shape, spec.theta_wraps, **_ref_kwargs(cfg))
    assert got.dtype == np.float32
    np.testing.assert_allclose(got, want, atol=ATOL, rtol=0)


@pytest.mark.parametrize("backend", BACKENDS)
def test_update_matches_loop_reference_with_several_likelihoods(backend):
    rng = np.random.default_rng(2)
    s = random_state(rng, FULL.shape)
    liks = [random_likelihood(rng, FULL.shape) for _ in range(3)]
    liks[1][0, 0, 0, 0] = 0.0  # exact zero: the floor keeps the cell off 0/1
    for n in (1, 3):
        got = bof.update(s, *liks[:n], backend=backend)
        np.testing.assert_allclose(got, update_ref(s, liks[:n]), atol=ATOL, rtol=0)
    assert got.min() > 0


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("cfg_name", CONFIGS)
@pytest.mark.parametrize("grid", ["full", "partial"])
def test_fused_step_sequence_matches_loop_reference(grid, cfg_name, backend):
    spec, cfg = GRIDS[grid], CONFIGS[cfg_name]
    rng = np.random.default_rng(3)
    s = random_state(rng, spec.shape)
    ref = s.astype(np.float64)
    for _ in range(4):
        lik = random_likelihood(rng, spec.shape)
        s = bof.step(s, spec, lik, config=cfg, backend=backend)
        ref = update_ref(predict_ref(ref, spec.shape, spec.theta_wraps, **_ref_kwargs(cfg)), [lik])
        np.testing.assert_allclose(s, ref, atol=ATOL, rtol=0)


def test_separate_predict_update_sequence_matches_reference_in_place():
    spec, cfg = FULL, CONFIGS["marginal"]
    rng = np.random.default_rng(4)
    s = random_state(rng, spec.shape)
    ref = s.astype(np.float64)
    buf = np.empty_like(s)
    for _ in range(4):
        lik = random_likelihood(rng, spec.shape)
        bof.predict(s, spec, cfg, out=buf)
        bof.update(buf, lik, config=cfg, out=buf)  # in place
        s, buf = buf, s
        ref = update_ref(predict_ref(ref, spec.shape, True, **_ref_kwargs(cfg)), [lik])
    np.testing.assert_allclose(s, ref, atol=ATOL, rtol=0)


# ------------------------------------------------------------------- known answers
def _certain_state(shape, occupied, velocity_index):
    """State with P(V = velocity_index) = 1 everywhere and P(O=1) = ``occupied`` per cell."""
    s = np.zeros((2, 7, *shape), dtype=np.float32)
    s[1, velocity_index] = occupied
    s[0, velocity_index] = 1.0 - occupied
    return s


@pytest.mark.parametrize("backend", BACKENDS)
def test_eps_zero_plus_theta_moves_one_cell_and_wraps(backend):
    # Every cell moves +theta with certainty. Boundary cells in rho/phi receive outside
    # antecedents, whose influence spreads one layer per step, so the exact answer is checked
    # on the middle ring (rho 4, phi 4), four layers from every boundary, for three steps.
    spec = GridSpec(n_rho=9, theta_range_deg=(-180.0, 180.0), d_theta_deg=30.0,
                    phi_range_deg=(-9.0, 9.0), d_phi_deg=2.0)
    cfg = FilterConfig(eps=0.0, eps_v=0.0)
    occ = np.zeros(spec.shape, dtype=np.float32)
    occ[4, 10, 4] = 1.0  # column 10 of 12
    s = _certain_state(spec.shape, occ, 3)
    ring = (4, slice(None), 4)
    for step in range(1, 4):
        s = bof.predict(s, spec, cfg, backend=backend)
        expected = np.roll(occ, step, axis=1)  # column 11, then wraps to 0, then 1
        np.testing.assert_array_equal(bof.occupancy(s)[ring], expected[ring])
        np.testing.assert_array_equal(bof.velocity(s)[3][ring], 1.0)
    assert bof.occupancy(s)[4, 1, 4] == 1.0 and bof.occupancy(s)[4, 10, 4] == 0.0


@pytest.mark.parametrize("backend", BACKENDS)
def test_eps_zero_still_cell_stays(backend):
    spec = GridSpec(n_rho=9, theta_range_deg=(-180.0, 180.0), d_theta_deg=30.0,
                    phi_range_deg=(-9.0, 9.0), d_phi_deg=2.0)
    cfg = FilterConfig(eps=0.0, eps_v=0.0)
    occ = np.zeros(spec.shape, dtype=np.float32)
    occ[4, 7, 4] = 1.0
    s = _certain_state(spec.shape, occ, 0)  # every cell is still
    ring = (4, slice(None), 4)  # four layers from the outside antecedents (see above)
    for _ in range(3):
        s = bof.predict(s, spec, cfg, backend=backend)
        np.testing.assert_array_equal(bof.occupancy(s)[ring], occ[ring])
        np.testing.assert_array_equal(bof.velocity(s)[0][ring], 1.0)


@pytest.mark.parametrize("target", [1, 0])
def test_repeated_informative_likelihood_approaches_but_never_reaches(target):
    spec = FULL
    cfg = FilterConfig()
    s = bof.uniform_state(spec, cfg)
    lik = np.ones((2, *spec.shape), dtype=np.float32)
    lik[1 - target] = 0.2  # P(Z | O = target) = 1, P(Z | other) = 0.2
    history = []
    for _ in range(300):
        s = bof.step(s, spec, lik, config=cfg)
        history.append(float(bof.occupancy(s)[1, 3, 2]))
    h = np.array(history) if target == 1 else 1.0 - np.array(history)
    assert np.all(np.diff(h) >= -1e-6)  # monotone toward the target (up to float32 rounding)
    assert h[-1] > 0.99
    assert np.all(h < 1.0) and s.min() > 0 and s.max() < 1


def test_decay_relaxes_toward_prior():
    spec = FULL
    occ = np.full(spec.shape, 0.95, dtype=np.float32)
    s = _certain_state(spec.shape, occ, 0) * 0.999 + 0.001 / 14
    full = bof.predict(s, spec, FilterConfig(decay=1.0, prior_occupancy=0.3))
    np.testing.assert_allclose(full, bof.uniform_state(spec, FilterConfig(prior_occupancy=0.3)), atol=1e-7)
    # eps = 0 and an outside prior equal to the prior: the decay alone sets the fixed point.
    cfg = FilterConfig(eps=0.0, decay=0.1, prior_occupancy=0.3, outside_prior=0.3)
    no_decay = bof.predict(s, spec, dataclasses.replace(cfg, decay=0.0))
    got = bof.predict(s, spec, cfg)
    np.testing.assert_allclose(got, 0.9 * no_decay + 0.1 * bof.uniform_state(spec, cfg), atol=1e-7)
    for _ in range(200):
        s = bof.predict(s, spec, cfg)
    np.testing.assert_allclose(bof.occupancy(s), 0.3, atol=1e-4)


def test_many_random_steps_stay_normalised_and_inside_open_interval():
    spec = PARTIAL
    rng = np.random.default_rng(5)
    s = bof.uniform_state(spec)
    buf = np.empty_like(s)
    pool = [random_likelihood(rng, spec.shape) for _ in range(8)]
    for lik in pool[:4]:
        lik[0, rng.random(spec.shape) < 0.1] = 0.0
    for i in range(3000):
        bof.step(s, spec, pool[i % 8], out=buf)
        s, buf = buf, s
    assert np.all(np.isfinite(s))
    np.testing.assert_allclose(s.sum(axis=(0, 1), dtype=np.float64), 1.0, atol=1e-5)
    assert s.min() > 0.0 and s.max() < 1.0


# ------------------------------------------------------------ entropy, KL, gradient
@pytest.mark.parametrize("backend", BACKENDS)
def test_entropy_matches_direct_formula(backend):
    rng = np.random.default_rng(6)
    s = random_state(rng, FULL.shape)
    s[:, :, 0, 0, 0] = 1e-9  # very small probabilities (fast log accuracy)
    s[1, 0, 0, 0, 0] = 1 - 13e-9
    np.testing.assert_allclose(bof.entropy(s, backend=backend), entropy_ref(s), atol=2e-6, rtol=0)
    uniform = np.full_like(s, 1 / 14)
    np.testing.assert_allclose(bof.entropy(uniform, backend=backend), np.log(14.0), atol=2e-6)


@pytest.mark.parametrize("backend", BACKENDS)
def test_kl_and_information_gain_match_direct_formula(backend):
    rng = np.random.default_rng(7)
    old = random_state(rng, FULL.shape)
    new = random_state(rng, FULL.shape)
    new[:, :, 1] = old[:, :, 1]  # one distance layer unchanged
    np.testing.assert_allclose(bof.kl_divergence(new, old, backend=backend), kl_ref(new, old), atol=2e-6)
    gain, count = bof.information_gain(new, old, backend=backend)
    changed = np.ones(FULL.shape, bool)
    changed[1] = False
    assert count == changed.sum()
    assert gain == pytest.approx(kl_ref(new, old)[changed].mean(), abs=2e-6)
    assert bof.information_gain(old, old, backend=backend) == (0.0, 0)


# More cells than one block of the entropy/divergence kernels (2048), and not a multiple of it.
MULTI_BLOCK = GridSpec(n_rho=3, rho_min=1.0, rho_max=2.0, theta_range_deg=(-180.0, 180.0), d_theta_deg=4.5,
                       phi_range_deg=(-10.0, 10.0), d_phi_deg=2.0)


@pytest.mark.parametrize("backend", BACKENDS)
def test_entropy_and_information_gain_in_one_pass_match_direct_formulas(backend):
    rng = np.random.default_rng(17)
    shape = MULTI_BLOCK.shape
    assert 2048 < MULTI_BLOCK.n_cells and MULTI_BLOCK.n_cells % 2048
    old = random_state(rng, shape)
    new = old.copy()
    # Small, medium and large changes, one cell at the very end (partial last block) and a
    # change just below / above the tolerance.
    new[:, :, 0] = random_state(rng, shape)[:, :, 0]
    new[:, :, 2, 5:9] = random_state(rng, (4, shape[2]))
    new[:, :, 2, -1, -1] = random_state(rng, (1,))[:, :, 0]
    new[0, 0, 1, 3, 3] += 5e-7
    new[1, 0, 1, 3, 3] -= 5e-7
    new[0, 1, 1, 4, 4] += 2e-5
    new[1, 1, 1, 4, 4] -= 2e-5
    p, q = new.astype(np.float64), old.astype(np.float64)
    changed = np.abs(p - q).max(axis=(0, 1)) > bof.STATE_CHANGE_TOL
    assert not changed[1, 3, 3] and changed[1, 4, 4] and changed[2, -1, -1]
    H, gain, count = bof.entropy_and_information_gain(new, old, backend=backend)
    np.testing.assert_allclose(H, entropy_ref(new), atol=2e-6, rtol=0)
    assert count == int(changed.sum())
    assert gain == pytest.approx(kl_ref(new, old)[changed].mean(), rel=1e-5)
    # The same as the two separate functions, and writes into ``out``.
    out = np.empty(shape, np.float32)
    H2, gain2, count2 = bof.entropy_and_information_gain(new, old, out=out, backend=backend)
    assert H2 is out
    np.testing.assert_allclose(out, bof.entropy(new, backend=backend), atol=1e-6, rtol=0)  # FMA: ulps
    assert (gain2, count2) == pytest.approx(bof.information_gain(new, old, backend=backend), rel=1e-6)
    np.testing.assert_allclose(bof.kl_divergence(new, old, backend=backend), kl_ref(new, old), atol=2e-6)
    assert bof.entropy_and_information_gain(old, old, backend=backend)[1:] == (0.0, 0)
    with pytest.raises(ValueError, match="one shape"):
        bof.entropy_and_information_gain(new, old[:, :, :1], backend=backend)
    with pytest.raises(ValueError, match="C-contiguous float32"):
        bof.entropy_and_information_gain(new, old, out=np.empty(shape), backend=backend)


def test_small_kl_stays_within_float32_rounding():
    """KL ~ 1e-8 nats per cell: the error stays at float32 rounding (< 1e-7 nats)."""
    rng = np.random.default_rng(18)
    old = random_state(rng, MULTI_BLOCK.shape)
    new = old.copy()
    new[0, 0] += 3e-5
    new[1, 0] -= 3e-5
    ref = kl_ref(new, old)
    assert 1e-10 < np.median(ref) < 1e-7
    assert np.abs(bof.kl_divergence(new, old) - ref).max() < 1e-7
    gain, count = bof.information_gain(new, old)
    assert count == MULTI_BLOCK.n_cells and gain == pytest.approx(ref.mean(), abs=3e-8)


@pytest.mark.parametrize("n", [2, 3])
def test_combined_likelihoods_match_float64_product(n):
    rng = np.random.default_rng(19)
    liks = [random_likelihood(rng, MULTI_BLOCK.shape) for _ in range(n)]
    liks[0][:, 0, 0, :] = np.array([1.0, 1e-30], np.float32)[:, None]  # the product would underflow float32
    liks[1][:, 0, 0, :] = np.array([1.0, 1e-30], np.float32)[:, None]
    ref = np.ones((2, *MULTI_BLOCK.shape))
    for L in liks:
        ref *= L.astype(np.float64)
    ref /= ref.max(axis=0)
    for backend in BACKENDS:
        got = bof.combine_likelihoods(bof.validate_likelihoods(tuple(liks), MULTI_BLOCK.shape), backend=backend)
        assert got.dtype == np.float32 and got.shape == ref.shape
        np.testing.assert_allclose(got, ref.astype(np.float32), rtol=1e-6, atol=0)
        # 1e-60 rounds to an exact "certainly empty" (1, 0), not to the meaningless (0, 0).
        assert (got[0, 0, 0] == 1.0).all() and (got[1, 0, 0] == 0.0).all()


@pytest.mark.parametrize("backend", BACKENDS)
def test_contradicting_likelihoods_raise(backend):
    a = np.ones((2, *FULL.shape), np.float32)
    b = np.ones((2, *FULL.shape), np.float32)
    a[1, 0, 0, 0] = 0.0  # certainly empty ...
    b[0, 0, 0, 0] = 0.0  # ... and certainly occupied
    with pytest.raises(ValueError, match="1 cells have contradicting likelihoods"):
        bof.combine_likelihoods([a, b], backend=backend)
    with pytest.raises(ValueError, match="contradicting"):
        bof.step(bof.uniform_state(FULL), FULL, a, b, backend=backend)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("spec", [FULL, PARTIAL, FLAT, MULTI_BLOCK])
def test_entropy_gradient_backward_differences(spec, backend):
    rng = np.random.default_rng(8)
    H = rng.random(spec.shape).astype(np.float32)
    ref = gradient_ref(H.astype(np.float64), spec.theta_wraps)
    np.testing.assert_allclose(bof.entropy_gradient(H, spec, backend=backend), ref, atol=1e-6)
    out = np.full((3, *spec.shape), np.nan, np.float32)  # every element must be written
    assert bof.entropy_gradient(H, spec, out=out, backend=backend) is out
    np.testing.assert_allclose(out, ref, atol=1e-6)
    with pytest.raises(ValueError, match="spec.shape"):
        bof.entropy_gradient(H[None], spec, backend=backend)


def test_occupancy_and_velocity_are_marginals():
    rng = np.random.default_rng(9)
    s = random_state(rng, FULL.shape)
    np.testing.assert_allclose(bof.occupancy(s), s.astype(np.float64)[1].sum(axis=0), atol=1e-7)
    np.testing.assert_allclose(bof.velocity(s), s.astype(np.float64).sum(axis=0), atol=1e-7)


# ------------------------------------------------------------------ validation
@pytest.mark.parametrize(
    "mutate, message",
    [
        (lambda L: L[:, :1], "shape"),
        (lambda L: L.astype(np.int32), "float"),
        (lambda L: np.where(np.arange(L.size).reshape(L.shape) == 5, np.nan, L), "NaN"),
        (lambda L: np.where(np.arange(L.size).reshape(L.shape) == 5, np.inf, L), "NaN or infinite"),
        (lambda L: np.where(np.arange(L.size).reshape(L.shape) == 5, -0.1, L), "negative"),
        (lambda L: np.concatenate([np.zeros_like(L[:, :1]), L[:, 1:]], axis=1), r"\(1, 1\)"),
    ],
)
def test_bad_likelihoods_raise(mutate, message):
    s = bof.uniform_state(FULL)
    lik = np.ones((2, *FULL.shape), dtype=np.float32)
    with pytest.raises(ValueError, match=message):
        bof.update(s, mutate(lik))
    with pytest.raises(ValueError, match=message):
        bof.step(s, FULL, lik, mutate(lik))


def test_bad_states_and_options_raise():
    s = bof.uniform_state(FULL)
    with pytest.raises(ValueError, match="sum to 1"):
        bof.predict(s * 2, FULL)
    with pytest.raises(ValueError, match="shape"):
        bof.predict(s[:, :, :1], FULL)
    with pytest.raises(ValueError, match="in place"):
        bof.predict(s, FULL, out=s)
    with pytest.raises(ValueError, match="backend"):
        bof.entropy(s, backend="torch")
    with pytest.raises(ValueError, match="at least one"):
        bof.update(s)


@pytest.mark.parametrize(
    "kwargs", [dict(eps=0.5), dict(eps=-0.1), dict(eps_v=1.5), dict(outside_prior=2.0), dict(decay=-1.0),
               dict(prior_occupancy=0.0), dict(prediction="exact"), dict(likelihood_ratio_floor=0.0),
               dict(eps=float("nan"))],
)
def test_filter_config_validation(kwargs):
    with pytest.raises(ValueError, match="FilterConfig"):
        FilterConfig(**kwargs)


def test_filter_config_round_trip():
    cfg = FilterConfig(eps=0.02, decay=0.1, prediction="joint")
    assert FilterConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ValueError, match="unknown"):
        FilterConfig.from_dict({"eps": 0.1, "gamma": 1})


def test_log_parts_is_the_natural_log_in_two_parts():
    """The kernels' logarithm against float64 np.log, over the float32 range the state takes."""
    from numba import njit

    from bvm._kernels import log_parts

    @njit
    def both(x, e, f):
        for n in range(x.size):
            e[n], f[n] = log_parts(x[n])

    rng = np.random.default_rng(21)
    x = np.concatenate([10.0 ** rng.uniform(-37.0, 0.0, 20000), rng.uniform(0.5, 1.5, 20000),
                        [1.0, 0.5, 2.0, np.float32(np.sqrt(0.5)), 1e-30]]).astype(np.float32)
    e, f = np.empty_like(x), np.empty_like(x)
    both(x, e, f)
    ref = np.log(x.astype(np.float64))
    got = e.astype(np.float64) * 0.693359375 + f  # LN2_HI: ln 2 to 9 bits
    np.testing.assert_allclose(got, ref, rtol=2e-7, atol=2e-7)
    assert np.all(e == np.round(e)) and np.abs(f).max() <= 0.5 * np.log(2.0) + 0.03
    # The exponent part is exact: x * 2^3 has e + 3 (and f shifted by 3 LN2_LO only).
    x8 = (x[:100] * np.float32(8.0)).astype(np.float32)
    e2, f2 = np.empty_like(x8), np.empty_like(x8)
    both(x8, e2, f2)
    np.testing.assert_array_equal(e2, e[:100] + 3)
    np.testing.assert_allclose(f2 - f[:100], 3 * (np.log(2.0) - 0.693359375), atol=1e-6)
