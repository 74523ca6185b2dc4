"""Amaranth 0.5 streaming hardware of the motion detectors, bit-exact with ``fixedpoint``.

Every design is elaborated from the same config object as the integer model (SPEC section 4) and
streams one pixel per clock through :mod:`amaranth.lib.stream` interfaces whose payload carries
the sample and the ``sof``/``eol`` framing bits (:mod:`hdl.stream`).

Designs
    :class:`PixelEMD` (:mod:`hdl.pixel_emd`), :class:`ESTMD` (:mod:`hdl.estmd`);
    :mod:`hdl.axis_top` wraps either with AXI4-Stream port names for the Verilog export

Reusable streaming pieces (generic over word shapes and sizes)
    :mod:`hdl.stream`       payload layout ``{data, sof, eol}``, stream signatures, the
                            ``en/valid/first`` members of the pipelined stage units
    :mod:`hdl.framing`      beat/flush frame controller with framing-error detection,
                            per-stage raster position counters
    :mod:`hdl.skid_buffer`  register slice cutting the paths through a stream handshake
    :mod:`hdl.line_buffer`  line buffers and delay lines on ``lib.memory.Memory``
    :mod:`hdl.window`       zero-padded k x k windows and shifted-neighbour taps
    :mod:`hdl.frame_store`  per-pixel temporal state behind a documented read/write port
    :mod:`hdl.delay`        enable-gated delay registers of the fixed-latency pipelines
    :mod:`hdl.adder_tree`   pipelined adder trees of the window sums
    :mod:`hdl.lowpass`      one first-order lowpass update (combinational; pixelEMD)
    :mod:`hdl.lp_update`    the same update pipelined in three beats (ESTMD)
    :mod:`hdl.isqrt`        floor integer square root (combinational or pipelined)
    :mod:`hdl.requantize`   rounding and overflow, the twins of ``fixedpoint.formats``
    :mod:`hdl.simulate`     testbench helpers and simulator drivers of both designs

pixelEMD stages (named as in ``golden`` and ``fixedpoint``)
    :mod:`hdl.temporal_derivative`, :mod:`hdl.hysteresis`, :mod:`hdl.hg_filters`,
    :mod:`hdl.emd_products`, :mod:`hdl.pooling`

ESTMD stages (named as in ``golden`` and ``fixedpoint``)
    :mod:`hdl.receptor_sampling`, :mod:`hdl.retina_blur`, :mod:`hdl.photoreceptor` (with
    :mod:`hdl.power_table` and :mod:`hdl.divider`), :mod:`hdl.lamina`,
    :mod:`hdl.medulla_split`, :mod:`hdl.fdsr`, :mod:`hdl.lateral_inhibition`, :mod:`hdl.lobula`
"""

from .combined import PixelEMDAndESTMD
from .emd_products import EMDProducts
from .estmd import ESTMD
from .frame_store import FrameStore, FrameStorePort
from .framing import FrameController, FramingStatus, RasterCounter
from .hg_filters import HGFilters
from .hysteresis import Hysteresis
from .isqrt import Isqrt
from .line_buffer import Delay, LineBuffer
from .lowpass import LowPass
from .pixel_emd import OverflowStatus, PixelEMD, result_layout
from .pooling import Pooling
from .stream import frame_layout, frame_signature
from .temporal_derivative import TemporalDerivative
from .window import Window, cross_taps

__all__ = [
    "PixelEMD", "ESTMD", "PixelEMDAndESTMD", "result_layout", "OverflowStatus",
    "frame_layout", "frame_signature",
    "FrameController", "FramingStatus", "RasterCounter",
    "LineBuffer", "Delay", "Window", "cross_taps",
    "FrameStore", "FrameStorePort",
    "LowPass", "Isqrt",
    "TemporalDerivative", "Hysteresis", "HGFilters", "EMDProducts", "Pooling",
]
