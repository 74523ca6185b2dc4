# amaranth: UnusedElaboratable=no
"""hdl.framing: raster counters and the frame controller (beats, flush, frame index, framing errors)."""

import random

import numpy as np
import pytest
from amaranth.sim import Simulator

from hdl.framing import FrameController, RasterCounter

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
        while state["idle"] < 50:
            free = rng.random() >= stall
            ctx.set(dut.free_next, free)
            _, _, step, pos, data, frame = await ctx.tick().sample(dut.step, dut.pos, dut.data, dut.frame)
            if step:
                steps.append((pos, data, frame))
            assert not ctx.get(dut.step) or free     # a beat only when the pipeline is free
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


@pytest.mark.parametrize("kind", list(FAULTS))
def test_framing_error_sets_its_bit_and_restarts_at_next_sof(kind):
    frames = np.random.default_rng(2).integers(0, 256, (4, H, W), dtype=np.uint8)
    beats, good, restart = faulty_beats(frames, kind, 1)
    steps, status = run_controller(beats, seed=3)
    want = frame_steps(frames[0], 0)
    want += frame_steps(frames[1], 1, PROCESSED[kind], flush=kind == "long_frame")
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
    # port's valid/payload act one slice later, and `free_next` one clock later.
    dut = FrameController(8, W, H, flush=FLUSH)
    rng = random.Random(11)
    frames = np.arange(4 * H * W).reshape(4, H, W) % 256
    beats, _, _ = faulty_beats(frames, "short_line", 1)
    seen = {"step": 0, "restart": 0, "checked": 0}

    async def testbench(ctx):
        k = 0
        while k < len(beats):
            value, sof, eol = beats[k]
            valid = rng.random() < 0.8
            free = rng.random() < 0.8
            ctx.set(dut.free_next, free)
            ctx.set(dut.i.payload, {"data": value, "sof": sof, "eol": eol})
            ctx.set(dut.i.valid, valid)
            before = (ctx.get(dut.step), ctx.get(dut.restart), ctx.get(dut.i.ready))
            # flip this cycle's handshake and framing bits: nothing may follow them combinationally
            ctx.set(dut.i.valid, not valid)
            ctx.set(dut.i.payload, {"data": value ^ 0xFF, "sof": 1 - sof, "eol": 1 - eol})
            ctx.set(dut.free_next, not free)
            assert (ctx.get(dut.step), ctx.get(dut.restart), ctx.get(dut.i.ready)) == before
            ctx.set(dut.free_next, free)
            ctx.set(dut.i.valid, valid)
            ctx.set(dut.i.payload, {"data": value, "sof": sof, "eol": eol})
            seen["step"] += before[0]
            seen["restart"] += before[1]
            seen["checked"] += 1
            k += valid and before[2]
            await ctx.tick()

    sim = Simulator(dut)
    sim.add_clock(1e-8)
    sim.add_testbench(testbench)
    sim.run()
    assert seen["step"] > 2 * H * W and seen["restart"] == 1
