"""Tests of the stateful BVM (bvm.map) and its HDF5 persistence (bvm.persistence)."""

from __future__ import annotations

import math
import os

import h5py
import numpy as np
import pytest
from reference_bof import entropy_ref, kl_ref, predict_ref, random_likelihood, random_state, update_ref

from bvm import filter as bof
from bvm.filter import FilterConfig
from bvm.grid import GridSpec
from bvm.map import BVM, UpdateDiagnostics

SPEC = GridSpec(n_rho=3, rho_min=1.0, rho_max=2.0, theta_range_deg=(-180.0, 180.0), d_theta_deg=30.0,
                phi_range_deg=(-10.0, 10.0), d_phi_deg=4.0)
PARTIAL = GridSpec(n_rho=2, rho_min=1.0, rho_max=2.0, theta_range_deg=(-30.0, 30.0), d_theta_deg=10.0,
                   phi_range_deg=(0.0, 8.0), d_phi_deg=2.0)
CFG = FilterConfig(eps=0.02, eps_v=0.05, outside_prior=0.3, prediction="marginal", p_still=0.7)


def _ref_step(ref, lik, spec=SPEC, cfg=CFG):
    alpha = predict_ref(ref, spec.shape, spec.theta_wraps, eps=cfg.eps, eps_v=cfg.eps_v,
                        outside_prior=cfg.outside_prior, decay=cfg.decay,
                        prior_occupancy=cfg.prior_occupancy, prediction=cfg.prediction, p_still=cfg.p_still)
    return update_ref(alpha, [lik])


def test_step_and_predict_update_agree_with_reference():
    rng = np.random.default_rng(10)
    s0 = random_state(rng, SPEC.shape)
    fused, separate = BVM(SPEC, config=CFG, state=s0), BVM(SPEC, config=CFG, state=s0)
    ref = s0.astype(np.float64)
    for _ in range(3):
        lik = random_likelihood(rng, SPEC.shape)
        diag = fused.step(lik)
        separate.predict()
        separate.update(lik)
        ref = _ref_step(ref, lik)
        assert isinstance(diag, UpdateDiagnostics)
        assert diag.n_likelihoods == 1 and diag.n_informative_cells == int((lik[0] != lik[1]).sum())
        assert diag.information_gain is None and diag.seconds >= 0
    np.testing.assert_allclose(fused.state, ref, atol=1e-6, rtol=0)
    np.testing.assert_allclose(separate.state, ref, atol=1e-6, rtol=0)
    np.testing.assert_allclose(fused.occupancy, bof.occupancy(ref), atol=1e-6)
    np.testing.assert_allclose(fused.velocity, bof.velocity(ref), atol=1e-6)
    np.testing.assert_allclose(fused.entropy(), bof.entropy(ref.astype(np.float32)), atol=1e-6)
    assert fused.entropy_gradient().shape == (3, *SPEC.shape)


@pytest.mark.parametrize("config", [CFG, FilterConfig(eps=0.03, eps_v=0.1, outside_prior=0.6, prediction="joint",
                                                   decay=0.02, p_still=0.9)], ids=["marginal", "joint"])
@pytest.mark.parametrize("spec", [SPEC, PARTIAL], ids=["full", "partial"])
def test_one_pass_metrics_equal_the_functional_core(config, spec):
    """step/predict with entropy_out: same state as without, and the entropy and gain that
    bvm.filter computes from the two states afterwards (pure core vs. the stateful class)."""
    rng = np.random.default_rng(13)
    s0 = random_state(rng, spec.shape)
    with_metrics = BVM(spec, config=config, state=s0)
    H = np.full(spec.shape, np.nan, np.float32)
    for k in range(4):
        before = np.array(with_metrics.state)
        plain = BVM(spec, config=config, state=before)  # each step from the same state: no drift of ulps
        if k == 2:  # a prediction alone
            diag = with_metrics.predict(entropy_out=H)
            plain.predict()
            assert diag.n_likelihoods == 0
        else:
            lik = random_likelihood(rng, spec.shape)
            diag = with_metrics.step(lik, entropy_out=H)
            plain.step(lik)
        # Different code (FMA contraction): a few float32 ulps of the cell's largest terms (< 0.5).
        np.testing.assert_allclose(with_metrics.state, plain.state, rtol=1e-6, atol=1.2e-7)  # 2 ulps of 0.5
        H_ref, gain_ref, count_ref = bof.entropy_and_information_gain(with_metrics.state, before, backend="numpy")
        np.testing.assert_allclose(H, H_ref, atol=2e-6, rtol=0)
        assert diag.n_changed_cells == count_ref > 0
        assert diag.information_gain == pytest.approx(gain_ref, rel=1e-5)
    # information_gain=True alone uses a scratch entropy; without either, nothing is computed.
    diag = with_metrics.step(lik, information_gain=True)
    assert diag.information_gain > 0 and diag.n_changed_cells > 0
    assert with_metrics.predict().information_gain is None
    with pytest.raises(ValueError, match="C-contiguous float32"):
        with_metrics.step(lik, entropy_out=np.empty(spec.shape))


