"""Bit-exact integer ESTMD: the arithmetic of ``docs/integer-model.md`` (ESTMD section).

One streaming pass over the frames, as the hardware does it: per frame a k x k receptor
accumulator, a 3x3 (``blur_size``) retina window, per-pixel recursions with their state words
(``L``, ``X``, ``Lc``, ``S_on``, ``S_off``, ``D``), a 5x5 lateral-inhibition window, and the
lobula product. Every stage name is the golden one (``golden/estmd.py``)::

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

from golden.clip import check_clip
from golden.errors import InputError, ParameterError
from golden.estmd import LI_KERNEL

from .config import ESTMDConfig
from .formats import fit, requantize, round_shift
from .result import IntResult

__all__ = ["estmd", "COUNTERS", "OUTPUT_FORMATS", "format_code", "lp_update", "lipetz_divide"]

#: Overflow counters, in pipeline order (the stage names of ``ESTMDConfig``).
COUNTERS = ("retina", "adapt_state", "pow_addr", "photoreceptor", "lamina_state", "lmc",
            "fdsr_state", "fdsr", "li", "lobula_state", "output")
(_RETINA, _ADAPT, _ADDR, _PHOTO, _LAMINA, _LMC, _FDSR_STATE, _FDSR, _LI, _LOBULA,
 _OUTPUT) = range(len(COUNTERS))

#: Output name -> the config stage whose format its words are in.
OUTPUT_FORMATS = {
    "retina": "retina", "adapt": "adapt_state", "photoreceptor": "photoreceptor", "lmc": "lmc",
    "f_on": "fdsr", "f_off": "fdsr", "li_on": "li", "li_off": "li", "output": "output",
}

_POLARITY = {"dark": 0, "light": 1, "both": 2}

# The kernel takes the integer LI kernel apart as "centre weight c, outer ring weight r, inner
# ring 0"; check once that golden's kernel has that shape so the two can never drift apart.
_K = np.asarray(LI_KERNEL)
_LI_CENTRE = int(_K[2, 2])
_LI_RING = int(_K[0, 0])
_ring = np.full((5, 5), _LI_RING)
_ring[1:4, 1:4] = 0
_ring[2, 2] = _LI_CENTRE
if not np.array_equal(_ring, _K):
    raise ImportError("golden.estmd.LI_KERNEL is no longer 'centre c, inner ring 0, outer ring r'; "
                      "fixedpoint/estmd.py must be updated with it")
del _ring, _K


def format_code(fmt):
    """Kernel form of a format: ``(lo, hi, width, signed, wrap, scale, rounding)``, all int."""
    lo, hi, width, signed, wrap = fmt.code()
    return (int(lo), int(hi), int(width), int(signed), int(wrap), int(fmt.scale), int(fmt.round_code))


# --- scalar building blocks (each the one definition of its step) ------------------------------

@numba.njit(cache=True, inline="always")
def _fit(v, F):
    return fit(v, F[0], F[1], F[2], F[3], F[4])


@numba.njit(cache=True, inline="always")
def _q(v, from_scale, F):
    """``q_F(v, s)``: re-quantise a word of scale ``from_scale`` into format ``F``."""
    return requantize(v, from_scale - F[5], F[6], F[0], F[1], F[2], F[3], F[4])


@numba.njit(cache=True, inline="always")
def lp_update(z, x, a, a_scale, Z):
    """One lowpass step ``z + rs(a (x - z), A)`` then ``fit_Z``; ``x`` is already at Z's scale.

    Returns ``(z_new, overflowed)``.
    """
    return _fit(z + round_shift(a * (x - z), a_scale, Z[6]), Z)


@numba.njit(cache=True, inline="always")
def lipetz_divide(iu, lu, scale):
    """``floor(Iu 2**scale / (Iu + Lu))`` for ``Iu, Lu >= 0``; ``0/0`` gives one half."""
    den = iu + lu
    if den == 0:
        return np.int64(1) << (scale - 1)
    return (iu << scale) // den


# --- the streaming kernel ----------------------------------------------------------------------

@numba.njit(cache=True)
def _receptor_sampling(frame, k, R):
    h, w = R.shape
    if k == 1:
        for y in range(h):
            for x in range(w):
                R[y, x] = frame[y, x]
        return
    for y in range(h):
        for x in range(w):
            acc = np.int64(0)
            for i in range(k):
                for j in range(k):
                    acc += frame[y * k + i, x * k + j]
            R[y, x] = acc


@numba.njit(cache=True)
def _retina_blur(R, wts, gauss_scale, FR, I, counts):
    h, w = R.shape
    n = wts.shape[0]
    c = n // 2
    for y in range(h):
        for x in range(w):
            acc = np.int64(0)
            for i in range(n):
                yy = y + i - c
                if yy < 0 or yy >= h:
                    continue
                for j in range(n):
                    xx = x + j - c
                    if 0 <= xx < w:
                        acc += wts[i, j] * R[yy, xx]
            v, o = _q(acc, gauss_scale, FR)
            I[y, x] = v
            counts[_RETINA] += o


@numba.njit(cache=True)
def _fdsr(v, first, S, y, x, a_fast, a_slow, a_scale, abar, abar_scale, FL, FS, FF, counts):
    """FDSR of one channel sample ``v`` (an lmc word) at pixel (y, x); returns ``f``."""
    vs = round_shift(v, FL[5] - FS[5], FS[6])
    if first:
        s, o = _fit(vs, FS)
        S[y, x] = s
        counts[_FDSR_STATE] += o
        return np.int64(0)
    d = vs - S[y, x]
    f = np.int64(0)
    if d > 0:
        a = a_fast
        f, o = _q(abar * d, abar_scale + FS[5], FF)
        counts[_FDSR] += o
    else:
        a = a_slow
    s, o = _fit(S[y, x] + round_shift(a * d, a_scale, FS[6]), FS)
    S[y, x] = s
    counts[_FDSR_STATE] += o
    return f


@numba.njit(cache=True)
def _lateral_inhibition(f, centre, ring, FF, FLI, g, counts):
    h, w = f.shape
    for y in range(h):
        for x in range(w):
            acc = centre * f[y, x]
            ring_sum = np.int64(0)
            for i in range(-2, 3):
                yy = y + i
                if yy < 0 or yy >= h:
                    continue
                if i == -2 or i == 2:
                    for j in range(-2, 3):
                        xx = x + j
                        if 0 <= xx < w:
                            ring_sum += f[yy, xx]
                else:
                    if x - 2 >= 0:
                        ring_sum += f[yy, x - 2]
                    if x + 2 < w:
                        ring_sum += f[yy, x + 2]
            acc += ring * ring_sum
            if acc < 0:
                acc = 0
            v, o = _q(acc, FF[5], FLI)
            g[y, x] = v
            counts[_LI] += o


@numba.njit(cache=True)
def _estmd_kernel(frames, k, wts, gauss_scale, table, alphas, a_scale, abar, abar_scale,
                  polarity, li_centre, li_ring,
                  FR, FA, FP_ADDR, FP, FLAM, FL, FS, FF, FLI, FD, FO,
                  out_I, out_L, out_P, out_Y, out_fon, out_foff, out_gon, out_goff, out_out,
                  counts):
    a_adapt, a_delay, a_lmc, a_fast, a_slow, a_lobula = alphas
    T = frames.shape[0]
    h, w = out_I.shape[1], out_I.shape[2]
    R = np.empty((h, w), np.int64)
    # Per-pixel state words: what the hardware keeps in its frame-sized state memory.
    L = np.zeros((h, w), np.int64)
    X = np.zeros((h, w), np.int64)
    Lc = np.zeros((h, w), np.int64)
    S_on = np.zeros((h, w), np.int64)
    S_off = np.zeros((h, w), np.int64)
    D_on = np.zeros((h, w), np.int64)
    D_off = np.zeros((h, w), np.int64)
    for t in range(T):
        first = t == 0
        _receptor_sampling(frames[t], k, R)
        I = out_I[t]
        _retina_blur(R, wts, gauss_scale, FR, I, counts)
        for y in range(h):
            for x in range(w):
                # photoreceptor: adapt
                xl = round_shift(I[y, x], FR[5] - FA[5], FA[6])
                if first:
                    l, o = _fit(xl, FA)
                else:
                    l, o = lp_update(L[y, x], xl, a_adapt, a_scale, FA)
                L[y, x] = l
                counts[_ADAPT] += o
                out_L[t, y, x] = l
                # photoreceptor: power by table, then divide
                ai, o1 = _q(I[y, x], FR[5], FP_ADDR)
                al, o2 = _q(l, FA[5], FP_ADDR)
                counts[_ADDR] += o1 + o2
                p, o = _fit(lipetz_divide(table[ai], table[al], FP[5]), FP)
                counts[_PHOTO] += o
                out_P[t, y, x] = p
                # lamina: delay lowpass, then the LMC highpass against a slower lowpass
                xp = round_shift(p, FP[5] - FLAM[5], FLAM[6])
                if first:
                    xv, o1 = _fit(xp, FLAM)
                    lc, o2 = _fit(xv, FLAM)
                else:
                    xv, o1 = lp_update(X[y, x], xp, a_delay, a_scale, FLAM)
                    lc, o2 = lp_update(Lc[y, x], xv, a_lmc, a_scale, FLAM)
                X[y, x] = xv
                Lc[y, x] = lc
                counts[_LAMINA] += o1 + o2
                yv, o = _q(xv - lc, FLAM[5], FL)
                counts[_LMC] += o
                out_Y[t, y, x] = yv
                # medulla_split, then the FDSR of each channel
                on = yv if yv > 0 else np.int64(0)
                off, o = _fit(-yv if yv < 0 else np.int64(0), FL)
                counts[_LMC] += o
                out_fon[t, y, x] = _fdsr(on, first, S_on, y, x, a_fast, a_slow, a_scale, abar,
                                         abar_scale, FL, FS, FF, counts)
                out_foff[t, y, x] = _fdsr(off, first, S_off, y, x, a_fast, a_slow, a_scale, abar,
                                          abar_scale, FL, FS, FF, counts)
        g_on = out_gon[t]
        g_off = out_goff[t]
        _lateral_inhibition(out_fon[t], li_centre, li_ring, FF, FLI, g_on, counts)
        _lateral_inhibition(out_foff[t], li_centre, li_ring, FF, FLI, g_off, counts)
        # lobula: delay the correlated channel, multiply, re-quantise once
        prod_scale = FLI[5] + FD[5]
        for y in range(h):
            for x in range(w):
                acc = np.int64(0)
                if polarity != 1:  # dark or both: g_on * LP(g_off)
                    xd = round_shift(g_off[y, x], FLI[5] - FD[5], FD[6])
                    if first:
                        dv, o = _fit(xd, FD)
                    else:
                        dv, o = lp_update(D_off[y, x], xd, a_lobula, a_scale, FD)
                    D_off[y, x] = dv
                    counts[_LOBULA] += o
                    acc += g_on[y, x] * dv
                if polarity != 0:  # light or both: g_off * LP(g_on)
                    xd = round_shift(g_on[y, x], FLI[5] - FD[5], FD[6])
                    if first:
                        dv, o = _fit(xd, FD)
                    else:
                        dv, o = lp_update(D_on[y, x], xd, a_lobula, a_scale, FD)
                    D_on[y, x] = dv
                    counts[_LOBULA] += o
                    acc += g_off[y, x] * dv
                v, o = _q(acc, prod_scale, FO)
                out_out[t, y, x] = v
                counts[_OUTPUT] += o


# --- public entry point ------------------------------------------------------------------------

def estmd(frames_u8, config=None):
    """Run the bit-exact integer ESTMD on a uint8 clip.

    Parameters
    ----------
    frames_u8 : ndarray of uint8, shape (T, H, W)
        Grey levels, at least two frames. Floats and other integer types are refused: the
        integer model starts from the same 8-bit pixels as the hardware.
    config : ESTMDConfig, optional
        Float parameters and stage formats; ``ESTMDConfig.default()`` when None.

    Returns
    -------
    IntResult
        int64 ``(T, H // k, W // k)`` arrays ``photoreceptor, lmc, f_on, f_off, li_on, li_off,
        output`` (the golden names) plus ``retina`` (``I``) and ``adapt`` (``L``); ``formats``
        maps each to its stage format (``f_* -> fdsr``, ``li_* -> li``, ``adapt -> adapt_state``),
        so ``to_float()`` is in golden units; ``overflow`` counts per stage (:data:`COUNTERS`).

    Raises
    ------
    InputError
        Not a uint8 (T, H, W) clip of at least two frames, or frames smaller than one receptor.
    ParameterError
        ``config`` is not an ESTMDConfig (a velocity lateral inhibition is refused by the config).
    """
    if config is None:
        config = ESTMDConfig.default()
    if not isinstance(config, ESTMDConfig):
        raise ParameterError(f"config must be an ESTMDConfig, got {type(config).__name__}")
    frames = check_clip(frames_u8, allow_float=False)
    p = config.params
    k = p.subsample
    T, H, W = frames.shape
    if H < k or W < k:
        raise InputError(f"frames of {H}x{W} pixels are smaller than one {k}x{k} receptor block (subsample={k})")
    h, w = H // k, W // k
    fm = config.formats
    al = config.alphas
    alphas = tuple(np.int64(al[n]) for n in ("a_adapt", "a_delay", "a_lmc", "a_fast", "a_slow", "a_lobula"))
    names = ("retina", "adapt", "photoreceptor", "lmc", "f_on", "f_off", "li_on", "li_off", "output")
    arrays = {n: np.empty((T, h, w), np.int64) for n in names}
    counts = np.zeros(len(COUNTERS), np.int64)
    codes = [format_code(fm[s]) for s in ("retina", "adapt_state", "pow_addr", "photoreceptor",
                                            "lamina_state", "lmc", "fdsr_state", "fdsr", "li",
                                            "lobula_state", "output")]
    _estmd_kernel(np.ascontiguousarray(frames), k, config.gauss_weights, fm["gauss"].scale,
                  config.power_table, alphas, fm["alpha"].scale, np.int64(config.constants["abar"].word),
                  fm["abar"].scale, _POLARITY[p.polarity], _LI_CENTRE, _LI_RING, *codes,
                  *(arrays[n] for n in names), counts)
    formats = {n: fm[OUTPUT_FORMATS[n]] for n in names}
    return IntResult(arrays, formats, dict(zip(COUNTERS, counts.tolist())), config)
