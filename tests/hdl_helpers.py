"""Helpers of the hdl tests (not a test module): stream testbench steps, drivers, fault builders.

The testbench steps and the PixelEMD driver live in :mod:`hdl.simulate` (the ``emdfx check``
command uses them too); this module re-exports them and adds what only tests need: clips with
framing faults and the expected results around them.
"""

import random
import re

import numpy as np
from amaranth.hdl import ClockDomain, Module, Signal
from amaranth.sim import Simulator

import fixedpoint
from hdl.hysteresis import frame_delay
from hdl.simulate import (RESULT_NAMES, frame_beats, run_pixel_emd, simulate_stream, split_frames,
                          stream_get, stream_put)

__all__ = ["stream_put", "stream_get", "frame_beats", "split_frames", "simulate_stream", "run_pixel_emd",
           "RESULT_NAMES", "FAULTS", "faulty_beats", "fault_pixels", "expected_after_fault", "model_outputs",
           "assert_same", "run_beats", "raster_beats", "simulate"]

#: Framing faults that :func:`faulty_beats` injects, with the status bit each must set.
FAULTS = {
    "short_line": "short_line",      # a line ends (eol) two pixels early
    "long_line": "long_line",        # a line has one pixel too many
    "short_frame": "short_frame",    # the frame stops a line early; the next sof comes early
    "long_frame": "long_frame",      # the frame has one extra line
    "sof_mid_line": "sof_mid_line",  # the frame stops inside a line and the next sof comes
}


