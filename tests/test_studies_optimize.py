"""Greedy word-length search (studies.optimize) and ``emdfx optimize``."""

import json
import math

import numpy as np
import pytest

import fixedpoint
import golden
from emdfx.cli import main
from emdfx_base.errors import ParameterError
from testvectors import stimuli
from studies.optimize import SynthOptions, optimize

SHAPE = dict(T=8, H=24, W=32)  # tiny clips: the search runs the integer model ~100 times
OUTPUTS = {"pixel-emd": ("d", "c", "dh", "dv"), "estmd": ("output",)}
CLIP = {"pixel-emd": "moving_bar", "estmd": "small_target"}


def _sqnr(ref, test):
    # Straight from the definition, independent of studies.metrics.
    ref = np.asarray(ref, dtype=np.float64)
    test = np.asarray(test, dtype=np.float64)
    noise = np.sum((ref - test) ** 2)
    return math.inf if noise == 0 else 10 * math.log10(np.sum(ref ** 2) / noise)


def _measure(pipeline, frames, config):
    """SQNR per output and mask equality, from the integer and golden models directly."""
    if pipeline == "pixel-emd":
        gold, res = golden.pixel_emd(frames, config.params), fixedpoint.pixel_emd(frames, config)
    else:
        gold, res = golden.estmd(frames, config.params), fixedpoint.estmd(frames, config)
    view = res.to_float()
    sq = {o: _sqnr(getattr(gold, o), getattr(view, o)) for o in OUTPUTS[pipeline]}
    mask = np.array_equal(np.asarray(gold.mask), np.asarray(res.mask)) if pipeline == "pixel-emd" else True
    return sq, mask


def _frames(pipeline):
    return stimuli.make(CLIP[pipeline], **SHAPE).frames


@pytest.fixture(scope="module", params=["pixel-emd", "estmd"])
def loose(request):
    pipeline = request.param
    frames = _frames(pipeline)
    return pipeline, frames, optimize(pipeline, frames, 40.0)


def test_result_meets_budget_and_is_narrower(loose):
    pipeline, frames, res = loose
    sq, mask = _measure(pipeline, frames, res.config)
    assert mask
    for o in OUTPUTS[pipeline]:
        assert sq[o] >= 40.0, (o, sq[o])
        assert res.sqnr_db[o] == pytest.approx(sq[o], rel=1e-9)
    default = res.start
    assert default == (fixedpoint.PixelEMDConfig if pipeline == "pixel-emd" else fixedpoint.ESTMDConfig).default()
    widths = {s: (default.formats[s].width, res.config.formats[s].width) for s in default.STAGES}
    assert all(new <= old for old, new in widths.values()), widths
    assert any(new < old for old, new in widths.values()), widths
    assert res.width_sum == sum(f.width for f in res.config.formats.values()) < res.start_width_sum
    assert res.memory_bits_per_pixel <= res.start_memory_bits_per_pixel
    # Only formats change, never the float parameters, rounding or signedness.
    assert res.config.params == default.params
    for s in default.STAGES:
        a, b = default.formats[s], res.config.formats[s]
        assert (a.signed, a.rounding, a.gain) == (b.signed, b.rounding, b.gain)


def test_result_is_a_local_optimum(loose):
    # The search ends when no stage can lose one bit: check that independently, stage by stage.
    pipeline, frames, res = loose
    for stage in res.config.STAGES:
        fmt = res.config.formats[stage]
        for change in ({"frac_bits": fmt.frac_bits - 1}, {"int_bits": fmt.int_bits - 1}):
            if min(change.values()) < 0:
                continue
            try:
                cand = res.config.replace_format(stage, **change)
            except ParameterError:
                continue  # too narrow for the stage's range, or a constant that does not fit
            sq, mask = _measure(pipeline, frames, cand)
            assert not (mask and all(v >= 40.0 for v in sq.values())), (stage, change, sq)


def test_tighter_budget_keeps_more_bits():
    frames = _frames("pixel-emd")
    loose_res = optimize("pixel-emd", frames, 30.0)
    tight_res = optimize("pixel-emd", frames, 60.0)
    assert min(_measure("pixel-emd", frames, tight_res.config)[0].values()) >= 60.0
    assert min(_measure("pixel-emd", frames, loose_res.config)[0].values()) >= 30.0
    assert loose_res.width_sum < tight_res.width_sum


def test_step_search_without_bisection_meets_budget():
    frames = _frames("estmd")
    res = optimize("estmd", frames, 40.0, bisect=False)
    assert _measure("estmd", frames, res.config)[0]["output"] >= 40.0
    assert res.width_sum < res.start_width_sum


