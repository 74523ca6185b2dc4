"""cocotb 2.x testbench of an emdfx vector folder (``test_dut.py``, written by ``emdfx vectors``).

Run it with ``python run_cocotb.py`` in the folder (Verilator through ``cocotb_tools.runner``).
It needs only cocotb, cocotbext-axi and the folder: ``manifest.json`` (geometry, packing,
expected status and overflow), ``stimulus.hex`` and ``expected.hex`` (one word per beat,
``{tlast, tuser, tdata}``; edit ``expected.hex`` and the comparison follows it).

Tests:

* ``stream_bit_exact``: the whole stimulus through an AXI4-Stream source with random input
  pauses into a sink with random back-pressure (both from a seeded generator); every output
  word, ``tuser`` and ``tlast`` included, equals ``expected.hex``; the first mismatches are
  reported with frame/row/column. ``status`` is 0 and ``overflow`` the expected value.
* ``reset_mid_stream``: a reset in the middle of the stream, then the whole stimulus again,
  bit-exact (frame-0 semantics after reset).
* ``short_line_fault``, ``long_line_fault``, ``short_frame_fault``, ``long_frame_fault``,
  ``sof_mid_line_fault``: the five framing faults the hardware detects (docs/hardware-interface.md),
  each in the last frame of the stimulus, then one good frame: the output frames stay well formed
  (every line ``W`` beats with ``tlast``, ``H`` lines, ``tuser`` on the first beat only), the
  frames before the broken one are exact, and ``status`` holds exactly the fault's bits (a stray
  ``tuser`` mid-line sets ``sof_mid_line`` and ``short_line``, as documented).
* ``reset_after_fault``: a fault sets a status bit; a reset clears it, and the whole stimulus
  after it is bit-exact.

A folder exported with ``--external-stores`` has its frame stores as ports: the bench connects
each to a memory model with the documented timing (one clock read latency, the read data held
until the next read, read before write on the same edge).

A design with several output streams (``manifest.json`` ``streams``: the pixelEMD and the ESTMD
side by side) gets one sink per stream (``m_axis_<key>_*``), each with its own random
back-pressure, so each output pauses independently of the others; every test checks every
stream against its own ``expected_<key>.hex``, ``status_<key>`` and ``overflow_<key>``.

A protocol monitor runs in every test: ``m_axis_tvalid`` and the payload (``tdata``, ``tuser``,
``tlast``) held while ``tvalid & !tready`` (on both streams), and no X/Z on any output after
reset. Environment: ``EMDFX_SEED`` (pause generators), ``EMDFX_PAUSE`` (pause probability).
"""

import json
import os
import random

import cocotb
from cocotb.clock import Clock
from cocotb.triggers import ClockCycles, ReadOnly, RisingEdge, with_timeout
from cocotb.utils import get_sim_time
from cocotbext.axi import AxiStreamBus, AxiStreamFrame, AxiStreamSink, AxiStreamSource

HERE = os.path.dirname(os.path.abspath(__file__))
with open(os.path.join(HERE, "manifest.json")) as _fh:
    MANIFEST = json.load(_fh)
W, H, T = (MANIFEST["input"][k] for k in ("width", "height", "frames"))
#: The output streams: AXI prefix, expected file, geometry, status and overflow port names.
STREAMS = MANIFEST["streams"]
SEED = int(os.environ.get("EMDFX_SEED", MANIFEST["testbench"]["seed"]))
PAUSE = float(os.environ.get("EMDFX_PAUSE", "0.25"))
# status bits (docs/hardware-interface.md, hdl.framing.FramingStatus), low bit first
SHORT_LINE, LONG_LINE, SHORT_FRAME, LONG_FRAME, SOF_MID_LINE = (1 << k for k in range(5))
STORES = MANIFEST.get("external_stores") or {}
RESET_CYCLES = 4


def read_hex(path):
    """Words of a ``$readmemh`` file (``//`` comments and blank lines skipped)."""
    words = []
    with open(path) as fh:
        for line in fh:
            text = line.split("//", 1)[0].strip()
            if text:
                words.append(int(text, 16))
    return words


def beats(name, pack=None):
    """``[(tdata, tuser, tlast)]`` of ``<name>.hex`` (packing from the manifest, or ``pack``)."""
    pack = pack or MANIFEST["packing"][name]
    mask = (1 << pack["tdata_bits"]) - 1
    return [(w & mask, (w >> pack["tuser_bit"]) & 1, (w >> pack["tlast_bit"]) & 1)
            for w in read_hex(os.path.join(HERE, f"{name}.hex"))]


