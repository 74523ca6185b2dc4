"""Running the stream designs in the Amaranth simulator: testbench helpers and drivers.

- :func:`stream_put` / :func:`stream_get`: one transfer on an :mod:`amaranth.lib.stream`
  interface from an async testbench, with optional random stalls (``valid`` / ``ready`` held low
  for a random number of cycles, each cycle with probability ``stall``).
- :func:`frame_beats` / :func:`split_frames`: a clip as a list of ``(pixel, sof, eol)`` beats, and
  an output beat list cut into complete frames at its ``sof`` bits.
- :func:`simulate_stream`: drive a list of input beats through a design with an ``i``/``o`` frame
  stream (random input gaps, random output back-pressure, optional resets), collect the output
  beats, the ``status``/``overflow`` members and cycle counts.
- :func:`run_pixel_emd` / :func:`run_estmd`: :class:`hdl.PixelEMD` / :class:`hdl.ESTMD` on a clip,
  results as ``(T', H, W)`` int64 arrays (receptor frames for the ESTMD) under the integer
  model's names, ready to compare with ``fixedpoint.pixel_emd`` / ``fixedpoint.estmd``.
"""

import dataclasses
import random
from contextlib import nullcontext

import numpy as np
from amaranth.hdl import ClockDomain, Module
from amaranth.sim import Simulator

from .estmd import DEBUG_FIELDS, ESTMD, RESULT_FIELDS as _ESTMD_FIELDS
from .pixel_emd import RESULT_FIELDS as _PIXEL_EMD_FIELDS, PixelEMD

__all__ = ["stream_put", "stream_get", "frame_beats", "split_frames", "StreamRun", "simulate_stream",
           "HardwareRun", "results_to_arrays", "run_pixel_emd", "run_estmd",
           "RESULT_NAMES", "ESTMD_NAMES", "ESTMD_DEBUG_NAMES"]

#: Fields of the PixelEMD output sample, in payload order (:func:`hdl.pixel_emd.result_layout`).
RESULT_NAMES = _PIXEL_EMD_FIELDS
#: Fields of the ESTMD output sample (``debug=True`` adds the others), in payload order.
ESTMD_NAMES = _ESTMD_FIELDS
ESTMD_DEBUG_NAMES = _ESTMD_FIELDS + DEBUG_FIELDS


async def stream_put(ctx, stream, payload, *, stall=0.0, rng=None):
    """Offer ``payload`` on ``stream`` (a source), after random idle cycles, until it is taken."""
    if stall:
        while rng.random() < stall:
            ctx.set(stream.valid, 0)
            await ctx.tick()
    ctx.set(stream.payload, payload)
    ctx.set(stream.valid, 1)
    await ctx.tick().until(stream.ready)
    ctx.set(stream.valid, 0)


async def stream_get(ctx, stream, *, stall=0.0, rng=None):
    """Take one payload from ``stream`` (a sink), holding ``ready`` low on random cycles."""
    while True:
        ready = not (stall and rng.random() < stall)
        ctx.set(stream.ready, ready)
        _, _, valid, payload = await ctx.tick().sample(stream.valid, stream.payload)
        if ready and valid:
            ctx.set(stream.ready, 0)
            return payload


def frame_beats(frames):
    """Raster beats ``(pixel, sof, eol)`` of a ``(T, H, W)`` clip."""
    frames = np.asarray(frames)
    T, H, W = frames.shape
    beats = []
    for t in range(T):
        for y in range(H):
            for x in range(W):
                beats.append((int(frames[t, y, x]), int(y == 0 and x == 0), int(x == W - 1)))
    return beats


def split_frames(beats, width, height):
    """Complete frames of an output beat list ``[(sample, sof, eol), ...]``.

    A frame starts at a ``sof`` beat and is complete when it has ``width * height`` beats with
    ``eol`` exactly at the line ends. Returns ``(frames, incomplete)``: the complete frames (each
    a list of samples in raster order) and the number of broken pieces (frames cut short by the
    next ``sof`` or the end, malformed frames, runs of beats outside any frame).
    """
    frames, incomplete, current, stray = [], 0, None, False
    n = width * height
    for sample, sof, eol in beats:
        if sof:
            incomplete += current is not None
            current, stray = [], False
        elif current is None:
            incomplete += not stray
            stray = True
            continue
        current.append((sample, eol))
        if len(current) == n:
            if all(e == (k % width == width - 1) for k, (_, e) in enumerate(current)):
                frames.append([s for s, _ in current])
            else:
                incomplete += 1
            current = None
    incomplete += current is not None
    return frames, incomplete


