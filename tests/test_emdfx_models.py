"""Tests of emdfx.models: parameter building (preset, config, fps precedence) and model dispatch."""

import sys
import types

import numpy as np
import pytest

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


class _FakeFormat:
    def __init__(self, scale):
        self.scale = scale

    def label(self):
        return f"u0.{self.scale}"


def _fake_fixedpoint(calls):
    """A stand-in with the fixedpoint API shape (SPEC section 7): config, result, to_float, overflow."""

    class Config:
        def __init__(self, params):
            self.params = params

        @classmethod
        def default(cls, params=None):
            calls.append(("default", params))
            return cls(params)

        @classmethod
        def from_toml(cls, path):
            calls.append(("from_toml", path))
            return cls(golden.ESTMDParams(fps=12.0))

        def replace_params(self, **kw):
            import dataclasses
            return type(self)(dataclasses.replace(self.params, **kw))

    def estmd(frames, config):
        calls.append(("estmd", config.params.fps))
        words = {n: np.full(frames.shape, i + 1, np.int64) for i, n in enumerate(SPEC_ATTRIBUTES["estmd"])}
        res = types.SimpleNamespace(**words)
        res.formats = {n: _FakeFormat(4) for n in words}
        res.overflow = {"li": 3, "output": 0}
        res.to_float = lambda: types.SimpleNamespace(**{n: w / 16.0 for n, w in words.items()})
        return res

    mod = types.ModuleType("fixedpoint")
    mod.PixelEMDConfig = mod.ESTMDConfig = Config
    mod.estmd = estmd
    mod.pixel_emd = lambda frames, config: (_ for _ in ()).throw(NotImplementedError())
    return mod


def test_fixed_model_wiring(monkeypatch, tmp_path):
    calls = []
    monkeypatch.setitem(sys.modules, "fixedpoint", _fake_fixedpoint(calls))
    frames = clip()
    arrays, info = run_model("estmd", "fixed", frames, clip_fps=50.0)
    assert ("default", golden.ESTMDParams(fps=50.0)) in calls
    for i, name in enumerate(SPEC_ATTRIBUTES["estmd"]):
        np.testing.assert_array_equal(arrays[f"{name}_int"], np.full(frames.shape, i + 1))
        np.testing.assert_array_equal(arrays[name], np.full(frames.shape, (i + 1) / 16.0))  # the float view
    assert info["overflow"] == {"li": 3, "output": 0}
    assert info["formats"]["output"] == "u0.4"
    # A config file: its fps stands unless --fps (or the video's rate) says otherwise.
    cfg = tmp_path / "e.toml"
    cfg.write_text('pipeline = "estmd"\n[params]\nfps = 12.0\n')
    _, info = run_model("estmd", "fixed", frames, config_path=str(cfg))
    assert info["fps"] == 12.0 and calls[-1] == ("estmd", 12.0)
    _, info = run_model("estmd", "fixed", frames, config_path=str(cfg), fps=90.0)
    assert info["fps"] == 90.0 and calls[-1] == ("estmd", 90.0)
    with pytest.raises(ParameterError, match="not available yet"):
        run_model("pixel-emd", "fixed", frames)


def test_fixed_model_missing(monkeypatch):
    monkeypatch.setitem(sys.modules, "fixedpoint", types.ModuleType("fixedpoint"))
    with pytest.raises(ParameterError, match="--model fixed is not available yet"):
        run_model("estmd", "fixed", clip())
