"""Per-pixel temporal state: one word per pixel behind a documented read/write port.

A pipeline keeps what it must remember from one frame to the next (the previous pixel, earlier
hysteresis bits, the mask history or the recursive filter states) in a *frame store*: one word
per pixel, addressed by the linear position ``y * width + x``.

The port (:class:`FrameStorePort`, members seen from the pipeline):

``read_addr``, ``read_en`` (out)  on a clock edge where ``read_en`` is high, the store samples the
                                  word at ``read_addr``
``read_data`` (in)                that word, from the cycle after the edge until the next read
                                  (held while ``read_en`` is low); a write of the same address on
                                  the same edge is *not* seen (read-before-write)
``write_addr``, ``write_data``,   on a clock edge where ``write_en`` is high, the word at
``write_en`` (out)                ``write_addr`` becomes ``write_data``

Access pattern, which an external memory may rely on: the pipeline reads every address exactly
once per frame, in raster order ``0, 1, ..., width * height - 1``, and writes them in the same
order a fixed number of beats later (at least one), so the read of an address always precedes
its write and the next read of it comes a whole frame cycle after. Enables are high only on
beats, never for addresses outside the frame. A DRAM-backed store can therefore be a read
prefetch FIFO plus a write FIFO, as long as ``read_data`` is there one cycle after ``read_en``
(stall the pipeline's beat otherwise).

:class:`FrameStore` is exactly this port (the model of an external memory that tests wire to a
design's ports): the word in memories of at most :data:`~hdl.line_buffer.MEMORY_WORD_BITS` bits
(:func:`memory_widths`; the low bits in the first), each with one synchronous read port and one
write port on the same addresses. A wider block-RAM word would be the ECP5 DP16KD's 36-bit mode,
whose output register the register packing (:mod:`fpga.register_packing`) cannot use: 5.6 ns
clock to output before any route. Its contents are not reset: the pipelines never use a stored
word before they have written it in the current run (the first frame after a (re)start ignores
``read_data``).

:class:`BankedFrameStore` is the on-chip store the pipelines build. A store of a whole frame
(129600 words at 480x270) is dozens of block RAMs in depth; as one memory, synthesis puts a depth
multiplexer behind the blocks, so no register can follow a block directly: the read costs the
block's unregistered clock to output (5.8 ns on the ECP5) and the multiplexer before the first
register (the pixelEMD at 480x270 on the ECP5-85k: 80 MHz). The banked store cuts each memory
in depth into *banks* of one block depth (:func:`bank_depth`: the block aspect that holds the
word in the fewest blocks, so a bank is one column of blocks with no multiplexer inside), reads
every bank into a register of its own (the block's output register, where the register packing
moves it) and selects the bank from those registers into one more register (an AND-OR with a
registered one-hot bank select). Its read therefore
takes :data:`STORE_READ_LATENCY` beats (``en``: the pipeline's beat enable), against one clock
at the port; its writes are registered too (they land one clock after the edge that presents
them, so the write address, data and per-bank enables reach the blocks straight from flip-flops;
the access pattern never reads an address within a frame cycle of its write).

``banked=False`` (:func:`frame_store`'s and the tops' ``banked_stores=False``) builds the same
store as one memory of the whole word and one bank: the same registers, the same read latency,
the same words on every clock, with nothing for block-RAM mapping. It is the co-simulation's
store (:func:`testvectors.vectors.build_vectors` writes ``dut_cosim.v`` with it): Verilator
evaluates every bank's read register, write enable and select on every cycle, and the ESTMD's
banked stores at 480x270 (378 memories of 2,048 words) were half of its per-cycle code
(docs/hardware.md, "Co-simulation speed"). Synthesis and ``dut.v`` keep the banks.

Both tops wire their stores the same way: :func:`frame_store` gives the pipeline's side of a
store, whose ``read_data`` is the word :data:`STORE_READ_LATENCY` beats after its read on
either implementation (an external port's word passes through ``STORE_READ_LATENCY - 1`` beat
registers; the banked store's own registers are those beats), and :func:`read_at` /
:func:`write_at` drive its addresses and enables from a raster position. A pipeline reads a
store ``STORE_READ_LATENCY`` beats before the stage that takes the word.
"""

