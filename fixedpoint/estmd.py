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

from .config import ESTMDConfig
from .formats import fit_code, lp_step, q_code, round_shift
from .result import IntResult

__all__ = [
    "estmd", "ESTMDStepper", "COUNTERS", "STATE_WORDS", "OUTPUT_FORMATS", "format_code", "lp_update", "lipetz_divide",
    "receptor_sampling", "retina_blur", "fdsr_step", "lateral_inhibition", "lobula",
]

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
def receptor_sampling(frame, k, R):
    """``R = sum of each k x k block`` of one uint8 frame (partial blocks dropped); k = 1 copies."""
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
def retina_blur(R, wts, gauss_scale, FR, I):
    """``I = q_retina(sum w[i,j] R[y+i-c, x+j-c], gauss.scale)``, zero padding. Returns overflows."""
    h, w = R.shape
    n = wts.shape[0]
    c = n // 2
    count = 0
    for y in range(h):
        inner_y = c <= y < h - c
        for x in range(w):
            acc = np.int64(0)
            if n == 3 and inner_y and 1 <= x < w - 1:  # the default blur, unrolled
                acc = (wts[0, 0] * R[y - 1, x - 1] + wts[0, 1] * R[y - 1, x]
                       + wts[0, 2] * R[y - 1, x + 1] + wts[1, 0] * R[y, x - 1]
                       + wts[1, 1] * R[y, x] + wts[1, 2] * R[y, x + 1]
                       + wts[2, 0] * R[y + 1, x - 1] + wts[2, 1] * R[y + 1, x]
                       + wts[2, 2] * R[y + 1, x + 1])
            elif inner_y and c <= x < w - c:
                for i in range(n):
                    for j in range(n):
                        acc += wts[i, j] * R[y + i - c, x + j - c]
            else:
                for i in range(n):
                    yy = y + i - c
                    if 0 <= yy < h:
                        for j in range(n):
                            xx = x + j - c
                            if 0 <= xx < w:
                                acc += wts[i, j] * R[yy, xx]
            v, o = _q(acc, gauss_scale, FR)
            I[y, x] = v
            count += o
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


@numba.njit(cache=True)
def _temporal(I, first, table, alphas, a_scale, abar, abar_scale, FR, FA, FP_ADDR, FP, FLAM, FL, FS, FF,
              L, X, Lc, S_on, S_off, out_L, out_P, out_Y, f_on, f_off, counts):
    """Per-pixel stages of one frame, photoreceptor to FDSR, updating the state words in place.

    Each row goes through three loops (adapt and table, divide, lamina to FDSR) so that the
    divider runs on a whole row at once.
    """
    a_adapt, a_delay, a_lmc, a_fast, a_slow, a_lobula = alphas
    h, w = I.shape
    iu = np.empty(w, np.int64)
    lu = np.empty(w, np.int64)
    q = np.empty(w, np.int64)
    rem = np.empty(w, np.int64)
    den = np.empty(w, np.int64)
    n_adapt = n_addr = n_photo = n_lamina = n_lmc = n_state = n_f = 0
    for y in range(h):
        for x in range(w):
            # photoreceptor: adapt, then the power by table
            xl = round_shift(I[y, x], FR[5] - FA[5], FA[6])
            if first:
                l, o = _fit(xl, FA)
            else:
                l, o = lp_update(L[y, x], xl, a_adapt, a_scale, FA)
            L[y, x] = l
            out_L[y, x] = l
            n_adapt += o
            ai, o1 = _q(I[y, x], FR[5], FP_ADDR)
            al, o2 = _q(l, FA[5], FP_ADDR)
            n_addr += o1 + o2
            iu[x] = table[ai]
            lu[x] = table[al]
        # photoreceptor: divide
        _lipetz_divide_row(iu, lu, FP[5], q, rem, den)
        for x in range(w):
            p, o = _fit(q[x], FP)
            out_P[y, x] = p
            n_photo += o
        for x in range(w):
            # lamina: delay lowpass, then the LMC highpass against a slower lowpass of it
            xp = round_shift(out_P[y, x], FP[5] - FLAM[5], FLAM[6])
            if first:
                xv, o1 = _fit(xp, FLAM)
                lc, o2 = _fit(xv, FLAM)
            else:
                xv, o1 = lp_update(X[y, x], xp, a_delay, a_scale, FLAM)
                lc, o2 = lp_update(Lc[y, x], xv, a_lmc, a_scale, FLAM)
            X[y, x] = xv
            Lc[y, x] = lc
            n_lamina += o1 + o2
            yv, o = _q(xv - lc, FLAM[5], FL)
            out_Y[y, x] = yv
            n_lmc += o
            # medulla_split, then the FDSR of each channel
            on = yv if yv > 0 else np.int64(0)
            off, o = _fit(-yv if yv < 0 else np.int64(0), FL)
            n_lmc += o
            f, s, o1, o2 = fdsr_step(on, first, S_on[y, x], a_fast, a_slow, a_scale, abar, abar_scale,
                                     FL, FS, FF)
            f_on[y, x] = f
            S_on[y, x] = s
            n_state += o1
            n_f += o2
            f, s, o1, o2 = fdsr_step(off, first, S_off[y, x], a_fast, a_slow, a_scale, abar, abar_scale,
                                     FL, FS, FF)
            f_off[y, x] = f
            S_off[y, x] = s
            n_state += o1
            n_f += o2
    counts[_ADAPT] += n_adapt
    counts[_ADDR] += n_addr
    counts[_PHOTO] += n_photo
    counts[_LAMINA] += n_lamina
    counts[_LMC] += n_lmc
    counts[_FDSR_STATE] += n_state
    counts[_FDSR] += n_f


