"""AXISTop: the Verilog ports carry exactly the AXI4-Stream names."""

import re

from amaranth.back import verilog

import fixedpoint
from hdl import ESTMD, PixelEMD
from hdl.axis_top import AXISTop, axis_width

PORTS = ["aclk", "aresetn", "s_axis_tdata", "s_axis_tuser", "s_axis_tlast", "s_axis_tvalid", "s_axis_tready",
         "m_axis_tdata", "m_axis_tuser", "m_axis_tlast", "m_axis_tvalid", "m_axis_tready", "status", "overflow"]


def ports(text, name):
    header = text[text.index(f"module {name}("):].split(";", 1)[0]
    return sorted(p.strip() for p in header.split("(", 1)[1].rstrip(")").split(","))


def test_axis_width():
    assert [axis_width(n) for n in (1, 8, 9, 79, 80)] == [8, 8, 16, 80, 80]


def test_pixel_emd_ports_and_widths():
    top = AXISTop(PixelEMD(fixedpoint.PixelEMDConfig.default(), 8, 6))
    text = verilog.convert(top, name="t")
    assert ports(text, "t") == sorted(PORTS)
    assert re.search(r"output \[79:0\] m_axis_tdata;", text)   # 79 result bits -> 80
    assert re.search(r"input \[7:0\] s_axis_tdata;", text)
    assert re.search(r"output \[4:0\] status;", text) and re.search(r"output \[7:0\] overflow;", text)


def test_estmd_ports():
    top = AXISTop(ESTMD(fixedpoint.ESTMDConfig.default(), 8, 6))
    assert ports(verilog.convert(top, name="e"), "e") == sorted(PORTS)
