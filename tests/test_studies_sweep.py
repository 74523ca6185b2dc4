"""Bit-width sweeps: rows against direct computations, parallel and Dask runs, report, CLI."""

import csv
import json
import math
import os

import numpy as np
import pytest

import fixedpoint
import golden
from emdfx.cli import main
from emdfx_base.errors import ParameterError
from emdfx_base.truth import write_truth
from studies import sweep
from studies.metrics import memory_bits_per_pixel
from studies.mutual_information import mutual_information
from testvectors import stimuli

T, H, W = 12, 24, 32
SHIFTS = [-8, -4, 0]
WARMUP = 4  # the clip has 12 frames: score the last 8


@pytest.fixture(scope="module")
def bar():
    return stimuli.make("moving_bar", T=T, H=H, W=W)


@pytest.fixture(scope="module")
def target():
    return stimuli.make("small_target", T=T, H=H, W=W)


@pytest.fixture(scope="module")
def pixel_rows(bar):
    base = fixedpoint.PixelEMDConfig.default()
    variants = sweep.vary_frac_bits(base, SHIFTS) + sweep.vary_stage(base, "y", [70])
    return sweep.run_sweep("pixel-emd", bar.frames, variants, progress=False)


@pytest.fixture(scope="module")
def estmd_rows(target):
    base = fixedpoint.ESTMDConfig.default()
    return sweep.run_sweep("estmd", target.frames, sweep.vary_frac_bits(base, SHIFTS), track=target.track,
                           warmup=WARMUP, progress=False)


def _same_rows(r1, r2):
    """Equal rows, NaN equal to NaN."""
    assert len(r1) == len(r2)
    for a, b in zip(r1, r2):
        assert a.keys() == b.keys()
        for k in a:
            va, vb = a[k], b[k]
            if isinstance(va, float) and math.isnan(va):
                assert isinstance(vb, float) and math.isnan(vb), k
            else:
                assert va == vb, (k, va, vb)


PIXEL_FIELDS = {"index", "label", "pipeline", "stage", "mode", "bits", "width", "error", "formats",
                "mask_agreement", "overflow_total", "memory_bits_per_pixel",
                "mi_bits_d", "mi_b_d", "mi_bits_c", "mi_b_c", "mi_ref_bits_d", "mi_ref_bits_c"} | \
               {f"{m}_{o}" for m in ("sqnr_db", "max_err_lsb") for o in ("dh", "dv", "c", "d")}
ESTMD_FIELDS = {"index", "label", "pipeline", "stage", "mode", "bits", "width", "error", "formats",
                "overflow_total", "memory_bits_per_pixel", "width_sum", "mi_bits_output", "mi_b_output",
                "mi_ref_bits_output", "hit_rate", "hit_rate_golden", "region_fraction", "region_sqnr_db_output",
                "region_mi_bits_output", "region_mi_ref_bits_output", "peak_agreement", "peak_agreement_1",
                "peak_distance_px"} | \
               {f"{m}_{o}" for m in ("sqnr_db", "max_err_lsb") for o in ("output", "lmc", "li_on")}


def test_pixel_rows_fields_and_monotonic_sqnr(pixel_rows):
    ok = pixel_rows[:3]
    for r in ok:
        assert r["error"] == ""
        assert PIXEL_FIELDS <= set(r)
        overflow = {k: v for k, v in r.items() if k.startswith("overflow_") and k != "overflow_total"}
        assert set(overflow) == {f"overflow_{s}" for s in ("lp_state", "hx", "gx", "y", "direction", "correlation", "d", "c")}
        assert r["overflow_total"] == sum(overflow.values())
        assert r["mode"] == "shift" and r["stage"] == "*"
    assert [r["bits"] for r in ok] == SHIFTS
    for out in ("dh", "dv", "c", "d"):
        s = [r[f"sqnr_db_{out}"] for r in ok]
        assert s[0] < s[1] < s[2], (out, s)
    # The narrow config is clearly worse: at least 20 dB below the default on d.
    assert ok[0]["sqnr_db_d"] < ok[2]["sqnr_db_d"] - 20
    # MI of the default config recovers what the golden output holds; the narrow one does not gain.
    assert ok[2]["mi_bits_d"] == pytest.approx(ok[2]["mi_ref_bits_d"], abs=0.05)
    assert ok[0]["mi_bits_d"] <= ok[2]["mi_bits_d"] + 1e-9


