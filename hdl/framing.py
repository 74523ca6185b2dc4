"""Raster bookkeeping of a streaming pipeline: position counters and the frame controller.

The hardware pipelines are *beat* machines: one beat is one raster position, and every register,
memory read and memory write of the pipeline is gated by one enable, ``step``. A frame cycle is
``width * height`` input beats (one per input pixel, taken when the pixel is valid) followed by
``flush`` internal beats (no input consumed) that drain the delayed outputs of the last rows.
Because nothing moves without ``step``, input gaps and output back-pressure never change a result.

A pipeline stage that lags the input by ``lag`` beats knows its own raster position from a
:class:`RasterCounter` of that lag: all counters restart together when the controller rewinds
(end of a frame cycle, or a framing error), so a stage's position is exactly the input position
minus its lag, and positions outside ``[0, width * height)`` are "not a pixel" (no output, no
memory write). With ``flush >= lag`` of the last stage, every position of a frame is processed
inside that frame's cycle, so the frame index and the first-frame flag are global.

:class:`FrameController` owns the input handshake. It checks the framing bits of each pixel
against its expected position and reports errors as sticky bits (:data:`FramingStatus`, cleared
only by reset). For timing it is split in two halves with two :class:`~hdl.skid_buffer.SkidBuffer`
in series between them (the token slice and the beat slice): the *checker* takes the pixels (through a register slice of its own), checks them
and emits one token per beat (pixel or flush beat) or per restart; the *beat side* turns the
token at the head into ``step`` when the output has room.

The beat enable is a two-level register tree, decided one clock early. The beat side computes
``step_e`` (the next cycle's beat) as a register, from the next-state values of the beat slice
and of a credit counter of its own, so it depends on registers next to it only: never on the
checks, the output register or the output stream's ``ready``. ``step`` is ``step_e`` one clock
later, a plain register with no logic in front of it; :mod:`fpga.register_replication` copies it
(each copy a register whose D is ``step_e``: a full clock for the route from ``step_e`` to the
copy, and one from the copy to its share of the pipeline's registers). Every other output
(``data``, ``rewind``, ``restart``, ``padded``, the position, ``frame``) is likewise its early
value registered once more, so all stay aligned with ``step``; ``frame_next`` is the early
``frame``. ``step``, ``rewind`` and ``padded`` are marked :data:`FANOUT_TREE`, so the replication
copies them per loading instance (``rewind``'s and ``padded``'s loads are fewer than ``step``'s
but spread as far), and
``rewind`` is high the clock after a reset: the pipelines' raster counters have no reset of their
own, so ``rewind`` alone drives their set/reset pins. The output side is an :class:`OutputQueue` of ``credits`` entries (default
:data:`OUTPUT_CREDITS`): a beat is decided only with a credit, so the output register always
finds room in the queue when the consumer stops (the beats in flight included), and the queue
returns a credit the clock after an entry leaves it (a registered pulse; beats without output
return theirs the clock after their beat, :func:`drive_output`). The returns reach only the
counter's next value, never ``step_e``'s. The slices (input, token, beat) and ``step_e`` delay
the input by four clocks; beats are unchanged.

``short_line``    ``eol`` on a pixel before the last column
``long_line``     no ``eol`` on the last column
``short_frame``   ``sof`` at the start of a line before ``height`` lines were received
``long_frame``    a pixel without ``sof`` where the next frame should start (more than ``height`` lines)
``sof_mid_line``  ``sof`` inside a line

On an error the broken frame is dropped, but the frame cycle in flight is finished first, so
that the output frame being sent is always complete (``width * height`` beats, ``eol`` at every
line end, ``sof`` on the first): the controller steps the rest of the cycle with *padding beats*
(sample 0, :attr:`FrameController.padded` high from the first of them to the end of the cycle)
while it drops the broken frame's pixels and holds a ``sof`` pixel back, then *restarts* (frame
index 0, all counters rewound, as after reset) and drops pixels until the next ``sof``; an early
``sof`` starts the new frame. An error on the first pixel of a cycle (a long frame, or an
``eol`` there) restarts at once: nothing of that cycle's output has been sent. After reset the
controller likewise waits for a ``sof`` (silently: joining a stream mid-frame is not an error).

A stray ``sof`` inside an otherwise good line is taken as what AXI4-Stream video says it is, the
start of a new frame: ``sof_mid_line`` is set and the frame restarts at that pixel; the line it
starts then ends (``eol``) early, so ``short_line`` is set as well and that frame is dropped too.
"""

