"""Bit-exact integer pixelEMD: the streaming arithmetic of ``docs/integer-model.md``, in numba.

One pass over the frames with per-pixel state, as the hardware does it:

- the previous pixel (for ``dp``; the kernel reads it from the input clip, the hardware keeps a
  frame of it), the strong/weak bits of the frame waiting for its hysteresis decision, and a
  ring of three 3x3-dilated strong maps (frames t-1, t, t+1);
- for ``filters="fir"``, the mask history as a shift register (bit ``k`` = ``mask[t-k]``), whose
  tap sums are read from per-byte tables of tap words (a sum of the selected taps, exactly);
- for ``filters="recursive"``, the three lowpass state words ``l1, l2, l3``.

With ``neighborhood=26`` the mask of frame ``t`` needs the strong voxels of frame ``t+1``: it is
finalised when frame ``t+1`` arrives, and the last frame with an all-zero frame ``T`` (no strong
voxel after the clip). :class:`PixelEMDStepper` runs the same kernel chunk by chunk, the state
above kept between calls (:data:`STATE_BITS`, :data:`STATE_WORDS`). Every re-quantisation is
:func:`fixedpoint.formats.requantize` with the stage's format, and every fit that changes a value
is counted for its stage.

Speed: a pixel whose ``hx`` is 0 has every product, difference and root 0 (0 fits every format),
so the kernel skips that work; the results are the same as computing it. On one core at 480x270
this runs at about 40 Mpx/s of CPU time on natural motion and on full-frame noise (every pixel
moving; the square roots exact, by a corrected double root), see ``benchmarks/run_all.py``. The
frame's rows run in bands with halos (:mod:`fixedpoint.bands`), one per numba thread, each over
every frame of a call. On a short call the first touch of the fresh output arrays (104 bytes a
pixel) costs about as much as the kernel (4.1 against 2.3-2.9 CPU ms a frame on noise at
480x270); ``out=`` writes into the caller's arrays instead (reused from call to call: no page
faults), see docs/benchmarks.md.
"""

from collections import namedtuple
from typing import NamedTuple

import numba
import numpy as np

from emdfx_base.clip import check_clip
from emdfx_base.errors import InputError, ParameterError

from .bands import row_bands
from .config import PixelEMDConfig
from .formats import fit_code as _fit, isqrt, lp_step as _lp, q_code as _q, round_shift
from .result import IntResult, select_outputs

__all__ = ["pixel_emd", "PixelEMDStepper", "OUTPUTS", "OVERFLOW_STAGES", "STATE_BITS", "STATE_WORDS"]

#: Output arrays, under the golden model's names, in the order the kernel fills them.
OUTPUTS = ("mask", "hx", "gx", "yr", "yl", "yd", "yu", "dh", "dv", "ch", "cv", "c", "d")
#: Stages with an overflow counter, in the order of the kernel's counter array.
OVERFLOW_STAGES = ("lp_state", "hx", "gx", "y", "direction", "correlation", "d", "c")
_LP, _HX, _GX, _Y, _DIR, _CORR, _D, _C = range(8)
#: The kernel's per-pixel state carried between chunks: uint8 planes (strong/weak bits of frames
#: t-1, t; the 3x3-dilated strong maps of three frames; the last input frame) ...
STATE_BITS = ("sw0", "sw1", "dil0", "dil1", "dil2", "prev")
#: ... and int64 words (the FIR's mask history, the recursive lowpass states).
STATE_WORDS = ("hist", "l1", "l2", "l3")

_NEIGHBORHOOD_CODE = {26: 0, 18: 1, 8: 2}
_C_POOL_CODE = {"vector": 0, "sum": 1, "product": 2}

# A format travels into the kernels as (lo, hi, width, signed, wrap, scale, rounding).
_LO, _HI, _WIDTH, _SIGNED, _WRAP, _SCALE, _ROUND = range(7)


