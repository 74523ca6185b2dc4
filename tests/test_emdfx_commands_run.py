"""Tests of emdfx/commands/run.py's streaming: --save, --dtype, --chunk, chunked == single-chunk
results, bounded memory (the model only ever sees chunks; no clip-length array is allocated),
frame counts that are unknown or wrong up front, progress lines."""

import contextlib
import json
import os
import re
import tracemalloc

import numpy as np
import pytest

import fixedpoint
import golden
from emdfx import cli
from emdfx.commands import run as run_cmd
from emdfx.io import ClipReader
from emdfx.models import SPEC_ATTRIBUTES, open_model
from testvectors import stimuli


@pytest.fixture(scope="module")
def clips(tmp_path_factory):
    folder = tmp_path_factory.mktemp("clips")
    bar = stimuli.moving_bar(T=14, H=20, W=24, direction="right").frames
    target = stimuli.small_target(T=15, H=24, W=32).frames
    np.save(folder / "bar.npy", bar)
    np.save(folder / "target.npy", target)
    return {"pixel-emd": (folder / "bar.npy", bar), "estmd": (folder / "target.npy", target)}


def load(out):
    with np.load(os.path.join(out, "result.npz")) as z:
        data = {k: z[k] for k in z.files}
    data["metadata"] = json.loads(str(data["metadata"]))
    return data


def quiet(*args):
    return ["run", *map(str, args), "--panels", "0", "--no-animation"]


def test_default_save_is_the_final_outputs_in_float32(tmp_path, clips):
    path, frames = clips["pixel-emd"]
    assert cli.main(quiet("pixel-emd", path, "--out", tmp_path / "p")) == 0
    data = load(tmp_path / "p")
    assert sorted(data) == ["c", "d", "dh", "dv", "metadata"]    # no intermediate stage, no frames
    ref = golden.pixel_emd(frames)
    for name in ("c", "d", "dh", "dv"):
        assert data[name].dtype == np.float32
        np.testing.assert_array_equal(data[name], getattr(ref, name).astype(np.float32))
    assert data["metadata"]["saved"] == ["c", "d", "dh", "dv"] and data["metadata"]["dtype"] == "float32"
    path, frames = clips["estmd"]
    assert cli.main(quiet("estmd", path, "--out", tmp_path / "e", "--dtype", "float64")) == 0
    data = load(tmp_path / "e")
    assert sorted(data) == ["metadata", "output", "peak"]        # peak is always saved
    ref = golden.estmd(frames)
    np.testing.assert_array_equal(data["output"], ref.output)
    np.testing.assert_array_equal(data["peak"], run_cmd.estmd_peaks(ref.output))
    # Every member is deflated.
    import zipfile
    with zipfile.ZipFile(tmp_path / "e" / "result.npz") as zf:
        assert {i.compress_type for i in zf.infolist()} == {zipfile.ZIP_DEFLATED}


def test_save_names_frames_and_int_words(tmp_path, clips):
    path, frames = clips["estmd"]
    out = tmp_path / "fixed"
    assert cli.main(quiet("estmd", path, "--out", out, "--model", "fixed", "--save", "output_int,lmc,frames")) == 0
    data = load(out)
    assert sorted(data) == ["frames", "lmc", "metadata", "output_int", "peak"]
    ref = fixedpoint.estmd(frames, fixedpoint.ESTMDConfig.default())
    np.testing.assert_array_equal(data["output_int"], ref.output)
    assert data["output_int"].dtype == np.int64                   # words stay exact
    np.testing.assert_array_equal(data["lmc"], ref.to_float().lmc.astype(np.float32))
    np.testing.assert_array_equal(data["frames"], frames)
    out = tmp_path / "all"
    assert cli.main(quiet("pixel-emd", clips["pixel-emd"][0], "--out", out, "--save", "all")) == 0
    assert sorted(load(out)) == sorted(SPEC_ATTRIBUTES["pixel-emd"] + ("metadata",))


