"""Widen the operands of RTLIL operator cells to the width their Verilog operator computes in.

Amaranth 0.5's RTLIL backend shortens every operand to its significant bits
(``amaranth/back/rtlil.py``, ``shorten_operand``): ``a >= Const(1, 4)`` becomes a ``$ge`` cell
with ``B = 1'1``, ``a == 0`` one with an empty ``B`` (which Yosys ``write_verilog`` prints as
``!a``). The Verilog that ``write_verilog`` makes from it computes the same values, but every
such operator has an operand narrower than the operator, and Verilator's default lint level
reports each one (WIDTHEXPAND, and WIDTHTRUNC for ``!vector``).

:func:`widen` rewrites the cells so that each operand already has the width its operator
computes in, by explicit zero or sign extension in the cell's connection (``{ 2'00 \\a }``,
``{ \\a [7] \\a [7] \\a }``) with ``A_WIDTH``/``B_WIDTH`` to match. By the RTLIL cell rules
this changes no value: a cell extends a narrower operand itself, by the operand's own
signedness, to the same width. Per cell type:

* ``$add $sub $mul $div $mod $divfloor $modfloor $and $or $xor $xnor``: both operands to
  ``max(A_WIDTH, B_WIDTH, Y_WIDTH)`` (only when ``A_SIGNED == B_SIGNED``, as Amaranth emits them);
* ``$eq $ne $eqx $nex $lt $le $gt $ge``: both operands to ``max(A_WIDTH, B_WIDTH)`` (same
  condition);
* ``$not $neg $pos``, and the shifted operand of ``$shl $sshl $shr $sshr $shift``: ``A`` to
  ``Y_WIDTH`` (the shift amount ``B`` is self-determined in Verilog and stays as it is);
* a result narrower than that width (a variable bit select, ``$shift`` of a wide word into a
  few bits) gets the full width, its extra top bits going into a new wire ``$widen$N`` that
  nothing reads (Verilog ``assign { $widen$1, y } = a >> n``: the low bits are the same);
* ``$logic_not`` of a vector, which Yosys ``opt_expr`` (run by ``proc``) makes of ``a == 0``
  and ``write_verilog`` prints as ``!a``, becomes that ``$eq`` with a zero of ``a``'s width;
* every other cell (``$mux``, memories, flip-flops, reductions, ``$shiftx``, whose
  out-of-range bits are undefined) and every process is left as it is.

Only the cell bodies change (and the ``$widen$N`` wires are added): no name, process or
connection outside them, so Yosys prints the same module with wider operands.
``tests/test_testvectors_rtlil_widen.py`` proves the result equivalent with Yosys
(``equiv_make``/``equiv_simple``/``equiv_induct``).
"""

import re

__all__ = ["SigSpec", "parse_sigspec", "widen"]

ARITHMETIC = frozenset(("$add", "$sub", "$mul", "$div", "$mod", "$divfloor", "$modfloor",
                        "$and", "$or", "$xor", "$xnor"))
COMPARE = frozenset(("$eq", "$ne", "$eqx", "$nex", "$lt", "$le", "$gt", "$ge"))
UNARY = frozenset(("$not", "$neg", "$pos"))
SHIFT = frozenset(("$shl", "$sshl", "$shr", "$sshr", "$shift"))

_CONST = re.compile(r"(\d+)'([01xzm-]*)")
_SLICE = re.compile(r"\[(\d+)(?::(\d+))?\]")


class SigSpec:
    """A parsed RTLIL signal: ``chunks`` from the most significant end, each
    ``("const", bits)`` (``bits`` most significant first) or ``("wire", name, hi, lo)``."""

    def __init__(self, chunks):
        self.chunks = tuple(chunks)

    @property
    def width(self):
        return sum(len(c[1]) if c[0] == "const" else c[2] - c[3] + 1 for c in self.chunks)

    def msb(self):
        """The most significant bit as RTLIL text (``1'0``, ``\\a [7]``)."""
        if not self.chunks:
            raise ValueError("an empty signal has no most significant bit")
        c = self.chunks[0]
        return f"1'{c[1][0]}" if c[0] == "const" else f"{c[1]} [{c[2]}]"


