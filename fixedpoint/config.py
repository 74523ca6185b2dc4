"""Configurations of the integer models: the float parameters plus one format per stage.

A config is the single source of truth for the integer model *and* the hardware: every constant
(thresholds, FIR taps, recursion coefficients, Gaussian weights, the Lipetz power table) is
quantised here, once, from the golden parameters, and both models read it from here.

``PixelEMDConfig.default()`` / ``ESTMDConfig.default()`` give the formats the accuracy tests are
run with; ``.from_toml(path)`` / ``.from_toml_string(text)`` / ``.to_toml()`` round-trip exactly (every
TOML value is type-checked, the key and the file named); ``.replace_format(stage, **kw)``
and ``.widen(bits)`` derive variants for the bit-width studies. A format too narrow for the known
range of its stage is refused on construction with a message naming the stage.
"""

import dataclasses
import math
import os
import tomllib
from functools import cached_property
from pathlib import Path
from types import MappingProxyType

import numpy as np

import golden
from emdfx_base.errors import InputError, ParameterError
from golden.estmd import LI_CENTRE, LI_RING, LI_RING_CELLS
from emdfx_base.toml_types import check_toml_types, param_types, read_toml
from emdfx_base.toml_types import toml_value as _toml_value
from golden.lowpass import alpha as lowpass_alpha

from .formats import Format, round_up

__all__ = ["PixelEMDConfig", "ESTMDConfig", "Constant", "FORMAT_TYPES"]


@dataclasses.dataclass(frozen=True)
class Constant:
    """A quantised constant: its float value, its integer word and the format that holds it."""

    name: str
    value: float
    word: int
    format: str

    def error(self, fmt):
        """Quantisation error in golden units."""
        return self.word * fmt.lsb - self.value


