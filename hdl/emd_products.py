"""Stages ``neighbour_shift`` and ``emd_products``: correlate ``hx`` with the shifted ``gx``.

With ``s = config.params.shift`` and zero padding outside the frame::

    yr = q_y(hx * gx[y, x-s], hx.scale + gx.scale)     yl: gx[y, x+s]   yd: gx[y-s, x]   yu: gx[y+s, x]
    dh = q_direction(yr - yl, y.scale)                  dv = q_direction(yd - yu, y.scale)
    ch = q_correlation(yl * yr, 2 y.scale)              cv = q_correlation(yu * yd, 2 y.scale)

The shifted ``gx`` come from a ``(2s + 1)`` square :class:`~hdl.window.Window` of which only the
cross taps are built; ``hx`` is delayed to the window centre by an ``(s + 1)`` square window
built for its top-left tap only. :data:`BEATS` = 8 beat registers follow (one arithmetic step
each, for Fmax): the raw window taps (the multiplier input registers: the zero padding is applied
to the rounded ``y``, from the windows' inside flags), the full ``y`` products (the multiplier
output registers), the rounded ``y``, the fitted ``y``, the fitted ``y`` again (the ``ch, cv``
multipliers' input registers, loaded from a register), the full differences and ``ch, cv``
products, their rounding, and the fitted ``dh, dv, ch, cv``.
"""

from amaranth.hdl import Module, signed
from amaranth.lib import data, wiring
from amaranth.lib.wiring import In, Out

from ._signals import register
from .requantize import requantize_rounded, shape_of
from .window import Window, cross_taps, tap_lag

__all__ = ["EMDProducts", "OVERFLOW", "BEATS"]

OVERFLOW = data.StructLayout({"y": 1, "direction": 1, "correlation": 1})
"""Overflow bits of the stage."""

BEATS = 8
"""Beat registers from the window taps to the outputs (module docstring)."""


