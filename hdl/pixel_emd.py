"""``PixelEMD``: the streaming pixelEMD, bit-exact with ``fixedpoint.pixel_emd``.

One pixel per clock sustained. Elaborated from a :class:`fixedpoint.PixelEMDConfig` (every
option: FIR or recursive filters, neighbourhood 26/18/8, any shift, any c_pool, any formats) and
the frame size.

Interfaces
----------
``i``        In(stream): payload ``{data: 8-bit pixel, sof, eol}`` (:mod:`hdl.stream`)
``o``        Out(stream): payload ``{data: {mask, dh, dv, c, d}, sof, eol}`` (:attr:`result_layout`;
             ``dh, dv`` in the ``direction`` format, ``c``, ``d`` in theirs)
``status``   sticky framing-error bits (:data:`hdl.framing.FramingStatus`), cleared by reset
``overflow`` sticky per-stage overflow bits (``lp_state, hx, gx, y, direction, correlation, d,
             c``): set when a sample of an emitted pixel saturated or wrapped, the hardware
             counterpart of ``IntResult.overflow`` (cleared by reset)
``pixel_store``, ``filter_store``  only with ``external_stores=True``: the two frame-store ports
             (:class:`hdl.frame_store.FrameStorePort`) for an external memory

Output frame ``t`` of the 26-neighbourhood is emitted while input frame ``t + 1`` arrives (N
input frames give N - 1 output frames; nothing is emitted during the first frame after a
(re)start); the other neighbourhoods emit frame ``t`` during frame ``t``.

Framing errors (:mod:`hdl.framing`) set ``status`` bits and drop the broken input frame; an
output frame being emitted at that moment is completed (every output frame has ``W * H`` beats
with ``eol`` and ``sof`` in place): its beats from the first padding beat on carry zeros
(``tdata = 0``) and set no overflow bit (docs/hardware-interface.md). From the next input ``sof`` on, the outputs are those of
``fixedpoint.pixel_emd`` started at that frame: frame 0 semantics (``dp = 0``, no earlier strong
voxels or masks, recursive states loaded; for 26 nothing emitted during it), exactly as after
reset. The frame stores are not cleared: frame 0 ignores what they hold.

Architecture
------------
A single stall-able pipeline (see :mod:`hdl.framing`): every register and memory access moves
only on a *beat*, ``step = (input pixel valid and well framed, or flush beat) and (a credit
of the output queue)``. So results are bit-exact under any pattern of input gaps and
output back-pressure. Every extra register for timing (frame-store words, the derivative,
multiplier inputs and outputs, rounding, square-root steps) is such a beat register. The beat
enable itself is a two-level register tree (:class:`hdl.framing.FrameController`, decided one
clock early): the input passes through :class:`hdl.skid_buffer.SkidBuffer` slices and the output
through an output queue (:class:`hdl.framing.OutputQueue`: a FIFO, then a slice at the pins; the
clocks are not counted in the beats below), and the framing checks use registered position flags, so no
path runs from a port's ``valid`` or ``ready`` to the enable of thousands of registers. Stages,
with their lag in beats after the input beat of a pixel (``W`` = width, ``s`` = shift, ``q`` =
square-root pipeline stages) and its key in :attr:`PixelEMD.lags` (``tests/test_hdl_pixel_emd.py``
checks this table against the design)::

    lag                      key                  stage
    0                        input                input; read pixel_store (previous pixel,
                                                  hysteresis bits)
    4                        temporal_derivative  pixel_store word (3: the store's read
                                                  latency), temporal_derivative registered
                                                  (1); strong/weak bits; 3x3 window in
    5                        pixel_store_write    write pixel_store (the word registered)
    W + 6                    filter_store_read    read filter_store
    W + 7                    mask                 hysteresis mask at the window centre
    W + 9                    filters_in           hg_filters in (mask registered twice, the
                                                  filter_store word after its read latency)
    W + 11                   filters_out          hg_filters out (FIR and recursive: 2 beats);
                                                  write filter_store; gx cross window and hx
                                                  delay window in
    (s+1) W + s + 21         emd_products         dh, dv, ch, cv (taps, y products, y rounded,
                                                  q_y, the ch/cv operands, full dh/dv/ch/cv,
                                                  rounded, their q)
    (s+1) W + s + 26 + q     pooling              c, d (sums of squares 3, rounding 1, roots q,
                                                  root register 1); loaded into the output
                                                  register with mask, dh, dv (delayed)

``q = ceil(ceil(n / 2) / k) - 1`` with ``k`` = :data:`hdl.pooling.STEPS_PER_STAGE` = 1
square-root step per stage, for the ``n``-bit largest rounded sum of squares
(:meth:`hdl.pooling.Pooling.root_widths`; with vector pooling both roots take the wider ``n``):
default formats ``n = 51``, ``q = 25`` (vector) and ``n = 36``, ``q = 17`` (sum, product).
Borders are zero-padded inside the design (:class:`hdl.window.Window`), from each stage's own
raster position (:class:`hdl.framing.RasterCounter`).

Numbers (all from the properties of an instance)
------------------------------------------------
- Throughput: one pixel per clock; a frame takes ``W * H + flush`` cycles without stalls.
- Flush beats per frame (:attr:`flush`) = lag of the last stage = ``(s + 1) W + s + 26 + q``.
  480x270, s = 1, default formats: 1012 (vector) / 1004 (sum, product), FIR or recursive,
  i.e. 0.78 % over ``W * H``; 8x6: 68 (vector). The frame-store reads take
  :data:`hdl.frame_store.STORE_READ_LATENCY` (3) beats, on chip (banked block RAM, two read
  registers) and external (the port's clock, then two beat registers) alike.
- Latency (:attr:`latency`) = ``flush + 1`` beats (plus the two register-slice clocks) from a
  pixel's input beat to its result on
  ``o`` (480 wide: 1013); for neighbourhood 26 counted from the same pixel of
  the *next* frame, i.e. ``W * H + 2 flush + 1`` beats from the pixel of its own frame.
- Frame stores, bits per pixel (:attr:`store_bits`): ``pixel_store`` = 8 + (0, 1, 3) for
  neighbourhood (8, 18, 26); ``filter_store`` = FIR ``max(h_len, g_delay + g_len) - 1`` (10 with
  the thesis lengths) or recursive ``3 * width(lp_state)`` (63 by default). Default total:
  FIR 18/19/21, recursive 71/72/74 bits per pixel for neighbourhood 8/18/26.
- Line buffers and delay memories, whole design (:attr:`line_buffer_bits`):
  ``2 W * 3`` (hysteresis window) + ``2 s W * width(gx)`` + ``s W * width(hx)`` + the mask delay
  ``s W + s + 14 + q`` bits + the ``dh, dv`` delay ``2 width(direction) (3 + q)`` bits.
  480 wide, default FIR vector: 28888 bits.
"""