class _Config:
    """Shared machinery: format table, validation, TOML round trip, derived variants."""

    PIPELINE = ""
    PARAMS = None
    STAGES = ()  # format names, in pipeline order
    DESCRIPTIONS = {}

    def _setup(self, params, formats):
        if params is None:
            params = self.PARAMS()
        if not isinstance(params, self.PARAMS):
            raise ParameterError(f"{self.PIPELINE} config: params must be {self.PARAMS.__name__}, got {type(params).__name__}")
        self._check_params(params)
        object.__setattr__(self, "params", params)
        base = self.default_formats(params)
        if formats is not None:
            unknown = set(formats) - set(self.STAGES)
            if unknown:
                raise ParameterError(f"{self.PIPELINE} config: unknown stage(s) {sorted(unknown)}; stages are {list(self.STAGES)}")
            for name, fmt in formats.items():
                if isinstance(fmt, dict):
                    fmt = Format.from_dict(fmt, name=f"stage {name!r}")
                if not isinstance(fmt, Format):
                    raise ParameterError(f"stage {name!r}: expected a Format, got {type(fmt).__name__}")
                base[name] = fmt
        object.__setattr__(self, "formats", MappingProxyType(dict(base)))
        self._validate()

    def __eq__(self, other):
        return type(self) is type(other) and self.params == other.params and dict(self.formats) == dict(other.formats)

    def __hash__(self):
        return hash((self.params, tuple(sorted(self.formats.items()))))

    def __repr__(self):
        return f"{type(self).__name__}({self.params!r}, formats={{{', '.join(f'{k}: {v.describe()}' for k, v in self.formats.items())}}})"

    def __setattr__(self, name, value):
        raise dataclasses.FrozenInstanceError(f"{type(self).__name__} is immutable; use replace_format() or replace_params()")

    def _check_params(self, params):
        pass

    # -- validation ----------------------------------------------------------------------
    def _validate(self):
        for stage, (lo, hi) in self.stage_ranges().items():
            fmt = self.formats[stage]
            if not fmt.holds(lo, hi):
                vlo, vhi = fmt.value_range()
                raise ParameterError(
                    f"stage {stage!r}: format {fmt.label()} holds [{vlo:.6g}, {vhi:.6g}] but the stage reaches "
                    f"[{lo:.6g}, {hi:.6g}]; widen its int_bits (or lower its gain)")
        self.constants  # quantise now so a constant that does not fit is refused here

    def stage_ranges(self):
        """Known range of every signal stage in golden units: ``{stage: (lo, hi)}``.

        Stages that hold only constants (taps, coefficients, weights, the power table) are not
        listed: :meth:`Format.quantize_const` refuses a constant that does not fit. The Lipetz
        table address saturates by design and is not listed either.
        """
        raise NotImplementedError

    # -- derived variants ----------------------------------------------------------------
    def replace_format(self, stage, **changes):
        """A copy with one stage's format changed (``frac_bits=..., rounding=...``)."""
        if stage not in self.formats:
            raise ParameterError(f"unknown stage {stage!r}; stages are {list(self.STAGES)}")
        formats = dict(self.formats)
        formats[stage] = dataclasses.replace(formats[stage], **changes)
        return self._derive(self.params, formats)

    def replace_params(self, **changes):
        """A copy with float parameters changed and the same formats."""
        return self._derive(dataclasses.replace(self.params, **changes), dict(self.formats))

    def widen(self, bits):
        """A copy with every stage's ``frac_bits`` changed by ``bits`` (negative narrows)."""
        formats = {k: dataclasses.replace(f, frac_bits=max(0, f.frac_bits + bits)) for k, f in self.formats.items()}
        return self._derive(self.params, formats)

    def _derive(self, params, formats):
        """Build a derived variant (subclasses pass their own options through)."""
        return type(self)(params, formats)

    # -- TOML ----------------------------------------------------------------------------
    def to_toml(self, path=None):
        """TOML text of the config (written atomically to ``path`` when given)."""
        lines = [f"# emdfx {self.PIPELINE} integer-model configuration", f'pipeline = "{self.PIPELINE}"', "", "[params]"]
        for f in dataclasses.fields(self.params):
            lines.append(f"{f.name} = {_toml_value(getattr(self.params, f.name))}")
        for stage in self.STAGES:
            lines.append("")
            lines.append(f"[formats.{stage}]")
            for k, v in self.formats[stage].to_dict().items():
                lines.append(f"{k} = {_toml_value(v)}")
        text = "\n".join(lines) + "\n"
        if path is not None:
            path = Path(path)
            tmp = path.with_name(f".{path.name}.tmp")
            tmp.write_text(text)
            tmp.replace(path)
        return text

    @classmethod
    def from_toml(cls, path):
        """Load from a TOML file.

        Parameters
        ----------
        path : str or os.PathLike
            The file (never TOML text: use :meth:`from_toml_string` for that).

        Raises
        ------
        TypeError
            When ``path`` is not a str or os.PathLike.
        InputError
            When the file cannot be read or is not valid TOML.
        ParameterError
            For an unknown key, a value of the wrong type (key, expected type and file named) or
            a value out of range.
        """
        if not isinstance(path, (str, os.PathLike)) or isinstance(path, bytes):
            raise TypeError(f"{cls.__name__}.from_toml(path): path must be a str or os.PathLike, got "
                            f"{type(path).__name__}; use from_toml_string() for TOML text")
        path = os.fspath(path)
        if isinstance(path, bytes):
            raise TypeError(f"{cls.__name__}.from_toml(path): path must be a str or os.PathLike of str, got bytes")
        return cls._from_data(read_toml(path, "config"), f"config {path}")

    @classmethod
    def from_toml_string(cls, text):
        """Load from TOML text (as :meth:`to_toml` returns it).

        Raises
        ------
        TypeError
            When ``text`` is not a str.
        InputError, ParameterError
            As :meth:`from_toml`.
        """
        if not isinstance(text, str):
            raise TypeError(f"{cls.__name__}.from_toml_string(text): text must be a str, got {type(text).__name__}"
                            + ("; use from_toml() for a file" if isinstance(text, os.PathLike) else ""))
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise InputError(f"config: not valid TOML ({exc})") from None
        return cls._from_data(data, "config")

    @classmethod
    def _from_data(cls, data, where):
        extra = set(data) - {"pipeline", "params", "formats"}
        if extra:
            raise ParameterError(f"{where}: unknown top-level key(s) {sorted(extra)}; known: pipeline, [params], [formats]")
        pipeline = data.get("pipeline", cls.PIPELINE)
        if pipeline != cls.PIPELINE:
            raise ParameterError(f"{where}: the file is for pipeline {pipeline!r}, not {cls.PIPELINE!r}")
        raw = data.get("params", {})
        if not isinstance(raw, dict):
            raise ParameterError(f"{where}: [params] must be a table")
        names = {f.name for f in dataclasses.fields(cls.PARAMS)}
        unknown = set(raw) - names
        if unknown:
            raise ParameterError(f"{where}: [params]: unknown parameter(s) {sorted(unknown)}")
        check_toml_types(raw, param_types(cls.PARAMS), f"{where}: [params]")
        try:
            params = cls.PARAMS(**raw)
        except ParameterError as exc:
            raise ParameterError(f"{where}: [params]: {exc}") from None
        except TypeError as exc:
            raise ParameterError(f"{where}: [params]: {exc}") from None
        formats = data.get("formats", {})
        if not isinstance(formats, dict):
            raise ParameterError(f"{where}: [formats] must be a table")
        unknown = set(formats) - set(cls.STAGES)
        if unknown:
            raise ParameterError(f"{where}: unknown stage(s) {sorted(unknown)} in [formats]; stages are {list(cls.STAGES)}")
        for stage, table in formats.items():
            if not isinstance(table, dict):
                raise ParameterError(f"{where}: [formats.{stage}] must be a table, got {table!r}")
            check_toml_types({k: v for k, v in table.items() if k in FORMAT_TYPES}, FORMAT_TYPES,
                             f"{where}: [formats.{stage}]")
        try:
            return cls(params, {k: Format.from_dict(v, name=f"stage {k!r}") for k, v in formats.items()})
        except ParameterError as exc:
            raise ParameterError(f"{where}: {exc}") from None

    # -- report --------------------------------------------------------------------------
    def format_rows(self):
        """Rows for ``emdfx formats``: stage, format, range, LSB in golden units."""
        ranges = self.stage_ranges()
        rows = []
        for stage in self.STAGES:
            fmt = self.formats[stage]
            lo, hi = ranges.get(stage, (None, None))
            rows.append({
                "stage": stage, "format": fmt.label(), "width": fmt.width, "rounding": fmt.rounding,
                "overflow": fmt.overflow, "gain": fmt.gain, "range": (lo, hi), "lsb": fmt.lsb,
                "what": self.DESCRIPTIONS.get(stage, ""),
            })
        return rows

    def constant_rows(self):
        rows = []
        for c in self.constants.values():
            fmt = self.formats[c.format]
            rows.append({"name": c.name, "value": c.value, "word": c.word, "format": c.format,
                         "error": c.error(fmt)})
        return rows