from amaranth.hdl import Cat, Module, Mux, Shape, Signal
from amaranth.lib import data, stream, wiring
from amaranth.lib.fifo import SyncFIFO
from amaranth.lib.wiring import In, Out

from .skid_buffer import SkidBuffer
from .stream import frame_layout, frame_signature

__all__ = ["FramingStatus", "RasterCounter", "FrameController", "OutputQueue", "drive_output", "OUTPUT_CREDITS",
           "FANOUT_TREE"]

#: Verilog attribute on the output of a fan-out tree (a register whose D is another register, with
#: no logic between, loaded by registers all over the pipeline: the controller's ``step``,
#: ``rewind`` and ``padded``). Yosys keeps it on the flip-flop's net, and :mod:`fpga.register_replication` gives
#: such a flip-flop a copy per instance that loads it, whatever its fan-out, so each copy is placed
#: by its loads.
FANOUT_TREE = "emdfx_fanout_tree"

#: Output entries of a pipeline (:class:`OutputQueue`), one credit each: a beat is decided two
#: clocks before its output register holds it and the credit comes back the clock after the entry
#: left, so sustaining a beat per clock takes 6 (a credit is out for 5 clocks after its beat is
#: decided; measured: :func:`tests.test_hdl_framing.test_credits_sustain_a_beat_per_clock`); 8 leave
#: a margin.
OUTPUT_CREDITS = 8

FramingStatus = data.StructLayout({
    "short_line": 1, "long_line": 1, "short_frame": 1, "long_frame": 1, "sof_mid_line": 1,
})
"""Sticky framing-error bits (one per kind, see the module docstring)."""