def test_refused_config_is_a_row(pixel_rows):
    r = pixel_rows[3]
    assert r["label"] == "y.frac_bits=70" and r["stage"] == "y" and r["bits"] == 70
    assert "62" in r["error"]  # the Format's width limit, named in its message
    assert "sqnr_db_d" not in r and r["formats"] is None


def test_pixel_row_matches_direct_computation(bar, pixel_rows):
    cfg = fixedpoint.PixelEMDConfig.default().widen(-4)
    g = golden.pixel_emd(bar.frames, cfg.params)
    res = fixedpoint.pixel_emd(bar.frames, cfg)
    f = res.to_float()
    row = pixel_rows[1]
    ref, test = g.d, f.d
    assert row["sqnr_db_d"] == pytest.approx(10 * np.log10(np.sum(ref ** 2) / np.sum((ref - test) ** 2)), rel=1e-12)
    assert row["max_err_lsb_dh"] == pytest.approx(np.max(np.abs(g.dh - f.dh)) / res.formats["dh"].lsb, rel=1e-12)
    assert row["mask_agreement"] == pytest.approx(np.mean(g.mask == res.mask))
    assert row["mi_bits_c"] == pytest.approx(mutual_information(g.c, f.c).bits, rel=1e-12)
    assert row["memory_bits_per_pixel"] == memory_bits_per_pixel(cfg)
    assert row["overflow_total"] == sum(res.overflow.values())


def test_estmd_rows(target, estmd_rows):
    for r in estmd_rows:
        assert r["error"] == ""
        assert ESTMD_FIELDS <= set(r)
        assert 0.0 <= r["hit_rate"] <= 1.0
    s = [r["sqnr_db_output"] for r in estmd_rows]
    assert s[0] < s[1] < s[2]
    # Direct hit rate of the default config, and the golden reference.
    cfg = fixedpoint.ESTMDConfig.default()
    out = fixedpoint.estmd(target.frames, cfg).to_float().output
    g = golden.estmd(target.frames, cfg.params).output
    def direct(o):
        hits = [np.hypot(*(np.array(np.unravel_index(np.argmax(o[t]), o[t].shape)) - target.track[t])) <= 3
                and o[t].max() > 0 for t in range(WARMUP, T)]
        return np.mean(hits)
    assert estmd_rows[2]["hit_rate"] == pytest.approx(direct(out))
    assert estmd_rows[2]["hit_rate_golden"] == pytest.approx(direct(g))
    # Memory cost grows with the shift (every state word is wider).
    mem = [r["memory_bits_per_pixel"] for r in estmd_rows]
    assert mem[0] < mem[1] < mem[2]


def test_estmd_without_track_has_no_hit_rate(target):
    rows = sweep.run_sweep("estmd", target.frames, [fixedpoint.ESTMDConfig.default()], progress=False)
    assert "hit_rate" not in rows[0] and "hit_rate_golden" not in rows[0]
    assert rows[0]["mode"] == "given" and rows[0]["label"] == "config 0"


def test_parallel_processes_give_identical_rows(bar, pixel_rows):
    base = fixedpoint.PixelEMDConfig.default()
    variants = sweep.vary_frac_bits(base, SHIFTS) + sweep.vary_stage(base, "y", [70])
    rows = sweep.run_sweep("pixel-emd", bar.frames, variants, jobs=2, progress=False)
    _same_rows(rows, pixel_rows)


def test_dask_cluster_gives_identical_rows(bar, target, pixel_rows, estmd_rows):
    from dask.distributed import Client, LocalCluster
    with LocalCluster(n_workers=1, processes=False, threads_per_worker=1, dashboard_address=None,
                      host="127.0.0.1", protocol="tcp") as cluster:
        base = fixedpoint.PixelEMDConfig.default()
        variants = sweep.vary_frac_bits(base, SHIFTS) + sweep.vary_stage(base, "y", [70])
        rows = sweep.run_sweep("pixel-emd", bar.frames, variants, scheduler=cluster.scheduler_address, progress=False)
        _same_rows(rows, pixel_rows)
        with Client(cluster, set_as_default=False) as client:
            rows = sweep.run_sweep("estmd", target.frames, sweep.vary_frac_bits(fixedpoint.ESTMDConfig.default(), SHIFTS),
                                   track=target.track, warmup=WARMUP, scheduler=client, progress=False)
        _same_rows(rows, estmd_rows)


