"""A cycle-based simulator of the ECP5 cells in small ``synth_ecp5`` netlists (tests only).

Written from the Yosys simulation models in ``share/ecp5``; it covers the cells the register
packing touches (LUT4, PFUMX / L6MUX21, CCU2C, TRELLIS_FF, DP16KD, MULT18X18D) and is checked
against plain Python models of the designs in ``tests/test_fpga_register_packing.py``.

Net values live in one list indexed by Yosys bit number; Yosys numbers nets from 2, so
indices 0 and 1 hold the constants "0" and "1" ("x" and "z" read as 0). Each cycle: drive
the inputs, evaluate every cell in topological order of its combinational paths (sequential
outputs first come from state), read the outputs, then compute every next state from those
values and commit them all at once (one rising clock edge).
"""

__all__ = ["NetlistSim", "param"]


def param(cell, name, default):
    """A parameter as text (Yosys marks strings of only 0/1 with a trailing space)."""
    value = cell["parameters"].get(name, default)
    return value.strip() if isinstance(value, str) else value


def _number(cell, name, default):
    value = cell["parameters"].get(name)
    return default if value is None else int(value, 2)


class _Cell:
    """One cell: ``comb_in`` lists the nets its outputs depend on within a cycle."""

    comb_in = ()

    def __init__(self, cell, sim):
        self.conn = {pin: sim.index(bits[0]) for pin, bits in cell["connections"].items() if len(bits) == 1}
        self.outputs = [self.conn[p] for p, d in cell["port_directions"].items() if d == "output" and p in self.conn]

    def pin(self, name):
        """Net index of input pin ``name``; an unconnected input reads 0."""
        return self.conn.get(name, 0)

    def eval(self, v):
        pass

    def edge(self, v):
        """Next state from the current values ``v``, as a function that commits it."""
        return None


class _Lut4(_Cell):
    def __init__(self, cell, sim):
        super().__init__(cell, sim)
        self.init = _number(cell, "INIT", 0)
        self.comb_in = [self.pin(p) for p in "ABCD"]
        self.z = self.conn["Z"]

    def eval(self, v):
        a, b, c, d = (v[i] for i in self.comb_in)
        v[self.z] = self.init >> (d * 8 + c * 4 + b * 2 + a) & 1


class _Mux(_Cell):
    """PFUMX (``Z = C0 ? ALUT : BLUT``) and L6MUX21 (``Z = SD ? D1 : D0``)."""

    PINS = {"PFUMX": ("C0", "ALUT", "BLUT"), "L6MUX21": ("SD", "D1", "D0")}

    def __init__(self, cell, sim):
        super().__init__(cell, sim)
        self.comb_in = [self.pin(p) for p in self.PINS[cell["type"]]]
        self.z = self.conn["Z"]

    def eval(self, v):
        sel, one, zero = self.comb_in
        v[self.z] = v[one] if v[sel] else v[zero]


class _Ccu2c(_Cell):
    """Two LUT4 halves of a carry cell, as ``share/ecp5/ccu2c_sim.vh`` defines them."""

    def __init__(self, cell, sim):
        super().__init__(cell, sim)
        self.init = [_number(cell, "INIT0", 0), _number(cell, "INIT1", 0)]
        self.inject = [param(cell, "INJECT1_0", "YES") == "YES", param(cell, "INJECT1_1", "YES") == "YES"]
        self.halves = [[self.pin(f"{p}{h}") for p in "ABCD"] for h in (0, 1)]
        self.cin = self.pin("CIN")
        self.comb_in = [self.cin, *self.halves[0], *self.halves[1]]
        self.s = [self.conn.get("S0", sim.sink), self.conn.get("S1", sim.sink)]
        self.cout = self.conn.get("COUT", sim.sink)

    def eval(self, v):
        carry = v[self.cin]
        for h in (0, 1):
            a, b, c, d = (v[i] for i in self.halves[h])
            lut4 = self.init[h] >> (d * 8 + c * 4 + b * 2 + a) & 1
            lut2 = self.init[h] >> (b * 2 + a) & 1
            v[self.s[h]] = lut4 ^ (0 if self.inject[h] else carry)
            carry = ((1 - lut4) & (0 if self.inject[h] else lut2)) | (lut4 & carry)
        v[self.cout] = carry


