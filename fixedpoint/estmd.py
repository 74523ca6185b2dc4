"""Bit-exact integer ESTMD: the arithmetic of ``docs/integer-model.md`` (ESTMD section).

One streaming pass over the frames, as the hardware does it: per frame a k x k receptor
accumulator, a 3x3 (``blur_size``) retina window, per-pixel recursions with their state words
(``L``, ``X``, ``Lc``, ``S_on``, ``S_off``, ``D``), a 5x5 lateral-inhibition window (of
``s x s`` block sums with ``li_scale = s``), and the
lobula product; :class:`ESTMDStepper` keeps the state words between chunks of a long clip.
Every stage name is the golden one (``golden/estmd.py``)::

    p --receptor_sampling--> R --retina_blur--> I --photoreceptor (adapt L, table, divide)--> P
      --lamina--> Y (lmc) --medulla_split--> on, off --fdsr--> f --lateral_inhibition--> g
      --lobula--> output

The numba kernels below take each stage's format as a tuple
``(lo, hi, width, signed, wrap, scale, rounding)`` (:func:`format_code`) and use
:func:`fixedpoint.formats.round_shift` / :func:`~fixedpoint.formats.fit` /
:func:`~fixedpoint.formats.requantize`, the shared rules of the integer model and the hardware.
"""

import numpy as np
import numba

from emdfx_base.clip import check_clip
from emdfx_base.errors import InputError, ParameterError
from golden.estmd import LI_CENTRE, LI_RING

from .bands import row_bands
from .config import ESTMDConfig
from .formats import fit_code, lp_step, q_code, round_shift, words_dtype
from .result import IntResult, select_outputs

__all__ = [
    "estmd", "ESTMDStepper", "COUNTERS", "OUTPUTS", "STATE_WORDS", "li_reach", "OUTPUT_FORMATS", "format_code", "lp_update", "lipetz_divide",
    "receptor_sampling", "retina_blur", "fdsr_step", "lateral_inhibition", "lobula",
]

#: Overflow counters, in pipeline order (the stage names of ``ESTMDConfig``).
COUNTERS = ("retina", "adapt_state", "pow_addr", "photoreceptor", "lamina_state", "lmc",
            "fdsr_state", "fdsr", "li", "lobula_state", "output")
(_RETINA, _ADAPT, _ADDR, _PHOTO, _LAMINA, _LMC, _FDSR_STATE, _FDSR, _LI, _LOBULA,
 _OUTPUT) = range(len(COUNTERS))

#: The arrays of a result, in kernel order (:func:`estmd`'s ``outputs`` picks from them).
OUTPUTS = ("retina", "adapt", "photoreceptor", "lmc", "f_on", "f_off", "li_on", "li_off", "output")

#: Output name -> the config stage whose format its words are in.
OUTPUT_FORMATS = {
    "retina": "retina", "adapt": "adapt_state", "photoreceptor": "photoreceptor", "lmc": "lmc",
    "f_on": "fdsr", "f_off": "fdsr", "li_on": "li", "li_off": "li", "output": "output",
}

_POLARITY = {"dark": 0, "light": 1, "both": 2}

# The kernel takes the LI kernel apart as golden defines it: centre weight, outer-ring weight.
_LI_CENTRE, _LI_RING = LI_CENTRE, LI_RING


def format_code(fmt):
    """Kernel form of a format: ``(lo, hi, width, signed, wrap, scale, rounding)``, all int."""
    return fmt.kernel_code()


# --- scalar building blocks (each the one definition of its step) ------------------------------

_fit, _q = fit_code, q_code
lp_update = lp_step  # the LP step of docs/integer-model.md, shared with fixedpoint.pixel_emd


@numba.njit(cache=True, inline="always")
def lipetz_divide(iu, lu, scale):
    """``floor(Iu 2**scale / (Iu + Lu))`` for ``Iu, Lu >= 0``; ``0/0`` gives one half.

    Restoring long division, one quotient bit per step as the hardware divider does it: since
    ``Iu <= Iu + Lu`` the quotient has ``scale + 1`` bits, the top one set only when ``Lu = 0``.
    Equal to ``(Iu << scale) // (Iu + Lu)``; the kernel runs it a row at a time
    (:func:`_lipetz_divide_row`).
    """
    den = iu + lu
    if den == 0:
        return np.int64(1) << (scale - 1)
    q = np.int64(1) if iu >= den else np.int64(0)
    rem = iu - den * q
    for _ in range(scale):
        rem <<= 1
        q <<= 1
        if rem >= den:
            rem -= den
            q |= 1
    return q


@numba.njit(cache=True)
def _lipetz_divide_row(iu, lu, scale, q, rem, den):
    """:func:`lipetz_divide` of every pixel of a row into ``q`` (``rem``, ``den``: scratch).

    The same restoring division, bit step outermost so that the loop over pixels is a plain
    vectorisable loop (a 64-bit divide, or one pixel's dependent bit chain, costs ~30 ns).
    """
    w = iu.shape[0]
    for x in range(w):
        d = iu[x] + lu[x]
        top = np.int64(iu[x] >= d)
        den[x] = d
        q[x] = top
        rem[x] = iu[x] - d * top
    for _ in range(scale):
        for x in range(w):
            r = rem[x] << 1
            ge = r >= den[x]
            rem[x] = r - den[x] if ge else r
            q[x] = (q[x] << 1) | np.int64(ge)
    half = np.int64(1) << (scale - 1)
    for x in range(w):
        if den[x] == 0:
            q[x] = half


# --- the streaming kernel ----------------------------------------------------------------------
# Counters are kept in local scalars inside each loop (returned, then added to ``counts``) so the
# compiler keeps them in registers.

@numba.njit(cache=True)
def receptor_sampling(frame, k, R, y0=0, y1=-1):
    """``R = sum of each k x k block`` of one uint8 frame (partial blocks dropped); k = 1 copies.

    Rows ``y0 .. y1 - 1`` of ``R`` only (``y1 = -1``: to the last row).
    """
    h, w = R.shape
    if y1 < 0:
        y1 = h
    if k == 1:
        for y in range(y0, y1):
            for x in range(w):
                R[y, x] = frame[y, x]
        return
    for y in range(y0, y1):
        for x in range(w):
            acc = np.int64(0)
            for i in range(k):
                for j in range(k):
                    acc += frame[y * k + i, x * k + j]
            R[y, x] = acc


