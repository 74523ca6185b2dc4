"""hdl.simulate: raster beats, output framing and the stream testbench steps."""

import numpy as np
from amaranth.hdl import Module
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out

from hdl.framing import FramingStatus
from hdl.simulate import frame_beats, simulate_stream, split_frames
from hdl.stream import frame_signature


def test_frame_beats_mark_sof_and_eol():
    clip = np.arange(2 * 2 * 3, dtype=np.uint8).reshape(2, 2, 3)
    beats = frame_beats(clip)
    assert beats[:6] == [(0, 1, 0), (1, 0, 0), (2, 0, 1), (3, 0, 0), (4, 0, 0), (5, 0, 1)]
    assert beats[6] == (6, 1, 0) and len(beats) == 12


def test_split_frames_keeps_complete_frames_only():
    good = [(k, int(k == 0), int(k % 3 == 2)) for k in range(6)]
    cut = good[:4]
    bad_eol = [(k, int(k == 0), int(k == 5)) for k in range(6)]
    stray = [(9, 0, 0), (9, 0, 1)]
    frames, incomplete = split_frames(stray + good + cut + bad_eol + good + cut, 3, 2)
    assert frames == [list(range(6)), list(range(6))]
    assert incomplete == 4    # the stray run, two cut frames, one malformed frame


class Passthrough(wiring.Component):
    """A one-register stream buffer, to exercise the drivers' handshakes."""

    i: In(frame_signature(8))
    o: Out(frame_signature(8))
    status: Out(FramingStatus)

    def elaborate(self, platform):
        m = Module()
        with m.If(self.o.ready | ~self.o.valid):
            m.d.sync += [self.o.valid.eq(self.i.valid), self.o.payload.eq(self.i.payload)]
        m.d.comb += self.i.ready.eq(self.o.ready | ~self.o.valid)
        return m


def test_simulate_stream_delivers_every_beat_in_order_under_stalls():
    beats = [(k % 256, int(k % 6 == 0), int(k % 3 == 2)) for k in range(120)]
    run = simulate_stream(Passthrough(), beats, stall=0.5, seed=3, expect=len(beats))
    assert [(int(p), s, e) for p, s, e in run.outputs] == beats
    assert run.cycles > 2 * len(beats)      # half the cycles stalled on each side
    assert len(run.sof_cycles) == 20
