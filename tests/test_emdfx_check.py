"""emdfx check: hardware versus integer model from the command line (small sizes)."""

import dataclasses

import numpy as np
import pytest

import fixedpoint
import pipelines
from emdfx.cli import main


def last_line(capsys):
    out = capsys.readouterr().out
    return out, out.strip().splitlines()[-1]


def test_stimulus_is_bit_exact_with_stalls(capsys):
    rc = main(["check", "pixel-emd", "--stimulus", "moving_bar", "--width", "8", "--height", "6",
               "--frames", "4", "--stall", "0.3", "--seed", "2"])
    out, last = last_line(capsys)
    assert rc == 0 and last == "mismatches: 0"
    assert "3 of 3 output frames" in out          # neighbourhood 26: N - 1 frames
    for name in ("mask", "dh", "dv", "c", "d"):
        assert f"  {name}: 0 mismatches of {3 * 6 * 8}" in out


def test_input_clip_is_cropped_and_config_read(tmp_path, capsys):
    rng = np.random.default_rng(0)
    clip = rng.integers(0, 256, (7, 9, 11), dtype=np.uint8)
    np.save(tmp_path / "clip.npy", clip)
    cfg = fixedpoint.PixelEMDConfig.default().replace_params(neighborhood=8, filters="recursive")
    cfg = cfg.replace_format("d", rounding="half_even")
    cfg.to_toml(tmp_path / "cfg.toml")
    vcd = tmp_path / "run.vcd"
    rc = main(["check", "pixel-emd", str(tmp_path / "clip.npy"), "--width", "6", "--height", "5",
               "--frames", "3", "--config", str(tmp_path / "cfg.toml"), "--vcd", str(vcd)])
    out, last = last_line(capsys)
    assert rc == 0 and last == "mismatches: 0"
    assert "6x5, 3 frames" in out and "3 of 3 output frames" in out
    text = vcd.read_text()
    assert "$timescale" in text and "$enddefinitions" in text and "o__valid" in text


def test_mismatch_is_reported_and_exit_1(monkeypatch, capsys):
    real = fixedpoint.pixel_emd

    def off_by_one(frames, config):
        result = real(frames, config)
        result.d[1, 2, 3] += 1
        result.mask[0, 0, 0] ^= 1
        return result

    monkeypatch.setitem(pipelines.PIPELINES, "pixel-emd",
                        dataclasses.replace(pipelines.PIXEL_EMD, int_model=off_by_one))
    rc = main(["check", "pixel-emd", "--stimulus", "panning_texture", "--width", "6", "--height", "4",
               "--frames", "3"])
    out, last = last_line(capsys)
    assert rc == 1 and last == "mismatches: 2"
    assert "  d: 1 mismatches" in out and "  mask: 1 mismatches" in out
    assert "mask[t=0, y=0, x=0]" in out and "d[t=1, y=2, x=3]" in out


@pytest.mark.parametrize("argv, message", [
    (["check", "pixel-emd"], "either INPUT or --stimulus"),
    (["check", "pixel-emd", "--stimulus", "moving_bar", "--frames", "0"], "--frames"),
    (["check", "pixel-emd", "--stimulus", "moving_bar", "--stall", "1.5"], "--stall"),
    (["check", "pixel-emd", "--stimulus", "moving_bar", "--width", "1"], "--width"),
    (["check", "pixel-emd", "missing.npy"], "missing.npy"),
])
def test_bad_arguments_exit_2(argv, message, capsys):
    assert main(argv) == 2
    assert message in capsys.readouterr().err


# --- estmd (appended with the ESTMD top level) --------------------------------------------------

@pytest.mark.slow   # about 30 s in the Amaranth simulator
def test_estmd_stimulus_is_bit_exact_with_stalls(capsys):
    rc = main(["check", "estmd", "--stimulus", "small_target", "--width", "10", "--height", "8",
               "--frames", "4", "--stall", "0.3", "--seed", "1"])
    out, last = last_line(capsys)
    assert rc == 0 and last == "mismatches: 0"
    assert "4 of 4 output frames" in out          # the ESTMD emits frame t during frame t
    for name in ("output", "lmc", "li_on", "li_off"):
        assert f"  {name}: 0 mismatches of {4 * 8 * 10}" in out


def test_estmd_config_with_subsampling_and_mismatch_exit_1(tmp_path, monkeypatch, capsys):
    import golden
    cfg = fixedpoint.ESTMDConfig.default(golden.ESTMDParams(subsample=2, polarity="both"))
    cfg.to_toml(tmp_path / "cfg.toml")
    real = fixedpoint.estmd

    def off_by_one(frames, config):
        result = real(frames, config)
        result.output[2, 1, 3] += 1
        return result

    monkeypatch.setitem(pipelines.PIPELINES, "estmd", dataclasses.replace(pipelines.ESTMD, int_model=off_by_one))
    rc = main(["check", "estmd", "--stimulus", "panning_texture", "--width", "12", "--height", "8",
               "--frames", "3", "--config", str(tmp_path / "cfg.toml")])
    out, last = last_line(capsys)
    assert rc == 1 and last == "mismatches: 1"
    assert "  output: 1 mismatches of 72" in out and "output[t=2, y=1, x=3]" in out   # 6 x 4 receptors
    assert "  lmc: 0 mismatches" in out


def test_estmd_too_few_receptors_exit_2(tmp_path, capsys):
    import golden
    fixedpoint.ESTMDConfig.default(golden.ESTMDParams(subsample=2)).to_toml(tmp_path / "k2.toml")
    argv = ["check", "estmd", "--stimulus", "moving_bar", "--width", "3", "--config", str(tmp_path / "k2.toml")]
    assert main(argv) == 2
    assert "subsample=2 needs a frame at least 4x2 pixels (2 receptors wide" in capsys.readouterr().err
