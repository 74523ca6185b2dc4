"""Copies of high-fanout flip-flops, each driving a share of the loads (a Yosys JSON netlist pass).

The streaming designs move every register on one beat enable (:mod:`hdl.framing`): ``step`` is
a flip-flop whose output reaches the clock enable of every other register, over 9000 loads in
the ESTMD. nextpnr places such a flip-flop at the middle of its loads, far from the logic that
computes its next value, and routes both the long way (measured on the ESTMD 16x12 on an
ECP5-25k: 7.9 ns, 6.3 of it routing, into ``framing.step``). The vendor tools duplicate such
registers; nextpnr does not, and Yosys would merge copies written in the design
(``opt_merge``: same inputs, same cell).

:func:`replicate_registers` does it on the netlist between Yosys and nextpnr: a ``TRELLIS_FF``
with more than ``max_fanout`` loads gets copies (same D, clock, enable, reset and parameters),
and its loads are dealt out among the original and the copies in groups of at most
``max_fanout``, by the load's cell name (Yosys names cells after the design's hierarchy, so a
group is the registers of one stage, which the placer keeps together). The loads inside the
flip-flop's own next-state logic (the combinational cells between flip-flops that compute its
``DI`` or ``CE``: ``step`` depends on ``step``) come first, on the original alone: that copy
then sits next to the logic, which otherwise reached it from a copy placed among a stage's
registers and back (measured on the ESTMD 16x12 on an ECP5-25k, seed 2: 6.90 ns, 5.67 of it
routing, ``step`` -> three LUTs -> a copy of ``step``); so do its loads in the next-state logic
of the other flip-flops of its own instance (``rewind`` and ``padded`` are computed one clock
ahead from ``step`` in the frame controller: the original ``step`` sits next to that logic too).
Then every other flip-flop that the
next-state logic reads, and that has loads outside it, gets a copy that drives that logic alone
(``sources=True``, off by default: on the final ESTMD 16x12 code, seed 1, 146.6 MHz with it
against 153.2 without, the copies themselves placed away from the logic): the copy sits by the logic, and the original goes where its other loads
pull it (measured on the ESTMD 16x12 on an ECP5-25k, seed 2: 7.99 ns, 6.76 of it routing, from
the output register's slice, placed by the pins with its payload, through ``step``'s next-state
LUTs into ``step``); the long route then ends at the copy's ``DI``, a clock of its own. Every
copy holds the same value in every cycle: the circuit is the same clock for clock. Top-level
output ports stay on the original. The exported Verilog is untouched.

:func:`split_shared_registers` undoes one kind of ``opt_merge``: two instances of one unit fed
the same inputs (the ESTMD's ON and OFF lateral inhibitions, on one raster position) compute the
same border flags, and Yosys keeps one flip-flop for both. Its net then carries the names of
both (``lateral_inhibition_on.column.ok3_0`` and ``lateral_inhibition_off.column.ok3_0``), and
nextpnr places it between the two instances, far from both (measured on the ESTMD 16x12 on an
ECP5-25k, seed 3: the critical path). Such a flip-flop gets one copy per instance whose cells
load it (by the first component of the load's cell name), each instance's loads on its own copy.
"""

import collections

__all__ = ["replicate_registers", "split_shared_registers", "MAX_FANOUT"]

#: Loads per copy.
MAX_FANOUT = 256

#: Cell types a next-state cone is followed through (the rest, flip-flops, block RAMs,
#: multipliers and I/O, end it).
COMBINATIONAL = frozenset({"LUT4", "PFUMX", "L6MUX21", "CCU2C"})

#: Most cells of a next-state cone collected (a register whose next value is a wide function
#: keeps the plain grouping).
MAX_CONE = 64


