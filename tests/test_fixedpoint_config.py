"""Tests of fixedpoint/config.py (the pixelEMD config and the shared machinery): TOML round trips,
the quantised constants against the golden values and exact references written here, and the
refusals with their messages."""

import dataclasses
import math
from fractions import Fraction

import numpy as np
import pytest

import golden
from fixedpoint import ESTMDConfig, Format, PixelEMDConfig
from emdfx_base.errors import InputError, ParameterError
from golden.lowpass import alpha as lowpass_alpha
from golden.pixel_emd import fir_taps

STAGES = ("taps", "alpha", "lp_state", "hx", "gx", "y", "direction", "correlation", "d", "c")


def params(**kw):
    return golden.PixelEMDParams.streaming(**kw)


def _round_half_up(x):
    return math.floor(x + Fraction(1, 2))


# ---------------------------------------------------------------------------------------------
# Defaults and TOML


def test_default_has_every_stage_and_the_streaming_parameters():
    cfg = PixelEMDConfig.default()
    assert tuple(cfg.formats) == STAGES == PixelEMDConfig.STAGES
    assert cfg.params == golden.PixelEMDParams.streaming()
    assert cfg == PixelEMDConfig() == PixelEMDConfig(None, None)
    assert cfg.check_ranges is True
    assert hash(cfg) == hash(PixelEMDConfig.default())


NON_DEFAULT = [
    PixelEMDConfig.default(),
    PixelEMDConfig(params(filters="recursive", neighborhood=18, c_pool="sum", tl=0.1, th=0.4,
                          tau_l=12.5, tau_h=33.3, tau_lp=77.7, fps=25.0, shift=2)),
    PixelEMDConfig(params(neighborhood=8, c_pool="product", h_len=3, g_len=7, g_delay=2),
                   {"y": Format(False, 1, 12, "half_even", "wrap"),
                    "direction": Format(True, 2, 14, "floor", "saturate", gain=1),
                    "taps": Format(False, 0, 20, "floor")}),
]


@pytest.mark.parametrize("cfg", NON_DEFAULT)
def test_pixel_emd_toml_round_trip_is_exact(cfg, tmp_path):
    text = cfg.to_toml()
    again = PixelEMDConfig.from_toml_string(text)
    assert again == cfg
    assert again.params == cfg.params and dict(again.formats) == dict(cfg.formats)
    assert again.to_toml() == text
    assert again.taps[0].tolist() == cfg.taps[0].tolist() and again.alphas == cfg.alphas
    # Files: written atomically (no temporary left), read back from a Path or a str.
    path = tmp_path / "pixel.toml"
    assert cfg.to_toml(path) == text
    assert path.read_text() == text
    assert [p.name for p in tmp_path.iterdir()] == ["pixel.toml"]
    assert PixelEMDConfig.from_toml(path) == cfg
    assert PixelEMDConfig.from_toml(str(path)) == cfg


def test_toml_text_names_pipeline_params_and_formats():
    text = PixelEMDConfig.default().to_toml()
    assert 'pipeline = "pixel-emd"' in text and "[params]" in text
    for stage in STAGES:
        assert f"[formats.{stage}]" in text
    assert "tl = 0.05" in text and "th = 0.25" in text


def test_partial_toml_fills_in_defaults():
    cfg = PixelEMDConfig.from_toml_string('[params]\nneighborhood = 8\n\n[formats.y]\nsigned = false\n'
                                   'int_bits = 1\nfrac_bits = 12\n')
    assert cfg.params.neighborhood == 8
    assert cfg.formats["y"] == Format(False, 1, 12)
    assert cfg.formats["hx"] == PixelEMDConfig.default().formats["hx"]


@pytest.mark.parametrize("cfg", [
    ESTMDConfig.default(),
    ESTMDConfig(golden.ESTMDParams(polarity="both", fps=25.0, tau_lmc=33.0)),
])
def test_estmd_toml_round_trip_is_exact(cfg):
    text = cfg.to_toml()
    again = ESTMDConfig.from_toml_string(text)
    assert again == cfg and again.to_toml() == text
    variant = cfg.replace_format("lmc", frac_bits=18, rounding="half_even")
    assert ESTMDConfig.from_toml_string(variant.to_toml()) == variant != cfg