@numba.njit(cache=True, inline="always")
def _blur_border_pixel(R, y, x, wts, gauss_scale, FR):
    """:func:`retina_blur` of one pixel ``(y, x)``, zero padding by the general rule: ``(I, overflow)``."""
    h, w = R.shape
    n = wts.shape[0]
    c = n // 2
    acc = np.int64(0)
    for i in range(n):
        yy = y + i - c
        if 0 <= yy < h:
            for j in range(n):
                xx = x + j - c
                if 0 <= xx < w:
                    acc += wts[i, j] * R[yy, xx]
    return _q(acc, gauss_scale, FR)


@numba.njit(cache=True)
def _retina_blur_row(R, y, wts, gauss_scale, FR, out):
    """Row ``y`` of :func:`retina_blur` into ``out``: the border pixels by the general rule, the
    inside unrolled for the default 3x3 (a straight loop). Returns its overflows."""
    h, w = R.shape
    n = wts.shape[0]
    c = n // 2
    n_ret = 0
    inner_y = c <= y < h - c
    # the border pixels: every pixel of a border row, the c columns each side of an inner one
    left_end = min(c, w) if inner_y else w
    for x in range(left_end):
        v, o = _blur_border_pixel(R, y, x, wts, gauss_scale, FR)
        out[x] = v
        n_ret += o
    for x in range(max(w - c, left_end), w):
        v, o = _blur_border_pixel(R, y, x, wts, gauss_scale, FR)
        out[x] = v
        n_ret += o
    if inner_y:
        if n == 3:
            w00, w01, w02 = wts[0, 0], wts[0, 1], wts[0, 2]
            w10, w11, w12 = wts[1, 0], wts[1, 1], wts[1, 2]
            w20, w21, w22 = wts[2, 0], wts[2, 1], wts[2, 2]
            r0, r1, r2 = R[y - 1], R[y], R[y + 1]
            if (w00 == w02 and w00 == w20 and w00 == w22 and w01 == w10 and w01 == w12
                    and w01 == w21):
                # a symmetric kernel (a Gaussian's): three products, the same integer sum
                for x in range(1, w - 1):
                    edges = np.int64(r0[x]) + np.int64(r1[x - 1]) + np.int64(r1[x + 1]) + np.int64(r2[x])
                    corners = (np.int64(r0[x - 1]) + np.int64(r0[x + 1]) + np.int64(r2[x - 1])
                               + np.int64(r2[x + 1]))
                    v, o = _q(w11 * np.int64(r1[x]) + w01 * edges + w00 * corners, gauss_scale, FR)
                    out[x] = v
                    n_ret += o
                return n_ret
            for x in range(1, w - 1):
                acc = (w00 * np.int64(r0[x - 1]) + w01 * np.int64(r0[x]) + w02 * np.int64(r0[x + 1])
                       + w10 * np.int64(r1[x - 1]) + w11 * np.int64(r1[x]) + w12 * np.int64(r1[x + 1])
                       + w20 * np.int64(r2[x - 1]) + w21 * np.int64(r2[x]) + w22 * np.int64(r2[x + 1]))
                v, o = _q(acc, gauss_scale, FR)
                out[x] = v
                n_ret += o
        else:
            for x in range(c, w - c):
                acc = np.int64(0)
                for i in range(n):
                    for j in range(n):
                        acc += wts[i, j] * R[y + i - c, x + j - c]
                v, o = _q(acc, gauss_scale, FR)
                out[x] = v
                n_ret += o
    return n_ret


@numba.njit(cache=True)
def retina_blur(R, wts, gauss_scale, FR, I):
    """``I = q_retina(sum w[i,j] R[y+i-c, x+j-c], gauss.scale)``, zero padding. Returns overflows."""
    count = 0
    for y in range(R.shape[0]):
        count += _retina_blur_row(R, y, wts, gauss_scale, FR, I[y])
    return count


@numba.njit(cache=True, inline="always")
def fdsr_step(v, first, s_prev, a_fast, a_slow, a_scale, abar, abar_scale, FL, FS, FF):
    """FDSR of one channel sample ``v`` (an lmc word) with state ``s_prev``.

    Returns ``(f, S, fdsr_state overflows, fdsr overflows)``.
    """
    vs = round_shift(v, FL[5] - FS[5], FS[6])
    if first:
        s, o = _fit(vs, FS)
        return np.int64(0), s, int(o), 0
    d = vs - s_prev
    # The comparator: d > 0 selects the fast coefficient and passes (1 - a_fast) d; otherwise
    # the slow one and f = q(0) = 0. Written as selects (the sign of d is data: a branch on it
    # would be mispredicted half of the time).
    rising = d > 0
    a = a_fast if rising else a_slow
    f, of = _q(abar * (d if rising else np.int64(0)), abar_scale + FS[5], FF)
    s, o = _fit(s_prev + round_shift(a * d, a_scale, FS[6]), FS)
    return f, s, int(o), int(of)


@numba.njit(cache=True, inline="always")
def _lipetz_divide_fast(iu, lu, scale, by_float):
    """:func:`lipetz_divide` by one hardware division: ``floor(Iu 2**scale / (Iu + Lu))``, ``0/0`` one half.

    ``by_float`` (the numerator is below ``2**53``, so exact in a double): the double quotient,
    corrected by one where its rounding crossed an integer, so exactly the floor; otherwise the
    64-bit integer division. Both equal the restoring division bit for bit (tested).
    """
    den = iu + lu
    if den == 0:
        return np.int64(1) << (scale - 1)
    num = iu << scale
    if by_float:
        q = np.int64(np.float64(num) / np.float64(den))
        r = num - q * den
        q -= np.int64(r < 0)
        q += np.int64(r >= den)
        return q
    return num // den


