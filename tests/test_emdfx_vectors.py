"""emdfx vectors / emdfx check --backend verilator from the command line."""

import json

import numpy as np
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


def test_vectors_of_an_input_clip_default_to_its_own_size_and_frames(tmp_path, capsys):
    # A 480x270 clip used to be cropped silently to 16x12 (the old --width/--height defaults).
    clip = np.random.default_rng(0).integers(0, 256, (3, 14, 20), dtype=np.uint8)
    np.save(tmp_path / "clip.npy", clip)
    out = tmp_path / "whole"
    assert main(["vectors", "pixel-emd", str(tmp_path / "clip.npy"), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    m = json.loads((out / "manifest.json").read_text())
    assert m["input"] == {"width": 20, "height": 14, "frames": 3, "beats": 3 * 14 * 20}
    assert np.array_equal(np.load(out / "vectors.npz")["frames"], clip)
    assert "20x14, 3 frames (the whole clip)" in text
    # Simulation time from the measured rates: 840 pixels, 3 flushes of beats.
    line = next(t for t in text.splitlines() if t.startswith("simulation:"))
    assert line.startswith(f"simulation: 840 input pixels, {840 + 3 * m['flush']} beats; about < 1 s to < 1 s in Verilator")
    # The crop only when asked for.
    assert main(["vectors", "pixel-emd", str(tmp_path / "clip.npy"), "--width", "8", "--frames", "2",
                 "--out", str(tmp_path / "crop")]) == 0
    assert "8x14, 2 frames (cropped)" in capsys.readouterr().out
    m = json.loads((tmp_path / "crop" / "manifest.json").read_text())
    assert (m["input"]["width"], m["input"]["height"], m["input"]["frames"]) == (8, 14, 2)
    assert np.array_equal(np.load(tmp_path / "crop" / "vectors.npz")["frames"], clip[:2, :, :8])
    # A crop larger than the clip is an error, not a silent shrink.
    assert main(["vectors", "pixel-emd", str(tmp_path / "clip.npy"), "--height", "15", "--out", str(tmp_path / "x")]) == 2
    assert "--height 15" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_simulation_estimate_of_a_full_size_clip():
    from emdfx.commands.vectors import simulation_estimate
    # 480 x 270 x 100 frames: 12.96 M pixels; 4.3-6.5 s in Verilator, 22 min-3.6 h in Amaranth.
    line = simulation_estimate(12_960_000, 100 * 1010)
    assert line == ("simulation: 12960000 input pixels, 13061000 beats; about 4 s to 6 s in Verilator "
                    "(after a 20-40 s build), 22 min to 3.6 h in the Amaranth simulator")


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
    # dut.v itself: at this size the pixelEMD's stores are one memory each, so no dut_cosim.v
    assert "verilator: simulated dut.v, build " in out
