"""``ESTMD``: the streaming ESTMD, bit-exact with ``fixedpoint.estmd``.

One input pixel per clock sustained. Elaborated from a :class:`fixedpoint.ESTMDConfig` (any
formats, blur size, ``subsample = k``, polarity dark/light/both) and the input frame size.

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
makes ``step`` (an accepted, well-framed input pixel, or a flush beat, while the output register
is free); receptor sampling moves on every ``step``; the receptor-resolution pipeline after it
moves on *receptor beats* ``rstep``. With ``k = 1``, ``rstep = step``; with ``k > 1``, ``rstep``
is a ``step`` on which receptor sampling delivers a block sum, or a flush beat, so the receptor
pipeline runs ``k**2`` times slower than the input during a frame. Nothing moves without its
enable, so input gaps and output back-pressure never change a result. As in the pixelEMD, the
input and the output register pass through register slices (:class:`hdl.skid_buffer.SkidBuffer`)
and ``step`` is a register: three clocks of latency that are not beats.

Stages of the receptor pipeline with their lag in receptor beats after the receptor word
(``w = width // k``, ``c = blur_size // 2``; default-config numbers in brackets)::

    0                        receptor word R (k = 1: one beat after the input pixel)
    c w + c + 2              blur_size x blur_size window (hdl.window, zero-padded)     [w + 3]
    + RetinaBlur.latency     I; the L frame store is read one beat before                [4]
    + Photoreceptor.latency  P (L written back state_latency beats after I)            [27]
    + Lamina.latency         Y (X, Lc store)                                            [7]
    + 1                      on, off (MedullaSplit)
    + FDSR.latency           f_on, f_off (S_on, S_off store)                            [3]
    + 2 w + 4                two 5x5 windows
    + LateralInhibition      g_on, g_off                                                [3]
    + Lobula.latency         output (D store); output register                          [5]

Each stage knows its raster position from a :class:`~hdl.framing.RasterCounter` of its lag;
positions outside the frame are not pixels (no memory write, no output, no overflow flag), which
is also how in-flight samples of a frame broken by a framing error are discarded. The frame index
(``first`` = frame 0 after reset or after the resynchronising ``sof``) is global because every
stage of a frame finishes inside that frame's cycle.

Numbers (exact, from the properties of an instance)
---------------------------------------------------
- flush beats per frame (:attr:`flush`) = ``receptor_flush + 1`` with ``receptor_flush`` the lag
  of the last stage = ``(c + 2) w + c + 6 + retina + photoreceptor + lamina + 1 + fdsr + li +
  lobula`` latencies, i.e. ``3 w + 58`` for the default config (``S = 19`` divider). A frame takes
  ``width * height + flush`` cycles without stalls (480 x 270, k = 1: 1498 flush beats, 1.2 %).
- latency (:attr:`latency`): ``flush + 1`` beats from a pixel's input beat to its result on
  ``o`` (``k = 1``); with ``k > 1`` the receptor pipeline's ``receptor_flush`` receptor beats.
- frame stores, bits per receptor (:attr:`store_bits`): ``L`` adapt_state (24), ``X, Lc``
  2 lamina_state (50), ``S_on, S_off`` 2 fdsr_state (50), ``D`` one or two lobula_state (25 dark
  or light, 50 both): 149 bits per receptor by default.
- line buffers (:attr:`line_buffer_bits`): ``2 c w`` receptor words (retina window) + ``2 * 4 w``
  fdsr words (the two 5x5 windows) + the receptor-sampling line (``w`` block sums, ``k > 1``);
  the Lipetz table ROM is ``2**width(pow_addr) x width(pow_data)`` bits (:attr:`table_bits`).
"""

from amaranth.hdl import Module, Mux, Shape, Signal
from amaranth.lib import data, wiring
from amaranth.lib.wiring import In, Out

from fixedpoint import ESTMDConfig
from fixedpoint.estmd import COUNTERS
from emdfx_base.errors import ParameterError

from .fdsr import FDSR
from .frame_store import FrameStore, FrameStorePort
from .framing import FrameController, FramingStatus, RasterCounter, drive_output_valid
from .lamina import Lamina
from .lateral_inhibition import LateralInhibition
from .line_buffer import Delay
from .lobula import Lobula
from .medulla_split import MedullaSplit
from .photoreceptor import Photoreceptor
from .receptor_sampling import ReceptorSampling
from .requantize import shape_of
from .retina import RetinaBlur
from .skid_buffer import SkidBuffer
from .stream import frame_signature
from .window import Window, tap_lag

__all__ = ["ESTMD", "OverflowStatus", "result_layout"]