@numba.njit(cache=True)
def _adapt_row(i_row, Ly, first, a_adapt, a_scale, sh_a, FA):
    """photoreceptor, adaptation: ``L = fit(rs(I))`` on frame 0, else ``LP(L, rs(I))``, in place.

    ``sh_a``: retina scale less the state's. Returns overflows (adapt_state).
    """
    n = 0
    # the frame-0 load and the update each a loop of its own: a loop without branches vectorises
    if first:
        for x in range(i_row.shape[0]):
            l, o = _fit(round_shift(i_row[x], sh_a, FA[6]), FA)
            Ly[x] = l
            n += o
    else:
        for x in range(i_row.shape[0]):
            l, o = lp_update(Ly[x], round_shift(i_row[x], sh_a, FA[6]), a_adapt, a_scale, FA)
            Ly[x] = l
            n += o
    return n


@numba.njit(cache=True)
def _power_row(i_row, Ly, table, FR, FA, FP_ADDR, iu, lu):
    """photoreceptor, power by table: ``Iu = table[q_addr(I)]``, ``Lu = table[q_addr(L)]``.

    The addresses in a vectorised loop, the lookups in a scalar one. Returns overflows (pow_addr).
    """
    w = i_row.shape[0]
    n = 0
    for x in range(w):
        ai, o1 = _q(i_row[x], FR[5], FP_ADDR)
        al, o2 = _q(Ly[x], FA[5], FP_ADDR)
        n += o1 + o2
        iu[x] = ai
        lu[x] = al
    for x in range(w):
        ai, al = iu[x], lu[x]
        if ai < 0:
            break  # never (an unsigned word); a loop with an exit is not vectorised, and two
            # scalar loads a pixel are ~4x faster than AVX-512 gathers here
        iu[x] = table[ai]
        lu[x] = table[al]
    return n


@numba.njit(cache=True)
def _divide_row(iu, lu, scale, by_float, FP, p_row):
    """photoreceptor, divide: ``P = fit_P(floor(Iu 2**scale / (Iu + Lu)))``, ``0/0`` one half.

    :func:`lipetz_divide`, branch-free (so vectorised) when ``by_float``
    (:func:`_lipetz_divide_fast`). Returns overflows (photoreceptor).
    """
    w = iu.shape[0]
    half = np.int64(1) << (scale - 1)
    if by_float:
        for x in range(w):
            den = iu[x] + lu[x]
            d = den if den != 0 else np.int64(1)
            num = iu[x] << scale
            q = np.int64(np.float64(num) / np.float64(d))
            r = num - q * d
            q = q - np.int64(r < 0) + np.int64(r >= d)
            p_row[x] = q if den != 0 else half
    else:
        for x in range(w):
            p_row[x] = _lipetz_divide_fast(iu[x], lu[x], scale, False)
    n = 0
    for x in range(w):
        p, o = _fit(p_row[x], FP)
        p_row[x] = p
        n += o
    return n


@numba.njit(cache=True)
def _lamina_row(p_row, Xy, Lcy, first, a_delay, a_lmc, a_scale, sh_p, FLAM, FL, y_row):
    """lamina: the delay lowpass ``X`` of ``rs(P)``, the LMC ``Y = q_lmc(X - Lc)`` against a
    slower lowpass ``Lc`` of ``X`` (frame 0: the loads). ``Xy``, ``Lcy`` updated in place.

    Returns overflows ``(lamina_state, lmc)``.
    """
    n_lamina = n_lmc = 0
    if first:
        for x in range(p_row.shape[0]):
            xp = round_shift(p_row[x], sh_p, FLAM[6])
            xv, o1 = _fit(xp, FLAM)
            lc, o2 = _fit(xv, FLAM)
            Xy[x] = xv
            Lcy[x] = lc
            n_lamina += o1 + o2
            yv, o = _q(xv - lc, FLAM[5], FL)
            y_row[x] = yv
            n_lmc += o
    else:
        for x in range(p_row.shape[0]):
            xp = round_shift(p_row[x], sh_p, FLAM[6])
            xv, o1 = lp_update(Xy[x], xp, a_delay, a_scale, FLAM)
            lc, o2 = lp_update(Lcy[x], xv, a_lmc, a_scale, FLAM)
            Xy[x] = xv
            Lcy[x] = lc
            n_lamina += o1 + o2
            yv, o = _q(xv - lc, FLAM[5], FL)
            y_row[x] = yv
            n_lmc += o
    return n_lamina, n_lmc


@numba.njit(cache=True)
def _split_row(y_row, FL, on_row, off_row):
    """medulla_split: ``on = max(Y, 0)``, ``off = fit_lmc(max(-Y, 0))``. Returns overflows (lmc)."""
    n = 0
    for x in range(y_row.shape[0]):
        yv = y_row[x]
        off, o = _fit(max(-yv, np.int64(0)), FL)
        n += o
        off_row[x] = off
        on_row[x] = max(yv, np.int64(0))
    return n


@numba.njit(cache=True)
def _fdsr_row(v_row, Sy, fy, first, a_fast, a_slow, a_scale, abar, abar_scale, FL, FS, FF):
    """:func:`fdsr_step` of one channel's row: ``f`` into ``fy``, the state ``Sy`` in place.

    Returns overflows ``(fdsr_state, fdsr)``.
    """
    n_state = n_f = 0
    # frame 0 or not: loops of their own
    if first:
        for x in range(v_row.shape[0]):
            f, s, o1, o2 = fdsr_step(v_row[x], True, Sy[x], a_fast, a_slow, a_scale, abar, abar_scale, FL, FS, FF)
            fy[x] = f
            Sy[x] = s
            n_state += o1
            n_f += o2
    else:
        for x in range(v_row.shape[0]):
            f, s, o1, o2 = fdsr_step(v_row[x], False, Sy[x], a_fast, a_slow, a_scale, abar, abar_scale, FL, FS, FF)
            fy[x] = f
            Sy[x] = s
            n_state += o1
            n_f += o2
    return n_state, n_f


