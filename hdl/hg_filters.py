"""Stage ``hg_filters``: the direct arm ``hx`` and the delayed arm ``gx`` from the mask.

``fir`` (two beats, :attr:`HGFilters.lag` 2): with ``H, G = config.taps`` (words of scale
``taps.scale``) and the mask bits ``b[k] = mask[t - k]``::

    hx = q_hx(sum_k H[k] b[k], taps.scale)      gx = q_gx(sum_k G[k] b[k], taps.scale)

The mask is binary, so each sum is an adder of the constant taps its history bits select, as
a sum of groups of up to four bits, each group a 16-entry constant table (one LUT level). Beat 1
registers the table outputs (the history comes from a block RAM), beat 2 their sum, rounded and
fitted. The history of the ``M = fir_length - 1 = max(h_len, g_delay + g_len) - 1`` previous masks
is the frame-store word (bit ``k - 1`` holds ``b[k]``); it is zero on frame 0 (masks before frame 0
are 0).

``recursive`` (one lowpass in each of beats 0, 1, 2, the outputs combinational after the third:
:attr:`HGFilters.lag` 2 as for the FIR, measured by ``tests/test_hdl_hg_filters.py``): with
``a_l, a_h, a_lp = config.alphas`` and the state words ``l1, l2, l3`` (format ``lp_state``) in the
frame store, one :class:`~hdl.lowpass.LowPass` per beat::

    l1 = LP(l1, mask, a_l)   l2 = LP(l2, l1, a_h)   l3 = LP(l3, l2, a_lp)
    hx = q_hx(l2, lp_state.scale)                   gx = q_gx(l3, lp_state.scale)

each using the new value of the one before; on frame 0 all three are loaded.
"""

from amaranth.hdl import Cat, Const, Module, Signal
from amaranth.lib import data, wiring
from amaranth.lib.wiring import In, Out

from ._signals import register, wire
from .lowpass import LowPass
from .requantize import requantize, shape_of

__all__ = ["HGFilters", "OVERFLOW"]

OVERFLOW = data.StructLayout({"lp_state": 1, "hx": 1, "gx": 1})
"""Overflow bits of the stage (``lp_state`` only for the recursive filters)."""


def history_bits(params):
    """Mask history bits per pixel of the FIR filters."""
    return params.fir_length - 1


