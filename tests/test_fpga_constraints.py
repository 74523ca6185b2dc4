"""Tests of fpga.constraints: the harness pins in the Nexus PDC and the Gowin CST syntax."""

import pytest

from emdfx_base.errors import ParameterError
from fpga.constraints import PACKAGE_PINS, constraints_text
from fpga.fmax_harness import PINS


def test_every_harness_port_on_its_own_ball():
    for family, pins in PACKAGE_PINS.items():
        assert tuple(pins) == PINS and len(set(pins.values())) == len(PINS), family


def test_nexus_pdc_text():
    text = constraints_text("nexus")
    lines = [line for line in text.splitlines() if not line.startswith("#")]
    assert lines == ["ldc_set_location -site {E12} [get_ports clk]", "ldc_set_location -site {L13} [get_ports sin]",
                     "ldc_set_location -site {F16} [get_ports load]", "ldc_set_location -site {G19} [get_ports sout]"]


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