def faulty_beats(frames, kind, at):
    """Beats of ``frames`` with fault ``kind`` in frame ``at`` (see :data:`FAULTS`).

    Returns ``(beats, good, restart)``: the beat list, the number of frames received complete
    before the fault, and the frame at whose sof the design restarts.
    """
    frames = np.asarray(frames)
    T, H, W = frames.shape
    beats = []
    for t in range(T):
        fb = frame_beats(frames[t:t + 1])
        if t != at:
            beats += fb
            continue
        row = H - 1   # late in the frame, so that its output (8/18) is already being sent
        if kind == "short_line":
            k = row * W + W - 3
            fb[k] = (fb[k][0], fb[k][1], 1)     # eol two pixels early; the rest still follows
            beats += fb[:k + 1] + fb[k + 3:]
        elif kind == "long_line":
            k = row * W + W - 1
            beats += fb[:k] + [(fb[k][0], 0, 0), (17, 0, 1)] + fb[k + 1:]
        elif kind == "short_frame":
            beats += fb[:(H - 1) * W]
        elif kind == "long_frame":
            beats += fb + [(33, 0, int(x == W - 1)) for x in range(W)]
        elif kind == "sof_mid_line":
            beats += fb[:row * W + W // 2]
        else:
            raise ValueError(kind)
    good = at + 1 if kind == "long_frame" else at
    return beats, good, at + 1


def model_outputs(frames, config):
    """``fixedpoint.pixel_emd`` outputs as the hardware emits them (26: without the last frame)."""
    ref = fixedpoint.pixel_emd(np.ascontiguousarray(frames), config)
    n = max(0, frames.shape[0] - frame_delay(config.params.neighborhood))
    return {name: getattr(ref, name)[:n] for name in RESULT_NAMES}


def fault_pixels(kind, height, width):
    """Pixels of the faulty frame of :func:`faulty_beats` taken before its fault is seen (the
    padding of the frame cycle starts there); None for a long frame (seen at the next cycle's
    first pixel: no padding)."""
    row = height - 1
    return {"short_line": row * width + width - 3, "long_line": row * width + width - 1,
            "short_frame": (height - 1) * width, "sof_mid_line": row * width + width // 2,
            "long_frame": None}[kind]


def expected_after_fault(frames, config, good, restart, *, padded_from=None):
    """Complete output frames expected around a fault: the run before it, then the restarted run.

    ``padded_from``: the output frame in flight at the fault is completed (hdl.framing); it is
    the model's up to raster position ``padded_from`` (the first padding beat minus the lag of
    the output), zeros from there on.
    """
    parts = [model_outputs(frames[:good], config)] if good >= 2 else []
    if padded_from is not None:
        flight = {name: v[-1:].copy() for name, v in model_outputs(frames[:good + 1], config).items()}
        for v in flight.values():
            v.reshape(-1)[max(0, padded_from):] = 0
        parts.append(flight)
    parts.append(model_outputs(frames[restart:], config))
    return {name: np.concatenate([p[name] for p in parts]) for name in RESULT_NAMES}


def assert_same(hw_arrays, expected):
    """Every output array equal; the message names the first mismatching output and pixel."""
    for name in RESULT_NAMES:
        got, want = hw_arrays[name], expected[name]
        assert got.shape == want.shape, f"{name}: hardware gave {got.shape[0]} frames, model {want.shape[0]}"
        bad = np.argwhere(got != want)
        assert bad.size == 0, (f"{name}: {len(bad)} mismatches, first at (t, y, x) = {tuple(bad[0])}: "
                               f"hardware {got[tuple(bad[0])]}, model {want[tuple(bad[0])]}")


def run_beats(dut, beats, read, *, en=None, stall=0.0, seed=0, garbage=None):
    """Drive an enable-gated component beat by beat; return what ``read`` shows on each beat.

    Parameters
    ----------
    dut : Elaboratable
    beats : list of list
        Per beat, ``[(port, value), ...]`` to apply (ports are the component's members).
    read : dict
        ``{name: port}`` to sample on every beat, after the inputs settle and before the clock edge.
    en : Signal, optional
        The beat enable (default ``dut.en``, if any); held low on stall cycles.
    stall : float
        Probability of a stall cycle before each beat; during stalls the inputs named in
        ``garbage`` (``[(port, rng -> value), ...]``) take random values, which must change nothing.
    """
    if en is None:
        en = dut.en if hasattr(dut, "en") else Signal(name="unused_en")   # combinational units
    rng = random.Random(seed)
    garbage = garbage or []
    out = []

    async def testbench(ctx):
        for beat in beats:
            while stall and rng.random() < stall:
                ctx.set(en, 0)
                for port, make in garbage:
                    ctx.set(port, make(rng))
                await ctx.tick()
            for port, value in beat:
                ctx.set(port, value)
            ctx.set(en, 1)
            out.append({name: ctx.get(port) for name, port in read.items()})
            await ctx.tick()

    simulate(dut, testbench)
    return out


def simulate(dut, *testbenches):
    """Run async testbenches on ``dut`` with a ``sync`` clock (also for combinational units)."""
    top = Module()
    top.domains.sync = ClockDomain("sync")
    top.submodules.dut = dut
    sim = Simulator(top)
    sim.add_clock(1e-8)
    for tb in testbenches:
        sim.add_testbench(tb)
    sim.run()


def raster_beats(width, height, flush, cycles):
    """Positions of ``cycles`` frame cycles: ``(cycle, pos, y, x)`` per beat, ``pos`` 0..W*H+flush-1."""
    return [(c, p, *divmod(p, width)) for c in range(cycles) for p in range(width * height + flush)]


def docstring_lag_table(doc):
    """Rows ``(lag, key, default)`` of the stage-lag table in a design's module docstring.

    The table is the literal block whose header line starts with ``lag`` and ``key``; ``lag`` is
    the text of the first column, ``default`` the bracketed last column (``None`` without one).
    Continuation lines (indented further than the rows) are skipped.
    """
    lines = doc.splitlines()
    start = next(k for k, line in enumerate(lines) if re.match(r"\s+lag\s+key\s", line))
    indent = len(lines[start]) - len(lines[start].lstrip())
    rows = []
    for line in lines[start + 1:]:
        if not line.strip():
            break
        if line[indent] == " ":
            continue
        cols = re.split(r"\s{2,}", line.strip())
        default = cols[-1][1:-1] if cols[-1].startswith("[") else None
        rows.append((cols[0], cols[1], default))
    return rows


def evaluate_lag(text, names):
    """Value of a lag column such as ``(s+1) W + s + 24 + q`` (juxtaposition is a product)."""
    expr = re.sub(r"(\)|\w)\s+(?=\(|[A-Za-z_])", r"\1*", text.strip())
    return eval(expr, {"__builtins__": {}}, dict(names))   # noqa: S307 (a docstring of this repo)
