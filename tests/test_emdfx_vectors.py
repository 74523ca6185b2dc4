"""emdfx vectors / emdfx check --backend verilator from the command line."""

import json

import pytest

from emdfx.cli import main


def test_vectors_command_writes_a_verifiable_folder(tmp_path, capsys):
    out = tmp_path / "v"
    assert main(["vectors", "pixel-emd", "--stimulus", "moving_bar", "--width", "10", "--height", "6",
                 "--frames", "3", "--stall", "0.2", "--seed", "5", "--out", str(out)]) == 0
    m = json.loads((out / "manifest.json").read_text())
    assert m["source"] == "moving_bar" and m["input"]["frames"] == 3 and m["testbench"]["seed"] == 5
    assert "wrote" in capsys.readouterr().out
    assert main(["verify", str(out)]) == 0


def test_vectors_bad_arguments(tmp_path, capsys):
    assert main(["vectors", "estmd", "--out", str(tmp_path / "x")]) == 2   # neither INPUT nor --stimulus
    assert main(["vectors", "estmd", "--stimulus", "moving_bar", "--stall", "1.5", "--out", str(tmp_path / "x")]) == 2
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize("pipeline", ["pixel-emd"])
def test_check_with_the_verilator_backend(pipeline, capsys):
    code = main(["check", pipeline, "--stimulus", "moving_bar", "--width", "10", "--height", "6", "--frames", "3",
                 "--backend", "verilator", "--stall", "0.3", "--seed", "2"])
    out = capsys.readouterr().out
    assert code == 0, out
    assert "PASS" in out and out.rstrip().splitlines()[-1] == "mismatches: 0"