def test_impossible_budget_is_an_error():
    frames = _frames("estmd")
    start_sqnr = _measure("estmd", frames, fixedpoint.ESTMDConfig.default())[0]["output"]
    assert start_sqnr < 300
    with pytest.raises(ParameterError, match=r"300 dB not reachable.*'output'"):
        optimize("estmd", frames, 300.0)


@pytest.mark.parametrize("bad", [math.nan, math.inf, "40", True])
def test_bad_budget(bad):
    with pytest.raises(ParameterError, match="min_sqnr_db"):
        optimize("pixel-emd", _frames("pixel-emd"), bad)


def test_bad_objective_stage_device():
    frames = _frames("pixel-emd")
    with pytest.raises(ParameterError, match="objective"):
        optimize("pixel-emd", frames, 40.0, objective="area")
    with pytest.raises(ParameterError, match="unknown 'nope'"):
        optimize("pixel-emd", frames, 40.0, stages=["y", "nope"])
    with pytest.raises(ParameterError, match="device"):
        optimize("pixel-emd", frames, 40.0, objective="luts", synth_options=SynthOptions(device="xc7"))
    with pytest.raises(ParameterError, match="dsp_weight"):
        optimize("pixel-emd", frames, 40.0, objective="luts", synth_options=SynthOptions(dsp_weight=-1))
    with pytest.raises(ParameterError, match="synth_size"):
        optimize("pixel-emd", frames, 40.0, objective="luts", synth_options=SynthOptions(size=(8, 1)))
    with pytest.raises(ParameterError, match="synth_options must be a SynthOptions"):
        optimize("pixel-emd", frames, 40.0, objective="luts", synth_options={"device": "ecp5-25k"})


def test_stages_limits_the_search():
    frames = _frames("pixel-emd")
    res = optimize("pixel-emd", frames, 40.0, stages=["y"])
    default = res.start
    assert res.config.formats["y"].width < default.formats["y"].width
    assert all(res.config.formats[s] == default.formats[s] for s in default.STAGES if s != "y")
    assert min(_measure("pixel-emd", frames, res.config)[0].values()) >= 40.0


@pytest.mark.slow
def test_luts_objective_lowers_synthesised_luts(tmp_path, capsys):
    # Two stages of the pixel-emd, synthesised at 8 x 6 for the ECP5: a handful of syntheses of
    # 10-20 s each (the search's, then the test's own of the default and the result).
    from fpga import synth
    synth.clear_synth_cache()
    frames = _frames("pixel-emd")
    res = optimize("pixel-emd", frames, 30.0, objective="luts", stages=["y", "d"],
                   synth_options=SynthOptions(device="ecp5-25k", size=(8, 6), cache_dir=tmp_path / "cache"))
    sq, mask = _measure("pixel-emd", frames, res.config)
    assert mask and min(sq.values()) >= 30.0
    # The command line runs the same search; every synthesis is in the in-memory cache by now.
    out = tmp_path / "opt"
    assert main(["optimize", "pixel-emd", "--min-sqnr", "30", "--objective", "luts", "--stages", "y,d",
                 "--synth-size", "8x6", "--width", "32", "--height", "24", "--length", "8", "--out", str(out)]) == 0
    doc = json.loads((out / "optimize.json").read_text())
    assert fixedpoint.PixelEMDConfig.from_toml(out / "config.toml") == res.config
    assert doc["objective"] == "luts" and doc["synth"] == res.synth and doc["start_synth"] == res.start_synth
    default = fixedpoint.PixelEMDConfig.default()
    assert res.start == default
    assert all(res.config.formats[s].width <= default.formats[s].width for s in default.STAGES)
    assert res.config != default
    # Independent synthesis (no cache) of the default and of the result.
    synth.clear_synth_cache()
    d = synth.synthesize("pixel-emd", default, 8, 6, "ecp5-25k")
    r = synth.synthesize("pixel-emd", res.config, 8, 6, "ecp5-25k")
    assert r["lut4"] <= d["lut4"]
    assert r["lut4"] + 100 * r["dsp"] < d["lut4"] + 100 * d["dsp"]
    assert (res.synth["lut4"], res.synth["dsp"]) == (r["lut4"], r["dsp"])
    assert (res.start_synth["lut4"], res.start_synth["dsp"]) == (d["lut4"], d["dsp"])
    assert res.synth["lut_cost"] == r["lut4"] + 100 * r["dsp"]
    assert 2 <= res.syntheses <= 1 + 2 * res.passes   # start, then at most one per stage and pass
    assert "LUT4" in capsys.readouterr().out