def lines_of(words):
    """Split beats at ``tlast`` into AXI4-Stream frames, one per line (``tuser`` per beat)."""
    lines, cur = [], []
    for beat in words:
        cur.append(beat)
        if beat[2]:
            lines.append(cur)
            cur = []
    if cur:
        lines.append(cur)
    return lines


def axis_frame(line):
    return AxiStreamFrame(tdata=[b[0] for b in line], tuser=[b[1] for b in line])


def received_beats(frame):
    """``[(tdata, tuser, tlast)]`` of a frame the sink received (``tuser`` list or one value)."""
    n = len(frame.tdata)
    tuser = frame.tuser if isinstance(frame.tuser, list) else [int(frame.tuser or 0)] * n
    return [(int(frame.tdata[k]), int(tuser[k]), int(k == n - 1)) for k in range(n)]


def pauses(rng, p):
    """Endless seeded pause pattern: True (pause) with probability ``p`` each cycle."""
    while True:
        yield rng.random() < p


class Bench:
    """Clock, reset, source, sink and protocol monitor around the DUT."""

    def __init__(self, dut, seed):
        self.dut = dut
        self.errors = []
        rng = random.Random(seed)
        dut.aresetn.value = 0
        Clock(dut.aclk, 10, unit="ns").start()
        # byte_lanes=1: one beat is one sample, whatever the tdata width (no tkeep).
        self.source = AxiStreamSource(AxiStreamBus.from_prefix(dut, "s_axis"), dut.aclk, dut.aresetn,
                                      reset_active_level=False, byte_lanes=1)
        self.sinks = [AxiStreamSink(AxiStreamBus.from_prefix(dut, st["port"]), dut.aclk, dut.aresetn,
                                    reset_active_level=False, byte_lanes=1) for st in STREAMS]
        self.source.set_pause_generator(pauses(random.Random(rng.random()), PAUSE))
        for sink in self.sinks:     # each output stream pauses on its own pattern
            sink.set_pause_generator(pauses(random.Random(rng.random()), PAUSE))
        self.rng = rng
        self.out_of_reset = False
        cocotb.start_soon(self.monitor())
        for name in STORES:
            cocotb.start_soon(self.memory(name))

    async def memory(self, name):
        """Memory model of an external frame store (hdl.frame_store.FrameStorePort timing): on an
        edge with ``read_en`` the word at ``read_addr`` appears on ``read_data`` after the edge and
        stays until the next read; a write of the same edge is not seen (read before write)."""
        d = self.dut
        port = {f: getattr(d, f"{name}_{f}") for f in ("read_addr", "read_en", "read_data", "write_addr",
                                                       "write_data", "write_en")}
        words = {}
        port["read_data"].value = 0
        await RisingEdge(d.aclk)
        while True:
            await ReadOnly()                  # what the next edge samples
            read = str(port["read_en"].value) == "1"
            write = str(port["write_en"].value) == "1"
            raddr = int(port["read_addr"].value) if read else None
            waddr, wdata = (int(port["write_addr"].value), int(port["write_data"].value)) if write else (None, None)
            await RisingEdge(d.aclk)
            if read:
                port["read_data"].value = words.get(raddr, 0)
            if write:
                words[waddr] = wdata

    async def reset(self):
        self.dut.aresetn.value = 0
        self.out_of_reset = False
        await ClockCycles(self.dut.aclk, RESET_CYCLES)
        self.source.clear()
        for sink in self.sinks:
            sink.clear()
        self.dut.aresetn.value = 1
        await RisingEdge(self.dut.aclk)
        self.out_of_reset = True

    def _sample(self, prefix):
        d = self.dut
        return tuple(getattr(d, f"{prefix}_{s}").value for s in ("tvalid", "tready", "tdata", "tuser", "tlast"))

    async def monitor(self):
        """AXI4-Stream handshake rules on both streams and no X/Z on the outputs after reset."""
        d = self.dut
        outputs = [d.s_axis_tready]
        for st in STREAMS:
            outputs += [getattr(d, f"{st['port']}_{s}") for s in ("tvalid", "tdata", "tuser", "tlast")]
            outputs += [getattr(d, n) for n in (st["status"], st["overflow"]) if n]
        prev = {}
        while True:
            await RisingEdge(d.aclk)
            await ReadOnly()
            if not (self.out_of_reset and str(d.aresetn.value) == "1"):
                prev = {}
                continue
            for sig in outputs:
                if any(c not in "01" for c in str(sig.value)):
                    self.error(f"{sig._name} = {sig.value} (X/Z) after reset")
            for prefix in [st["port"] for st in STREAMS] + ["s_axis"]:
                cur = [str(v) for v in self._sample(prefix)]
                old = prev.get(prefix)
                if old is not None and old[0] == "1" and old[1] == "0":
                    if cur[0] != "1":
                        self.error(f"{prefix}_tvalid dropped before tready")
                    elif cur[2:] != old[2:]:
                        self.error(f"{prefix} payload changed while tvalid & !tready: {old[2:]} -> {cur[2:]}")
                prev[prefix] = cur

    def error(self, message):
        if len(self.errors) < 20:
            self.dut._log.error("PROTOCOL %s (at %d ns)", message, get_sim_time("ns"))
        self.errors.append(message)

    async def send_lines(self, lines):
        for line in lines:
            await self.source.send(axis_frame(line))

    async def receive(self, n_lines, cycles):
        """``n_lines[k]`` lines from sink ``k``, all sinks at once (fails after ``cycles`` clock periods)."""
        async def take(sink, n):
            return [await sink.recv() for _ in range(n)]

        async def take_all():
            tasks = [cocotb.start_soon(take(sink, n)) for sink, n in zip(self.sinks, n_lines)]
            return [await task for task in tasks]
        return await with_timeout(take_all(), cycles * 10, "ns")

    async def drain(self):
        """Wait until the source is idle and the DUT has flushed (a frame's worth of margin)."""
        await self.source.wait()
        await ClockCycles(self.dut.aclk, int((2 * MANIFEST["flush"] + 64 + W * H) / max(0.05, 1 - PAUSE)))

    def check_protocol(self):
        assert not self.errors, f"{len(self.errors)} protocol violations, first: {self.errors[:5]}"


