"""One first-order lowpass update (``LP`` of ``docs/integer-model.md``), generic over formats.

State word ``z`` (format ``Z``), input word ``x`` of scale ``s_x``, coefficient word ``a``
(format ``alpha``, scale ``A``)::

    x' = rs(x, s_x - Z.scale, Z.rounding)
    z  = fit_Z(z + rs(a * (x' - z), A, Z.rounding))       (first frame after a (re)start: z = fit_Z(x'))

Combinational; the rounding and overflow come from :mod:`hdl.requantize`, the exact twins of
``fixedpoint.formats``. The coefficient is either a constant word (``coefficient=``) or an input
(``a``), for stages that switch coefficients per pixel.
"""

from amaranth.hdl import Module, Mux
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out

from fixedpoint.formats import Format

from ._signals import wire
from .requantize import fit, round_shift, shape_of

__all__ = ["LowPass"]


class LowPass(wiring.Component):
    """``z_next = LP(z, x, a)`` in the state format.

    Parameters
    ----------
    x_shape : shape-like
        Shape of the input word.
    x_scale : int
        Scale (fractional bits plus gain) of the input word.
    state : Format
        Format ``Z`` of the state word.
    alpha : Format
        Format of the coefficient word.
    coefficient : int, optional
        Constant coefficient word; without it the coefficient is the ``a`` input.

    Members
    -------
    x : In(x_shape)
    z : In(shape_of(state))
        State before the update (ignored when ``first``).
    first : In(1)
        Load the state instead of updating it.
    a : In(shape_of(alpha))
        Only without ``coefficient``.
    z_next : Out(shape_of(state))
    overflow : Out(1)
        ``fit_Z`` changed the value.
    """

    def __init__(self, x_shape, x_scale, state: Format, alpha: Format, *, coefficient=None):
        self.x_scale, self.state, self.alpha, self.coefficient = x_scale, state, alpha, coefficient
        if coefficient is not None and not (alpha.lo <= coefficient <= alpha.hi):
            raise ValueError(f"coefficient {coefficient} does not fit format {alpha.label()}")
        members = {
            "x": In(x_shape),
            "z": In(shape_of(state)),
            "first": In(1),
            "z_next": Out(shape_of(state)),
            "overflow": Out(1),
        }
        if coefficient is None:
            members["a"] = In(shape_of(alpha))
        super().__init__(members)

    def elaborate(self, platform):
        m = Module()
        Z = self.state
        a = self.a if self.coefficient is None else self.coefficient
        x1 = wire(m, round_shift(self.x, self.x_scale - Z.scale, Z.rounding), "x1")
        step = wire(m, a * (x1 - self.z), "step")
        update = wire(m, self.z + round_shift(step, self.alpha.scale, Z.rounding), "update")
        z_next, over = fit(wire(m, Mux(self.first, x1, update), "target"), Z)
        m.d.comb += [self.z_next.eq(z_next), self.overflow.eq(over)]
        return m
