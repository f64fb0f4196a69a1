"""The experiment pipeline: configuration, ground-truth scores and short closed-loop runs."""

import json
import math

import numpy as np
import pytest

from bvm.experiment import ExperimentConfig, comparison_table, run_experiment
from bvm.experiment.metrics import first_fixation_time, in_field_of_view, occupancy_scores
from bvm.geometry import head_rotation
from bvm.grid import GridSpec
from bvm.map import BVM

#: A coarse grid keeps the closed-loop tests fast (the paper grid is exercised by the demo and benchmarks).
SMALL_GRID = GridSpec(n_rho=6, rho_min=1.0, rho_max=2.5, d_theta_deg=4.0, d_phi_deg=6.0)


def small_config(**changes):
    base = dict(grid=SMALL_GRID, image_width_px=96, image_height_px=72, duration_s=1.0, rate_hz=10.0,
                vision_rate_hz=10.0, snapshot_times_s=(0.5,))
    base.update(changes)
    return ExperimentConfig(**base)


@pytest.mark.parametrize(
    "changes, match",
    [
        ({"modality": "smell"}, "modality must be one of"),
        ({"duration_s": 0.0}, "duration_s must be"),
        ({"duration_s": -3.0}, "duration_s must be"),
        ({"rate_hz": float("nan")}, "rate_hz must be"),
        ({"image_width_px": 64, "image_height_px": None}, "both"),
        ({"snapshot_times_s": (-1.0,)}, "snapshot_times_s"),
        ({"viewer_rate_hz": 0.0}, "viewer_rate_hz"),
    ],
)
def test_config_validation(changes, match):
    with pytest.raises((ValueError, TypeError), match=match):
        ExperimentConfig(**changes)


def test_config_round_trip():
    cfg = small_config(modality="vision", seed=7)
    assert ExperimentConfig.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg
    with pytest.raises(ValueError, match="unknown"):
        ExperimentConfig.from_dict({"colour": "red"})


def test_field_of_view():
    hfov, vfov = 60.0, 45.0
    ahead = [0.0, 0.0, 2.0]
    assert in_field_of_view(ahead, np.eye(3), hfov_deg=hfov, vfov_deg=vfov)
    assert not in_field_of_view([0.0, 0.0, -2.0], np.eye(3), hfov_deg=hfov, vfov_deg=vfov)
    # 41 deg to the left is outside a 60 deg view ahead, inside once the head pans there.
    left = [2.0 * math.sin(math.radians(-41)), 0.0, 2.0 * math.cos(math.radians(-41))]
    assert not in_field_of_view(left, np.eye(3), hfov_deg=hfov, vfov_deg=vfov)
    assert in_field_of_view(left, head_rotation(math.radians(-35), 0.0), hfov_deg=hfov, vfov_deg=vfov)
    assert first_fixation_time([0.0, 0.1, 0.2], [False, True, True]) == 0.1
    assert math.isnan(first_fixation_time([0.0, 0.1], [False, False]))


def test_occupancy_scores_known_answer():
    # One column with a surface at cell 2; the map gets the surface, one free cell wrong, one right.
    occ = np.full((4, 1, 1), 0.5)
    truth = np.zeros((4, 1, 1))
    truth[2:, 0, 0] = 1.0
    occ[0, 0, 0], occ[1, 0, 0], occ[2, 0, 0] = 0.2, 0.55, 0.9
    s = occupancy_scores(occ, truth, np.ones((1, 1), dtype=bool))
    assert s["precision"] == 1.0 and s["surface_recall"] == 1.0 and s["free_accuracy"] == 0.5
    # Unobserved columns do not count.
    s = occupancy_scores(occ, truth, np.zeros((1, 1), dtype=bool))
    assert math.isnan(s["precision"]) and math.isnan(s["surface_recall"])
    with pytest.raises(ValueError, match="must be"):
        occupancy_scores(occ, truth[:2], np.ones((1, 1), dtype=bool))


def test_vision_run_writes_results_and_carves_free_space(tmp_path):
    res = run_experiment(small_config(modality="vision", egomotion=False), tmp_path / "vision", figures=False)
    out = res.out_dir
    for name in ("config.json", "diagnostics.csv", "metrics.json", "map.h5", "snapshots.npz"):
        assert (out / name).is_file(), name
    m = json.loads((out / "metrics.json").read_text())
    assert m["steps"] == 10 and not m["interrupted"]
    # The real matcher on rendered images must see surfaces where the truth has them and free space in front.
    occ = m["occupancy_scores"]
    assert occ["free_accuracy"] > 0.8
    # Cells it calls occupied are truly occupied far more often than chance (3x measured; 2x guarded).
    assert occ["precision"] > 2.0 * occ["occupied_base_rate"]
    assert 0.0 < m["exploration_span_final"] < 1.0
    # The saved map is the loop's map.
    loaded = BVM.load(out / "map.h5")
    assert loaded.spec == SMALL_GRID
    rows = (out / "diagnostics.csv").read_text().strip().splitlines()
    assert len(rows) == 11 and "vision" in rows[1]