import math

from amaranth.hdl import Cat, Module, Mux, Shape, Signal, Value
from amaranth.lib import memory, wiring
from amaranth.lib.wiring import In, Out

from ._signals import register
from .line_buffer import memory_widths

__all__ = ["FrameStorePort", "FrameStore", "BankedFrameStore", "STORE_READ_LATENCY", "BLOCK_SHAPES",
           "bank_depth", "store_memory_depths", "memory_widths", "frame_store", "read_at", "write_at"]

STORE_READ_LATENCY = 3
"""Beats from a store read (``read_en`` on a beat) to the word at the pipeline's side of the
store (:func:`frame_store`): the block read, the bank's output register, the bank-select register
of :class:`BankedFrameStore` (an external port: its one clock, then two beat registers)."""

BLOCK_SHAPES = ((16384, 1), (8192, 2), (4096, 4), (2048, 9), (1024, 18))
"""``(depth, width)`` aspect ratios of the block RAM the banks are cut for (the ECP5 DP16KD with
one read and one write port)."""


class FrameStorePort(wiring.Signature):
    """Port of a frame store of ``depth`` words of ``shape``, as seen from the pipeline."""

    def __init__(self, shape, depth):
        self.shape, self.depth = shape, depth
        super().__init__({
            "read_addr": Out(range(depth)),
            "read_en": Out(1),
            "read_data": In(shape),
            "write_addr": Out(range(depth)),
            "write_data": Out(shape),
            "write_en": Out(1),
        })

    def __eq__(self, other):
        return type(other) is type(self) and other.shape == self.shape and other.depth == self.depth

    def __repr__(self):
        return f"FrameStorePort({self.shape!r}, {self.depth})"


class FrameStore(wiring.Component):
    """On-chip frame store: ``depth`` words of ``shape`` in memories of at most
    :data:`~hdl.line_buffer.MEMORY_WORD_BITS` bits a word (:func:`memory_widths`).

    Members
    -------
    port : In(FrameStorePort(shape, depth))
        The pipeline's port (see the module docstring for its timing).
    """

    def __init__(self, shape, depth):
        if depth < 2:
            raise ValueError(f"a frame store needs depth >= 2, got {depth}")
        self.shape, self.depth = shape, depth
        super().__init__({"port": In(FrameStorePort(shape, depth))})

    def elaborate(self, platform):
        m = Module()
        p = self.port
        write_data = Value.cast(p.write_data)
        reads, lo = [], 0
        for i, bits in enumerate(memory_widths(Shape.cast(self.shape).width)):
            # The access pattern never reads an address on the edge that writes it: `no_rw_check`
            # tells synthesis so, which spares the collision-bypass logic behind the read port.
            words = memory.Memory(shape=bits, depth=self.depth, init=[], attrs={"no_rw_check": 1})
            m.submodules[f"words{i}" if i else "words"] = words
            rd = words.read_port()
            wr = words.write_port()
            m.d.comb += [
                rd.addr.eq(p.read_addr), rd.en.eq(p.read_en),
                wr.addr.eq(p.write_addr), wr.data.eq(write_data[lo:lo + bits]), wr.en.eq(p.write_en),
            ]
            reads.append(rd.data)
            lo += bits
        m.d.comb += p.read_data.eq(Cat(*reads))
        return m


def bank_depth(bits):
    """Words per bank of a memory of ``bits``-bit words: the depth of the :data:`BLOCK_SHAPES`
    aspect that holds one word in the fewest blocks (the deeper on a tie), so that a bank is one
    column of blocks side by side (11 bits: 16384, eleven 16384x1 blocks)."""
    if bits < 1:
        raise ValueError(f"a bank needs words of >= 1 bit, got {bits}")
    return min(BLOCK_SHAPES, key=lambda s: (math.ceil(bits / s[1]) / s[0], -s[0]))[0]