# The kernel's arguments under their stage names: numba takes named tuples as typed records
# (attribute access is resolved at compile time, no cost per pixel).
class _Constants(NamedTuple):
    """The config's quantised constants, as the kernel uses them."""

    t_low: np.int64          # hysteresis thresholds on |dp|
    t_high: np.int64
    nb_code: int             # _NEIGHBORHOOD_CODE
    recursive: bool          # filters == "recursive" (else the FIR)
    h_lut: np.ndarray        # FIR tap sums per history byte (_byte_tables)
    g_lut: np.ndarray
    hist_mask: np.int64      # the mask-history bits the FIR keeps
    taps_scale: int
    a_l: np.int64            # recursive lowpass coefficients (config.alphas)
    a_h: np.int64
    a_lp: np.int64
    alpha_scale: int
    shift: int               # neighbour distance of the products
    c_pool: int              # _C_POOL_CODE


#: Each stage's ``Format.kernel_code()``, one field per :data:`OVERFLOW_STAGES` entry.
_Formats = namedtuple("_Formats", OVERFLOW_STAGES)

#: The output arrays, one field per :data:`OUTPUTS` entry ((frames, H, W); the mask uint8, the
#: words int64).
_Outputs = namedtuple("_Outputs", OUTPUTS)


def _fmt(fmt):
    return fmt.kernel_code()


@numba.njit(cache=True, inline="always")
def _root(n, shift, f):
    """``fit_F(isqrt(rs(N, shift, F.rounding)))``: the pooling square root."""
    return _fit(isqrt(round_shift(n, shift, f[_ROUND])), f)


@numba.njit(cache=True)
def _strong_weak(cur, prev, first, t_low, t_high, sw, dil, tmp, d0, d1, g0, g1):
    """Stages 1-2 of an input frame ``cur`` after ``prev``: strong/weak bits into rows ``d0 ..
    d1 - 1`` of ``sw``, the 3x3-dilated strong bits into rows ``g0 .. g1 - 1`` of ``dil`` (they
    read the rows beside them: ``d0 <= g0 - 1`` unless ``g0 = 0``, and the same below)."""
    H, W = cur.shape
    for y in range(d0, d1):
        for x in range(W):
            if first:
                a = 0  # dp = 0 on frame 0
            else:
                a = abs(np.int64(cur[y, x]) - np.int64(prev[y, x]))
            s = 1 if a > t_high else 0
            w = 1 if a > t_low else 0
            sw[y, x] = s | (w << 1)
    # Separable 3x3 OR with zero padding: along the row, then across rows.
    for y in range(d0, d1):
        for x in range(W):
            v = sw[y, x] & 1
            if x > 0:
                v |= sw[y, x - 1] & 1
            if x < W - 1:
                v |= sw[y, x + 1] & 1
            tmp[y, x] = v
    for y in range(g0, g1):
        for x in range(W):
            v = tmp[y, x]
            if y > 0:
                v |= tmp[y - 1, x]
            if y < H - 1:
                v |= tmp[y + 1, x]
            dil[y, x] = v