# ---------------------------------------------------------------------------------------------
# Constants


TRICKY_T = [0.0, 0.05, 0.2, 0.25, 0.4, 0.6, 0.8, 1.0, 1 / 255, 51 / 255, 102 / 255,
            math.nextafter(51 / 255, 0.0), math.nextafter(51 / 255, 1.0),
            math.nextafter(0.4, 0.0), math.nextafter(0.4, 1.0), 0.123456789]


@pytest.mark.parametrize("t", TRICKY_T)
def test_threshold_word_matches_the_golden_comparison(t):
    p = params(tl=t, th=1.0) if t < 1.0 else params(tl=0.0, th=t)
    cfg = PixelEMDConfig(p)
    word = cfg.thresholds[0] if t < 1.0 else cfg.thresholds[1]
    dp = np.arange(256)
    # The golden streaming model compares (p[t] - p[t-1]) / 255.0 > t.
    assert np.array_equal(dp > word, dp / 255.0 > t)
    # ... which is floor(255 t), taken exactly, except where the float division itself rounds.
    exact = math.floor(Fraction(t) * 255)
    if all((Fraction(n) / 255 > Fraction(t)) == (n / 255.0 > t) for n in range(256)):
        assert word == exact
    assert word in (exact, exact + 1)


def test_thresholds_of_the_defaults():
    assert PixelEMDConfig.default().thresholds == (12, 63)  # floor(12.75), floor(63.75)
    assert PixelEMDConfig(params(tl=0.2, th=0.4)).thresholds == (51, 102)  # 255 t an integer


def test_integer_thresholds_give_the_golden_mask():
    # Every |dp| from 0 to 255 appears next to every other, so any threshold off by one changes
    # the mask; the integer model must reproduce golden's exactly.
    import fixedpoint
    rng = np.random.default_rng(5)
    k = rng.permutation(256).reshape(16, 16)          # |dp| = k, each value once
    f0 = rng.integers(0, 256 - k)
    f1 = f0 + k
    swap = rng.random((16, 16)) < 0.5                 # both signs of dp
    f0, f1 = np.where(swap, f1, f0), np.where(swap, f0, f1)
    frames = np.stack([f0, f1, f0]).astype(np.uint8)
    assert sorted(np.abs(frames[1].astype(int) - frames[0]).ravel().tolist()) == list(range(256))
    for tl, th in [(0.2, 0.4), (0.05, 0.25), (51 / 255, 102 / 255), (0.1, 0.6), (0.0, 0.8)]:
        for nb in (26, 18, 8):
            p = params(tl=tl, th=th, neighborhood=nb)
            g = golden.pixel_emd(frames, p)
            r = fixedpoint.pixel_emd(frames, PixelEMDConfig(p))
            assert np.array_equal(r.mask, g.mask), (tl, th, nb)
            assert 0 < g.mask.sum() < g.mask.size


@pytest.mark.parametrize("h_len, g_len, g_delay", [(5, 10, 1), (3, 7, 0), (1, 1, 2), (8, 20, 3)])
@pytest.mark.parametrize("frac_bits, rounding", [(16, "half_up"), (12, "floor"), (9, "half_even")])
def test_taps_are_the_quantised_golden_taps(h_len, g_len, g_delay, frac_bits, rounding):
    p = params(h_len=h_len, g_len=g_len, g_delay=g_delay)
    fmt = Format(False, 1, frac_bits, rounding)
    cfg = PixelEMDConfig(p, {"taps": fmt})
    H, G = cfg.taps
    gH, gG = fir_taps(p)
    assert H.dtype == np.int64 and len(H) == h_len and len(G) == g_delay + g_len
    assert H.tolist() == [fmt.quantize_const(float(v)) for v in gH]
    assert G.tolist() == [fmt.quantize_const(float(v)) for v in gG]
    if rounding == "half_up":
        # Independently: H[k] = round((h_len - k) / S(h_len) * 2^f), S(n) = n (n + 1) / 2.
        s_h = Fraction(h_len * (h_len + 1), 2)
        assert H.tolist() == [_round_half_up(Fraction(h_len - k) / s_h * 2 ** frac_bits) for k in range(h_len)]
        s_g = Fraction(g_len * (g_len + 1), 2)
        assert G.tolist() == [0] * g_delay + [_round_half_up(Fraction(g_len - j) / s_g * 2 ** frac_bits)
                                              for j in range(g_len)]


