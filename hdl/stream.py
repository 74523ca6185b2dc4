"""Stream layout of the video interfaces: one pixel per transfer with its two framing bits, and
the members every pipelined stage unit shares (:func:`stage_members`).

Every stream of the designs (pixel input, results output) is an :mod:`amaranth.lib.stream`
interface whose payload is the :func:`frame_layout` of its sample::

    data  the sample (any shape: an 8-bit pixel, a struct of results)
    sof   first pixel of a frame   (AXI4-Stream video ``tuser``)
    eol   last pixel of a line     (AXI4-Stream video ``tlast``)

A frame of ``width x height`` pixels is sent in raster order (rows top to bottom, each row left to
right); exactly the pixel at ``(0, 0)`` carries ``sof`` and exactly the pixels at
``x = width - 1`` carry ``eol``. Transfers follow the ``valid``/``ready`` handshake of
:mod:`amaranth.lib.stream`: a payload moves on a clock edge where both are high, ``valid`` never
waits for ``ready``.
"""

from amaranth.lib import data, stream, wiring
from amaranth.lib.wiring import In, Out

__all__ = ["frame_layout", "frame_signature", "stage_members"]


def frame_layout(data_shape):
    """Payload layout ``{data: data_shape, sof: 1, eol: 1}`` of a video stream."""
    return data.StructLayout({"data": data_shape, "sof": 1, "eol": 1})


def frame_signature(data_shape):
    """:class:`amaranth.lib.stream.Signature` carrying :func:`frame_layout` payloads."""
    return stream.Signature(frame_layout(data_shape))


def stage_members(inputs, outputs, *, first=False, state=None, overflow=()):
    """Members of a fixed-latency stage unit of the ESTMD pipeline, in the one order all share.

    ``en`` (beat enable of every register) and ``valid`` (the inputs hold a sample), ``first``
    (frame 0 after a (re)start; only units with per-pixel state), the ``inputs``; with ``state``,
    ``state_valid`` and the state outputs (the words to write back to the frame store);
    ``valid_out`` (the outputs hold a sample), the ``outputs``; and ``overflow``, a struct of one
    bit per name in ``overflow`` (the stage's overflow counters, each qualified by
    ``valid_out``), as the pixelEMD stages have. ``inputs``, ``outputs`` and ``state`` map names
    to shapes, or to members already made (``In(shape).array(n, n)``).
    """
    def member(flow, value):
        return value if isinstance(value, wiring.Member) else flow(value)

    members = {"en": In(1), "valid": In(1)}
    if first:
        members["first"] = In(1)
    members.update({name: member(In, v) for name, v in inputs.items()})
    if state is not None:
        members["state_valid"] = Out(1)
        members.update({name: member(Out, v) for name, v in state.items()})
    members["valid_out"] = Out(1)
    members.update({name: member(Out, v) for name, v in outputs.items()})
    if overflow:
        members["overflow"] = Out(data.StructLayout({name: 1 for name in overflow}))
    return members