@numba.njit(cache=True)
def _band(band, frames, t0, last, in_place, bits_in, words_in, bits, words, k, fmt, out, ovf):
    """One row band (:func:`fixedpoint.bands.row_bands`: ``y0, y1, g0, g1, d0, d1``) over every frame.

    The band computes the strong/weak bits on rows ``d0 .. d1 - 1``, the mask and the filters on
    rows ``g0 .. g1 - 1`` (its own and the neighbour shift's halo, their state in private planes
    loaded from ``bits_in``, ``words_in``), the products and the pooling on its own rows ``y0 ..
    y1 - 1``; it writes its own rows' outputs, state (into ``bits``, ``words``) and counts
    (``ovf``). Private planes are full-frame sized, indexed by frame row; ``in_place`` (the one
    band of the frame): the state planes themselves, no copy.
    """
    y0, y1, g0, g1, d0, d1 = band[0], band[1], band[2], band[3], band[4], band[5]
    T, H, W = frames.shape
    # Local names for the loops below (one read of each record field).
    t_low, t_high, nb_code, recursive = k.t_low, k.t_high, k.nb_code, k.recursive
    h_lut, g_lut, hist_mask, taps_scale = k.h_lut, k.g_lut, k.hist_mask, k.taps_scale
    a_l, a_h, a_lp, alpha_scale, shift, c_pool = k.a_l, k.a_h, k.a_lp, k.alpha_scale, k.shift, k.c_pool
    f_lp, f_hx, f_gx, f_y = fmt.lp_state, fmt.hx, fmt.gx, fmt.y
    f_dir, f_corr, f_d, f_c = fmt.direction, fmt.correlation, fmt.d, fmt.c
    mask_o, hx_o, gx_o = out.mask, out.hx, out.gx
    yr_o, yl_o, yd_o, yu_o, dh_o, dv_o = out.yr, out.yl, out.yd, out.yu, out.dh, out.dv
    ch_o, cv_o, c_o, d_o = out.ch, out.cv, out.c, out.d
    lag = 1 if nb_code == 0 else 0  # 26: output frame t is decided when input frame t+1 arrives
    if in_place:
        own_bits = bits  # planes 0 .. 4 (5, the last frame, is written after every band)
        own_words = words
    else:
        own_bits = np.empty((5, H, W), np.uint8)
        own_bits[:, d0:d1] = bits_in[0:5, d0:d1]
        own_words = np.empty((4, H, W), np.int64)
        own_words[:, g0:g1] = words_in[:, g0:g1]
    sw = own_bits[0:2]  # bit 0 strong, bit 1 weak; slot = frame & 1
    dil = own_bits[2:5]  # 3x3-dilated strong; slot = frame % 3
    prev = bits_in[5]   # the last input frame (for dp)
    tmp = np.empty((H, W), np.uint8)
    hist = own_words[0]  # FIR: bit k = mask[t-k]
    l1 = own_words[1]    # recursive states
    l2 = own_words[2]
    l3 = own_words[3]
    # Outputs not kept write one row of scratch (of the kept arrays' types): written, never read
    # back, never returned (fresh pages cost a fault each, the main cost of a short call).
    m_scr = np.empty(W, mask_o.dtype)
    w_scr = np.empty(W, hx_o.dtype)
    hx_b = np.empty((H, W), np.int64)  # this frame's hx, gx on rows g0 .. g1 - 1
    gx_b = np.empty((H, W), np.int64)
    out0 = max(t0 - lag, 0)
    n_h, n_g = h_lut.shape[0], g_lut.shape[0]
    lp_s, hx_s, gx_s = f_lp[_SCALE], f_hx[_SCALE], f_gx[_SCALE]
    prod_s = hx_s + gx_s
    y_s = f_y[_SCALE]
    d_shift = 2 * f_dir[_SCALE] - 2 * f_d[_SCALE]
    corr_s = f_corr[_SCALE]
    c_shift = 2 * corr_s - 2 * f_c[_SCALE]
    n_lp = n_hx = n_gx = n_y = n_dir = n_corr = n_d = n_c = 0

    for i in range(T + (lag if last else 0)):
        t = t0 + i
        if i < T:
            _strong_weak(frames[i], frames[i - 1] if i > 0 else prev, t == 0, t_low, t_high,
                         sw[t & 1], dil[t % 3], tmp, d0, d1, g0, g1)
        else:
            dil[t % 3, g0:g1, :] = 0  # the frame after the clip: no strong voxel
        tau = t - lag  # the output frame decided now
        if tau < 0:
            continue
        r = tau - out0  # its output row
        keep_m, keep_hx, keep_gx = mask_o.shape[0] > 0, hx_o.shape[0] > 0, gx_o.shape[0] > 0
        swf = sw[tau & 1]
        d_now = dil[tau % 3]
        d_prev = dil[(tau - 1) % 3]
        d_next = dil[(tau + 1) % 3]
        use_prev = nb_code <= 1 and tau >= 1
        use_next = nb_code == 0

        # -- hysteresis and the temporal filters ----------------------------------------------
        for y in range(g0, g1):
            own = y0 <= y < y1
            mask_r = mask_o[r, y] if (own and keep_m) else m_scr
            r_lp = r_hx = r_gx = 0  # this row's counters
            for x in range(W):
                code = swf[y, x]
                win = d_now[y, x]
                if use_prev:
                    win |= d_prev[y, x]
                if use_next:
                    win |= d_next[y, x]
                m = 1 if ((code & 1) != 0 or ((code & 2) != 0 and win != 0)) else 0
                mask_r[x] = m
                if not recursive:
                    hist[y, x] = ((hist[y, x] << 1) | m) & hist_mask  # the tap sums: below
                else:
                    xin = np.int64(m) << lp_s  # the mask at the state's scale
                    if tau == 0:  # load: y[0] = x[0]
                        z1, o = _fit(xin, f_lp)
                        r_lp += o
                        z2, o = _fit(z1, f_lp)
                        r_lp += o
                        z3, o = _fit(z2, f_lp)
                        r_lp += o
                    else:
                        z1, o = _lp(l1[y, x], xin, a_l, alpha_scale, f_lp)
                        r_lp += o
                        z2, o = _lp(l2[y, x], z1, a_h, alpha_scale, f_lp)
                        r_lp += o
                        z3, o = _lp(l3[y, x], z2, a_lp, alpha_scale, f_lp)
                        r_lp += o
                    l1[y, x] = z1
                    l2[y, x] = z2
                    l3[y, x] = z3
                    hv, o = _q(z2, lp_s, f_hx)
                    r_hx += o
                    gv, o = _q(z3, lp_s, f_gx)
                    r_gx += o
                    hx_b[y, x] = hv
                    gx_b[y, x] = gv
            if not recursive:
                # FIR: the tap sums by byte tables in a scalar loop (a loop with an exit is not
                # vectorised; scalar loads beat AVX-512 gathers ~4x), then re-quantised
                for x in range(W):
                    h = hist[y, x]
                    if h < 0:
                        break  # never (the history is masked to at most 62 bits)
                    acc_h = np.int64(0)
                    for j in range(n_h):
                        acc_h += h_lut[j, (h >> (8 * j)) & 255]
                    acc_g = np.int64(0)
                    for j in range(n_g):
                        acc_g += g_lut[j, (h >> (8 * j)) & 255]
                    hx_b[y, x] = acc_h
                    gx_b[y, x] = acc_g
                for x in range(W):
                    hv, o = _q(hx_b[y, x], taps_scale, f_hx)
                    r_hx += o
                    gv, o = _q(gx_b[y, x], taps_scale, f_gx)
                    r_gx += o
                    hx_b[y, x] = hv
                    gx_b[y, x] = gv
            if own:
                if keep_hx:
                    hx_o[r, y] = hx_b[y]
                if keep_gx:
                    gx_o[r, y] = gx_b[y]
                n_lp += r_lp
                n_hx += r_hx
                n_gx += r_gx

        # -- neighbour shift, products, pooling (own rows) ------------------------------------
        for y in range(y0, y1):
            # this row of each output: the kept array's, or the scratch row
            yr_r = yr_o[r, y] if yr_o.shape[0] > 0 else w_scr
            yl_r = yl_o[r, y] if yl_o.shape[0] > 0 else w_scr
            yd_r = yd_o[r, y] if yd_o.shape[0] > 0 else w_scr
            yu_r = yu_o[r, y] if yu_o.shape[0] > 0 else w_scr
            dh_r = dh_o[r, y] if dh_o.shape[0] > 0 else w_scr
            dv_r = dv_o[r, y] if dv_o.shape[0] > 0 else w_scr
            ch_r = ch_o[r, y] if ch_o.shape[0] > 0 else w_scr
            cv_r = cv_o[r, y] if cv_o.shape[0] > 0 else w_scr
            c_r = c_o[r, y] if c_o.shape[0] > 0 else w_scr
            d_r = d_o[r, y] if d_o.shape[0] > 0 else w_scr
            for x in range(W):
                hv = hx_b[y, x]
                if hv == 0:  # every product is 0 and 0 fits every format
                    yr_r[x] = 0
                    yl_r[x] = 0
                    yd_r[x] = 0
                    yu_r[x] = 0
                    dh_r[x] = 0
                    dv_r[x] = 0
                    ch_r[x] = 0
                    cv_r[x] = 0
                    c_r[x] = 0
                    d_r[x] = 0
                    continue
                g_r = gx_b[y, x - shift] if x - shift >= 0 else 0      # for yr: gx[y, x-s]
                g_l = gx_b[y, x + shift] if x + shift < W else 0       # for yl: gx[y, x+s]
                g_d = gx_b[y - shift, x] if y - shift >= 0 else 0      # for yd: gx[y-s, x]
                g_u = gx_b[y + shift, x] if y + shift < H else 0       # for yu: gx[y+s, x]
                yr, o = _q(hv * g_r, prod_s, f_y)
                n_y += o
                yl, o = _q(hv * g_l, prod_s, f_y)
                n_y += o
                yd, o = _q(hv * g_d, prod_s, f_y)
                n_y += o
                yu, o = _q(hv * g_u, prod_s, f_y)
                n_y += o
                dh, o = _q(yr - yl, y_s, f_dir)
                n_dir += o
                dv, o = _q(yd - yu, y_s, f_dir)
                n_dir += o
                ch, o = _q(yl * yr, 2 * y_s, f_corr)
                n_corr += o
                cv, o = _q(yu * yd, 2 * y_s, f_corr)
                n_corr += o
                dd, o = _root(dh * dh + dv * dv, d_shift, f_d)
                n_d += o
                if c_pool == 0:
                    cc, o = _root(ch * ch + cv * cv, c_shift, f_c)
                elif c_pool == 1:
                    cc, o = _q(ch + cv, corr_s, f_c)
                else:
                    cc, o = _q(ch * cv, 2 * corr_s, f_c)
                n_c += o
                yr_r[x] = yr
                yl_r[x] = yl
                yd_r[x] = yd
                yu_r[x] = yu
                dh_r[x] = dh
                dv_r[x] = dv
                ch_r[x] = ch
                cv_r[x] = cv
                c_r[x] = cc
                d_r[x] = dd

    if not in_place:
        bits[0:5, y0:y1] = own_bits[0:5, y0:y1]
        words[:, y0:y1] = own_words[:, y0:y1]
    for j, n in enumerate((n_lp, n_hx, n_gx, n_y, n_dir, n_corr, n_d, n_c)):
        ovf[j] += n


