"""The filter boundary cannot be fooled (issue 15, defect 1): likelihoods are checked as the
kernels read them (float32, after the per-cell scaling), states are checked before a save, and
arbitrary arrays either raise a clear error or leave a finite, normalised map (hypothesis)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from reference_bof import predict_ref, update_ref

from bvm import filter as bof
from bvm.filter import STATE_SUM_TOL, FilterConfig
from bvm.grid import GridSpec
from bvm.map import BVM
from bvm.persistence import save_state

SPEC = GridSpec(n_rho=3, rho_min=1.0, rho_max=2.0, theta_range_deg=(-180.0, 180.0), d_theta_deg=60.0,
                phi_range_deg=(-10.0, 10.0), d_phi_deg=5.0)
CELL = (1, 2, 3)
#: exp(-95) and exp(-96): a far-off Gaussian likelihood pair; both are subnormal in float32.
SUBNORMAL_PAIR = (math.exp(-95.0), math.exp(-96.0))


def _assert_valid_state(state):
    assert np.all(np.isfinite(state)), "state has NaN or inf"
    assert np.all(state >= 0)
    np.testing.assert_allclose(state.sum(axis=(0, 1), dtype=np.float64), 1.0, atol=STATE_SUM_TOL)


def _reference_occupancy(pair, n_steps, cfg=FilterConfig()):
    """Float64 reference (tests/reference_bof.py) of ``n_steps`` steps with ``pair`` at CELL."""
    ref = bof.uniform_state(SPEC, cfg).astype(np.float64)
    lik = np.ones((2, *SPEC.shape))
    lik[(slice(None), *CELL)] = pair
    for _ in range(n_steps):
        ref = predict_ref(ref, SPEC.shape, SPEC.theta_wraps, eps=cfg.eps, eps_v=cfg.eps_v,
                          outside_prior=cfg.outside_prior, decay=cfg.decay,
                          prior_occupancy=cfg.prior_occupancy, prediction=cfg.prediction, p_still=cfg.p_still)
        ref = update_ref(ref, [lik], floor=cfg.likelihood_ratio_floor)
    return ref[1].sum(axis=0)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_subnormal_pair_keeps_the_map_finite_and_agrees_with_float64(dtype, tmp_path):
    # Before: 1 -> 7 -> 15,730 NaN cells in 30 steps, a gain of 0.0, and a saved map load() refused.
    m = BVM(SPEC)
    L = np.ones((2, *SPEC.shape), dtype)
    L[(slice(None), *CELL)] = SUBNORMAL_PAIR
    for _ in range(30):
        diag = m.step(L, information_gain=True)
    _assert_valid_state(m.state)
    assert diag.information_gain > 0.0
    ref = _reference_occupancy(SUBNORMAL_PAIR, 30)
    # float32 subnormals keep ~20 bits of the ratio e^-1: 1e-4 of occupancy is their precision.
    np.testing.assert_allclose(m.occupancy, ref, atol=1e-4 if dtype == np.float32 else 2e-6)
    m.save(tmp_path / "m.h5")
    np.testing.assert_array_equal(BVM.load(tmp_path / "m.h5").state, m.state)


def test_float64_values_beyond_float32_keep_their_ratio():
    # Before: 1e50 was reported as "NaN or infinite" (it only overflows in the float32 cast).
    pair = (1e50, 2e50)
    m = BVM(SPEC)
    L = np.ones((2, *SPEC.shape))
    L[(slice(None), *CELL)] = pair
    diag = m.step(L)
    assert diag.n_informative_cells == 1
    np.testing.assert_allclose(m.occupancy, _reference_occupancy(pair, 1), atol=2e-6)


@pytest.mark.parametrize("pair", [(3e38, 1e38), (1e-39, 3e-39), (1e-45, 0.0)])
def test_float32_pairs_at_the_ends_of_the_range_are_rescaled(pair):
    L = np.ones((2, *SPEC.shape), np.float32)
    L[(slice(None), *CELL)] = pair
    m = BVM(SPEC)
    m.step(L)
    _assert_valid_state(m.state)
    stored = tuple(float(np.float32(v)) for v in pair)  # what the float32 array really holds
    np.testing.assert_allclose(m.occupancy, _reference_occupancy(stored, 1), atol=1e-4)


def test_the_callers_likelihood_is_not_modified():
    L = np.ones((2, *SPEC.shape), np.float32)
    L[(slice(None), *CELL)] = SUBNORMAL_PAIR
    before = L.copy()
    BVM(SPEC).step(L)
    np.testing.assert_array_equal(L, before)


@pytest.mark.parametrize("value, message", [
    (np.nan, "NaN or infinite"), (np.inf, "NaN or infinite"), (-1.0, "negative"),
])
def test_invalid_float64_values_are_named_after_scaling(value, message):
    L = np.ones((2, *SPEC.shape))
    L[0, 0, 0, 0] = value
    with pytest.raises(ValueError, match=message):
        BVM(SPEC).step(L)
    L = np.ones((2, *SPEC.shape))
    L[:, 0, 0, 0] = 0.0
    with pytest.raises(ValueError, match=r"P\(Z\|O=0\) = P\(Z\|O=1\) = 0"):
        BVM(SPEC).step(L)


def test_save_refuses_a_damaged_state(tmp_path):
    state = bof.uniform_state(SPEC)
    state[0, 0, 0, 0, 0] = np.nan
    with pytest.raises(ValueError, match="refusing to save .* NaN"):
        save_state(tmp_path / "m.h5", state, SPEC, FilterConfig(), (0.0, 0.0))
    with pytest.raises(ValueError, match="rotation remainder"):
        save_state(tmp_path / "m.h5", bof.uniform_state(SPEC), SPEC, FilterConfig(), (math.nan, 0.0))
    assert list(tmp_path.iterdir()) == []


# ----------------------------------------------------------------- property-based
#: Every kind of float that can reach the boundary: ordinary, subnormal, huge, zero, negative, NaN, inf.
_SPECIAL = [0.0, -0.0, 1e-45, 1e-40, 1.17e-38, 3.4e38, 1e300, -1e-40, -1.0, math.nan, math.inf, -math.inf]
_VALUES = st.one_of(
    st.floats(min_value=0.0, max_value=10.0),
    st.floats(min_value=1e-320, max_value=1e-36),
    st.floats(min_value=1e30, max_value=1e300),
    st.sampled_from(_SPECIAL),
)
_SMALL = GridSpec(n_rho=2, rho_min=1.0, rho_max=2.0, theta_range_deg=(-180.0, 180.0), d_theta_deg=120.0,
                  phi_range_deg=(-10.0, 10.0), d_phi_deg=10.0)
_LIK_SHAPE = (2, *_SMALL.shape)
_STATE_SHAPE = (2, 7, *_SMALL.shape)


def _scaled_cast(a, scale, dtype):
    with np.errstate(all="ignore"):  # the product and the float32 cast over- and underflow on purpose
        return (a * scale).astype(dtype)


#: Per-cell scales that move a whole pair to the ends of float32's range (or beyond it).
_SCALES = st.sampled_from([1.0, 1e-39, 1e-40, 1e-42, 1e-45, 3e38, 1e39, 1e50])


def _arrays(shape, fill):
    """Float32 or float64 arrays of ``shape`` drawn from :data:`_VALUES` (cast after drawing):
    dense ones, and ones mostly ``fill`` with a few drawn values (so that valid arrays with
    extreme entries are common, not only arrays with some invalid entry); the cells (the
    last three axes) of either are then scaled by :data:`_SCALES`, so that both members of a
    pair are subnormal or huge together."""
    values = st.one_of(hnp.arrays(np.float64, shape, elements=_VALUES),
                       hnp.arrays(np.float64, shape, elements=_VALUES, fill=st.just(fill)))
    scales = hnp.arrays(np.float64, shape[-3:], elements=_SCALES, fill=st.just(1.0))
    return st.tuples(values, scales, st.sampled_from([np.float32, np.float64])).map(lambda t: _scaled_cast(*t))


_PROPERTY = settings(max_examples=150, deadline=None, derandomize=True,
                     suppress_health_check=[HealthCheck.too_slow])


@_PROPERTY
@given(L=_arrays(_LIK_SHAPE, 1.0), backend=st.sampled_from(["numba", "numpy"]))
def test_any_likelihood_raises_a_clear_error_or_leaves_a_normalised_state(L, backend):
    state = bof.uniform_state(_SMALL)
    with np.errstate(all="ignore"):
        try:
            out = bof.step(state, _SMALL, L, backend=backend)
        except ValueError as exc:
            assert str(exc).startswith("likelihood 0 ")
            return
    _assert_valid_state(out)


@_PROPERTY
@given(L=_arrays(_LIK_SHAPE, 1.0), L2=_arrays(_LIK_SHAPE, 1.0))
def test_any_pair_of_likelihoods_through_the_map(L, L2):
    m = BVM(_SMALL)
    before = m.state.copy()
    try:
        m.step(L, L2, information_gain=True)
    except ValueError as exc:
        assert str(exc).startswith("likelihood ") or "contradicting likelihoods" in str(exc)
        np.testing.assert_array_equal(m.state, before)  # refused before anything changed
        return
    _assert_valid_state(m.state)
    m.update(L2)
    _assert_valid_state(m.state)


@_PROPERTY
@given(S=_arrays(_STATE_SHAPE, 1.0 / 14.0), normalise=st.booleans())
def test_any_state_raises_a_clear_error_or_steps_to_a_normalised_state(S, normalise):
    if normalise:  # give well-formed states a real chance, whatever the values drawn
        with np.errstate(all="ignore"):
            S = (S / S.sum(axis=(0, 1), keepdims=True)).astype(S.dtype)
    try:
        m = BVM(_SMALL, state=S)
    except ValueError as exc:
        assert str(exc).startswith("state")
        return
    m.step(np.ones(_LIK_SHAPE, np.float32), information_gain=True)
    _assert_valid_state(m.state)
    H = m.entropy()
    assert np.all(np.isfinite(H))