@numba.njit(cache=True, inline="always")
def _li_word(centre_sum, ring_sum, centre, ring, FF, FLI):
    """``q_li(max(centre centre_sum + ring ring_sum, 0), fdsr.scale)`` and its overflow."""
    acc = centre * centre_sum + ring * ring_sum
    if acc < 0:
        acc = 0
    return _q(acc, FF[5], FLI)


@numba.njit(cache=True)
def _ring_5x5(f, centre, ring, FF, FLI, g):
    """:func:`lateral_inhibition` at ``s = 1``: the 5x5 kernel directly. Returns overflows."""
    h, w = f.shape
    count = 0
    for y in range(h):
        inner_y = 2 <= y < h - 2
        for x in range(w):
            ring_sum = np.int64(0)
            if inner_y and 2 <= x < w - 2:
                for j in range(-2, 3):
                    ring_sum += f[y - 2, x + j] + f[y + 2, x + j]
                for i in range(-1, 2):
                    ring_sum += f[y + i, x - 2] + f[y + i, x + 2]
            else:
                for i in range(-2, 3):
                    yy = y + i
                    if yy < 0 or yy >= h:
                        continue
                    for j in range(-2, 3):
                        xx = x + j
                        if 0 <= xx < w and (i == -2 or i == 2 or j == -2 or j == 2):
                            ring_sum += f[yy, xx]
            v, o = _li_word(f[y, x], ring_sum, centre, ring, FF, FLI)
            g[y, x] = v
            count += o
    return count


@numba.njit(cache=True)
def _block_sums(f, s, pad):
    """``B[i, j]``: sum of the ``s x s`` block of ``f`` zero-padded by ``pad`` whose top-left
    cell is ``(i, j)`` (running sums along rows, then columns; exact in integers)."""
    h, w = f.shape
    n_c = w + 2 * pad - s + 1
    n_r = h + 2 * pad - s + 1
    hs = np.zeros((h + 2 * pad, n_c), np.int64)   # row sums of s cells; zero rows outside f
    for y in range(h):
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
    B = np.zeros((n_r, n_c), np.int64)
    for x in range(n_c):
        acc = np.int64(0)
        for i in range(h + 2 * pad):
            acc += hs[i, x]
            if i >= s:
                acc -= hs[i - s, x]
            if i >= s - 1:
                B[i - s + 1, x] = acc
    return B


