"""The BVM as a short-term spatial memory (issue 11): static evidence persists, motion is still found.

Time runs at the experiments' map rate, 10 steps a second. Likelihood ratios are those of a
confident stereo measurement (10 for the surface, 0.1 for the free cells in front of it).
"""

from __future__ import annotations

import numpy as np
import pytest

from bvm import filter as bof
from bvm.filter import P_STILL_UNIFORM, FilterConfig
from bvm.grid import GridSpec
from bvm.map import BVM

STEPS_PER_S = 10
SPEC = GridSpec(n_rho=10, theta_range_deg=(-180.0, 180.0), d_theta_deg=10.0,
                phi_range_deg=(-20.0, 20.0), d_phi_deg=4.0)
#: A static object: distance cells 4-5, azimuth columns 16-18, elevation cells 4-5.
OBJECT = (slice(4, 6), slice(16, 19), slice(4, 6))
RATIO = 10.0


def _seen_object() -> np.ndarray:
    """The object seen by the camera: its cells occupied, the cells in front free, behind unknown."""
    L = np.ones((2, *SPEC.shape), np.float32)
    L[1][OBJECT] = RATIO
    L[1][:4, 16:19, 4:6] = 1.0 / RATIO
    return L


def _view_elsewhere() -> np.ndarray:
    """The gaze has left: the surroundings seen free, the object's columns out of view."""
    L = np.ones((2, *SPEC.shape), np.float32)
    L[1][:, 10:25, :] = 1.0 / RATIO
    L[:, :, 16:19, 4:6] = 1.0
    return L


def _remember(config: FilterConfig, seconds_unseen: float) -> tuple[float, float]:
    m = BVM(SPEC, config=config)
    seen = _seen_object()
    for _ in range(2 * STEPS_PER_S):  # seen for 2 s
        m.step(seen)
    elsewhere = _view_elsewhere()
    for _ in range(int(seconds_unseen * STEPS_PER_S)):
        m.step(elsewhere)
    occ = m.occupancy
    return float(occ[OBJECT].min()), float(occ[:4, 16:19, 4:6].max())


@pytest.mark.parametrize("seconds", [10.0, 30.0])
def test_static_object_persists_beside_observed_free_space(seconds):
    occ_min, front_max = _remember(FilterConfig(), seconds)
    assert occ_min > 0.8
    assert front_max < 0.2  # the free space in front stays free


def test_static_object_persists_without_any_observation():
    m = BVM(SPEC)
    seen = _seen_object()
    for _ in range(2 * STEPS_PER_S):
        m.step(seen)
    for _ in range(30 * STEPS_PER_S):
        m.predict()
    assert float(m.occupancy[OBJECT].min()) > 0.8


def test_the_printed_equation_forgets_within_a_second():
    """Eq. (5) as printed (uniform P(V), marginal prediction): the free neighbours' hypotheses
    move emptiness into the object; kept as the literal mode and as the contrast of the fix."""
    occ_min, _ = _remember(FilterConfig.paper_literal(), 1.0)
    assert occ_min < 0.2
    assert FilterConfig.paper_literal().p_still == P_STILL_UNIFORM


def test_unobserved_object_relaxes_at_the_rate_eps_sets():
    """With nothing observed and no neighbours, the occupancy of a still cell follows the
    two-state chain of eq. (5): ``q_t - 1/2 = (1 - 2 eps)^t (q_0 - 1/2)`` (up to the velocity
    noise leaking a share ~eps_v (1 - p_still) per step to moving hypotheses)."""
    cfg = FilterConfig(outside_prior=0.5)
    m = BVM(SPEC, config=cfg)
    L = np.ones((2, *SPEC.shape), np.float32)
    L[1][OBJECT] = RATIO
    for _ in range(20):
        m.step(L)
    q0 = float(m.occupancy[4, 17, 4])
    n = 200
    for _ in range(n):
        m.predict()
    expected = 0.5 + (1.0 - 2.0 * cfg.eps) ** n * (q0 - 0.5)
    assert float(m.occupancy[4, 17, 4]) == pytest.approx(expected, abs=0.03)


def _moving_blob(config: FilterConfig, n_steps: int, ratio: float = RATIO):
    """A 2 x 2 x 2 blob moving +1 azimuth cell per step, everything else in view seen free."""
    spec = GridSpec(n_rho=10, theta_range_deg=(-180.0, 180.0), d_theta_deg=5.0,
                    phi_range_deg=(-20.0, 20.0), d_phi_deg=4.0)
    m = BVM(spec, config=config)
    p_move, occ = [], []
    for k in range(n_steps):
        L = np.ones((2, *spec.shape), np.float32)
        L[1] = 1.0 / ratio
        blob = (slice(4, 6), slice(20 + k, 22 + k), slice(4, 6))
        L[1][blob] = ratio
        m.step(L)
        p_move.append(float(m.velocity[3][blob].min()))  # P(V = +theta)
        occ.append(float(m.occupancy[blob].min()))
    return np.array(p_move), np.array(occ)


def test_moving_blob_is_detected_within_a_second_and_followed():
    p_move, occ = _moving_blob(FilterConfig(), 3 * STEPS_PER_S)
    first = int(np.argmax(p_move > 0.8))
    assert p_move[first] > 0.8 and first < STEPS_PER_S
    assert np.all(p_move[first:] > 0.8)  # followed to the end
    assert np.all(occ[first:] > 0.8)


def test_velocity_prior_is_used_for_the_initial_state_and_shifted_in_cells():
    cfg = FilterConfig(p_still=0.9)
    s = bof.uniform_state(SPEC, cfg)
    np.testing.assert_allclose(bof.velocity(s)[:, 0, 0, 0], bof.velocity_prior(cfg), rtol=1e-6)
    partial = GridSpec(n_rho=2, theta_range_deg=(-30.0, 30.0), d_theta_deg=10.0,
                       phi_range_deg=(0.0, 8.0), d_phi_deg=2.0)
    occupied = np.zeros((2, 7, *partial.shape), np.float32)
    occupied[1, 3] = 1.0
    shifted = bof.shift_state(occupied, partial, 2, 0, cfg)
    np.testing.assert_allclose(shifted[:, :, :, -2:], bof.uniform_state(partial, cfg)[:, :, :, -2:])
    with pytest.raises(ValueError, match="p_still"):
        FilterConfig(p_still=1.0)
