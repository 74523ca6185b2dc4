# amaranth: UnusedElaboratable=no
# (the units built here only for their numbers, see _probe, are never elaborated: no mistake)
"""``ESTMD``: the streaming ESTMD, bit-exact with ``fixedpoint.estmd``.

One input pixel per clock sustained. Elaborated from a :class:`fixedpoint.ESTMDConfig` (any
formats, blur size, ``subsample = k``, ``li_scale``, polarity dark/light/both) and the input frame size.

Interfaces
----------
``i``        In(stream): payload ``{data: 8-bit pixel, sof, eol}`` (:mod:`hdl.stream`), frames of
             ``width x height`` pixels
``o``        Out(stream): payload ``{data: {output}, sof, eol}`` (:attr:`result_layout`; ``output``
             in the ``output`` format), frames of ``width // k x height // k`` receptors; with
             ``debug=True`` the payload also carries ``lmc`` (``Y``), ``li_on`` and ``li_off`` of
             the same receptor
``status``   sticky framing-error bits (:data:`hdl.framing.FramingStatus`), cleared by reset
``overflow`` sticky per-stage overflow bits (:data:`OverflowStatus`, the ``fixedpoint.estmd``
             counter names): set when a sample of a receptor of the frame saturated or wrapped
             (the hardware counterpart of ``IntResult.overflow > 0``), cleared by reset
``*_store``  only with ``external_stores=True``: the four frame-store ports
             (:class:`hdl.frame_store.FrameStorePort`, :attr:`store_names`) for an external memory

Output frame ``t`` is emitted during input frame ``t`` (N input frames give N output frames).

Architecture
------------
A single stall-able beat machine (see :mod:`hdl.framing`): the :class:`~hdl.framing.FrameController`
makes ``step`` (an accepted, well-framed input pixel, or a flush beat, with a credit of the
output queue); receptor sampling moves on every ``step``; the receptor-resolution pipeline after it
moves on *receptor beats* ``rstep``. With ``k = 1``, ``rstep = step``; with ``k > 1``, ``rstep``
is a ``step`` on which receptor sampling delivers a block sum, or a flush beat, so the receptor
pipeline runs ``k**2`` times slower than the input during a frame. Nothing moves without its
enable, so input gaps and output back-pressure never change a result. As in the pixelEMD, the
input passes through register slices (:class:`hdl.skid_buffer.SkidBuffer`), the output register
through an output queue (:class:`hdl.framing.OutputQueue`: a FIFO, then a slice at the pins), and
``step`` is a two-level register tree decided one clock early: six clocks of latency that are not
beats (:mod:`hdl.framing`).

Stages of the receptor pipeline with their lag in receptor beats after the receptor word, as the
lag of the row before plus a term (``w = width // k``, ``c = blur_size // 2``; default-config
terms in brackets), and their key in :attr:`ESTMD.lags` (``tests/test_hdl_estmd.py`` checks
this table against the design)::

    lag                          key      stage                                       default
    0                            R        receptor word R (k = 1: one beat after the
                                          input pixel)
    + c w + c + 2                blur_in  blur_size x blur_size window (hdl.window)     [w + 3]
    + RetinaBlur.latency         I        I; the L frame store is read 3 beats before       [9]
    + Photoreceptor.latency      P        P (L written back state_latency beats after)     [37]
    + Lamina.latency             Y        Y (X, Lc store)                                  [21]
    + MedullaSplit.latency       M        on, off                                           [1]
    + FDSR.latency               F        f_on, f_off (S_on, S_off store)                   [9]
    + LateralInhibition.lag      G        g_on, g_off: per channel the 5s x 5s kernel  [2 w + 14]
                                          (s = li_scale) as a column window, block sums
                                          and a row window (hdl.lateral_inhibition)
    + Lobula.latency             O        output (D store); output register                [15]

Each stage knows its raster position from a :class:`~hdl.framing.RasterCounter` of its lag;
positions outside the frame are not pixels (no memory write, no output, no overflow flag). A
frame broken by a framing error is padded to the end of its cycle (:mod:`hdl.framing`): the
output frame in flight is completed, with zeros from the first padding beat on and no overflow
flag from them. The frame index
(``first`` = frame 0 after reset or after the resynchronising ``sof``) is global because every
stage of a frame finishes inside that frame's cycle.

Numbers (exact, from the properties of an instance)
---------------------------------------------------
- flush beats per frame (:attr:`flush`) = ``receptor_flush + 1`` with ``receptor_flush`` the lag
  of the last stage = ``c w + c + 3 + retina + photoreceptor + lamina + 1 + fdsr + li + lobula``
  latencies and lags, i.e. ``3 w + 110`` for the default config (``S = 19`` divider; with
  ``li_scale = s`` the inhibition's lag grows by ``(5 s - 1 - a) (w + 1)`` beats,
  ``a = (5 s - 1) // 2``). A frame takes ``width * height + flush`` cycles without stalls
  (480 x 270, k = 1: 1550 flush beats, 1.2 %).
- latency (:attr:`latency`): ``flush + 1`` beats from a pixel's input beat to its result on
  ``o`` (``k = 1``); with ``k > 1`` the receptor pipeline's ``receptor_flush`` receptor beats.
- frame stores, bits per receptor (:attr:`store_bits`): ``L`` adapt_state (24), ``X, Lc``
  2 lamina_state (50), ``S_on, S_off`` 2 fdsr_state (50), ``D`` one or two lobula_state (25 dark
  or light, 50 both): 149 bits per receptor by default.
- line buffers (:attr:`line_buffer_bits`, by part :attr:`line_buffer_breakdown`): ``2 c w``
  receptor words (retina window) + ``2 (5 s - 1) w`` fdsr words (the two inhibition column
  windows, ``s = li_scale``) + the receptor-sampling line (``w`` block sums, ``k > 1``);
  the Lipetz table ROM is ``2**width(pow_addr) x width(pow_data)`` bits (:attr:`table_bits`).
"""

