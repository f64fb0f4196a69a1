"""The README's API tour runs as written (issue 15, defect 7: its second block failed on 6 of 9 statements)."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import numpy as np

from bvm.map import BVM

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "readme_tour.py"


def _tour_module():
    spec = importlib.util.spec_from_file_location("readme_tour", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_tour_has_its_blocks():
    blocks = _tour_module().tour_blocks()
    assert len(blocks) >= 2 and all(b.strip() for b in blocks)


def test_the_readme_tour_runs_as_written_and_its_results_make_sense():
    ns = _tour_module().run_tour()
    m = ns["m"]
    assert isinstance(m, BVM)
    state = m.state
    assert np.all(np.isfinite(state))
    np.testing.assert_allclose(state.sum(axis=(0, 1), dtype=np.float64), 1.0, atol=1e-4)
    if "where" in ns:  # the binaural MAP direction of the talker rendered 41 deg to the left
        assert abs(math.degrees(ns["where"].theta) + 41.0) <= 5.0
    if "tracker" in ns:  # one block through the direction tracker: the same talker
        assert abs(math.degrees(ns["theta"]) + 41.0) <= 5.0
    if "mine" in ns:  # the model adapted to the head it was calibrated on: close to itself
        assert abs(math.degrees(ns["fit"].offset_rad)) <= 2.0 and abs(ns["fit"].itd_scale - 1.0) <= 0.1
        assert abs(math.degrees(ns["mine"].localise(ns["cues"])[0]) + 41.0) <= 5.0
    if "L_vis" in ns:  # the stereo pair carves free space in front of the surfaces it sees
        L_vis = ns["L_vis"]
        assert L_vis.shape == (2, *m.spec.shape) and np.any(L_vis[0] > L_vis[1])