from amaranth.hdl import Module, Shape, Signal
from amaranth.lib import data, wiring
from amaranth.lib.wiring import In, Out

from fixedpoint import PixelEMDConfig
from fixedpoint.pixel_emd import OVERFLOW_STAGES
from emdfx_base.errors import ParameterError

from ._signals import register
from .temporal_derivative import TemporalDerivative
from .frame_store import STORE_READ_LATENCY, FrameStorePort, frame_store, read_at, write_at
from .framing import FrameController, FramingStatus, RasterCounter, drive_output
from .hg_filters import HGFilters
from .hysteresis import Hysteresis, frame_delay, history_layout
from .line_buffer import Delay
from .pooling import STEPS_PER_STAGE, Pooling
from .emd_products import EMDProducts
from .requantize import shape_of
from .stream import frame_signature

__all__ = ["PixelEMD", "OverflowStatus", "result_layout", "RESULT_FIELDS"]

OverflowStatus = data.StructLayout({name: 1 for name in OVERFLOW_STAGES})
"""Sticky overflow bits, one per overflow counter of ``fixedpoint.pixel_emd`` (same names)."""

#: Fields of one output sample, in payload order (the integer model's names).
RESULT_FIELDS = ("mask", "dh", "dv", "c", "d")


def result_layout(config):
    """Layout of one output sample: ``{mask, dh, dv, c, d}`` in the config's formats."""
    f = config.formats
    shapes = {"mask": 1, "dh": shape_of(f["direction"]), "dv": shape_of(f["direction"]),
              "c": shape_of(f["c"]), "d": shape_of(f["d"])}
    return data.StructLayout({name: shapes[name] for name in RESULT_FIELDS})