@numba.njit(cache=True)
def _front_row(y, R, wts, gauss_scale, first, table, alphas, a_scale, abar, abar_scale, by_float,
               FR, FA, FP_ADDR, FP, FLAM, FL, FS, FF, L, X, Lc, S_on, S_off,
               o_I, o_L, o_P, o_Y, f_on, f_off, cnt, rows):
    """Row ``y`` of one frame, retina blur to FDSR, fused: the state words updated in place.

    ``o_I``, ``o_L``, ``o_P``, ``o_Y``: this frame's output planes, or empty (not kept: the row
    lives only in registers and ``i_row``). ``f_on``, ``f_off``: the row's FDSR words (rows of
    the lateral inhibition's input, which reads them next). ``cnt``: this row band's counters; ``rows``: (6, w)
    scratch. The stages one after another on the row (each a function of its own, so that
    ``benchmarks/profile_fixedpoint.py`` can time it alone), the row kept in the cache.
    """
    i_row, iu, lu, p_row, y_row, off_row = rows[0], rows[1], rows[2], rows[3], rows[4], rows[5]
    a_adapt, a_delay, a_lmc, a_fast, a_slow, a_lobula = alphas
    cnt[_RETINA] += _retina_blur_row(R, y, wts, gauss_scale, FR, i_row)
    Ly = L[y]
    cnt[_ADAPT] += _adapt_row(i_row, Ly, first, a_adapt, a_scale, FR[5] - FA[5], FA)
    cnt[_ADDR] += _power_row(i_row, Ly, table, FR, FA, FP_ADDR, iu, lu)
    cnt[_PHOTO] += _divide_row(iu, lu, FP[5], by_float, FP, p_row)
    n_lamina, n_lmc = _lamina_row(p_row, X[y], Lc[y], first, a_delay, a_lmc, a_scale, FP[5] - FLAM[5],
                                  FLAM, FL, y_row)
    cnt[_LAMINA] += n_lamina
    on_row = iu  # free after the division
    cnt[_LMC] += n_lmc + _split_row(y_row, FL, on_row, off_row)
    for ch in range(2):
        v_row, S, f_out = (on_row, S_on, f_on) if ch == 0 else (off_row, S_off, f_off)
        n_state, n_f = _fdsr_row(v_row, S[y], f_out, first, a_fast, a_slow, a_scale, abar, abar_scale,
                                 FL, FS, FF)
        cnt[_FDSR_STATE] += n_state
        cnt[_FDSR] += n_f
    if o_I.shape[0] > 0:
        o_I[y, :] = i_row
    if o_L.shape[0] > 0:
        o_L[y, :] = Ly
    if o_P.shape[0] > 0:
        o_P[y, :] = p_row
    if o_Y.shape[0] > 0:
        o_Y[y, :] = y_row


@numba.njit(cache=True, inline="always")
def _li_word(centre_sum, ring_sum, centre, ring, FF, FLI):
    """``q_li(max(centre centre_sum + ring ring_sum, 0), fdsr.scale)`` and its overflow."""
    return _q(max(centre * centre_sum + ring * ring_sum, np.int64(0)), FF[5], FLI)


@numba.njit(cache=True)
def _ring_5x5(f, centre, ring, FF, FLI, g, y0, y1):
    """:func:`lateral_inhibition` at ``s = 1``: the 5x5 kernel, rows ``y0 .. y1 - 1`` (``y1 =
    -1``: to the last row). The ring's sum is the 5x5 box sum less the 3x3 one, each from the
    column sums of a row's 5 and 3 rows (zero outside ``f``). Returns overflows."""
    h, w = f.shape
    if y1 < 0:
        y1 = h
    v35 = np.zeros((2, w + 4), np.int64)
    count = 0
    for y in range(y0, y1):
        count += _ring_5x5_row(f, y, h, centre, ring, FF, FLI, v35, g[y])
    return count


@numba.njit(cache=True)
def _ring_5x5_row(f, y, h, centre, ring, FF, FLI, v35, g_row):
    """Row ``y`` of :func:`_ring_5x5` (frames of ``h`` rows) into ``g_row``; returns overflows.

    Frame row ``r`` of ``f`` is ``f[r % f.shape[0]]``: the frame itself, or a ring of its last
    rows (the fused kernel keeps 8). ``v35``: (2, w + 4) scratch, zero in its two columns each
    side (the column sums of 3 and 5 rows).
    """
    n = f.shape[0]
    w = f.shape[1]
    v3, v5 = v35[0], v35[1]
    up1, dn1 = f[max(y - 1, 0) % n], f[min(y + 1, h - 1) % n]
    up2, dn2 = f[max(y - 2, 0) % n], f[min(y + 2, h - 1) % n]
    k1, k2, k3, k4 = np.int64(y >= 1), np.int64(y + 1 < h), np.int64(y >= 2), np.int64(y + 2 < h)
    fy = f[y % n]
    for x in range(w):
        c3 = fy[x] + k1 * up1[x] + k2 * dn1[x]
        v3[x + 2] = c3
        v5[x + 2] = c3 + k3 * up2[x] + k4 * dn2[x]
    count = 0
    for x in range(w):
        ring_sum = (v5[x] + v5[x + 1] + v5[x + 2] + v5[x + 3] + v5[x + 4]) - (v3[x + 1] + v3[x + 2] + v3[x + 3])
        v, o = _li_word(fy[x], ring_sum, centre, ring, FF, FLI)
        g_row[x] = v
        count += o
    return count


def li_reach(s):
    """Rows ``(up, down)`` of ``f`` that the lateral inhibition of row ``y`` reads (``li_scale = s``)."""
    c = (5 * s - 1) // 2 - 2 * s
    return c + 2 * s, 3 * s - 1 - c


@numba.njit(cache=True)
def _block_sums(f, s, pad, c, y0, y1, hs, B):
    """The block sums that rows ``y0 .. y1 - 1`` of the scaled inhibition read, into ``B``.

    ``B[i, j]``: sum of the ``s x s`` block of ``f`` zero-padded by ``pad`` whose top-left cell
    is ``(i, j)``. ``hs`` (zeros outside ``f``'s rows, kept between frames): the row sums of
    ``s`` cells (running sums along each row; exact in integers).
    """
    h, w = f.shape
    n_c = B.shape[1]
    for y in range(max(y0 - c - 2 * s, 0), min(y1 - c + 3 * s - 1, h)):
        acc = np.int64(0)
        for j in range(w + 2 * pad):
            xx = j - pad
            if 0 <= xx < w:
                acc += f[y, xx]
            xo = j - s - pad
            if 0 <= xo < w:
                acc -= f[y, xo]
            if j >= s - 1:
                hs[y + pad, j - s + 1] = acc
    for i in range(y0 + pad - c - 2 * s, y1 + pad - c + 2 * s):
        for x in range(n_c):
            acc = np.int64(0)
            for r in range(s):
                acc += hs[i + r, x]
            B[i, x] = acc


