# amaranth: UnusedElaboratable=no
"""hdl.framing: raster counters and the frame controller (beats, flush, frame index, framing errors)."""

import random

import numpy as np
import pytest
from amaranth.sim import Simulator

from amaranth.hdl import Module, Mux, ResetInserter, Signal
from amaranth.lib import stream, wiring
from amaranth.lib.wiring import In, Out

from hdl.framing import OUTPUT_CREDITS, FrameController, FramingStatus, RasterCounter, drive_output
from hdl.simulate import simulate_stream
from hdl.stream import frame_layout, frame_signature

from .hdl_helpers import FAULTS, faulty_beats, frame_beats, stream_put


def test_raster_counter_follows_enable_and_rewind():
    W, H, lag, period = 4, 3, 5, 4 * 3 + 6
    rc = RasterCounter(W, H, lag=lag, period=period)
    rng = random.Random(7)
    seen = []

    async def testbench(ctx):
        for _ in range(200):
            en = rng.random() < 0.7
            # rewind at a cycle end, as the controller does, and sometimes (a restart) anywhere
            rewind = (en and ctx.get(rc.pos) == period - 1 - lag) or rng.random() < 0.03
            ctx.set(rc.en, en)
            ctx.set(rc.rewind, rewind)
            seen.append((en, rewind, ctx.get(rc.pos), ctx.get(rc.y), ctx.get(rc.x),
                         ctx.get(rc.valid), ctx.get(rc.sof), ctx.get(rc.eol), ctx.get(rc.last)))
            await ctx.tick()

    sim = Simulator(rc)
    sim.add_clock(1e-8)
    sim.add_testbench(testbench)
    sim.run()
    pos = -lag
    for en, rewind, p, y, x, valid, sof, eol, last in seen:
        assert (p, y, x) == (pos, pos // W, pos % W)
        assert (valid, sof, eol) == (int(0 <= pos < W * H), int(pos == 0), int(pos % W == W - 1))
        assert last == int(pos == period - 1 - lag)
        if rewind:
            pos = -lag
        elif en:
            pos += 1
    assert sum(r for _, r, *_ in seen) >= 8   # several cycle ends and restarts were exercised


W, H, FLUSH = 4, 3, 2


def run_controller(beats, *, stall=0.3, seed=0):
    """Steps of a FrameController fed ``beats``: ``(pos, data, frame)`` per beat; and its status."""
    dut = FrameController(8, W, H, flush=FLUSH)
    rng = random.Random(seed)
    steps, state = [], {"done": False, "idle": 0}

    async def producer(ctx):
        for value, sof, eol in beats:
            await stream_put(ctx, dut.i, {"data": value, "sof": sof, "eol": eol}, stall=stall, rng=rng)
        state["done"] = True

    async def monitor(ctx):
        # The output side: every beat holds a credit until a random later clock returns it
        # (one a clock, as an output queue read by a stalling consumer).
        held = 0
        while state["idle"] < 50:
            ret = held > 0 and rng.random() >= stall
            ctx.set(dut.credit_return, int(ret) << 1)
            _, _, step, pos, data, frame = await ctx.tick().sample(dut.step, dut.pos, dut.data, dut.frame)
            held += step - ret
            assert held <= OUTPUT_CREDITS            # a beat only with a credit
            if step:
                steps.append((pos, data, frame))
            state["idle"] = state["idle"] + 1 if state["done"] and not step else 0
        state["status"] = {k: int(getattr(ctx.get(dut.status), k)) for k in FAULTS}

    sim = Simulator(dut)
    sim.add_clock(1e-8)
    sim.add_testbench(producer)
    sim.add_testbench(monitor)
    sim.run()
    return steps, state["status"]


def frame_steps(frame, index, n=None, flush=True):
    """Expected steps of one frame: its first ``n`` pixels, then (optionally) the flush beats."""
    pixels = frame.ravel()[:n]
    out = [(k, int(v), index) for k, v in enumerate(pixels)]
    if flush:
        out += [(W * H + k, 0, index) for k in range(FLUSH)]
    return out


def test_good_frames_give_pixels_then_flush_beats():
    frames = np.random.default_rng(0).integers(0, 256, (4, H, W), dtype=np.uint8)
    steps, status = run_controller(frame_beats(frames))
    want = []
    for t in range(4):
        want += frame_steps(frames[t], min(t, 2))
    assert steps == want
    assert not any(status.values())


def test_joining_mid_frame_waits_for_sof_silently():
    frames = np.random.default_rng(1).integers(0, 256, (3, H, W), dtype=np.uint8)
    beats = frame_beats(frames)[5:]
    steps, status = run_controller(beats)
    assert steps == frame_steps(frames[1], 0) + frame_steps(frames[2], 1)
    assert not any(status.values())


# Pixels of the faulty frame (frame 1) processed before the error, per fault (see faulty_beats).
PROCESSED = {"short_line": 2 * W + 1, "long_line": 3 * W - 1, "short_frame": 2 * W,
             "long_frame": W * H, "sof_mid_line": 2 * W + W // 2}


def padded_steps(frame, index, n):
    """Expected steps of a frame cycle broken after ``n`` pixels: those pixels, padding beats
    (sample 0) to the end of the frame, then the flush beats (ahead of the restart)."""
    return frame_steps(frame, index, n, flush=False) + [(k, 0, index) for k in range(n, W * H + FLUSH)]


@pytest.mark.parametrize("kind", list(FAULTS))
def test_framing_error_sets_its_bit_and_restarts_at_next_sof(kind):
    frames = np.random.default_rng(2).integers(0, 256, (4, H, W), dtype=np.uint8)
    beats, good, restart = faulty_beats(frames, kind, 1)
    steps, status = run_controller(beats, seed=3)
    want = frame_steps(frames[0], 0)
    if kind == "long_frame":    # seen on the first pixel of the next cycle: restart at once
        want += frame_steps(frames[1], 1)
    else:                       # the cycle in flight is finished with padding beats first
        want += padded_steps(frames[1], 1, PROCESSED[kind])
    want += frame_steps(frames[2], 0) + frame_steps(frames[3], 1)   # frame index restarts at 0
    assert steps == want
    assert status == {k: int(k == FAULTS[kind]) for k in FAULTS}
    assert (good, restart) == (2 if kind == "long_frame" else 1, 2)


def test_status_bits_are_sticky():
    frames = np.random.default_rng(4).integers(0, 256, (5, H, W), dtype=np.uint8)
    beats, _, _ = faulty_beats(frames[:3], "short_line", 1)
    more, _, _ = faulty_beats(frames[2:], "long_line", 1)
    steps, status = run_controller(beats + more, stall=0.0)
    assert status["short_line"] and status["long_line"]
    assert not (status["short_frame"] or status["long_frame"] or status["sof_mid_line"])


def test_controller_needs_two_columns():
    with pytest.raises(ValueError, match="width >= 2"):
        FrameController(8, 1, 4)


def test_step_never_depends_on_this_cycles_input_handshake():
    # Timing structure: `step` fans out to every register, so it is a register; the input
    # port's valid/payload act one slice later, and the credit returns one clock later.
    dut = FrameController(8, W, H, flush=FLUSH)
    rng = random.Random(11)
    frames = np.arange(4 * H * W).reshape(4, H, W) % 256
    beats, _, _ = faulty_beats(frames, "short_line", 1)
    seen = {"step": 0, "restart": 0, "checked": 0}

    async def testbench(ctx):
        k, held = 0, 0
        while k < len(beats):
            value, sof, eol = beats[k]
            valid = rng.random() < 0.8
            free = held > 0 and rng.random() < 0.8       # return a credit held by a beat
            ctx.set(dut.credit_return, 2 * free)
            ctx.set(dut.i.payload, {"data": value, "sof": sof, "eol": eol})
            ctx.set(dut.i.valid, valid)
            before = (ctx.get(dut.step), ctx.get(dut.restart), ctx.get(dut.i.ready))
            # flip this cycle's handshake and framing bits: nothing may follow them combinationally
            ctx.set(dut.i.valid, not valid)
            ctx.set(dut.i.payload, {"data": value ^ 0xFF, "sof": 1 - sof, "eol": 1 - eol})
            ctx.set(dut.credit_return, 2 * (not free))
            assert (ctx.get(dut.step), ctx.get(dut.restart), ctx.get(dut.i.ready)) == before
            ctx.set(dut.credit_return, 2 * free)
            ctx.set(dut.i.valid, valid)
            ctx.set(dut.i.payload, {"data": value, "sof": sof, "eol": eol})
            seen["step"] += before[0]
            seen["restart"] += before[1]
            seen["checked"] += 1
            k += valid and before[2]
            held += before[0] - free
            await ctx.tick()

    sim = Simulator(dut)
    sim.add_clock(1e-8)
    sim.add_testbench(testbench)
    sim.run()
    assert seen["step"] > 2 * H * W and seen["restart"] == 1


@pytest.mark.parametrize("kind", list(FAULTS))
def test_rewind_register_is_restart_or_last_beat(kind):
    # `rewind` is a register computed one clock ahead; its value must be what it stands for:
    # a restart, or a beat at the last position of the frame cycle (straight reference here), or
    # the first clock (after the reset: the pipelines' reset-less counters start from it).
    dut = FrameController(8, W, H, flush=FLUSH)
    rng = random.Random(21 + list(FAULTS).index(kind))
    frames = np.arange(4 * H * W).reshape(4, H, W) % 256
    beats, _, _ = faulty_beats(frames, kind, 1)
    seen = {"rewind": 0, "restart": 0}

    async def testbench(ctx):
        k, held, first = 0, 0, True
        while k < len(beats):
            value, sof, eol = beats[k]
            valid = rng.random() < 0.8
            free = held > 0 and rng.random() < 0.8       # return a credit held by a beat
            ctx.set(dut.credit_return, 2 * free)
            ctx.set(dut.i.payload, {"data": value, "sof": sof, "eol": eol})
            ctx.set(dut.i.valid, valid)
            step, restart, pos = ctx.get(dut.step), ctx.get(dut.restart), ctx.get(dut.pos)
            held += step - free
            assert ctx.get(dut.rewind) == (restart | (step & (pos == dut.period - 1)) | first)
            first = False
            seen["rewind"] += ctx.get(dut.rewind)
            seen["restart"] += restart
            k += valid and ctx.get(dut.i.ready)
            await ctx.tick()

    sim = Simulator(dut)
    sim.add_clock(1e-8)
    sim.add_testbench(testbench)
    sim.run()
    assert seen["rewind"] >= 2 and seen["restart"] >= 1


class ResetCounters(wiring.Component):
    """A frame controller and a reset-less raster counter of lag 0 (as the pipelines build
    theirs) on its ``step`` and ``rewind``, both under the synchronous reset ``rst``."""

    def __init__(self):
        self.ctrl = FrameController(8, W, H, flush=FLUSH)
        self.free = RasterCounter(W, H, lag=0, period=self.ctrl.period, reset_less=True)
        super().__init__({"i": In(frame_signature(8)), "credit_return": In(2), "rst": In(1)})

    def elaborate(self, platform):
        m = Module()
        ctrl, free = self.ctrl, self.free
        m.submodules.ctrl = ResetInserter(self.rst)(ctrl)
        m.submodules.free = ResetInserter(self.rst)(free)
        wiring.connect(m, wiring.flipped(self.i), ctrl.i)
        m.d.comb += [ctrl.credit_return.eq(self.credit_return), free.en.eq(ctrl.step), free.rewind.eq(ctrl.rewind)]
        return m


def test_reset_less_counter_starts_from_rewind_after_every_reset():
    # A reset in the middle of a frame (the counter without reset keeps counting through it):
    # `rewind` is high the clock after, so at every beat the counter is at the controller's own
    # position, before and after each reset.
    dut = ResetCounters()
    rng = random.Random(31)
    frames = np.arange(6 * H * W).reshape(6, H, W) % 256
    beats = frame_beats(frames)
    resets = {9, 35, 36}                       # clocks with the reset high (two in a row once)
    seen = {"step": 0, "after": 0}

    async def testbench(ctx):
        k, held, t = 0, 0, 0
        while k < len(beats) and t < 2000:
            value, sof, eol = beats[k]
            rst = t in resets
            valid = rng.random() < 0.8
            free = held > 0 and rng.random() < 0.8
            ctx.set(dut.i.payload, {"data": value, "sof": sof, "eol": eol})
            ctx.set(dut.i.valid, valid)
            ctx.set(dut.credit_return, 2 * free)
            ctx.set(dut.rst, rst)
            step = ctx.get(dut.ctrl.step)
            if step:
                assert ctx.get(dut.free.pos) == ctx.get(dut.ctrl.pos)
                assert ctx.get(dut.free.valid) == ctx.get(dut.ctrl.valid)
                seen["step"] += 1
                seen["after"] += t > max(resets)
            held = 0 if rst else held + step - free
            k += valid and ctx.get(dut.i.ready) and not rst
            t += 1
            await ctx.tick()

    sim = Simulator(dut)
    sim.add_clock(1e-8)
    sim.add_testbench(testbench)
    sim.run()
    assert seen["after"] > 2 * H * W              # whole frames after the last reset


# -- the output stream of a pipeline stays well formed under every framing fault -------------------

LAG = 6


class DelayPipeline(wiring.Component):
    """The smallest pipeline built like the real ones: each pixel out ``LAG`` beats after it came
    in, from a :class:`RasterCounter` of that lag, through an output register; zeros when padded."""

    def __init__(self):
        super().__init__({"i": In(frame_signature(8)), "o": Out(frame_signature(8)), "status": Out(FramingStatus)})

    def elaborate(self, platform):
        m = Module()
        m.submodules.ctrl = ctrl = FrameController(8, W, H, flush=LAG)
        wiring.connect(m, wiring.flipped(self.i), ctrl.i)
        m.d.comb += self.status.eq(ctrl.status)
        m.submodules.at_out = at = RasterCounter(W, H, lag=LAG, period=W * H + LAG)
        m.d.comb += [at.en.eq(ctrl.step), at.rewind.eq(ctrl.rewind)]
        chain = [ctrl.data]
        for k in range(LAG):
            r = Signal(8, name=f"d{k}")
            with m.If(ctrl.step):
                m.d.sync += r.eq(chain[-1])
            chain.append(r)
        out = drive_output(m, ctrl, self.o, at.valid & (ctrl.frame >= 0))
        with m.If(ctrl.step):
            m.d.sync += [out.payload.sof.eq(at.sof), out.payload.eol.eq(at.eol),
                         out.payload.data.eq(Mux(ctrl.padded, 0, chain[LAG]))]
        return m


def well_formed_frames(outputs):
    """The output beats ``(data, sof, eol)`` as frames; asserts every frame is complete and well formed."""
    assert len(outputs) % (W * H) == 0, len(outputs)
    frames = []
    for f in range(len(outputs) // (W * H)):
        beats = outputs[f * W * H:(f + 1) * W * H]
        assert [b[1] for b in beats] == [int(k == 0) for k in range(W * H)]          # tuser on the first
        assert [b[2] for b in beats] == [int(k % W == W - 1) for k in range(W * H)]  # tlast at line ends
        frames.append(np.array([b[0] for b in beats]).reshape(H, W))
    return frames


@pytest.mark.parametrize("kind", list(FAULTS))
@pytest.mark.parametrize("stall, seed", [(0.0, 1), (0.4, 2)])
def test_output_frames_stay_complete_under_every_fault(kind, stall, seed):
    frames = np.random.default_rng(5).integers(1, 256, (4, H, W), dtype=np.uint8)   # no zero pixel
    beats, _, _ = faulty_beats(frames, kind, 1)
    run = simulate_stream(DelayPipeline(), beats, stall=stall, seed=seed)
    got = well_formed_frames([(int(p), s, e) for p, s, e in run.outputs])
    assert run.status == {k: int(k == FAULTS[kind]) for k in FAULTS}
    if kind == "long_frame":
        want = [frames[0], frames[1], frames[2], frames[3]]
    else:
        # Frame 1 completed: its pixels out before the first padding beat, zeros from there on
        # (the output lags the input by LAG beats).
        broken = frames[1].ravel().astype(np.int64)
        broken[max(0, PROCESSED[kind] - LAG):] = 0
        want = [frames[0], broken.reshape(H, W), frames[2], frames[3]]
    assert len(got) == len(want)
    for g, w in zip(got, want):
        assert np.array_equal(g, w)


def test_stray_sof_mid_line_sets_sof_mid_line_and_short_line():
    # A tuser on a pixel inside a good line starts a new frame there (AXI4-Stream video); the line
    # then ends early for that frame: both bits, documented in hdl.framing.
    frames = np.random.default_rng(6).integers(1, 256, (4, H, W), dtype=np.uint8)
    beats = frame_beats(frames)
    k = W * H + W + 1                       # frame 1, row 1, column 1
    beats[k] = (beats[k][0], 1, beats[k][2])
    run = simulate_stream(DelayPipeline(), beats, stall=0.2, seed=4)
    well_formed_frames([(int(p), s, e) for p, s, e in run.outputs])
    assert run.status == {"short_line": 1, "long_line": 0, "short_frame": 0, "long_frame": 0, "sof_mid_line": 1}


def beats_per_clock(credits):
    """Beats in 200 clocks (after 100 of start-up) of a controller and an output queue of
    ``credits`` entries, the input always valid and the output always ready."""
    m = Module()
    m.submodules.ctrl = ctrl = FrameController(8, W, H, flush=FLUSH, credits=credits)
    port = stream.Signature(frame_layout(8)).create()         # stands for a pipeline's `o`
    drive_output(m, ctrl, port, ctrl.valid)
    count = {"steps": 0}

    async def testbench(ctx):
        ctx.set(port.ready, 1)
        ctx.set(ctrl.i.valid, 1)
        k = 0
        for cycle in range(300):
            ctx.set(ctrl.i.payload, {"data": k % 256, "sof": int(k % (W * H) == 0), "eol": int(k % W == W - 1)})
            k += ctx.get(ctrl.i.ready)
            count["steps"] += cycle >= 100 and ctx.get(ctrl.step)
            await ctx.tick()

    sim = Simulator(m)
    sim.add_clock(1e-8)
    sim.add_testbench(testbench)
    sim.run()
    return count["steps"]


def test_credits_sustain_a_beat_per_clock():
    # A credit is out for 5 clocks after its beat is decided (decision, step, output register,
    # queue, return register): 6 sustain a beat per clock, 5 do not (hdl.framing.OUTPUT_CREDITS).
    assert beats_per_clock(OUTPUT_CREDITS) == 200
    assert beats_per_clock(6) == 200
    assert beats_per_clock(5) < 200
