"""Tests of emdfx.config_file: the commented starting config and its round trip."""

import dataclasses
import tomllib

import pytest

import pipelines
from emdfx.config_file import config_text, field_docs
from emdfx.models import golden_params, integer_config
from golden import ESTMDParams, PixelEMDParams


@pytest.mark.parametrize("name", pipelines.NAMES)
def test_every_parameter_is_described(name):
    cls = pipelines.get(name).params_class
    docs = field_docs(cls)
    for f in dataclasses.fields(cls):
        assert f.name in docs and docs[f.name][1], f.name
    text, _ = config_text(name, cls())
    for f in dataclasses.fields(cls):
        assert f"# {f.name} (" in text            # each value has its comment


@pytest.mark.parametrize("pipeline, params", [
    (pipelines.ESTMD.name, ESTMDParams(subsample=3, blur_size=1, polarity="light", tau_fast=5.0)),
    (pipelines.ESTMD.name, ESTMDParams(fps=60.0)),
    (pipelines.PIXEL_EMD.name, PixelEMDParams(shift=2, filters="recursive")),
])
def test_round_trip(pipeline, params, tmp_path):
    for fps_set in (False, True):
        text, formats = config_text(pipeline, params, fps_set=fps_set, command="emdfx config x")
        path = tmp_path / "c.toml"
        path.write_text(text)
        data = tomllib.loads(text)
        assert ("fps" in data["params"]) == fps_set      # no fps unless asked for
        back, source = golden_params(pipeline, config_path=str(path), clip_fps=None if fps_set else params.fps)
        assert back == params and source == ("config" if fps_set else "video")
        assert formats
        config = integer_config(pipeline, str(path))
        assert dict(config.formats) == dict(pipelines.get(pipeline).config_class.default(params).formats)


def test_no_fps_in_the_file_lets_the_video_rate_win(tmp_path):
    text, _ = config_text(pipelines.ESTMD.name, ESTMDParams())
    assert "# fps = 30.0" in text
    path = tmp_path / "c.toml"
    path.write_text(text)
    params, source = golden_params(pipelines.ESTMD.name, config_path=str(path), clip_fps=60.0)
    assert (params.fps, source) == (60.0, "video")


def test_thesis_preset_has_no_formats_and_says_why(tmp_path):
    text, formats = config_text(pipelines.PIXEL_EMD.name, PixelEMDParams.thesis())
    assert not formats and "formats" not in tomllib.loads(text)
    assert "No [formats]: the integer model (--model fixed) cannot take these parameters" in text
    path = tmp_path / "t.toml"
    path.write_text(text)
    assert golden_params(pipelines.PIXEL_EMD.name, config_path=str(path))[0] == PixelEMDParams.thesis()
