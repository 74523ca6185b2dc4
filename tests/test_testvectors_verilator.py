"""Co-simulation: exported folders pass in Verilator (and Icarus when present), fail with the right location."""

import json
import re
import shutil
import subprocess
import time

import pytest

from testvectors import export, sim_netlist, stimuli, vectors
from testvectors.verilator import COSIM_FILE, SCRIPT, build_phase, find_verilator, run_verilator, unguarded_array_reads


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


def test_the_default_simulates_dut_cosim_v_and_dut_v_passes_too(built, tmp_path):
    # The co-simulation's design (one memory per frame store, vectors.COSIM_FILE) is what the
    # default build simulates; dut.v itself, the deliverable with the banked stores of
    # synthesis, passes with the same cycles. The ESTMD's stores are wider than a block-RAM word,
    # so its dut_cosim.v differs at every size; the pixelEMD's are not (no dut_cosim.v here).
    folder, run = built["estmd"]
    assert run.netlist == COSIM_FILE and (folder / COSIM_FILE).read_bytes() != (folder / "dut.v").read_bytes()
    assert not (built["pixel-emd"][0] / COSIM_FILE).exists() and built["pixel-emd"][1].netlist == "dut.v"
    assert vectors.verify(folder) == [] and COSIM_FILE in json.loads((folder / "manifest.json").read_text())["files"]
    copy = shutil.copytree(folder, tmp_path / "dut", copy_function=shutil.copy2)
    deliverable = run_verilator(copy, netlist="dut")
    assert deliverable.passed and deliverable.netlist == "dut.v", deliverable.output[-2000:]
    assert _cycles(deliverable) == _cycles(run)
    # the simulation netlist is made from dut_cosim.v and names it
    assert sim_netlist.write_sim_netlist(copy) and sim_netlist.is_current(copy)
    assert (copy / sim_netlist.SIM_FILE).read_text().startswith(
        sim_netlist.header((copy / COSIM_FILE).read_bytes(), COSIM_FILE))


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


def test_built_without_timing_and_run_on_one_thread(built):
    # The properties the co-simulation speed rests on (testvectors.verilator): the clock comes from
    # the script's C++ main, so the model has no timing scheduler, and the run uses one thread.
    for folder, run in built.values():
        assert (folder / "obj_dir" / "tb_main.cpp").is_file()
        assert re.search(r"^VM_TIMING = 0$", (folder / "obj_dir" / "Vtb_classes.mk").read_text(), re.M)
        assert re.search(r"^- Verilator: cpu [0-9.]+ s on 1 threads", run.output, re.M), run.output[-500:]


def test_binary_image_of_the_wrong_size_falls_back_to_the_hex_file(built, tmp_path):
    folder = shutil.copytree(built["estmd"][0], tmp_path / "short", copy_function=shutil.copy2)
    path = folder / "stimulus.bin"
    raw = path.read_bytes()
    path.write_bytes(raw[:-1])   # not a whole number of words: $fread's count rejects it
    run = run_verilator(folder)
    assert run.passed and run.mismatches == 0, run.output[-2000:]