def _li_scratch(h, w, s):
    """The ``hs``, ``B`` arrays of :func:`_block_sums` for ``h x w`` frames (empty at ``s = 1``)."""
    if s == 1:
        return np.zeros((0, 0), np.int64), np.zeros((0, 0), np.int64)
    pad = 3 * s
    n_c = w + 2 * pad - s + 1
    return np.zeros((h + 2 * pad, n_c), np.int64), np.zeros((h + 2 * pad - s + 1, n_c), np.int64)


@numba.njit(cache=True)
def _li_rows(f, s, centre, ring, FF, FLI, g, y0, y1, hs, B):
    """Rows ``y0 .. y1 - 1`` of :func:`lateral_inhibition`; ``hs``, ``B``: :func:`_li_scratch`."""
    if s == 1:
        return _ring_5x5(f, centre, ring, FF, FLI, g, y0, y1)
    w = f.shape[1]
    c = (5 * s - 1) // 2 - 2 * s
    pad = 3 * s
    _block_sums(f, s, pad, c, y0, y1, hs, B)
    count = 0
    for y in range(y0, y1):
        yb = y + pad - c
        for x in range(w):
            xb = x + pad - c
            ring_sum = np.int64(0)
            for bj in range(-2, 3):
                ring_sum += B[yb - 2 * s, xb + bj * s] + B[yb + 2 * s, xb + bj * s]
            for bi in range(-1, 2):
                ring_sum += B[yb + bi * s, xb - 2 * s] + B[yb + bi * s, xb + 2 * s]
            v, o = _li_word(B[yb, xb], ring_sum, centre, ring, FF, FLI)
            g[y, x] = v
            count += o
    return count


def lateral_inhibition(f, s, centre, ring, FF, FLI, g, y0=0, y1=-1):
    """``g = q_li(max(centre B_c + ring * (sum of the 16 outer blocks B), 0), fdsr.scale)``.

    ``B`` are the ``s x s`` block sums of ``f`` (zero padding) of ``kron(LI_KERNEL, ones((s,
    s)))`` anchored at ``(5 s - 1) // 2`` (``golden.estmd.li_anchor``): the centre block of pixel
    ``(y, x)`` starts ``c = (s - 1) // 2`` cells up and left of it. ``s = 1`` is the 5x5
    kernel. Rows ``y0 .. y1 - 1`` of ``g`` only (``y1 = -1``: to the last row); they read the rows
    :func:`li_reach` around them. Returns overflows.
    """
    h, w = f.shape
    hs, B = _li_scratch(h, w, s)
    return _li_rows(f, s, centre, ring, FF, FLI, g, y0, h if y1 < 0 else y1, hs, B)


@numba.njit(cache=True, inline="always")
def _delayed(d, g, first, a_lobula, a_scale, FLI, FD):
    """One lobula delay state: ``LP(d, g)`` at the state's scale (frame 0: the load); and its overflow."""
    xd = round_shift(g, FLI[5] - FD[5], FD[6])
    if first:
        return _fit(xd, FD)
    return lp_update(d, xd, a_lobula, a_scale, FD)


@numba.njit(cache=True)
def lobula(g_on, g_off, first, polarity, a_lobula, a_scale, FLI, FD, FO, D_on, D_off, out, y0=0, y1=-1):
    """``D = LP(D, g_delayed)``, then ``output = q_output(product(s), li.scale + lobula_state.scale)``.

    ``polarity``: 0 dark (``g_on * D_off``), 1 light (``g_off * D_on``), 2 both (their sum).
    Updates the states ``D_on``, ``D_off`` in place; returns the overflow counts
    ``(lobula_state, output)``. Rows ``y0 .. y1 - 1`` only (``y1 = -1``: to the last row).
    """
    h = g_on.shape[0]
    n_state = n_out = 0
    if y1 < 0:
        y1 = h
    for y in range(y0, y1):
        a, b = _lobula_row(g_on[y], g_off[y], first, polarity, a_lobula, a_scale, FLI, FD, FO, D_on[y], D_off[y],
                           out[y])
        n_state += a
        n_out += b
    return n_state, n_out


@numba.njit(cache=True)
def _lobula_row(g_on, g_off, first, polarity, a_lobula, a_scale, FLI, FD, FO, D_on, D_off, out):
    """One row of :func:`lobula` (every argument a row). Returns ``(lobula_state, output)`` overflows."""
    w = g_on.shape[0]
    prod_scale = FLI[5] + FD[5]
    n_state = n_out = 0
    # One loop per polarity (and frame-0 load or update, inside _delayed), so each is a
    # straight loop the compiler vectorises.
    if polarity == 0:  # dark: g_on * LP(g_off)
        for x in range(w):
            dv, o = _delayed(D_off[x], g_off[x], first, a_lobula, a_scale, FLI, FD)
            D_off[x] = dv
            n_state += o
            v, o = _q(g_on[x] * dv, prod_scale, FO)
            out[x] = v
            n_out += o
    elif polarity == 1:  # light: g_off * LP(g_on)
        for x in range(w):
            dv, o = _delayed(D_on[x], g_on[x], first, a_lobula, a_scale, FLI, FD)
            D_on[x] = dv
            n_state += o
            v, o = _q(g_off[x] * dv, prod_scale, FO)
            out[x] = v
            n_out += o
    else:  # both: the sum
        for x in range(w):
            d_off, o1 = _delayed(D_off[x], g_off[x], first, a_lobula, a_scale, FLI, FD)
            d_on, o2 = _delayed(D_on[x], g_on[x], first, a_lobula, a_scale, FLI, FD)
            D_off[x] = d_off
            D_on[x] = d_on
            n_state += o1 + o2
            v, o = _q(g_on[x] * d_off + g_off[x] * d_on, prod_scale, FO)
            out[x] = v
            n_out += o
    return n_state, n_out