def parse_sigspec(text, widths):
    """Parse RTLIL signal ``text`` (a constant, a wire, a wire slice or a ``{ ... }``
    concatenation of them); ``widths`` maps the module's wire names to their widths."""
    tokens = text.split()
    chunks, pos = _parse(tokens, 0, widths, text)
    if pos != len(tokens):
        raise ValueError(f"cannot parse RTLIL signal {text!r}")
    return SigSpec(chunks)


def _parse(tokens, pos, widths, text):
    if pos >= len(tokens):
        raise ValueError(f"cannot parse RTLIL signal {text!r}")
    tok = tokens[pos]
    if tok == "{":
        chunks, pos = [], pos + 1
        while pos < len(tokens) and tokens[pos] != "}":
            part, pos = _parse(tokens, pos, widths, text)
            chunks += part
        if pos >= len(tokens):
            raise ValueError(f"unclosed '{{' in RTLIL signal {text!r}")
        return chunks, pos + 1
    m = _CONST.fullmatch(tok)
    if m:
        if len(m.group(2)) != int(m.group(1)):
            raise ValueError(f"constant {tok!r} has not {m.group(1)} bits")
        return ([("const", m.group(2))] if m.group(2) else []), pos + 1
    if re.fullmatch(r"-?\d+", tok):  # a plain integer: 32 bits, two's complement
        return [("const", format(int(tok) & 0xFFFFFFFF, "032b"))], pos + 1
    if tok[0] in "\\$":
        if tok not in widths:
            raise ValueError(f"RTLIL signal {text!r}: no wire {tok}")
        if pos + 1 < len(tokens) and _SLICE.fullmatch(tokens[pos + 1]):
            s = _SLICE.fullmatch(tokens[pos + 1])
            hi = int(s.group(1))
            lo = hi if s.group(2) is None else int(s.group(2))
            if not lo <= hi < widths[tok]:
                raise ValueError(f"RTLIL signal {text!r}: slice outside {tok} (width {widths[tok]})")
            return [("wire", tok, hi, lo)], pos + 2
        return ([("wire", tok, widths[tok] - 1, 0)] if widths[tok] else []), pos + 1
    raise ValueError(f"cannot parse RTLIL signal {text!r}")


def _extended(text, sig, signed, width):
    """RTLIL text of ``sig`` (written as ``text``) extended to ``width`` bits."""
    n = width - sig.width
    if n <= 0:
        return text
    if signed and sig.chunks:
        msb = sig.msb()
        pad = f"{n}'{msb[2:] * n}" if msb.startswith("1'") else " ".join([msb] * n)
    else:
        pad = f"{n}'" + "0" * n
    if all(c[0] == "const" for c in sig.chunks):  # a constant stays one constant
        return f"{width}'" + pad.split("'")[1] + "".join(c[1] for c in sig.chunks)
    return "{ " + pad + " " + text + " }"


def _targets(kind, p):
    """``{port: width}`` that cell ``kind`` with parameters ``p`` should have, or None."""
    a, y = p["A_WIDTH"], p.get("Y_WIDTH")
    if kind in ARITHMETIC or kind in COMPARE:
        if p.get("A_SIGNED") != p.get("B_SIGNED"):
            return None
        if kind in COMPARE:
            w = max(a, p["B_WIDTH"])
            return {"A": w, "B": w}
        w = max(a, p["B_WIDTH"], y)
        return {"A": w, "B": w, "Y": w}
    if kind in UNARY or kind in SHIFT:
        w = max(a, y)
        return {"A": w, "Y": w}
    return None


def _indent(line):
    return line[:len(line) - len(line.lstrip())]