def test_metrics_show_memory_and_audition_and_the_comparison_table_reads_them(tmp_path):
    res = {m: run_experiment(small_config(modality=m, duration_s=2.0), tmp_path / m, figures=False)
           for m in ("audio", "vision")}
    for r in res.values():
        m = json.loads((r.out_dir / "metrics.json").read_text())
        assert 0.0 <= m["retained_span_final"] <= m["exploration_span_final"] + 1e-9
        assert m["retained_span_final"] == r.diagnostics[-1].retained_span
        bins = m["surface_recall_by_time_since_in_view"]
        assert list(bins) == ["in_view", "0-1s", "1-3s", "3-6s", ">6s"]
        assert sum(b["n_columns"] for b in bins.values()) > 0
        assert m["auditory_scores"]["sources"] == ["speech", "background", "burst"]
        header = (r.out_dir / "diagnostics.csv").read_text().splitlines()[0].split(",")
        assert "retained_span" in header
    assert res["vision"].metrics["surface_recall_by_time_since_in_view"]["in_view"]["n_columns"] > 0
    table = comparison_table(res)
    assert table.count("| audio |") == 3 and table.count("| vision |") == 3  # one row in each of the 3 tables
    assert "recall >6s" in table and "burst direction" in table


@pytest.mark.parametrize("equations", ["bvm", "printed"])
def test_equation_sets_reach_every_model_and_are_saved(tmp_path, equations):
    res = run_experiment(small_config(modality="fused", equations=equations, duration_s=0.5), tmp_path / equations,
                         figures=False)
    cfg = json.loads((res.out_dir / "config.json").read_text())
    printed = equations == "printed"
    assert cfg["filter"]["prediction"] == ("marginal" if printed else "joint")
    assert cfg["filter"]["p_still"] == pytest.approx(1.0 / 7.0 if printed else 0.99)
    assert (cfg["vision"]["sigma_reference_m"] is None) == printed
    assert cfg["loop"]["occlusion_prior"] == ("fixed" if printed else "map")
    assert cfg["loop"]["entropy_gaze"] == ("always" if printed else "with_vision")
    assert cfg["audition"]["no_source_density"] == ("broad" if printed else "mixture")
    assert ExperimentConfig.from_dict(cfg["experiment"]) == res.config
    with pytest.raises(ValueError, match="equations must be one of"):
        ExperimentConfig(equations="typeset")


def test_a_reverberant_room_reaches_the_ears_and_is_saved(tmp_path):
    for rt in (0.0, 0.5):
        r = run_experiment(small_config(modality="audio", duration_s=0.5, room_rt60_s=rt), tmp_path / str(rt),
                           figures=False)
        cfg = json.loads((r.out_dir / "config.json").read_text())
        # "sim" is the simulator's own config as it ran
        assert cfg["sim"]["ears"]["rt60_s"] == rt and cfg["experiment"]["room_rt60_s"] == rt


def test_existing_output_folder_is_refused(tmp_path):
    (tmp_path / "x").mkdir()
    (tmp_path / "x" / "keep.txt").write_text("do not delete")
    with pytest.raises(FileExistsError, match="--overwrite"):
        run_experiment(small_config(modality="vision"), tmp_path / "x", figures=False)
    assert (tmp_path / "x" / "keep.txt").read_text() == "do not delete"


def test_run_exports_a_readable_rerun_recording(tmp_path):
    from bvm.viewer import ENTITY_HEAD, read_rerun

    res = run_experiment(small_config(modality="vision", egomotion=False, viewer_rate_hz=5.0), tmp_path / "v",
                         figures=False)
    entities = read_rerun(res.out_dir / "run.rrd")
    # One viewer frame every 2 steps of the 10 Hz loop over 1 s: steps 0, 2, 4, 6, 8.
    assert entities[ENTITY_HEAD].steps == (0, 1, 2, 3, 4)
    assert any("left" in name for name in entities)


def test_ctrl_c_saves_what_was_computed(tmp_path):
    def interrupt_at_step_4(done, total):
        if done == 4:
            raise KeyboardInterrupt

    res = run_experiment(small_config(modality="vision", egomotion=False), tmp_path / "ctrl_c",
                         progress=interrupt_at_step_4, figures=False)
    assert res.interrupted and len(res.diagnostics) == 4
    m = json.loads((res.out_dir / "metrics.json").read_text())
    assert m["interrupted"] is True and m["steps"] == 4
    assert (res.out_dir / "map.h5").is_file()
    assert len((res.out_dir / "diagnostics.csv").read_text().strip().splitlines()) == 5