#: Per-pixel state words, in the order of the kernel's state array (what the hardware keeps in
#: its frame-sized state memory).
STATE_WORDS = ("L", "X", "Lc", "S_on", "S_off", "D_on", "D_off")


#: Rows of the FDSR words the fused kernel keeps (``li_scale = 1``): a ring, frame row ``r`` in
#: slot ``r % F_RING``; the 5x5 inhibition of row ``y`` reads rows ``y - 2 .. y + 2``, written last.
F_RING = 8


@numba.njit(cache=True)
def _estmd_band(band, in_place, frames, t0, k, wts, gauss_scale, table, alphas, a_scale, abar, abar_scale, by_float,
                polarity, li_scale, li_centre, li_ring,
                FR, FA, FP_ADDR, FP, FLAM, FL, FS, FF, FLI, FD, FO,
                state_in, state, out_I, out_L, out_P, out_Y, out_fon, out_foff, out_gon, out_goff, out_out,
                cnt, hs, B, R, front, f_pl, g_scr, o_scr, rows, v35):
    """One row band (:func:`fixedpoint.bands.row_bands`: ``y0, y1, f0, f1, r0, r1``) over every frame.

    The band computes the receptor rows ``r0 .. r1 - 1``, the front stages (retina blur to FDSR)
    on rows ``f0 .. f1 - 1`` (its own and the inhibition's halo, their state words in private
    planes loaded from ``state_in``), the inhibition and the lobula on its own rows ``y0 ..
    y1 - 1``, and writes its own rows' outputs, state words (into ``state``) and counts (``cnt``).
    Private planes are full-frame sized and indexed by frame row, only the band's rows used;
    ``in_place`` (the one band of the frame): the state words themselves, no copy.

    At ``li_scale = 1`` every stage runs row by row: the inhibition and the lobula of row ``y``
    follow the front row ``y + 2``, reading the FDSR rows from a ring of :data:`F_RING` rows
    (``f_pl``), so that a row's words stay in the cache from the blur to the output. Otherwise
    the front rows of the frame first, then its inhibition (``f_pl`` whole planes).

    Scratch (:meth:`ESTMDStepper._scratch`, kept between calls: no fresh memory a call): ``R``
    (h, w), ``front`` (5, h, w) (not ``in_place``), ``f_pl`` (2, F_RING or h, w), ``g_scr`` (2, 1
    or h, w) and ``o_scr`` (1 or h, w) (the inhibition and the output when not kept), ``rows``
    (6, w), ``v35`` (2, w + 4) zeros; ``hs``, ``B``: :func:`_li_scratch`.
    """
    y0, y1, f0, f1, r0, r1 = band[0], band[1], band[2], band[3], band[4], band[5]
    T = frames.shape[0]
    h, w = state.shape[1], state.shape[2]
    if in_place:
        front = state  # L, X, Lc, S_on, S_off: planes 0 .. 4
    else:
        front[:, f0:f1] = state_in[0:5, f0:f1]  # L, X, Lc, S_on, S_off of rows f0 .. f1 - 1
    L, X, Lc, S_on, S_off = front[0], front[1], front[2], front[3], front[4]
    D_on, D_off = state[5], state[6]  # the lobula's states: own rows only, in place
    if not in_place:
        D_on[y0:y1] = state_in[5, y0:y1]
        D_off[y0:y1] = state_in[6, y0:y1]
    f_on, f_off = f_pl[0], f_pl[1]
    nf = f_on.shape[0]
    halo_cnt = np.zeros(cnt.shape[0], np.int64)  # the halo rows' overflows: counted by their owners
    empty = np.empty((0, w), out_I.dtype)
    for t in range(T):
        first = t0 + t == 0
        receptor_sampling(frames[t], k, R, r0, r1)
        oI = out_I[t] if out_I.shape[0] > 0 else empty
        oL = out_L[t] if out_L.shape[0] > 0 else empty
        oP = out_P[t] if out_P.shape[0] > 0 else empty
        oY = out_Y[t] if out_Y.shape[0] > 0 else empty
        nxt = y0  # the next own row of the inhibition and the lobula (li_scale 1)
        for y in range(f0, f1):
            own = y0 <= y < y1
            fr_on, fr_off = f_on[y % nf], f_off[y % nf]
            if own:
                _front_row(y, R, wts, gauss_scale, first, table, alphas, a_scale, abar, abar_scale, by_float,
                           FR, FA, FP_ADDR, FP, FLAM, FL, FS, FF, L, X, Lc, S_on, S_off,
                           oI, oL, oP, oY, fr_on, fr_off, cnt, rows)
                if out_fon.shape[0] > 0:
                    out_fon[t, y] = fr_on
                if out_foff.shape[0] > 0:
                    out_foff[t, y] = fr_off
            else:
                _front_row(y, R, wts, gauss_scale, first, table, alphas, a_scale, abar, abar_scale, by_float,
                           FR, FA, FP_ADDR, FP, FLAM, FL, FS, FF, L, X, Lc, S_on, S_off,
                           empty, empty, empty, empty, fr_on, fr_off, halo_cnt, rows)
            if li_scale != 1:
                continue
            while nxt < y1 and min(nxt + 2, h - 1) <= y:  # row nxt's inhibition reads rows to nxt + 2
                g_on_r = out_gon[t, nxt] if out_gon.shape[0] > 0 else g_scr[0, 0]
                g_off_r = out_goff[t, nxt] if out_goff.shape[0] > 0 else g_scr[1, 0]
                o_r = out_out[t, nxt] if out_out.shape[0] > 0 else o_scr[0]
                cnt[_LI] += _ring_5x5_row(f_on, nxt, h, li_centre, li_ring, FF, FLI, v35, g_on_r)
                cnt[_LI] += _ring_5x5_row(f_off, nxt, h, li_centre, li_ring, FF, FLI, v35, g_off_r)
                n_state_r, n_out_r = _lobula_row(g_on_r, g_off_r, first, polarity, alphas[5], a_scale, FLI, FD, FO,
                                                 D_on[nxt], D_off[nxt], o_r)
                cnt[_LOBULA] += n_state_r
                cnt[_OUTPUT] += n_out_r
                nxt += 1
        if li_scale == 1:
            continue
        g_on = out_gon[t] if out_gon.shape[0] > 0 else g_scr[0]
        g_off = out_goff[t] if out_goff.shape[0] > 0 else g_scr[1]
        o = out_out[t] if out_out.shape[0] > 0 else o_scr
        cnt[_LI] += _li_rows(f_on, li_scale, li_centre, li_ring, FF, FLI, g_on, y0, y1, hs, B)
        cnt[_LI] += _li_rows(f_off, li_scale, li_centre, li_ring, FF, FLI, g_off, y0, y1, hs, B)
        n_state, n_out = lobula(g_on, g_off, first, polarity, alphas[5], a_scale, FLI, FD, FO,
                                D_on, D_off, o, y0, y1)
        cnt[_LOBULA] += n_state
        cnt[_OUTPUT] += n_out
    if not in_place:
        state[0:5, y0:y1] = front[:, y0:y1]