@numba.njit(cache=True)
def lateral_inhibition(f, s, centre, ring, FF, FLI, g):
    """``g = q_li(max(centre B_c + ring * (sum of the 16 outer blocks B), 0), fdsr.scale)``.

    ``B`` are the ``s x s`` block sums of ``f`` (zero padding) of ``kron(LI_KERNEL, ones((s,
    s)))`` anchored at ``(5 s - 1) // 2`` (``golden.estmd.li_anchor``): the centre block of pixel
    ``(y, x)`` starts ``c = (s - 1) // 2`` cells up and left of it. ``s = 1`` is the 5x5
    kernel. Returns overflows.
    """
    if s == 1:
        return _ring_5x5(f, centre, ring, FF, FLI, g)
    h, w = f.shape
    c = (5 * s - 1) // 2 - 2 * s
    pad = 3 * s
    B = _block_sums(f, s, pad)
    count = 0
    for y in range(h):
        y0 = y + pad - c
        for x in range(w):
            x0 = x + pad - c
            ring_sum = np.int64(0)
            for bj in range(-2, 3):
                ring_sum += B[y0 - 2 * s, x0 + bj * s] + B[y0 + 2 * s, x0 + bj * s]
            for bi in range(-1, 2):
                ring_sum += B[y0 + bi * s, x0 - 2 * s] + B[y0 + bi * s, x0 + 2 * s]
            v, o = _li_word(B[y0, x0], ring_sum, centre, ring, FF, FLI)
            g[y, x] = v
            count += o
    return count


@numba.njit(cache=True, inline="always")
def _delayed(d, g, first, a_lobula, a_scale, FLI, FD):
    """One lobula delay state: ``LP(d, g)`` at the state's scale (frame 0: the load); and its overflow."""
    xd = round_shift(g, FLI[5] - FD[5], FD[6])
    if first:
        return _fit(xd, FD)
    return lp_update(d, xd, a_lobula, a_scale, FD)


@numba.njit(cache=True)
def lobula(g_on, g_off, first, polarity, a_lobula, a_scale, FLI, FD, FO, D_on, D_off, out):
    """``D = LP(D, g_delayed)``, then ``output = q_output(product(s), li.scale + lobula_state.scale)``.

    ``polarity``: 0 dark (``g_on * D_off``), 1 light (``g_off * D_on``), 2 both (their sum).
    Updates the states ``D_on``, ``D_off`` in place; returns the overflow counts
    ``(lobula_state, output)``.
    """
    h, w = g_on.shape
    prod_scale = FLI[5] + FD[5]
    n_state = n_out = 0
    for y in range(h):
        for x in range(w):
            acc = np.int64(0)
            if polarity != 1:  # dark or both: g_on * LP(g_off)
                dv, o = _delayed(D_off[y, x], g_off[y, x], first, a_lobula, a_scale, FLI, FD)
                D_off[y, x] = dv
                n_state += o
                acc += g_on[y, x] * dv
            if polarity != 0:  # light or both: g_off * LP(g_on)
                dv, o = _delayed(D_on[y, x], g_on[y, x], first, a_lobula, a_scale, FLI, FD)
                D_on[y, x] = dv
                n_state += o
                acc += g_off[y, x] * dv
            v, o = _q(acc, prod_scale, FO)
            out[y, x] = v
            n_out += o
    return n_state, n_out


#: Per-pixel state words, in the order of the kernel's state array (what the hardware keeps in
#: its frame-sized state memory).
STATE_WORDS = ("L", "X", "Lc", "S_on", "S_off", "D_on", "D_off")