class EMDProducts(wiring.Component):
    """Neighbour shifts and correlator products of the pixelEMD.

    Parameters
    ----------
    config : PixelEMDConfig
    width, height : int
        Frame size.
    y_shape : shape-like
        Shape of the ``y`` position input.

    Members
    -------
    en : In(1)
        Beat enable.
    y, x : In
        Position of the input words.
    hx, gx : In
        Filter outputs at ``(y, x)``.
    dh, dv : Out(direction)
    ch, cv : Out(correlation)
        Outputs for the pixel that entered :attr:`lag` beats earlier.
    overflow : Out(OVERFLOW)
        Overflow of the same pixel.
    """

    def __init__(self, config, width, height, *, y_shape=signed(16)):
        self.config = config
        f = config.formats
        s = config.params.shift
        self.shift = s
        self.taps = cross_taps(s)
        self.width, self.height, self.y_shape = width, height, y_shape
        self.lag = self.lag_for(width, s)
        super().__init__({
            "en": In(1),
            "y": In(y_shape),
            "x": In(range(width)),
            "hx": In(shape_of(f["hx"])),
            "gx": In(shape_of(f["gx"])),
            "dh": Out(shape_of(f["direction"])),
            "dv": Out(shape_of(f["direction"])),
            "ch": Out(shape_of(f["correlation"])),
            "cv": Out(shape_of(f["correlation"])),
            "overflow": Out(OVERFLOW),
        })

    @staticmethod
    def lag_for(width, shift):
        """Beats from ``hx``/``gx`` at a pixel to its ``dh, dv, ch, cv``."""
        s = shift
        # The hx window's only tap (its top-left) has the same lag as the gx window's centre.
        assert tap_lag(width, 2 * s + 1, 2 * s + 1, s, s) == tap_lag(width, s + 1, s + 1, 0, 0)
        return tap_lag(width, 2 * s + 1, 2 * s + 1, s, s) + BEATS

    @staticmethod
    def bits_for(config, width):
        """Line-buffer bits of the gx and hx windows."""
        f, s = config.formats, config.params.shift
        return (Window.bits(shape_of(f["gx"]), width, 2 * s + 1)
                + Window.bits(shape_of(f["hx"]), width, s + 1))

    @property
    def memory_bits(self):
        return self.bits_for(self.config, self.width)

    def elaborate(self, platform):
        m = Module()
        f = self.config.formats
        s, W, H, ys = self.shift, self.width, self.height, self.y_shape
        m.submodules.gx_window = gw = Window(shape_of(f["gx"]), W, H, 2 * s + 1, 2 * s + 1,
                                             taps=self.taps.values(), y_shape=ys, pad=False)
        m.submodules.hx_window = hw = Window(shape_of(f["hx"]), W, H, s + 1, s + 1,
                                             taps=[(0, 0)], anchor=(0, 0), y_shape=ys, pad=False)
        for w, word in ((gw, self.gx), (hw, self.hx)):
            m.d.comb += [w.en.eq(self.en), w.y.eq(self.y), w.x.eq(self.x), w.i.eq(word)]

        # Beat 1: the raw window taps, the multiplier input registers, and per product whether
        # both its taps lie inside the frame. The zero padding is applied to the rounded product
        # (beat 3) instead of the operands: a product with a zero operand is zero, and q_y(0) = 0,
        # so the words are the same; but a zero select in front of an operand register becomes
        # its synchronous clear, and a register with a clear cannot go into the MULT18X18D's
        # input register (fpga.register_packing).
        en = self.en
        t = self.taps
        hx = register(m, en, hw.taps[0][0], "hx_t")
        neighbour = {"yr": t["left"], "yl": t["right"], "yd": t["up"], "yu": t["down"]}
        g = {name: register(m, en, gw.taps[i][j], f"{name}_gx") for name, (i, j) in neighbour.items()}
        keep = {name: register(m, en, hw.inside[0][0] & gw.inside[i][j], f"{name}_inside", reset=False)
                for name, (i, j) in neighbour.items()}

        # Beat 2: the four correlator products (multiplier output registers); beats 3, 4: their
        # rounding (zero where a tap is padding) and overflow rule (q_y).
        scale = f["hx"].scale + f["gx"].scale
        y, y_over = {}, 0
        for name in neighbour:
            full = register(m, en, hx * g[name], f"{name}_full")
            inside = register(m, en, keep[name], f"{name}_inside_d", reset=False)
            word, over = requantize_rounded(m, en, full, scale, f["y"], name, keep=inside)
            # Beat 5: `y` once more, the operand register of the `ch, cv` multipliers: packed
            # into the MULT18X18D, a register loaded straight from the fitted `y` leaves the
            # route into the block on its own clock (with the fitted `y` as the operand
            # register, the range compare and saturation ran into the block's input register:
            # 116.0 MHz, the combined design's seed-2 top path).
            y[name] = register(m, en, register(m, en, word, name), f"{name}_op")
            y_over = y_over | over
        y_over = register(m, en, register(m, en, y_over, "y_over"), "y_over_op")

        # Beat 6: full differences and products; beats 7, 8: per-axis direction and correlation.
        ys = f["y"].scale
        dh_full = register(m, en, y["yr"] - y["yl"], "dh_full")
        dv_full = register(m, en, y["yd"] - y["yu"], "dv_full")
        ch_full = register(m, en, y["yl"] * y["yr"], "ch_full")
        cv_full = register(m, en, y["yu"] * y["yd"], "cv_full")
        y_over = register(m, en, register(m, en, y_over, "y_over_d"), "y_over_dd")
        dh, dh_over = requantize_rounded(m, en, dh_full, ys, f["direction"], "dh")
        dv, dv_over = requantize_rounded(m, en, dv_full, ys, f["direction"], "dv")
        ch, ch_over = requantize_rounded(m, en, ch_full, 2 * ys, f["correlation"], "ch")
        cv, cv_over = requantize_rounded(m, en, cv_full, 2 * ys, f["correlation"], "cv")
        # The output words are data registers without a reset (hdl._signals.register): they are
        # the pooling multipliers' operands, and a register with a reset cannot go into a
        # MULT18X18D's input register (fpga.register_packing). A port signal has a reset, so
        # the ports are driven from the registers.
        m.d.comb += [port.eq(register(m, en, word, f"{port.name}_word"))
                     for port, word in ((self.dh, dh), (self.dv, dv), (self.ch, ch), (self.cv, cv))]
        with m.If(en):
            m.d.sync += [
                self.overflow.y.eq(y_over),
                self.overflow.direction.eq(dh_over | dv_over),
                self.overflow.correlation.eq(ch_over | cv_over),
            ]
        return m