@dataclasses.dataclass
class StreamRun:
    """What :func:`simulate_stream` observed."""

    outputs: list            # (payload Const, sof, eol) per output beat
    status: dict             # status member field -> int at the end
    overflow: dict           # overflow member field -> int at the end (empty without one)
    cycles: int              # clock cycles simulated until the last output
    sof_cycles: list         # cycle at which each input sof was accepted


def _fields(ctx, member):
    value = ctx.get(member)
    return {name: int(getattr(value, name)) for name in member.shape().members}


def simulate_stream(dut, beats, *, stall=0.0, out_stall=None, seed=0, expect=None, resets=(),
                    vcd=None, max_cycles=None):
    """Drive input beats through ``dut`` (members ``i``, ``o``, ``status``) and collect outputs.

    Parameters
    ----------
    dut : wiring.Component
        Input stream ``i`` with payload ``{data, sof, eol}``, output stream ``o`` likewise,
        ``status`` (and optionally ``overflow``) struct members.
    beats : list of (int, int, int)
        Input ``(data, sof, eol)`` in order.
    stall, out_stall : float
        Probability that a cycle is an input gap / an output back-pressure cycle
        (``out_stall`` defaults to ``stall``).
    seed : int
        Seed of the stall patterns.
    expect : int, optional
        Stop after this many output beats; otherwise stop when no output came for a while after
        the last input.
    resets : iterable of int
        Input beat indices before which the design is reset for one cycle.
    vcd : str or path, optional
        Write a VCD trace.
    max_cycles : int, optional
        Fail (RuntimeError) if the run needs more cycles.
    """
    out_stall = stall if out_stall is None else out_stall
    rng_in, rng_out = random.Random(seed), random.Random(seed + 1_000_003)
    resets = set(resets)
    top = Module()
    top.domains.sync = cd = ClockDomain("sync")
    top.submodules.dut = dut
    sim = Simulator(top)
    sim.add_clock(1e-8, domain="sync")
    if max_cycles is None:
        max_cycles = int((len(beats) * 4 + 20_000) / (1 - max(stall, out_stall)) ** 2)
    quiet = int(4 * (getattr(dut, "period", 256) + 64) / (1 - max(stall, out_stall)))
    state = {"cycle": 0, "done": False, "last_out": 0}
    outputs, sof_cycles = [], []

    async def clock(ctx):
        async for _ in ctx.tick():
            state["cycle"] += 1
            if state["cycle"] > max_cycles:
                raise RuntimeError(f"simulation exceeded {max_cycles} cycles "
                                   f"({len(outputs)} outputs so far)")

    async def producer(ctx):
        for k, (value, sof, eol) in enumerate(beats):
            if k in resets:
                ctx.set(dut.i.valid, 0)
                ctx.set(cd.rst, 1)
                await ctx.tick()
                ctx.set(cd.rst, 0)
            await stream_put(ctx, dut.i, {"data": value, "sof": sof, "eol": eol}, stall=stall, rng=rng_in)
            if sof:
                sof_cycles.append(state["cycle"])
        state["done"] = True

    result = {}

    async def consumer(ctx):
        while True:
            if ((expect is not None and len(outputs) >= expect)
                    or (expect is None and state["done"] and state["cycle"] - state["last_out"] > quiet)):
                result["status"] = _fields(ctx, dut.status)
                result["overflow"] = _fields(ctx, dut.overflow) if hasattr(dut, "overflow") else {}
                return
            ready = not (out_stall and rng_out.random() < out_stall)
            ctx.set(dut.o.ready, ready)
            _, _, valid, payload = await ctx.tick().sample(dut.o.valid, dut.o.payload)
            if ready and valid:
                outputs.append((payload.data, int(payload.sof), int(payload.eol)))
                state["last_out"] = state["cycle"]

    sim.add_process(clock)
    sim.add_testbench(producer)
    sim.add_testbench(consumer)
    with (sim.write_vcd(str(vcd)) if vcd is not None else nullcontext()):
        sim.run()

    return StreamRun(outputs, result["status"], result["overflow"], state["last_out"], sof_cycles)


