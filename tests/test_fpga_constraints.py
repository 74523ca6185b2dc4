"""Tests of fpga.constraints: the harness pins in the Nexus PDC and the Gowin CST syntax."""

import pytest

from emdfx_base.errors import ParameterError
from fpga.constraints import NEXUS_PCLK_BALLS, PACKAGE_PINS, constraints_text
from fpga.fmax_harness import PINS


def test_every_harness_port_on_its_own_ball():
    for family, pins in PACKAGE_PINS.items():
        assert tuple(pins) == PINS and len(set(pins.values())) == len(PINS), family


def test_nexus_pdc_text():
    text = constraints_text("nexus")
    lines = [line for line in text.splitlines() if not line.startswith("#")]
    assert lines == ["ldc_set_location -site {K3} [get_ports clk]", "ldc_set_location -site {L13} [get_ports sin]",
                     "ldc_set_location -site {F16} [get_ports load]", "ldc_set_location -site {G19} [get_ports sout]"]


def test_nexus_clock_on_a_left_bank_primary_clock_ball():
    # E12 (top bank, PCLKT0_0) did not route the ESTMD's clock to its global buffer; K3 does.
    clock = PACKAGE_PINS["nexus"]["clk"]
    assert clock == "K3" and NEXUS_PCLK_BALLS[clock] == ("PCLKT7_0", "DCC_L2")
    assert NEXUS_PCLK_BALLS["E12"][1].startswith("DCC_T")      # the old pin: the top bank's buffers
    data = [ball for port, ball in PACKAGE_PINS["nexus"].items() if port != "clk"]
    assert clock not in data and "E12" not in data


def test_gowin_cst_text():
    text = constraints_text("gowin", {"clk": "H11", "sin": "C13", "load": "A13", "sout": "N16"})
    lines = [line for line in text.splitlines() if not line.startswith("//")]
    assert lines == ['IO_LOC "clk" H11;', 'IO_LOC "sin" C13;', 'IO_LOC "load" A13;', 'IO_LOC "sout" N16;']


def test_bad_pin_maps_are_refused():
    with pytest.raises(ParameterError, match="ecp5"):
        constraints_text("ecp5")
    with pytest.raises(ParameterError, match="ports must be"):
        constraints_text("gowin", {"clk": "H11"})
    with pytest.raises(ParameterError, match="same ball"):
        constraints_text("nexus", {"clk": "L13", "sin": "L13", "load": "F16", "sout": "G19"})