def _probe(cls, *args):
    """An instance of a unit only asked for its elaboration-time numbers (latency, widths)."""
    unit = cls(*args)
    unit._MustUse__silence = True   # never elaborated: not an unused-design mistake
    return unit


OverflowStatus = data.StructLayout({name: 1 for name in COUNTERS})
"""Sticky overflow bits, one per overflow counter of ``fixedpoint.estmd`` (same names)."""


def result_layout(config, debug=False):
    """Layout of one output sample: ``{output}`` (with ``debug``: also ``lmc, li_on, li_off``)."""
    f = config.formats
    fields = {"output": shape_of(f["output"])}
    if debug:
        fields.update({"lmc": shape_of(f["lmc"]), "li_on": shape_of(f["li"]), "li_off": shape_of(f["li"])})
    return data.StructLayout(fields)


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
    debug : bool
        Add ``lmc``, ``li_on``, ``li_off`` to the output payload.
    """

    #: Frame stores, in pipeline order (L; X, Lc; S_on, S_off; D_off and/or D_on).
    store_names = ("adapt_store", "lamina_store", "fdsr_store", "lobula_store")

    def __init__(self, config, width, height, *, external_stores=False, debug=False):
        try:
            self._check(config, width, height)
        except ParameterError:
            self._MustUse__silence = True   # a refused design is no unused one
            raise
        self._build(config, width, height, external_stores, debug)

    @staticmethod
    def _check(config, width, height):
        if not isinstance(config, ESTMDConfig):
            raise ParameterError(f"config must be an ESTMDConfig, got {type(config).__name__}")
        for name, v in (("width", width), ("height", height)):
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ParameterError(f"{name} must be a positive integer, got {v!r}")
        k = config.params.subsample
        if width // k < 2 or height // k < 1:
            raise ParameterError(f"{width}x{height} pixels give {width // k}x{height // k} receptors at "
                                 f"subsample={k}; at least 2x1 are needed")

    def _build(self, config, width, height, external_stores, debug):
        k = config.params.subsample
        self.config, self.width, self.height, self.k = config, width, height, k
        self.out_width, self.out_height = width // k, height // k
        self.external_stores, self.debug = external_stores, debug
        f = config.formats
        w = self.out_width
        self.result_layout = result_layout(config, debug)

        # Lags in receptor beats after the receptor word (module docstring).
        n = config.params.blur_size
        c = n // 2
        self._retina_lag = tap_lag(w, n, n, c, c)     # the blur window's centre
        self._li_window_lag = tap_lag(w, 5, 5, 2, 2)  # the same for 5x5
        lags = {"R": 0, "blur_in": self._retina_lag}
        lags["I"] = lags["blur_in"] + _probe(RetinaBlur, config).latency
        photo = _probe(Photoreceptor, config)
        lags["P"] = lags["I"] + photo.latency
        lags["Y"] = lags["P"] + Lamina.latency
        lags["M"] = lags["Y"] + MedullaSplit.latency
        lags["F"] = lags["M"] + FDSR.latency
        lags["G_in"] = lags["F"] + self._li_window_lag
        lags["G"] = lags["G_in"] + LateralInhibition.latency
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

        lob_channels = _probe(Lobula, config).channels
        self.store_shapes = {
            "adapt_store": shape_of(f["adapt_state"]),
            "lamina_store": data.StructLayout({"x": shape_of(f["lamina_state"]), "lc": shape_of(f["lamina_state"])}),
            "fdsr_store": data.StructLayout({"on": shape_of(f["fdsr_state"]), "off": shape_of(f["fdsr_state"])}),
            "lobula_store": data.StructLayout({d: shape_of(f["lobula_state"]) for d in lob_channels}),
        }
        self._lob_channels = lob_channels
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
    @property
    def store_bits(self):
        """Frame-store bits per receptor, ``{store name: bits}``."""
        return {name: Shape.cast(s).width for name, s in self.store_shapes.items()}

    @property
    def line_buffer_bits(self):
        """Bits in line buffers and the receptor-sampling line (whole design, not per pixel)."""
        f = self.config.formats
        w, n = self.out_width, self.config.params.blur_size
        rs = _probe(ReceptorSampling, self.config, self.width).line_memory_bits
        debug = 0
        if self.debug:
            debug = (Delay.bits(shape_of(f["lmc"]), self.lags["O"] - self.lags["Y"])
                     + 2 * Delay.bits(shape_of(f["li"]), self.lags["O"] - self.lags["G"]))
        return (rs + Window.bits(self._receptor_bits, w, n)
                + 2 * Window.bits(shape_of(f["fdsr"]), w, 5) + debug)

    @property
    def table_bits(self):
        """Bits of the Lipetz power table ROM."""
        f = self.config.formats
        return (1 << f["pow_addr"].width) * f["pow_data"].width

    def elaborate(self, platform):
        m = Module()
        W, H = self.width, self.height
        w, h = self.out_width, self.out_height
        lags, base = self.lags, self._r_base
        cfg = self.config

        m.submodules.framing = ctrl = FrameController(8, W, H, flush=self.flush, max_frame=1)
        wiring.connect(m, wiring.flipped(self.i), ctrl.i)
        step = ctrl.step
        m.d.comb += self.status.eq(ctrl.status)
        first = ctrl.frame == 0

        # Receptor sampling on input beats; the receptor pipeline moves on receptor beats.
        m.submodules.receptor_sampling = rs = ReceptorSampling(cfg, W)
        m.d.comb += [rs.en.eq(step), rs.valid.eq(ctrl.valid), rs.p.eq(ctrl.data),
                     rs.sof.eq(ctrl.pos == 0), rs.eol.eq(ctrl.x == W - 1)]
        if self.k == 1:
            rstep = step
        else:
            # A block sum left over from a frame broken by a framing error is no receptor beat.
            stale = Signal()
            with m.If(ctrl.rewind):
                m.d.sync += stale.eq(1)
            with m.Elif(step):
                m.d.sync += stale.eq(0)
            rstep = Signal()
            m.d.comb += rstep.eq(step & ((rs.valid_out & ~stale) | ~ctrl.valid))   # ~valid: a flush beat

        counters = {}

        def at(lag):
            if lag not in counters:
                cnt = RasterCounter(w, h, lag=base + lag, period=self._r_period)
                m.submodules[f"at_{lag}"] = cnt
                m.d.comb += [cnt.en.eq(rstep), cnt.rewind.eq(ctrl.rewind)]
                counters[lag] = cnt
            return counters[lag]

        # Frame stores: on chip, or the external ports. Read one beat before the unit takes the
        # sample, written back when the unit gives the new state (state_latency beats later).
        stores = {}
        for name in self.store_names:
            if self.external_stores:
                port = getattr(self, name)
            else:
                port = FrameStorePort(self.store_shapes[name], w * h).create(path=(name,))
                m.submodules[name] = fs = FrameStore(self.store_shapes[name], w * h)
                wiring.connect(m, port, fs.port)
            lag_in, lat = self._state_lags[name]
            rd, wr = at(lag_in - 1), at(lag_in + lat)
            m.d.comb += [port.read_addr.eq(Mux(rd.valid, rd.pos, 0)), port.read_en.eq(rstep & rd.valid),
                         port.write_addr.eq(Mux(wr.valid, wr.pos, 0)), port.write_en.eq(rstep & wr.valid)]
            stores[name] = port

        # Retina: blur window over the receptor words, the Gaussian sum.
        n = cfg.params.blur_size
        at_r = at(0)
        m.submodules.blur_window = bw = Window(self._receptor_bits, w, h, n, n, y_shape=self._y_shape)
        m.d.comb += [bw.en.eq(rstep), bw.i.eq(rs.r), bw.y.eq(at_r.y), bw.x.eq(at_r.x)]
        assert bw.lag() == self._retina_lag
        m.submodules.retina = retina = RetinaBlur(cfg)
        m.d.comb += [retina.en.eq(rstep), retina.valid.eq(at(lags["blur_in"]).valid)]
        for i in range(n):
            for j in range(n):
                m.d.comb += retina.window[i][j].eq(bw.taps[i][j])

        # Photoreceptor, lamina, medulla split, FDSR: per-pixel recursions.
        st = stores
        m.submodules.photoreceptor = photo = Photoreceptor(cfg)
        m.d.comb += [photo.en.eq(rstep), photo.valid.eq(at(lags["I"]).valid), photo.first.eq(first),
                     photo.i.eq(retina.i), photo.l_in.eq(st["adapt_store"].read_data),
                     st["adapt_store"].write_data.eq(photo.l_out)]
        m.submodules.lamina = lamina = Lamina(cfg)
        m.d.comb += [lamina.en.eq(rstep), lamina.valid.eq(at(lags["P"]).valid), lamina.first.eq(first),
                     lamina.p.eq(photo.p),
                     lamina.x_in.eq(st["lamina_store"].read_data.x), lamina.lc_in.eq(st["lamina_store"].read_data.lc),
                     st["lamina_store"].write_data.x.eq(lamina.x_out),
                     st["lamina_store"].write_data.lc.eq(lamina.lc_out)]
        m.submodules.medulla_split = split = MedullaSplit(cfg)
        m.d.comb += [split.en.eq(rstep), split.valid.eq(at(lags["Y"]).valid), split.y.eq(lamina.y)]
        fdsr = {}
        for ch in ("on", "off"):
            m.submodules[f"fdsr_{ch}"] = u = FDSR(cfg)
            m.d.comb += [u.en.eq(rstep), u.valid.eq(at(lags["M"]).valid), u.first.eq(first),
                         u.v.eq(getattr(split, ch)), u.s_in.eq(getattr(st["fdsr_store"].read_data, ch)),
                         getattr(st["fdsr_store"].write_data, ch).eq(u.s_out)]
            fdsr[ch] = u

        # Lateral inhibition: a 5x5 window and the kernel sum per channel.
        at_f = at(lags["F"])
        li = {}
        for ch in ("on", "off"):
            m.submodules[f"li_window_{ch}"] = win = Window(shape_of(cfg.formats["fdsr"]), w, h, 5, 5,
                                                           y_shape=self._y_shape)
            assert win.lag() == self._li_window_lag
            m.d.comb += [win.en.eq(rstep), win.i.eq(fdsr[ch].f), win.y.eq(at_f.y), win.x.eq(at_f.x)]
            m.submodules[f"lateral_inhibition_{ch}"] = u = LateralInhibition(cfg)
            m.d.comb += [u.en.eq(rstep), u.valid.eq(at(lags["G_in"]).valid)]
            for i in range(5):
                for j in range(5):
                    m.d.comb += u.window[i][j].eq(win.taps[i][j])
            li[ch] = u

        # Lobula.
        m.submodules.lobula = lob = Lobula(cfg)
        m.d.comb += [lob.en.eq(rstep), lob.valid.eq(at(lags["G"]).valid), lob.first.eq(first),
                     lob.g_on.eq(li["on"].g), lob.g_off.eq(li["off"].g)]
        for d in self._lob_channels:
            m.d.comb += [getattr(lob, f"d_{d}_in").eq(getattr(st["lobula_store"].read_data, d)),
                         getattr(st["lobula_store"].write_data, d).eq(getattr(lob, f"d_{d}_out"))]

        # Output register: holds its beat until read; a beat needs it free.
        at_o = at(lags["O"])
        # It feeds a register slice, so that `free` (hence the registered beat enable) comes
        # from registers and never from the downstream `ready`.
        m.submodules.output_slice = out_slice = SkidBuffer(self.o.payload.shape())
        wiring.connect(m, out_slice.o, wiring.flipped(self.o))
        o = out_slice.i
        drive_output_valid(m, ctrl, out_slice, at_o.valid & rstep)
        with m.If(step):
            m.d.sync += [o.p.sof.eq(at_o.sof), o.p.eol.eq(at_o.eol), o.p.data.output.eq(lob.output)]
        if self.debug:
            m.submodules.lmc_delay = dy = Delay(shape_of(cfg.formats["lmc"]), lags["O"] - lags["Y"])
            m.d.comb += [dy.en.eq(rstep), dy.i.eq(lamina.y)]
            with m.If(step):
                m.d.sync += o.p.data.lmc.eq(dy.o)
            for ch in ("on", "off"):
                m.submodules[f"li_{ch}_delay"] = dl = Delay(shape_of(cfg.formats["li"]), lags["O"] - lags["G"])
                m.d.comb += [dl.en.eq(rstep), dl.i.eq(li[ch].g)]
                with m.If(step):
                    m.d.sync += o.p.data[f"li_{ch}"].eq(dl.o)

        # Sticky overflow bits of receptors of the frame, at the beat each flag leaves its unit.
        flags = [
            (lags["I"], "retina", [retina.overflow_retina]),
            (lags["P"], "adapt_state", [photo.overflow_adapt_state]),
            (lags["P"], "pow_addr", [photo.overflow_pow_addr_i, photo.overflow_pow_addr_l]),
            (lags["P"], "photoreceptor", [photo.overflow_photoreceptor]),
            (lags["Y"], "lamina_state", [lamina.overflow_lamina_x, lamina.overflow_lamina_lc]),
            (lags["Y"], "lmc", [lamina.overflow_lmc]),
            (lags["M"], "lmc", [split.overflow_lmc]),
            (lags["F"], "fdsr_state", [fdsr["on"].overflow_fdsr_state, fdsr["off"].overflow_fdsr_state]),
            (lags["F"], "fdsr", [fdsr["on"].overflow_fdsr, fdsr["off"].overflow_fdsr]),
            (lags["G"], "li", [li["on"].overflow_li, li["off"].overflow_li]),
            (lags["O"], "lobula_state", [getattr(lob, f"overflow_lobula_state_{d}") for d in self._lob_channels]),
            (lags["O"], "output", [lob.overflow_output]),
        ]
        ov = self.overflow
        for lag, name, bits in flags:
            hit = rstep & at(lag).valid
            for b in bits:
                with m.If(hit & b):
                    m.d.sync += ov[name].eq(1)
        return m
