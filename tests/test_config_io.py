"""The one checked config reader (bvm._config_io) and the configs that read through it (issue 15, item 8)."""

from __future__ import annotations

import json

import pytest

from bvm.exploration import ExplorationConfig
from bvm.experiment import ExperimentConfig
from bvm.filter import FilterConfig
from bvm.grid import GridSpec
from bvm.loop import LoopConfig
from bvm.viz import VizConfig

#: Every config that reads through checked_kwargs, with a default instance.
CONFIGS = [GridSpec(), FilterConfig(), ExperimentConfig(), LoopConfig(), ExplorationConfig(), VizConfig()]


@pytest.mark.parametrize("cfg", CONFIGS, ids=lambda c: type(c).__name__)
def test_round_trip_through_json(cfg):
    assert type(cfg).from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg


@pytest.mark.parametrize("cfg", CONFIGS, ids=lambda c: type(c).__name__)
def test_unknown_keys_are_named(cfg):
    # Before: GridSpec.from_dict dropped unknown keys silently.
    with pytest.raises(ValueError, match=rf"unknown {type(cfg).__name__} keys \['colour'\]; allowed:"):
        type(cfg).from_dict({**cfg.to_dict(), "colour": "red"})


@pytest.mark.parametrize("cfg", CONFIGS, ids=lambda c: type(c).__name__)
def test_a_non_table_is_refused(cfg):
    with pytest.raises(ValueError, match="must be read from a table"):
        type(cfg).from_dict([1, 2])


def test_grid_spec_from_dict_names_missing_and_mistyped_keys():
    # Before: a missing key raised a bare KeyError; "10" was turned into 10 silently.
    assert GridSpec.from_dict({"n_rho": 4}) == GridSpec(n_rho=4)  # the rest take their defaults
    with pytest.raises(ValueError, match=r"GridSpec\.n_rho must be an integer, got '10' \(str\)"):
        GridSpec.from_dict({"n_rho": "10"})
    with pytest.raises(ValueError, match=r"GridSpec\.n_rho must be an integer, got 2\.5"):
        GridSpec.from_dict({"n_rho": 2.5})
    with pytest.raises(ValueError, match=r"GridSpec\.theta_range_deg must hold 2 items"):
        GridSpec.from_dict({"theta_range_deg": [-180.0, 0.0, 180.0]})
    with pytest.raises(ValueError, match=r"GridSpec\.theta_range_deg\[1\] must be a number"):
        GridSpec.from_dict({"theta_range_deg": [-180.0, "180"]})


@pytest.mark.parametrize("value", ["false", "true", 0, 1, None])
def test_booleans_are_strict(value):
    # Before (AuditionConfig): the string "false" was read as True.
    with pytest.raises(ValueError, match=r"ExperimentConfig\.egomotion must be true or false"):
        ExperimentConfig.from_dict({"egomotion": value})
    assert ExperimentConfig.from_dict({"egomotion": False}).egomotion is False


def test_nested_configs_and_optional_fields():
    cfg = ExperimentConfig.from_dict({"grid": {"n_rho": 4}, "image_width_px": None, "image_height_px": None,
                                      "snapshot_times_s": [1, 2.5]})
    assert cfg.grid == GridSpec(n_rho=4) and cfg.image_width_px is None and cfg.snapshot_times_s == (1.0, 2.5)
    with pytest.raises(ValueError, match=r"ExperimentConfig\.grid must be a table of GridSpec keys"):
        ExperimentConfig.from_dict({"grid": 3})
    with pytest.raises(ValueError, match=r"unknown GridSpec keys \['colour'\]"):
        ExperimentConfig.from_dict({"grid": {"colour": 1}})
    with pytest.raises(ValueError, match=r"ExperimentConfig\.image_width_px must be int or null"):
        ExperimentConfig.from_dict({"image_width_px": "wide"})
    with pytest.raises(ValueError, match=r"ExperimentConfig\.scenario must be a string"):
        ExperimentConfig.from_dict({"scenario": 3})
    with pytest.raises(ValueError, match=r"FilterConfig\.eps must be a number"):
        FilterConfig.from_dict({"eps": "0.1"})


def test_grid_too_big_to_allocate_is_refused_with_its_sizes():
    # Before: GridSpec(d_phi_deg=1e-7) was accepted and BVM then raised MemoryError.
    with pytest.raises(ValueError, match=r"10 x 360 x 1,800,000,000 = 6,480,000,000,000 cells is too big: "
                                         r"a BVM on it needs 1,013,875\.0 GiB; the limit is 32,400,000 cells"):
        GridSpec(d_phi_deg=1e-7)
    assert GridSpec(n_rho=1000).n_cells == 32_400_000  # exactly the limit: accepted (no allocation)
    with pytest.raises(ValueError, match="1001 x 360 x 90"):
        GridSpec(n_rho=1001)
