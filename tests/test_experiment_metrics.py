"""The scores against ground truth (bvm.experiment.metrics) and the retained span, against slow loops."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bvm import filter as bof
from bvm.experiment.metrics import (
    RECENCY_BINS_S,
    auditory_scores,
    columns_in_view,
    in_field_of_view,
    occupancy_scores,
    recall_by_recency,
)
from bvm.exploration import RETAINED_MARGIN, ExplorationSpan, direction_weights, retained_columns
from bvm.geometry import angles_to_direction, head_rotation
from bvm.grid import GridSpec

SPEC = GridSpec(n_rho=6, d_theta_deg=20.0, d_phi_deg=20.0)


def _random_maps(seed):
    rng = np.random.default_rng(seed)
    occ = rng.uniform(0.0, 1.0, SPEC.shape)
    truth = np.zeros(SPEC.shape)
    depth = rng.integers(0, SPEC.n_rho + 2, size=SPEC.shape[1:])  # >= n_rho: no surface
    for j, k in np.ndindex(*SPEC.shape[1:]):
        if depth[j, k] < SPEC.n_rho:
            truth[depth[j, k]:, j, k] = rng.uniform(0.1, 1.0)
    seen = rng.random(SPEC.shape[1:]) < 0.8
    return occ, truth, seen


def _surface_recall_slow(occ, truth, seen, tol, thr=0.6, cols=None):
    hits, n = 0, 0
    for j, k in np.ndindex(*SPEC.shape[1:]):
        if not seen[j, k] or not (truth[:, j, k] > 0).any() or (cols is not None and not cols[j, k]):
            continue
        first = int(np.flatnonzero(truth[:, j, k] > 0)[0])
        n += 1
        hits += any(occ[i, j, k] > thr for i in range(SPEC.n_rho) if abs(i - first) <= tol)
    return hits / n if n else math.nan, n


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_occupancy_scores_against_a_slow_loop(seed):
    occ, truth, seen = _random_maps(seed)
    s = occupancy_scores(occ, truth, seen)
    assert s["surface_recall"] == pytest.approx(_surface_recall_slow(occ, truth, seen, 1)[0])
    assert s["surface_recall_exact"] == pytest.approx(_surface_recall_slow(occ, truth, seen, 0)[0])
    pred = [(i, j, k) for i, j, k in np.ndindex(*SPEC.shape) if seen[j, k] and occ[i, j, k] > 0.6]
    assert s["precision"] == pytest.approx(np.mean([truth[c] > 0 for c in pred]))
    free = []
    for i, j, k in np.ndindex(*SPEC.shape):
        first = np.flatnonzero(truth[:, j, k] > 0)
        if seen[j, k] and truth[i, j, k] == 0 and (first.size == 0 or i < first[0]):
            free.append(occ[i, j, k] < 0.5)
    assert s["free_accuracy"] == pytest.approx(np.mean(free))


def test_recall_by_recency_against_a_slow_loop():
    occ, truth, seen = _random_maps(3)
    rng = np.random.default_rng(4)
    age = rng.choice([0.0, 0.5, 2.0, 4.5, 9.0, np.inf], size=SPEC.shape[1:])
    got = recall_by_recency(occ, truth, seen, age)
    assert list(got) == [b[0] for b in RECENCY_BINS_S]
    total = 0
    for label, lo, hi in RECENCY_BINS_S:
        cols = (age > lo) & (age <= hi) & np.isfinite(age)
        want, n = _surface_recall_slow(occ, truth, seen, 1, cols=cols)
        assert got[label]["n_columns"] == n
        assert got[label]["recall"] == pytest.approx(want, nan_ok=True)
        total += n
    # Every seen column with a surface falls in exactly one bin, except those never in view.
    assert total == _surface_recall_slow(occ, truth, seen & np.isfinite(age), 1)[1]
    with pytest.raises(ValueError, match="age_s"):
        recall_by_recency(occ, truth, seen, -age)


def test_columns_in_view_agrees_with_the_single_point_test():
    dirs = angles_to_direction(*np.meshgrid(SPEC.theta_centers, SPEC.phi_centers, indexing="ij"))
    R = head_rotation(math.radians(-41.0), math.radians(12.0))
    got = columns_in_view(dirs, R, hfov_deg=60.0, vfov_deg=45.0)
    want = np.array([[in_field_of_view(dirs[j, k], R, hfov_deg=60.0, vfov_deg=45.0)
                      for k in range(SPEC.n_phi)] for j in range(SPEC.n_theta)])
    np.testing.assert_array_equal(got, want)
    assert 0 < got.sum() < got.size


def test_auditory_scores_known_answers():
    occ = np.full(SPEC.shape, 0.5)
    th = np.degrees(SPEC.theta_centers)
    src = np.array([angles_to_direction(math.radians(-40.0), 0.0), angles_to_direction(math.radians(100.0), 0.3)])
    near = np.flatnonzero(np.abs(th + 40.0) <= 25.0)
    occ[:, near, :] = 0.9                       # raised around the first source
    far_col = int(np.flatnonzero(np.abs(th - 170.0) < 11.0)[0])  # > 45 deg from both sources
    occ[0, far_col, 0] = 0.58                   # one stray cell above 0.55
    s = auditory_scores(occ, SPEC, src, marked_source=1)
    assert s["share_near_sources"] == 1.0
    far = np.array([min(abs((t - a + 180) % 360 - 180) for a in (-40.0, 100.0)) > 45.0 for t in th])
    assert s["stray_raised_share"] == pytest.approx(1.0 / (far.sum() * SPEC.n_rho * SPEC.n_phi))
    assert s["marked_source_max"] == 0.5
    occ[2, int(np.argmin(np.abs(th - 100.0))), int(np.argmin(np.abs(np.degrees(SPEC.phi_centers) - 17.0)))] = 0.97
    assert auditory_scores(occ, SPEC, src, marked_source=1)["marked_source_max"] == pytest.approx(0.97)
    with pytest.raises(ValueError, match="source_directions_E"):
        auditory_scores(occ, SPEC, np.zeros((0, 3)))


def test_retained_span_against_a_slow_loop():
    rng = np.random.default_rng(5)
    state = rng.uniform(0.01, 1.0, (2, 7, *SPEC.shape))
    state[1] *= rng.uniform(0.0, 3.0, SPEC.shape)  # spread the occupancies
    state = (state / state.sum(axis=(0, 1), keepdims=True)).astype(np.float32)
    occ = bof.occupancy(state).astype(np.float64)
    want = np.abs(occ - 0.5).max(axis=0) > RETAINED_MARGIN
    np.testing.assert_array_equal(retained_columns(state, SPEC), want)
    span = ExplorationSpan(SPEC)
    w = direction_weights(SPEC)
    assert span.retained(state) == pytest.approx(float(w[want].sum()))
    assert span.retained(bof.uniform_state(SPEC)) == 0.0  # the prior holds nothing
    with pytest.raises(ValueError, match="margin"):
        retained_columns(state, SPEC, margin=0.5)