@numba.njit(cache=True, parallel=True)
def _kernel(bands, frames, t0, last, bits, words, k, fmt, out, ovf):
    """Input frames ``t0 .. t0 + T - 1`` of a clip (``last``: and its end); the state is carried
    in place in ``bits`` (:data:`STATE_BITS`) and ``words`` (:data:`STATE_WORDS`). ``k``: the
    constants (:class:`_Constants`), ``fmt``: the stage formats (:class:`_Formats`), ``out``: the
    output arrays (:data:`_Outputs`; one with 0 frames is not kept), ``ovf``: the counters (:data:`OVERFLOW_STAGES`). Output row
    0 is output frame ``max(t0 - lag, 0)``. The row ``bands`` (:func:`fixedpoint.bands.row_bands`)
    run in parallel (``numba.prange``), each over every frame (:func:`_band`), so the threads meet
    once per call; any number of bands gives the same words and counts."""
    T = frames.shape[0]
    nb = bands.shape[0]
    in_place = nb == 1  # one band: it reads and writes the state planes themselves
    # every band starts from the same state (and writes its own rows)
    bits_in = bits if in_place else bits.copy()
    words_in = words if in_place else words.copy()
    cb = np.zeros((nb, ovf.shape[0]), np.int64)
    # numba's parallel loop takes no record of tuples: the records go in field by field.
    t_low, t_high, nb_code, recursive, h_lut, g_lut, hist_mask, taps_scale = k[0:8]
    a_l, a_h, a_lp, alpha_scale, shift, c_pool = k[8:14]
    f_lp, f_hx, f_gx, f_y, f_dir, f_corr, f_d, f_c = fmt
    mask, hx, gx, yr, yl, yd, yu, dh, dv, ch, cv, c, d = out
    for b in numba.prange(nb):
        _band(bands[b], frames, t0, last, in_place, bits_in, words_in, bits, words,
              _Constants(t_low, t_high, nb_code, recursive, h_lut, g_lut, hist_mask, taps_scale,
                         a_l, a_h, a_lp, alpha_scale, shift, c_pool),
              _Formats(f_lp, f_hx, f_gx, f_y, f_dir, f_corr, f_d, f_c),
              _Outputs(mask, hx, gx, yr, yl, yd, yu, dh, dv, ch, cv, c, d), cb[b])
    if T:
        bits[5] = frames[T - 1]
    for b in range(nb):
        for j in range(ovf.shape[0]):
            ovf[j] += cb[b, j]