@dataclasses.dataclass
class HardwareRun:
    """:func:`run_pixel_emd` / :func:`run_estmd` results.

    ``arrays`` maps each field of the design's ``result_layout`` (pixelEMD ``mask, dh, dv, c, d``;
    ESTMD ``output``, with ``debug`` also ``lmc, li_on, li_off``) to an int64 ``(T', H, W)`` array
    of the complete output frames; ``incomplete`` counts output frames that were cut short.
    """

    arrays: dict
    incomplete: int
    status: dict
    overflow: dict
    cycles: int
    sof_cycles: list
    design: object


def results_to_arrays(frames, height, width, names=RESULT_NAMES):
    """Output samples of complete frames -> dict of int64 ``(T', H, W)`` arrays, one per field in
    ``names`` (the design's ``result_layout`` fields)."""
    arrays = {name: np.zeros((len(frames), height, width), dtype=np.int64) for name in names}
    for t, samples in enumerate(frames):
        for k, s in enumerate(samples):
            y, x = divmod(k, width)
            for name in names:
                arrays[name][t, y, x] = int(getattr(s, name))
    return arrays


def run_pixel_emd(config, frames=None, *, beats=None, width=None, height=None, stall=0.0, out_stall=None,
                  seed=0, resets=(), vcd=None, **design_options):
    """Run :class:`hdl.PixelEMD` in the simulator.

    Give either a clip ``frames`` (uint8 ``(T, H, W)``) or explicit input ``beats`` with
    ``width`` and ``height`` (for framing faults). Without faults the run stops after the
    expected number of outputs (``T - 1`` frames for neighbourhood 26, else ``T``).
    """
    expect = None
    if frames is not None:
        frames = np.asarray(frames)
        T, height, width = frames.shape
        beats = frame_beats(frames)
    dut = PixelEMD(config, width, height, **design_options)
    if frames is not None and not resets:
        expect = max(0, T - dut.frame_delay) * height * width
    run = simulate_stream(dut, beats, stall=stall, out_stall=out_stall, seed=seed, expect=expect,
                          resets=resets, vcd=vcd)
    done, incomplete = split_frames(run.outputs, width, height)
    return HardwareRun(results_to_arrays(done, height, width, tuple(dut.result_layout.members)), incomplete,
                       run.status, run.overflow, run.cycles, run.sof_cycles, dut)



def run_estmd(config, frames=None, *, beats=None, width=None, height=None, stall=0.0, out_stall=None,
              seed=0, resets=(), vcd=None, **design_options):
    """Run :class:`hdl.ESTMD` in the simulator.

    Give either a clip ``frames`` (uint8 ``(T, H, W)``) or explicit input ``beats`` with
    ``width`` and ``height`` (for framing faults). Without faults the run stops after ``T``
    output frames. ``arrays`` are ``(T', H // k, W // k)`` (receptor frames) under the integer
    model's names (``output``; with ``debug=True`` also ``lmc, li_on, li_off``).
    """
    expect = None
    if frames is not None:
        frames = np.asarray(frames)
        T, height, width = frames.shape
        beats = frame_beats(frames)
    dut = ESTMD(config, width, height, **design_options)
    if frames is not None and not resets:
        expect = T * dut.out_width * dut.out_height
    run = simulate_stream(dut, beats, stall=stall, out_stall=out_stall, seed=seed, expect=expect,
                          resets=resets, vcd=vcd)
    done, incomplete = split_frames(run.outputs, dut.out_width, dut.out_height)
    names = tuple(dut.result_layout.members)
    return HardwareRun(results_to_arrays(done, dut.out_height, dut.out_width, names), incomplete, run.status,
                       run.overflow, run.cycles, run.sof_cycles, dut)