@numba.njit(cache=True, parallel=True)
def _estmd_kernel(bands, frames, t0, k, wts, gauss_scale, table, alphas, a_scale, abar, abar_scale, by_float,
                  polarity, li_scale, li_centre, li_ring,
                  FR, FA, FP_ADDR, FP, FLAM, FL, FS, FF, FLI, FD, FO,
                  state_in, state, out_I, out_L, out_P, out_Y, out_fon, out_foff, out_gon, out_goff, out_out,
                  counts, hs, B, R, front, f_pl, g_scr, o_scr, rows, v35):
    """Frames ``t0 .. t0 + T - 1`` of a clip; ``state`` (:data:`STATE_WORDS`) is carried in place.

    The row ``bands`` (:func:`fixedpoint.bands.row_bands`) run in parallel (``numba.prange``),
    each over every frame (:func:`_estmd_band`), so the threads meet once per call. An output
    array with ``T`` frames is filled; one with 0 frames is not kept. Every band starts from the
    words of ``state_in`` (a copy of ``state``; with one band ``state`` itself, worked in place)
    and writes its own rows into ``state``. ``hs``, ``B`` and the scratch after ``counts``: one
    per band (:func:`_estmd_band`).
    """
    nb = bands.shape[0]
    cb = np.zeros((nb, counts.shape[0]), np.int64)
    for b in numba.prange(nb):
        _estmd_band(bands[b], nb == 1, frames, t0, k, wts, gauss_scale, table, alphas, a_scale, abar, abar_scale, by_float,
                    polarity, li_scale, li_centre, li_ring,
                    FR, FA, FP_ADDR, FP, FLAM, FL, FS, FF, FLI, FD, FO,
                    state_in, state, out_I, out_L, out_P, out_Y, out_fon, out_foff, out_gon, out_goff, out_out,
                    cb[b], hs[b], B[b], R[b], front[b], f_pl[b], g_scr[b], o_scr[b], rows[b], v35[b])
    for b in range(nb):
        for j in range(counts.shape[0]):
            counts[j] += cb[b, j]


# --- public entry point ------------------------------------------------------------------------

def estmd(frames_u8, config=None, outputs=None, *, bands=None):
    """Run the bit-exact integer ESTMD on a uint8 clip.

    Parameters
    ----------
    frames_u8 : ndarray of uint8, shape (T, H, W)
        Grey levels, at least two frames. Floats and other integer types are refused: the
        integer model starts from the same 8-bit pixels as the hardware.
    config : ESTMDConfig, optional
        Float parameters and stage formats; ``ESTMDConfig.default()`` when None.
    outputs : iterable of str, optional
        The arrays to return (:data:`OUTPUTS`; default all). The others are not kept, which
        saves their memory and time (``emdfx run`` keeps only what it saves); the words and the
        overflow counts are the same.
    bands : int, optional
        Row bands run in parallel (:mod:`fixedpoint.bands`); default ``numba.get_num_threads()``.
        Any number gives the same words and counts.

    Returns
    -------
    IntResult
        ``(T, H // k, W // k)`` arrays ``photoreceptor, lmc, f_on, f_off, li_on, li_off,
        output`` (the golden names) plus ``retina`` (``I``) and ``adapt`` (``L``); ``formats``
        maps each to its stage format (``f_* -> fdsr``, ``li_* -> li``, ``adapt -> adapt_state``),
        so ``to_float()`` is in golden units; ``overflow`` counts per stage (:data:`COUNTERS`).
        ``output`` in its format's type (:attr:`fixedpoint.formats.Format.dtype`: int64 for
        the default 34-bit words), the other arrays in one type exact for all their formats
        (:func:`fixedpoint.formats.words_dtype`: int32 unless a format is wider).

    Raises
    ------
    InputError
        Not a uint8 (T, H, W) clip of at least two frames, or frames smaller than one receptor.
    ParameterError
        ``config`` is not an ESTMDConfig (a velocity lateral inhibition is refused by the config),
        or an unknown name in ``outputs``.
    """
    return ESTMDStepper(config, outputs, bands=bands).process(check_clip(frames_u8, allow_float=False))


