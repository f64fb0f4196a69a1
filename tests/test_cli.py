"""The ``bvm`` command line: bad input gives one clear line and exit status 2."""

import json

import pytest

from bvm.cli import main


def test_grid_command_prints_the_cell_count_comparison(capsys):
    assert main(["grid"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["shape"] == [10, 360, 90] and out["cartesian_bounding_cube"] == 1_937_500


@pytest.mark.parametrize(
    "argv, message",
    [
        (["run", "no_such_scenario", "--out", "{tmp}/a"], "no shipped scenario"),
        (["run", "single_speaker", "--duration", "0", "--out", "{tmp}/b"], "--duration: must be in (0, 3600]"),
        (["run", "single_speaker", "--duration", "-1", "--out", "{tmp}/c"], "--duration: must be in (0, 3600]"),
        (["run", "{tmp}/bad.toml", "--out", "{tmp}/d"], "not valid TOML"),
        (["run", "single_speaker", "--out", "{tmp}/full"], "--overwrite"),
        (["grid", "--rho-min", "3", "--rho-max", "2"], "must exceed rho_min"),
        (["run", "single_speaker", "--modality", "audio", "--adapt-audio", "--out", "{tmp}/e"], "needs modality 'fused'"),
        (["run", "single_speaker", "--ears", "kemar", "--out", "{tmp}/f"], "invalid choice: 'kemar'"),
        (["run", "single_speaker", "--room-rt60", "-0.2", "--out", "{tmp}/g"], "room_rt60_s must be"),
        (["run", "single_speaker", "--room-rt60", "9", "--out", "{tmp}/h"], "room_rt60_s must be"),
        (["run", "single_speaker", "--label-seed", "angle", "--out", "{tmp}/i"], "only applies with --adapt-audio"),
        (["run", "single_speaker", "--adapt-audio", "--label-seed", "nearest", "--out", "{tmp}/j"],
         "invalid choice: 'nearest'"),
    ],
)
def test_bad_input_is_one_clear_error(argv, message, tmp_path, capsys):
    (tmp_path / "bad.toml").write_text("name = [unclosed\n")
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("keep")
    assert main([a.replace("{tmp}", str(tmp_path)) for a in argv]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


def test_unknown_modality_is_refused_by_the_parser(tmp_path, capsys):
    assert main(["run", "single_speaker", "--modality", "smell", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("bvm run: error: argument --modality") and len(err.strip().splitlines()) == 1


def test_run_with_the_printed_equations_saves_them(tmp_path):
    out = tmp_path / "printed"
    argv = ["run", "single_speaker", "--modality", "vision", "--equations", "printed", "--duration", "0.2",
            "--width", "64", "--height", "48", "--no-egomotion", "--out", str(out)]
    assert main(argv) == 0
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["experiment"]["equations"] == "printed" and cfg["filter"]["prediction"] == "marginal"
    assert main(["run", "single_speaker", "--equations", "typeset", "--out", str(tmp_path / "x")]) == 2


def test_run_with_a_label_seed_saves_it_with_the_adapter_options(tmp_path):
    out = tmp_path / "seeded"
    argv = ["run", "single_speaker", "--adapt-audio", "--label-seed", "angle_then_depth", "--duration", "0.2",
            "--width", "64", "--height", "48", "--no-egomotion", "--out", str(out)]
    assert main(argv) == 0
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["experiment"]["crossmodal"]["label_seed"] == "angle_then_depth"