def budget(n_beats):
    """Clock periods for ``n_beats`` input beats with pauses and back-pressure (with margin)."""
    return int(4 * (n_beats + (T + 2) * (MANIFEST["flush"] + 64)) / max(0.05, 1 - PAUSE) ** 2) + 10_000


def expected_beats(st):
    """The beats of stream ``st``'s expected file."""
    return beats(st["expected"], st["packing"])


def label(st):
    """``""`` or ``"<key> "``: how messages name a stream of a several-stream design."""
    return f"{st['key']} " if st["key"] else ""


def compare(got, want, log, st):
    """Mismatch count of two beat lists of stream ``st``, the first ones logged with frame/row/column."""
    bad = 0
    w_out = st["width"]
    frame_beats = w_out * st["height"]
    for k, (g, e) in enumerate(zip(got, want)):
        if g != e:
            if bad < 10:
                f, r, c = k // frame_beats, (k % frame_beats) // w_out, k % w_out
                log.error("MISMATCH %sframe %d row %d col %d: got tdata=%#x tuser=%d tlast=%d, "
                          "expected tdata=%#x tuser=%d tlast=%d", label(st), f, r, c, *g, *e)
            bad += 1
    return bad + abs(len(got) - len(want))


async def run_whole_stream(bench):
    stim = beats("stimulus")
    wants = [expected_beats(st) for st in STREAMS]
    out_lines = [len(lines_of(want)) for want in wants]
    cocotb.start_soon(bench.send_lines(lines_of(stim)))
    received = await bench.receive(out_lines, budget(len(stim)))
    await bench.drain()
    d = bench.dut
    for st, sink, want, frames, n_lines in zip(STREAMS, bench.sinks, wants, received, out_lines):
        got = [b for f in frames for b in received_beats(f)]
        bad = compare(got, want, d._log, st)
        assert bad == 0, f"{label(st)}{bad} mismatching output words of {len(want)}"
        assert sink.count() == 0, f"{label(st)}{sink.count()} output lines beyond the {n_lines} expected"
        status = int(getattr(d, st["status"]).value)
        assert status == MANIFEST["testbench"]["expected_status"], f"{st['status']} = {status:#x}"
        if st["overflow"]:
            overflow = int(getattr(d, st["overflow"]).value)
            assert overflow == st["expected_overflow"], f"{st['overflow']} = {overflow:#x}"
        d._log.info("%s%d output words bit-exact", label(st), len(want))


@cocotb.test()
async def stream_bit_exact(dut):
    bench = Bench(dut, SEED)
    await bench.reset()
    await run_whole_stream(bench)
    bench.check_protocol()


