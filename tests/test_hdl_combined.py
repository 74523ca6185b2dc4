# amaranth: UnusedElaboratable=no
"""hdl.combined: the pixelEMD and the ESTMD on one input stream, each output bit-exact with its
integer model while the other output is under back-pressure."""

import numpy as np
import pytest
from amaranth.hdl import Cat, Module, Signal
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out

import fixedpoint
import pipelines
from fixedpoint import ESTMDConfig, PixelEMDConfig
from hdl import PixelEMDAndESTMD
from hdl.simulate import frame_beats, results_to_arrays, simulate_stream, split_frames
from hdl.stream import frame_signature

from .hdl_helpers import model_outputs

H, W, T = 6, 8, 4


class _Side(wiring.Component):
    """The combined design with one of its outputs as ``o`` (and its status/overflow); the other
    output is read on a pseudo-random 3 cycles in 4 (an LFSR), so that it back-pressures too."""

    def __init__(self, dut, key):
        self.dut, self.key = dut, key
        self.other = "stmd" if key == "emd" else "emd"
        self.period = max(dut.pixel_emd.period, dut.estmd.period)
        sig = dut.signature.members
        super().__init__({"i": In(frame_signature(8)), "o": Out(sig[f"o_{key}"].signature),
                          "status": Out(sig[f"status_{key}"].shape), "overflow": Out(sig[f"overflow_{key}"].shape)})

    def elaborate(self, platform):
        m = Module()
        m.submodules.dut = dut = self.dut
        wiring.connect(m, wiring.flipped(self.i), dut.i)
        wiring.connect(m, getattr(dut, f"o_{self.key}"), wiring.flipped(self.o))
        lfsr = Signal(16, init=0xACE1)
        m.d.sync += lfsr.eq(Cat(lfsr[1:], lfsr[0] ^ lfsr[2] ^ lfsr[3] ^ lfsr[5]))
        m.d.comb += [getattr(dut, f"o_{self.other}").ready.eq(lfsr[0] | lfsr[7]),
                     self.status.eq(getattr(dut, f"status_{self.key}")),
                     self.overflow.eq(getattr(dut, f"overflow_{self.key}"))]
        return m


def _run(key, frames, **options):
    dut = PixelEMDAndESTMD(PixelEMDConfig.default(), ESTMDConfig.default(), W, H, **options)
    half = dut.pixel_emd if key == "emd" else dut.estmd
    frames_out = T - getattr(half, "frame_delay", 0)
    run = simulate_stream(_Side(dut, key), frame_beats(frames), stall=0.2, seed=9, expect=frames_out * W * H)
    done, incomplete = split_frames(run.outputs, W, H)
    assert incomplete == 0 and not any(run.status.values())
    return results_to_arrays(done, H, W, tuple(half.result_layout.members))


@pytest.mark.parametrize("key", ["emd", "stmd"])
def test_each_output_is_bit_exact_with_its_integer_model(key):
    frames = np.random.default_rng(5).integers(0, 256, (T, H, W), dtype=np.uint8)
    got = _run(key, frames, multiplier_mode="logic" if key == "stmd" else "dsp")
    if key == "emd":
        want = model_outputs(frames, PixelEMDConfig.default())
    else:
        want = {"output": fixedpoint.estmd(frames, ESTMDConfig.default()).output}
    assert set(got) == set(want)
    for name in want:
        assert got[name].shape == want[name].shape, name
        assert np.array_equal(got[name], want[name]), name
    assert any(v.any() for v in want.values())


def test_ports_numbers_and_registry():
    d = PixelEMDAndESTMD(PixelEMDConfig.default(), ESTMDConfig.default(), W, H, external_stores=True)
    members = d.signature.members
    assert {"i", "o_emd", "o_stmd", "status_emd", "status_stmd", "overflow_emd", "overflow_stmd"} <= set(members)
    assert {"emd_pixel_store", "emd_filter_store", "stmd_adapt_store", "stmd_lobula_store"} <= set(members)
    assert d.line_buffer_bits == d.pixel_emd.line_buffer_bits + d.estmd.line_buffer_bits
    assert sum(d.store_bits.values()) == sum(d.pixel_emd.store_bits.values()) + 149
    combined = pipelines.get_design(pipelines.PIXEL_EMD_AND_ESTMD.name)
    assert combined.hardware is PixelEMDAndESTMD
    assert combined.parts == (pipelines.PIXEL_EMD, pipelines.ESTMD)
    assert pipelines.DESIGN_NAMES == pipelines.NAMES + (combined.name,)