def test_alphas_are_the_quantised_golden_coefficients():
    p = params(tau_l=8.0, tau_h=20.0, tau_lp=40.0, fps=30.0)
    cfg = PixelEMDConfig(p)
    fmt = cfg.formats["alpha"]
    want = tuple(_round_half_up(Fraction(lowpass_alpha(t, 30.0)) * 2 ** 16) for t in (8.0, 20.0, 40.0))
    assert cfg.alphas == want == tuple(fmt.quantize_const(lowpass_alpha(t, 30.0)) for t in (8.0, 20.0, 40.0))
    assert cfg.alphas == (64520, 53158, 37054)


def test_constants_that_round_to_one_get_an_integer_bit_by_default():
    # A one-tap H is 1.0; a 1 ms tau at 30 fps gives alpha = 1 - exp(-33.3) -> 1.0 in 16 bits.
    cfg = PixelEMDConfig(params(h_len=1, tau_l=1.0))
    assert cfg.formats["taps"].int_bits == 1 and cfg.taps[0].tolist() == [65536]
    assert cfg.formats["alpha"].int_bits == 1 and cfg.alphas[0] == 65536
    assert PixelEMDConfig.default().formats["taps"].int_bits == 0
    with pytest.raises(ParameterError, match="stage 'taps': H\\[0\\].*65536"):
        PixelEMDConfig(params(h_len=1), {"taps": Format(False, 0, 16)})


def test_format_and_constant_rows():
    cfg = PixelEMDConfig.default()
    rows = cfg.format_rows()
    assert [r["stage"] for r in rows] == list(STAGES)
    y = rows[STAGES.index("y")]
    assert y["format"] == "u1.16" and y["width"] == 17 and y["lsb"] == 2.0 ** -16
    assert y["range"][1] == pytest.approx((65535 / 65536) * (65537 / 65536))  # sum H * sum G
    assert rows[0]["range"] == (None, None)  # taps: constants only
    consts = {r["name"]: r for r in cfg.constant_rows()}
    assert consts["t_low"]["word"] == 12 and consts["t_low"]["error"] == 0.0
    assert consts["H[0]"]["word"] == 21845
    assert consts["H[0]"]["error"] == pytest.approx(21845 / 65536 - 1 / 3)
    assert consts["a_l"]["word"] == 64520 and consts["a_l"]["format"] == "alpha"


# ---------------------------------------------------------------------------------------------
# Derived variants


def test_widen_replace_format_replace_params():
    cfg = PixelEMDConfig.default()
    wide = cfg.widen(4)
    assert all(wide.formats[s].frac_bits == cfg.formats[s].frac_bits + 4 for s in STAGES)
    assert wide.taps[0][0] == 349525  # the taps are quantised again: round(2^20 / 3)
    narrow = cfg.replace_format("y", frac_bits=10, rounding="floor")
    assert narrow.formats["y"] == Format(False, 1, 10, "floor") and narrow != cfg
    other = cfg.replace_params(neighborhood=8)
    assert other.params.neighborhood == 8 and dict(other.formats) == dict(cfg.formats)
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.params = None


def test_unchecked_configs_keep_narrow_formats_but_files_are_always_checked():
    narrow = {"y": Format(False, 0, 8)}
    with pytest.raises(ParameterError, match="stage 'y': format u0.8 holds"):
        PixelEMDConfig(None, narrow)
    cfg = PixelEMDConfig(None, narrow, check_ranges=False)
    assert cfg.check_ranges is False and cfg.formats["y"] == Format(False, 0, 8)
    assert cfg.widen(2).check_ranges is False and cfg.replace_params(shift=2).check_ranges is False
    with pytest.raises(ParameterError, match="stage 'y'"):
        PixelEMDConfig.from_toml_string(cfg.to_toml())


# ---------------------------------------------------------------------------------------------
# Refusals