@pytest.mark.parametrize("argv,match", [
    (["--save", "c,bogus"], r"--save 'c,bogus': unknown name\(s\) bogus; valid for pixel-emd \(golden model\): "
                            r"all, mask, hx, gx, dh, dv, ch, cv, c, d, frames$"),
    (["--save", "c_int"], "unknown name"),                        # words exist in the fixed model only
    (["--save", ","], "no names"),
    (["--dtype", "float16"], "invalid choice"),
    (["--chunk", "0"], "--chunk must be >= 1"),
])
def test_bad_save_dtype_chunk_exit_2(tmp_path, clips, capsys, argv, match):
    import re

    out = tmp_path / "x"
    # argparse refuses a bad choice itself (SystemExit 2); the rest is ours (exit code 2).
    with pytest.raises(SystemExit) if "--dtype" in argv else contextlib.nullcontext():
        code = cli.main(quiet("pixel-emd", clips["pixel-emd"][0], "--out", out) + argv)
        assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert re.search(match, err[-1]), err
    assert not out.exists()


@pytest.mark.parametrize("pipeline,model,extra", [
    ("pixel-emd", "golden", []), ("pixel-emd", "golden", ["--config", "n8"]),
    ("pixel-emd", "fixed", []), ("estmd", "golden", []), ("estmd", "fixed", []),
])
def test_chunked_run_writes_the_single_chunk_arrays(tmp_path, clips, pipeline, model, extra):
    path, frames = clips[pipeline]
    if extra:   # the causal 8-neighbourhood (no look-ahead) with the recursive filters
        cfg = tmp_path / "n8.toml"
        cfg.write_text('[params]\nneighborhood = 8\nfilters = "recursive"\n')
        extra = ["--config", str(cfg)]
    names = SPEC_ATTRIBUTES[pipeline] + ((tuple(f"{n}_int" for n in SPEC_ATTRIBUTES[pipeline])) if model == "fixed" else ())
    common = ["--model", model, "--save", ",".join(("frames",) + names), "--dtype", "float64", *extra]
    results = {}
    for chunk in (1, 4, 1000):
        out = tmp_path / f"chunk{chunk}"
        assert cli.main(["run", pipeline, str(path), "--out", str(out), "--chunk", str(chunk), "--panels", "2",
                         *common]) == 0
        results[chunk] = load(out)
        assert results[chunk]["metadata"]["chunk_frames"] == chunk
        assert sorted(os.listdir(out))[0] == "animation.mp4"
    for chunk in (1, 4):
        assert sorted(results[chunk]) == sorted(results[1000])
        for name in results[1000]:
            if name != "metadata":
                np.testing.assert_array_equal(results[chunk][name], results[1000][name], err_msg=name)
    np.testing.assert_array_equal(results[4]["frames"], frames)


def test_model_sees_only_chunks_and_nothing_clip_long_is_allocated(tmp_path, monkeypatch):
    # A clip 100 chunks long: the stepper is handed chunks of at most --chunk frames, and the
    # whole run (reading, model, saving, zipping) never holds an array with the clip's length.
    T, H, W, chunk = 400, 32, 48, 4
    rng = np.random.default_rng(0)
    frames = rng.integers(0, 256, (T, H, W), dtype=np.uint8)
    path = tmp_path / "long.npy"
    np.save(path, frames)
    seen = []
    process = golden.PixelEMDStepper.process

    def counting(self, chunk_frames, last=False):
        seen.append(0 if chunk_frames is None else chunk_frames.shape[0])
        result = process(self, chunk_frames, last)
        assert result.mask.shape[0] <= chunk + self.lag
        return result

    monkeypatch.setattr(golden.PixelEMDStepper, "process", counting)
    argv = quiet("pixel-emd", path, "--out", tmp_path / "warm", "--chunk", chunk)
    assert cli.main(argv) == 0                                   # warm-up: imports and caches
    seen.clear()
    tracemalloc.start()
    try:
        assert cli.main(quiet("pixel-emd", path, "--out", tmp_path / "out", "--chunk", chunk, "--save", "all")) == 0
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert max(seen) <= chunk and sum(seen) == T
    one_float64_clip_array = T * H * W * 8                       # 4.9 MB; the old run held 13 of them
    assert peak < one_float64_clip_array / 2, peak
    assert load(tmp_path / "out")["c"].shape == (T, H, W)


