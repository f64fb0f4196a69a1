"""docs/bad-inputs.md stays true: every row of its table is run here and must get what it says.

A row's last column starts with the outcome in backticks (an exception class, ``exit 2`` for a
CLI command, or ``accepted``) and, for errors, a second code span that the message must contain.
Each row id has one case below, and every case has a row.
"""

from __future__ import annotations

import builtins
import json
import math
import re
from pathlib import Path

import h5py
import numpy as np
import pytest
from test_persistence import SPEC, crafted_map

from bvm import filter as bof
from bvm.audition import AuditionConfig, BinauralFrontEnd, BinauralSensorModel
from bvm.cli import main
from bvm.datasets import data_path
from bvm.experiment import ExperimentConfig
from bvm.filter import FilterConfig
from bvm.grid import GridSpec
from bvm.hrtf import load_sofa
from bvm.map import BVM
from bvm.persistence import save_state
from bvm.vestibular import VestibularConfig
from bvm.vision import MatcherConfig, StereoCamera, VisionConfig

DOC = Path(__file__).resolve().parents[1] / "docs" / "bad-inputs.md"
SHAPE = (2, *SPEC.shape)


def _rows() -> dict[str, tuple[str, str | None]]:
    rows = {}
    for line in DOC.read_text(encoding="utf-8").splitlines():
        # cells split at unescaped pipes; "\|" is a pipe inside a cell (Markdown's escape)
        cells = [c.strip().replace("\\|", "|") for c in re.split(r"(?<!\\)\|", line.strip().strip("|"))]
        if len(cells) != 4 or not re.fullmatch(r"`[a-z0-9-]+`", cells[0]):
            continue
        spans = re.findall(r"`([^`]*)`", cells[3])
        rows[cells[0].strip("`")] = (spans[0], spans[1] if len(spans) > 1 else None)
    return rows


def _lik(**cells):
    L = np.ones(SHAPE, cells.pop("dtype", np.float32))
    for value in cells.values():
        L[:, 0, 0, 0] = value
    return L


def _cli(*argv):
    return lambda tmp: main([a.replace("{tmp}", str(tmp)) for a in argv])


def _stepped(L, n_steps=30):
    """A map after ``n_steps`` steps with ``L``."""
    m = BVM(SPEC)
    for _ in range(n_steps):
        m.step(L)
    return m


def _npz(tmp, cut=None, drop=None):
    """The shipped binaural model, cut to ``cut`` bytes, or re-saved without the array ``drop``."""
    src = data_path("calibration", "binaural_qu_kemar_3m.npz")
    out = tmp / "model.npz"
    if drop is None:
        out.write_bytes(src.read_bytes()[:cut])
    else:
        with np.load(src) as d:
            np.savez(out, **{k: d[k] for k in d.files if k != drop})
    return out


def _sofa(tmp, text=False):
    out = tmp / "h.sofa"
    if text:
        out.write_text("not hdf5")
    else:
        with h5py.File(out, "w") as f:
            f.attrs["SOFAConventions"] = "SimpleFreeFieldHRIR"
    return out


def _nan_state():
    s = bof.uniform_state(SPEC)
    s[0, 0, 0, 0, 0] = np.nan
    return s