def _next_state_cone(cell, cells, driver):
    """Names of the combinational cells that compute ``cell``'s ``DI`` and ``CE``, or None if
    more than :data:`MAX_CONE`."""
    todo = [b for pin in ("DI", "CE") for b in cell["connections"].get(pin, []) if isinstance(b, int)]
    cone, seen = set(), set()
    while todo:
        b = todo.pop()
        if b in seen or b not in driver:
            continue
        seen.add(b)
        name, _ = driver[b]
        src = cells[name]
        if src["type"] not in COMBINATIONAL or name in cone:
            continue
        cone.add(name)
        if len(cone) > MAX_CONE:
            return None
        dirs = src.get("port_directions", {})
        todo += [b for pin, bits in src["connections"].items() if dirs.get(pin) == "input"
                 for b in bits if isinstance(b, int)]
    return cone


def _index(module):
    """``(loads, driver, top_bit)`` of a module: the loads ``(cell, pin, index)`` and the driver
    ``(cell, pin)`` of every net bit, and the highest bit number in use."""
    loads = collections.defaultdict(list)
    driver = {}
    top_bit = 1
    for name, cell in module["cells"].items():
        dirs = cell.get("port_directions", {})
        for pin, bits in cell["connections"].items():
            for i, b in enumerate(bits):
                if not isinstance(b, int):
                    continue
                top_bit = max(top_bit, b)
                if dirs.get(pin) == "output":
                    driver[b] = (name, pin)
                else:
                    loads[b].append((name, pin, i))
    for port in module["ports"].values():
        top_bit = max([top_bit] + [b for b in port["bits"] if isinstance(b, int)])
    for net in module.get("netnames", {}).values():
        top_bit = max([top_bit] + [b for b in net["bits"] if isinstance(b, int)])
    return loads, driver, top_bit


def _copy_register(module, name, group, bit, suffix):
    """Add a copy of flip-flop ``name`` whose output is net ``bit`` and move the ``group`` of
    loads ``(cell, pin, index)`` to it."""
    cells = module["cells"]
    cell = cells[name]
    copy = {**cell, "parameters": dict(cell["parameters"]), "attributes": dict(cell.get("attributes", {})),
            "port_directions": dict(cell["port_directions"]),
            "connections": {pin: list(bits) for pin, bits in cell["connections"].items()}}
    copy["connections"]["Q"] = [bit]
    cells[f"{name}${suffix}"] = copy
    module.setdefault("netnames", {})[f"{name}${suffix}$q"] = {"hide_name": 1, "bits": [bit], "attributes": {}}
    for load, pin, i in group:
        cells[load]["connections"][pin][i] = bit


def _flip_flops(cells):
    """``(name, cell, q)`` of every flip-flop with a connected output, in name order, as the
    netlist was when the pass started (the copies it adds are not visited)."""
    for name in sorted(cells):
        cell = cells[name]
        q = cell["connections"].get("Q", [None])[0] if cell["type"] == "TRELLIS_FF" else None
        if isinstance(q, int):
            yield name, cell, q


def _twin_instances(names):
    """Instances (first name components) whose nets of one name share this net: the merged twins."""
    by_path = collections.defaultdict(set)
    for full in names:
        if "." in full:
            head, rest = full.split(".", 1)
            by_path[rest].add(head)
    return set().union(*[heads for heads in by_path.values() if len(heads) > 1])


def split_shared_registers(netlist, top="top"):
    """Give each instance that loads a merged flip-flop of ``netlist`` (a Yosys JSON dict) its
    own copy, in place (module docstring).

    Returns
    -------
    dict
        ``registers`` (flip-flops split), ``copies`` (flip-flops added).
    """
    module = netlist["modules"][top]
    cells = module["cells"]
    loads, driver, top_bit = _index(module)
    names = collections.defaultdict(list)
    for net_name, net in module.get("netnames", {}).items():
        for b in net["bits"]:
            if isinstance(b, int):
                names[b].append(net_name)
    counts = {"registers": 0, "copies": 0}
    for name, cell, q in _flip_flops(cells):
        twins = _twin_instances(names.get(q, []))
        if len(twins) < 2:
            continue
        cone = _next_state_cone(cell, cells, driver) or set()
        home = name.split(".", 1)[0]
        groups = collections.defaultdict(list)
        for load in loads.get(q, []):
            head = load[0].split(".", 1)[0]
            if head in twins and head != home and load[0] not in cone:
                groups[head].append(load)
        if not groups:
            continue
        counts["registers"] += 1
        for head in sorted(groups):
            top_bit += 1
            _copy_register(module, name, groups[head], top_bit, f"split_{head}")
            counts["copies"] += 1
    return counts