class _Liar(ClipReader):
    """A reader whose frame count up front is wrong (or unknown), as a video container's can be."""

    def __init__(self, frames, claimed):
        self._frames = frames
        self.path = "liar.mp4"
        self.height, self.width = frames.shape[1:]
        self.fps = 30.0
        self.n_frames = claimed
        self.n_frames_exact = False

    def chunks(self, size):
        for a in range(0, self._frames.shape[0], size):
            yield self._frames[a:a + size]


@pytest.mark.parametrize("claimed", [5, 40])
def test_panels_drawn_during_the_pass_for_a_wrong_frame_count(tmp_path, clips, claimed, capsys):
    # --jobs 2: the ESTMD panels of the frames chosen from the container's count are drawn in a
    # process of their own during the pass; when the count was wrong, those of the frames chosen
    # at the end are drawn here and the others removed: the panels of --jobs 1, byte for byte.
    _, frames = clips["estmd"]
    outs = {}
    for jobs in (1, 2):
        run = open_model("estmd", "fixed", names=("output",))
        outs[jobs] = tmp_path / f"j{jobs}"
        paths, _, T = run_cmd.stream_run(str(outs[jobs]), "estmd", _Liar(frames, claimed), run, chunk=3, panels=3,
                                         threads=jobs)
        assert [os.path.basename(p) for p in paths["panels"]] == ["panel_0002.png", "panel_0007.png", "panel_0012.png"]
    assert sorted(os.listdir(outs[1])) == sorted(os.listdir(outs[2]))
    for name in os.listdir(outs[1]):
        if name.endswith((".png", ".mp4")):
            assert (outs[1] / name).read_bytes() == (outs[2] / name).read_bytes(), name
    # Guessed from 5 frames: 0, 2, 4 (frame 2 kept, 0 and 4 removed); from 40: 6, 20, 33 (none kept).
    err = capsys.readouterr().err
    assert bool(re.search(r"^panel 1/3: panel_0002\.png \([\d.]+ s, during the pass\)$", err, re.M)) == (claimed == 5)
    assert err.count("during the pass") == (claimed == 5)


@pytest.mark.parametrize("claimed", [None, 5, 40])
def test_wrong_or_unknown_frame_count(tmp_path, clips, claimed, capsys):
    _, frames = clips["pixel-emd"]
    run = open_model("pixel-emd", "golden", names=("c", "d", "dh", "dv"))
    out = tmp_path / "out"
    paths, lines, T = run_cmd.stream_run(str(out), "pixel-emd", _Liar(frames, claimed), run, chunk=3, panels=3,
                                         animate=False)
    assert T == frames.shape[0]
    # The panels are spread over the frames actually read, not over the claimed count.
    assert [os.path.basename(p) for p in paths["panels"]] == ["panel_0002.png", "panel_0007.png", "panel_0011.png"]
    np.testing.assert_array_equal(load(out)["c"], golden.pixel_emd(frames).c.astype(np.float32))
    err = capsys.readouterr().err
    assert f"{T}/{claimed if claimed and claimed >= T else '?'} frames" in err


def test_progress_lines_when_stderr_is_not_a_terminal(tmp_path, clips, capsys):
    path, frames = clips["estmd"]
    assert cli.main(quiet("estmd", path, "--out", tmp_path / "o", "--chunk", "5")) == 0
    err = capsys.readouterr().err.splitlines()
    assert "in chunks of 5 frames" in err[0]
    last = [ln for ln in err if ln.startswith("estmd (golden): ")][-1]
    assert last.startswith(f"estmd (golden): {frames.shape[0]}/{frames.shape[0]} frames, ") and last.endswith("frames/s")