#: Row id -> a callable of the test's tmp folder that feeds the bad input to the entry point.
CASES = {
    "lik-shape": lambda tmp: BVM(SPEC).step(np.ones((2, 3), np.float32)),
    "lik-dtype": lambda tmp: BVM(SPEC).step(np.ones(SHAPE, np.int64)),
    "lik-nan": lambda tmp: BVM(SPEC).step(_lik(v=(np.nan, 1.0))),
    "lik-inf64": lambda tmp: BVM(SPEC).step(_lik(v=(np.inf, 1.0), dtype=np.float64)),
    "lik-negative": lambda tmp: BVM(SPEC).step(_lik(v=(-0.5, 1.0))),
    "lik-zero-pair": lambda tmp: BVM(SPEC).step(_lik(v=(0.0, 0.0))),
    "lik-subnormal-pair": lambda tmp: _stepped(_lik(v=(math.exp(-95), math.exp(-96)))),
    "lik-huge-float64": lambda tmp: _stepped(_lik(v=(1e50, 2e50), dtype=np.float64)),
    "lik-contradiction": lambda tmp: BVM(SPEC).step(_lik(v=(1.0, 0.0)), _lik(v=(0.0, 1.0))),
    "lik-none": lambda tmp: BVM(SPEC).update(),
    "state-unnormalised": lambda tmp: BVM(SPEC, state=np.full((2, 7, *SPEC.shape), 0.1, np.float32)),
    "state-nan-save": lambda tmp: save_state(tmp / "m.h5", _nan_state(), SPEC, FilterConfig(), (0.0, 0.0)),
    "rotate-nan": lambda tmp: BVM(SPEC).rotate(math.nan),
    "load-missing": lambda tmp: BVM.load(tmp / "none.h5"),
    "load-text": lambda tmp: (tmp / "t.h5").write_text("hello") and BVM.load(tmp / "t.h5"),
    "load-bad-json": lambda tmp: BVM.load(crafted_map(tmp, grid_spec="{not json")),
    "load-nan-remainder": lambda tmp: BVM.load(crafted_map(tmp, rotation_remainder_cells=np.array([np.nan, 0.0]))),
    "load-newer": lambda tmp: BVM.load(crafted_map(tmp, format_version=99)),
    "grid-too-big": lambda tmp: GridSpec(d_phi_deg=1e-7),
    "grid-step": lambda tmp: GridSpec(d_theta_deg=7.0),
    "grid-rho": lambda tmp: GridSpec(rho_min=3.0, rho_max=2.0),
    "config-unknown-key": lambda tmp: GridSpec.from_dict({"colour": "red"}),
    "config-string-bool": lambda tmp: ExperimentConfig.from_dict({"egomotion": "false"}),
    "config-string-int": lambda tmp: GridSpec.from_dict({"n_rho": "10"}),
    "config-filter-range": lambda tmp: FilterConfig.from_dict({"eps": 0.7}),
    "model-empty": lambda tmp: BinauralSensorModel.load(_npz(tmp, cut=0)),
    "model-truncated": lambda tmp: BinauralSensorModel.load(_npz(tmp, cut=4000)),
    "model-missing-array": lambda tmp: BinauralSensorModel.load(_npz(tmp, drop="itd_mean_s")),
    "sofa-not-hdf5": lambda tmp: load_sofa(_sofa(tmp, text=True)),
    "sofa-missing-field": lambda tmp: load_sofa(_sofa(tmp)),
    "front-end-fs": lambda tmp: BinauralFrontEnd(AuditionConfig()).process(np.zeros((2, 4410)), 1.0),
    "config-audition-bool": lambda tmp: AuditionConfig.from_dict({"floor_at_broad": "false"}),
    "config-matcher-key": lambda tmp: MatcherConfig.from_dict({"colour": 1}),
    "config-vision-nested": lambda tmp: VisionConfig.from_dict({"matcher": {"colour": 1}}),
    "config-vestibular-type": lambda tmp: VestibularConfig.from_dict({"omega_prior_std_rad_s": "6.3"}),
    "camera-missing-key": lambda tmp: StereoCamera.from_dict({"focal_px": 500.0}),
    "cli-scenario": _cli("run", "no_such_scenario", "--out", "{tmp}/r"),
    "cli-bad-toml": lambda tmp: (tmp / "s.toml").write_text("name = [") and _cli("run", "{tmp}/s.toml", "--out",
                                                                                 "{tmp}/r")(tmp),
    "cli-duration": _cli("run", "single_speaker", "--duration", "1e9", "--out", "{tmp}/r"),
    "cli-steps": _cli("run", "single_speaker", "--duration", "3600", "--rate-hz", "100", "--out", "{tmp}/r"),
    "cli-modality": _cli("run", "single_speaker", "--modality", "smell", "--out", "{tmp}/r"),
    "cli-out-under-file": lambda tmp: (tmp / "f").write_text("x") and _cli("run", "single_speaker", "--out",
                                                                         "{tmp}/f/r")(tmp),
    "cli-out-not-empty": lambda tmp: ((tmp / "r").mkdir() or (tmp / "r" / "x").write_text("x")) and _cli(
        "run", "single_speaker", "--out", "{tmp}/r")(tmp),
    "cli-grid": _cli("grid", "--rho-min", "3", "--rho-max", "2"),
    "cli-calibrate-out-folder": _cli("calibrate-audio", "--out", "{tmp}", "--quick", "--no-progress"),
    "cli-calibrate-out-missing": _cli("calibrate-audio", "--out", "{tmp}/no/m.npz", "--quick", "--no-progress"),
}


def test_every_row_has_a_case_and_every_case_a_row():
    rows = _rows()
    assert len(rows) >= 30
    assert sorted(rows) == sorted(CASES)


@pytest.mark.parametrize("row", sorted(CASES))
def test_the_row_gets_what_the_table_says(row, tmp_path, capsys):
    outcome, fragment = _rows()[row]
    case = CASES[row]
    if outcome == "accepted":  # and the map stays finite and normalised
        state = case(tmp_path).state
        assert np.all(np.isfinite(state)) and np.all(state >= 0)
        np.testing.assert_allclose(state.sum(axis=(0, 1), dtype=np.float64), 1.0, atol=1e-4)
        return
    if outcome == "exit 2":
        assert case(tmp_path) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and err.startswith("bvm ") and "Traceback" not in err, err
        assert fragment in err, err
        return
    expected = getattr(builtins, outcome)
    with pytest.raises(expected) as exc:
        case(tmp_path)
    assert fragment is not None and fragment in str(exc.value), str(exc.value)
    json.dumps(str(exc.value))  # a plain message
