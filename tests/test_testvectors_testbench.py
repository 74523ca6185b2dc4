"""tb.v generation: parameters from the export, plusargs, Verilog-2005 (no SystemVerilog outside `ifdef VERILATOR)."""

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


def test_no_overflow_port_and_verilog_2005():
    tb = make(overflow_bits=0)
    assert ".overflow(" not in tb and "parameter CHECK_OVERFLOW = 0;" in tb
    sections = [part.split("`endif")[0] for part in tb.split("`ifdef VERILATOR")[1:]]
    assert len(sections) == 2
    assert tb.count("$fatal") == 1 and any("$fatal" in part for part in sections)
    for keyword in ("logic ", "always_ff", "always_comb", "int "):
        assert keyword not in tb


def test_binary_fast_load_only_under_verilator_with_hex_fallback():
    tb = make(n_in=10, n_out=8)   # 10-bit stimulus words: 2 bytes each; 18-bit expected words: 3 bytes
    load = [part.split("`endif")[0] for part in tb.split("`ifdef VERILATOR")[1:]][0]
    assert '$fopen("stimulus.bin", "rb")' in load and '$fopen("expected.bin", "rb")' in load
    outside = tb.replace(load, "")
    assert "$fread" not in outside and ".bin" not in outside
    # The .hex is read whenever the .bin did not deliver exactly N words (absent, short, Icarus).
    assert 'if (got_in != N_IN * ((IN_BITS + 7) / 8)) $readmemh("stimulus.hex", stim);' in tb
    assert 'if (got_out != N_OUT * ((OUT_BITS + 7) / 8)) $readmemh("expected.hex", expect_mem);' in tb


def test_reset_released_from_the_clocked_block():
    # No event control in the initial block (it made Verilator evaluate the DUT twice more per cycle).
    tb = make()
    initial = tb.split("initial begin")[1].split("\n  end\n")[0]
    assert "@(" not in initial and "repeat" not in initial and "aresetn = 0;" in initial
    assert "if (reset_count == 3) aresetn <= 1;" in tb and "negedge" not in tb