def test_cli_end_to_end(tmp_path, capsys):
    out = tmp_path / "opt"
    rc = main(["optimize", "pixel-emd", "--min-sqnr", "40", "--stimulus", "moving_bar", "--width", "32",
               "--height", "24", "--length", "8", "--out", str(out)])
    assert rc == 0
    config = fixedpoint.PixelEMDConfig.from_toml(out / "config.toml")
    frames = stimuli.make("moving_bar", **SHAPE).frames
    sq, mask = _measure("pixel-emd", frames, config)
    assert mask and min(sq.values()) >= 40.0
    doc = json.loads((out / "optimize.json").read_text())
    for o in OUTPUTS["pixel-emd"]:
        assert doc["sqnr_db"][o] == pytest.approx(sq[o], rel=1e-9)
    assert doc["width_sum"] == sum(f.width for f in config.formats.values())
    assert doc["mask_identical"] is True
    default = fixedpoint.PixelEMDConfig.default()
    for row in doc["stages"]:
        assert row["width"] == config.formats[row["stage"]].width <= default.formats[row["stage"]].width
    text = capsys.readouterr().out
    assert "taps" in text and "SQNR" in text
    # Without a hit-rate bound the pictures show the worst budget SQNR.
    assert doc["pictures"] == ["pareto_memory_bits_per_pixel.png", "pareto_width_sum.png"]
    with open(out / "evaluations.csv") as fh:
        assert "min_sqnr_db" in fh.readline()


def test_cli_errors(tmp_path, capsys):
    args = ["--width", "32", "--height", "24", "--length", "8", "--out", str(tmp_path / "x")]
    assert main(["optimize", "estmd", "--min-sqnr", "30", "--objective", "luts", "--synth-size", "1x1"] + args) == 2
    assert "--synth-size" in capsys.readouterr().err
    assert main(["optimize", "estmd", "--min-sqnr", "30", "--objective", "luts", "--device", "xc7"] + args) == 2
    assert "--device" in capsys.readouterr().err
    assert main(["optimize", "estmd", "--min-sqnr", "30", "--stages", "nope"] + args) == 2
    assert "nope" in capsys.readouterr().err
    assert main(["optimize", "estmd", "--min-sqnr", "300"] + args) == 2
    assert "not reachable" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


# --- the hit-rate budget -------------------------------------------------------------------------

HIT = dict(T=24, H=32, W=48)   # the output's hit rate on this clip rises with its fraction bits
HIT_WARMUP = 4


@pytest.fixture(scope="module")
def hit_clip():
    return stimuli.make("small_target", **HIT)


def _hit_rate(frames, track, config):
    """Straight from the definition: the first maximum within 3 px (Euclidean) of the track."""
    o = fixedpoint.estmd(frames, config).to_float().output
    hits = [o[t].max() > 0 and np.hypot(*(np.array(np.unravel_index(np.argmax(o[t]), o[t].shape)) - track[t])) <= 3
            for t in range(HIT_WARMUP, len(frames))]
    return float(np.mean(hits))


def test_min_hit_rate_picks_the_cheapest_output_width(hit_clip):
    from studies import sweep
    base = fixedpoint.ESTMDConfig.default()
    values = list(range(4, 33))
    rows = sweep.run_sweep("estmd", hit_clip.frames, sweep.vary_stage(base, "output", values), track=hit_clip.track,
                           warmup=HIT_WARMUP, progress=False)
    hits = [r["hit_rate"] for r in rows]
    H = 0.8
    meets = [h >= H for h in hits]
    first = meets.index(True)
    assert all(meets[first:]) and not any(meets[:first])   # one threshold: the hand-check below holds
    chosen = sweep.choose(rows, min_hit_rate=H)
    assert rows[chosen]["bits"] == values[first]
    res = optimize("estmd", hit_clip.frames, min_hit_rate=H, track=hit_clip.track, warmup=HIT_WARMUP,
                   stages=["output"])
    out = res.config.formats["output"]
    assert out.frac_bits == values[first]
    assert res.hit_rate == pytest.approx(_hit_rate(hit_clip.frames, hit_clip.track, res.config))
    assert res.hit_rate >= H
    assert _hit_rate(hit_clip.frames, hit_clip.track, res.config.replace_format("output", frac_bits=out.frac_bits - 1)) < H
    assert res.min_sqnr_db is None and res.min_hit_rate == H
    assert res.start_hit_rate == pytest.approx(_hit_rate(hit_clip.frames, hit_clip.track, base))
    # Every evaluation is in the history, once, the start first; the result is the last kept one.
    assert res.history[0].config == base
    assert len({ev.config.to_toml() for ev in res.history}) == len(res.history) == res.evaluations
    assert [ev.meets for ev in res.history if ev.config == res.config] == [True]