def test_one_frame_clip_refused_before_the_model(tmp_path, monkeypatch, capsys):
    path = tmp_path / "one.npy"
    np.save(path, np.zeros((1, 8, 8), np.uint8))
    monkeypatch.setattr(golden.ESTMDStepper, "process", lambda *a, **k: pytest.fail("the model ran"))
    assert cli.main(quiet("estmd", path, "--out", tmp_path / "o")) == 2
    assert "at least 2 are needed" in capsys.readouterr().err


def test_thesis_preset_runs_whole_clip(tmp_path, clips, capsys):
    path, frames = clips["pixel-emd"]
    out = tmp_path / "thesis"
    assert cli.main(quiet("pixel-emd", path, "--out", out, "--preset", "thesis", "--chunk", "3",
                          "--save", "all", "--dtype", "float64")) == 0
    assert "whole-clip" in capsys.readouterr().err
    data = load(out)
    ref = golden.pixel_emd(frames, golden.PixelEMDParams.thesis())
    for name in SPEC_ATTRIBUTES["pixel-emd"]:
        np.testing.assert_array_equal(data[name], getattr(ref, name))


@pytest.mark.parametrize("jobs", [1, 2])
def test_truth_reaches_the_panels_and_the_animation(tmp_path, clips, monkeypatch, jobs):
    """--truth FILE: clip frame numbers, so with --frames 3:15 run frame t shows clip frame 3 + t's row."""
    from emdfx import pictures
    from emdfx_base.truth import write_truth
    path, frames = clips["estmd"]
    track = np.full((frames.shape[0], 2), np.nan)
    track[5] = [7.0, 9.5]
    track[8] = [10.0, 12.0]
    write_truth(tmp_path / "track.csv", track)
    seen = {}
    panel, movie = pictures.estmd_panel, pictures.estmd_movie

    def spy_panel(*args, t=None, truth=None, **kw):
        seen[("panel", t)] = None if truth is None else list(truth)
        return panel(*args, t=t, truth=truth, **kw)

    def spy_movie(*args, truth=None, **kw):   # called per chunk, or per frame at --jobs > 1
        seen.setdefault("movie", []).append(truth.copy())
        return movie(*args, truth=truth, **kw)

    monkeypatch.setattr(pictures, "estmd_panel", spy_panel)
    monkeypatch.setattr(pictures, "estmd_movie", spy_movie)
    # The spy sees this process's drawing only (the movie's process: test_the_movie_process_*).
    monkeypatch.setattr(run_cmd, "MOVIE_PROCESS", False)
    out = tmp_path / "t"
    assert cli.main(["run", "estmd", str(path), "--out", str(out), "--frames", "3:15", "--panel-frames", "2,5",
                     "--truth", str(tmp_path / "track.csv"), "--jobs", str(jobs)]) == 0
    assert seen[("panel", 2)] == [7.0, 9.5] and seen[("panel", 5)] == [10.0, 12.0]
    want = np.full((12, 2), np.nan)
    want[2], want[5] = [7.0, 9.5], [10.0, 12.0]
    np.testing.assert_array_equal(np.concatenate(seen["movie"]), want)
    assert "nothing scored" in (out / "summary.txt").read_text()   # both truth frames are in the warm-up
    assert load(out)["metadata"]["truth"] == str(tmp_path / "track.csv")


# --- --jobs: cores, the same results for any N --------------------------------------------------

def _summary_without_times(out):
    """summary.txt without the lines that hold a time (the model time, the total)."""
    return [ln for ln in (out / "summary.txt").read_text().splitlines()
            if not ln.startswith("model time:") and " s in all)" not in ln]


