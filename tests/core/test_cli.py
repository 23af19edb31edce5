import json
import shutil

from mmhub.cli import main


def test_info_json_and_listing(mountaincar_dataset, capsys):
    assert main(["info", str(mountaincar_dataset), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["fps"] == 20 and info["episodes"] == 4 and info["suite"] == "mountaincar"
    assert info["features"]["observation.images.overview"] == {"dtype": "video", "shape": [96, 144, 3]}
    assert main(["suites"]) == 0 and "mountaincar" in capsys.readouterr().out
    assert main(["policies"]) == 0 and "bc" in capsys.readouterr().out


def test_bad_inputs_get_clear_errors(tmp_path, capsys):
    assert main(["collect", "marsrover", "--episodes", "1", "--root", str(tmp_path / "x")]) == 2
    error = capsys.readouterr().err
    assert "unknown suite 'marsrover'; known: " in error and "mountaincar" in error
    assert main(["train", "bc", "--dataset", str(tmp_path / "missing"), "--out", str(tmp_path / "r")]) == 2
    assert "not found" in capsys.readouterr().err
    assert main(["eval", str(tmp_path), "--env", "mountaincar", "--out", str(tmp_path / "e")]) == 2
    assert "config.json is missing" in capsys.readouterr().err
    disturbed = [
        "eval",
        str(tmp_path),
        "--env",
        "insertion",
        "--disturb",
        "hold@60",
        "--out",
        str(tmp_path / "d"),
    ]
    assert main(disturbed) == 2
    assert "'hold@60' must read KIND@STEP:DURATION" in capsys.readouterr().err
    assert not (tmp_path / "d").exists(), "a refused evaluation writes nothing"


def test_validate_flags_a_damaged_dataset(mountaincar_dataset, tmp_path, capsys):
    assert main(["validate", str(mountaincar_dataset)]) == 0
    damaged = tmp_path / "damaged"
    shutil.copytree(mountaincar_dataset, damaged)
    data = sorted((damaged / "data").rglob("*.parquet"))
    data[-1].write_bytes(data[-1].read_bytes()[:50])
    try:
        main(["validate", str(damaged)])
    except SystemExit as exit_:
        assert "unreadable parquet" in str(exit_.code) and data[-1].name in str(exit_.code)
    else:
        raise AssertionError("validate accepted a truncated data file")
