"""Pin-constraint files for the :class:`~fpga.fmax_harness.FmaxHarness` ports (Nexus PDC, Gowin CST).

nextpnr-nexus (``--pdc``) and nextpnr-himbaechel-gowin (``--vopt cst=``) refuse a top level with an
unconstrained port. The harness has four ports (:data:`fpga.fmax_harness.PINS`); each device
here has four general-purpose I/O balls of its package for them (:data:`PACKAGE_PINS`), checked
with the tools themselves: nextpnr-nexus names a ball that is not a general-purpose I/O
("constrained to pin B2 (DPHY0_DP0) which is not a general purpose IO pin") or does not exist
("invalid pin"), and these four place and route.

The clock is on a primary clock input (:data:`NEXUS_PCLK_BALLS`) of the left bank, K3
(``PCLKT7_0``, global buffer ``DCC_L2``). The top bank's E12 (``MCLK/PCLKT0_0``) routed the
pixelEMD but not the ESTMD: nextpnr-nexus routes the global clock network first (locking its wires;
probably some of them are the ones the ball's way in needs), then found no route from the ball to
the buffer's input it had picked ("Failed to route arc 0.0 of net ... from
X76/Y0/JPADDI_SEIO33_CORE_IOA to X49/Y0/JCLKI_DCC_DCC6"; the same with the buffer moved to
``DCC_T0``, with the bounded and the unbounded search). On the same placement with only the clock
ball and its buffer moved to K3 and ``DCC_L2`` that arc routes, and the whole design places and
routes from K3 (docs/hardware.md, "Other devices"). L13 (``PCLKT1_2``, the right bank) had failed
the same way for the pixelEMD ("... to ... JCLKI_DCC_DCC1").

* Nexus ``LIFCL-40-9BG400C`` (CABGA400): K3 (clock), L13, F16, G19.
* Gowin ``GW2A-LV18PG256C8/I7`` (the Tang Primer 20K's part): H11 (the board's 27 MHz clock
  input), C13, A13, N16.
"""

from emdfx_base.errors import ParameterError

from .fmax_harness import PINS

__all__ = ["PACKAGE_PINS", "NEXUS_PCLK_BALLS", "constraints_text", "CONSTRAINT_FILES"]

#: Family -> {harness port: package ball}.
PACKAGE_PINS = {
    "nexus": dict(zip(PINS, ("K3", "L13", "F16", "G19"))),
    "gowin": dict(zip(PINS, ("H11", "C13", "A13", "N16"))),
}

#: Primary clock inputs of the LIFCL-40 on the CABGA400 package (prjoxide's ``LIFCL-40/iodb.json``),
#: each checked to take an LVCMOS33 input in nextpnr-nexus, with the global buffer (DCC) it
#: picked for the clock: ball -> (function, buffer). Only these reach a buffer over dedicated routing.
NEXUS_PCLK_BALLS = {
    "E12": ("PCLKT0_0", "DCC_T6"), "E13": ("PCLKT0_1", "DCC_T0"),       # top, bank 0
    "L20": ("PCLKT1_0", "DCC_R10"), "L16": ("PCLKT1_1", "DCC_R0"),      # right, bank 1
    "M17": ("PCLKT2_0", "DCC_R2"),                                      # right, bank 2
    "L5": ("PCLKT6_0", "DCC_L10"), "K3": ("PCLKT7_0", "DCC_L2"),        # left, banks 6, 7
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
