"""hdl.stream: the payload layout and stream signature of every video interface."""

from amaranth.lib import data, stream

from hdl.stream import frame_layout, frame_signature


def test_frame_layout_fields_and_order():
    layout = frame_layout(8)
    assert list(name for name, _ in layout) == ["data", "sof", "eol"]
    assert layout.size == 10
    assert layout.const({"data": 200, "sof": 1, "eol": 0}).as_value().value == 200 | (1 << 8)


def test_frame_signature_carries_any_sample_shape():
    sample = data.StructLayout({"mask": 1, "d": 17})
    sig = frame_signature(sample)
    assert isinstance(sig, stream.Signature)
    assert sig == stream.Signature(frame_layout(sample))
    assert set(sig.members) == {"payload", "valid", "ready"}
    iface = sig.create()
    assert iface.p.data.d.shape().width == 17