@numba.njit(cache=True)
def _estmd_kernel(frames, t0, k, wts, gauss_scale, table, alphas, a_scale, abar, abar_scale,
                  polarity, li_scale, li_centre, li_ring,
                  FR, FA, FP_ADDR, FP, FLAM, FL, FS, FF, FLI, FD, FO,
                  state, out_I, out_L, out_P, out_Y, out_fon, out_foff, out_gon, out_goff, out_out,
                  counts):
    """Frames ``t0 .. t0 + T - 1`` of a clip; ``state`` (:data:`STATE_WORDS`) is carried in place."""
    T = frames.shape[0]
    h, w = out_I.shape[1], out_I.shape[2]
    R = np.empty((h, w), np.int64)
    L, X, Lc, S_on, S_off, D_on, D_off = state[0], state[1], state[2], state[3], state[4], state[5], state[6]
    for t in range(T):
        first = t0 + t == 0
        receptor_sampling(frames[t], k, R)
        counts[_RETINA] += retina_blur(R, wts, gauss_scale, FR, out_I[t])
        _temporal(out_I[t], first, table, alphas, a_scale, abar, abar_scale,
                  FR, FA, FP_ADDR, FP, FLAM, FL, FS, FF,
                  L, X, Lc, S_on, S_off, out_L[t], out_P[t], out_Y[t], out_fon[t], out_foff[t], counts)
        counts[_LI] += lateral_inhibition(out_fon[t], li_scale, li_centre, li_ring, FF, FLI, out_gon[t])
        counts[_LI] += lateral_inhibition(out_foff[t], li_scale, li_centre, li_ring, FF, FLI, out_goff[t])
        n_state, n_out = lobula(out_gon[t], out_goff[t], first, polarity, alphas[5], a_scale, FLI, FD, FO,
                                D_on, D_off, out_out[t])
        counts[_LOBULA] += n_state
        counts[_OUTPUT] += n_out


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
    return ESTMDStepper(config).process(check_clip(frames_u8, allow_float=False))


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

    Attributes
    ----------
    lag : int
        0 (no frame held back; :meth:`flush` returns an empty result).
    frames_in, frames_out : int
    overflow : dict
        Overflow counts per stage (:data:`COUNTERS`) over every frame so far.
    """

    lag = 0

    def __init__(self, config=None):
        if config is None:
            config = ESTMDConfig.default()
        if not isinstance(config, ESTMDConfig):
            raise ParameterError(f"config must be an ESTMDConfig, got {type(config).__name__}")
        self.config = config
        self.frames_in = 0
        self.frames_out = 0
        self.overflow = dict.fromkeys(COUNTERS, 0)
        self._state = None
        self._shape = None
        fm = config.formats
        al = config.alphas
        self._alphas = tuple(np.int64(al[n]) for n in ("a_adapt", "a_delay", "a_lmc", "a_fast", "a_slow", "a_lobula"))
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
            self._state = np.zeros((len(STATE_WORDS), H // k, W // k), np.int64)
        elif (H, W) != self._shape:
            raise InputError(f"frames: chunk of {W}x{H} pixels after chunks of {self._shape[1]}x{self._shape[0]}")
        h, w = H // k, W // k
        fm = config.formats
        names = ("retina", "adapt", "photoreceptor", "lmc", "f_on", "f_off", "li_on", "li_off", "output")
        arrays = {n: np.empty((T, h, w), np.int64) for n in names}
        counts = np.zeros(len(COUNTERS), np.int64)
        if T:
            _estmd_kernel(np.ascontiguousarray(frames), self.frames_in, k, config.gauss_weights, fm["gauss"].scale,
                          config.power_table, self._alphas, fm["alpha"].scale,
                          np.int64(config.constants["abar"].word), fm["abar"].scale, _POLARITY[p.polarity],
                          p.li_scale, _LI_CENTRE, _LI_RING, *self._codes, self._state,
                          *(arrays[n] for n in names), counts)
        self.frames_in += T
        self.frames_out = self.frames_in
        chunk = dict(zip(COUNTERS, counts.tolist()))
        for name, n in chunk.items():
            self.overflow[name] += n
        formats = {n: fm[OUTPUT_FORMATS[n]] for n in names}
        return IntResult(arrays, formats, chunk, config)

    def flush(self):
        """End of the clip; nothing is held back, so the result is empty."""
        return self.process(None, last=True)