class RasterCounter(wiring.Component):
    """Raster position of a pipeline stage that lags the input by ``lag`` beats.

    Parameters
    ----------
    width, height : int
        Frame size in pixels.
    lag : int
        Beats between the input beat of a pixel and the beat where this stage handles it.
    period : int
        Beats per frame cycle (``width * height + flush``); default ``width * height``.
    reset_less : bool
        The registers have no reset: the position comes from ``rewind`` alone, which must then be
        high for a clock after every reset (the :class:`FrameController`'s ``rewind`` is). Then
        ``rewind`` is the flip-flops' synchronous set/reset by itself; with a reset, the FPGA
        flow ORs it with the reset in one LUT shared by every counter of the pipeline, which no
        copy of ``rewind`` brings closer to its loads (measured on the combined design, ECP5-85k:
        the critical path, 9.17 ns of route from ``rewind`` to a far counter).

    Members
    -------
    en : In(1)
        The pipeline's ``step``: advance by one position.
    rewind : In(1)
        Load the frame-cycle start (position ``-lag``) instead; has priority over ``en``.
    pos : Out(signed)
        Linear position ``y * width + x`` of the current beat, from ``-lag`` to ``period - 1 - lag``.
    y, x : Out
        The same position as row and column (``0 <= x < width``; ``y`` negative before the frame).
    valid : Out(1)
        The position is a pixel of the frame (``0 <= pos < width * height``).
    sof, eol : Out(1)
        The position is ``(0, 0)``; the position is in the last column.
    last : Out(1)
        The position is the last of the frame cycle (``pos == period - 1 - lag``).

    The four flags are registers, computed with the position they describe: they gate the
    pipeline's beat enable and memory ports, where a comparator chain would cost a clock period.
    """

    def __init__(self, width, height, *, lag=0, period=None, reset_less=False):
        if period is None:
            period = width * height
        if width < 1 or height < 1 or period < width * height or lag < 0:
            raise ValueError(f"bad raster geometry: width={width} height={height} lag={lag} period={period}")
        self.width, self.height, self.lag, self.period = width, height, lag, period
        self.reset_less = reset_less
        lo, hi = -lag, period - 1 - lag
        y0, x0 = divmod(lo, width)
        self.start = (lo, y0, x0)
        super().__init__({
            "en": In(1),
            "rewind": In(1),
            "pos": Out(range(min(lo, 0), max(hi, 0) + 1), init=lo),
            "y": Out(range(min(y0, 0), max(hi // width, 0) + 1), init=y0),
            "x": Out(range(width), init=x0),
            "valid": Out(1, init=int(0 <= lo < width * height)),
            "sof": Out(1, init=int(lo == 0)),
            "eol": Out(1, init=int(x0 == width - 1)),
            "last": Out(1, init=int(lo == hi)),
        })

    def elaborate(self, platform):
        m = Module()
        W = self.width
        lo, y0, x0 = self.start
        hi = self.period - 1 - self.lag
        ports = ("pos", "y", "x", "valid", "sof", "eol", "last")
        if self.reset_less:
            # The registers are internal (a port's reset cannot be dropped), the ports their wires.
            regs = {n: Signal.like(getattr(self, n), name=n, reset_less=True) for n in ports}
            m.d.comb += [getattr(self, n).eq(r) for n, r in regs.items()]
        else:
            regs = {n: getattr(self, n) for n in ports}
        pos, y, x = regs["pos"], regs["y"], regs["x"]
        start = [pos.eq(lo), y.eq(y0), x.eq(x0), regs["valid"].eq(0 <= lo < W * self.height),
                 regs["sof"].eq(lo == 0), regs["eol"].eq(x0 == W - 1), regs["last"].eq(lo == hi)]
        with m.If(self.rewind):
            m.d.sync += start
        with m.Elif(self.en):
            # The flags of the next position, compared on this one.
            m.d.sync += [
                pos.eq(pos + 1),
                regs["valid"].eq((pos >= -1) & (pos < W * self.height - 1)),
                regs["sof"].eq(pos == -1),
                regs["eol"].eq(1 if W == 1 else x == W - 2),
                regs["last"].eq(pos == hi - 1),
            ]
            with m.If(x == W - 1):
                m.d.sync += [x.eq(0), y.eq(y + 1)]
            with m.Else():
                m.d.sync += x.eq(x + 1)
        return m


class FrameController(wiring.Component):
    """Input handshake, beat enable and frame bookkeeping of a streaming pipeline.

    Parameters
    ----------
    data_shape : shape-like
        Shape of the input sample (``data`` of the :func:`~hdl.stream.frame_layout` payload).
    width, height : int
        Frame size in pixels.
    flush : int
        Internal beats after the last input pixel of each frame (the lag of the pipeline's last
        stage). A frame cycle is ``width * height + flush`` beats.
    max_frame : int
        Saturation value of the ``frame`` index (default 2).

    Members
    -------
    i : In(stream)
        The pixel stream (payload ``{data, sof, eol}``); ``i.ready`` is a register.
    credits : int
        Output entries (:class:`OutputQueue` depth): default :data:`OUTPUT_CREDITS`.
    credit_return : In(2)
        Credits returned in this cycle, one per bit (registers at the output side, see
        :func:`drive_output`): bit 0 a beat without output, bit 1 an entry that left the queue.
        Only the credit counter's next value reads them.
    step : Out(1)
        A beat happens in this cycle: an accepted, well-framed input pixel or a flush beat.
        A register whose D is the beat side's early ``step_e`` register (no logic in front of
        it: its copies fan out to every register of the pipeline); marked :data:`FANOUT_TREE`.
    data : Out(data_shape)
        The sample of this beat (0 on flush beats).
    pos, x, y, valid : Out
        Raster position of this beat (lag 0); ``valid`` on input beats.
    rewind : Out(1)
        The next beat is the first of a frame cycle (end of a cycle, a restart, or the clock
        after a reset). Drive every :class:`RasterCounter`'s ``rewind`` with it (the pipelines'
        counters are ``reset_less``: this is their only start). A register (``restart | (step &
        last)`` computed one clock ahead, then registered once more, reset to 1), like ``step``;
        marked :data:`FANOUT_TREE`.
    restart : Out(1)
        A framing error restarts the pipeline's temporal state in this cycle (never with ``step``).
    frame : Out(range(max_frame + 1))
        Frames started since the last (re)start, saturating: 0 during the first frame cycle.
    frame_next : Out(range(max_frame + 1))
        The value ``frame`` takes at the next clock edge (a register: the early ``frame``), for
        flags of the frame index that a pipeline registers one clock ahead (a comparator of
        ``frame`` in front of a stage far away costs a route and LUT levels before that stage's
        registers).
    status : Out(FramingStatus)
        Sticky framing-error bits.
    padded : Out(1)
        This beat (on ``step``) is, or comes after, a padding beat of a broken frame cycle (see
        the module docstring): its outputs are computed from padding, and the pipelines send
        zeros instead. A register, marked :data:`FANOUT_TREE`.
    """

    def __init__(self, data_shape, width, height, *, flush=0, max_frame=2, credits=None):
        if width < 2 or height < 1:
            raise ValueError(f"frames need width >= 2 and height >= 1, got {width}x{height}")
        self.data_shape = data_shape
        self.width, self.height, self.flush = width, height, flush
        self.period = width * height + flush
        self.max_frame = max_frame
        self.credits = OUTPUT_CREDITS if credits is None else credits
        if self.credits < 1:
            raise ValueError(f"credits must be >= 1, got {self.credits}")
        self._counter = RasterCounter(width, height, lag=0, period=self.period)
        super().__init__({
            "i": In(frame_signature(data_shape)),
            "credit_return": In(2),
            "step": Out(1),
            "data": Out(data_shape),
            "pos": Out(self._counter.pos.shape()),
            "x": Out(self._counter.x.shape()),
            "y": Out(self._counter.y.shape()),
            "valid": Out(1),
            "rewind": Out(1),
            "restart": Out(1),
            "frame": Out(range(max_frame + 1)),
            "frame_next": Out(range(max_frame + 1)),
            "status": Out(FramingStatus),
            "padded": Out(1),
        })

    def elaborate(self, platform):
        m = Module()
        width = self.width

        # Checker: takes the input pixels (through a register slice), checks their framing bits
        # against its own raster counter and emits one token per beat (input pixel or flush beat)
        # or per restart. The token slice between checker and beat side makes `step` a function
        # of four registers, whatever the framing logic does.
        m.submodules.input_slice = in_slice = SkidBuffer(frame_layout(self.data_shape))
        wiring.connect(m, wiring.flipped(self.i), in_slice.i)
        token = data.StructLayout({"data": self.data_shape, "restart": 1, "pad": 1})
        m.submodules.token_slice = tokens = SkidBuffer(token)
        m.submodules.counter = at = self._counter

        i, p, tok = in_slice.o, in_slice.o.payload, tokens.i
        synced = Signal()            # 0 after reset and after an error: waiting for a sof
        emit = Signal()              # a beat token this cycle
        restart = Signal()           # a restart token this cycle
        error = Signal()             # a framing error on this pixel
        broken = Signal()            # an error inside this frame cycle: pad it to its end
        pending = Signal()           # the padded cycle is complete: restart next
        in_frame = at.valid          # input beats; the rest of the cycle is flush beats

        with m.If(pending):
            m.d.comb += restart.eq(tok.ready)
        with m.Elif(broken):
            # Padding beats (sample 0) finish the frame cycle, so the output frame in flight is
            # complete; the broken frame's pixels are dropped meanwhile, a sof waits.
            m.d.comb += [emit.eq(tok.ready), i.ready.eq(~p.sof)]
        with m.Elif(~in_frame):
            m.d.comb += emit.eq(tok.ready)
        with m.Elif(i.valid & ~synced & ~p.sof):
            m.d.comb += i.ready.eq(1)                          # resynchronising: drop silently
        with m.Elif(i.valid & tok.ready):
            with m.If(p.sof & ~at.sof):
                # The pixel starts a new frame: accepted after the restart.
                m.d.comb += error.eq(1)
                with m.If(at.x == 0):
                    m.d.sync += self.status.short_frame.eq(1)
                with m.Else():
                    m.d.sync += self.status.sof_mid_line.eq(1)
            with m.Elif(~p.sof & at.sof):
                m.d.comb += [i.ready.eq(1), error.eq(1)]
                m.d.sync += self.status.long_frame.eq(1)
            with m.Elif(p.eol != at.eol):
                m.d.comb += [i.ready.eq(1), error.eq(1)]
                with m.If(p.eol):
                    m.d.sync += self.status.short_line.eq(1)
                with m.Else():
                    m.d.sync += self.status.long_line.eq(1)
            with m.Else():
                m.d.comb += [i.ready.eq(1), emit.eq(1)]
        # An error on the first pixel of a cycle restarts at once (nothing of the cycle's output
        # has been sent); later in the cycle, the cycle is padded to its end first.
        with m.If(error & at.sof):
            m.d.comb += restart.eq(1)
        with m.If(error & ~at.sof):
            m.d.sync += broken.eq(1)
        with m.Elif(broken & emit & at.last):
            m.d.sync += [broken.eq(0), pending.eq(1)]
        with m.If(restart):
            m.d.sync += pending.eq(0)
        m.d.comb += [
            tok.valid.eq(emit | restart),
            tok.payload.data.eq(Mux(in_frame & ~broken, p.data, 0)),   # restart tokens carry no sample
            tok.payload.restart.eq(restart),
            tok.payload.pad.eq(broken),
            at.en.eq(emit),
            # Not `restart | ...`: a restart comes only with the counter at its start (an error
            # on a cycle's first position, or `pending`, set by the rewind at the cycle's last
            # beat, with no beat since), so rewinding on it changed nothing, but put the whole
            # check chain in front of the counter's reset (the ESTMD's ECP5 critical path, 8 LUT
            # levels).
            at.rewind.eq(emit & at.last),
        ]
        with m.If(restart):
            m.d.sync += synced.eq(0)
        with m.Elif(emit):
            m.d.sync += synced.eq(1)

        # Beat side: a token is a beat when the output has room; a restart token rewinds it.
        # Everything here is decided one clock *early* (the `_e` signals) and registered once
        # more into the outputs (see the class docstring: the beat enable is a two-level tree).
        # `step_e` = head.valid & ~head.restart & room, registered from the values these take at
        # the next edge. The beat slice between the checker's token slice and the beat side makes
        # `step_e`'s next value a function of registers only (the checker's logic ends at the
        # first slice), and the output's room is a credit counter owned by the beat side: no
        # output-side register is in `step_e`'s next-state logic.
        m.submodules.beat_slice = beats = SkidBuffer(token)
        wiring.connect(m, tokens.o, beats.i)
        m.submodules.beat_counter = bc = RasterCounter(width, self.height, lag=0, period=self.period)
        head = beats.o
        step_e = Signal()            # the beat of the next cycle's `step`
        rewind_e = Signal()
        restart_e = Signal()
        frame_e = Signal.like(self.frame)
        # Credits: output entries not taken by a beat decided and not yet returned. A beat takes
        # one when decided; the output returns it one clock after the entry left (a registered
        # pulse per kind, `credit_return`). The return of this cycle is not looked at by the
        # decision (only by the counter's next value): the route from the output ends at the
        # counter, a clock of its own.
        credits = Signal(range(self.credits + 1), init=self.credits)
        m.d.sync += credits.eq(credits - step_e + self.credit_return[0] + self.credit_return[1])
        room_next = credits > step_e         # a credit left for the next cycle's beat
        step_next = beats.valid_next & ~beats.payload_next.restart & room_next
        m.d.sync += step_e.eq(step_next)
        # `rewind` = restart | (step & bc.last) fans out to every raster counter of the pipeline
        # (their resets): a register too, from the next values of its three terms.
        hi = bc.period - 1 - bc.lag
        last_next = Mux(rewind_e, int(bc.start[0] == hi), Mux(step_e, bc.pos == hi - 1, bc.last))
        m.d.sync += rewind_e.eq((beats.valid_next & beats.payload_next.restart) | (step_next & last_next))
        m.d.comb += [
            restart_e.eq(head.valid & head.payload.restart),
            head.ready.eq(step_e | restart_e),
            bc.en.eq(step_e),
            bc.rewind.eq(rewind_e),
        ]
        # Sticky from the first padding beat of a cycle to the restart that ends it.
        # `padded` (= padding | head.payload.pad) is a register from the next values of both:
        # it selects the zeros of every output bit (the ESTMD's ECP5 critical path as logic).
        padding = Signal()
        padded_e = Signal()
        padding_next = Mux(restart_e, 0, padding | (step_e & head.payload.pad))
        m.d.sync += [padding.eq(padding_next), padded_e.eq(padding_next | beats.payload_next.pad)]
        frame_next_e = Signal.like(self.frame)
        with m.If(restart_e):
            m.d.comb += frame_next_e.eq(0)
        with m.Elif(step_e & bc.last & (frame_e != self.max_frame)):
            m.d.comb += frame_next_e.eq(frame_e + 1)
        with m.Else():
            m.d.comb += frame_next_e.eq(frame_e)
        m.d.sync += frame_e.eq(frame_next_e)
        # The second level: every output is the early value one clock later, so all stay aligned
        # with `step`. `step` (thousands of clock-enable loads, copied by
        # fpga.register_replication) is a plain register whose D is `step_e`: a full clock for
        # the route from `step_e` to each copy, and one from each copy to its loads. `rewind`
        # and `padded` fan out across the pipeline too, to fewer loads (the raster counters'
        # set/reset pins; the zero select of the output register and the sticky overflow bits)
        # but in instances placed as far apart. All three are marked as fan-out tree outputs: the
        # replication gives each loading instance its own copies (`step`'s copies by groups of
        # loads in name order spanned instances: the combined design's top path was a copy by
        # the photoreceptor's 240 loads, 8.84 ns of route from its 16 in the retina blur).
        # `rewind` is high the clock after a reset (its init): a reset starts a frame cycle, and
        # the pipelines' counters (reset-less) take their start from it.
        step = Signal(name="step_q", attrs={FANOUT_TREE: 1})
        rewind = Signal(init=1, name="rewind_q", attrs={FANOUT_TREE: 1})
        padded = Signal(name="padded_q", attrs={FANOUT_TREE: 1})
        m.d.comb += [self.step.eq(step), self.rewind.eq(rewind), self.padded.eq(padded)]
        m.d.sync += [
            step.eq(step_e), rewind.eq(rewind_e), self.restart.eq(restart_e),
            padded.eq(padded_e), self.frame.eq(frame_e),
            self.data.eq(head.payload.data),
            self.pos.eq(bc.pos), self.x.eq(bc.x), self.y.eq(bc.y), self.valid.eq(bc.valid),
        ]
        m.d.comb += self.frame_next.eq(frame_e)
        return m


class OutputQueue(wiring.Component):
    """The output side of a pipeline: its output register's beats queued for the output stream.

    The pipeline's output register (``i``: ``valid`` and payload, registers the pipeline loads on
    ``step``, see :func:`drive_output`) holds an output beat for one clock; the queue always
    takes it: the frame controller decides a beat only with a credit, and there are ``depth``
    credits, one per entry. A :class:`~amaranth.lib.fifo.SyncFIFO` of ``depth`` entries, then a
    :class:`~hdl.skid_buffer.SkidBuffer` at the ports (``o``: valid and payload straight from
    registers; the queue's memory read is not in front of a port). An entry leaving the queue
    returns its credit: ``returned``, a register, high the clock after (the beats without
    output return theirs in :func:`drive_output`).

    Parameters
    ----------
    shape : shape-like
        Payload shape.
    depth : int
        Entries (the controller's ``credits``).

    Members
    -------
    i : In(stream.Signature(shape))
        The output register; ``i.ready`` is not driven (there is always room).
    o : Out(stream.Signature(shape))
        The output stream.
    returned : Out(1)
        An entry left the queue in the previous clock (a register).
    """

    def __init__(self, shape, depth):
        if depth < 1:
            raise ValueError(f"depth must be >= 1, got {depth}")
        self.shape, self.depth = shape, depth
        super().__init__({
            "i": In(stream.Signature(shape)),
            "o": Out(stream.Signature(shape)),
            "returned": Out(1),
        })

    def elaborate(self, platform):
        m = Module()
        width = Shape.cast(self.shape).width
        m.submodules.fifo = fifo = SyncFIFO(width=width, depth=self.depth)
        m.submodules.pin_slice = pins = SkidBuffer(self.shape)
        wiring.connect(m, pins.o, wiring.flipped(self.o))
        m.d.comb += [
            fifo.w_en.eq(self.i.valid), fifo.w_data.eq(self.i.payload.as_value()),
            pins.i.valid.eq(fifo.r_rdy), pins.i.payload.eq(fifo.r_data), fifo.r_en.eq(pins.i.ready),
        ]
        m.d.sync += self.returned.eq(fifo.r_rdy & fifo.r_en)
        return m


def drive_output(m, ctrl, port, valid):
    """Build a pipeline's output side: an :class:`OutputQueue` (``m.submodules.output_queue``,
    ``ctrl.credits`` entries) feeding ``port``, its output register's ``valid``, and the
    controller's credit returns. Returns the output register (the queue's ``i``).

    The caller loads the returned register's payload on ``ctrl.step``; its ``valid`` is high the
    clock after a beat whose output is a pixel, and the queue takes it then. A beat without
    output returns its credit at once (a register).

    Parameters
    ----------
    m : Module
    ctrl : FrameController
    port : stream interface
        The pipeline's output stream (``self.o``).
    valid : Value
        The beat's output is a pixel (sampled on ``ctrl.step``).
    """
    m.submodules.output_queue = queue = OutputQueue(port.payload.shape(), ctrl.credits)
    wiring.connect(m, queue.o, wiring.flipped(port))
    skip = Signal(name="out_skip")
    m.d.sync += [queue.i.valid.eq(ctrl.step & valid), skip.eq(ctrl.step & ~valid)]
    m.d.comb += ctrl.credit_return.eq(Cat(skip, queue.returned))
    return queue.i
