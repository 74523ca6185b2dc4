"""A plain numpy reference of the integer pixelEMD, written for clarity, not speed.

It follows ``docs/integer-model.md`` line by line, on whole arrays: the derivative and thresholds
for the whole clip, the hysteresis window by padding and OR-ing shifted copies, the filters frame
by frame, the products with explicitly shifted neighbour arrays, the square roots with
``math.isqrt``. Re-quantisation uses ``Format.convert`` (the vectorised twin of the kernels'
``requantize``); the plain rounding inside the lowpass update uses :func:`rs` below, written
here from the definition. The numba kernel (``fixedpoint.pixel_emd``) must equal it bit for bit.
"""

import math

import numpy as np

OVERFLOW_STAGES = ("lp_state", "hx", "gx", "y", "direction", "correlation", "d", "c")


def rs(v, n, rounding):
    """``v * 2**-n`` rounded by ``rounding`` (``n <= 0``: exact left shift), elementwise."""
    v = np.asarray(v, dtype=np.int64)
    if n <= 0:
        return v << -n
    q = v >> n                      # floor (arithmetic shift)
    if rounding == "floor":
        return q
    r = v - (q << n)                # remainder in [0, 2**n)
    half = 1 << (n - 1)
    if rounding == "half_up":
        return q + (r >= half)
    return q + ((r > half) | ((r == half) & (q % 2 == 1)))   # half_even


def shifted(g, dy, dx):
    """``out[t, y, x] = g[t, y + dy, x + dx]``, 0 outside the frame."""
    T, H, W = g.shape
    out = np.zeros_like(g)
    for y in range(H):
        for x in range(W):
            yy, xx = y + dy, x + dx
            if 0 <= yy < H and 0 <= xx < W:
                out[:, y, x] = g[:, yy, xx]
    return out


def hysteresis(frames, t_low, t_high, neighborhood):
    """``mask = strong | (weak & any strong voxel in the window)``, zero padding in space and time."""
    p = frames.astype(np.int64)
    dp = np.zeros_like(p)
    dp[1:] = p[1:] - p[:-1]          # dp = 0 on frame 0
    a = np.abs(dp)
    strong = a > t_high
    weak = a > t_low
    T, H, W = strong.shape
    padded = np.zeros((T + 2, H + 2, W + 2), dtype=bool)
    padded[1:-1, 1:-1, 1:-1] = strong
    frames_in_window = {26: (-1, 0, 1), 18: (-1, 0), 8: (0,)}[neighborhood]
    window = np.zeros_like(strong)
    for dt in frames_in_window:
        for dy in (-1, 0, 1):
            for dx in (-1, 0, 1):
                window |= padded[1 + dt:1 + dt + T, 1 + dy:1 + dy + H, 1 + dx:1 + dx + W]
    return (strong | (weak & window)).astype(np.int64)


def pixel_emd(frames, config):
    """Every stage of the integer pixelEMD, as a dict of int64 arrays, and the overflow counts."""
    p, f = config.params, config.formats
    count = dict.fromkeys(OVERFLOW_STAGES, 0)

    def q(stage, fmt_name, words, from_scale):
        out, n = f[fmt_name].convert(words, from_scale)
        count[stage] += n
        return out

    t_low, t_high = config.thresholds
    mask = hysteresis(frames, t_low, t_high, p.neighborhood)
    T = mask.shape[0]

    hx = np.zeros_like(mask)
    gx = np.zeros_like(mask)
    if p.filters == "fir":
        H, G = config.taps
        s_taps = f["taps"].scale
        for t in range(T):
            acc_h = sum(int(H[k]) * mask[t - k] for k in range(len(H)) if t - k >= 0)
            acc_g = sum(int(G[k]) * mask[t - k] for k in range(len(G)) if t - k >= 0)
            hx[t] = q("hx", "hx", acc_h, s_taps)
            gx[t] = q("gx", "gx", acc_g, s_taps)
    else:
        Z = f["lp_state"]
        A = f["alpha"].scale
        a_l, a_h, a_lp = config.alphas

        def fit_z(v):
            out, n = Z.convert(v, Z.scale)   # same scale: only the overflow rule acts
            count["lp_state"] += n
            return out

        def lp(z, x, a):
            return fit_z(z + rs(a * (x - z), A, Z.rounding))

        l1 = l2 = l3 = None
        for t in range(T):
            x = mask[t] << Z.scale
            if t == 0:
                l1 = fit_z(x)
                l2 = fit_z(l1)
                l3 = fit_z(l2)
            else:
                l1 = lp(l1, x, a_l)
                l2 = lp(l2, l1, a_h)
                l3 = lp(l3, l2, a_lp)
            hx[t] = q("hx", "hx", l2, Z.scale)
            gx[t] = q("gx", "gx", l3, Z.scale)

    s = p.shift
    prod_scale = f["hx"].scale + f["gx"].scale
    yr = q("y", "y", hx * shifted(gx, 0, -s), prod_scale)
    yl = q("y", "y", hx * shifted(gx, 0, s), prod_scale)
    yd = q("y", "y", hx * shifted(gx, -s, 0), prod_scale)
    yu = q("y", "y", hx * shifted(gx, s, 0), prod_scale)
    ys = f["y"].scale
    dh = q("direction", "direction", yr - yl, ys)
    dv = q("direction", "direction", yd - yu, ys)
    ch = q("correlation", "correlation", yl * yr, 2 * ys)
    cv = q("correlation", "correlation", yu * yd, 2 * ys)

    def root(stage, n, from_scale):
        fmt = f[stage]
        m = rs(n, from_scale - 2 * fmt.scale, fmt.rounding)
        r = np.array([math.isqrt(int(v)) for v in m.ravel()], dtype=np.int64).reshape(m.shape)
        out, k = fmt.convert(r, fmt.scale)
        count[stage] += k
        return out

    ds = f["direction"].scale
    d = root("d", dh * dh + dv * dv, 2 * ds)
    cs = f["correlation"].scale
    if p.c_pool == "vector":
        c = root("c", ch * ch + cv * cv, 2 * cs)
    elif p.c_pool == "sum":
        c = q("c", "c", ch + cv, cs)
    else:
        c = q("c", "c", ch * cv, 2 * cs)

    arrays = dict(mask=mask, hx=hx, gx=gx, yr=yr, yl=yl, yd=yd, yu=yu, dh=dh, dv=dv,
                  ch=ch, cv=cv, c=c, d=d)
    return arrays, count