class PixelEMD(wiring.Component):
    """Streaming pixelEMD (see the module docstring).

    Parameters
    ----------
    config : PixelEMDConfig
        Formats and constants; the single source of truth shared with ``fixedpoint``.
    width, height : int
        Frame size (``width >= 2``).
    external_stores : bool
        Expose the two frame-store ports instead of building on-chip stores.
    banked_stores : bool
        On-chip stores banked in depth for block RAM (default) or one memory each (the
        co-simulation export's ``dut_cosim.v``): the same words on every clock
        (:class:`hdl.frame_store.BankedFrameStore`).
    steps_per_stage : int or None
        Square-root steps per pipeline stage (None: combinational roots).
    """

    def __init__(self, config, width, height, *, external_stores=False, banked_stores=True,
                 steps_per_stage=STEPS_PER_STAGE):
        if not isinstance(config, PixelEMDConfig):
            raise ParameterError(f"config must be a PixelEMDConfig, got {type(config).__name__}")
        for name, v, lo in (("width", width, 2), ("height", height, 1)):
            if isinstance(v, bool) or not isinstance(v, int) or v < lo:
                raise ParameterError(f"{name} must be an integer >= {lo}, got {v!r}")
        self.config, self.width, self.height = config, width, height
        self.external_stores, self.banked_stores = external_stores, banked_stores
        p = config.params
        self.neighborhood = p.neighborhood
        self.frame_delay = frame_delay(p.neighborhood)
        self.result_layout = result_layout(config)
        # Row range of every stage counter: positions run up to `flush` beats before and after
        # the frame, and flush <= (s + 1) W + s + 80 for every config (checked below).
        margin = p.shift + 2 + (p.shift + 80) // width + 1
        self._y_shape = Shape.cast(range(-margin, height + margin))

        self.steps_per_stage = steps_per_stage
        # The pixel_store word comes STORE_READ_LATENCY beats after its read at the input beat,
        # and the derivative is registered: the voxel reaches the hysteresis at lag 4.
        td = STORE_READ_LATENCY + 1
        self.lags = {"input": 0, "temporal_derivative": td, "mask": td + Hysteresis.lag_for(width)}
        self.lags["pixel_store_write"] = td + 1   # the word is registered first
        self.lags["filters_in"] = self.lags["mask"] + 2
        self.lags["filter_store_read"] = self.lags["filters_in"] - STORE_READ_LATENCY
        self.lags["filters_out"] = self.lags["filters_in"] + HGFilters.lag_for(config)
        self.lags["emd_products"] = self.lags["filters_out"] + EMDProducts.lag_for(width, p.shift)
        self.lags["pooling"] = self.lags["emd_products"] + Pooling.lag_for(config, steps_per_stage)
        self.flush = self.lags["pooling"]
        self.period = width * height + self.flush
        self.latency = self.flush + 1
        if -(-self.flush // width) > margin or (self.period - 1) // width >= height + margin:
            raise AssertionError("stage positions exceed the window row range")  # design invariant

        layouts = self.store_layouts(config)
        self.pixel_store_shape, self.filter_store_shape = layouts["pixel_store"], layouts["filter_store"]
        self._direction_pair = data.ArrayLayout(shape_of(config.formats["direction"]), 2)
        self._mask_beats = self.lags["pooling"] - self.lags["filters_in"]
        self._direction_beats = self.lags["pooling"] - self.lags["emd_products"]

        members = {
            "i": In(frame_signature(8)),
            "o": Out(frame_signature(self.result_layout)),
            "status": Out(FramingStatus),
            "overflow": Out(OverflowStatus),
        }
        if external_stores:
            members["pixel_store"] = Out(FrameStorePort(self.pixel_store_shape, width * height))
            members["filter_store"] = Out(FrameStorePort(self.filter_store_shape, width * height))
        super().__init__(members)

    # -- documented numbers -------------------------------------------------------------
    @staticmethod
    def store_layouts(config):
        """Word layout of each frame store (one word per pixel), independent of the frame size.

        ``pixel_store``: ``{prev: 8, past: hysteresis bits}`` (the previous pixel for the
        derivative, :func:`hdl.hysteresis.history_layout`); ``filter_store``:
        :meth:`hdl.hg_filters.HGFilters.state_layout` (FIR mask history or recursive states).
        """
        return {"pixel_store": data.StructLayout({"prev": 8, "past": history_layout(config.params.neighborhood)}),
                "filter_store": HGFilters.state_layout(config)}

    @property
    def store_bits(self):
        """Frame-store bits per pixel: ``{"pixel_store": n, "filter_store": n}``."""
        return {"pixel_store": Shape.cast(self.pixel_store_shape).width,
                "filter_store": Shape.cast(self.filter_store_shape).width}

    @property
    def line_buffer_bits(self):
        """Bits in line buffers and delay-line memories (whole design, not per pixel)."""
        return (Hysteresis.bits_for(self.width) + EMDProducts.bits_for(self.config, self.width)
                + Delay.bits(1, self._mask_beats) + Delay.bits(self._direction_pair, self._direction_beats))

    def elaborate(self, platform):
        m = Module()
        W, H = self.width, self.height
        lags = self.lags

        m.submodules.framing = ctrl = FrameController(8, W, H, flush=self.flush, max_frame=2)
        wiring.connect(m, wiring.flipped(self.i), ctrl.i)
        step = ctrl.step
        m.d.comb += self.status.eq(ctrl.status)

        def counter(name):
            c = RasterCounter(W, H, lag=lags[name], period=self.period, reset_less=True)
            m.submodules[f"at_{name}"] = c
            m.d.comb += [c.en.eq(step), c.rewind.eq(ctrl.rewind)]
            return c

        at_1, at_write, at_fread, at_fout, at_prod, at_out = (
            counter(n) for n in ("temporal_derivative", "pixel_store_write", "filter_store_read", "filters_out",
                                 "emd_products", "pooling"))

        # Frame flags; the frame index is global because every stage of a frame finishes inside
        # that frame's cycle (flush = lag of the last stage).
        # Registers, from the index's next value: the same value as the comparators of `frame`
        # on every clock, without them (and the route from the controller) in front of the
        # stages' resets and of `step`'s next value (`emit`; the combined design's ECP5-85k
        # critical path was `frame` -> 3 LUTs -> the reset of an hg_filters register).
        flags = {}
        for name, value in (("first_in", lambda f: f == 0), ("first_out", lambda f: f == self.frame_delay),
                            ("emit", lambda f: f >= self.frame_delay)):
            flags[name] = Signal(name=f"frame_{name}", init=int(value(0)))
            m.d.sync += flags[name].eq(value(ctrl.frame_next))
        first_in, first_out, emit = flags["first_in"], flags["first_out"], flags["emit"]

        # Frame stores: on chip, or the external ports.
        pixel_store = frame_store(m, "pixel_store", self.pixel_store_shape, W * H,
                                  self.pixel_store if self.external_stores else None, step=step,
                                  banked=self.banked_stores)
        filter_store = frame_store(m, "filter_store", self.filter_store_shape, W * H,
                                   self.filter_store if self.external_stores else None, step=step,
                                   banked=self.banked_stores)

        # lag 0: input pixel, read what this pixel left in the previous frame.
        read_at(m, pixel_store, step, ctrl)
        pixels = [ctrl.data]        # pixels[k]: the input pixel at lag k
        for k in range(1, STORE_READ_LATENCY + 2):
            pixels.append(register(m, step, pixels[-1], f"pixel{k}"))

        # lag STORE_READ_LATENCY: the stored word; the derivative, registered.
        stored = pixel_store.read_data
        m.submodules.temporal_derivative = deriv = TemporalDerivative()
        m.d.comb += [deriv.p.eq(pixels[STORE_READ_LATENCY]), deriv.prev.eq(stored.prev), deriv.first.eq(first_in)]
        dp = register(m, step, deriv.dp, "dp")
        past = register(m, step, stored.past, "past", reset=False)

        # lag STORE_READ_LATENCY + 1: hysteresis voxel.
        m.submodules.hysteresis = hyst = Hysteresis(self.neighborhood, self.config.thresholds, W, H,
                                                    y_shape=self._y_shape)
        m.d.comb += [
            hyst.en.eq(step), hyst.y.eq(at_1.y), hyst.x.eq(at_1.x),
            hyst.dp.eq(dp), hyst.past.eq(past), hyst.first.eq(first_in),
        ]
        # lag 5: write pixel_store (the word registered: the hysteresis bits take several LUT
        # levels, and the block RAM's data pins are a long route away).
        word = Signal(self.pixel_store_shape, name="pixel_store_word_next")
        m.d.comb += [word.prev.eq(pixels[STORE_READ_LATENCY + 1]), word.past.eq(hyst.past_next)]
        word = register(m, step, word, "pixel_store_word", reset=False)
        write_at(m, pixel_store, step, at_write, word)

        # lag W + 6: read this pixel's filter state (it comes at filters_in); lag W + 7: the
        # mask at the window centre, registered twice.
        read_at(m, filter_store, step, at_fread)
        mask = register(m, step, hyst.mask, "mask")
        state = filter_store.read_data
        mask = register(m, step, mask, "mask2")

        # lag W + 9 (+2 at the outputs): H and G filters; store the new state.
        m.submodules.hg_filters = hg = HGFilters(self.config)
        m.d.comb += [
            hg.en.eq(step), hg.mask.eq(mask), hg.first.eq(first_out), hg.state.eq(state),
        ]
        write_at(m, filter_store, step, at_fout, hg.state_next)

        # Products and pooling.
        m.submodules.emd_products = prod = EMDProducts(self.config, W, H, y_shape=self._y_shape)
        m.d.comb += [prod.en.eq(step), prod.y.eq(at_fout.y), prod.x.eq(at_fout.x),
                     prod.hx.eq(hg.hx), prod.gx.eq(hg.gx)]
        m.submodules.pooling = pool = Pooling(self.config, steps_per_stage=self.steps_per_stage)
        m.d.comb += [pool.en.eq(step), pool.dh.eq(prod.dh), pool.dv.eq(prod.dv),
                     pool.ch.eq(prod.ch), pool.cv.eq(prod.cv)]

        # Outputs that skip stages are delayed to the last stage.
        m.submodules.mask_delay = mask_delay = Delay(1, self._mask_beats)
        m.submodules.direction_delay = dir_delay = Delay(self._direction_pair, self._direction_beats)
        m.d.comb += [mask_delay.en.eq(step), mask_delay.i.eq(mask),
                     dir_delay.en.eq(step), dir_delay.i[0].eq(prod.dh), dir_delay.i[1].eq(prod.dv)]

        # Output register: loaded on a beat, taken by the output queue the clock after (a beat
        # is decided only with a credit, so there is always room: `step` never depends on the
        # downstream `ready`).
        o = drive_output(m, ctrl, self.o, at_out.valid & emit)
        with m.If(step):
            m.d.sync += [
                o.p.sof.eq(at_out.sof), o.p.eol.eq(at_out.eol),
                o.p.data.mask.eq(mask_delay.o),
                o.p.data.dh.eq(dir_delay.o[0]), o.p.data.dv.eq(dir_delay.o[1]),
                o.p.data.c.eq(pool.c), o.p.data.d.eq(pool.d),
            ]
        with m.If(step & ctrl.padded):
            m.d.sync += o.p.data.eq(0)      # computed from the padding of a broken frame

        # Sticky overflow bits of emitted pixels.
        ov = self.overflow
        with m.If(step & emit & ~ctrl.padded):
            with m.If(at_fout.valid):
                for name in ("lp_state", "hx", "gx"):
                    with m.If(hg.overflow[name]):
                        m.d.sync += ov[name].eq(1)
            with m.If(at_prod.valid):
                for name in ("y", "direction", "correlation"):
                    with m.If(prod.overflow[name]):
                        m.d.sync += ov[name].eq(1)
            with m.If(at_out.valid):
                for name in ("d", "c"):
                    with m.If(pool.overflow[name]):
                        m.d.sync += ov[name].eq(1)
        return m
