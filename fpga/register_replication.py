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
group is the registers of one stage, which the placer keeps together). Every copy holds the same
value in every cycle: the circuit is the same clock for clock. Top-level output ports stay on the
original. The exported Verilog is untouched.

The beat enable is built for this as a two-level tree in the RTL (:mod:`hdl.framing`, since
session 10): the frame controller decides the beat one clock early in a register of its own,
``step_e``, next to the logic that computes it, and ``step`` is ``step_e`` registered once more,
a plain flip-flop with no logic in front of it. This pass makes the second level: the copies of
``step``, each a register whose D is ``step_e``, so the route from ``step_e`` to a copy and the
route from a copy to its loads are a clock each. (Before, ``step`` was computed by its own
next-state logic, and that logic's output had to route to every copy, and a copy could land far
from it: the critical path at every seed of sessions 8 and 9; the pass then also copied the
flip-flops that logic read, and kept ``step``'s loads in the next-state logic of its instance on
the original. Those rules are gone with the tree.) One rule stays for a flip-flop whose next
value depends on itself: its loads inside its own next-state logic (the combinational cells
between flip-flops that compute its ``DI`` or ``CE``) come first, on the original alone, which
then sits next to that logic (measured on the ESTMD 16x12 on an ECP5-25k, seed 2, before the
tree: 6.90 ns, 5.67 of it routing, ``step`` -> three LUTs -> a copy of ``step``).

The frame controller's tree outputs are marked for it (since session 11): ``step``, ``rewind`` and
``padded``. ``step``'s copies by groups of loads in name order spanned instances placed apart (the
combined design on an ECP5-85k: a copy by the photoreceptor's 240 loads, 8.84 ns of route from
its 16 others in the retina blur, the critical path); ``rewind`` and ``padded`` have fewer loads than
``max_fanout`` (the ESTMD 16x12 on an ECP5-25k: ``rewind`` 185 set/reset pins in 17 instances,
15 raster counters and two line buffers whose read address Yosys merged with a counter's
``x``; ``padded`` 4 LUTs, 3 of the sticky overflow bits and the output register's zero select)
but in instances the placer puts far apart: a flip-flop whose net carries the Verilog
attribute :data:`hdl.framing.FANOUT_TREE` gets one copy per *instance* that loads it, whatever
its fan-out (and at most ``max_fanout`` loads per copy). A load's instance is the first name
component below the design that holds the flip-flop's own instance (``at_139`` for
``framing.rewind``'s load ``at_139.pos``; ``estmd.at_139`` in the combined design); a LUT's is the
instance of the sequential cells it feeds (the most of them), since a LUT is named after one of
its nets, not after where it is. The instance with the most loads keeps the original.

:func:`split_shared_registers` undoes one kind of ``opt_merge``: two instances of one unit fed
the same inputs (the ESTMD's ON and OFF lateral inhibitions, on one raster position) compute the
same border flags, and Yosys keeps one flip-flop for both. Its net then carries the names of
both (``lateral_inhibition_on.column.ok3_0`` and ``lateral_inhibition_off.column.ok3_0``), and
nextpnr places it between the two instances, far from both (measured on the ESTMD 16x12 on an
ECP5-25k, seed 3: the critical path). Such a flip-flop gets one copy per instance whose cells
load it (by the first component of the load's cell name), each instance's loads on its own copy.
"""

import collections

from hdl.framing import FANOUT_TREE

__all__ = ["replicate_registers", "split_shared_registers", "MAX_FANOUT", "FANOUT_TREE"]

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


def _marked_bits(module):
    """Net bits whose net carries the :data:`FANOUT_TREE` attribute."""
    return {b for net in module.get("netnames", {}).values() if FANOUT_TREE in net.get("attributes", {})
            for b in net["bits"] if isinstance(b, int)}


def _instance(name, root):
    """The instance of cell ``name`` one level below the design ``root`` (a name prefix ending in
    a dot, or empty): its first name component after ``root``; "" for a cell of ``root`` itself."""
    rest = name[len(root):] if name.startswith(root) else name
    return rest.split(".", 1)[0] if "." in rest else ""


def _sequential_sinks(name, cells, loads):
    """Names of the non-combinational cells that combinational cell ``name`` feeds (at most
    :data:`MAX_CONE` cells visited)."""
    todo, seen, sinks = [name], set(), collections.Counter()
    while todo and len(seen) < MAX_CONE:
        n = todo.pop()
        if n in seen:
            continue
        seen.add(n)
        cell = cells[n]
        if cell["type"] not in COMBINATIONAL:
            sinks[n] += 1
            continue
        dirs = cell.get("port_directions", {})
        todo += [u[0] for pin, bits in cell["connections"].items() if dirs.get(pin) == "output"
                 for b in bits if isinstance(b, int) for u in loads.get(b, [])]
    return sinks


def _instance_groups(name, users, cells, loads, max_fanout):
    """The loads of flip-flop ``name`` by instance (:func:`_instance`), the largest first, each cut
    into groups of at most ``max_fanout``."""
    parts = name.split(".")
    root = ".".join(parts[:-2]) + "." if len(parts) > 2 else ""
    by = collections.defaultdict(list)
    for u in users:
        if cells[u[0]]["type"] in COMBINATIONAL:
            sinks = _sequential_sinks(u[0], cells, loads)
            where = collections.Counter()
            for sink, n in sinks.items():
                where[_instance(sink, root)] += n
            key = min(where, key=lambda k: (-where[k], k)) if where else _instance(u[0], root)
        else:
            key = _instance(u[0], root)
        by[key].append(u)
    ordered = sorted(by.items(), key=lambda kv: (-len(kv[1]), kv[0]))
    return [sorted(g)[k:k + max_fanout] for _, g in ordered for k in range(0, len(g), max_fanout)]


def replicate_registers(netlist, top="top", *, max_fanout=MAX_FANOUT):
    """Replicate the flip-flops of ``netlist`` (a Yosys JSON dict) with more than ``max_fanout``
    loads, in place (module docstring).

    A flip-flop marked :data:`FANOUT_TREE` is copied per loading instance instead, whatever its
    fan-out.

    Returns
    -------
    dict
        ``registers`` (flip-flops replicated), ``copies`` (their copies), ``tree_registers`` and
        ``tree_copies`` (of these, the marked ones).
    """
    if max_fanout < 1:
        raise ValueError(f"max_fanout must be >= 1, got {max_fanout}")
    module = netlist["modules"][top]
    cells = module["cells"]
    loads, driver, top_bit = _index(module)

    marked = _marked_bits(module)
    counts = {"registers": 0, "copies": 0, "tree_registers": 0, "tree_copies": 0}
    for name, cell, q in list(_flip_flops(cells)):
        users = loads.get(q, [])
        tree = q in marked
        if tree:
            groups = _instance_groups(name, users, cells, loads, max_fanout)
            if len(groups) < 2:
                continue
        else:
            if len(users) <= max_fanout:
                continue
            cone = _next_state_cone(cell, cells, driver) or set()
            own = [u for u in users if u[0] in cone]
            own = own if len(own) <= max_fanout else []
            rest = sorted(u for u in users if u[0] not in cone)
            groups = ([own] if own else []) + [rest[k:k + max_fanout] for k in range(0, len(rest), max_fanout)]
        counts["registers"] += 1
        counts["tree_registers"] += tree
        for k, group in enumerate(groups[1:], start=1):
            top_bit += 1
            _copy_register(module, name, group, top_bit, f"copy{k}")
            counts["copies"] += 1
            counts["tree_copies"] += tree
    return counts