#: TOML types of the format keys (a float key also takes an integer).
FORMAT_TYPES = {"signed": bool, "int_bits": int, "frac_bits": int, "rounding": str, "overflow": str,
                "gain": int, "unit": float}

def _alpha_word(fmt, tau, fps, name):
    a = lowpass_alpha(tau, fps)
    return Constant(name, a, fmt.quantize_const(a, name), "alpha")


# ====================================================================================
# pixelEMD
# ====================================================================================

class PixelEMDConfig(_Config):
    """Integer pixelEMD: the streaming golden parameters plus a format per stage.

    Stages (format names), in pipeline order, with the arithmetic of ``fixedpoint.pixel_emd``:

    ``temporal_derivative``  ``dp = p[t] - p[t-1]`` exact (9-bit signed), ``dp[0] = 0``
    ``hysteresis``           ``|dp| > T``, ``T = floor(255 t)`` (no format: exact)
    ``taps``                 FIR taps H and G (constants)
    ``alpha``, ``lp_state``  recursive filters: coefficients and state words
    ``hx``, ``gx``           filter outputs (FIR: sum of the taps the mask selects)
    ``y``                    ``yr, yl, yd, yu = hx * gx[shifted]`` re-quantised
    ``direction``            ``dh = yr - yl``, ``dv = yd - yu``
    ``correlation``          ``ch = yl * yr``, ``cv = yu * yd`` re-quantised
    ``d``                    ``isqrt(dh^2 + dv^2)`` (sum re-quantised to ``2 * frac_bits(d)``)
    ``c``                    vector: ``isqrt(ch^2 + cv^2)``; sum: ``ch + cv``; product: ``ch * cv``

    Parameters
    ----------
    params : golden.PixelEMDParams, optional
        The streaming preset only (default ``PixelEMDParams.streaming()``).
    formats : dict, optional
        Stage name -> :class:`Format` (or a dict of its keys), overriding ``default_formats``.
    check_ranges : bool
        Refuse (default) a format that cannot hold its stage's worst-case range. ``False`` keeps
        it, for bit-width studies and overflow tests; derived copies (``widen``, ...) keep the
        choice, TOML does not (a loaded config is always checked). The 62-bit limit on every
        intermediate word is checked either way.
    """

    PIPELINE = "pixel-emd"
    PARAMS = golden.PixelEMDParams
    STAGES = ("taps", "alpha", "lp_state", "hx", "gx", "y", "direction", "correlation", "d", "c")
    DESCRIPTIONS = {
        "taps": "FIR tap constants H, G",
        "alpha": "recursive filter coefficients",
        "lp_state": "recursive filter state",
        "hx": "direct arm hx",
        "gx": "delayed arm gx",
        "y": "products yr yl yd yu",
        "direction": "dh, dv",
        "correlation": "ch, cv",
        "d": "direction pooling d",
        "c": "correlation pooling c",
    }

    #: Longest FIR the kernels take: the per-pixel mask history is one 62-bit shift register.
    MAX_FIR_TAPS = 62

    def __init__(self, params=None, formats=None, *, check_ranges=True):
        # check_ranges=False keeps formats narrower than their stage's worst-case range (bit-width
        # studies, overflow tests): such a run may overflow, and counts it. It is not written to
        # TOML, so a config loaded from a file (the one the hardware is built from) is always checked.
        object.__setattr__(self, "check_ranges", bool(check_ranges))
        self._setup(params, formats)

    @classmethod
    def default(cls, params=None):
        return cls(params)

    def _derive(self, params, formats):
        return type(self)(params, formats, check_ranges=self.check_ranges)

    def _validate(self):
        for stage, fmt in self.formats.items():
            if fmt.unit != 1.0:
                raise ParameterError(f"stage {stage!r}: unit must be 1 in the pixelEMD (its values are fractions "
                                     f"of full scale), got {fmt.unit!r}")
        if self.check_ranges:
            super()._validate()
        else:
            self.constants
        self._check_intermediates()

    def _check_intermediates(self):
        """Refuse formats whose intermediate words would not fit the kernels' 62 bits.

        Bounds are taken from the word ranges (not the golden ranges), so they hold for unchecked
        configs too; a left shift (a destination finer than its source) counts before the fit.
        """
        f = self.formats
        p = self.params

        def mag(fmt):
            return max(-fmt.lo, fmt.hi)

        def shifted(v, from_scale, fmt):
            return v << max(0, fmt.scale - from_scale)

        checks = []
        if p.filters == "fir":
            H, G = self.taps
            checks += [("hx", shifted(int(np.abs(H).sum()), f["taps"].scale, f["hx"])),
                       ("gx", shifted(int(np.abs(G).sum()), f["taps"].scale, f["gx"]))]
        else:
            lp = f["lp_state"]
            x = max(1 << lp.scale, mag(lp))
            checks += [("lp_state", mag(f["alpha"]) * (x + mag(lp))),
                       ("hx", shifted(mag(lp), lp.scale, f["hx"])),
                       ("gx", shifted(mag(lp), lp.scale, f["gx"]))]
        checks.append(("y", shifted(mag(f["hx"]) * mag(f["gx"]), f["hx"].scale + f["gx"].scale, f["y"])))
        y, ys = mag(f["y"]), f["y"].scale
        checks.append(("direction", shifted(2 * y, ys, f["direction"])))
        checks.append(("correlation", shifted(y * y, 2 * ys, f["correlation"])))
        dr, ds = mag(f["direction"]), f["direction"].scale
        checks.append(("d", (2 * dr * dr) << max(0, 2 * (f["d"].scale - ds))))
        cr, cs = mag(f["correlation"]), f["correlation"].scale
        checks.append(("c", {"vector": (2 * cr * cr) << max(0, 2 * (f["c"].scale - cs)),
                             "sum": shifted(2 * cr, cs, f["c"]),
                             "product": shifted(cr * cr, 2 * cs, f["c"])}[p.c_pool]))
        for stage, v in checks:
            if v >= 1 << 62:
                raise ParameterError(
                    f"stage {stage!r}: an intermediate value reaches {v.bit_length()} bits; the integer model "
                    f"keeps every intermediate within 62 bits; narrow the formats feeding this stage")

    def _check_params(self, params):
        n_fir = params.fir_length
        if params.filters == "fir" and n_fir > self.MAX_FIR_TAPS:
            raise ParameterError(
                f"FIR filters of {n_fir} taps: the integer model keeps the mask history in a "
                f"{self.MAX_FIR_TAPS}-bit word per pixel; use at most {self.MAX_FIR_TAPS} taps or filters='recursive'")
        if params.preset != "streaming":
            raise ParameterError(
                "the integer model implements the streaming preset only (the thesis preset needs whole-clip "
                "relative thresholds and 26-connected labelling); use PixelEMDParams.streaming()")
        if params.display_blur or params.histeq:
            raise ParameterError("histeq and display_blur are golden-only display options; turn them off for the integer model")

    def check_frame(self, width, height):
        """Refuse a frame size this config cannot run or build at (``shift`` against the frame;
        :func:`golden.pixel_emd.check_frame_size`). Call it before any long computation."""
        from golden.pixel_emd import check_frame_size
        check_frame_size(self.params, height, width)

    @staticmethod
    def default_formats(params):
        c_int = {"vector": 1, "sum": 2, "product": 1}[params.c_pool]
        # ch, cv are squares of y (typically 1e-4..1e-2): 8 more fraction bits keep their relative
        # precision; a product-pooled c (a fourth power) gets 8 more again.
        c_frac = 32 if params.c_pool == "product" else 24
        # A constant that rounds to 1.0 (a one-tap FIR, a very short tau) needs an integer bit.
        top_tap = max(2.0 / (params.h_len + 1), 2.0 / (params.g_len + 1))  # first tap n / S(n)
        top_alpha = max(lowpass_alpha(t, params.fps) for t in (params.tau_l, params.tau_h, params.tau_lp))
        return {
            "taps": Format(False, int(top_tap * 2 ** 16 >= 2 ** 16 - 0.5), 16),
            "alpha": Format(False, int(top_alpha * 2 ** 16 >= 2 ** 16 - 0.5), 16),
            "lp_state": Format(False, 1, 20),
            "hx": Format(False, 1, 16),
            "gx": Format(False, 1, 16),
            "y": Format(False, 1, 16),
            "direction": Format(True, 1, 16),
            "correlation": Format(False, 1, 24),
            "d": Format(False, 1, 16, rounding="floor"),
            "c": Format(False, c_int, c_frac, rounding="floor"),
        }

    # -- constants -------------------------------------------------------------------------
    @cached_property
    def constants(self):
        p = self.params
        fmt_taps, fmt_alpha = self.formats["taps"], self.formats["alpha"]
        out = {}
        # floor(255 t) makes |dp| > T select exactly the voxels |dp| / 255 > t (SPEC section 4).
        out["t_low"] = Constant("t_low", p.tl, _threshold_word(p.tl), "")
        out["t_high"] = Constant("t_high", p.th, _threshold_word(p.th), "")
        H, G = _fir_taps(p)
        for k, v in enumerate(H):
            out[f"H[{k}]"] = Constant(f"H[{k}]", float(v), fmt_taps.quantize_const(float(v), f"stage 'taps': H[{k}]"), "taps")
        for k, v in enumerate(G):
            out[f"G[{k}]"] = Constant(f"G[{k}]", float(v), fmt_taps.quantize_const(float(v), f"stage 'taps': G[{k}]"), "taps")
        for name, tau in (("a_l", p.tau_l), ("a_h", p.tau_h), ("a_lp", p.tau_lp)):
            out[name] = _alpha_word(fmt_alpha, tau, p.fps, name)
        return MappingProxyType(out)

    def constant_rows(self):
        """Rows for ``emdfx formats``. A threshold word ``T`` compares with ``|dp|`` in grey levels
        and selects exactly the voxels the golden ``|dp| / 255 > t`` does: its error is 0."""
        rows = []
        for c in self.constants.values():
            error = c.error(self.formats[c.format]) if c.format else 0.0
            rows.append({"name": c.name, "value": c.value, "word": c.word, "format": c.format or "grey levels",
                         "error": error})
        return rows

    @property
    def thresholds(self):
        """``(T_low, T_high)``: integer thresholds on ``|dp|``."""
        return self.constants["t_low"].word, self.constants["t_high"].word

    @property
    def taps(self):
        """``(H, G)`` as int64 arrays of words in the ``taps`` format."""
        c = self.constants
        H = np.array([c[f"H[{k}]"].word for k in range(self.params.h_len)], dtype=np.int64)
        n_g = self.params.g_delay + self.params.g_len
        G = np.array([c[f"G[{k}]"].word for k in range(n_g)], dtype=np.int64)
        return H, G

    @property
    def alphas(self):
        """``(a_l, a_h, a_lp)`` words in the ``alpha`` format."""
        c = self.constants
        return c["a_l"].word, c["a_h"].word, c["a_lp"].word

    def stage_ranges(self):
        p = self.params
        H, G = self.taps
        lsb = self.formats["taps"].lsb
        if p.filters == "fir":
            hx_hi, gx_hi = float(H.sum()) * lsb, float(G.sum()) * lsb
        else:
            hx_hi = gx_hi = 1.0
        y_hi = hx_hi * gx_hi
        c_hi = {"vector": math.sqrt(2) * y_hi * y_hi, "sum": 2 * y_hi * y_hi, "product": y_hi ** 4}[p.c_pool]
        return {
            "lp_state": (0.0, 1.0),
            "hx": (0.0, hx_hi),
            "gx": (0.0, gx_hi),
            "y": (0.0, y_hi),
            "direction": (-y_hi, y_hi),
            "correlation": (0.0, y_hi * y_hi),
            "d": (0.0, math.sqrt(2) * y_hi),
            "c": (0.0, c_hi),
        }