def test_hit_rate_and_sqnr_budgets_together(hit_clip):
    res = optimize("estmd", hit_clip.frames, 25.0, min_hit_rate=0.8, track=hit_clip.track, warmup=HIT_WARMUP,
                   stages=["output", "lmc"])
    sq, _ = _measure("estmd", hit_clip.frames, res.config)
    assert sq["output"] >= 25.0 and _hit_rate(hit_clip.frames, hit_clip.track, res.config) >= 0.8


def test_history_pictures_mark_the_result(tmp_path, hit_clip):
    from studies.optimize import history_rows, write_history
    res = optimize("estmd", hit_clip.frames, min_hit_rate=0.8, track=hit_clip.track, warmup=HIT_WARMUP,
                   stages=["output"])
    got = write_history(res, tmp_path)
    assert set(got["files"]) == {"evaluations.csv", "pareto_memory_bits_per_pixel.png", "pareto_width_sum.png"}
    for name, path in got["files"].items():
        if name.endswith(".png"):
            with open(path, "rb") as fh:
                assert fh.read(8) == b"\x89PNG\r\n\x1a\n"
    # The star sits at the result's cost and hit rate.
    assert got["chosen"]["memory_bits_per_pixel"] == (res.memory_bits_per_pixel, res.hit_rate)
    assert got["chosen"]["width_sum"] == (res.width_sum, res.hit_rate)
    rows = history_rows(res)
    assert sum(r["chosen"] for r in rows) == 1 and rows[0]["start"]
    assert (tmp_path / "evaluations.csv").read_text().count("\n") == len(rows) + 1


def test_hit_rate_budget_errors(hit_clip):
    f, tr = hit_clip.frames, hit_clip.track
    with pytest.raises(ParameterError, match="give a budget"):
        optimize("estmd", f)
    with pytest.raises(ParameterError, match="needs a target track"):
        optimize("estmd", f, min_hit_rate=0.5)
    with pytest.raises(ParameterError, match=r"in \[0, 1\]"):
        optimize("estmd", f, min_hit_rate=1.5, track=tr)
    with pytest.raises(ParameterError, match="applies to the estmd only"):
        optimize("pixel-emd", _frames("pixel-emd"), min_hit_rate=0.5, track=tr)
    with pytest.raises(ParameterError, match="hit rate of 1 not reachable: the starting configuration finds"):
        optimize("estmd", f, min_hit_rate=1.0, track=tr, warmup=HIT_WARMUP)


def test_cli_min_hit_rate_with_truth_file(tmp_path, capsys, hit_clip):
    from emdfx_base.truth import write_truth
    np.save(tmp_path / "clip.npy", hit_clip.frames)
    write_truth(tmp_path / "track.csv", hit_clip.track)
    out = tmp_path / "opt"
    rc = main(["optimize", "estmd", str(tmp_path / "clip.npy"), "--fps", str(hit_clip.fps), "--truth",
               str(tmp_path / "track.csv"), "--min-hit-rate", "0.8", "--stages", "output", "--warmup", "4",
               "--radius", "3", "--norm", "euclidean", "--out", str(out)])
    assert rc == 0
    cap = capsys.readouterr()
    assert "hit rate 0.950 (start) ->" in cap.out and "golden model" in cap.out
    assert "optimize: pass 1, stage output" in cap.err
    doc = json.loads((out / "optimize.json").read_text())
    config = fixedpoint.ESTMDConfig.from_toml(out / "config.toml")
    assert doc["hit_rate"] == pytest.approx(_hit_rate(hit_clip.frames, hit_clip.track, config))
    assert doc["hit_rate"] >= 0.8
    assert doc["min_hit_rate"] == 0.8 and doc["min_sqnr_db"] is None and doc["norm"] == "euclidean"
    assert doc["pictures"] == ["pareto_memory_bits_per_pixel.png", "pareto_width_sum.png"]
    assert (out / "evaluations.csv").exists()
    assert main(["optimize", "estmd", str(tmp_path / "clip.npy"), "--min-hit-rate", "0.8",
                 "--out", str(tmp_path / "o2")]) == 2
    assert "--min-hit-rate needs a target track" in capsys.readouterr().err
    assert main(["optimize", "estmd", str(tmp_path / "clip.npy"), "--out", str(tmp_path / "o2")]) == 2
    assert "give a budget: --min-sqnr DB, --min-hit-rate H or both" in capsys.readouterr().err
