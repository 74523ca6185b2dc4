"""Co-simulation: exported folders pass in Verilator (and Icarus when present), fail with the right location."""

import shutil
import time

import numpy as np
import pytest

from testvectors import export, stimuli, vectors
from testvectors.verilator import find_verilator, run_verilator


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """One built folder per pipeline (Verilator builds dominate the cost; runs are milliseconds)."""
    base = tmp_path_factory.mktemp("cosim")
    out = {}
    for pipeline, (T, H, W) in {"pixel-emd": (4, 10, 14), "estmd": (4, 10, 14)}.items():
        frames = stimuli.make("small_target", T=T, H=H, W=W).frames
        folder = base / pipeline
        vectors.write_vectors(folder, pipeline, frames, stall=0.0, seed=1)
        run = run_verilator(folder)
        assert run.passed, run.output[-3000:]
        out[pipeline] = (folder, run)
    return out


def test_verilator_is_found():
    assert find_verilator()


@pytest.mark.parametrize("pipeline", ["pixel-emd", "estmd"])
def test_passes_without_stalls(built, pipeline):
    folder, run = built[pipeline]
    n = len(export.read_hex(folder / "expected.hex"))
    assert run.passed and run.mismatches == 0 and run.returncode == 0
    assert f"PASS: {n} output beats bit-exact" in run.output


@pytest.mark.parametrize("pipeline", ["pixel-emd", "estmd"])
@pytest.mark.parametrize("stall, seed", [(0.3, 1), (0.6, 7)])
def test_passes_with_gaps_and_back_pressure(built, pipeline, stall, seed):
    folder, plain = built[pipeline]
    run = run_verilator(folder, stall=stall, seed=seed)
    assert run.passed and run.mismatches == 0, run.output[-2000:]
    cycles = lambda r: int(r.output.split(" cycles")[0].rsplit(" ", 1)[1])  # noqa: E731
    assert cycles(run) > cycles(plain) * (1 + stall / 2)  # the stalls really happened


def test_wrong_expected_value_fails_at_its_location(built, tmp_path):
    folder = shutil.copytree(built["pixel-emd"][0], tmp_path / "bad")
    path = folder / "expected.hex"
    lines = path.read_text().splitlines()
    body = [k for k, line in enumerate(lines) if not line.startswith("//")]
    W, H = 14, 10
    t, y, x = 1, 3, 5
    k = body[t * W * H + y * W + x]
    lines[k] = format(int(lines[k], 16) ^ (1 << 40), f"0{len(lines[k])}x")  # flip one bit of c
    path.write_text("\n".join(lines) + "\n")
    run = run_verilator(folder)
    assert not run.passed and run.returncode != 0
    assert run.mismatches == 1
    assert run.locations == [(t, y, x)]
    assert "FAIL: 1 mismatches" in run.output


@pytest.mark.skipif(shutil.which("iverilog") is None, reason="Icarus Verilog (iverilog) not installed")
@pytest.mark.parametrize("pipeline", ["pixel-emd", "estmd"])
def test_icarus_passes_the_same_testbench(built, pipeline):
    import subprocess
    folder, _ = built[pipeline]
    p = subprocess.run(["sh", str(folder / "run_iverilog.sh"), "+stall_in=20000", "+stall_out=20000"],
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-2000:]
    assert "PASS" in p.stdout and "mismatches: 0" in p.stdout


@pytest.mark.slow
def test_480x270_clip_bit_exact_in_verilator(tmp_path):
    frames = stimuli.make("panning_texture", T=8, H=270, W=480, velocity=(0.5, 1.5)).frames
    t0 = time.perf_counter()
    vectors.write_vectors(tmp_path / "big", "pixel-emd", frames)
    run = run_verilator(tmp_path / "big")
    wall = time.perf_counter() - t0
    assert run.passed and run.mismatches == 0, run.output[-2000:]
    assert "PASS: 907200 output beats bit-exact" in run.output   # 7 output frames of 480 x 270
    print(f"480x270x8 pixel-emd: export+build+run {wall:.1f} s (build {run.build_seconds:.1f} s, "
          f"run {run.run_seconds:.1f} s)")
    assert wall < 300
