"""Plain-numpy reference of the integer ESTMD, written from docs/integer-model.md for clarity.

Loops over frames, vectorised over pixels, no numba: the test suite checks that
``fixedpoint.estmd`` equals it bit for bit. Re-quantisation into a stage format is
:meth:`Format.convert` (round, then the format's overflow rule, counted); the bare rounding shift
``rs`` is written out here again so that a slip in ``formats.round_shift`` cannot hide.
"""

import numpy as np

from golden.estmd import LI_KERNEL

COUNTERS = ("retina", "adapt_state", "pow_addr", "photoreceptor", "lamina_state", "lmc",
            "fdsr_state", "fdsr", "li", "lobula_state", "output")


def rs(v, n, rounding):
    """``v * 2**-n`` rounded (``n <= 0``: exact left shift), element-wise on int64."""
    v = np.asarray(v, dtype=np.int64)
    if n <= 0:
        return v << -n
    q = v >> n  # floor
    if rounding == "floor":
        return q
    r = v - (q << n)
    half = np.int64(1) << (n - 1)
    if rounding == "half_up":
        return q + (r >= half)
    return q + ((r > half) | ((r == half) & (q % 2 == 1)))  # half_even


class _Counter:
    def __init__(self, formats):
        self.formats = formats
        self.n = dict.fromkeys(COUNTERS, 0)

    def q(self, stage, v, from_scale):
        """``q_F(v, s)``, counted in ``stage``."""
        out, count = self.formats[stage].convert(v, from_scale)
        self.n[stage] += count
        return out

    def fit(self, stage, v):
        """``fit_F(v)``: the overflow rule only (no shift), counted in ``stage``."""
        return self.q(stage, v, self.formats[stage].scale)

    def lp(self, stage, z, x, a, a_scale, first):
        """``z = fit_Z(z + rs(a (x - z), A))``, or ``fit_Z(x)`` on frame 0; ``x`` at Z's scale."""
        if first:
            return self.fit(stage, x)
        Z = self.formats[stage]
        return self.fit(stage, z + rs(a * (x - z), a_scale, Z.rounding))


def shifted_sum(R, weights, c=None):
    """``sum w[i, j] R[y + i - c, x + j - c]`` with zero padding (``c = n // 2`` by default)."""
    n = weights.shape[0]
    c = n // 2 if c is None else c
    h, w = R.shape
    pad = np.zeros((h + n - 1, w + n - 1), dtype=np.int64)
    pad[c:c + h, c:c + w] = R
    acc = np.zeros((h, w), dtype=np.int64)
    for i in range(n):
        for j in range(n):
            acc += int(weights[i, j]) * pad[i:i + h, j:j + w]
    return acc


def reference_estmd(frames, config):
    """Integer ESTMD of a uint8 clip: ``(arrays, overflow)`` with the names of fixedpoint.estmd."""
    p, F = config.params, config.formats
    c = _Counter(F)
    k = p.subsample
    T, H, W = frames.shape
    h, w = H // k, W // k
    A = F["alpha"].scale
    al = config.alphas
    abar = config.constants["abar"].word
    table = config.power_table
    wts = config.gauss_weights
    # the scaled kernel written out: every cell of LI_KERNEL an s x s block, anchored at (5 s - 1) // 2
    K = np.kron(np.asarray(LI_KERNEL).astype(np.int64), np.ones((p.li_scale, p.li_scale), np.int64))
    li_anchor = (5 * p.li_scale - 1) // 2
    names = ("retina", "adapt", "photoreceptor", "lmc", "f_on", "f_off", "li_on", "li_off", "output")
    out = {n: np.zeros((T, h, w), dtype=np.int64) for n in names}
    L = X = Lc = D_on = D_off = None
    S = {"on": None, "off": None}
    for t in range(T):
        first = t == 0
        # receptor_sampling: sum of each k x k block (partial blocks dropped)
        R = frames[t, :h * k, :w * k].astype(np.int64).reshape(h, k, w, k).sum(axis=(1, 3))
        # retina_blur
        I = c.q("retina", shifted_sum(R, wts), F["gauss"].scale)
        # photoreceptor: adapt
        L = c.lp("adapt_state", L, rs(I, F["retina"].scale - F["adapt_state"].scale, F["adapt_state"].rounding),
                 al["a_adapt"], A, first)
        # photoreceptor: power by table
        Iu = table[c.q("pow_addr", I, F["retina"].scale)]
        Lu = table[c.q("pow_addr", L, F["adapt_state"].scale)]
        # photoreceptor: divide (floor; 0/0 -> one half)
        Fp = F["photoreceptor"].scale
        den = Iu + Lu
        quot = np.where(den == 0, 1 << (Fp - 1), (Iu << Fp) // np.where(den == 0, 1, den))
        P = c.fit("photoreceptor", quot)
        # lamina
        Xin = rs(P, Fp - F["lamina_state"].scale, F["lamina_state"].rounding)
        X = c.lp("lamina_state", X, Xin, al["a_delay"], A, first)
        Lc = c.lp("lamina_state", Lc, X, al["a_lmc"], A, first)
        Y = c.q("lmc", X - Lc, F["lamina_state"].scale)
        # medulla_split
        channels = {"on": np.maximum(Y, 0), "off": c.fit("lmc", np.maximum(-Y, 0))}
        # fdsr
        f = {}
        Fs = F["fdsr_state"]
        for ch, v in channels.items():
            vs = rs(v, F["lmc"].scale - Fs.scale, Fs.rounding)
            if first:
                S[ch] = c.fit("fdsr_state", vs)
                f[ch] = np.zeros((h, w), dtype=np.int64)
                continue
            d = vs - S[ch]
            rising = d > 0
            f[ch] = np.where(rising, c.q("fdsr", abar * np.where(rising, d, 0), F["abar"].scale + Fs.scale), 0)
            a = np.where(rising, al["a_fast"], al["a_slow"])
            S[ch] = c.fit("fdsr_state", S[ch] + rs(a * d, A, Fs.rounding))
        # lateral_inhibition
        g = {ch: c.q("li", np.maximum(shifted_sum(f[ch], K, li_anchor), 0), F["fdsr"].scale) for ch in ("on", "off")}
        # lobula
        Fd = F["lobula_state"]
        acc = np.zeros((h, w), dtype=np.int64)
        if p.polarity in ("dark", "both"):
            D_off = c.lp("lobula_state", D_off, rs(g["off"], F["li"].scale - Fd.scale, Fd.rounding),
                         al["a_lobula"], A, first)
            acc = acc + g["on"] * D_off
        if p.polarity in ("light", "both"):
            D_on = c.lp("lobula_state", D_on, rs(g["on"], F["li"].scale - Fd.scale, Fd.rounding),
                        al["a_lobula"], A, first)
            acc = acc + g["off"] * D_on
        output = c.q("output", acc, F["li"].scale + Fd.scale)
        for name, v in (("retina", I), ("adapt", L), ("photoreceptor", P), ("lmc", Y), ("f_on", f["on"]),
                        ("f_off", f["off"]), ("li_on", g["on"]), ("li_off", g["off"]), ("output", output)):
            out[name][t] = v
    return out, c.n
