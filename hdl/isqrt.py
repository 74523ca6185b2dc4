"""Integer square root, floor: the exact twin of ``fixedpoint.formats.isqrt``.

Digit-by-digit (restoring) square root, two input bits per step, as the integer model's
bit-by-bit loop: for an ``n``-bit input the root has ``ceil(n / 2)`` bits and takes that many
steps, each one subtract of at most ``root + 2`` bits (its sign is the compare) and a select. Every floor square root gives
the same integer, so the twin is exact for every input.

With ``steps_per_stage`` the steps are split into groups with a beat register between groups
(lag ``ceil(steps / steps_per_stage) - 1``); without it the unit is combinational (lag 0).
"""

import math

from amaranth.hdl import Cat, Const, Module, Mux, Signal
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out

__all__ = ["Isqrt"]


class Isqrt(wiring.Component):
    """``root = floor(sqrt(n))`` of an unsigned ``width``-bit word.

    Parameters
    ----------
    width : int
        Input bits.
    steps_per_stage : int, optional
        Steps between beat registers; combinational when omitted.

    Members
    -------
    en : In(1)
        Beat enable (unused when combinational).
    n : In(unsigned(width))
    root : Out(unsigned(ceil(width / 2)))
        :attr:`lag` beats after ``n``.
    """

    def __init__(self, width, *, steps_per_stage=None):
        if width < 1:
            raise ValueError(f"isqrt width must be >= 1, got {width}")
        if steps_per_stage is not None and steps_per_stage < 1:
            raise ValueError(f"steps_per_stage must be >= 1, got {steps_per_stage}")
        self.width = width
        self.steps = (width + 1) // 2
        self.steps_per_stage = steps_per_stage
        self.lag = self.lag_for(width, steps_per_stage)
        super().__init__({"en": In(1), "n": In(width), "root": Out(self.steps)})

    @staticmethod
    def lag_for(width, steps_per_stage=None):
        """Beats from ``n`` to ``root`` of an ``Isqrt(width, steps_per_stage=...)``."""
        return 0 if steps_per_stage is None else math.ceil(((width + 1) // 2) / steps_per_stage) - 1

    def elaborate(self, platform):
        m = Module()
        k = self.steps
        n = Signal(2 * k, name="n_even")
        m.d.comb += n.eq(self.n)
        # Every word is as wide as the restoring invariant needs, not the final root's width:
        # before step s the root has s bits and the remainder 0 <= rem <= 2 root has s + 1, so
        # the step's subtraction is an (s + 4)-bit carry chain (its top bit the sign), not a
        # (k + 3)-bit one whose upper cells only carry the borrow (the 480x270 pixelEMD's
        # 26-step roots: 5-29 bits a step instead of 29 every step; the words are the same).
        rem = Const(0, 1)
        root = Const(0, 0)
        rest = n                     # input bits not consumed yet (top pair first)
        for step in range(k):
            idx = k - 1 - step
            pair = rest[2 * idx:2 * idx + 2]
            shifted = Signal(step + 3, name=f"s{step}_rem2")
            m.d.comb += shifted.eq(Cat(pair, rem))
            trial = Cat(Const(1, 2), root)
            # one carry chain: the sign of shifted - trial is the compare
            diff = Signal(step + 4, name=f"s{step}_diff")
            m.d.comb += diff.eq(shifted - trial)
            ge = Signal(name=f"s{step}_ge")
            m.d.comb += ge.eq(~diff[-1])
            # rem_next <= 2 root_next < 2^(step + 2); without the subtraction shifted < trial
            # < 2^(step + 2) too, so both fit step + 2 bits.
            rem_next = Signal(step + 2, name=f"s{step}_rem")
            root_next = Signal(step + 1, name=f"s{step}_root")
            m.d.comb += [
                rem_next.eq(Mux(ge, diff[:step + 2], shifted[:step + 2])),
                root_next.eq(Cat(ge, root)),
            ]
            rem, root, rest = rem_next, root_next, rest[:2 * idx]
            last = step == k - 1
            if self.steps_per_stage is not None and not last and (step + 1) % self.steps_per_stage == 0:
                regs = []
                for s, nm in ((rem, "rem"), (root, "root"), (rest, "rest")):
                    r = Signal(len(s), name=f"q{step}_{nm}")
                    with m.If(self.en):
                        m.d.sync += r.eq(s)
                    regs.append(r)
                rem, root, rest = regs
        m.d.comb += self.root.eq(root)
        return m
