"""Stage ``hysteresis``: ``mask = strong | (weak & any strong voxel in the window)``.

``strong = |dp| > T_high``, ``weak = |dp| > T_low`` with ``T_low, T_high = config.thresholds``.
The window is 3x3 in space and, by ``neighborhood``, frames

``8``   t                   mask of frame t while frame t arrives
``18``  t - 1, t            mask of frame t while frame t arrives
``26``  t - 1, t, t + 1     mask of frame t while frame t + 1 arrives

with zero padding in space (the :class:`~hdl.window.Window`) and in time (no strong voxel
before frame 0: the first frame after a (re)start ignores the stored bits).

Per pixel, the bits of earlier frames live in the frame store (:func:`history_layout`, read as
``past``, written back as ``past_next``). Each voxel is folded to one window word
(:data:`WORD`): ``any``, the OR of the strong bits of the window's frames at this pixel, and the
``strong``/``weak`` bits of the window's centre frame. A 3x3 window of these words gives the mask
of its centre: ``strong | (weak & OR of the nine any bits)``.
"""

from amaranth.hdl import Module, signed
from amaranth.lib import data, wiring
from amaranth.lib.wiring import In, Out

from golden.pixel_emd import NEIGHBORHOODS

from .window import Window, tap_lag

__all__ = ["WORD", "NEIGHBORHOODS", "history_layout", "frame_delay", "Hysteresis"]

WORD = data.StructLayout({"any": 1, "strong": 1, "weak": 1})
"""Window word of one voxel."""


def frame_delay(neighborhood):
    """Frames between an input frame and the mask of the same frame: 1 for 26 (the mask of frame
    ``t`` needs the strong bits of frame ``t + 1``), else 0."""
    return 1 if neighborhood == 26 else 0


def history_layout(neighborhood):
    """Frame-store bits of the hysteresis per pixel.

    ``8``: none. ``18``: ``strong1`` (strong bit one frame back). ``26``: ``strong1``,
    ``strong2`` (two frames back) and ``weak1``, seen from the arriving frame.
    """
    if neighborhood not in NEIGHBORHOODS:
        raise ValueError(f"neighborhood must be one of {NEIGHBORHOODS}, got {neighborhood!r}")
    return data.StructLayout({8: {}, 18: {"strong1": 1}, 26: {"strong1": 1, "strong2": 1, "weak1": 1}}[neighborhood])


class Hysteresis(wiring.Component):
    """Double-threshold hysteresis over a 3x3 window in 1, 2 or 3 frames.

    Parameters
    ----------
    neighborhood : {26, 18, 8}
    thresholds : (int, int)
        ``(T_low, T_high)`` on ``|dp|``.
    width, height : int
        Frame size.
    y_shape : shape-like
        Shape of the ``y`` position input.

    Members
    -------
    en : In(1)
        Beat enable.
    y, x : In
        Position of the input voxel.
    dp : In(signed(9))
        Temporal derivative of the arriving frame at ``(y, x)``.
    first : In(1)
        The arriving frame is frame 0 after a (re)start (``past`` is ignored).
    past : In(history_layout(neighborhood))
        Stored bits of this pixel (from the frame store).
    past_next : Out(history_layout(neighborhood))
        Bits to store back for this pixel (same beat).
    mask : Out(1)
        Mask at the window centre, :attr:`lag` beats after its input voxel (for 26, the centre
        frame is the one before the arriving frame).
    """

    def __init__(self, neighborhood, thresholds, width, height, *, y_shape=signed(16)):
        self.history = history_layout(neighborhood)
        self.neighborhood = neighborhood
        self.t_low, self.t_high = (int(t) for t in thresholds)
        self.width, self.height, self.y_shape = width, height, y_shape
        self.lag = self.lag_for(width)
        super().__init__({
            "en": In(1),
            "y": In(y_shape),
            "x": In(range(width)),
            "dp": In(signed(9)),
            "first": In(1),
            "past": In(self.history),
            "past_next": Out(self.history),
            "mask": Out(1),
        })

    @staticmethod
    def lag_for(width):
        """Beats from a voxel's input to its mask (the 3x3 window centre)."""
        return tap_lag(width, 3, 3, 1, 1)

    @staticmethod
    def bits_for(width):
        """Line-buffer bits of the 3x3 window."""
        return Window.bits(WORD, width, 3)

    @property
    def memory_bits(self):
        return self.bits_for(self.width)

    def elaborate(self, platform):
        m = Module()
        m.submodules.window = win = Window(WORD, self.width, self.height, 3, 3, y_shape=self.y_shape)
        # |dp| > T as two parallel compares (no negation in front of the compare)
        strong = (self.dp > self.t_high) | (self.dp < -self.t_high)
        weak = (self.dp > self.t_low) | (self.dp < -self.t_low)
        word = win.i
        n = self.neighborhood
        if n == 8:
            m.d.comb += [word.any.eq(strong), word.strong.eq(strong), word.weak.eq(weak)]
        else:
            # Stored bits do not exist before frame 0: zero padding in time.
            s1 = self.past.strong1 & ~self.first
            if n == 18:
                m.d.comb += [word.any.eq(strong | s1), word.strong.eq(strong), word.weak.eq(weak),
                             self.past_next.strong1.eq(strong)]
            else:
                s2 = self.past.strong2 & ~self.first
                w1 = self.past.weak1 & ~self.first
                m.d.comb += [word.any.eq(strong | s1 | s2), word.strong.eq(s1), word.weak.eq(w1),
                             self.past_next.strong1.eq(strong), self.past_next.strong2.eq(s1),
                             self.past_next.weak1.eq(weak)]
        m.d.comb += [win.en.eq(self.en), win.y.eq(self.y), win.x.eq(self.x)]

        centre = win.taps[1][1]
        near = 0
        for i in range(3):
            for j in range(3):
                near = near | win.taps[i][j].any
        m.d.comb += self.mask.eq(centre.strong | (centre.weak & near))
        return m
