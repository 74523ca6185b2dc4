"""tb.v generation: parameters from the export, plusargs, Verilog-2005 (no SystemVerilog outside `ifdef VERILATOR),
the clock (always block, or an input toggled by the Verilator main)."""

import re

from testvectors.export import packing_of
from testvectors.testbench import render_testbench


def make(**kw):
    args = dict(dut="d", pipeline="p", n_in=10, n_out=8, frames_out=2, in_packing=packing_of(8, 8),
                out_packing=packing_of(8, 16), out_w=2, out_h=2, status_bits=5, overflow_bits=3,
                expect_overflow=5, seed=4, stall=0.25, timeout=999, drain=7)
    args.update(kw)
    return render_testbench(**args)


def test_parameters():
    tb = make()
    for line in ("parameter N_IN = 10;", "parameter N_OUT = 8;", "parameter IN_BITS = 10;", "parameter OUT_BITS = 18;",
                 "parameter STALL_IN = 16384;", "parameter SEED = 4;", "parameter TIMEOUT = 999;",
                 "parameter [OVERFLOW_BITS-1:0] EXPECT_OVERFLOW = 3'h5;", "parameter CHECK_OVERFLOW = 1;"):
        assert line in tb
    for plus in ("seed=%d", "stall_in=%d", "stall_out=%d", "timeout=%d"):
        assert f'$value$plusargs("{plus}"' in tb
    assert ".overflow(overflow)" in tb and "d dut (" in tb


def preprocess(text, defines):
    """``text`` as a simulator sees it: `ifdef / `ifndef / `else / `endif resolved for ``defines``."""
    out, stack = [], []
    for line in text.splitlines():
        word = line.strip().split()
        if word and word[0] in ("`ifdef", "`ifndef"):
            stack.append((word[1] in defines) == (word[0] == "`ifdef"))
        elif word and word[0] == "`else":
            stack[-1] = not stack[-1]
        elif word and word[0] == "`endif":
            stack.pop()
        elif all(stack):
            out.append(line)
    assert not stack
    return "\n".join(out) + "\n"


def test_preprocess_reference():
    text = "a\n`ifdef X\nb\n`else\nc\n`endif\n`ifndef X\nd\n`endif\ne"
    assert preprocess(text, {"X"}) == "a\nb\ne\n"
    assert preprocess(text, set()) == "a\nc\nd\ne\n"


def test_no_overflow_port_and_verilog_2005():
    tb = make(overflow_bits=0)
    assert ".overflow(" not in tb and "parameter CHECK_OVERFLOW = 0;" in tb
    plain = preprocess(tb, set())     # Icarus and other Verilog-2005 simulators
    assert "$fatal" not in plain and tb.count("$fatal") == 1 and "$fatal" in preprocess(tb, {"VERILATOR"})
    code = re.sub(r'"(?:[^"\\]|\\.)*"', '""', tb)   # string literals out (the $c loader's C++ is one)
    assert code.count("$c32(") == 2
    for keyword in ("logic ", "always_ff", "always_comb", "int ", "import"):
        assert keyword not in code


def test_clock_from_always_block_or_from_the_verilator_main():
    tb = make()
    plain, veril = preprocess(tb, set()), preprocess(tb, {"VERILATOR"})
    # Other simulators: a free-running 10 ns clock from the testbench itself.
    assert "module tb;" in plain and "reg aclk;" in plain and "always #5 aclk = ~aclk;" in plain
    assert "initial aclk = 0;" in plain
    # Verilator: the clock is a port driven by run_verilator.sh's main; no delay anywhere (no --timing).
    assert "module tb(input wire aclk);" in veril and "reg aclk" not in veril
    assert re.search(r"#\s*\d", veril) is None and re.search(r"#\s*\d", plain)
    assert "aclk" not in veril.split("initial begin")[1].split("\n  end\n")[0]
    assert plain.count("always @(posedge aclk)") == veril.count("always @(posedge aclk)") == 1


def test_binary_fast_load_only_under_verilator_with_hex_fallback():
    tb = make(n_in=10, n_out=8)   # 10-bit stimulus words: 2 bytes each; 18-bit expected words: 3 bytes
    plain, veril = preprocess(tb, set()), preprocess(tb, {"VERILATOR"})
    fread = preprocess(tb, {"VERILATOR", "EMDFX_FREAD"})
    # Verilator: run_verilator.sh's C++ loader through $c, with the number of words, their width
    # and their bytes; with EMDFX_FREAD (BIN_LOAD=fread) the testbench's own $fread.
    assert 'emdfx_load_bin(\\"stimulus.bin\\", &m[0], (int)sizeof(m[0]), 10UL, 10, 2)' in veril
    assert 'emdfx_load_bin(\\"expected.bin\\", &m[0], (int)sizeof(m[0]), 8UL, 18, 3)' in veril
    assert "$fread" not in veril and "$c32(" not in fread
    assert '$fopen("stimulus.bin", "rb")' in fread and '$fopen("expected.bin", "rb")' in fread
    assert "$fread" in fread and "$fread" not in plain and ".bin" not in plain and "$c" not in plain
    # The .hex is read whenever the .bin did not deliver exactly N words (absent, short, Icarus).
    for text in (plain, veril, fread):
        assert 'if (got_in != N_IN * ((IN_BITS + 7) / 8)) $readmemh("stimulus.hex", stim);' in text
        assert 'if (got_out != N_OUT * ((OUT_BITS + 7) / 8)) $readmemh("expected.hex", expect_mem);' in text


def test_reset_released_from_the_clocked_block():
    # No event control in the initial block (it made Verilator evaluate the DUT twice more per cycle).
    tb = make()
    initial = tb.split("initial begin")[1].split("\n  end\n")[0]
    assert "@(" not in initial and "repeat" not in initial and "aresetn = 0;" in initial
    assert "if (reset_count == 3) aresetn <= 1;" in tb and "negedge" not in tb