@pytest.mark.parametrize("pipeline,model", [("estmd", "fixed"), ("pixel-emd", "fixed"), ("estmd", "golden")])
def test_any_jobs_gives_the_same_result_and_summary(tmp_path, clips, pipeline, model):
    # --jobs 1 runs the model, the saving and the deflate in turn in one thread; --jobs N the
    # kernels on N threads and each chunk's saving beside the next chunk's model: every saved
    # array, the panels' inputs and the summary are the same.
    path, _ = clips[pipeline]
    results = {}
    for jobs in (1, 2, 3):
        out = tmp_path / f"j{jobs}"
        assert cli.main(["run", pipeline, str(path), "--out", str(out), "--model", model, "--jobs", str(jobs),
                         "--chunk", "3", "--save", "all,frames", "--panels", "2", "--no-animation"]) == 0
        results[jobs] = (load(out), _summary_without_times(out), sorted(os.listdir(out)))
    ref, ref_summary, ref_files = results[1]
    assert any("respond" in ln or "mean dh" in ln for ln in ref_summary)
    for jobs in (2, 3):
        data, summary, files = results[jobs]
        assert summary == ref_summary and files == ref_files
        assert sorted(data) == sorted(ref)
        for name in ref:
            if name != "metadata":
                np.testing.assert_array_equal(data[name], ref[name], err_msg=f"--jobs {jobs}: {name}")


@pytest.mark.parametrize("pipeline,chunk", [("estmd", 4), ("pixel-emd", 4), ("pixel-emd", 1)])
def test_any_jobs_gives_the_same_pictures(tmp_path, clips, pipeline, chunk):
    # --jobs 2 reads the clip ahead in a thread, draws the panels in a process of their own during
    # the pass (the pixelEMD's outputs a frame behind its input: with chunks of 1 its first chunk
    # has none) and the animation's frames in threads after it (the ESTMD's in a process during
    # it): the same panel PNGs, the same files and arrays.
    path, _ = clips[pipeline]
    outs = {}
    for jobs in (1, 2):
        outs[jobs] = tmp_path / f"j{jobs}"
        assert cli.main(["run", pipeline, str(path), "--out", str(outs[jobs]), "--model", "fixed", "--jobs", str(jobs),
                         "--chunk", str(chunk), "--panels", "3"]) == 0
    names = sorted(os.listdir(outs[1]))
    assert names == sorted(os.listdir(outs[2])) and len([n for n in names if n.startswith("panel_")]) == 3
    assert "animation.mp4" in names
    for name in names:
        if name.startswith("panel_"):
            assert (outs[1] / name).read_bytes() == (outs[2] / name).read_bytes(), name
    ref, data = load(outs[1]), load(outs[2])
    assert sorted(ref) == sorted(data)
    for name in ref:
        if name != "metadata":
            np.testing.assert_array_equal(data[name], ref[name], err_msg=name)
    assert _summary_without_times(outs[1]) == _summary_without_times(outs[2])


def test_the_animation_frames_are_the_same_for_any_jobs(clips, monkeypatch):
    # The frames piped to the encoder, drawn in the caller (--jobs 1) or ahead in a thread.
    path, _ = clips["estmd"]
    got = {}

    def keep(path, frames, fps):
        got[jobs] = [img.copy() for img in frames()]
        return None

    monkeypatch.setattr(run_cmd.pictures, "animation", keep)
    monkeypatch.setattr(run_cmd, "MOVIE_PROCESS", False)   # its frames in this process, in threads
    for jobs in (1, 2):
        assert cli.main(["run", "estmd", str(path), "--out", str(path.parent / f"anim{jobs}"), "--model", "fixed",
                         "--jobs", str(jobs), "--chunk", "4", "--panels", "1"]) == 0
    assert len(got[1]) == len(got[2]) == 15
    for a, b in zip(got[1], got[2]):
        np.testing.assert_array_equal(a, b)


def interrupt_the_model(monkeypatch, calls, at_chunk):
    """Ctrl-C in the integer ESTMD's ``at_chunk``-th chunk (each call appended to ``calls``)."""
    process = fixedpoint.ESTMDStepper.process

    def interrupted(self, frames, last=False):
        calls.append(1)
        if len(calls) == at_chunk:
            raise KeyboardInterrupt
        return process(self, frames, last)

    monkeypatch.setattr(fixedpoint.ESTMDStepper, "process", interrupted)