class ESTMDStepper:
    """The integer ESTMD over a clip given in chunks of frames, with its state words carried.

    ``process(chunk)`` returns an :class:`IntResult` of the chunk's frames (its ``overflow`` the
    chunk's counts; :attr:`overflow` holds the running totals). Concatenated along axis 0, the
    chunks' arrays are bit for bit those of :func:`estmd` on the whole clip, for any chunk
    boundaries: the kernel keeps the per-pixel state words (:data:`STATE_WORDS`) in an array
    that lives here between calls, and loads them (``first``) only on frame 0 of the clip.

    Parameters
    ----------
    config : ESTMDConfig, optional
    outputs : iterable of str, optional
        The arrays each result holds (:data:`OUTPUTS`; default all), as :func:`estmd`.
    bands : int, optional
        Row bands run in parallel, as :func:`estmd` (default: the numba thread count at each call).

    Attributes
    ----------
    lag : int
        0 (no frame held back; :meth:`flush` returns an empty result).
    frames_in, frames_out : int
    overflow : dict
        Overflow counts per stage (:data:`COUNTERS`) over every frame so far.
    """

    lag = 0

    def __init__(self, config=None, outputs=None, *, bands=None):
        if config is None:
            config = ESTMDConfig.default()
        self.bands = bands
        if not isinstance(config, ESTMDConfig):
            raise ParameterError(f"config must be an ESTMDConfig, got {type(config).__name__}")
        self.config = config
        self.outputs = select_outputs(outputs, OUTPUTS, "ESTMD")
        # The photoreceptor division in a double is exact while its numerator is below 2**53.
        self._by_float = (int(config.power_table.max()) << config.formats["photoreceptor"].scale) < (1 << 53)
        # The power table in int32 when its words fit (every default: u0.18): half the cache lines
        # of its scalar lookups.
        table32 = config.power_table.astype(np.int32)
        self._table = table32 if np.array_equal(table32, config.power_table) else config.power_table
        self.frames_in = 0
        self.frames_out = 0
        self.overflow = dict.fromkeys(COUNTERS, 0)
        self._state = None
        self._shape = None
        self._scratch_key = self._scratch_arrays = None
        fm = config.formats
        al = config.alphas
        self._alphas = tuple(np.int64(al[n]) for n in ("a_adapt", "a_delay", "a_lmc", "a_fast", "a_slow", "a_lobula"))
        self._dtype = words_dtype(fm[OUTPUT_FORMATS[n]] for n in OUTPUTS if n != "output")
        self._output_dtype = fm["output"].dtype
        # The state words (and the band's private copies) in one type exact for their formats.
        self._state_dtype = words_dtype(fm[n] for n in ("adapt_state", "lamina_state", "fdsr_state", "lobula_state"))
        self._codes = [format_code(fm[s]) for s in ("retina", "adapt_state", "pow_addr", "photoreceptor",
                                                     "lamina_state", "lmc", "fdsr_state", "fdsr", "li",
                                                     "lobula_state", "output")]

    def process(self, frames_u8, last=False):
        """Take the next chunk of ``n >= 1`` uint8 frames ``(n, H, W)``; return its ``n`` output frames.

        ``frames_u8=None`` with ``last=True`` only ends the clip (an empty result).
        """
        config = self.config
        p = config.params
        k = p.subsample
        if frames_u8 is None:
            if self._shape is None:
                raise InputError("ESTMDStepper: no frame was given before the flush")
            frames = np.zeros((0,) + self._shape, np.uint8)
        else:
            frames = check_clip(frames_u8, allow_float=False, min_frames=1)
        T, H, W = frames.shape
        if self._shape is None:
            if H < k or W < k:
                raise InputError(f"frames of {H}x{W} pixels are smaller than one {k}x{k} receptor block "
                                 f"(subsample={k})")
            self._shape = (H, W)
            self._state = np.zeros((len(STATE_WORDS), H // k, W // k), self._state_dtype)
        elif (H, W) != self._shape:
            raise InputError(f"frames: chunk of {W}x{H} pixels after chunks of {self._shape[1]}x{self._shape[0]}")
        h, w = H // k, W // k
        fm = config.formats
        # Kept outputs: (T, h, w); the others not kept: no storage. The output's words in its
        # format's type, the other stages' in one type exact for all their formats.
        arrays = {n: np.empty((T if n in self.outputs else 0, h, w),
                              self._output_dtype if n == "output" else self._dtype) for n in OUTPUTS}
        counts = np.zeros(len(COUNTERS), np.int64)
        if T:
            bands = row_bands(h, self.bands or numba.get_num_threads(),
                              [li_reach(p.li_scale), (config.gauss_weights.shape[0] // 2,) * 2])
            scratch = self._scratch(len(bands), h, w)
            state_in = self._state
            if len(bands) > 1:  # every band starts from the same words (and writes its own rows)
                state_in = scratch[0]
                np.copyto(state_in, self._state)
            _estmd_kernel(bands, np.ascontiguousarray(frames), self.frames_in, k, config.gauss_weights, fm["gauss"].scale,
                          self._table, self._alphas, fm["alpha"].scale,
                          np.int64(config.constants["abar"].word), fm["abar"].scale, self._by_float,
                          _POLARITY[p.polarity], p.li_scale, _LI_CENTRE, _LI_RING, *self._codes, state_in, self._state,
                          *(arrays[n] for n in OUTPUTS), counts, *scratch[1:])
        names = self.outputs
        arrays = {n: arrays[n] for n in names}
        self.frames_in += T
        self.frames_out = self.frames_in
        chunk = dict(zip(COUNTERS, counts.tolist()))
        for name, n in chunk.items():
            self.overflow[name] += n
        formats = {n: fm[OUTPUT_FORMATS[n]] for n in names}
        return IntResult(arrays, formats, chunk, config)

    def _scratch(self, nb, h, w):
        """The kernel's working arrays for ``nb`` bands of ``h x w`` frames, kept between calls
        (fresh memory would cost a page fault per 4 KiB touched, every call): the state copy
        ``state_in`` (``nb > 1``), then ``hs, B, R, front, f_pl, g_scr, o_scr, rows, v35`` of
        :func:`_estmd_band`, one of each per band."""
        key = (nb, h, w)
        if self._scratch_key != key:
            s = self.config.params.li_scale
            k = self.config.params.subsample
            fused = s == 1  # row by row: rings and single rows (_estmd_band)
            hs, B = _li_scratch(h, w, s)
            r_dtype = np.int32 if 255 * k * k < (1 << 31) else np.int64
            self._scratch_arrays = (
                np.empty((len(STATE_WORDS), h, w) if nb > 1 else (0, 0, 0), self._state_dtype),
                np.stack([hs] * nb), np.stack([B] * nb),
                np.empty((nb, h, w), r_dtype),
                np.empty((nb, 5, h, w) if nb > 1 else (1, 5, 0, w), self._state_dtype),
                np.empty((nb, 2, F_RING if fused else h, w), self._dtype),
                np.empty((nb, 2, 1 if fused else h, w), self._dtype),
                np.empty((nb, 1 if fused else h, w), self._output_dtype),
                np.empty((nb, 6, w), np.int64),
                np.zeros((nb, 2, w + 4), np.int64),
            )
            self._scratch_key = key
        return self._scratch_arrays

    def flush(self):
        """End of the clip; nothing is held back, so the result is empty."""
        return self.process(None, last=True)
