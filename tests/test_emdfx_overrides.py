"""Tests of emdfx.overrides: --set NAME=VALUE and its shortcuts, checked as the TOML [params]."""

import numpy as np
import pytest

import pipelines
from emdfx.models import golden_params, open_model
import golden
from emdfx.overrides import parse_sets, parse_value
from emdfx_base.errors import ParameterError

ESTMD, PIXEL = pipelines.ESTMD.name, pipelines.PIXEL_EMD.name


def test_values_are_read_as_toml():
    assert parse_value("3") == 3 and parse_value("1.5") == 1.5 and parse_value("true") is True
    assert parse_value('"light"') == "light" and parse_value("light") == "light"   # a bare word is a string


def test_sets_and_shortcuts_build_the_parameters():
    o = parse_sets(["blur_size=1", "tau_fast=5", "params.u=0.5"], ESTMD, shortcuts={"subsample": 3, "polarity": "light"})
    assert o.params == {"subsample": 3, "polarity": "light", "blur_size": 1, "tau_fast": 5.0, "u": 0.5}
    assert isinstance(o.params["tau_fast"], float)                        # a float field takes an integer
    params, source = golden_params(ESTMD, overrides=o)
    assert (params.subsample, params.blur_size, params.polarity, params.tau_fast, params.u) == (3, 1, "light", 5.0, 0.5)
    assert source == "default"
    assert o.words() == ["subsample=3", "polarity='light'", "blur_size=1", "tau_fast=5.0", "u=0.5"]


def test_set_wins_over_the_config_file(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text('pipeline = "estmd"\n[params]\nsubsample = 2\nblur_size = 5\n')
    params, _ = golden_params(ESTMD, config_path=str(cfg), overrides=parse_sets(["blur_size=1"], ESTMD))
    assert (params.subsample, params.blur_size) == (2, 1)


def test_fps_precedence_with_set():
    o = parse_sets(["fps=60"], ESTMD)
    assert golden_params(ESTMD, overrides=o, clip_fps=25.0)[0].fps == 60.0
    assert golden_params(ESTMD, overrides=o, clip_fps=25.0)[1] == "--set"
    assert golden_params(ESTMD, overrides=o, fps=90.0) == (golden_params(ESTMD, fps=90.0)[0], "--fps")


@pytest.mark.parametrize("texts, model, message", [
    (["blur_size=2"], "golden", "--set blur_size=2: blur_size must be an odd integer >= 1"),
    (["blur_size=1.5"], "golden", "--set blur_size=1.5: [params]: blur_size must be an integer, got 1.5 (float)"),
    (["polarity=5"], "golden", "--set polarity=5: [params]: polarity must be a string, got 5 (integer)"),
    (["foo=1"], "golden", "--set foo=1: unknown estmd parameter 'foo'; valid: block,"),
    (["blur_size"], "golden", "--set blur_size: expected NAME=VALUE"),
    (["formats.li.frac_bits=18"], "golden", "formats belong to the integer model; add --model fixed"),
    (["formats.li=18"], "fixed", "a format is set as formats.STAGE.KEY=VALUE"),
    (["formats.nope.frac_bits=2"], "fixed", "unknown estmd stage 'nope'"),
    (["formats.li.bits=2"], "fixed", "unknown format key 'bits'"),
    (["formats.li.signed=1"], "fixed", "[formats.li]: signed must be a boolean (true or false), got 1 (integer)"),
    (["u=1", "u=2"], "golden", "--set u=2: u set twice, to 1.0 and 2.0"),
])
def test_bad_sets(texts, model, message):
    with pytest.raises(ParameterError) as exc:
        golden_params(ESTMD, overrides=parse_sets(texts, ESTMD, model=model))
    assert message in str(exc.value)


def test_shortcut_of_another_pipeline():
    with pytest.raises(ParameterError, match=r"--subsample applies to estmd only \(the pixel-emd has no parameter"):
        parse_sets([], PIXEL, shortcuts={"subsample": 2})


def test_preset_against_set_preset():
    with pytest.raises(ParameterError, match="--preset thesis disagrees with --set preset=streaming"):
        golden_params(PIXEL, preset="thesis", overrides=parse_sets(["preset=streaming"], PIXEL))
    assert golden_params(PIXEL, overrides=parse_sets(["preset=thesis"], PIXEL))[0].tl == 0.08   # thesis thresholds


def test_format_change_reaches_the_integer_model():
    o = parse_sets(["formats.li.frac_bits=22", "tau_fast=4"], ESTMD, model="fixed")
    run = open_model(ESTMD, "fixed", overrides=o, names=("output",))
    assert run.config.formats["li"].frac_bits == 22 and run.config.params.tau_fast == 4.0
    assert run.info["set"] == ["tau_fast=4.0", "formats.li.frac_bits=22"]
    frames = np.random.default_rng(0).integers(0, 256, (4, 12, 16), dtype=np.uint8)
    import fixedpoint
    ref = fixedpoint.estmd(frames, run.config)
    np.testing.assert_array_equal(run.process(frames, last=True)["output"], ref.to_float().output)


def test_format_change_too_narrow_names_the_set():
    o = parse_sets(["formats.li.frac_bits=2"], ESTMD, model="fixed")
    with pytest.raises(ParameterError, match=r"^--set formats.li.frac_bits=2: stage 'li': format"):
        open_model(ESTMD, "fixed", overrides=o)


# --- --target-size --------------------------------------------------------------------------

def test_target_size_sets_the_spatial_parameters_of_the_rule():
    # 6x10 px: kernel cell n = ceil(10 / 3) = 4 px, k = ceil(4 / 4) = 1, li_scale = 4 (docs/models.md)
    o = parse_sets([], pipelines.ESTMD.name, target_size="6x10")
    assert o.params == {"subsample": 1, "blur_size": 3, "blur_sigma": 1.0, "li_scale": 4}
    assert o.sources["li_scale"] == "--target-size 6x10"
    # an explicit subsample wins and the rest follows it: n = 4, k = 3 -> li_scale round(4/3) = 1,
    # the block average alone blurs (blur_size 1)
    o = parse_sets([], pipelines.ESTMD.name, shortcuts={"subsample": 3}, target_size="6x10")
    assert (o.params["subsample"], o.params["li_scale"], o.params["blur_size"]) == (3, 1, 1)
    # a --set wins over the rule for that one parameter
    o = parse_sets(["li_scale=2"], pipelines.ESTMD.name, target_size="13")
    assert o.params["li_scale"] == 2 and o.params["subsample"] == 2   # 13 px: n = 5, k = 2
    # a target of at most 3 px is the defaults
    d = golden.ESTMDParams()
    o = parse_sets([], pipelines.ESTMD.name, target_size="3")
    assert {k: getattr(d, k) for k in o.params} == o.params


@pytest.mark.parametrize("text", ["0", "-3", "6x", "ax3", "1x2x3", "nan", "inf"])
def test_target_size_bad_values(text):
    with pytest.raises(ParameterError, match="--target-size"):
        parse_sets([], pipelines.ESTMD.name, target_size=text)


def test_target_size_is_estmd_only():
    with pytest.raises(ParameterError, match="applies to estmd only"):
        parse_sets([], pipelines.PIXEL_EMD.name, target_size="3")