@pytest.mark.parametrize("jobs", [1, 2])
@pytest.mark.parametrize("where", ["model", "saving", "reading", "animation"])
def test_an_interrupted_run_leaves_no_partial_output(tmp_path, clips, monkeypatch, jobs, where):
    # Ctrl-C in the model (the main thread), in the saving of a chunk (its thread at --jobs 2,
    # handed to the main thread), in the reading of the clip (its thread at --jobs 2) or in the
    # animation (its frames drawn in a thread at --jobs 2, the panels beside it): nothing is left
    # in the output's folder, and every thread stops.
    import threading

    path, _ = clips["estmd"]
    calls = []
    pictured = where == "animation"
    if where == "reading":
        original = type(run_cmd.open_clip(str(path))).chunks

        def interrupted(self, size):
            for i, frames in enumerate(original(self, size)):
                calls.append(1)
                if i == 2:
                    raise KeyboardInterrupt
                yield frames

        monkeypatch.setattr(type(run_cmd.open_clip(str(path))), "chunks", interrupted)
    elif where == "animation":
        movie = run_cmd.pictures.estmd_movie

        def interrupted(*a, **k):
            calls.append(1)
            if len(calls) == 2:
                raise KeyboardInterrupt
            return movie(*a, **k)

        monkeypatch.setattr(run_cmd.pictures, "estmd_movie", interrupted)
        monkeypatch.setattr(run_cmd, "MOVIE_PROCESS", False)   # drawn in this process (the other: below)
    elif where == "model":
        interrupt_the_model(monkeypatch, calls, at_chunk=3)
    else:
        add = run_cmd.Summary.add

        def interrupted(self, arrays):
            calls.append(1)
            if len(calls) == 2:
                raise KeyboardInterrupt
            return add(self, arrays)

        monkeypatch.setattr(run_cmd.Summary, "add", interrupted)
    before = set(threading.enumerate())
    argv = ["run", "estmd", str(path), "--out", str(tmp_path / "out"), "--model", "fixed", "--jobs", str(jobs),
            "--chunk", "2"] + ([] if pictured else ["--panels", "0", "--no-animation"])
    assert cli.main(argv) == 130   # cli.main's exit code for an interrupt
    # (the animation's frames are drawn a few at a time at --jobs 2: more may have started)
    assert len(calls) == (3 if where in ("model", "reading") else 2) or (where == "animation" and jobs > 1)
    assert os.listdir(tmp_path) == []
    assert not [t for t in set(threading.enumerate()) - before if t.name.startswith("emdfx-run")]


def _movie_workers():
    """The ``emdfx.movie_worker`` processes whose parent is this process."""
    found = []
    for pid in os.listdir("/proc"):
        try:
            with open(f"/proc/{pid}/stat") as fh:
                ppid = int(fh.read().rsplit(")", 1)[1].split()[1])
            with open(f"/proc/{pid}/cmdline", "rb") as fh:
                cmd = fh.read()
        except (OSError, ValueError, IndexError):
            continue
        if ppid == os.getpid() and b"emdfx.movie_worker" in cmd:
            found.append(int(pid))
    return found


