"""Pin-constraint files for the :class:`~fpga.fmax_harness.FmaxHarness` ports (Nexus PDC, Gowin CST).

nextpnr-nexus (``--pdc``) and nextpnr-himbaechel-gowin (``--vopt cst=``) refuse a top level with an
unconstrained port. The harness has four ports (:data:`fpga.fmax_harness.PINS`); each device
here has four general-purpose I/O balls of its package for them (:data:`PACKAGE_PINS`), checked
with the tools themselves: nextpnr-nexus names a ball that is not a general-purpose I/O
("constrained to pin B2 (DPHY0_DP0) which is not a general purpose IO pin") or does not exist
("invalid pin"), and these four place and route. The clock is on a primary clock input: from
L13 (``PCLKT1_2``) nextpnr-nexus found no route to a global clock buffer ("Failed to route arc
0.0 of net ... to ... JCLKI_DCC_DCC1"); from E12 (``MCLK/PCLKT0_0``) it routes.

* Nexus ``LIFCL-40-9BG400C`` (CABGA400): E12 (clock), L13, F16, G19.
* Gowin ``GW2A-LV18PG256C8/I7`` (the Tang Primer 20K's part): H11 (the board's 27 MHz clock
  input), C13, A13, N16.
"""

from emdfx_base.errors import ParameterError

from .fmax_harness import PINS

__all__ = ["PACKAGE_PINS", "constraints_text", "CONSTRAINT_FILES"]

#: Family -> {harness port: package ball}.
PACKAGE_PINS = {
    "nexus": dict(zip(PINS, ("E12", "L13", "F16", "G19"))),
    "gowin": dict(zip(PINS, ("H11", "C13", "A13", "N16"))),
}

#: Family -> the constraint file's name in the work folder.
CONSTRAINT_FILES = {"nexus": "top.pdc", "gowin": "top.cst"}


def constraints_text(family, pins=None):
    """Text of the constraint file of ``family`` assigning every harness port to its ball.

    Parameters
    ----------
    family : {"nexus", "gowin"}
    pins : dict, optional
        Port -> ball (default :data:`PACKAGE_PINS` of the family); must name every port of
        :data:`~fpga.fmax_harness.PINS` once, each on its own ball.
    """
    if family not in PACKAGE_PINS:
        raise ParameterError(f"pin constraints: no package pins known for the {family} family "
                             f"(only {', '.join(PACKAGE_PINS)})")
    pins = dict(PACKAGE_PINS[family] if pins is None else pins)
    if sorted(pins) != sorted(PINS):
        raise ParameterError(f"pin constraints: ports must be {', '.join(PINS)}, got {', '.join(sorted(pins))}")
    if len(set(pins.values())) != len(pins):
        raise ParameterError("pin constraints: two ports on the same ball")
    if family == "nexus":
        lines = ["# emdfx FmaxHarness pins (fpga/constraints.py)"]
        lines += [f"ldc_set_location -site {{{ball}}} [get_ports {port}]" for port, ball in pins.items()]
    else:
        lines = ["// emdfx FmaxHarness pins (fpga/constraints.py)"]
        lines += [f'IO_LOC "{port}" {ball};' for port, ball in pins.items()]
    return "\n".join(lines) + "\n"
