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

:class:`FrameStore` is the on-chip implementation: the word in memories of at most
:data:`~hdl.line_buffer.MEMORY_WORD_BITS` bits (:func:`memory_widths`; the low bits in the first),
each with one synchronous read port and one write port on the same addresses, so that the store is
the same port with the same timing whatever its width. A wider block-RAM word would be the ECP5
DP16KD's 36-bit mode, whose output register the register packing (:mod:`fpga.register_packing`)
cannot use: 5.6 ns clock to output before any route. Its contents are not reset: the pipelines
never use a stored word before they have written it in the current run (the first frame after a
(re)start ignores ``read_data``).

Both tops wire their stores the same way: :func:`frame_store` gives the pipeline's side of a
store (the top's external port, or a port connected to an on-chip :class:`FrameStore`), and
:func:`read_at` / :func:`write_at` drive its addresses and enables from a raster position.
"""

from amaranth.hdl import Cat, Module, Mux, Shape, Value
from amaranth.lib import memory, wiring
from amaranth.lib.wiring import In, Out

from .line_buffer import memory_widths

__all__ = ["FrameStorePort", "FrameStore", "memory_widths", "frame_store", "read_at", "write_at"]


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


def frame_store(m, name, shape, depth, external=None):
    """The pipeline's side of the frame store ``name`` (a :class:`FrameStorePort` interface).

    Parameters
    ----------
    m : Module
        The top's module; an on-chip store becomes its submodule ``name``.
    name : str
    shape, depth
        Word shape and number of words.
    external : interface, optional
        The top's own port member (``external_stores=True``): returned as it is, no store built.
    """
    if external is not None:
        return external
    port = FrameStorePort(shape, depth).create(path=(name,))
    m.submodules[name] = store = FrameStore(shape, depth)
    wiring.connect(m, port, store.port)
    return port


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