@pytest.mark.parametrize("truth", [False, True])
def test_the_movie_process_writes_the_same_mp4(tmp_path, clips, monkeypatch, truth):
    # --jobs 2: the ESTMD movie drawn and encoded in a process of its own during the model's pass
    # (emdfx.movie_worker) gives the MP4 of --jobs 1, drawn after the pass in this process, byte
    # for byte (the same frames into the same encoder); with a truth track the target is in it.
    from emdfx import movie_worker
    from emdfx_base.truth import write_truth

    path, frames = clips["estmd"]
    started = []
    init = movie_worker.MovieProcess.__init__

    def spy(self, *a, **k):
        started.append(1)
        return init(self, *a, **k)

    monkeypatch.setattr(movie_worker.MovieProcess, "__init__", spy)
    tracks = []
    build = run_cmd.truth_track

    def counted(*a, **k):
        tracks.append(a[2])
        return build(*a, **k)

    monkeypatch.setattr(run_cmd, "truth_track", counted)
    extra = ["--save", "output", "--dtype", "float64"]
    if truth:
        track = np.full((frames.shape[0], 2), np.nan)
        track[4], track[9] = [7.0, 9.5], [10.0, 12.0]
        write_truth(tmp_path / "track.csv", track)
        extra = ["--truth", str(tmp_path / "track.csv")]
    outs = {}
    for jobs in (1, 2):
        outs[jobs] = tmp_path / f"j{jobs}"
        assert cli.main(["run", "estmd", str(path), "--out", str(outs[jobs]), "--model", "fixed", "--jobs", str(jobs),
                         "--chunk", "3", "--panels", "2"] + extra) == 0
    assert started == [1, 1]   # at --jobs 2 only: the movie's and the panels' processes
    # The truth track built once per run, for the known frame count (not once per chunk).
    assert tracks == ([frames.shape[0]] * 2 if truth else [])
    assert (outs[1] / "animation.mp4").read_bytes() == (outs[2] / "animation.mp4").read_bytes()
    assert sorted(os.listdir(outs[1])) == sorted(os.listdir(outs[2]))
    for name in os.listdir(outs[1]):
        if name.startswith("panel_"):
            assert (outs[1] / name).read_bytes() == (outs[2] / name).read_bytes(), name
    if truth:   # the truth's squares are drawn: not the movie without them
        plain = tmp_path / "plain"
        assert cli.main(["run", "estmd", str(path), "--out", str(plain), "--model", "fixed", "--jobs", "2",
                         "--chunk", "3", "--panels", "0"]) == 0
        assert (plain / "animation.mp4").read_bytes() != (outs[2] / "animation.mp4").read_bytes()
    assert _movie_workers() == []


def test_a_failed_movie_process_falls_back_to_drawing_here(tmp_path, clips, monkeypatch, capsys):
    from emdfx import movie_worker

    path, _ = clips["estmd"]

    def failed(self):
        self.abort()
        self.error = "a failure for the test"
        return False

    monkeypatch.setattr(movie_worker.MovieProcess, "finish", failed)
    outs = {}
    for jobs in (1, 2):
        outs[jobs] = tmp_path / f"j{jobs}"
        assert cli.main(["run", "estmd", str(path), "--out", str(outs[jobs]), "--model", "fixed", "--jobs", str(jobs),
                         "--chunk", "3", "--panels", "2"]) == 0
    err = capsys.readouterr().err
    assert "animation: the drawing process failed (a failure for the test); drawing it here" in err
    assert "panels: the drawing process failed (a failure for the test); drawing them here" in err
    assert sorted(os.listdir(outs[1])) == sorted(os.listdir(outs[2]))
    for name in os.listdir(outs[1]):
        if name.endswith((".png", ".mp4")):
            assert (outs[1] / name).read_bytes() == (outs[2] / name).read_bytes(), name
    assert _movie_workers() == []


def test_an_interrupted_run_stops_the_movie_process(tmp_path, clips, monkeypatch):
    # Ctrl-C in the model while the movie's process draws: nothing left, no process left.
    path, _ = clips["estmd"]
    interrupt_the_model(monkeypatch, [], at_chunk=4)
    argv = ["run", "estmd", str(path), "--out", str(tmp_path / "out"), "--model", "fixed", "--jobs", "2",
            "--chunk", "2", "--panels", "3"]   # the movie's and the panels' processes
    assert cli.main(argv) == 130
    assert os.listdir(tmp_path) == []
    assert _movie_workers() == []


def test_default_jobs_is_the_cpu_affinity(monkeypatch):
    from emdfx.commands import run_many

    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 3, 5}, raising=False)
    assert run_many.default_jobs() == 3
    args = cli.build_parser().parse_args(["run", "estmd", "x.npy", "--out", "o"])
    assert args.jobs is None   # resolved to default_jobs() when the run starts