class HGFilters(wiring.Component):
    """The H and G filters of the pixelEMD, elaborated from a :class:`~fixedpoint.PixelEMDConfig`.

    Members
    -------
    en : In(1)
        Beat enable.
    mask : In(1)
        Mask of the current frame at this pixel.
    first : In(1)
        Frame 0 after a (re)start.
    state : In(state_shape)
        Frame-store word of this pixel (FIR: mask history; recursive: ``{l1, l2, l3}``).
    hx, gx : Out
        Filter outputs (formats ``hx``, ``gx``), :attr:`lag` beats after the inputs.
    state_next : Out(state_shape)
        Word to store back for this pixel, at the same beat as ``hx``/``gx``.
    overflow : Out(OVERFLOW)
        Overflow of the values of the same beat.
    """

    def __init__(self, config):
        self.config = config
        p = config.params
        f = config.formats
        self.kind = p.filters
        self.state_shape = self.state_layout(config)
        self.lag = self.lag_for(config)
        super().__init__({
            "en": In(1),
            "mask": In(1),
            "first": In(1),
            "state": In(self.state_shape),
            "hx": Out(shape_of(f["hx"])),
            "gx": Out(shape_of(f["gx"])),
            "state_next": Out(self.state_shape),
            "overflow": Out(OVERFLOW),
        })

    @staticmethod
    def state_layout(config):
        """Frame-store word per pixel: FIR mask history bits, or the recursive states."""
        if config.params.filters == "fir":
            return data.ArrayLayout(1, history_bits(config.params))
        lp = shape_of(config.formats["lp_state"])
        return data.StructLayout({"l1": lp, "l2": lp, "l3": lp})

    @staticmethod
    def lag_for(config):
        """Beats from the mask to ``hx``/``gx``: 2 (FIR and recursive)."""
        return 2

    def elaborate(self, platform):
        m = Module()
        if self.kind == "fir":
            self._fir(m)
        else:
            self._recursive(m)
        return m

    def _fir(self, m):
        f = self.config.formats
        H, G = self.config.taps
        n_hist = self.state_shape.length
        b = [self.mask] + [self.state[k] & ~self.first for k in range(n_hist)]

        def tap_sum(taps, name):
            used = [(k, int(w)) for k, w in enumerate(taps) if w != 0]
            total = Const(0)
            for g in range(0, len(used), 4):
                group = used[g:g + 4]
                # the partial sum of this group for every pattern of its bits: a constant table
                table = [sum(w for i, (_, w) in enumerate(group) if (pattern >> i) & 1)
                         for pattern in range(1 << len(group))]
                part = Signal(range(max(table) + 1), name=f"{name}_g{g // 4}")
                with m.Switch(Cat(*(b[k] for k, _ in group))):
                    for pattern, v in enumerate(table):
                        with m.Case(pattern):
                            m.d.comb += part.eq(v)
                total = total + register(m, self.en, part, f"{name}_g{g // 4}_q")   # beat 1
            return total

        hx, hx_over = requantize(wire(m, tap_sum(H, "h"), "h_sum"), f["taps"].scale, f["hx"])
        gx, gx_over = requantize(wire(m, tap_sum(G, "g"), "g_sum"), f["taps"].scale, f["gx"])
        with m.If(self.en):
            m.d.sync += [
                self.hx.eq(hx), self.gx.eq(gx),
                self.overflow.hx.eq(hx_over), self.overflow.gx.eq(gx_over),
            ]
            if n_hist:
                m.d.sync += self.state_next.eq(register(m, self.en, Cat(*b[:n_hist]), "history_q"))

    def _recursive(self, m):
        f = self.config.formats
        Z, A = f["lp_state"], f["alpha"]
        a_l, a_h, a_lp = self.config.alphas
        lp = shape_of(Z)
        m.submodules.lp_l = lp_l = LowPass(1, 0, Z, A, coefficient=a_l)
        m.submodules.lp_h = lp_h = LowPass(lp, Z.scale, Z, A, coefficient=a_h)
        m.submodules.lp_lp = lp_lp = LowPass(lp, Z.scale, Z, A, coefficient=a_lp)

        def stage(*signals):
            """Registers of the next beat for ``signals``."""
            regs = []
            for s in signals:
                r = Signal.like(s, name=f"{s.name}_q")
                with m.If(self.en):
                    m.d.sync += r.eq(s)
                regs.append(r)
            return regs

        # beat 0: l1
        l2_in, l3_in = Signal(lp, name="l2_in"), Signal(lp, name="l3_in")
        first0, ov0 = Signal(name="first0"), Signal(name="ov0")
        m.d.comb += [
            lp_l.x.eq(self.mask), lp_l.z.eq(self.state.l1), lp_l.first.eq(self.first),
            l2_in.eq(self.state.l2), l3_in.eq(self.state.l3), first0.eq(self.first), ov0.eq(lp_l.overflow),
        ]
        l1_new = Signal(lp, name="l1_new")
        m.d.comb += l1_new.eq(lp_l.z_next)
        l1_b, l2_b, l3_b, first_b, ov_b = stage(l1_new, l2_in, l3_in, first0, ov0)

        # beat 1: l2
        m.d.comb += [lp_h.x.eq(l1_b), lp_h.z.eq(l2_b), lp_h.first.eq(first_b)]
        l2_new = Signal(lp, name="l2_new")
        ov1 = Signal(name="ov1")
        m.d.comb += [l2_new.eq(lp_h.z_next), ov1.eq(ov_b | lp_h.overflow)]
        l1_c, l2_c, l3_c, first_c, ov_c = stage(l1_b, l2_new, l3_b, first_b, ov1)

        # beat 2: l3, outputs
        m.d.comb += [lp_lp.x.eq(l2_c), lp_lp.z.eq(l3_c), lp_lp.first.eq(first_c)]
        hx, hx_over = requantize(l2_c, Z.scale, f["hx"])
        gx, gx_over = requantize(lp_lp.z_next, Z.scale, f["gx"])
        m.d.comb += [
            self.hx.eq(hx), self.gx.eq(gx),
            self.state_next.l1.eq(l1_c), self.state_next.l2.eq(l2_c), self.state_next.l3.eq(lp_lp.z_next),
            self.overflow.lp_state.eq(ov_c | lp_lp.overflow),
            self.overflow.hx.eq(hx_over), self.overflow.gx.eq(gx_over),
        ]