def test_hx_int_bits_zero_is_enough_for_fir_but_not_for_gx_or_recursive():
    # sum H = 65535 / 65536 < 1 fits u0.16; sum G = 65537 / 65536 > 1 does not.
    PixelEMDConfig(None, {"hx": Format(False, 0, 16)})
    with pytest.raises(ParameterError, match="stage 'gx': format u0.16 holds .* reaches \\[0, 1.00002\\]"):
        PixelEMDConfig(None, {"gx": Format(False, 0, 16)})
    with pytest.raises(ParameterError, match="stage 'hx'"):
        PixelEMDConfig(params(filters="recursive"), {"hx": Format(False, 0, 16)})


@pytest.mark.parametrize("stage, fmt", [
    ("direction", Format(False, 1, 16)),        # dh, dv are signed
    ("d", Format(False, 0, 16)),                # d reaches sqrt(2)
    ("c", Format(False, 0, 16)),
    ("y", Format(False, 0, 16)),
    ("correlation", Format(False, 0, 24)),      # y^2 may reach 1
    ("lp_state", Format(False, 0, 20)),
])
def test_too_narrow_formats_are_refused_naming_the_stage(stage, fmt):
    p = params(filters="recursive") if stage == "lp_state" else params()
    with pytest.raises(ParameterError, match=f"stage '{stage}': format {re_escape(fmt.label())} holds"):
        PixelEMDConfig(p, {stage: fmt})


def re_escape(text):
    import re
    return re.escape(text)


def test_c_sum_needs_two_integer_bits():
    with pytest.raises(ParameterError, match="stage 'c'"):
        PixelEMDConfig(params(c_pool="sum"), {"c": Format(False, 1, 24)})
    assert PixelEMDConfig(params(c_pool="sum")).formats["c"].int_bits == 2


def test_other_refusals():
    with pytest.raises(ParameterError, match="frac_bits must be >= 0"):
        PixelEMDConfig(None, {"y": {"signed": False, "int_bits": 1, "frac_bits": -1}})
    with pytest.raises(ParameterError, match="unknown stage\\(s\\) \\['why'\\]"):
        PixelEMDConfig(None, {"why": Format(False, 1, 16)})
    with pytest.raises(ParameterError, match="unknown stage 'why'"):
        PixelEMDConfig.default().replace_format("why", frac_bits=3)
    with pytest.raises(ParameterError, match="stage 'y': expected a Format"):
        PixelEMDConfig(None, {"y": 16})
    with pytest.raises(ParameterError, match="streaming preset only"):
        PixelEMDConfig(golden.PixelEMDParams.thesis())
    with pytest.raises(ParameterError, match="golden-only display options"):
        PixelEMDConfig(params(display_blur=5))
    with pytest.raises(ParameterError, match="golden-only display options"):
        PixelEMDConfig(params(histeq=True))
    with pytest.raises(ParameterError, match="params must be PixelEMDParams"):
        PixelEMDConfig(golden.ESTMDParams())
    with pytest.raises(ParameterError, match="stage 'y': unit must be 1"):
        PixelEMDConfig(None, {"y": Format(False, 1, 16, unit=0.5)})
    with pytest.raises(ParameterError, match="62-bit word per pixel"):
        PixelEMDConfig(params(g_len=70))
    PixelEMDConfig(params(g_len=70, filters="recursive"))  # the recursive filters keep no history
    with pytest.raises(ParameterError, match="stage 'correlation': an intermediate value reaches 68 bits"):
        PixelEMDConfig(None, {"y": Format(False, 1, 33), "correlation": Format(False, 1, 60)})


