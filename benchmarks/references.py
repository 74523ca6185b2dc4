"""Plain numpy references of the two models, the yardsticks of every speed figure (issue #18).

Straightforward numpy, one frame at a time, float64, no numba and no scipy: what a careful
user would write from SPEC's equations. Every benchmark measures its model beside the reference
of the same model in the same run and reports the ratio, so that a loaded, shared machine
changes the figures but hardly the ratios.

- :func:`numpy_estmd`: the ESTMD with the kernel lateral inhibition (k = 1, 3x3 blur), the
  golden model's arithmetic; its output agrees with ``golden.estmd`` (checked by
  :func:`main` when run as a script).
- :func:`numpy_pixel_emd`: the streaming pixelEMD (8-neighbourhood hysteresis, FIR filters,
  vector pooling), as frames arrive.
"""

import numpy as np

__all__ = ["numpy_estmd", "numpy_pixel_emd"]


def _conv_same(f, kernel):
    """2-D 'same' correlation of one frame with an odd kernel, zero padding, by shifted adds."""
    n = kernel.shape[0]
    c = n // 2
    h, w = f.shape
    pad = np.zeros((h + 2 * c, w + 2 * c))
    pad[c:c + h, c:c + w] = f
    out = np.zeros((h, w))
    for i in range(n):
        for j in range(n):
            if kernel[i, j] != 0:
                out += kernel[i, j] * pad[i:i + h, j:j + w]
    return out


def numpy_estmd(frames, params):
    """ESTMD output ``(T, H, W)`` float64 of a uint8 clip, frame by frame (``params``: ESTMDParams).

    Only ``subsample = 1`` and the kernel inhibition (the benchmarked configuration).
    """
    from golden.estmd import LI_KERNEL, gaussian_kernel

    a = params.alphas()
    g = gaussian_kernel(params.blur_size, params.blur_sigma)
    T, H, W = frames.shape
    out = np.empty((T, H, W))
    u = params.u
    for t in range(T):
        I = _conv_same(frames[t] / 255.0, g)
        if t == 0:
            L = I.copy()
        else:
            L += a["tau_adapt"] * (I - L)
        iu = I ** u
        den = iu + L ** u
        P = np.where(den == 0, 0.5, iu / np.where(den == 0, 1.0, den))
        if t == 0:
            X = P.copy()
            Lc = X.copy()
        else:
            X += a["tau_delay"] * (P - X)
            Lc += a["tau_lmc"] * (X - Lc)
        Y = X - Lc
        on, off = np.maximum(Y, 0.0), np.maximum(-Y, 0.0)
        if t == 0:
            S_on, S_off = on.copy(), off.copy()
            f_on, f_off = np.zeros_like(on), np.zeros_like(off)
        else:
            d = on - S_on
            S_on += np.where(d > 0, a["tau_fast"], a["tau_slow"]) * d
            f_on = np.maximum(on - S_on, 0.0)
            d = off - S_off
            S_off += np.where(d > 0, a["tau_fast"], a["tau_slow"]) * d
            f_off = np.maximum(off - S_off, 0.0)
        g_on = np.maximum(_conv_same(f_on, LI_KERNEL), 0.0)
        g_off = np.maximum(_conv_same(f_off, LI_KERNEL), 0.0)
        if t == 0:
            D_on, D_off = g_on.copy(), g_off.copy()
        else:
            D_on += a["tau_lobula"] * (g_on - D_on)
            D_off += a["tau_lobula"] * (g_off - D_off)
        if params.polarity == "dark":
            out[t] = g_on * D_off
        elif params.polarity == "light":
            out[t] = g_off * D_on
        else:
            out[t] = g_on * D_off + g_off * D_on
    return out


def numpy_pixel_emd(frames, params):
    """pixelEMD ``(c, d)`` of a uint8 clip, frame by frame (``params``: streaming PixelEMDParams).

    8-neighbourhood hysteresis on ``|dp| / 255`` with the absolute thresholds ``tl, th``, FIR ``H``
    and ``G`` over the mask history, the four products at ``shift``, vector pooling.
    """
    from golden.pixel_emd import fir_taps

    H_taps, G_taps = fir_taps(params)
    n = max(len(H_taps), len(G_taps))
    ht = np.zeros(n)
    ht[:len(H_taps)] = H_taps
    gt = np.zeros(n)
    gt[:len(G_taps)] = G_taps
    T, Hh, W = frames.shape
    s = params.shift
    tl, th = params.tl, params.th
    hist = np.zeros((n, Hh, W))
    c_out = np.empty((T, Hh, W))
    d_out = np.empty((T, Hh, W))
    prev = frames[0].astype(np.int16)
    for t in range(T):
        cur = frames[t].astype(np.int16)
        a = np.abs(cur - prev) / 255.0
        prev = cur
        strong = a > th
        weak = a > tl
        pad = np.zeros((Hh + 2, W + 2), bool)
        pad[1:-1, 1:-1] = strong
        win = np.zeros((Hh, W), bool)
        for i in range(3):
            for j in range(3):
                win |= pad[i:i + Hh, j:j + W]
        mask = strong | (weak & win)
        hist = np.roll(hist, 1, axis=0)
        hist[0] = mask
        hx = np.tensordot(ht, hist, axes=1)
        gx = np.tensordot(gt, hist, axes=1)
        g_r = np.zeros_like(gx)
        g_r[:, s:] = gx[:, :-s]
        g_l = np.zeros_like(gx)
        g_l[:, :-s] = gx[:, s:]
        g_d = np.zeros_like(gx)
        g_d[s:] = gx[:-s]
        g_u = np.zeros_like(gx)
        g_u[:-s] = gx[s:]
        yr, yl, yd, yu = hx * g_r, hx * g_l, hx * g_d, hx * g_u
        dh, dv = yr - yl, yd - yu
        ch, cv = yl * yr, yu * yd
        d_out[t] = np.sqrt(dh * dh + dv * dv)
        c_out[t] = np.sqrt(ch * ch + cv * cv)
    return c_out, d_out


def main():
    """Check :func:`numpy_estmd` against ``golden.estmd`` on a small clip."""
    import golden
    from testvectors import stimuli

    frames = stimuli.panning_texture(T=12, H=40, W=48, velocity=(0.0, 1.0)).frames
    for polarity in ("dark", "both"):
        p = golden.ESTMDParams(polarity=polarity)
        ref = numpy_estmd(frames, p)
        gold = golden.estmd(frames, p).output
        err = np.max(np.abs(ref - gold)) / max(np.max(np.abs(gold)), 1e-300)
        print(f"numpy_estmd ({polarity}) vs golden.estmd: max relative difference {err:.2e}")


if __name__ == "__main__":
    main()