def _threshold_word(t):
    """``floor(255 t)``, computed as the largest ``n`` with ``n / 255 <= t`` in float64.

    That is the exact integer twin of the golden comparison ``|dp| / 255 > t``, including the
    thresholds where ``255 t`` is an integer up to rounding (0.2, 0.4, ...).
    """
    n = np.arange(256)
    return int(np.count_nonzero(n / 255.0 <= t)) - 1


def _fir_taps(p):
    from golden.pixel_emd import fir_taps
    return fir_taps(p)


# ====================================================================================
# ESTMD
# ====================================================================================

class ESTMDConfig(_Config):
    """Integer ESTMD: the golden parameters plus a format per stage.

    Stages (format names), in pipeline order, with the arithmetic of ``fixedpoint.estmd``:

    ``gauss``          Gaussian weights, quantised to sum exactly ``2**frac_bits``
    ``retina``         ``I``: blurred receptor sums in grey levels (``unit = 1/(255 k^2)``)
    ``alpha``          every recursion coefficient (adapt, delay, lmc, fast, slow, lobula)
    ``adapt_state``    ``L = LP(I, tau_adapt)``, grey levels
    ``pow_addr``       the Lipetz table address: ``I`` or ``L`` re-quantised (saturating)
    ``pow_data``       table words ``(a / 2**width(pow_addr))**u``
    ``photoreceptor``  ``P = floor(Iu * 2**F / (Iu + Lu))``, ``0/0 -> 1/2``
    ``lamina_state``   ``X = LP(P, tau_delay)``, ``Lc = LP(X, tau_lmc)``
    ``lmc``            ``Y = X - Lc``
    ``fdsr_state``     ``S`` per channel
    ``abar``           the constant ``1 - alpha(tau_fast)``, with the FDSR gain
    ``fdsr``           ``f = (1 - a_fast) (v - S[n-1])`` where ``v > S[n-1]``, else 0
    ``li``             ``g = max(conv2(f, K), 0)``, ``K = kron(LI_KERNEL, ones((s, s)))`` (``li_scale = s``)
    ``lobula_state``   ``D = LP(g, tau_lobula)``
    ``output``         ``g_on * D_off`` (dark), ``g_off * D_on`` (light), or their sum
    """

    PIPELINE = "estmd"
    PARAMS = golden.ESTMDParams
    STAGES = ("gauss", "retina", "alpha", "adapt_state", "pow_addr", "pow_data", "photoreceptor",
              "lamina_state", "lmc", "fdsr_state", "abar", "fdsr", "li", "lobula_state", "output")
    DESCRIPTIONS = {
        "gauss": "Gaussian weights", "retina": "blurred intensity I", "alpha": "recursion coefficients",
        "adapt_state": "adaptation state L", "pow_addr": "Lipetz table address", "pow_data": "Lipetz table I^u",
        "photoreceptor": "photoreceptor P", "lamina_state": "lamina states X, Lc", "lmc": "LMC highpass Y",
        "fdsr_state": "FDSR state S", "abar": "constant 1 - a_fast", "fdsr": "FDSR output f_on, f_off",
        "li": "lateral inhibition li_on, li_off", "lobula_state": "lobula delay D", "output": "output",
    }

    def __init__(self, params=None, formats=None):
        self._setup(params, formats)

    @classmethod
    def default(cls, params=None):
        return cls(params)

    def check_frame(self, width, height):
        """Refuse a frame size this config cannot run or build at: the hardware needs at least two
        receptors per row and one row (``subsample`` against the frame), and a scaled inhibition
        kernel (``5 li_scale`` receptors a side, ``li_scale > 1``) must fit the receptor frame (the
        thesis kernel, ``li_scale = 1``, runs at any frame size)."""
        k = self.params.subsample
        if width // k < 2 or height // k < 1:
            raise ParameterError(f"subsample={k} needs a frame at least {2 * k}x{k} pixels (2 receptors wide, "
                                 f"1 high); the frame is {width}x{height}")
        n = 5 * self.params.li_scale
        if self.params.li_scale > 1 and (width // k < n or height // k < n):
            raise ParameterError(f"li_scale={self.params.li_scale} makes a {n}x{n}-receptor inhibition kernel, larger "
                                 f"than the {width // k}x{height // k} receptors of a {width}x{height} frame at "
                                 f"subsample={k}; lower li_scale")

    @staticmethod
    def li_shift(params):
        """Power-of-two normalisation of the scaled inhibition kernel: ``2 ceil(log2 li_scale)``.

        ``g`` sums ``s**2`` cells per kernel cell, so it reaches ``s**2`` times the scale-1 range;
        the default ``li`` format lowers its gain by this many bits (``4**b >= s**2``), so its word
        keeps its width, and ``lobula_state`` and ``output`` follow. 0 at ``li_scale = 1``.
        """
        return 2 * (params.li_scale - 1).bit_length()

    def _check_params(self, params):
        if params.lateral_inhibition != "kernel":
            raise ParameterError("lateral_inhibition='velocity' is golden-only; the integer model implements the (scaled) 5x5 kernel")

    @staticmethod
    def fdsr_gain(params):
        """Stage gain of the FDSR and after: the largest ``g`` with ``(1 - a_fast) 2**g < 1``."""
        abar = _abar(params)
        return max(0, int(math.floor(-math.log2(abar)))) if abar > 0 else 0

    #: Lipetz table address width of the default formats (a 2**14-entry ROM).
    POW_ADDR_BITS = 14
    #: Largest table the config accepts: 2**20 entries, the default widened by 6 bits (at +7
    #: the lamina product would also reach 2**62).
    MAX_POW_ADDR_BITS = 20

    @staticmethod
    def default_formats(params):
        """Formats the accuracy tests run with (output SQNR >= 40 dB on the synthetic stimuli).

        The photoreceptor is the precision bottleneck: ``I`` and ``L`` read the Lipetz table at a
        14-bit address (``POW_ADDR_BITS``; 6 fraction bits of a grey level at ``subsample = 1``),
        so ``retina`` keeps those 6 bits. After it the FDSR gain ``g`` (16 at 30 fps) brings the
        tiny medulla signals into the words; ``li``, ``lobula_state`` and ``output`` carry it less
        :meth:`li_shift` (per product) with ``li_scale > 1``. Multiplier operands (widest): gauss 16 x R 8 + 2
        log2(k), alpha 24 x state difference 26, abar 24 x d 26, li 21 x lobula_state 25; the
        divider makes a 20-bit quotient from a 37-bit numerator.
        """
        k2 = params.subsample ** 2
        grey = max(1, math.ceil(math.log2(255 * k2 + 1)))  # integer bits of a receptor sum
        unit = 1.0 / (255.0 * k2)
        g = ESTMDConfig.fdsr_gain(params)
        gl = g - ESTMDConfig.li_shift(params)   # the li gain: g, less the scaled kernel's sum
        out_int = 3 if params.polarity == "both" else 2
        # A blur whose centre weight rounds to 1 (blur_size 1, tiny sigma) needs an integer bit.
        kern = _gaussian_kernel(params.blur_size, params.blur_sigma)
        gauss_int = 1 if _weights_summing_to(kern, 16).max() >= 1 << 16 else 0
        # Address: POW_ADDR_BITS wide; a wide receptor sum (k >= 8) drops LSBs by a negative gain.
        na = ESTMDConfig.POW_ADDR_BITS
        addr_frac, addr_gain = max(0, na - grey), min(0, na - grey)
        return {
            "gauss": Format(False, gauss_int, 16),
            "retina": Format(False, grey, 6, unit=unit),
            "alpha": Format(False, 0, 24),
            "adapt_state": Format(False, grey, 16, unit=unit),
            "pow_addr": Format(False, grey + addr_gain, addr_frac, rounding="half_up", gain=addr_gain, unit=unit),
            "pow_data": Format(False, 0, 18),
            "photoreceptor": Format(False, 1, 19, rounding="floor"),
            "lamina_state": Format(False, 1, 24),
            "lmc": Format(True, 1, 20),
            "fdsr_state": Format(False, 1, 24),
            "abar": Format(False, 0, 24, gain=g),
            "fdsr": Format(False, 0, 20, gain=g),
            "li": Format(False, 1, 20, gain=gl),
            "lobula_state": Format(False, 1, 24, gain=gl),
            "output": Format(False, out_int, 32, gain=2 * gl),
        }

    @cached_property
    def constants(self):
        p = self.params
        out = {}
        kern = _gaussian_kernel(p.blur_size, p.blur_sigma)
        words = _weights_summing_to(kern, self.formats["gauss"].scale)
        fmt = self.formats["gauss"]
        for idx, (v, w) in enumerate(zip(kern.ravel(), words.ravel())):
            if not (fmt.lo <= w <= fmt.hi):
                raise ParameterError(f"stage 'gauss': weight {v!r} needs word {w}, outside {fmt.label()}")
            out[f"w[{idx // p.blur_size},{idx % p.blur_size}]"] = Constant(
                f"w[{idx // p.blur_size},{idx % p.blur_size}]", float(v), int(w), "gauss")
        fa = self.formats["alpha"]
        for name, tau in (("a_adapt", p.tau_adapt), ("a_delay", p.tau_delay), ("a_lmc", p.tau_lmc),
                          ("a_fast", p.tau_fast), ("a_slow", p.tau_slow), ("a_lobula", p.tau_lobula)):
            out[name] = _alpha_word(fa, tau, p.fps, name)
        abar = _abar(p)
        out["abar"] = Constant("abar", abar, self.formats["abar"].quantize_const(abar, "abar"), "abar")
        return MappingProxyType(out)

    @property
    def gauss_weights(self):
        """Gaussian weights as an int64 ``(blur_size, blur_size)`` array summing to ``2**scale``."""
        n = self.params.blur_size
        c = self.constants
        return np.array([[c[f"w[{i},{j}]"].word for j in range(n)] for i in range(n)], dtype=np.int64)

    @property
    def alphas(self):
        """Dict of the recursion coefficient words in the ``alpha`` format."""
        return {k: self.constants[k].word for k in ("a_adapt", "a_delay", "a_lmc", "a_fast", "a_slow", "a_lobula")}

    @cached_property
    def power_table(self):
        """Lipetz table: int64 words of ``(a / 2**width)**u`` for every address ``a``."""
        addr, data = self.formats["pow_addr"], self.formats["pow_data"]
        n = 1 << addr.width
        a = np.arange(n, dtype=np.float64) / n
        values = a ** self.params.u
        if data.unit != 1.0:
            return np.array([data.quantize_const(float(v), "pow_data") if v < data.value_range()[1] else data.hi
                             for v in values], dtype=np.int64)
        # Vectorised Format.quantize_const: scaling by 2**scale is exact in float64, and so are
        # floor and the remainder, so this rounds every exact value as the Fraction path does.
        x = values * 2.0 ** data.scale
        fl = np.floor(x)
        words = fl.astype(np.int64) + round_up(x - fl, 0.5, fl, data.rounding)
        return np.minimum(words, data.hi)  # (a/n)**u above the top word reads the top word

    def _validate(self):
        fm = self.formats
        if fm["pow_addr"].signed:
            raise ParameterError("stage 'pow_addr': the table address must be unsigned")
        if fm["pow_addr"].width > self.MAX_POW_ADDR_BITS:
            raise ParameterError(
                f"stage 'pow_addr': {fm['pow_addr'].width} address bits make a table of 2**{fm['pow_addr'].width} "
                f"entries; at most {self.MAX_POW_ADDR_BITS} bits are accepted")
        if fm["photoreceptor"].scale < 1:
            raise ParameterError(
                f"stage 'photoreceptor': scale {fm['photoreceptor'].scale} < 1 cannot hold the 0/0 result 1/2; "
                "give it fraction bits")
        super()._validate()
        for name, bound in self.intermediate_bounds().items():
            if bound >= 1 << 62:
                raise ParameterError(
                    f"intermediate {name!r} of this ESTMD config reaches {bound.bit_length()} bits; the integer "
                    "model keeps every intermediate below 2**62: narrow the formats that feed it")

    def intermediate_bounds(self):
        """Largest magnitude of every intermediate the integer ESTMD forms: ``{name: int}``.

        Computed from the word ranges and the actual constant words, step by step as in
        ``docs/integer-model.md``; the config refuses any bound ``>= 2**62``.
        """
        fm = self.formats
        m = {k: max(-f.lo, f.hi) for k, f in fm.items()}

        def sh(v, n):  # magnitude bound after rs(v, n): exact left shift, or rounded right shift
            return v << -n if n <= 0 else (v >> n) + 1

        a = self.alphas
        p = self.params
        R = 255 * p.subsample ** 2
        table_max = int(self.power_table.max())
        n_prod = 2 if p.polarity == "both" else 1
        out = {}
        out["retina_sum"] = int(self.gauss_weights.sum()) * R
        out["retina_shifted"] = sh(out["retina_sum"], fm["gauss"].scale - fm["retina"].scale)
        xl = sh(m["retina"], fm["retina"].scale - fm["adapt_state"].scale)
        out["adapt_product"] = a["a_adapt"] * (xl + m["adapt_state"])
        out["pow_addr_shifted"] = max(sh(m["retina"], fm["retina"].scale - fm["pow_addr"].scale),
                                      sh(m["adapt_state"], fm["adapt_state"].scale - fm["pow_addr"].scale))
        out["divide_numerator"] = table_max << fm["photoreceptor"].scale
        xp = sh(m["photoreceptor"], fm["photoreceptor"].scale - fm["lamina_state"].scale)
        out["lamina_product"] = max(a["a_delay"] * (xp + m["lamina_state"]), a["a_lmc"] * 2 * m["lamina_state"])
        out["lmc_shifted"] = sh(2 * m["lamina_state"], fm["lamina_state"].scale - fm["lmc"].scale)
        d = sh(m["lmc"], fm["lmc"].scale - fm["fdsr_state"].scale) + m["fdsr_state"]
        abar = self.constants["abar"].word
        out["fdsr_product"] = max(abar * d, max(a["a_fast"], a["a_slow"]) * d)
        out["fdsr_shifted"] = sh(abar * d, fm["abar"].scale + fm["fdsr_state"].scale - fm["fdsr"].scale)
        s2 = p.li_scale ** 2
        li_acc = (abs(LI_CENTRE) + abs(LI_RING) * len(LI_RING_CELLS)) * s2 * m["fdsr"]  # |weights| summed
        out["li_sum"] = li_acc
        out["li_shifted"] = sh(li_acc, fm["fdsr"].scale - fm["li"].scale)
        xd = sh(m["li"], fm["li"].scale - fm["lobula_state"].scale)
        out["lobula_product"] = a["a_lobula"] * (xd + m["lobula_state"])
        out["output_product"] = n_prod * m["li"] * m["lobula_state"]
        out["output_shifted"] = sh(out["output_product"],
                                   fm["li"].scale + fm["lobula_state"].scale - fm["output"].scale)
        return out

    def stage_ranges(self):
        p = self.params
        fr = self.formats["retina"]
        grey_max = 255.0 * p.subsample ** 2 * fr.unit  # = 1.0 in golden units
        abar_q = self.constants["abar"].word * self.formats["abar"].lsb
        f_hi = abar_q  # v - S <= 1
        g_hi = LI_CENTRE * p.li_scale ** 2 * f_hi  # the centre block alone (the ring only subtracts from f >= 0)
        out_hi = (2 if p.polarity == "both" else 1) * g_hi * g_hi
        return {
            "retina": (0.0, grey_max),
            "adapt_state": (0.0, grey_max),
            "photoreceptor": (0.0, 1.0),
            "lamina_state": (0.0, 1.0),
            "lmc": (-1.0, 1.0),
            "fdsr_state": (0.0, 1.0),
            "fdsr": (0.0, f_hi),
            "li": (0.0, g_hi),
            "lobula_state": (0.0, g_hi),
            "output": (0.0, out_hi),
        }


def _abar(params):
    """The FDSR constant ``1 - a_fast`` (float64, before quantisation)."""
    return 1.0 - lowpass_alpha(params.tau_fast, params.fps)


def _gaussian_kernel(n, sigma):
    from golden.estmd import gaussian_kernel
    return gaussian_kernel(n, sigma)


def _weights_summing_to(kernel, bits):
    """Quantise non-negative weights so that their words sum to exactly ``2**bits``.

    Every weight but the centre is rounded to nearest (half up); the centre takes what is left,
    so the blur has unit DC gain exactly and the words keep the kernel's symmetry (mirror and
    transpose), which makes convolution and correlation the same operation in every model.
    """
    total = 1 << bits
    k = np.asarray(kernel, dtype=np.float64)
    words = np.floor(k * total + 0.5).astype(np.int64)
    centre = (k.shape[0] // 2, k.shape[1] // 2)
    words[centre] = 0
    words[centre] = total - int(words.sum())
    return words
