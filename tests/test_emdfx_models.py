"""Tests of emdfx.models: parameter building (preset, config, fps precedence) and model dispatch."""

import numpy as np
import pytest

import fixedpoint
import golden
from emdfx.models import SPEC_ATTRIBUTES, golden_params, load_config, run_model
from emdfx_base.errors import InputError, ParameterError


def clip(T=8, H=10, W=12, seed=0):
    return np.random.default_rng(seed).integers(0, 256, size=(T, H, W), dtype=np.uint8)


def test_spec_attribute_names():
    assert SPEC_ATTRIBUTES["pixel-emd"] == ("mask", "hx", "gx", "dh", "dv", "ch", "cv", "c", "d")
    assert SPEC_ATTRIBUTES["estmd"] == ("photoreceptor", "lmc", "f_on", "f_off", "li_on", "li_off", "output")


def test_fps_precedence(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text('pipeline = "pixel-emd"\n[params]\nfilters = "recursive"\nfps = 24.0\n')
    p, src = golden_params("pixel-emd")
    assert (p.fps, src) == (30.0, "default")
    p, src = golden_params("pixel-emd", clip_fps=60.0)
    assert (p.fps, src) == (60.0, "video")
    p, src = golden_params("pixel-emd", config_path=cfg, clip_fps=60.0)
    assert (p.fps, src, p.filters) == (24.0, "config", "recursive")
    p, src = golden_params("pixel-emd", config_path=cfg, fps=100.0, clip_fps=60.0)
    assert (p.fps, src) == (100.0, "--fps")
    p, src = golden_params("estmd", clip_fps=25.0)
    assert (p.fps, src) == (25.0, "video")


def test_presets():
    p, _ = golden_params("pixel-emd", preset="thesis")
    assert p == golden.PixelEMDParams.thesis()
    p, _ = golden_params("pixel-emd")
    assert p == golden.PixelEMDParams.streaming()
    with pytest.raises(ParameterError, match="pixel-emd only"):
        golden_params("estmd", preset="thesis")
    with pytest.raises(ParameterError, match="--preset"):
        golden_params("pixel-emd", preset="fast")


def test_config_errors(tmp_path):
    bad_key = tmp_path / "k.toml"
    bad_key.write_text("[params]\ntau_x = 3\n")
    with pytest.raises(ParameterError, match="unknown pixel-emd parameter.*tau_x"):
        golden_params("pixel-emd", config_path=bad_key)
    wrong = tmp_path / "w.toml"
    wrong.write_text('pipeline = "estmd"\n')
    with pytest.raises(ParameterError, match="for pipeline 'estmd'"):
        golden_params("pixel-emd", config_path=wrong)
    broken = tmp_path / "b.toml"
    broken.write_text("[params\n")
    with pytest.raises(InputError, match="not valid TOML"):
        load_config(broken, "estmd")
    with pytest.raises(InputError, match="no such file"):
        load_config(tmp_path / "missing.toml", "estmd")
    value = tmp_path / "v.toml"
    value.write_text("tl = 0.9\nth = 0.1\n")  # top-level keys are parameters too
    with pytest.raises(ParameterError, match="tl must be below th"):
        golden_params("pixel-emd", config_path=value)
    with pytest.raises(ParameterError, match="fps"):
        golden_params("estmd", fps=-1.0)


def test_golden_dispatch_equals_direct_call():
    frames = clip()
    arrays, info = run_model("pixel-emd", "golden", frames, preset="thesis")
    ref = golden.pixel_emd(frames, golden.PixelEMDParams.thesis())
    assert set(arrays) == set(SPEC_ATTRIBUTES["pixel-emd"])
    for name in SPEC_ATTRIBUTES["pixel-emd"]:
        np.testing.assert_array_equal(arrays[name], getattr(ref, name))
    assert info["params"]["preset"] == "thesis" and info["model"] == "golden" and info["seconds"] >= 0
    arrays, info = run_model("estmd", "golden", frames, fps=60.0)
    ref = golden.estmd(frames, golden.ESTMDParams(fps=60.0))
    for name in SPEC_ATTRIBUTES["estmd"]:
        np.testing.assert_array_equal(arrays[name], getattr(ref, name))
    assert info["fps"] == 60.0 and info["fps_source"] == "--fps"


def test_bad_choices():
    with pytest.raises(ParameterError, match="pipeline"):
        run_model("emd", "golden", clip())
    with pytest.raises(ParameterError, match="--model"):
        run_model("estmd", "float", clip())


def test_fixed_model_equals_direct_call(tmp_path):
    frames = clip(T=6, H=6, W=8)
    arrays, info = run_model("estmd", "fixed", frames, clip_fps=25.0)
    ref = fixedpoint.estmd(frames, fixedpoint.ESTMDConfig.default(golden.ESTMDParams(fps=25.0)))
    view = ref.to_float()
    for name in SPEC_ATTRIBUTES["estmd"]:
        np.testing.assert_array_equal(arrays[f"{name}_int"], getattr(ref, name))
        np.testing.assert_array_equal(arrays[name], getattr(view, name))  # the float view
    assert info["overflow"] == {k: int(v) for k, v in ref.overflow.items()}
    assert info["formats"]["output"] == ref.formats["output"].label()
    assert (info["fps"], info["fps_source"]) == (25.0, "video")
    # A config file: its fps stands unless --fps (or the video's rate) says otherwise.
    cfg = tmp_path / "e.toml"
    cfg.write_text(fixedpoint.ESTMDConfig.default(golden.ESTMDParams(fps=24.0)).to_toml())
    _, info = run_model("estmd", "fixed", frames, config_path=str(cfg))
    assert (info["fps"], info["fps_source"]) == (24.0, "config")
    _, info = run_model("estmd", "fixed", frames, config_path=str(cfg), fps=20.0)
    assert (info["fps"], info["fps_source"]) == (20.0, "--fps")