def test_constructor_defaults_overrides_and_readonly_state():
    bvm = BVM(SPEC)
    assert bvm.config == FilterConfig()
    np.testing.assert_array_equal(bvm.state, bof.uniform_state(SPEC))
    with pytest.raises(ValueError):
        bvm.state[0, 0, 0, 0, 0] = 1.0
    tuned = BVM(SPEC, config=CFG, eps=0.1, decay=0.2)
    assert (tuned.config.eps, tuned.config.eps_v, tuned.config.decay) == (0.1, CFG.eps_v, 0.2)
    with pytest.raises(ValueError, match="shape"):
        BVM(SPEC, state=np.full((2, 7, 1, 1, 1), 1 / 14, np.float32))
    with pytest.raises(TypeError):
        BVM((3, 12, 5))  # type: ignore[arg-type]


@pytest.mark.parametrize(
    "bad",
    [
        lambda L: L[0],
        lambda L: (L > 0.5),
        lambda L: np.where(L == L.max(), np.nan, L),
        lambda L: -L,
        lambda L: np.zeros_like(L),
    ],
)
def test_bad_likelihood_leaves_map_unchanged(bad):
    rng = np.random.default_rng(11)
    bvm = BVM(SPEC, config=CFG, state=random_state(rng, SPEC.shape))
    before = np.array(bvm.state)
    lik = random_likelihood(rng, SPEC.shape)
    for call in (bvm.update, bvm.step):
        with pytest.raises(ValueError):
            call(lik, bad(lik))
        np.testing.assert_array_equal(bvm.state, before)


def test_information_gain_is_mean_kl_over_changed_cells():
    rng = np.random.default_rng(12)
    bvm = BVM(SPEC, config=CFG, state=random_state(rng, SPEC.shape))
    assert bvm.information_gain() == (0.0, 0)  # nothing predicted yet
    before = np.array(bvm.state)
    lik = random_likelihood(rng, SPEC.shape)
    diag = bvm.step(lik, information_gain=True)
    kl = kl_ref(bvm.state, before)
    changed = np.abs(bvm.state.astype(np.float64) - before).max(axis=(0, 1)) > bof.STATE_CHANGE_TOL
    assert diag.n_changed_cells == int(changed.sum()) > 0
    assert diag.information_gain == pytest.approx(kl[changed].mean(), abs=2e-6)
    # After a separate predict + update the reference is still the state before the predict.
    before = np.array(bvm.state)
    bvm.predict()
    bvm.update(lik)
    gain, count = bvm.information_gain()
    changed = np.abs(bvm.state.astype(np.float64) - before).max(axis=(0, 1)) > bof.STATE_CHANGE_TOL
    assert count == int(changed.sum())
    assert gain == pytest.approx(kl_ref(bvm.state, before)[changed].mean(), abs=2e-6)
    # The one-pass variant gives the same gain and the entropy of the state now.
    H = np.empty(SPEC.shape, np.float32)
    H_out, gain1, count1 = bvm.entropy_and_information_gain(out=H)
    assert H_out is H and (gain1, count1) == pytest.approx((gain, count), rel=1e-6)
    np.testing.assert_allclose(H, entropy_ref(bvm.state), atol=2e-6)


# ----------------------------------------------------------------------- rotation
def test_rotate_azimuth_exact_and_wraps():
    rng = np.random.default_rng(13)
    s0 = random_state(rng, SPEC.shape)
    bvm = BVM(SPEC, state=s0)
    d = SPEC.d_theta
    assert bvm.rotate(2 * d, 0.0) == (2, 0)
    # Head turned right by two cells: a static object now appears two cells to the left.
    np.testing.assert_array_equal(bvm.state, np.roll(s0, -2, axis=3))
    bvm.rotate(2 * math.pi - 2 * d, 0.0)  # the rest of a full turn: back to the start, exactly
    np.testing.assert_array_equal(bvm.state, s0)