def _byte_tables(taps, n_bytes):
    """``lut[j, b]`` = sum of the tap words ``taps[8 j + i]`` whose bit ``i`` is set in byte ``b``.

    Summing ``lut[j, (hist >> 8 j) & 255]`` over ``j`` is exactly ``sum_k taps[k] * mask[t-k]``.
    """
    padded = np.zeros(8 * n_bytes, dtype=np.int64)
    padded[:len(taps)] = taps
    bits = (np.arange(256)[:, None] >> np.arange(8)[None, :]) & 1  # (256, 8)
    return np.ascontiguousarray(np.stack([bits @ padded[8 * j:8 * j + 8] for j in range(n_bytes)]))


def pixel_emd(frames_u8, config=None, outputs=None, *, bands=None, out=None):
    """Run the bit-exact integer pixelEMD on a uint8 clip.

    Parameters
    ----------
    frames_u8 : ndarray, uint8, (T, H, W)
        Grey levels; anything else (float, int16, NaN, wrong ndim) is refused with
        :class:`emdfx_base.errors.InputError`.
    config : PixelEMDConfig, optional
        Float parameters and stage formats; ``PixelEMDConfig.default()`` when omitted.
    outputs : iterable of str, optional
        The arrays to return (:data:`OUTPUTS`; default all). The others are not kept, which
        saves their memory and time; the words and the overflow counts are the same.
    bands : int, optional
        Row bands run in parallel (:mod:`fixedpoint.bands`); default ``numba.get_num_threads()``.
        Any number gives the same words and counts.
    out : dict of str to ndarray, optional
        Arrays to write the outputs into, one per kept output (see
        :meth:`PixelEMDStepper.process`); the result holds them. Without it the outputs are fresh
        arrays.

    Returns
    -------
    IntResult
        ``(T, H, W)`` arrays: ``mask`` (0/1, uint8) and ``hx, gx, yr, yl, yd, yu, dh, dv, ch, cv, c, d``
        in their formats (``formats[name]``, int64), and overflow counts per stage.
    """
    return PixelEMDStepper(config, outputs, bands=bands).process(check_clip(frames_u8, allow_float=False), last=True,
                                                                 out=out)


