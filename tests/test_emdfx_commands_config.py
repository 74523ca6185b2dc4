"""Tests of ``emdfx config``: the file it writes is read back by ``emdfx run --config`` to the same
parameters and results as the same options given to ``run``."""

import json
import tomllib

import numpy as np
import pytest

import pipelines
from emdfx import cli
from testvectors import stimuli

ESTMD, PIXEL = pipelines.ESTMD.name, pipelines.PIXEL_EMD.name


@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    path = tmp_path_factory.mktemp("clips") / "target.npy"
    np.save(path, stimuli.small_target(T=12, H=24, W=36).frames)
    return path


def _load(out):
    with np.load(out / "result.npz") as r:
        return {k: r[k] for k in r.files}


def _meta(data):
    return json.loads(str(data["metadata"]))


def test_config_round_trip_through_run(tmp_path, clip, capsys):
    cfg = tmp_path / "e.toml"
    assert cli.main(["config", ESTMD, "--subsample", "3", "--set", "blur_size=1", "--polarity", "both",
                     "--out", str(cfg)]) == 0
    assert "no fps (the run takes the video's)" in capsys.readouterr().out
    data = tomllib.loads(cfg.read_text())
    assert data["pipeline"] == ESTMD and "fps" not in data["params"] and "output" in data["formats"]
    assert cfg.read_text().startswith(f"# emdfx {ESTMD} configuration")
    common = ["--panels", "0", "--no-animation"]
    assert cli.main(["run", ESTMD, str(clip), "--out", str(tmp_path / "a"), "--config", str(cfg), *common]) == 0
    assert cli.main(["run", ESTMD, str(clip), "--out", str(tmp_path / "b"), "--subsample", "3", "--set", "blur_size=1",
                     "--polarity", "both", *common]) == 0
    a, b = _load(tmp_path / "a"), _load(tmp_path / "b")
    assert _meta(a)["params"] == _meta(b)["params"]
    assert _meta(a)["params"]["subsample"] == 3 and _meta(a)["params"]["polarity"] == "both"
    assert _meta(b)["set"] == ["subsample=3", "polarity='both'", "blur_size=1"]
    np.testing.assert_array_equal(a["output"], b["output"])
    summary = (tmp_path / "b" / "summary.txt").read_text()
    assert "set on the command line: subsample=3, polarity='both', blur_size=1" in summary
    assert "fps 30 (from the default; precedence: --fps > --set fps= > the config's fps > the video's own rate" in summary


def test_config_thesis_preset_round_trip(tmp_path, clip):
    cfg = tmp_path / "t.toml"
    assert cli.main(["config", PIXEL, "--preset", "thesis", "--out", str(cfg)]) == 0
    out = tmp_path / "o"
    assert cli.main(["run", PIXEL, str(clip), "--out", str(out), "--config", str(cfg), "--panels", "0",
                     "--no-animation"]) == 0
    params = _meta(_load(out))["params"]
    assert params["preset"] == "thesis" and params["tl"] == 0.08 and params["th"] == 0.5
    assert "(thesis preset, MATLAB's naming: dh is vertical, > 0 upward; dv is horizontal, > 0 leftward)" in \
        (out / "summary.txt").read_text()


def test_config_fps_only_when_asked_and_the_config_wins_over_the_video(tmp_path, clip):
    cfg = tmp_path / "f.toml"
    assert cli.main(["config", ESTMD, "--fps", "60", "--out", str(cfg)]) == 0
    assert tomllib.loads(cfg.read_text())["params"]["fps"] == 60.0
    out = tmp_path / "o"
    assert cli.main(["run", ESTMD, str(clip), "--out", str(out), "--config", str(cfg), "--panels", "0",
                     "--no-animation", "--model", "fixed"]) == 0
    meta = _meta(_load(out))
    assert (meta["fps"], meta["fps_source"]) == (60.0, "config")


def test_fixed_model_config_made_for_another_rate_says_how_to_fix_it(tmp_path, clip, capsys):
    cfg = tmp_path / "e.toml"
    assert cli.main(["config", ESTMD, "--out", str(cfg)]) == 0
    assert cli.main(["run", ESTMD, str(clip), "--out", str(tmp_path / "o"), "--config", str(cfg), "--fps", "60",
                     "--model", "fixed", "--panels", "0", "--no-animation"]) == 2
    err = capsys.readouterr().err
    assert "its [formats] were made for 30 fps and do not hold the model's constants at 60 fps (--fps)" in err
    assert f"emdfx config {ESTMD} --fps 60 --out FILE" in err
    assert not (tmp_path / "o").exists()
