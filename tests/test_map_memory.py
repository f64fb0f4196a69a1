"""The BVM as a short-term spatial memory (issue 11): static evidence persists, motion is still found.

The set-ups are :mod:`bvm.experiment.probes` (10 steps a second, the likelihood ratios of a
confident stereo reading); the targets are the issue's: a static object seen for 2 s stays above
0.8 for 10 s without observations (aim: 30 s), a blob moving one azimuth cell per step is found
(``P(+theta) > 0.8``) within 1 s and followed.
"""

from __future__ import annotations

import numpy as np
import pytest

from bvm import filter as bof
from bvm.experiment.probes import (
    PROBE_RATE_HZ,
    RATIO,
    free_space_in_front,
    moving_blob_tracking,
    static_object_persistence,
)
from bvm.filter import P_STILL_UNIFORM, FilterConfig
from bvm.grid import GridSpec
from bvm.map import BVM

SPEC = GridSpec(n_rho=10, theta_range_deg=(-180.0, 180.0), d_theta_deg=10.0,
                phi_range_deg=(-20.0, 20.0), d_phi_deg=4.0)


@pytest.mark.parametrize("seconds", [10.0, 30.0])
def test_static_object_persists_beside_observed_free_space(seconds):
    assert static_object_persistence(FilterConfig(), seconds_unseen=seconds) > 0.8
    assert free_space_in_front(FilterConfig(), seconds_unseen=seconds) < 0.2  # and stays free


def test_static_object_persists_without_any_observation():
    assert static_object_persistence(FilterConfig(), seconds_unseen=30.0, surroundings_seen=False) > 0.8


def test_the_printed_equation_forgets_within_a_second():
    """Eq. (5) as printed (uniform P(V), marginal prediction): the free neighbours' hypotheses
    move emptiness into the object; kept as the literal mode and as the contrast of the fix."""
    assert static_object_persistence(FilterConfig.paper_literal(), seconds_unseen=1.0) < 0.2
    assert FilterConfig.paper_literal().p_still == P_STILL_UNIFORM


def test_unobserved_object_relaxes_at_the_rate_eps_sets():
    """With nothing observed and no neighbours, the occupancy of a still cell follows the
    two-state chain of eq. (5): ``q_t - 1/2 = (1 - 2 eps)^t (q_0 - 1/2)`` (up to the velocity
    noise leaking a share ~eps_v (1 - p_still) per step to moving hypotheses)."""
    cfg = FilterConfig(outside_prior=0.5)
    m = BVM(SPEC, config=cfg)
    L = np.ones((2, *SPEC.shape), np.float32)
    L[1, 4:6, 16:19, 4:6] = RATIO
    for _ in range(20):
        m.step(L)
    q0 = float(m.occupancy[4, 17, 4])
    n = 200
    for _ in range(n):
        m.predict()
    expected = 0.5 + (1.0 - 2.0 * cfg.eps) ** n * (q0 - 0.5)
    assert float(m.occupancy[4, 17, 4]) == pytest.approx(expected, abs=0.03)


def test_moving_blob_is_detected_within_a_second_and_followed():
    p_move, occ = moving_blob_tracking(FilterConfig(), n_steps=int(3 * PROBE_RATE_HZ))
    first = int(np.argmax(p_move > 0.8))
    assert p_move[first] > 0.8 and first < PROBE_RATE_HZ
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