@pytest.mark.parametrize("text, error, match", [
    ("pipeline = \n", InputError, "not valid TOML"),
    ("[params\nfoo = 1\n", InputError, "not valid TOML"),
    ('pipeline = "estmd"\n', ParameterError, "for pipeline 'estmd', not 'pixel-emd'"),
    ("[params]\nneighbourhood = 8\n", ParameterError, "unknown parameter\\(s\\) \\['neighbourhood'\\]"),
    ("[params]\nneighborhood = 9\n", ParameterError, "neighborhood must be one of"),
    ("[fromats.y]\nsigned = false\n", ParameterError, "unknown top-level key\\(s\\) \\['fromats'\\]"),
    ("params = 3\n", ParameterError, "\\[params\\] must be a table"),
    ("formats = 3\n", ParameterError, "\\[formats\\] must be a table"),
    ("[formats.y]\nsigned = false\nint_bits = 1\nfrac_bits = 8\nround = 'floor'\n", ParameterError,
     "stage 'y': unknown format keys \\['round'\\]"),
    ("[formats.y]\nsigned = false\nint_bits = 1\n", ParameterError, "stage 'y': format needs \\['frac_bits'\\]"),
    ("[formats.zz]\nsigned = false\nint_bits = 1\nfrac_bits = 8\n", ParameterError, "unknown stage\\(s\\) \\['zz'\\]"),
    ("[formats.y]\nsigned = false\nint_bits = 0\nfrac_bits = 8\n", ParameterError, "stage 'y': format u0.8 holds"),
])
def test_bad_toml_is_refused_clearly(text, error, match):
    with pytest.raises(error, match=match):
        PixelEMDConfig.from_toml_string(text)


def test_missing_config_file_is_an_input_error(tmp_path):
    with pytest.raises(InputError, match="nope.toml: no such file"):
        PixelEMDConfig.from_toml(tmp_path / "nope.toml")
    with pytest.raises(InputError, match="nope.toml: no such file"):
        PixelEMDConfig.from_toml(str(tmp_path / "nope.toml"))
    with pytest.raises(InputError, match="is a folder"):
        PixelEMDConfig.from_toml(tmp_path)


# ---------------------------------------------------------------------------------------------
# from_toml(path) and from_toml_string(text): unambiguous, type-checked


@pytest.mark.parametrize("cls", [PixelEMDConfig, ESTMDConfig])
@pytest.mark.parametrize("bad", [None, 5, b"x.toml", 1.5, ["a.toml"]])
def test_from_toml_takes_a_path_only(cls, bad):
    with pytest.raises(TypeError, match="path must be a str or os.PathLike"):
        cls.from_toml(bad)


@pytest.mark.parametrize("cls", [PixelEMDConfig, ESTMDConfig])
@pytest.mark.parametrize("bad", [None, 5, b"[params]"])
def test_from_toml_string_takes_text_only(cls, bad):
    with pytest.raises(TypeError, match="text must be a str"):
        cls.from_toml_string(bad)


def test_from_toml_reads_the_file_never_the_name_as_text(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    cfg = PixelEMDConfig.default().replace_params(shift=2)
    cfg.to_toml("a=b.toml")             # a file name that is also valid TOML text
    assert PixelEMDConfig.from_toml("a=b.toml") == cfg
    with pytest.raises(InputError, match="no such file"):
        PixelEMDConfig.from_toml("shift = 2")
    assert PixelEMDConfig.from_toml_string("[params]\nshift = 2\n") == cfg
    with pytest.raises(TypeError, match=r"use from_toml\(\) for a file"):
        PixelEMDConfig.from_toml_string(tmp_path / "a=b.toml")


@pytest.mark.parametrize("text, match", [
    ('[formats.hx]\nsigned = "yes"\nint_bits = 1\nfrac_bits = 16\n',
     r"\[formats.hx\]: signed must be a boolean \(true or false\), got 'yes' \(string\)"),
    ("[formats.hx]\nsigned = false\nint_bits = 1.5\nfrac_bits = 16\n", "int_bits must be an integer, got 1.5"),
    ("[formats.hx]\nsigned = false\nint_bits = true\nfrac_bits = 16\n", "int_bits must be an integer, got True"),
    ("[formats.hx]\nsigned = false\nint_bits = 1\nfrac_bits = 16\nrounding = 3\n", "rounding must be a string"),
    ('[formats.hx]\nsigned = false\nint_bits = 1\nfrac_bits = 16\nunit = "1"\n', "unit must be a number"),
    ('[params]\nshift = "2"\n', r"\[params\]: shift must be an integer, got '2'"),
    ("[params]\nshift = 2.0\n", "shift must be an integer, got 2.0"),
    ('[params]\nfps = "30"\n', "fps must be a number, got '30'"),
    ("[params]\nhisteq = 1\n", "histeq must be a boolean"),
    ("[params]\nfilters = 1\n", "filters must be a string"),
    ("[formats]\nhx = 3\n", r"\[formats.hx\] must be a table"),
])
def test_toml_values_are_type_checked_naming_key_type_and_file(tmp_path, text, match):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ParameterError, match=match) as info:
        PixelEMDConfig.from_toml(path)
    assert str(path) in str(info.value)
    with pytest.raises(ParameterError, match=match):
        PixelEMDConfig.from_toml_string(text)