from types import SimpleNamespace

from amaranth.hdl import Module, Shape, Signal
from amaranth.lib import data, wiring
from amaranth.lib.wiring import In, Out

from fixedpoint import ESTMDConfig
from fixedpoint.estmd import COUNTERS
from emdfx_base.errors import ParameterError

from .const_product import check_mode
from .fdsr import FDSR
from .frame_store import STORE_READ_LATENCY, FrameStorePort, frame_store, read_at, write_at
from .framing import FrameController, FramingStatus, RasterCounter, drive_output
from .lamina import Lamina
from .lateral_inhibition import LateralInhibition
from .line_buffer import Delay
from .lobula import PAIRS, Lobula
from .medulla_split import MedullaSplit
from .photoreceptor import Photoreceptor
from .receptor_sampling import ReceptorSampling
from .requantize import shape_of
from .retina_blur import RetinaBlur
from .stream import frame_signature
from .window import Window, tap_lag

__all__ = ["ESTMD", "OverflowStatus", "OVERFLOW_COUNTER", "result_layout", "RESULT_FIELDS", "DEBUG_FIELDS"]


def _probe(cls, *args):
    """An instance of a unit only asked for its elaboration-time numbers (latency, widths); built
    in this file, whose linter option above keeps Amaranth from calling it unused."""
    return cls(*args)


OverflowStatus = data.StructLayout({name: 1 for name in COUNTERS})
"""Sticky overflow bits, one per overflow counter of ``fixedpoint.estmd`` (same names)."""

#: The counter of each stage unit's overflow field whose name is not the counter's (two fields of
#: a stage that are two samples of one counter); every other field is its counter's name.
OVERFLOW_COUNTER = {"pow_addr_i": "pow_addr", "pow_addr_l": "pow_addr", "lamina_x": "lamina_state",
                    "lamina_lc": "lamina_state", "lobula_state_on": "lobula_state", "lobula_state_off": "lobula_state"}


#: Fields of one output sample, in payload order (the integer model's names); ``debug=True``
#: appends :data:`DEBUG_FIELDS`.
RESULT_FIELDS = ("output",)
DEBUG_FIELDS = ("lmc", "li_on", "li_off")


def result_layout(config, debug=False):
    """Layout of one output sample: ``{output}`` (with ``debug``: also ``lmc, li_on, li_off``)."""
    f = config.formats
    shapes = {"output": shape_of(f["output"]), "lmc": shape_of(f["lmc"]),
              "li_on": shape_of(f["li"]), "li_off": shape_of(f["li"])}
    return data.StructLayout({name: shapes[name] for name in RESULT_FIELDS + (DEBUG_FIELDS if debug else ())})


