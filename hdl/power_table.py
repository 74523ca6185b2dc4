"""The Lipetz power table: ``Iu = table[q_pow_addr(I)]`` and ``Lu = table[q_pow_addr(L)]``.

``docs/integer-model.md``, stage "photoreceptor: power": the retina word ``I`` (scale
``retina.scale``) and the adaptation state ``L`` (scale ``adapt_state.scale``) are re-quantised
into the ``pow_addr`` format (its rounding, saturating or wrapping as it says; the default
saturates, so a bright ``L`` reads the last entry), and each address reads ``config.power_table``
(words of ``(a / 2**width(pow_addr))**u`` in ``pow_data``).

Hardware: one ROM per bit of the word (``lib.memory.Memory`` initialised from the config), each
with two synchronous read ports, one for ``I`` and one for ``L``, so both lookups of a pixel happen
in the same clock: on an FPGA that is true-dual-port ROM in block RAM (default: 18 ROMs of 16384 x
1 bit = 288 kbit, 18 ECP5 DP16KD in their 16384 x 1 mode), with no multiplexer behind the blocks
so that the data register is the blocks' own output register.
"""

from amaranth.hdl import Cat, Module, Shape
from amaranth.lib import wiring
from amaranth.lib.memory import Memory
from amaranth.lib.wiring import In, Out

from emdfx_base.errors import ParameterError

from ._signals import register
from .delay import delay
from .requantize import requantize_rounded, shape_of
from .stream import stage_members

__all__ = ["PowerTable"]


class PowerTable(wiring.Component):
    """Two Lipetz power lookups per enabled clock.

    Latency: 4 enabled cycles (address rounding, address overflow rule, synchronous ROM read,
    data register). Default
    ESTMD config: ``I`` 14 bits (u8.6), ``L`` 24 bits (u8.16), addresses 14 bits (u8.6, half_up,
    saturate: ``I`` passes unchanged, ``L`` is rounded by 10 bits), ROM 16384 x 18 bits.

    Parameters
    ----------
    config : fixedpoint.ESTMDConfig
        Source of the ``retina``, ``adapt_state``, ``pow_addr`` and ``pow_data`` formats and of
        ``power_table``.

    Attributes
    ----------
    latency : int
        Enabled cycles from a sample entering to its table words leaving.
    depth : int
        Table entries, ``2**width(pow_addr)``.

    Members
    -------
    en : In(1)
        Clock enable of every register and of both read ports.
    valid : In(1)
        The inputs hold a sample.
    i : In(retina)
        Blurred intensity ``I``.
    l : In(adapt_state)
        Adaptation state ``L`` (the value after this frame's update).
    valid_out : Out(1)
        ``iu`` and ``lu`` hold a sample.
    iu, lu : Out(pow_data)
        ``table[q_pow_addr(I)]`` and ``table[q_pow_addr(L)]``.
    overflow.pow_addr_i, overflow.pow_addr_l : Out(1)
        The address re-quantisation of ``I`` / ``L`` saturated or wrapped (two samples of the
        ``pow_addr`` stage per pixel; qualified by ``valid_out``).
    """

    latency = 4

    def __init__(self, config):
        f = config.formats
        addr = f["pow_addr"]
        if addr.signed:
            raise ParameterError("stage 'pow_addr': a table address must be unsigned")
        self._retina, self._adapt, self._addr, self._data = f["retina"], f["adapt_state"], addr, f["pow_data"]
        self._table = [int(v) for v in config.power_table]
        self.depth = len(self._table)
        if self.depth != 1 << addr.width:
            raise ParameterError(f"power_table has {self.depth} words; pow_addr ({addr.label()}) needs {1 << addr.width}")
        super().__init__(stage_members(
            {"i": shape_of(self._retina), "l": shape_of(self._adapt)},
            {"iu": shape_of(self._data), "lu": shape_of(self._data)}, overflow=("pow_addr_i", "pow_addr_l")))

    def elaborate(self, platform):
        m = Module()
        en = self.en
        # One 1-bit-wide ROM per table bit: each maps to whole block RAMs with no output
        # multiplexer (16384 x 1 on an ECP5 DP16KD), so the data register right behind the read
        # goes into the blocks' own output registers.
        width = Shape.cast(shape_of(self._data)).width
        ports_i, ports_l = [], []
        for b in range(width):
            bit = Memory(shape=1, depth=self.depth, init=[(v >> b) & 1 for v in self._table])
            m.submodules[f"table_bit{b}"] = bit
            ports_i.append(bit.read_port())
            ports_l.append(bit.read_port())

        # (1) the addresses rounded, (2) their overflow rule, (3) the read, (4) the words
        word_i, over_i = requantize_rounded(m, en, self.i, self._retina.scale, self._addr, "addr_i")
        word_l, over_l = requantize_rounded(m, en, self.l, self._adapt.scale, self._addr, "addr_l")
        valid = delay(m, en, self.valid, 1, name="valid_round")
        addr_i = register(m, en, word_i, "addr_i")
        addr_l = register(m, en, word_l, "addr_l")
        over_i = delay(m, en, over_i & valid, 2, name="over_i")
        over_l = delay(m, en, over_l & valid, 2, name="over_l")
        valid = delay(m, en, valid, 2, name="valid_read")

        for port, addr in [(p, addr_i) for p in ports_i] + [(p, addr_l) for p in ports_l]:
            m.d.comb += [port.addr.eq(addr), port.en.eq(en)]
        data_i, data_l = Cat(p.data for p in ports_i), Cat(p.data for p in ports_l)
        if self._data.signed:
            data_i, data_l = data_i.as_signed(), data_l.as_signed()
        with m.If(en):
            m.d.sync += [
                self.iu.eq(data_i),
                self.lu.eq(data_l),
                self.valid_out.eq(valid),
                self.overflow.pow_addr_i.eq(over_i),
                self.overflow.pow_addr_l.eq(over_l),
            ]
        return m