class PixelEMDStepper:
    """The integer pixelEMD over a clip given in chunks of frames, with its state carried.

    ``process(chunk)`` returns an :class:`IntResult` of the output frames completed by the chunk
    (its ``overflow`` the chunk's counts; :attr:`overflow` the running totals). Concatenated
    along axis 0, with :meth:`flush` (or ``last=True``) at the end, the arrays are bit for bit
    those of :func:`pixel_emd` on the whole clip, for any chunk boundaries: the kernel keeps its
    per-pixel state in two arrays that live here between calls, ``bits`` (:data:`STATE_BITS`,
    uint8) and ``words`` (:data:`STATE_WORDS`, int64).

    Parameters
    ----------
    config : PixelEMDConfig, optional
    outputs : iterable of str, optional
        The arrays each result holds (:data:`OUTPUTS`; default all), as :func:`pixel_emd`.
    bands : int, optional
        Row bands run in parallel, as :func:`pixel_emd` (default: the numba thread count at each call).

    Attributes
    ----------
    lag : int
        1 with ``neighborhood=26``: the mask of frame ``t`` needs input frame ``t + 1``, so after
        input frames ``0 .. n-1`` the outputs ``0 .. n-2`` are out, and the flush decides the
        last frame with an all-zero frame after the clip (as the whole-clip call). 0 otherwise.
    frames_in, frames_out : int
    overflow : dict
    """

    def __init__(self, config=None, outputs=None, *, bands=None):
        if config is None:
            config = PixelEMDConfig.default()
        self.bands = bands
        self.outputs = select_outputs(outputs, OUTPUTS, "pixelEMD")
        if not isinstance(config, PixelEMDConfig):
            raise ParameterError(f"config must be a PixelEMDConfig, got {type(config).__name__}")
        self.config = config
        p, f = config.params, config.formats
        self.lag = 1 if p.neighborhood == 26 else 0
        self.frames_in = 0
        self.frames_out = 0
        self.overflow = dict.fromkeys(OVERFLOW_STAGES, 0)
        self._finished = False
        self._bits = self._words = None
        t_low, t_high = config.thresholds
        H_taps, G_taps = config.taps
        recursive = p.filters == "recursive"
        # Bits of mask history the FIR reads (the config keeps it <= 62); the recursive filters keep none.
        n_hist = 0 if recursive else max(len(H_taps), len(G_taps))
        a_l, a_h, a_lp = config.alphas
        self._constants = _Constants(
            t_low=np.int64(t_low), t_high=np.int64(t_high), nb_code=_NEIGHBORHOOD_CODE[p.neighborhood],
            recursive=recursive,
            h_lut=_byte_tables(H_taps, (len(H_taps) + 7) // 8), g_lut=_byte_tables(G_taps, (len(G_taps) + 7) // 8),
            hist_mask=np.int64((1 << n_hist) - 1), taps_scale=f["taps"].scale,
            a_l=np.int64(a_l), a_h=np.int64(a_h), a_lp=np.int64(a_lp), alpha_scale=f["alpha"].scale,
            shift=p.shift, c_pool=_C_POOL_CODE[p.c_pool])
        self._kernel_formats = _Formats(*(_fmt(f[stage]) for stage in _Formats._fields))
        formats = {"mask": None, "hx": f["hx"], "gx": f["gx"], "dh": f["direction"], "dv": f["direction"],
                   "ch": f["correlation"], "cv": f["correlation"], "c": f["c"], "d": f["d"]}
        formats.update({name: f["y"] for name in ("yr", "yl", "yd", "yu")})
        self._formats = {name: formats[name] for name in OUTPUTS}
        # The words stay int64: measured, the kernel storing int32 words runs slower (7.5 against
        # 4.1 CPU ms a frame on noise at 480x270) than the fewer fresh pages save.
        self._dtype = np.dtype(np.int64)

    def process(self, frames_u8, last=False, out=None):
        """Take the next chunk of ``n >= 1`` uint8 frames ``(n, H, W)``; return the completed outputs.

        ``last=True``: the clip ends with this chunk (``frames_u8`` may then be ``None``); the
        frame held back is emitted and the stepper takes no more frames.

        ``out``: arrays to write the outputs into, ``{name: array}`` for every kept output (other
        names are ignored), each C-contiguous and writeable, of dtype ``uint8`` (``mask``) or
        ``int64``, with the frame's shape and at least as many frames as are completed (``n``
        at most; ``n - 1`` for a chunk that is not the last with ``neighborhood=26``); the result
        holds views of their first frames. Every word of those frames is written. Reusing the same
        arrays from call to call saves the first touch of fresh memory (a page fault a page),
        the larger part of a short call's time on full-frame motion; a caller that reads each
        result before the next call can pass the previous call's arrays.
        """
        if self._finished:
            raise ParameterError("this PixelEMDStepper was flushed (last=True); make a new one for another clip")
        if frames_u8 is None:
            if self._bits is None:
                raise InputError("PixelEMDStepper: no frame was given before the flush")
            frames = np.zeros((0,) + self._bits.shape[1:], np.uint8)
        else:
            frames = np.ascontiguousarray(check_clip(frames_u8, allow_float=False, min_frames=1))
        T, Hh, Ww = frames.shape
        if self._bits is None:
            self._bits = np.zeros((len(STATE_BITS), Hh, Ww), np.uint8)
            self._words = np.zeros((len(STATE_WORDS), Hh, Ww), np.int64)
        elif (Hh, Ww) != self._bits.shape[1:]:
            raise InputError(f"frames: chunk of {Ww}x{Hh} pixels after chunks of "
                             f"{self._bits.shape[2]}x{self._bits.shape[1]}")
        t0 = self.frames_in
        self.frames_in += T
        stop = self.frames_in - (0 if last else self.lag)
        n_out = max(stop - max(t0 - self.lag, 0), 0)
        arrays = self._out_arrays(out, n_out, Hh, Ww, frames)
        ovf = np.zeros(len(OVERFLOW_STAGES), dtype=np.int64)
        shift = self.config.params.shift
        bands = row_bands(Hh, self.bands or numba.get_num_threads(), [(shift, shift), (1, 1)])
        _kernel(bands, frames, t0, last, self._bits, self._words, self._constants, self._kernel_formats,
                _Outputs(**arrays), ovf)
        self.frames_out += n_out
        self._finished = last
        overflow = {stage: int(n) for stage, n in zip(OVERFLOW_STAGES, ovf)}
        for stage, n in overflow.items():
            self.overflow[stage] += n
        return IntResult({n: arrays[n] for n in self.outputs}, {n: self._formats[n] for n in self.outputs},
                         overflow, self.config)

    def _out_arrays(self, out, n_out, H, W, frames):
        """The kernel's output arrays, :data:`OUTPUTS` order, 0 frames for those not kept (the
        kernel writes every word: no zeroing; measured, fresh ``np.zeros`` arrays of which only
        the words that are not 0 are written ran slower, 8.5-16.6 against 4.4-5.3 CPU ms a frame
        on noise, the texture and the real clip)."""
        dtypes = {name: np.dtype(np.uint8) if name == "mask" else self._dtype for name in OUTPUTS}
        if out is None:
            return {name: np.empty((n_out if name in self.outputs else 0, H, W), dtypes[name]) for name in OUTPUTS}
        if not hasattr(out, "keys"):
            raise ParameterError(f"out must be a dict of output name -> array, got {type(out).__name__}")
        arrays = {}
        for name in OUTPUTS:
            if name not in self.outputs:
                arrays[name] = np.empty((0, H, W), dtypes[name])
                continue
            if name not in out:
                raise ParameterError(f"out: no array for the output {name!r} (kept: {', '.join(self.outputs)})")
            a = out[name]
            if not isinstance(a, np.ndarray) or a.dtype != dtypes[name] or a.ndim != 3 or a.shape[1:] != (H, W) \
                    or a.shape[0] < n_out or not a.flags.c_contiguous or not a.flags.writeable:
                what = (f"{a.dtype} array of shape {a.shape}" if isinstance(a, np.ndarray) else type(a).__name__)
                raise ParameterError(f"out[{name!r}]: need a writeable C-contiguous {dtypes[name]} array of shape "
                                     f"(>= {n_out}, {H}, {W}), got a {what}")
            arrays[name] = a[:n_out]
        kept = [arrays[name] for name in self.outputs] + [frames]
        for i, a in enumerate(kept[:-1]):
            for b in kept[i + 1:]:
                if np.may_share_memory(a, b):
                    raise ParameterError("out: the output arrays must not overlap each other or the frames")
        return arrays

    def flush(self):
        """End of the clip: the output frame held back (none unless ``neighborhood=26``)."""
        return self.process(None, last=True)
