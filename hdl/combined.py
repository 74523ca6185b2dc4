# amaranth: UnusedElaboratable=no
# (the two halves are elaborated as submodules of this top; built in __init__ for their numbers)
"""``PixelEMDAndESTMD``: the pixelEMD and the ESTMD side by side on one input stream.

The usual use on a drone camera: wide-field motion and small targets from the same pixels. One
input stream ``i`` (8-bit pixels, ``{data, sof, eol}``) feeds both designs; each keeps its own
output stream, status and overflow bits, and frame stores. Each half is exactly its own top
level (:class:`hdl.PixelEMD`, :class:`hdl.ESTMD`), so each output is bit-exact with its integer
model whatever the other does.

Interfaces
----------
``i``                        In(stream): the pixels of both designs
``o_emd``, ``o_stmd``        Out(stream): the pixelEMD and ESTMD results (each its design's
                             payload)
``status_emd``, ``status_stmd``, ``overflow_emd``, ``overflow_stmd``
                             each design's sticky framing-error and overflow bits
``emd_<store>``, ``stmd_<store>``
                             only with ``external_stores=True``: every frame-store port of both
                             designs (:class:`hdl.frame_store.FrameStorePort`)

The input is a broadcast: a pixel is taken when both halves are ready, so back-pressure on
either output stalls both halves, and neither ever sees a pixel the other missed. For timing the
two halves share nothing but the input word: each half has a register slice of its own in front
of it (:class:`~hdl.skid_buffer.SkidBuffer`, one clock more from the input to each half; beats and
results are unchanged), and ``i.ready`` is one register, ``take``, computed one clock ahead from
the next values of both slices' readies (``take`` = both slices have room). The load of each
branch's slice then depends on ``i.valid`` and ``take`` only, never on the other half's state,
and no combinational path runs from one half to the other (with both designs on an ECP5-85k at
480x270 the placer puts them far apart: a route between them costs several nanoseconds).
"""

from amaranth.hdl import Module, Signal
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out

from .estmd import ESTMD
from .pixel_emd import PixelEMD
from .skid_buffer import SkidBuffer
from .stream import frame_layout, frame_signature

__all__ = ["PixelEMDAndESTMD"]


class PixelEMDAndESTMD(wiring.Component):
    """Both detectors on one input stream (see the module docstring).

    Parameters
    ----------
    pixel_config : fixedpoint.PixelEMDConfig
    estmd_config : fixedpoint.ESTMDConfig
    width, height : int
        Input frame size in pixels.
    external_stores : bool
        Expose every frame-store port instead of building on-chip stores.
    banked_stores : bool
        Both halves' on-chip stores banked (default) or one memory each (co-simulation).
    multiplier_mode : {"dsp", "logic"}
        The ESTMD's constant multipliers (:mod:`hdl.const_product`).

    Attributes
    ----------
    pixel_emd, estmd
        The two halves (their numbers: ``lags``, ``flush``, ``latency``, ...).
    """

    def __init__(self, pixel_config, estmd_config, width, height, *, external_stores=False, banked_stores=True,
                 multiplier_mode="dsp"):
        self.pixel_emd = PixelEMD(pixel_config, width, height, external_stores=external_stores,
                                  banked_stores=banked_stores)
        self.estmd = ESTMD(estmd_config, width, height, external_stores=external_stores,
                           banked_stores=banked_stores, multiplier_mode=multiplier_mode)
        self.width, self.height, self.external_stores = width, height, external_stores
        self.multiplier_mode = multiplier_mode
        self.halves = {"emd": self.pixel_emd, "stmd": self.estmd}
        members = {"i": In(frame_signature(8))}
        for key, half in self.halves.items():
            sig = half.signature.members
            members[f"o_{key}"] = Out(sig["o"].signature)
            members[f"status_{key}"] = Out(sig["status"].shape)
            members[f"overflow_{key}"] = Out(sig["overflow"].shape)
            for name, member in sig.items():
                if name not in ("i", "o", "status", "overflow"):
                    members[f"{key}_{name}"] = Out(member.signature)
        super().__init__(members)

    @property
    def line_buffer_bits(self):
        """Line-buffer bits of both halves."""
        return self.pixel_emd.line_buffer_bits + self.estmd.line_buffer_bits

    @property
    def store_bits(self):
        """Frame-store bits per pixel of both halves, ``{"emd_<store>" or "stmd_<store>": bits}``."""
        return {f"{key}_{name}": bits for key, half in self.halves.items() for name, bits in half.store_bits.items()}

    def elaborate(self, platform):
        m = Module()
        m.submodules.pixel_emd = self.pixel_emd
        m.submodules.estmd = self.estmd
        # Broadcast: a pixel goes into both branch slices on the same edge, when both have room.
        # `take` (= both slices' `i.ready`, which are registers) is itself a register, from their
        # next values, so that neither slice's load depends on the other slice.
        take = Signal(init=1)
        slices = {}
        for key, half in self.halves.items():
            m.submodules[f"{key}_input_slice"] = sl = slices[key] = SkidBuffer(frame_layout(8))
            m.d.comb += [sl.i.payload.eq(self.i.payload), sl.i.valid.eq(self.i.valid & take)]
            wiring.connect(m, sl.o, half.i)
        m.d.sync += take.eq(slices["emd"].ready_next & slices["stmd"].ready_next)
        m.d.comb += self.i.ready.eq(take)
        for key, half in self.halves.items():
            wiring.connect(m, half.o, wiring.flipped(getattr(self, f"o_{key}")))
            m.d.comb += [getattr(self, f"status_{key}").eq(half.status),
                         getattr(self, f"overflow_{key}").eq(half.overflow)]
            for name in half.signature.members:
                if name not in ("i", "o", "status", "overflow"):
                    wiring.connect(m, getattr(half, name), wiring.flipped(getattr(self, f"{key}_{name}")))
        return m
