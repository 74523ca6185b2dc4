"""hdl.emd_products: neighbour shifts (zero padding) and correlator products against Format.convert;
its multiplier operands pack into the ECP5 blocks' input registers."""

import json

import numpy as np
import pytest
from amaranth.back import verilog

from fixedpoint import PixelEMDConfig
from fpga.register_packing import pack_registers
from fpga.synth import _YOSYS, SYNTH_COMMANDS, _run_tool
from golden import PixelEMDParams
from golden.pixel_emd import neighbour_shift
from hdl.emd_products import EMDProducts

from .hdl_helpers import raster_beats, run_beats


def narrow(params):
    cfg = PixelEMDConfig(params)
    for stage, kw in {"hx": dict(frac_bits=7), "gx": dict(frac_bits=6),
                      "y": dict(frac_bits=5, rounding="half_even", overflow="wrap"),
                      "direction": dict(frac_bits=4, rounding="floor", overflow="wrap"),
                      "correlation": dict(frac_bits=6, rounding="half_even")}.items():
        cfg = cfg.replace_format(stage, **kw)
    return cfg


def convert(fmt, words, scale):
    """Per-element ``q_F`` and its overflow flags."""
    out = np.zeros(words.shape, np.int64)
    over = np.zeros(words.shape, bool)
    for idx in np.ndindex(words.shape):
        w, n = fmt.convert([int(words[idx])], scale)
        out[idx], over[idx] = w[0], n > 0
    return out, over


def reference(cfg, hx, gx):
    f, s = cfg.formats, cfg.params.shift
    ps = f["hx"].scale + f["gx"].scale
    y, y_over = {}, False
    for name, (dy, dx) in {"yr": (0, -s), "yl": (0, s), "yd": (-s, 0), "yu": (s, 0)}.items():
        y[name], o = convert(f["y"], hx * neighbour_shift(gx, dy, dx), ps)
        y_over = y_over | o
    ys = f["y"].scale
    dh, o1 = convert(f["direction"], y["yr"] - y["yl"], ys)
    dv, o2 = convert(f["direction"], y["yd"] - y["yu"], ys)
    ch, o3 = convert(f["correlation"], y["yl"] * y["yr"], 2 * ys)
    cv, o4 = convert(f["correlation"], y["yu"] * y["yd"], 2 * ys)
    return {"dh": dh, "dv": dv, "ch": ch, "cv": cv, "y_over": y_over, "direction_over": o1 | o2,
            "correlation_over": o3 | o4}


@pytest.mark.parametrize("W, H, shift, kind", [(7, 5, 1, "default"), (6, 5, 2, "narrow"), (5, 4, 1, "narrow")])
def test_products_match_reference(W, H, shift, kind):
    params = PixelEMDParams(shift=shift)
    cfg = PixelEMDConfig(params) if kind == "default" else narrow(params)
    f = cfg.formats
    dut = EMDProducts(cfg, W, H)
    lag, flush = dut.lag, dut.lag + 1
    rng = np.random.default_rng(W + shift)
    cycles = 2
    hx = rng.integers(0, f["hx"].hi + 1, (cycles, H, W))
    gx = rng.integers(0, f["gx"].hi + 1, (cycles, H, W))
    hx[0, 0, :] = f["hx"].hi        # extremes on one row
    gx[0, 1, :] = f["gx"].hi
    positions = raster_beats(W, H, flush, cycles)
    beats = [[(dut.y, y), (dut.x, x), (dut.hx, int(hx[c, y, x]) if p < W * H else 0),
              (dut.gx, int(gx[c, y, x]) if p < W * H else 0)] for c, p, y, x in positions]
    read = {n: getattr(dut, n) for n in ("dh", "dv", "ch", "cv")}
    read.update({f"{n}_over": dut.overflow[n] for n in ("y", "direction", "correlation")})
    out = run_beats(dut, beats, read, stall=0.3, seed=2,
                    garbage=[(dut.hx, lambda r: r.randrange(f["hx"].hi + 1)), (dut.gx, lambda r: r.randrange(f["gx"].hi + 1))])
    for c in range(cycles):
        want = reference(cfg, hx[c], gx[c])
        for p in range(W * H):
            k = c * (W * H + flush) + p + lag
            y, x = divmod(p, W)
            for name in read:
                assert out[k][name] == want[name][y, x], (name, c, y, x)
    if kind == "narrow":
        assert any(reference(cfg, hx[c], gx[c])["y_over"].any() for c in range(cycles))


def test_lag_formula():
    assert EMDProducts.lag_for(10, 1) == 2 + 10 + 1 + 8     # BEATS: 7 before the ch, cv operand register
    assert EMDProducts.lag_for(10, 2) == 2 + 20 + 2 + 8


def test_every_product_operand_goes_into_the_multiplier_input_register(tmp_path):
    # The zero padding is applied behind the y products, so their operands are plain registers
    # (no synchronous clear from the padding's zero select) and the ECP5 register packing moves
    # all of them into the MULT18X18D input registers: the four y products and ch, cv.
    dut = EMDProducts(PixelEMDConfig(PixelEMDParams()), 7, 5)
    (tmp_path / "top.v").write_text(verilog.convert(dut, name="top"))
    _run_tool("yosys", _YOSYS, ["-q", "-l", "yosys.log", "-p", f"read_verilog top.v; {SYNTH_COMMANDS['ecp5']}"],
              str(tmp_path), "yosys.log", 600)
    netlist = json.loads((tmp_path / "top.json").read_text())
    counts = pack_registers(netlist, multiplier_inputs=True)
    mults = [c for c in netlist["modules"]["top"]["cells"].values() if c["type"] == "MULT18X18D"]
    assert len(mults) == 6
    assert counts["multiplier_input_registers"] == 2 * len(mults)
    assert all(c["parameters"][f"REG_INPUT{op}_CLK"] == "CLK0" for c in mults for op in "AB")
    # The output words feed the pooling's multipliers: their flip-flops have no set/reset either.
    module = netlist["modules"]["top"]
    drivers = {b: c for c in module["cells"].values() if c["type"] == "TRELLIS_FF" for b in c["connections"]["Q"]}
    for port in ("dh", "dv", "ch", "cv"):
        flops = [drivers[b] for b in module["ports"][port]["bits"] if b in drivers]
        assert len(flops) == len(module["ports"][port]["bits"]), port
        assert all(c["connections"].get("LSR", ["0"]) == ["0"] for c in flops), port
    # Every operand register is loaded from a flip-flop (or a constant bit), not from logic: the
    # `ch, cv` operands are `y` registered once more, so the fitted `y`'s range compare and
    # saturation stop at a fabric register instead of running into the block (without that
    # register two of the six multipliers take their operands from the saturation's LUTs).
    cells = module["cells"]
    driver = {b: c["type"] for c in cells.values()
              for pin, bits in c["connections"].items() if c.get("port_directions", {}).get(pin) == "output"
              for b in bits if isinstance(b, int)}
    fed = [{driver.get(b, "const") for op in "AB" for i in range(18)
            for b in c["connections"].get(f"{op}{i}", []) if isinstance(b, int)} for c in mults]
    assert all(kinds <= {"TRELLIS_FF"} for kinds in fed), fed