class _Flop(_Cell):
    """TRELLIS_FF: rising edge, CE per CEMUX, set/reset value per REGSET, LSR sync or async."""

    def __init__(self, cell, sim):
        super().__init__(cell, sim)
        assert param(cell, "CLKMUX", "CLK") == "CLK" and self.pin("CLK") == sim.clock
        assert param(cell, "LSRMODE", "LSR") == "LSR"
        self.cemux = param(cell, "CEMUX", "1")
        self.lsr_inv = param(cell, "LSRMUX", "LSR") == "INV"
        self.srval = 1 if param(cell, "REGSET", "RESET") == "SET" else 0
        self.asynchronous = param(cell, "SRMODE", "LSR_OVER_CE") == "ASYNC"
        self.di, self.ce, self.lsr, self.q = self.pin("DI"), self.pin("CE"), self.pin("LSR"), self.conn["Q"]
        # An asynchronous set/reset reaches Q within the cycle.
        self.comb_in = [self.lsr] if self.asynchronous else []
        # The cell model's power-up value (`initial Q = srval`): that is how synth_ecp5 encodes
        # a register's initial value, so a FF with init 1 starts at 1.
        self.state = self.srval

    def _lsr(self, v):
        return v[self.lsr] ^ self.lsr_inv

    def eval(self, v):
        v[self.q] = self.srval if self.asynchronous and self._lsr(v) else self.state

    def edge(self, v):
        ce = {"1": 1, "0": 0, "INV": 1 - v[self.ce]}.get(self.cemux, v[self.ce])
        nxt = self.srval if self._lsr(v) else (v[self.di] if ce else self.state)

        def commit():
            self.state = nxt
        return commit


class _Bram(_Cell):
    """DP16KD, both ports in x18 mode, the subset synth_ecp5 uses for a 1R1W memory.

    In x18 mode ``AD13..AD4`` is the word address and ``AD1, AD0`` are the byte-write enables of
    bits 9..17 and 0..8 (Yosys ``brams_map_16kd.v``). A port writes ``DI`` when ``CE & WE`` and
    its read latch loads the word on ``CE`` (old contents under READBEFOREWRITE, the new word under
    WRITETHROUGH, unchanged under NORMAL while writing); reads see the memory before this edge's
    writes. ``REGMODE = NOREG`` outputs the latch; ``OUTREG`` adds a register that loads the latch
    on ``OCE``.
    """

    def __init__(self, cell, sim):
        super().__init__(cell, sim)
        self.ports = []
        for p in "AB":
            assert _number(cell, f"DATA_WIDTH_{p}", 18) == 18, "only the x18 mode is modelled"
            assert all(self.pin(f"CS{p}{i}") == 0 for i in range(3))
            assert param(cell, f"CSDECODE_{p}", "0b000") == "0b000"
            assert self.pin(f"RST{p}") == 0 and param(cell, f"CLK{p}MUX", f"CLK{p}") == f"CLK{p}"
            self.ports.append({
                "clk": self.pin(f"CLK{p}"), "ce": self.pin(f"CE{p}"), "oce": self.pin(f"OCE{p}"),
                "we": self.pin(f"WE{p}"), "addr": [self.pin(f"AD{p}{i}") for i in range(4, 14)],
                "be": [self.pin(f"AD{p}0"), self.pin(f"AD{p}1")],
                "di": [self.pin(f"DI{p}{i}") for i in range(18)],
                "do": [self.conn.get(f"DO{p}{i}", sim.sink) for i in range(18)],
                "outreg": param(cell, f"REGMODE_{p}", "NOREG") == "OUTREG",
                "mode": param(cell, f"WRITEMODE_{p}", "NORMAL"), "latch": [0] * 18, "reg": [0] * 18})
        assert all(port["clk"] == sim.clock for port in self.ports)
        assert all(set(param(cell, f"INITVAL_{i:02X}", "0")) <= {"0"} for i in range(64))
        self.words = {}

    def eval(self, v):
        for port in self.ports:
            for net, bit in zip(port["do"], port["reg"] if port["outreg"] else port["latch"]):
                v[net] = bit

    def edge(self, v):
        updates, writes = [], []
        for port in self.ports:
            key = tuple(v[i] for i in port["addr"])
            old = self.words.get(key, [0] * 18)
            latch, reg = port["latch"], port["reg"]
            if v[port["oce"]]:
                reg = list(latch)
            if v[port["ce"]]:
                writing = v[port["we"]]
                if writing:
                    be0, be1 = (v[i] for i in port["be"])
                    new = [v[d] if (be0 if i < 9 else be1) else old[i] for i, d in enumerate(port["di"])]
                    writes.append((key, new))
                latch = new if writing and port["mode"] == "WRITETHROUGH" else (
                    latch if writing and port["mode"] == "NORMAL" else list(old))
            updates.append((port, latch, reg))

        def commit():
            for port, latch, reg in updates:
                port["latch"], port["reg"] = latch, reg
            for key, new in writes:
                self.words[key] = new
        return commit