class ESTMD(wiring.Component):
    """Streaming ESTMD (see the module docstring).

    Parameters
    ----------
    config : ESTMDConfig
        Formats and constants; the single source of truth shared with ``fixedpoint``.
    width, height : int
        Input frame size in pixels; the receptor frame ``width // k x height // k`` needs at
        least 2 columns and 1 row.
    external_stores : bool
        Expose the four frame-store ports instead of building on-chip stores.
    banked_stores : bool
        On-chip stores banked in depth for block RAM (default) or one memory each (the
        co-simulation export's ``dut_cosim.v``): the same words on every clock
        (:class:`hdl.frame_store.BankedFrameStore`).
    debug : bool
        Add ``lmc``, ``li_on``, ``li_off`` to the output payload.
    multiplier_mode : {"dsp", "logic"}
        How the products with constant coefficients are built (:mod:`hdl.const_product`:
        multiplier blocks or shift-add networks); same results, same latencies.
    """

    #: Frame stores, in pipeline order (L; X, Lc; S_on, S_off; D_off and/or D_on).
    store_names = ("adapt_store", "lamina_store", "fdsr_store", "lobula_store")

    def __new__(cls, config, width, height, **options):
        # Refuse bad parameters before the object exists: a refused design is no unused one.
        cls._check(config, width, height)
        return super().__new__(cls, src_loc_at=1)

    def __init__(self, config, width, height, *, external_stores=False, banked_stores=True, debug=False,
                 multiplier_mode="dsp"):
        self.multiplier_mode = check_mode(multiplier_mode)
        self.banked_stores = banked_stores
        self._build(config, width, height, external_stores, debug)

    @staticmethod
    def _check(config, width, height):
        if not isinstance(config, ESTMDConfig):
            raise ParameterError(f"config must be an ESTMDConfig, got {type(config).__name__}")
        for name, v in (("width", width), ("height", height)):
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ParameterError(f"{name} must be a positive integer, got {v!r}")
        config.check_frame(width, height)   # receptors (2x1 at least) and the inhibition kernel

    def _build(self, config, width, height, external_stores, debug):
        k = config.params.subsample
        self.config, self.width, self.height, self.k = config, width, height, k
        self.out_width, self.out_height = width // k, height // k
        self.external_stores, self.debug = external_stores, debug
        w = self.out_width
        self.result_layout = result_layout(config, debug)

        # Lags in receptor beats after the receptor word (module docstring).
        n = config.params.blur_size
        c = n // 2
        self._retina_lag = tap_lag(w, n, n, c, c)     # the blur window's centre
        lags = {"R": 0, "blur_in": self._retina_lag}
        lags["I"] = lags["blur_in"] + _probe(RetinaBlur, config).latency
        photo = _probe(Photoreceptor, config)
        lags["P"] = lags["I"] + photo.latency
        lags["Y"] = lags["P"] + Lamina.latency
        lags["M"] = lags["Y"] + MedullaSplit.latency
        lags["F"] = lags["M"] + FDSR.latency
        lags["G"] = lags["F"] + _probe(LateralInhibition, config, w, self.out_height).lag
        lags["O"] = lags["G"] + Lobula.latency
        self.lags = lags
        self._state_lags = {"adapt_store": (lags["I"], Photoreceptor.state_latency),
                            "lamina_store": (lags["P"], Lamina.state_latency),
                            "fdsr_store": (lags["M"], FDSR.state_latency),
                            "lobula_store": (lags["G"], Lobula.state_latency)}
        self.receptor_flush = lags["O"]
        self.flush = self.receptor_flush + 1
        self.period = width * height + self.flush
        self.latency = self.flush + 1
        # Receptor counters advance at most once per beat of a frame cycle.
        self._r_base = 1 if k == 1 else 0
        self._r_period = self.period if k == 1 else self.out_width * self.out_height + self.flush
        margin = self._r_period // w + 4
        self._y_shape = Shape.cast(range(-margin, self.out_height + margin))

        self.store_shapes = self.store_layouts(config)
        self._lob_channels = tuple(self.store_shapes["lobula_store"].members)
        self._receptor_bits = _probe(ReceptorSampling, config, width).receptor_bits

        members = {
            "i": In(frame_signature(8)),
            "o": Out(frame_signature(self.result_layout)),
            "status": Out(FramingStatus),
            "overflow": Out(OverflowStatus),
        }
        if external_stores:
            for name in self.store_names:
                members[name] = Out(FrameStorePort(self.store_shapes[name], self.out_width * self.out_height))
        super().__init__(members)

    # -- documented numbers -------------------------------------------------------------
    @staticmethod
    def store_layouts(config):
        """Word layout of each frame store (one word per receptor), independent of the frame size:
        ``{store name: shape}`` in :attr:`store_names` order."""
        f = config.formats
        return {
            "adapt_store": shape_of(f["adapt_state"]),
            "lamina_store": data.StructLayout({"x": shape_of(f["lamina_state"]), "lc": shape_of(f["lamina_state"])}),
            "fdsr_store": data.StructLayout({"on": shape_of(f["fdsr_state"]), "off": shape_of(f["fdsr_state"])}),
            "lobula_store": data.StructLayout({d: shape_of(f["lobula_state"]) for d, _ in PAIRS[config.params.polarity]}),
        }

    @property
    def store_bits(self):
        """Frame-store bits per receptor, ``{store name: bits}``."""
        return {name: Shape.cast(s).width for name, s in self.store_shapes.items()}

    @staticmethod
    def line_buffer_bits_per_column(config):
        """Line-buffer bits per receptor column (the frame's ``width // k``), by part:
        ``receptor_sampling`` (a partial block sum, ``k > 1``), ``retina_window``
        (``blur_size - 1`` receptor words), ``li_windows`` (both channels' ``5 li_scale - 1``
        ``fdsr`` words). Every part is a whole line per receptor column, so the design's total is
        these times ``width // k`` (:attr:`line_buffer_breakdown`)."""
        p = config.params
        probe = _probe(ReceptorSampling, config, 2 * p.subsample)
        return {"receptor_sampling": probe.line_memory_bits // probe.blocks,
                "retina_window": Window.bits(probe.receptor_bits, 1, p.blur_size),
                "li_windows": 2 * _probe(LateralInhibition, config, 1, 1).line_buffer_bits}

    @property
    def line_buffer_breakdown(self):
        """Line-buffer bits by part (whole design): :meth:`line_buffer_bits_per_column` times the
        receptor columns, and with ``debug`` the ``debug_delays``."""
        f = self.config.formats
        out = {part: bits * self.out_width for part, bits in self.line_buffer_bits_per_column(self.config).items()}
        if self.debug:
            out["debug_delays"] = (Delay.bits(shape_of(f["lmc"]), self.lags["O"] - self.lags["Y"])
                                   + 2 * Delay.bits(shape_of(f["li"]), self.lags["O"] - self.lags["G"]))
        return out

    @property
    def line_buffer_bits(self):
        """Bits in line buffers and the receptor-sampling line (whole design, not per pixel)."""
        return sum(self.line_buffer_breakdown.values())

    @property
    def table_bits(self):
        """Bits of the Lipetz power table ROM."""
        f = self.config.formats
        return (1 << f["pow_addr"].width) * f["pow_data"].width

    # -- elaboration: one method per stage, as in golden.estmd -----------------------------
    def elaborate(self, platform):
        m = Module()
        lags = self.lags
        m.submodules.framing = ctrl = FrameController(8, self.width, self.height, flush=self.flush, max_frame=1)
        wiring.connect(m, wiring.flipped(self.i), ctrl.i)
        m.d.comb += self.status.eq(ctrl.status)
        first = ctrl.frame == 0

        rs, rstep = self._receptor_sampling(m, ctrl)
        at = self._raster_counters(m, ctrl, rstep)
        stores = self._frame_stores(m, rstep, at)
        retina = self._retina_blur(m, rstep, at, rs.r)
        photo = self._photoreceptor(m, rstep, at(lags["I"]).valid, first, retina.i, stores["adapt_store"])
        lamina = self._lamina(m, rstep, at(lags["P"]).valid, first, photo.p, stores["lamina_store"])
        split = self._medulla_split(m, rstep, at(lags["Y"]).valid, lamina.y)
        fdsr = self._fdsr(m, rstep, at(lags["M"]).valid, first, split, stores["fdsr_store"])
        li = self._lateral_inhibition(m, rstep, at, {ch: fdsr[ch].f for ch in ("on", "off")})
        lob = self._lobula(m, rstep, at(lags["G"]).valid, first, li, stores["lobula_store"])
        self._output(m, ctrl, rstep, at(lags["O"]), lob.output, lamina.y, li)
        # Sticky overflow bits, at the beat each flag leaves its unit (lag, units of that stage).
        self._sticky_overflow(m, rstep, at, ctrl.padded, [
            (lags["I"], [retina]), (lags["P"], [photo]), (lags["Y"], [lamina]), (lags["M"], [split]),
            (lags["F"], [fdsr["on"], fdsr["off"]]), (lags["G"], [li["on"], li["off"]]), (lags["O"], [lob])])
        return m

    def _receptor_sampling(self, m, ctrl):
        """Receptor sampling on input beats; returns the unit and the receptor beat ``rstep``."""
        step = ctrl.step
        m.submodules.receptor_sampling = rs = ReceptorSampling(self.config, self.width)
        m.d.comb += [rs.en.eq(step), rs.valid.eq(ctrl.valid), rs.p.eq(ctrl.data),
                     rs.sof.eq(ctrl.pos == 0), rs.eol.eq(ctrl.x == self.width - 1)]
        if self.k == 1:
            return rs, step
        # A block sum left over from a frame broken by a framing error is no receptor beat.
        stale = Signal()
        with m.If(ctrl.rewind):
            m.d.sync += stale.eq(1)
        with m.Elif(step):
            m.d.sync += stale.eq(0)
        rstep = Signal()
        m.d.comb += rstep.eq(step & ((rs.valid_out & ~stale) | ~ctrl.valid))   # ~valid: a flush beat
        return rs, rstep

    def _raster_counters(self, m, ctrl, rstep):
        """``at(lag)``: the raster position of the receptor pipeline at ``lag`` (one counter per lag)."""
        counters = {}

        def at(lag):
            if lag not in counters:
                cnt = RasterCounter(self.out_width, self.out_height, lag=self._r_base + lag, period=self._r_period,
                                    reset_less=True)
                m.submodules[f"at_{lag}"] = cnt
                m.d.comb += [cnt.en.eq(rstep), cnt.rewind.eq(ctrl.rewind)]
                counters[lag] = cnt
            return counters[lag]
        return at

    def _frame_stores(self, m, rstep, at):
        """Frame stores, on chip or the external ports: read
        :data:`~hdl.frame_store.STORE_READ_LATENCY` beats before the unit takes the sample (the
        store's read latency: on chip the bank registers, one the block
        RAM's output register, where the register packing moves it; external, two beat
        registers behind the port), written back when
        the unit gives the new state (``state_latency`` beats later). Each store is
        ``(read_data, write_data)`` as the units see them."""
        n = self.out_width * self.out_height
        stores = {}
        for name in self.store_names:
            port = frame_store(m, name, self.store_shapes[name], n, getattr(self, name) if self.external_stores else None,
                               step=rstep, banked=self.banked_stores)
            lag_in, lat = self._state_lags[name]
            rd, wr = at(lag_in - STORE_READ_LATENCY), at(lag_in + lat)
            read_at(m, port, rstep, rd)
            write_at(m, port, rstep, wr)
            stores[name] = SimpleNamespace(read_data=port.read_data, write_data=port.write_data)
        return stores

    def _retina_blur(self, m, rstep, at, r):
        """Blur window over the receptor words, the Gaussian sum: ``I``."""
        n = self.config.params.blur_size
        at_r = at(0)
        m.submodules.blur_window = bw = Window(self._receptor_bits, self.out_width, self.out_height, n, n,
                                               y_shape=self._y_shape)
        m.d.comb += [bw.en.eq(rstep), bw.i.eq(r), bw.y.eq(at_r.y), bw.x.eq(at_r.x)]
        assert bw.lag() == self._retina_lag
        m.submodules.retina_blur = retina = RetinaBlur(self.config, multiplier_mode=self.multiplier_mode)
        m.d.comb += [retina.en.eq(rstep), retina.valid.eq(at(self.lags["blur_in"]).valid)]
        for i in range(n):
            for j in range(n):
                m.d.comb += retina.window[i][j].eq(bw.taps[i][j])
        return retina

    def _photoreceptor(self, m, rstep, valid, first, i, store):
        """Adaptation ``L`` (state in ``adapt_store``) and the Lipetz division: ``P``."""
        m.submodules.photoreceptor = photo = Photoreceptor(self.config, multiplier_mode=self.multiplier_mode)
        m.d.comb += [photo.en.eq(rstep), photo.valid.eq(valid), photo.first.eq(first),
                     photo.i.eq(i), photo.l_in.eq(store.read_data), store.write_data.eq(photo.l_out)]
        return photo

    def _lamina(self, m, rstep, valid, first, p, store):
        """The two lowpasses ``X``, ``Lc`` (state in ``lamina_store``): ``Y = X - Lc``."""
        m.submodules.lamina = lamina = Lamina(self.config, multiplier_mode=self.multiplier_mode)
        m.d.comb += [lamina.en.eq(rstep), lamina.valid.eq(valid), lamina.first.eq(first), lamina.p.eq(p),
                     lamina.x_in.eq(store.read_data.x), lamina.lc_in.eq(store.read_data.lc),
                     store.write_data.x.eq(lamina.x_out), store.write_data.lc.eq(lamina.lc_out)]
        return lamina

    def _medulla_split(self, m, rstep, valid, y):
        """``Y`` into its ON and OFF channels."""
        m.submodules.medulla_split = split = MedullaSplit(self.config)
        m.d.comb += [split.en.eq(rstep), split.valid.eq(valid), split.y.eq(y)]
        return split

    def _fdsr(self, m, rstep, valid, first, split, store):
        """One FDSR per channel (states ``S_on``, ``S_off`` in ``fdsr_store``): ``{ch: unit}``."""
        fdsr = {}
        for ch in ("on", "off"):
            m.submodules[f"fdsr_{ch}"] = u = FDSR(self.config, multiplier_mode=self.multiplier_mode)
            m.d.comb += [u.en.eq(rstep), u.valid.eq(valid), u.first.eq(first),
                         u.v.eq(getattr(split, ch)), u.s_in.eq(store.read_data[ch]),
                         store.write_data[ch].eq(u.s_out)]
            fdsr[ch] = u
        return fdsr

    def _lateral_inhibition(self, m, rstep, at, f):
        """Per channel the inhibition of the ``f`` stream (its windows inside the unit): ``{ch: unit}``."""
        at_f = at(self.lags["F"])
        li = {}
        for ch in ("on", "off"):
            m.submodules[f"lateral_inhibition_{ch}"] = u = LateralInhibition(
                self.config, self.out_width, self.out_height, y_shape=self._y_shape)
            assert self.lags["F"] + u.lag == self.lags["G"]
            m.d.comb += [u.en.eq(rstep), u.i.eq(f[ch]), u.y.eq(at_f.y), u.x.eq(at_f.x)]
            li[ch] = u
        return li

    def _lobula(self, m, rstep, valid, first, li, store):
        """Delay one channel (states ``D`` in ``lobula_store``), correlate with the other: ``output``."""
        m.submodules.lobula = lob = Lobula(self.config, multiplier_mode=self.multiplier_mode)
        m.d.comb += [lob.en.eq(rstep), lob.valid.eq(valid), lob.first.eq(first),
                     lob.g_on.eq(li["on"].g), lob.g_off.eq(li["off"].g)]
        for d in self._lob_channels:
            m.d.comb += [getattr(lob, f"d_{d}_in").eq(store.read_data[d]),
                         store.write_data[d].eq(getattr(lob, f"d_{d}_out"))]
        return lob

    def _output(self, m, ctrl, rstep, at_o, output, lmc, li):
        """The output register: loaded on a beat, taken by the output queue the clock after (a
        beat is decided only with a credit, so there is always room: `step` never depends on
        the downstream `ready`). With ``debug``, ``lmc`` and ``li`` are delayed to it."""
        step, lags, f = ctrl.step, self.lags, self.config.formats
        o = drive_output(m, ctrl, self.o, at_o.valid & rstep)
        with m.If(step):
            m.d.sync += [o.p.sof.eq(at_o.sof), o.p.eol.eq(at_o.eol), o.p.data.output.eq(output)]
        if self.debug:
            m.submodules.lmc_delay = dy = Delay(shape_of(f["lmc"]), lags["O"] - lags["Y"])
            m.d.comb += [dy.en.eq(rstep), dy.i.eq(lmc)]
            with m.If(step):
                m.d.sync += o.p.data.lmc.eq(dy.o)
            for ch in ("on", "off"):
                m.submodules[f"li_{ch}_delay"] = dl = Delay(shape_of(f["li"]), lags["O"] - lags["G"])
                m.d.comb += [dl.en.eq(rstep), dl.i.eq(li[ch].g)]
                with m.If(step):
                    m.d.sync += o.p.data[f"li_{ch}"].eq(dl.o)

        with m.If(step & ctrl.padded):
            m.d.sync += o.p.data.eq(0)      # computed from the padding of a broken frame

    def _sticky_overflow(self, m, rstep, at, padded, stages):
        """Set the ``overflow`` bit of each unit's flags (counter :data:`OVERFLOW_COUNTER` of the
        field) on a receptor beat at that stage's lag, for receptors of the frame (not for the
        padding of a broken frame)."""
        for lag, units in stages:
            hit = rstep & at(lag).valid & ~padded
            for field in units[0].overflow.shape().members:
                for unit in units:
                    with m.If(hit & unit.overflow[field]):
                        m.d.sync += self.overflow[OVERFLOW_COUNTER.get(field, field)].eq(1)