def test_estmd_toml_values_are_type_checked(tmp_path):
    path = tmp_path / "e.toml"
    path.write_text('[params]\nsubsample = "2"\n')
    with pytest.raises(ParameterError, match=r"e.toml: \[params\]: subsample must be an integer"):
        ESTMDConfig.from_toml(path)
    path.write_text("[formats.lmc]\nsigned = 1\nint_bits = 1\nfrac_bits = 20\n")
    with pytest.raises(ParameterError, match=r"\[formats.lmc\]: signed must be a boolean"):
        ESTMDConfig.from_toml(path)


def test_check_frame_refuses_what_the_design_cannot_build():
    cfg = PixelEMDConfig.default().replace_params(shift=14)
    cfg.check_frame(16, 1)                        # shift <= width - 2; any height
    with pytest.raises(ParameterError, match="shift=14 needs a frame at least 16 pixels wide .* the frame is 15x15"):
        cfg.check_frame(15, 15)
    e = ESTMDConfig(golden.ESTMDParams(subsample=4))
    e.check_frame(8, 4)
    with pytest.raises(ParameterError, match="subsample=4 needs a frame at least 8x4 pixels"):
        e.check_frame(7, 4)
    with pytest.raises(ParameterError, match="subsample=4"):
        e.check_frame(8, 3)


def test_check_frame_refuses_a_scaled_kernel_larger_than_the_frame():
    ESTMDConfig.default().check_frame(4, 1)                     # the thesis kernel: any frame
    e = ESTMDConfig(golden.ESTMDParams(li_scale=2, subsample=2))
    e.check_frame(20, 20)                                       # 10 x 10 receptors: the kernel fits
    with pytest.raises(ParameterError, match=r"li_scale=2 makes a 10x10-receptor inhibition kernel, larger than "
                                             r"the 9x10 receptors of a 19x20 frame at subsample=2; lower li_scale"):
        e.check_frame(19, 20)
    with pytest.raises(ParameterError, match="li_scale=2"):
        e.check_frame(20, 19)


@pytest.mark.parametrize("s, shift", [(1, 0), (2, 2), (3, 4), (4, 4), (5, 6), (8, 6), (9, 8)])
def test_scaled_kernel_lowers_the_li_gain_by_a_power_of_two(s, shift):
    # g sums s**2 cells per kernel cell: the li format's gain drops by 2 ceil(log2 s) bits so that
    # 4**(shift / 2) >= s**2, and the words keep their widths; lobula_state and output follow.
    p = golden.ESTMDParams(li_scale=s)
    assert ESTMDConfig.li_shift(p) == shift and 4 ** (shift // 2) >= s * s
    base, c = ESTMDConfig.default().formats, ESTMDConfig.default(p).formats
    g = ESTMDConfig.fdsr_gain(p)
    assert (c["li"].gain, c["lobula_state"].gain, c["output"].gain) == (g - shift, g - shift, 2 * (g - shift))
    for stage in ("li", "lobula_state", "output"):
        assert c[stage].width == base[stage].width
    lo, hi = ESTMDConfig.default(p).stage_ranges()["li"]
    f_hi = ESTMDConfig.default(p).stage_ranges()["fdsr"][1]
    assert hi == 2 * s * s * f_hi and c["li"].holds(lo, hi)
    b = ESTMDConfig.default(p).intermediate_bounds()
    assert b["li_sum"] == 18 * s * s * c["fdsr"].hi


def test_li_scale_round_trips_through_toml():
    c = ESTMDConfig.default(golden.ESTMDParams(li_scale=3, fps=60.0))
    assert "li_scale = 3" in c.to_toml()
    assert ESTMDConfig.from_toml_string(c.to_toml()) == c
    with pytest.raises(ParameterError, match=r"\[params\]: li_scale must be an integer in 1..16"):
        ESTMDConfig.from_toml_string('pipeline = "estmd"\n[params]\nli_scale = 0\n')
