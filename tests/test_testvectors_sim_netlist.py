"""The simulation netlist ``dut_sim.v``: equivalent to ``dut.v`` (Yosys proof), chosen by run_verilator.sh only when current."""

import hashlib
import os
import re
import shutil
import subprocess

import pytest
from amaranth.back import verilog

from testvectors import sim_netlist, stimuli, vectors
from testvectors.export import design_verilog
from testvectors.verilator import find_verilator, run_verilator, unguarded_array_reads

from .test_testvectors_rtlil_widen import Random


def test_header_names_the_sha256_of_dut_v():
    want = hashlib.sha256(b"module a; endmodule\n").hexdigest()
    assert sim_netlist.header("module a; endmodule\n") == f"// emdfx simulation netlist of dut.v sha256 {want}\n"
    assert sim_netlist.header(b"module a; endmodule\n") == sim_netlist.header("module a; endmodule\n")


@pytest.mark.parametrize("seed", [1, 2])
def test_random_designs_keep_their_function(tmp_path, seed):
    gold = design_verilog(Random(seed), "rnd")
    gate = sim_netlist.sim_verilog(gold)
    assert gate.startswith(sim_netlist.header(gold))
    assert gate.count("\nmodule ") == 1 and "module rnd(" in gate
    proof = sim_netlist.prove(gold, gate, "rnd", workdir=tmp_path / "eq")
    assert proof.proven, proof.log
    # every register and output bit paired (40 + 40 outputs of 32 bits at least), and the
    # bits that opt made constant needed the induction
    assert proof.cells >= 80 * 32 and proof.unproven == 0 and proof.by_induction > 0


def test_the_proof_finds_a_changed_simulation_netlist(tmp_path):
    gold = design_verilog(Random(1), "rnd")
    gate = sim_netlist.sim_verilog(gold)
    mutant, n = re.subn(r"(assign [^\n]*\$signed\(\{[^\n]*i0 \}\)) \+ ", r"\1 - ", gate, count=1)
    assert n == 1
    proof = sim_netlist.prove(gold, mutant, "rnd", workdir=tmp_path / "eq")
    assert not proof.proven and proof.unproven > 0
    assert "Unproven $equiv" in proof.log


def test_merged_registers_are_proven(tmp_path):
    # opt merges two registers loaded from the same input (b1 into a1, then b2 into a2): both
    # names of dut.v pair with one register of the netlist, which takes the two-step induction.
    gold = ("module t(input clk, input rst, input en, input [1:0] addr, output [1:0] y, output [1:0] z);\n"
            "  reg [1:0] a1 = 0, a2 = 0, b1 = 0, b2 = 0;\n  reg [1:0] na1, na2, nb1, nb2;\n"
            "  always @* begin na1 = a1; if (en) na1 = addr; end\n"
            "  always @* begin nb1 = b1; if (en) nb1 = addr; end\n"
            "  always @* begin na2 = a2; if (en) na2 = a1; if (rst) na2 = 0; end\n"
            "  always @* begin nb2 = b2; if (en) nb2 = b1; if (rst) nb2 = 0; end\n"
            "  always @(posedge clk) begin a1 <= na1; b1 <= nb1; a2 <= na2; b2 <= nb2; end\n"
            "  assign y = a2 + 1;\n  assign z = b2 ^ 3;\nendmodule\n")
    gate = sim_netlist.sim_verilog(gold)
    assert "assign b2 = a2;" in gate and "reg [1:0] b2" not in gate   # merged
    proof = sim_netlist.prove(gold, gate, "t", workdir=tmp_path / "eq")
    assert proof.proven and proof.by_induction > 0, proof.log
    changed = gate.replace("if (en) a1 <= addr;", "if (en) a1 <= ~addr;")
    assert changed != gate and not sim_netlist.prove(gold, changed, "t", workdir=tmp_path / "bad").proven


def test_unread_nets_are_the_internal_nets_with_undefined_bits():
    text = ("module t(a, y);\n  input [3:0] a;\n  output [3:0] y;\n  wire [3:0] \\u.taps[0] ;\n  wire [1:0] w;\n"
            "  assign \\u.taps[0]  = 4'b00xx;\n  assign { w[1], y[3] } = 2'bx0;\n  assign y[2:0] = a[2:0];\n"
            "  assign w[0] = 1'h0;\n  assign \\$9  = 8'h0x;\n  assign v = 4'hf;\nendmodule\n")
    assert sim_netlist.unread_nets(text) == ["\\$9", "\\u.taps[0]", "w"]   # never the output y


def test_amaranths_own_verilog_is_accepted_too():
    # Any Verilog with one top works (not only design_verilog's text).
    text = verilog.convert(Random(3), name="rnd", emit_src=False, strip_internal_attrs=True)
    assert "module rnd(" in sim_netlist.sim_verilog(text)


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    out = tmp_path_factory.mktemp("simnet") / "pixel-emd"
    frames = stimuli.make("small_target", T=3, H=8, W=10).frames
    vectors.write_vectors(out, "pixel-emd", frames)
    return out


def test_run_verilator_simulates_the_netlist_and_dut_v_on_request(folder, tmp_path):
    run = run_verilator(folder, netlist="sim")
    assert run.passed and run.netlist == "dut_sim.v", run.output[-2000:]
    # Verilator's DFG made the netlist's bound-checked memory reads unconditional (reads past a
    # memory whose depth is not a power of two); run_verilator.sh turns those rewrites off for it.
    assert unguarded_array_reads(folder / "obj_dir") == []
    assert sim_netlist.is_current(folder)
    assert not sim_netlist.write_sim_netlist(folder)   # current: not written again
    assert vectors.verify(folder) == []               # a build product, not an extra file
    plain = run_verilator(folder)
    assert plain.passed and plain.netlist == "dut.v", plain.output[-2000:]
    assert plain.output.split("PASS")[1].splitlines()[0] == run.output.split("PASS")[1].splitlines()[0]
    with pytest.raises(Exception, match="netlist must be one of cosim, sim, dut"):
        run_verilator(folder, netlist="gates")


def test_a_stale_netlist_is_not_simulated(folder, tmp_path):
    # dut.v edited after the netlist was made: the script falls back to dut.v, and run_verilator
    # makes the netlist again from the edited dut.v.
    copy = shutil.copytree(folder, tmp_path / "stale", copy_function=shutil.copy2)
    shutil.rmtree(copy / "obj_dir", ignore_errors=True)
    sim_netlist.write_sim_netlist(copy)
    with open(copy / "dut.v", "a") as f:
        f.write("// edited\n")
    assert not sim_netlist.is_current(copy)
    p = subprocess.run(["sh", "run_verilator.sh"], cwd=copy, capture_output=True, text=True,
                       env=dict(os.environ, VERILATOR=find_verilator(), BUILD_ONLY="1"))
    assert "run_verilator.sh: simulating dut.v" in p.stdout, p.stdout[-2000:] + p.stderr[-2000:]
    run = run_verilator(copy, netlist="sim")
    assert run.passed and run.netlist == "dut_sim.v" and sim_netlist.is_current(copy)
