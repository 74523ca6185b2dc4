"""The Lipetz power table: ``Iu = table[q_pow_addr(I)]`` and ``Lu = table[q_pow_addr(L)]``.

``docs/integer-model.md``, stage "photoreceptor: power": the retina word ``I`` (scale
``retina.scale``) and the adaptation state ``L`` (scale ``adapt_state.scale``) are re-quantised
into the ``pow_addr`` format (its rounding, saturating or wrapping as it says; the default
saturates, so a bright ``L`` reads the last entry), and each address reads ``config.power_table``
(words of ``(a / 2**width(pow_addr))**u`` in ``pow_data``).

Hardware: one ROM (``lib.memory.Memory`` initialised from the config) with two synchronous read
ports, one for ``I`` and one for ``L``, so both lookups of a pixel happen in the same clock: on an
FPGA that is one true-dual-port ROM in block RAM (default: 16384 x 18 bits = 288 kbit, e.g. eight
Xilinx RAMB36 or 16 x 18-kbit blocks).
"""

from amaranth.hdl import Module, Signal, unsigned
from amaranth.lib import wiring
from amaranth.lib.memory import Memory
from amaranth.lib.wiring import In, Out

from emdfx_base.errors import ParameterError

from .delay import delay
from .requantize import requantize, shape_of
from .stream import stage_members

__all__ = ["PowerTable"]


class PowerTable(wiring.Component):
    """Two Lipetz power lookups per enabled clock.

    Latency: 2 enabled cycles (address re-quantisation register, synchronous ROM read). Default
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

    latency = 2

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
        m.submodules.table = table = Memory(shape=shape_of(self._data), depth=self.depth, init=self._table)
        port_i = table.read_port()
        port_l = table.read_port()

        word_i, over_i = requantize(self.i, self._retina.scale, self._addr)
        word_l, over_l = requantize(self.l, self._adapt.scale, self._addr)
        addr_i = Signal(unsigned(self._addr.width))
        addr_l = Signal(unsigned(self._addr.width))
        with m.If(en):
            m.d.sync += [addr_i.eq(word_i), addr_l.eq(word_l)]
        valid = delay(m, en, self.valid, 1, name="valid_addr")
        over_i = delay(m, en, over_i & self.valid, 1, name="over_i")
        over_l = delay(m, en, over_l & self.valid, 1, name="over_l")

        m.d.comb += [
            port_i.addr.eq(addr_i), port_i.en.eq(en),
            port_l.addr.eq(addr_l), port_l.en.eq(en),
            self.iu.eq(port_i.data),
            self.lu.eq(port_l.data),
        ]
        with m.If(en):
            m.d.sync += [
                self.valid_out.eq(valid),
                self.overflow.pow_addr_i.eq(over_i),
                self.overflow.pow_addr_l.eq(over_l),
            ]
        return m