def store_memory_depths(depth):
    """Depths of the memories an on-chip store of ``depth`` words can have, whatever its word:
    ``depth`` itself (one bank), a full bank of a :data:`BLOCK_SHAPES` depth, or the last bank
    (what is left). The Verilog export knows the stores' memories by these depths
    (:func:`testvectors.export.drop_store_initialisers`)."""
    depths = set()
    for words, _ in BLOCK_SHAPES:
        depths |= {depth} if depth <= words else {words, depth % words or words}
    return depths


class BankedFrameStore(wiring.Component):
    """On-chip frame store in banks of one block depth (module docstring): the
    :class:`FrameStorePort` addresses and enables, ``read_data`` :data:`STORE_READ_LATENCY`
    beats after its read.

    Parameters
    ----------
    shape, depth
        Word shape and number of words.
    bank_words : int or None
        Words per bank, a power of two (None: :func:`bank_depth` of each memory's word width;
        a small value gives several banks on small frames, for tests).
    banked : bool
        False: one memory of the whole word in one bank (the co-simulation's store, module
        docstring); ``bank_words`` must then be None.

    Members
    -------
    en : In(1)
        The pipeline's beat enable: the read registers move on beats.
    port : In(FrameStorePort(shape, depth))
        The pipeline's port; ``read_data`` is the word read ``STORE_READ_LATENCY`` beats before
        (held between beats).
    """

    def __init__(self, shape, depth, *, bank_words=None, banked=True):
        if depth < 2:
            raise ValueError(f"a frame store needs depth >= 2, got {depth}")
        if bank_words is not None and (bank_words < 1 or bank_words & (bank_words - 1)):
            raise ValueError(f"bank_words must be a power of two, got {bank_words}")
        if bank_words is not None and not banked:
            raise ValueError("bank_words is for a banked store (banked=True)")
        self.shape, self.depth, self.bank_words, self.banked = shape, depth, bank_words, banked
        super().__init__({"en": In(1), "port": In(FrameStorePort(shape, depth))})

    def memory_widths(self):
        """Word widths of the store's memories: :func:`memory_widths`, or the whole word unbanked."""
        bits = Shape.cast(self.shape).width
        return memory_widths(bits) if self.banked else [bits]

    def banks(self, bits):
        """``(words per bank, number of banks)`` of the memory of ``bits``-bit words."""
        if not self.banked:
            return self.depth, 1
        words = self.bank_words or bank_depth(bits)
        return words, -(-self.depth // words)

    def elaborate(self, platform):
        m = Module()
        p, en = self.port, self.en
        # Writes, registered on every clock: one clock later, straight from flip-flops.
        waddr = Signal.like(p.write_addr, name="write_addr_q", reset_less=True)
        wdata = Signal(Shape.cast(self.shape).width, name="write_data_q", reset_less=True)
        m.d.sync += [waddr.eq(p.write_addr), wdata.eq(Value.cast(p.write_data))]
        reads, lo = [], 0
        for i, bits in enumerate(self.memory_widths()):
            words, n = self.banks(bits)
            # the bank's address bits (one bank: the whole address, whatever its depth)
            k = words.bit_length() - 1 if n > 1 else len(p.read_addr)
            bank_regs = []
            for b in range(n):
                name = f"words{i}_{b}" if i else f"words_{b}"
                # `no_rw_check`: the access pattern never reads an address on the edge that
                # writes it, which spares the collision-bypass logic behind the read port.
                mem = memory.Memory(shape=bits, depth=min(words, self.depth - b * words), init=[],
                                    attrs={"no_rw_check": 1})
                m.submodules[name] = mem
                rd, wr = mem.read_port(), mem.write_port()
                # The bank's write enable, decoded one clock ahead into a flip-flop of its own (the
                # write itself registered: it lands with the address and data registered above).
                we = Signal(name=f"{name}_we")
                m.d.sync += we.eq(p.write_en & (p.write_addr[k:] == b) if n > 1 else p.write_en)
                m.d.comb += [rd.addr.eq(p.read_addr[:k]), rd.en.eq(p.read_en),
                             wr.addr.eq(waddr[:k]), wr.data.eq(wdata[lo:lo + bits]), wr.en.eq(we)]
                # The bank's read register: the block's output register after packing.
                bank_regs.append(register(m, en, rd.data, f"{name}_q", reset=False))
            chosen = bank_regs[0]
            if n > 1:
                # The bank of the read as a one-hot word, taken with it and kept in step with the
                # bank registers; the select is then an AND-OR of independent registers (two LUT4
                # levels for 8 banks), not a binary multiplexer tree whose select bits reach every
                # level (the pixelEMD at 480x270 on the ECP5-85k: four LUTs between the binary
                # select register and the word register, 129.9 MHz).
                hot = Signal(n, name=f"bank{i}_read", reset_less=True)
                with m.If(p.read_en):
                    m.d.sync += hot.eq(1 << p.read_addr[k:])
                hot = register(m, en, hot, f"bank{i}_q", reset=False)
                chosen = 0
                for b, q in enumerate(bank_regs):
                    chosen = chosen | (q & hot[b].replicate(bits))
            # The select register (one bank: the same beat, so the latency never depends on depth).
            reads.append(register(m, en, chosen, f"word{i}", reset=False))
            lo += bits
        m.d.comb += p.read_data.eq(Cat(*reads))
        return m


def frame_store(m, name, shape, depth, external=None, *, step, banked=True):
    """The pipeline's side of the frame store ``name``: a :class:`FrameStorePort` interface whose
    ``read_data`` is the word :data:`STORE_READ_LATENCY` beats after its read.

    Parameters
    ----------
    m : Module
        The top's module; an on-chip store becomes its submodule ``name``.
    name : str
    shape, depth
        Word shape and number of words.
    external : interface, optional
        The top's own port member (``external_stores=True``): no store built; the port's word
        passes through ``STORE_READ_LATENCY - 1`` beat registers.
    step : Value
        The pipeline's beat enable.
    banked : bool
        On chip: banked in depth (synthesis, ``dut.v``) or one memory (the co-simulation's
        ``dut_cosim.v``; :class:`BankedFrameStore`). The same words on every clock either way.
    """
    side = FrameStorePort(shape, depth).create(path=(f"{name}_side",))
    if external is None:
        m.submodules[name] = store = BankedFrameStore(shape, depth, banked=banked)
        m.d.comb += store.en.eq(step)
        wiring.connect(m, side, store.port)
        return side
    m.d.comb += [external.read_addr.eq(side.read_addr), external.read_en.eq(side.read_en),
                 external.write_addr.eq(side.write_addr), external.write_data.eq(side.write_data),
                 external.write_en.eq(side.write_en)]
    # The first register right behind the port (an I/O register), the next beside its reader.
    word = external.read_data
    for k in range(STORE_READ_LATENCY - 1):
        word = register(m, step, word, f"{name}_word{k}", reset=False)
    m.d.comb += side.read_data.eq(word)
    return side


def read_at(m, port, step, at):
    """Read ``port`` at the raster position ``at`` (``.valid``, ``.pos``) on the beats ``step``.

    The address is 0 between frames so that the port only moves on beats.
    """
    m.d.comb += [port.read_addr.eq(Mux(at.valid, at.pos, 0)), port.read_en.eq(step & at.valid)]


def write_at(m, port, step, at, data=None):
    """Write ``port`` at the raster position ``at`` on the beats ``step`` (``data``: the word,
    when the caller does not drive ``write_data`` itself)."""
    data = [] if data is None else [port.write_data.eq(data)]
    m.d.comb += [port.write_addr.eq(Mux(at.valid, at.pos, 0)), *data, port.write_en.eq(step & at.valid)]