def replicate_registers(netlist, top="top", *, max_fanout=MAX_FANOUT, sources=False):
    """Replicate the flip-flops of ``netlist`` (a Yosys JSON dict) with more than ``max_fanout``
    loads, in place; with ``sources``, also copy the flip-flops their next-state logic reads
    for that logic alone (module docstring).

    Returns
    -------
    dict
        ``registers`` (flip-flops replicated), ``copies`` (their copies), ``source_copies``
        (copies of flip-flops read by their next-state logic).
    """
    if max_fanout < 1:
        raise ValueError(f"max_fanout must be >= 1, got {max_fanout}")
    module = netlist["modules"][top]
    cells = module["cells"]
    loads, driver, top_bit = _index(module)

    counts = {"registers": 0, "copies": 0, "source_copies": 0}
    cones = []
    flops = list(_flip_flops(cells))
    for name, cell, q in flops:
        users = loads.get(q, [])
        if len(users) <= max_fanout:
            continue
        # The next-state logic of the flip-flops of its own instance too: the frame controller
        # computes `rewind` one clock ahead from `step`, and a copy of `step` placed among a
        # stage's registers was the combined design's critical path (85k 480x270, seed 2:
        # 9.28 ns, 7.65 of it routing, copy of `step` -> `last`'s next value -> `rewind`).
        home = name.rsplit(".", 1)[0] + "." if "." in name else ""
        cone = set()
        for other, other_cell, _ in flops:
            if other == name or (other.startswith(home) and "." not in other[len(home):]):
                cone |= _next_state_cone(other_cell, cells, driver) or set()
        own = [u for u in users if u[0] in cone]
        if len(own) > max_fanout:
            own = [u for u in users if u[0] in (_next_state_cone(cell, cells, driver) or set())]
        own = own if len(own) <= max_fanout else []
        rest = sorted(u for u in users if u[0] not in cone)
        groups = ([own] if own else []) + [rest[k:k + max_fanout] for k in range(0, len(rest), max_fanout)]
        counts["registers"] += 1
        for k, group in enumerate(groups[1:], start=1):
            top_bit += 1
            _copy_register(module, name, group, top_bit, f"copy{k}")
            counts["copies"] += 1
        if sources:
            # the copies serve the flip-flop's own next-state logic only
            own_cone = _next_state_cone(cell, cells, driver)
            if own_cone:
                cones.append((name, own_cone))
    # The flip-flops the cones read get a copy for the cone alone (after all the replication:
    # a source that is itself replicated keeps its loads as dealt out above).
    for name, cone in cones:
        for src, group in _cone_sources(cells, driver, loads, name, cone, max_fanout):
            top_bit += 1
            _copy_register(module, src, group, top_bit, f"cone_{name}")
            counts["source_copies"] += 1
    return counts


def _cone_sources(cells, driver, loads, name, cone, max_fanout):
    """``[(flip-flop, loads)]``: every flip-flop other than ``name`` whose output enters ``cone``
    and also has loads outside it, with its loads inside ``cone`` (those still connected as
    indexed); flip-flops of more than ``max_fanout`` loads are left to the replication."""
    found = {}
    for cell in sorted(cone):
        dirs = cells[cell].get("port_directions", {})
        for pin, bits in cells[cell]["connections"].items():
            if dirs.get(pin) != "input":
                continue
            for b in bits:
                src = driver.get(b) if isinstance(b, int) else None
                if src is None or src[1] != "Q" or src[0] == name or cells[src[0]]["type"] != "TRELLIS_FF":
                    continue
                found.setdefault(src[0], b)
    out = []
    for src, b in sorted(found.items()):
        users = loads.get(b, [])
        if len(users) > max_fanout:
            continue
        inside = [u for u in users if u[0] in cone and cells[u[0]]["connections"][u[1]][u[2]] == b]
        if inside and len(inside) < len(users):
            out.append((src, inside))
    return out
