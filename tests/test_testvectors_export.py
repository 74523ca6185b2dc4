"""Word packing and memory-file writers: hand-computed words, round trips, file formats."""

import numpy as np
import pytest
from amaranth.lib import data

from testvectors import export



def layout():
    from amaranth.hdl import signed, unsigned
    return data.StructLayout({"m": 1, "a": signed(5), "b": unsigned(40)})


def test_packing_of_a_struct_follows_the_layout_offsets():
    p = export.packing_of(layout(), 48)
    assert [(f.name, f.lsb, f.width, f.signed) for f in p.fields] == [
        ("m", 0, 1, False), ("a", 1, 5, True), ("b", 6, 40, False)]
    assert (p.tuser_bit, p.tlast_bit, p.word_bits, p.hex_digits, p.limbs) == (48, 49, 50, 13, 2)


def test_pack_hand_computed_word():
    p = export.packing_of(layout(), 48)
    limbs = export.pack(p, {"m": [1], "a": [-3], "b": [(1 << 39) + 5]}, sof=[1], eol=[0])
    # -3 in 5 bits = 0b11101; word = b << 6 | a << 1 | m, sof at bit 48.
    want = ((1 << 39) + 5) << 6 | 0b11101 << 1 | 1 | 1 << 48
    assert export.words_to_ints(limbs) == [want]


def test_pack_unpack_round_trip_random():
    rng = np.random.default_rng(5)
    p = export.packing_of(layout(), 48)
    n = 300
    vals = {"m": rng.integers(0, 2, n), "a": rng.integers(-16, 16, n), "b": rng.integers(0, 1 << 40, n)}
    sof, eol = rng.integers(0, 2, n), rng.integers(0, 2, n)
    words = export.words_to_ints(export.pack(p, vals, sof, eol))
    # Independent reference: Python integer arithmetic.
    ref = [int(vals["m"][k]) | (int(vals["a"][k]) & 31) << 1 | int(vals["b"][k]) << 6
           | int(sof[k]) << 48 | int(eol[k]) << 49 for k in range(n)]
    assert words == ref
    back, s2, e2 = export.unpack(p, words)
    for name in vals:
        np.testing.assert_array_equal(back[name], vals[name])
    np.testing.assert_array_equal(s2, sof)
    np.testing.assert_array_equal(e2, eol)


def test_out_of_range_values_are_refused():
    p = export.packing_of(layout(), 48)
    with pytest.raises(ValueError, match="field a"):
        export.pack(p, {"m": [0], "a": [16], "b": [0]}, [0], [0])


def test_hex_coe_mif_text(tmp_path):
    p = export.packing_of(8, 8, name="pixel")
    limbs = export.pack(p, {"pixel": [0, 255, 18]}, sof=[1, 0, 0], eol=[0, 0, 1])
    hex_text = export.hex_text(p, limbs, "title")
    body = [line for line in hex_text.splitlines() if not line.startswith("//")]
    assert body == ["100", "0ff", "212"]
    assert "//   bit 9 tlast" in hex_text and "//   bit 8 tuser" in hex_text
    path = tmp_path / "x.hex"
    path.write_text(hex_text)
    assert export.read_hex(path) == [0x100, 0x0FF, 0x212]
    coe = export.coe_text(p, limbs, "title")
    assert coe.endswith("memory_initialization_radix=16;\nmemory_initialization_vector=\n100,\n0ff,\n212;\n")
    mif = export.mif_text(p, limbs, "title")
    assert "WIDTH=10;\nDEPTH=3;\n" in mif and "  2 : 212;\nEND;\n" in mif
    assert all(line.startswith("--") for line in mif.split("WIDTH")[0].splitlines())


def test_read_hex_names_a_bad_line(tmp_path):
    from emdfx_base.errors import InputError
    path = tmp_path / "bad.hex"
    path.write_text("// c\n12\nzz\n")
    with pytest.raises(InputError, match="line 3"):
        export.read_hex(path)
