"""Stream layout of the video interfaces: one pixel per transfer with its two framing bits.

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

from amaranth.lib import data, stream

__all__ = ["frame_layout", "frame_signature"]


def frame_layout(data_shape):
    """Payload layout ``{data: data_shape, sof: 1, eol: 1}`` of a video stream."""
    return data.StructLayout({"data": data_shape, "sof": 1, "eol": 1})


def frame_signature(data_shape):
    """:class:`amaranth.lib.stream.Signature` carrying :func:`frame_layout` payloads."""
    return stream.Signature(frame_layout(data_shape))
