# amaranth: UnusedElaboratable=no
"""The pixelEMD and the ESTMD side by side (pipelines.PIXEL_EMD_AND_ESTMD): its vector folder holds
both output streams, each equal to its integer model; the exported testbench checks both in
Verilator (with pauses on each output) and the cocotb bench runs every test on both streams."""

import json
import os
import re
import shutil
import subprocess
import sys

import numpy as np
import pytest

import fixedpoint
import pipelines
from testvectors import export, stimuli, vectors
from testvectors.verilator import run_verilator

NAME = pipelines.PIXEL_EMD_AND_ESTMD.name
T, H, W = 4, 10, 14


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    out = tmp_path_factory.mktemp("both") / "vec"
    frames = stimuli.make("small_target", T=T, H=H, W=W).frames
    vectors.write_vectors(out, NAME, frames, seed=2)
    return out, frames


def _field(words, f):
    raw = np.array([(w >> f["lsb"]) & ((1 << f["width"]) - 1) for w in words], dtype=np.int64)
    return np.where(f["signed"] & (raw >> (f["width"] - 1) == 1), raw - (1 << f["width"]), raw)


def test_folder_has_both_streams_equal_to_their_integer_models(folder):
    out, frames = folder
    m = json.loads((out / "manifest.json").read_text())
    assert m["pipeline"] == NAME and "output" not in m
    assert [(s["key"], s["pipeline"], s["port"], s["expected"], s["config"]) for s in m["streams"]] == [
        ("emd", "pixel-emd", "m_axis_emd", "expected_emd", "config_emd.toml"),
        ("stmd", "estmd", "m_axis_stmd", "expected_stmd", "config_stmd.toml")]
    assert sorted(m["files"]) == sorted(set(os.listdir(out)) - {"manifest.json"})
    models = {"emd": fixedpoint.pixel_emd(frames, fixedpoint.PixelEMDConfig.default()),
              "stmd": fixedpoint.estmd(frames, fixedpoint.ESTMDConfig.default())}
    for s in m["streams"]:
        words = export.read_hex(out / f"{s['expected']}.hex")
        assert len(words) == s["beats"] == s["frames"] * s["width"] * s["height"]
        result = models[s["key"]]
        for f in s["packing"]["fields"]:    # decoded by hand from the manifest's packing
            want = np.asarray(getattr(result, f["name"]))[:s["frames"]].reshape(-1)
            np.testing.assert_array_equal(_field(words, f), want, err_msg=f"{s['key']}.{f['name']}")
        # tuser on the first beat of each frame, tlast at each line end
        p = s["packing"]
        k = np.arange(len(words))
        assert [(w >> p["tuser_bit"]) & 1 for w in words] == list((k % (s["width"] * s["height"]) == 0).astype(int))
        assert [(w >> p["tlast_bit"]) & 1 for w in words] == list((k % s["width"] == s["width"] - 1).astype(int))
    # The pixelEMD (neighbourhood 26) gives one output frame fewer than the ESTMD.
    assert [s["frames"] for s in m["streams"]] == [T - 1, T]
    text = (out / "dut.v").read_text()
    for port in ("m_axis_emd_tdata", "m_axis_stmd_tdata", "m_axis_emd_tready", "m_axis_stmd_tready", "status_emd",
                 "status_stmd", "overflow_emd", "overflow_stmd", "s_axis_tdata"):
        assert re.search(rf"\b{port}\b", text), port
    assert fixedpoint.ESTMDConfig.from_toml(out / "config_stmd.toml") == fixedpoint.ESTMDConfig.default()
    assert vectors.verify(out) == []
    assert vectors.rebuild(out) == []


def test_verify_names_a_tampered_stream(folder, tmp_path):
    bad = shutil.copytree(folder[0], tmp_path / "bad")
    m = json.loads((bad / "manifest.json").read_text())
    m["streams"][1]["width"] += 1
    (bad / "manifest.json").write_text(json.dumps(m))
    problems = vectors.verify(bad)
    assert len(problems) == 1 and "streams" in problems[0], problems


def test_cli_exports_the_combined_design(tmp_path, capsys):
    from emdfx.cli import main
    assert main(["vectors", NAME, "--stimulus", "small_target", "--width", "12", "--height", "8", "--frames", "3",
                 "--out", str(tmp_path / "v")]) == 0
    text = capsys.readouterr().out
    assert "emd: 2 output frames of 12x8" in text and "stmd: 3 output frames of 12x8" in text
    assert main(["verify", str(tmp_path / "v"), "--rebuild"]) == 0
    assert main(["vectors", NAME, "--config", "x.toml", "--stimulus", "small_target", "--out",
                 str(tmp_path / "w")]) == 2