def _luts(config):
    """Stand-in cost for the hook test only: the sum of the word widths."""
    return {"word_bits": sum(f.width for f in config.formats.values())}


def test_cost_hook_and_report(tmp_path, bar, pixel_rows):
    base = fixedpoint.PixelEMDConfig.default()
    rows = sweep.run_sweep("pixel-emd", bar.frames, sweep.vary_frac_bits(base, SHIFTS), progress=False, cost_fn=_luts)
    assert [r["cost_word_bits"] for r in rows] == [_luts(base.widen(s))["word_bits"] for s in SHIFTS]
    out = tmp_path / "report"
    paths = sweep.write_report(rows + pixel_rows[3:], out, meta={"clip": "moving bar"})
    names = set(os.listdir(out))
    assert {"results.csv", "results.json", "report.md", "sqnr_db.png", "mi_bits.png", "max_err_lsb.png",
            "mask_agreement.png", "pareto_memory_bits_per_pixel.png", "pareto_cost_word_bits.png"} <= names
    assert set(paths) <= names
    for name in names:
        if name.endswith(".png"):
            assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with open(out / "results.csv", newline="") as fh:
        table = list(csv.DictReader(fh))
    assert len(table) == 4 and table[3]["error"] and table[3]["sqnr_db_d"] == ""
    assert float(table[2]["sqnr_db_d"]) == pytest.approx(rows[2]["sqnr_db_d"], rel=1e-15)
    doc = json.loads((out / "results.json").read_text())
    assert doc["meta"] == {"clip": "moving bar"} and len(doc["rows"]) == 4
    report = (out / "report.md").read_text()
    for name in names:
        if name.endswith(".png"):
            assert f"]({name})" in report
    # The cheapest configuration is on the Pareto front; no staging folder is left behind.
    assert "Pareto front for memory_bits_per_pixel" in report
    assert not [n for n in os.listdir(tmp_path) if n.startswith(".")]


def test_validation(bar):
    base = fixedpoint.PixelEMDConfig.default()
    with pytest.raises(ParameterError, match="unknown stage"):
        sweep.vary_stage(base, "nope", [8])
    other = fixedpoint.PixelEMDConfig(golden.PixelEMDParams(h_len=4))
    with pytest.raises(ParameterError, match="float parameters"):
        sweep.run_sweep("pixel-emd", bar.frames, [base, other], progress=False)
    with pytest.raises(ParameterError, match="needs PixelEMDConfig"):
        sweep.run_sweep("pixel-emd", bar.frames, [fixedpoint.ESTMDConfig.default()], progress=False)
    with pytest.raises(ParameterError):
        sweep.run_sweep("pixel-emd", bar.frames, [base], jobs=0, progress=False)
    absolute = sweep.vary_frac_bits(base, [12], absolute=True)[0]
    assert absolute.mode == "absolute" and all(f.frac_bits == 12 for f in absolute.config.formats.values())