@cocotb.test()
async def reset_mid_stream(dut):
    bench = Bench(dut, SEED + 1)
    await bench.reset()
    stim = beats("stimulus")
    sender = cocotb.start_soon(bench.send_lines(lines_of(stim)))
    # Somewhere in the second half of the stream: state in every stage, output in flight.
    await ClockCycles(dut.aclk, bench.rng.randrange(len(stim) // 2, len(stim)))
    sender.cancel()
    await bench.reset()
    await run_whole_stream(bench)
    bench.check_protocol()


def faulty_lines(kind):
    """Input lines: the stimulus with one framing fault of ``kind`` in its last frame, then the
    first frame again (the restart); returns ``(lines, status bits the fault sets)``."""
    lines = lines_of(beats("stimulus"))
    bad_frame = T - 1
    bad = bad_frame * H + H // 2              # a line in the middle of the last frame
    first_line = bad_frame * H
    if kind == "short_line":                  # tlast before the last column
        cut = lines[bad][:max(1, W // 2)]
        lines[bad] = cut[:-1] + [(cut[-1][0], cut[-1][1], 1)]
        bits = SHORT_LINE
    elif kind == "long_line":                 # no tlast on the last column: two lines in one
        lines[bad] = lines[bad][:-1] + [(lines[bad][-1][0], 0, 0)] + lines[bad + 1]
        del lines[bad + 1]
        bits = LONG_LINE
    elif kind == "short_frame":               # the next frame's tuser after H // 2 lines
        del lines[first_line + max(1, H // 2):first_line + H]
        bits = SHORT_FRAME
    elif kind == "long_frame":                # one line more than H, without tuser
        lines.insert(first_line + H, [(b[0], 0, b[2]) for b in lines[first_line + H - 1]])
        bits = LONG_FRAME
    elif kind == "sof_mid_line":              # a stray tuser inside a good line
        k = max(1, W // 2)
        lines[bad] = lines[bad][:k] + [(lines[bad][k][0], 1, lines[bad][k][2])] + lines[bad][k + 1:]
        bits = SOF_MID_LINE | SHORT_LINE      # the frame it starts ends its first line early
    else:
        raise ValueError(kind)
    return lines + lines_of(beats("stimulus"))[:H], bits


async def run_fault(dut, kind, seed):
    bench = Bench(dut, seed)
    await bench.reset()
    lines, bits = faulty_lines(kind)
    await bench.send_lines(lines)
    await bench.drain()
    log = dut._log
    for st, sink in zip(STREAMS, bench.sinks):
        w_out, h_out, name = st["width"], st["height"], label(st)
        got = [received_beats(sink.recv_nowait()) for _ in range(sink.count())]
        for k, line in enumerate(got):
            assert len(line) == w_out, f"{name}output line {k}: {len(line)} beats, expected {w_out}"
            first = k % h_out == 0
            assert [b[1] for b in line] == [int(first)] + [0] * (w_out - 1), \
                f"{name}output line {k}: tuser {[b[1] for b in line]}"
        assert len(got) % h_out == 0, f"{name}{len(got)} output lines: not whole frames of {h_out}"
        # Output frames finished before the broken input frame began are the exact results.
        want = expected_beats(st)
        exact = max(0, T - 2 - st["frame_delay"]) * w_out * h_out
        flat = [b for line in got for b in line]
        mismatches = compare(flat[:exact], want[:exact], log, st)
        assert mismatches == 0, f"{name}{mismatches} mismatches in the output frames before the fault"
        status = int(getattr(dut, st["status"]).value)
        assert status == bits, f"{st['status']} = {status:#x}, expected {bits:#x} ({kind})"
        log.info("%s%d output frames well formed after a %s fault in frame %d; status %#x",
                 name, len(got) // h_out, kind, T - 1, status)
    bench.check_protocol()
    return bench


@cocotb.test()
async def short_line_fault(dut):
    await run_fault(dut, "short_line", SEED + 2)


@cocotb.test()
async def long_line_fault(dut):
    await run_fault(dut, "long_line", SEED + 3)


@cocotb.test()
async def short_frame_fault(dut):
    await run_fault(dut, "short_frame", SEED + 4)


@cocotb.test()
async def long_frame_fault(dut):
    await run_fault(dut, "long_frame", SEED + 5)


@cocotb.test()
async def sof_mid_line_fault(dut):
    await run_fault(dut, "sof_mid_line", SEED + 6)


@cocotb.test()
async def reset_after_fault(dut):
    bench = await run_fault(dut, "long_line", SEED + 7)
    await bench.reset()
    for st in STREAMS:
        status = int(getattr(dut, st["status"]).value)
        assert status == 0, f"{st['status']} = {status:#x} after reset"
    await run_whole_stream(bench)
    bench.check_protocol()
