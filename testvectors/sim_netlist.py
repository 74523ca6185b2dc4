"""``dut_sim.v``: the exported design optimised by Yosys for Verilator co-simulation only.

``dut.v`` (:func:`testvectors.export.design_verilog`) is the deliverable: hierarchical, every
Amaranth name kept, lint-clean. Verilator spends 88-90 % of a co-simulation in the design's
per-cycle code, which grows with the number of cells it is given; ``dut.v`` hands it the
unoptimised netlist of Amaranth's backend (a ``$mux`` in front of every register with an enable
or a reset, operands widened for the lint, constant and duplicate logic left in).
:func:`sim_verilog` runs ``dut.v`` itself through Yosys passes that keep its function
(:data:`PASSES`: ``proc; flatten; opt -full; wreduce; opt_clean; share; opt -full; opt_clean -purge``)
and writes the result with ``write_verilog -noattr``: one flat module of the same name and ports.
On the ESTMD at 480x270 that is about 2,050 cells (memory initialisers aside) instead of 3,500,
1,736 ``$mux`` cells becoming 372 and most flip-flops ``$dffe``/``$sdffe`` with their enable and
reset folded in.

The co-simulation checks the same thing on either netlist: ``tests/test_testvectors_sim_netlist.py``
proves ``dut_sim.v`` equivalent to ``dut.v`` with Yosys (``equiv_make``/``equiv_simple``/
``equiv_induct``) on random designs, and the bit-exact Verilator tests pass on both. The same proof
of a whole AXI top leaves internal nets narrowed by ``wreduce`` unproven (docs/hardware.md), so
``dut.v`` stays the default and this netlist is opt-in:
:func:`testvectors.verilator.run_verilator` calls :func:`write_sim_netlist` for
``netlist="sim"``. ``run_verilator.sh`` simulates ``dut_sim.v`` when the folder holds one made
from the folder's own ``dut.v`` (its first line names ``dut.v``'s sha256, which the script
compares), else ``dut.v``; ``NETLIST=dut`` makes it simulate ``dut.v`` whatever is there.
:func:`write_sim_netlist` makes the file (a build product, like ``obj_dir``: not part of the
export, not in the manifest).
"""

import hashlib
import os
import re
import tempfile

from emdfx_base.atomic import atomic_write

from .export import _yosys

__all__ = ["PASSES", "SIM_FILE", "header", "sim_verilog", "write_sim_netlist", "is_current"]

#: Function-preserving Yosys passes (no technology mapping, memories stay memories).
PASSES = "proc; flatten; opt -full; wreduce; opt_clean; share; opt -full; opt_clean -purge"

#: The file name in a vector folder.
SIM_FILE = "dut_sim.v"

_HEADER = re.compile(r"^// emdfx simulation netlist of dut\.v sha256 ([0-9a-f]{64})\n")


def header(dut_text):
    """First line of the simulation netlist of ``dut_text`` (its sha256, which run_verilator.sh checks)."""
    digest = hashlib.sha256(dut_text.encode() if isinstance(dut_text, str) else dut_text).hexdigest()
    return f"// emdfx simulation netlist of dut.v sha256 {digest}\n"


def _top(dut_text):
    m = re.search(r"^module\s+(\\\S+|[A-Za-z_][A-Za-z0-9_$]*)", dut_text, re.M)
    if m is None:
        raise ValueError("dut.v: no module")
    return m.group(1)


def sim_verilog(dut_text, top=None):
    """Text of the simulation netlist of the Verilog ``dut_text`` (top module ``top``, default the first).

    The module keeps its name and ports; the first line is :func:`header`.
    """
    top = top or _top(dut_text)
    with tempfile.TemporaryDirectory(prefix="emdfx_sim_") as wd:
        with open(os.path.join(wd, "dut.v"), "w") as f:
            f.write(dut_text)
        _yosys(wd, f"read_verilog dut.v; hierarchy -top {top}; {PASSES}; write_verilog -noattr sim.v")
        with open(os.path.join(wd, "sim.v")) as f:
            text = f.read()
    return header(dut_text) + text


def is_current(folder):
    """True when ``folder`` holds a simulation netlist made from its present ``dut.v``."""
    folder = os.fspath(folder)
    try:
        with open(os.path.join(folder, SIM_FILE)) as f:
            first = f.readline()
        with open(os.path.join(folder, "dut.v"), "rb") as f:
            dut = f.read()
    except OSError:
        return False
    return first == header(dut)


def write_sim_netlist(folder):
    """Write ``folder/dut_sim.v`` from ``folder/dut.v`` unless it is current; True when written."""
    folder = os.fspath(folder)
    if is_current(folder):
        return False
    with open(os.path.join(folder, "dut.v"), "rb") as f:
        text = f.read().decode()
    with atomic_write(os.path.join(folder, SIM_FILE), "w") as f:
        f.write(sim_verilog(text))
    return True