def test_cli_end_to_end(tmp_path, capsys):
    out = tmp_path / "sweep"
    rc = main(["sweep", "estmd", "--stimulus", "small_target", "--length", str(T), "--height", str(H),
               "--width", str(W), "--frac-bits=-8,0", "--vary", "output=2", "--warmup", "4",
               "--out", str(out), "--no-progress"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "3 configurations (1 refused)" in text
    with open(out / "results.csv", newline="") as fh:
        table = list(csv.DictReader(fh))
    assert [r["label"] for r in table] == ["output.frac_bits=2", "shift -8", "shift +0"]
    assert table[0]["error"] and not table[1]["error"] and table[1]["hit_rate"] != ""
    assert (out / "report.md").exists() and (out / "pareto_memory_bits_per_pixel.png").exists()


def test_cli_input_file_and_errors(tmp_path, bar, capsys):
    clip = tmp_path / "clip.npy"
    np.save(clip, bar.frames)
    out = tmp_path / "s"
    assert main(["sweep", "pixel-emd", str(clip), "--vary", "d=8,12", "--out", str(out), "--no-progress"]) == 0
    with open(out / "results.csv", newline="") as fh:
        table = list(csv.DictReader(fh))
    assert [r["label"] for r in table] == ["d.frac_bits=8", "d.frac_bits=12"]
    assert float(table[0]["sqnr_db_d"]) < float(table[1]["sqnr_db_d"])
    capsys.readouterr()
    assert main(["sweep", "pixel-emd", str(clip), "--stimulus", "moving_bar", "--out", str(out)]) == 2
    assert main(["sweep", "pixel-emd", "--vary", "nope=3", "--length", "4", "--out", str(out)]) == 2
    assert main(["sweep", "pixel-emd", "--vary", "y=a", "--length", "4", "--out", str(out)]) == 2
    assert "error" in capsys.readouterr().err
    for size in ("8", "8x1", "ax6"):
        assert main(["sweep", "pixel-emd", str(clip), "--vary", "d=8", "--synth", "ecp5-25k", "--synth-size", size,
                     "--out", str(out), "--no-progress"]) == 2
        assert "--synth-size" in capsys.readouterr().err


def test_report_puts_lut4_first_and_plots_no_flag(tmp_path, pixel_rows):
    # Hand-made cost columns: LUT4 is the headline Pareto plot, the boolean flag gets none.
    rows = [dict(r, cost_ff=10 * i + 1, cost_lut4=100 - i, cost_external_stores=False)
            for i, r in enumerate(pixel_rows[:3])]
    out = tmp_path / "r"
    sweep.write_report(rows, out)
    names = set(os.listdir(out))
    assert {"pareto_cost_lut4.png", "pareto_cost_ff.png", "pareto_memory_bits_per_pixel.png"} <= names
    assert "pareto_cost_external_stores.png" not in names
    report = (out / "report.md").read_text()
    assert report.index("Pareto front for cost_lut4") < report.index("Pareto front for cost_ff") \
        < report.index("Pareto front for memory_bits_per_pixel")
    assert "No synthesis cost" not in report


@pytest.mark.slow
def test_cli_synth_cost_columns(tmp_path, capsys, monkeypatch):
    # Two pixel-emd configurations synthesised at 8 x 6 pixels for the ECP5 (about 10 s and 20 s).
    from fpga import synth
    synth.clear_synth_cache()
    out = tmp_path / "sweep"
    args = ["sweep", "pixel-emd", "--stimulus", "moving_bar", "--length", "8", "--height", "24", "--width", "32",
            "--frac-bits=-8,0", "--synth", "ecp5-25k", "--synth-size", "8x6", "--out", str(out), "--no-progress"]
    assert main(args) == 0
    assert "LUT4" in capsys.readouterr().out
    doc = json.loads((out / "results.json").read_text())
    narrow, wide = doc["rows"]
    assert (narrow["label"], wide["label"]) == ("shift -8", "shift +0")
    for r in (narrow, wide):
        for key in ("cost_lut4", "cost_ff", "cost_dsp"):
            assert isinstance(r[key], int) and r[key] > 0, key
        assert isinstance(r["cost_bram"], int) and r["cost_bram"] >= 0
        assert r["cost_external_stores"] is False   # 8 x 6 stores fit the 25k's block RAM
    # 8 fraction bits fewer in every stage: smaller adders, registers and products (products of
    # operands wider than 18 bits take several MULT18X18D).
    assert narrow["cost_lut4"] < wide["cost_lut4"]
    assert narrow["cost_ff"] < wide["cost_ff"]
    assert narrow["cost_dsp"] < wide["cost_dsp"]
    assert (out / "pareto_cost_lut4.png").exists()
    assert "Pareto front for cost_lut4" in (out / "report.md").read_text()
    # The disk cache holds exactly these results; a rerun uses it and synthesises nothing.
    cached = [json.loads(p.read_text()) for p in sorted((out / "synth_cache").iterdir())]
    assert sorted(c["result"]["lut4"] for c in cached) == sorted([narrow["cost_lut4"], wide["cost_lut4"]])
    synth.clear_synth_cache()

    def refuse(*a, **k):
        raise AssertionError("synthesised again despite the cache")
    monkeypatch.setattr(synth, "synthesize", refuse)
    assert main(args) == 0
    again = json.loads((out / "results.json").read_text())["rows"]
    assert [r["cost_lut4"] for r in again] == [narrow["cost_lut4"], wide["cost_lut4"]]


def test_estmd_response_fields_match_direct_computation(target, estmd_rows):
    cfg = fixedpoint.ESTMDConfig.default().widen(-8)
    g = golden.estmd(target.frames, cfg.params).output
    o = fixedpoint.estmd(target.frames, cfg).to_float().output
    row = estmd_rows[0]
    # Straight from the definitions: argmax per frame, the region 40 dB below each frame's peak.
    pg = [np.unravel_index(np.argmax(g[t]), g[t].shape) for t in range(T)]
    po = [np.unravel_index(np.argmax(o[t]), o[t].shape) for t in range(T)]
    scored = [t for t in range(WARMUP, T)]
    same = [pg[t] == po[t] if g[t].max() > 0 and o[t].max() > 0 else (g[t].max() > 0) == (o[t].max() > 0)
            for t in scored]
    near = [max(abs(pg[t][0] - po[t][0]), abs(pg[t][1] - po[t][1])) <= 1 for t in scored]
    assert row["peak_agreement"] == pytest.approx(np.mean(same))
    assert row["peak_agreement_1"] == pytest.approx(np.mean(near))
    both = [t for t in scored if g[t].max() > 0 and o[t].max() > 0]
    assert row["peak_distance_px"] == pytest.approx(np.mean([np.hypot(pg[t][0] - po[t][0], pg[t][1] - po[t][1])
                                                             for t in both]))
    region = np.zeros(g.shape, dtype=bool)
    for t in scored:
        region[t] = g[t] > 0.01 * g[t].max()
    r, q = g[region], o[region]
    assert row["region_sqnr_db_output"] == pytest.approx(10 * np.log10(np.sum(r ** 2) / np.sum((r - q) ** 2)))
    assert row["region_fraction"] == pytest.approx(region.sum() / g[WARMUP:].size)
    assert row["width_sum"] == sum(f.width for f in cfg.formats.values())
    # This clip's region is too small for the MI estimator (tests/test_studies_response.py has one).
    assert region.sum() < 100 and row["region_mi_bits_output"] is None


def test_choose_hand_computed():
    def row(i, hit, sq, mem, widths, **extra):
        return {"index": i, "label": f"c{i}", "pipeline": "estmd", "stage": "*", "mode": "given", "bits": None,
                "error": "", "hit_rate": hit, "sqnr_db_output": sq, "memory_bits_per_pixel": mem,
                "width_sum": widths, "hit_rate_golden": 0.8, **extra}
    rows = [row(0, 0.9, 60.0, 150, 300), row(1, 0.8, 20.0, 80, 200), row(2, 0.85, 40.0, 100, 250),
            row(3, 0.95, 50.0, 80, 210), dict(row(4, 1.0, 99.0, 10, 10), error="refused")]
    assert sweep.choose(rows, min_hit_rate=0.85) == 3            # cheapest memory, then widths
    assert sweep.choose(rows, min_hit_rate=0.5) == 1
    assert sweep.choose(rows, min_sqnr_db=45.0) == 3
    assert sweep.choose(rows, min_hit_rate=0.9, min_sqnr_db=55.0) == 0
    assert sweep.choose(rows, min_hit_rate=0.99) is None
    assert sweep.choose(rows) == 1                                # default: the golden model's 0.8
    assert sweep.requirement(rows)["text"] == "hit rate >= golden model's 0.8"
    # With synthesis, LUT4 decides first.
    syn = [dict(r, cost_lut4=lut, cost_dsp=0) for r, lut in zip(rows, (500, 900, 400, 800, 1))]
    assert sweep.choose(syn, min_hit_rate=0.85) == 2
    assert sweep.choose([dict(r, hit_rate_golden=None) for r in rows]) is None


def _sweep_json(out):
    return json.loads((out / "results.json").read_text())["rows"]


def test_cli_truth_file_equals_the_stimulus_track(tmp_path, capsys):
    # A truth file holding the stimulus's own track, on the same frames (clip frame numbers, with a
    # --frames range that does not start at 0), scores the same hit rates as the stimulus track.
    stim = stimuli.make("small_target", T=16, H=24, W=32)
    np.save(tmp_path / "clip.npy", stim.frames)
    write_truth(tmp_path / "track.csv", stim.track)
    common = ["--frames", "2:16", "--warmup", "3", "--vary", "output=10,14,20", "--fps", str(stim.fps),
              "--no-progress"]
    assert main(["sweep", "estmd", "--stimulus", "small_target", "--width", "32", "--height", "24",
                 "--length", "16", "--out", str(tmp_path / "stim")] + common) == 0
    assert "3 px (Euclidean distance) of the stimulus's own target track" in capsys.readouterr().out
    assert main(["sweep", "estmd", str(tmp_path / "clip.npy"), "--truth", str(tmp_path / "track.csv"),
                 "--radius", "3", "--norm", "euclidean", "--out", str(tmp_path / "file")] + common) == 0
    capsys.readouterr()
    a, b = _sweep_json(tmp_path / "stim"), _sweep_json(tmp_path / "file")
    assert [r["hit_rate"] for r in a] == [r["hit_rate"] for r in b]
    assert len({r["hit_rate"] for r in a}) > 1                    # the rows do differ
    for ra, rb in zip(a, b):
        assert ra == rb
    # Without --radius / --norm a truth file is scored as the real clips: box norm, 6 px.
    assert main(["sweep", "estmd", str(tmp_path / "clip.npy"), "--truth", str(tmp_path / "track.csv"),
                 "--out", str(tmp_path / "box"), "--min-hit-rate", "0.5"] + common) == 0
    text = capsys.readouterr().out
    assert "within 6 px in both row and column (box norm) of truth track" in text
    assert "golden model (float)" in text and "cheapest meeting hit rate >= 0.5" in text
    cfg = fixedpoint.ESTMDConfig.default()
    frames, track = stim.frames[2:], stim.track[2:]
    for r in _sweep_json(tmp_path / "box"):
        o = fixedpoint.estmd(frames, cfg.replace_format("output", frac_bits=r["bits"])).to_float().output
        hits = [o[t].max() > 0 and np.max(np.abs(np.array(np.unravel_index(np.argmax(o[t]), o[t].shape))
                                                 - track[t])) <= 6 for t in range(3, 14)]
        assert r["hit_rate"] == pytest.approx(np.mean(hits))
    names = set(os.listdir(tmp_path / "box"))
    assert {"accuracy.png", "pareto_memory_bits_per_pixel.png", "pareto_width_sum.png", "hit_rate.png",
            "peak_agreement.png", "region_sqnr_db.png"} <= names
    report = (tmp_path / "box" / "report.md").read_text()
    assert "Cheapest configuration meeting hit rate >= 0.5" in report and "| golden model (float) |" in report


def test_cli_truth_errors(tmp_path, capsys):
    stim = stimuli.make("small_target", T=8, H=12, W=16)
    np.save(tmp_path / "clip.npy", stim.frames)
    write_truth(tmp_path / "late.csv", np.full((2, 2), 5.0), first_frame=50)
    (tmp_path / "bad.csv").write_text("t,y,x\n1,2,3\n")
    base = ["sweep", "estmd", str(tmp_path / "clip.npy"), "--out", str(tmp_path / "o"), "--vary", "output=16"]
    assert main(base + ["--truth", str(tmp_path / "late.csv")]) == 2
    assert "--warmup 10 leaves none of the clip's 8 frames to score" in capsys.readouterr().err
    assert main(base + ["--truth", str(tmp_path / "late.csv"), "--warmup", "2"]) == 2
    assert "no listed frame (it lists 50..51)" in capsys.readouterr().err
    assert main(base + ["--truth", str(tmp_path / "bad.csv")]) == 2
    assert "the first line must be 'frame,row,col'" in capsys.readouterr().err
    assert main(base + ["--min-hit-rate", "0.5"]) == 2
    assert "--min-hit-rate needs a target track" in capsys.readouterr().err
    assert main(base + ["--radius", "2"]) == 2
    assert "give --truth FILE" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