@pytest.fixture(scope="module")
def built(folder):
    run = run_verilator(folder[0])
    assert run.passed, run.output[-3000:]
    return folder[0], run


def test_verilator_passes_on_both_streams(built):
    out, run = built
    m = json.loads((out / "manifest.json").read_text())
    n = sum(s["beats"] for s in m["streams"])
    assert run.passed and run.mismatches == 0 and f"PASS: {n} output beats bit-exact" in run.output


@pytest.mark.parametrize("stall, seed", [(0.3, 1), (0.6, 5)])
def test_verilator_passes_with_pauses_on_each_output(built, stall, seed):
    out, plain = built
    run = run_verilator(out, stall=stall, seed=seed)
    assert run.passed and run.mismatches == 0, run.output[-2000:]
    cycles = lambda r: int(r.output.split(" cycles")[0].rsplit(" ", 1)[1])  # noqa: E731
    assert cycles(run) > cycles(plain) * (1 + stall / 2)


def test_each_output_has_its_own_back_pressure(built):
    tb = (built[0] / "tb.v").read_text()
    assert "lfsr_out_emd <= xorshift(lfsr_out_emd);" in tb and "lfsr_out_stmd <= xorshift(lfsr_out_stmd);" in tb
    assert "m_ready_emd <= (lfsr_out_emd[15:0]" in tb and "m_ready_stmd <= (lfsr_out_stmd[15:0]" in tb
    seeds = re.findall(r"lfsr_out_(\w+) = xorshift\(lfsr_in \^ 32'h([0-9A-F]+)\);", tb)
    assert len(seeds) == 2 and seeds[0][1] != seeds[1][1]


def test_wrong_word_of_one_stream_fails_at_its_location(built, tmp_path):
    bad = shutil.copytree(built[0], tmp_path / "bad")
    m = json.loads((bad / "manifest.json").read_text())
    s = m["streams"][1]
    path = bad / "expected_stmd.hex"
    lines = path.read_text().splitlines()
    body = [k for k, line in enumerate(lines) if not line.startswith("//")]
    t, y, x = 2, 4, 6
    k = body[t * s["width"] * s["height"] + y * s["width"] + x]
    lines[k] = format(int(lines[k], 16) ^ 1, f"0{len(lines[k])}x")
    path.write_text("\n".join(lines) + "\n")
    run = run_verilator(bad)
    assert not run.passed and run.mismatches == 1, run.output[-2000:]
    assert run.mismatch_lines and run.mismatch_lines[0].startswith("MISMATCH stmd frame 2 row 4 col 6")
    assert run.locations == [(t, y, x)]


TESTS = ("stream_bit_exact", "reset_mid_stream", "short_line_fault", "long_line_fault", "short_frame_fault",
         "long_frame_fault", "sof_mid_line_fault", "reset_after_fault")


@pytest.mark.slow
def test_cocotb_testbench_passes_on_both_streams(tmp_path):
    # Every test of test_dut.py, framing faults included, on both streams with their own pauses.
    out = tmp_path / "both"
    vectors.write_vectors(out, NAME, stimuli.make("small_target", T=4, H=12, W=16).frames, seed=3)
    env = dict(os.environ)
    env["PATH"] = os.path.dirname(sys.executable) + os.pathsep + env.get("PATH", "")
    p = subprocess.run([sys.executable, "run_cocotb.py"], cwd=out, env=env, capture_output=True, text=True,
                       timeout=2400)
    text = p.stdout + p.stderr
    assert p.returncode == 0, text[-4000:]
    assert f"PASS: {len(TESTS)} of {len(TESTS)} cocotb tests passed" in text
    for test in TESTS:
        assert re.search(rf"test_dut\.{test}\s+PASS", text), text[-4000:]
    assert vectors.verify(out) == []


def test_combined_export_is_lint_clean(folder):
    # The same width rules as the single pipelines (testvectors.rtlil_widen): zero warnings at
    # Verilator's default level and no lint comment.
    from tests.test_testvectors_verilator import lint_warnings

    out, _ = folder
    assert "lint_off" not in (out / "dut.v").read_text()
    assert lint_warnings(out / "dut.v", "emdfx_pixel_emd_estmd") == []