def _widen_cell(kind, lines, widths, fresh):
    """``(kind, lines, wires)`` of one cell: its type, its ``parameter``/``connect`` lines with
    widened operands, and the declarations of the new wires these use. ``fresh()`` names a new
    wire of the module."""
    params, connects = {}, {}
    for k, line in enumerate(lines):
        words = line.split(None, 2)
        if len(words) == 3 and words[0] == "parameter" and re.fullmatch(r"-?\d+", words[2]):
            params[words[1][1:]] = (k, int(words[2]))
        elif len(words) == 3 and words[0] == "connect":
            connects[words[1][1:]] = (k, words[2])
    p = {name: value for name, (_, value) in params.items()}
    if "A_WIDTH" not in p or "A" not in connects:
        return kind, lines, []
    if kind == "$logic_not" and p["A_WIDTH"] > 1:
        # Yosys opt_expr's form of `a == 0` (Verilog `!a`): back to the compare it stands for.
        k, c = params["A_WIDTH"][0], connects["A"][0]
        indent = _indent(lines[k])
        w, sign = p["A_WIDTH"], p["A_SIGNED"]
        out = list(lines)
        out[c] += f"\n{indent}connect \\B {w}'" + "0" * w
        out[k] += f"\n{indent}parameter \\B_SIGNED {sign}\n{indent}parameter \\B_WIDTH {w}"
        return "$eq", "\n".join(out).split("\n"), []
    targets = _targets(kind, p)
    if targets is None:
        return kind, lines, []
    out, wires = list(lines), []
    for port, width in targets.items():
        k, text = connects[port]
        sig = parse_sigspec(text, widths)
        if sig.width != p[f"{port}_WIDTH"]:
            raise ValueError(f"{kind} cell: port {port} is {sig.width} bits, {port}_WIDTH says {p[port + '_WIDTH']}")
        if width == sig.width:
            continue
        if port == "Y":
            # A result narrower than its operands (a bit select `a >> n` into fewer bits): the
            # operator's full width, its top bits into a new wire that nothing reads.
            name = fresh()
            wires.append(f"wire width {width - sig.width} {name}")
            widths[name] = width - sig.width
            value = "{ " + name + " " + text + " }"
        else:
            value = _extended(text, sig, bool(p.get(f"{port}_SIGNED")), width)
        out[k] = f"{_indent(lines[k])}connect \\{port} {value}"
        j = params[f"{port}_WIDTH"][0]
        out[j] = f"{_indent(lines[j])}parameter \\{port}_WIDTH {width}"
    return kind, out, wires


_WIRE = re.compile(r"^\s*wire\b(.*)\s(\S+)\s*$")


def _wire_widths(lines):
    """Width of every wire of each module: ``{module line index: {name: width}}`` keyed by the
    index of the ``module`` line."""
    out, current = {}, None
    for k, line in enumerate(lines):
        s = line.strip()
        if s.startswith("module "):
            current = out[k] = {}
        elif s.startswith("wire ") and current is not None:
            m = _WIRE.match(line)
            opts = m.group(1).split()
            if "offset" in opts or "upto" in opts:
                raise ValueError(f"wire {m.group(2)}: 'offset' and 'upto' wires are not supported")
            width = int(opts[opts.index("width") + 1]) if "width" in opts else 1
            current[m.group(2)] = width
    return out


def _fresh(widths):
    """A namer of new wires ``$widen$1, $widen$2, ...`` not among ``widths``."""
    count = [0]

    def fresh():
        while True:
            count[0] += 1
            name = f"$widen${count[0]}"
            if name not in widths:
                return name
    return fresh


def widen(text):
    """``text`` (RTLIL) with every operator cell's operands widened (module docstring)."""
    lines = text.split("\n")
    widths = _wire_widths(lines)
    out, k, module = [], 0, {}
    while k < len(lines):
        line = lines[k]
        s = line.strip()
        if s.startswith("module "):
            module = widths[k]
            fresh = _fresh(module)
        if s.startswith("cell "):
            kind = s.split()[1]
            end = k + 1
            while lines[end].strip() != "end":
                end += 1
            kind_out, body, wires = _widen_cell(kind, lines[k + 1:end], module, fresh)
            out += [_indent(line) + w for w in wires]
            out.append(line.replace(kind, kind_out, 1))
            out += body
            out.append(lines[end])
            k = end + 1
            continue
        out.append(line)
        k += 1
    return "\n".join(out)