def test_binary_image_is_what_the_testbench_reads(built, tmp_path):
    # A blanked stimulus image fails the run: the .bin is read, not the .hex (which holds the
    # right pixels).
    folder = shutil.copytree(built["pixel-emd"][0], tmp_path / "fread", copy_function=shutil.copy2)
    raw = bytearray((folder / "stimulus.bin").read_bytes())
    raw[1::2] = bytes(len(raw) // 2)             # every tdata 0 (the low byte of the MSB-first words)
    (folder / "stimulus.bin").write_bytes(bytes(raw))
    assert not run_verilator(folder).passed


def test_the_loader_reads_every_byte_of_wide_words(built, tmp_path):
    # The pixelEMD's expected words are 82 bits (11 bytes, two 32-bit words and a third of 18 bits
    # in Verilator): the first beat's tuser, bit 80, is in the first byte of the image. Flipped
    # in the .bin alone, the run fails at that beat: the loader put the top byte where it belongs.
    folder = shutil.copytree(built["pixel-emd"][0], tmp_path / "wide", copy_function=shutil.copy2)
    raw = bytearray((folder / "expected.bin").read_bytes())
    assert len(raw) == len(export.read_hex(folder / "expected.hex")) * 11
    raw[0] ^= 0x01
    (folder / "expected.bin").write_bytes(bytes(raw))
    run = run_verilator(folder)
    assert not run.passed and run.mismatches == 1 and run.locations == [(0, 0, 0)], run.output[-2000:]


def test_array_reads_stay_behind_their_bound_checks(built):
    # dut.v's reads stay guarded as Verilator writes them; tb.v keeps its stimulus index in range
    # (at 480x270 the masked read of stim[] ran up to 23 KB past it). The simulation netlist's
    # case: tests/test_testvectors_sim_netlist.py.
    for folder, _ in built.values():
        depths = re.findall(r"VlUnpacked<[^,]+,\s*(\d+)>", (folder / "obj_dir" / "Vtb___024root.h").read_text())
        assert any(int(n) & (int(n) - 1) for n in depths)   # the check has something to check
        assert unguarded_array_reads(folder / "obj_dir") == []


def test_fread_of_the_testbench_before_the_loader_gives_the_same_run(built, tmp_path, monkeypatch):
    # BIN_LOAD=fread (the testbench's $fread, bench_cosim.py's "before"): same beats, same cycles.
    for pipeline in ("pixel-emd", "estmd"):
        folder, plain = built[pipeline]
        copy = shutil.copytree(folder, tmp_path / pipeline, copy_function=shutil.copy2)
        shutil.rmtree(copy / "obj_dir")
        monkeypatch.setenv("BIN_LOAD", "fread")
        run = run_verilator(copy)
        monkeypatch.delenv("BIN_LOAD")
        assert "+define+EMDFX_FREAD" in (copy / "obj_dir" / "Vtb__verFiles.dat").read_text()
        assert run.passed and _cycles(run) == _cycles(plain), run.output[-2000:]


def test_eval_step_gives_the_same_runs_as_the_direct_eval(built, tmp_path, monkeypatch):
    # The default main calls the model's eval function itself (no per-call bookkeeping);
    # EVAL=step builds the loop of Vtb::eval() calls it replaced: the same output, beat for
    # beat, in the same cycles, with and without gaps and back-pressure.
    for pipeline in ("pixel-emd", "estmd"):
        folder, plain = built[pipeline]
        assert "-DEMDFX_EVAL_STEP" not in (folder / "obj_dir.build.log").read_text()
        copy = shutil.copytree(folder, tmp_path / pipeline, copy_function=shutil.copy2)
        shutil.rmtree(copy / "obj_dir")
        monkeypatch.setenv("EVAL", "step")
        step = run_verilator(copy)
        monkeypatch.delenv("EVAL")
        assert "-DEMDFX_EVAL_STEP" in (copy / "obj_dir.build.log").read_text()
        assert step.passed and _cycles(step) == _cycles(plain), step.output[-2000:]
        stalled = [run_verilator(f, stall=0.3, seed=3) for f in (copy, folder)]   # the kept builds
        assert all(r.passed for r in stalled) and _cycles(stalled[0]) == _cycles(stalled[1]) > _cycles(plain)


def test_built_for_this_cpu_and_rebuilt_on_another(built, tmp_path):
    # The default build compiles the model with -march=native when the compiler takes it and
    # records the build machine's CPU in obj_dir/cpu; a folder whose record names another CPU
    # (copied from another machine, obj_dir and all) is rebuilt before it runs.
    folder, plain = built["pixel-emd"]
    record = (folder / "obj_dir" / "cpu").read_text()
    assert record.startswith("native ")
    probe = subprocess.run(["c++", "-O2", "-march=native", "-x", "c++", "-", "-o", str(tmp_path / "probe")],
                           input="int main() { return 0; }\n", text=True, capture_output=True)
    log = (folder / "obj_dir.build.log").read_text()
    assert ("-march=native" in log) == (probe.returncode == 0)
    copy = shutil.copytree(folder, tmp_path / "moved", copy_function=shutil.copy2)
    (copy / "obj_dir" / "cpu").write_text("native another-machine\n")
    (copy / "obj_dir.build.log").write_text("")
    run = run_verilator(copy)
    assert run.passed and _cycles(run) == _cycles(plain), run.output[-2000:]
    assert "Vtb" in (copy / "obj_dir.build.log").read_text()        # it was built again
    assert (copy / "obj_dir" / "cpu").read_text() == record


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


def _cycles(run):
    return int(run.output.split(" cycles")[0].rsplit(" ", 1)[1])


def test_missing_output_beats_time_out_and_fail(built):
    folder, plain = built["estmd"]
    n = len(export.read_hex(folder / "expected.hex"))
    limit = _cycles(plain) // 2   # half-way through the stream
    run = run_verilator(folder, cycles=limit)
    assert not run.passed and run.returncode != 0
    m = re.search(r"^TIMEOUT after (\d+) cycles: (\d+) of (\d+) output beats$", run.output, re.M)
    # The counter has already stepped past the limit when the report is printed.
    assert m and int(m.group(1)) == limit + 1 and int(m.group(3)) == n, run.output
    got = int(m.group(2))
    assert 0 < got < n
    assert f"FAIL: {n - got} mismatches ({got} of {n} output beats received)" in run.output
    assert run.mismatches == n - got and run.mismatch_lines == []


def test_extra_output_beats_fail(built, tmp_path):
    # The testbench expects 3 beats fewer than the DUT sends: truncated expected files and N_OUT.
    folder = shutil.copytree(built["pixel-emd"][0], tmp_path / "extra")
    n = len(export.read_hex(folder / "expected.hex"))
    lines = (folder / "expected.hex").read_text().splitlines()
    (folder / "expected.hex").write_text("\n".join(lines[:-3]) + "\n")
    (folder / "expected.bin").unlink()
    tb = (folder / "tb.v").read_text()
    assert f"parameter N_OUT = {n};" in tb
    (folder / "tb.v").write_text(tb.replace(f"parameter N_OUT = {n};", f"parameter N_OUT = {n - 3};"))
    run = run_verilator(folder)
    assert not run.passed and run.returncode != 0
    assert run.mismatch_lines == [f"MISMATCH extra beat {k}: got {lines[k - n]}" for k in range(n - 3, n)]
    assert f"FAIL: 3 mismatches ({n} of {n - 3} output beats received)" in run.output
    assert run.mismatches == 3 and "TIMEOUT" not in run.output


def test_binary_images_hold_the_hex_words(built):
    for pipeline in built:
        folder = built[pipeline][0]
        for kind in ("stimulus", "expected"):
            words = export.read_hex(folder / f"{kind}.hex")
            raw = (folder / f"{kind}.bin").read_bytes()
            nbytes = len(raw) // len(words)
            assert nbytes * len(words) == len(raw)
            assert [int.from_bytes(raw[k * nbytes:(k + 1) * nbytes], "big") for k in range(len(words))] == words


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
@pytest.mark.parametrize("pipeline, velocity, beats", [
    ("pixel-emd", (0.5, 1.5), 907200),    # 7 output frames of 480 x 270 (neighbourhood 26)
    ("estmd", (1.0, -0.5), 1036800),      # 8 output frames of 480 x 270
])
def test_480x270_clip_bit_exact_in_verilator(tmp_path, pipeline, velocity, beats):
    frames = stimuli.make("panning_texture", T=8, H=270, W=480, velocity=velocity).frames
    t0 = time.perf_counter()
    vectors.write_vectors(tmp_path / "big", pipeline, frames)
    run = run_verilator(tmp_path / "big")
    wall = time.perf_counter() - t0
    assert run.passed and run.mismatches == 0, run.output[-2000:]
    assert f"PASS: {beats} output beats bit-exact" in run.output
    # Speed is the benchmark's business (benchmarks/bench_cosim.py): printed, never asserted.
    print(f"480x270x8 {pipeline}: export+build+run {wall:.1f} s (build {run.build_seconds:.1f} s, "
          f"run {run.run_seconds:.1f} s)")


def _fake_verilator(tmp_path):
    """A stand-in for Verilator whose build cannot finish before a progress line has been printed.

    It writes a compiler line to the build log (as make does), then waits for the file ``go`` that
    the test's progress callback creates, then writes an ``obj_dir/Vtb`` that passes.
    """
    fake = tmp_path / "fake-verilator"
    fake.write_text(
        "#!/bin/sh\n"
        "echo 'c++ -O2 -c -o Vtb__ALL.o Vtb__ALL.cpp'\n"
        "n=0\n"
        "while [ ! -f go ] && [ $n -lt 1200 ]; do sleep 0.05; n=$((n+1)); done\n"
        "printf '#!/bin/sh\\necho PASS: 0 output beats bit-exact\\necho mismatches: 0\\n' > obj_dir/Vtb\n"
        "chmod +x obj_dir/Vtb\n")
    fake.chmod(0o755)
    folder = tmp_path / "vec"
    folder.mkdir()
    (folder / "run_verilator.sh").write_text(SCRIPT)
    for name in ("tb.v", "dut.v"):
        (folder / name).write_text("// stand-in\n")
    return fake, folder


def test_build_prints_progress_while_it_runs(tmp_path, monkeypatch):
    fake, folder = _fake_verilator(tmp_path)
    monkeypatch.setenv("VERILATOR", str(fake))
    lines = []

    def progress(line):
        lines.append(line)
        if "compiling C++" in line:
            (folder / "go").touch()  # only a heartbeat during the build lets the build end

    run = run_verilator(folder, progress=progress, interval=0.05, netlist="dut")
    assert run.passed and run.mismatches == 0, run.output
    assert lines[0] == "building tb.v + dut.v with Verilator"
    beats = [line for line in lines[1:] if "Verilator build" in line]
    assert beats and re.fullmatch(r"\d+ s: Verilator build, compiling C\+\+ \(1 compiler call\)", beats[-1])
    assert (folder / "go").exists()


def test_a_dut_v_yosys_cannot_read_is_built_itself(tmp_path, monkeypatch):
    # No simulation netlist from a dut.v without a module: the build goes on with dut.v (whose
    # errors a real Verilator reports), and the output says why.
    fake, folder = _fake_verilator(tmp_path)
    monkeypatch.setenv("VERILATOR", str(fake))
    (folder / "go").touch()
    lines = []
    run = run_verilator(folder, progress=lines.append, interval=0.05, netlist="sim")
    assert run.passed and run.netlist == "dut.v", run.output
    assert run.output.startswith("simulation netlist not made (dut.v: no module): simulating dut.v\n")
    assert lines[:3] == ["writing the simulation netlist dut_sim.v (Yosys)",
                         "simulation netlist not made (dut.v: no module): simulating dut.v",
                         "building tb.v + dut.v with Verilator"]


def test_build_phase_reads_the_build_log(tmp_path):
    assert build_phase(tmp_path) == "verilating"  # no log yet
    log = tmp_path / "obj_dir.build.log"
    log.write_text("make: Entering directory 'obj_dir'\n")
    assert build_phase(tmp_path) == "verilating"
    log.write_text(log.read_text() + "c++ -c a.cpp\ng++ -c b.cpp\n")
    assert build_phase(tmp_path) == "compiling C++ (2 compiler calls)"
    log.write_text(log.read_text() + "c++    tb_main.o verilated.o Vtb__ALL.a       -o Vtb\n")
    assert build_phase(tmp_path) == "linking"


def lint_warnings(path, module):
    """Verilator ``--lint-only`` at its default level (no -Wall, no -Wno-*): the warning lines."""
    import subprocess
    p = subprocess.run([find_verilator(), "--lint-only", "--top-module", module, str(path)],
                       capture_output=True, text=True, timeout=600)
    lines = [line for line in (p.stderr + p.stdout).splitlines() if line.startswith("%Warning")]
    assert p.returncode == 0 or lines, (p.stderr + p.stdout)[-3000:]
    return lines


@pytest.mark.parametrize("pipeline", ["pixel-emd", "estmd"])
def test_exported_design_is_lint_clean(built, pipeline):
    # Zero warnings from the Verilog itself: no lint comment anywhere in it (the operand widths
    # of Amaranth's backend are fixed by testvectors.rtlil_widen, not switched off).
    folder, _ = built[pipeline]
    text = (folder / "dut.v").read_text()
    assert "lint_off" not in text and "lint_on" not in text and "verilator" not in text
    assert lint_warnings(folder / "dut.v", "emdfx_" + pipeline.replace("-", "_")) == []


def test_scaled_inhibition_export_is_lint_clean(tmp_path):
    from golden import ESTMDParams
    from fixedpoint import ESTMDConfig

    frames = stimuli.make("small_target", T=2, H=10, W=12).frames
    vectors.write_vectors(tmp_path / "s2", "estmd", frames, ESTMDConfig.default(ESTMDParams(li_scale=2)))
    assert "lint_off" not in (tmp_path / "s2" / "dut.v").read_text()
    assert lint_warnings(tmp_path / "s2" / "dut.v", "emdfx_estmd") == []


@pytest.mark.parametrize("pipeline", ["pixel-emd", "estmd"])
def test_external_store_export_passes_with_the_testbench_memory_model(tmp_path, pipeline):
    import json
    frames = stimuli.make("small_target", T=4, H=6, W=8).frames
    folder = tmp_path / "ext"
    vectors.write_vectors(folder, pipeline, frames, stall=0.2, seed=3, external_stores=True)
    m = json.loads((folder / "manifest.json").read_text())
    n_stores = {"pixel-emd": 2, "estmd": 4}[pipeline]
    assert len(m["external_stores"]) == n_stores
    assert all(s["depth"] == 48 for s in m["external_stores"].values())
    text = (folder / "dut.v").read_text()
    for name, store in m["external_stores"].items():
        assert re.search(rf"^\s*output \[\d+:0\] {name}_read_addr;", text, re.M)
        assert re.search(rf"^\s*input \[{store['width'] - 1}:0\] {name}_read_data;", text, re.M)
        assert f"{name}_mem" in (folder / "tb.v").read_text()
    # no on-chip store (hdl.frame_store.BankedFrameStore: memories words_<bank>, words<k>_<bank>) left
    assert not re.search(r" words\d*(_\d+)? \[47:0\];", text)
    assert "lint_off" not in text and lint_warnings(folder / "dut.v", "emdfx_" + pipeline.replace("-", "_")) == []
    assert vectors.verify(folder) == []
    run = run_verilator(folder)
    assert run.passed and run.mismatches == 0, run.output[-3000:]