def test_rotate_accumulates_subcell_remainder():
    bvm = BVM(SPEC)
    d = SPEC.d_theta
    applied = [bvm.rotate(0.3 * d, 0.0)[0] for _ in range(10)]
    # The applied whole cells never lag the requested 0.3, 0.6, 0.9, ... cells by more than half a cell.
    lag = np.cumsum(applied) - 0.3 * np.arange(1, 11)
    assert np.all(np.abs(lag) <= 0.5 + 1e-9)
    assert sum(applied) == 3
    assert bvm.rotation_remainder_cells[0] == pytest.approx(0.0, abs=1e-9)
    assert bvm.rotate(-0.2 * d, 0.0) == (0, 0) and bvm.rotation_remainder_cells[0] == pytest.approx(-0.2)


def test_rotate_elevation_and_partial_azimuth_fill_prior():
    rng = np.random.default_rng(14)
    cfg = FilterConfig(prior_occupancy=0.2)
    s0 = random_state(rng, PARTIAL.shape)
    bvm = BVM(PARTIAL, config=cfg, state=s0)
    prior = bof.uniform_state(PARTIAL, cfg)
    bvm.rotate(0.0, PARTIAL.d_phi)  # head tilts up one cell: content moves one cell down
    np.testing.assert_array_equal(bvm.state[..., :-1], s0[..., 1:])
    np.testing.assert_array_equal(bvm.state[..., -1], prior[..., -1])
    bvm.rotate(-PARTIAL.d_theta, -PARTIAL.d_phi)
    np.testing.assert_array_equal(bvm.state[:, :, :, 1:, 1:], s0[:, :, :, :-1, 1:])
    np.testing.assert_array_equal(bvm.state[..., 0], prior[..., 0])
    np.testing.assert_array_equal(bvm.state[:, :, :, 0], prior[:, :, :, 0])
    with pytest.raises(ValueError, match="finite"):
        bvm.rotate(float("nan"), 0.0)


# -------------------------------------------------------------------- persistence
def test_save_load_round_trip_is_bit_exact(tmp_path):
    rng = np.random.default_rng(15)
    cfg = FilterConfig(eps=0.004, eps_v=0.03, decay=0.01, prediction="joint")
    bvm = BVM(PARTIAL, config=cfg, state=random_state(rng, PARTIAL.shape))
    bvm.step(random_likelihood(rng, PARTIAL.shape))
    bvm.rotate(0.4 * PARTIAL.d_theta, -0.3 * PARTIAL.d_phi)
    path = tmp_path / "map.h5"
    bvm.save(path)
    assert sorted(os.listdir(tmp_path)) == ["map.h5"]  # no temporary file left behind
    loaded = BVM.load(path)
    assert loaded.spec == bvm.spec and loaded.config == bvm.config
    assert loaded.rotation_remainder_cells == bvm.rotation_remainder_cells
    assert loaded.state.tobytes() == bvm.state.tobytes()
    # Saving over an existing file replaces it.
    bvm.step(random_likelihood(rng, PARTIAL.shape))
    bvm.save(path)
    assert BVM.load(path).state.tobytes() == bvm.state.tobytes()


def test_load_rejects_foreign_truncated_and_corrupt_files(tmp_path):
    bvm = BVM(PARTIAL)
    good = tmp_path / "good.h5"
    bvm.save(good)
    data = good.read_bytes()

    with pytest.raises(FileNotFoundError):
        BVM.load(tmp_path / "missing.h5")

    text = tmp_path / "notes.h5"
    text.write_text("not an hdf5 file")
    with pytest.raises(ValueError, match="not a readable HDF5"):
        BVM.load(text)

    truncated = tmp_path / "truncated.h5"
    truncated.write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError):
        BVM.load(truncated)

    foreign = tmp_path / "foreign.h5"
    with h5py.File(foreign, "w") as f:
        f["state"] = np.zeros(3)
    with pytest.raises(ValueError, match="not a BVM map"):
        BVM.load(foreign)

    # Flip bytes inside the state chunk: the Fletcher-32 checksum catches it.
    state_bytes = np.array(bvm.state).tobytes()[:64]
    offset = data.find(state_bytes)
    assert offset > 0
    corrupt = tmp_path / "corrupt.h5"
    corrupt.write_bytes(data[:offset] + bytes(b ^ 0xFF for b in data[offset:offset + 16]) + data[offset + 16:])
    with pytest.raises(ValueError, match="damaged"):
        BVM.load(corrupt)

    newer = tmp_path / "newer.h5"
    newer.write_bytes(data)
    with h5py.File(newer, "a") as f:
        f.attrs["format_version"] = 99
    with pytest.raises(ValueError, match="version"):
        BVM.load(newer)