class _Multiplier(_Cell):
    """MULT18X18D as ``P = A * B`` (36 bits), with the input and output registers it is set to.

    ``SIGNEDA``/``SIGNEDB`` must be tied to constants. A register named ``CLKn`` loads on the
    ``CEn`` its ``REG_*_CE`` names; ``RSTn`` must be 0. Registers start at 0.
    """

    def __init__(self, cell, sim):
        super().__init__(cell, sim)
        assert param(cell, "REG_PIPELINE_CLK", "NONE") == "NONE" and param(cell, "REG_INPUTC_CLK", "NONE") == "NONE"
        assert all(self.pin(p) in (0, 1) for p in ("SIGNEDA", "SIGNEDB", "SOURCEA", "SOURCEB"))
        assert self.pin("SOURCEA") == 0 and self.pin("SOURCEB") == 0
        self.signed = {"A": self.pin("SIGNEDA") == 1, "B": self.pin("SIGNEDB") == 1}
        self.operand = {op: [self.pin(f"{op}{i}") for i in range(18)] for op in "AB"}
        self.p = [self.conn.get(f"P{i}", sim.sink) for i in range(36)]
        self.regs = {}                    # register name -> CE net, for the registers in use
        for reg in ("INPUTA", "INPUTB", "OUTPUT"):
            clk = param(cell, f"REG_{reg}_CLK", "NONE")
            if clk != "NONE":
                assert self.pin(clk) == sim.clock, f"{reg} register not on the clock"
                assert self.pin(param(cell, f"REG_{reg}_RST", "RST0")) == 0
                self.regs[reg] = self.conn[param(cell, f"REG_{reg}_CE", "CE0")]
        self.state = dict.fromkeys(self.regs, 0)
        if "OUTPUT" not in self.regs:
            self.comb_in = [n for op in "AB" if f"INPUT{op}" not in self.regs for n in self.operand[op]]

    def _pins(self, v, op):
        value = sum(v[n] << i for i, n in enumerate(self.operand[op]))
        return value - (1 << 18) if self.signed[op] and value >> 17 else value

    def _product(self, v):
        a, b = (self.state[f"INPUT{op}"] if f"INPUT{op}" in self.regs else self._pins(v, op) for op in "AB")
        return (a * b) & ((1 << 36) - 1)

    def eval(self, v):
        p = self.state["OUTPUT"] if "OUTPUT" in self.regs else self._product(v)
        for i, net in enumerate(self.p):
            v[net] = p >> i & 1

    def edge(self, v):
        nxt = dict(self.state)
        for reg, ce in self.regs.items():
            if v[ce]:
                nxt[reg] = self._product(v) if reg == "OUTPUT" else self._pins(v, reg[-1])

        def commit():
            self.state = nxt
        return commit


_MODELS = {"LUT4": _Lut4, "PFUMX": _Mux, "L6MUX21": _Mux, "CCU2C": _Ccu2c, "TRELLIS_FF": _Flop,
           "DP16KD": _Bram, "MULT18X18D": _Multiplier}


class NetlistSim:
    """Clock-for-clock simulation of module ``top`` of a synth_ecp5 JSON netlist (one clock, ``clk``)."""

    def __init__(self, netlist, top="top"):
        module = netlist["modules"][top]
        self.ports = module["ports"]
        bits = [b for c in module["cells"].values() for bs in c["connections"].values() for b in bs]
        bits += [b for p in self.ports.values() for b in p["bits"]]
        size = max(b for b in bits if isinstance(b, int)) + 1
        self.sink = size                  # where unconnected outputs write
        self.values = [0] * (size + 1)
        self.values[1] = 1
        self.clock = self.index(self.ports["clk"]["bits"][0])
        # ``$scopeinfo``: the hierarchy's names of a flattened design, no logic.
        used = [c for c in module["cells"].values() if c["type"] != "$scopeinfo"]
        unknown = {c["type"] for c in used} - set(_MODELS)
        if unknown:
            raise NotImplementedError(f"no simulation model for {sorted(unknown)}")
        cells = [_MODELS[c["type"]](c, self) for c in used]
        self.cells = self._ordered(cells)

    @staticmethod
    def index(bit):
        return bit if isinstance(bit, int) else (1 if bit == "1" else 0)

    @staticmethod
    def _ordered(cells):
        """``cells`` in an order where every combinational input is computed before it is read."""
        driver = {net: i for i, cell in enumerate(cells) for net in cell.outputs}
        deps = [{driver[n] for n in cell.comb_in if n in driver} for cell in cells]
        users = [[] for _ in cells]
        for i, d in enumerate(deps):
            for j in d:
                users[j].append(i)
        waiting = [len(d) for d in deps]
        ready = [i for i, w in enumerate(waiting) if w == 0]
        order = []
        while ready:
            i = ready.pop()
            order.append(cells[i])
            for u in users[i]:
                waiting[u] -= 1
                if waiting[u] == 0:
                    ready.append(u)
        assert len(order) == len(cells), "combinational loop"
        return order

    def step(self, inputs):
        """Drive ``inputs`` (name -> int) for one cycle; return the outputs (unsigned ints) before the edge."""
        v = self.values
        for name, value in inputs.items():
            for i, b in enumerate(self.ports[name]["bits"]):
                v[b] = (value >> i) & 1
        for cell in self.cells:
            cell.eval(v)
        out = {name: sum(v[self.index(b)] << i for i, b in enumerate(p["bits"]))
               for name, p in self.ports.items() if p["direction"] == "output"}
        commits = [c for c in (cell.edge(v) for cell in self.cells) if c is not None]
        for commit in commits:
            commit()
        return out
