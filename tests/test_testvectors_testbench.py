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
    sv_part = tb.split("`ifdef VERILATOR")[1].split("`endif")[0]
    assert "$fatal" in sv_part and tb.count("$fatal") == 1
    for keyword in ("logic ", "always_ff", "always_comb", "int "):
        assert keyword not in tb
