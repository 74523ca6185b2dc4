"""Tests of the emdfx command line: run, demo, --help, exit codes and atomic outputs."""

import json
import os
import subprocess
import sys

import imageio_ffmpeg
import numpy as np
import pytest

import golden
from emdfx import cli
from emdfx.commands import run as run_cmd
from emdfx.io import read_clip
from testvectors import stimuli

PIXEL = ("mask", "hx", "gx", "dh", "dv", "ch", "cv", "c", "d")
ESTMD = ("photoreceptor", "lmc", "f_on", "f_off", "li_on", "li_off", "output")


@pytest.fixture(scope="module")
def bar_clip(tmp_path_factory):
    stim = stimuli.moving_bar(T=12, H=20, W=24, direction="right")
    path = tmp_path_factory.mktemp("clips") / "bar.npy"
    np.save(path, stim.frames)
    return path, stim.frames


@pytest.fixture(scope="module")
def target_clip(tmp_path_factory):
    stim = stimuli.small_target(T=16, H=24, W=32)
    path = tmp_path_factory.mktemp("clips") / "target.npy"
    np.save(path, stim.frames)
    return path, stim.frames


def load(out):
    with np.load(os.path.join(out, "result.npz")) as z:
        data = {k: z[k] for k in z.files}
    data["metadata"] = json.loads(str(data["metadata"]))
    return data


def files(out):
    return sorted(os.listdir(out))


def test_run_pixel_emd_equals_golden(tmp_path, bar_clip, capsys):
    path, frames = bar_clip
    out = tmp_path / "out"
    assert cli.main(["run", "pixel-emd", str(path), "--out", str(out), "--save", "all,frames",
                     "--dtype", "float64"]) == 0
    data = load(out)
    ref = golden.pixel_emd(frames, golden.PixelEMDParams.streaming())
    for name in PIXEL:
        assert data[name].shape == frames.shape and data[name].dtype == np.float64
        np.testing.assert_array_equal(data[name], getattr(ref, name))
    np.testing.assert_array_equal(data["frames"], frames)
    meta = data["metadata"]
    assert meta["model"] == "golden" and meta["params"]["preset"] == "streaming"
    assert meta["fps"] == 30.0 and meta["fps_source"] == "default"
    assert files(out) == ["animation.mp4", "panel_0001.png", "panel_0004.png", "panel_0007.png",
                          "panel_0010.png", "result.npz", "summary.txt"]
    for name in files(out):
        assert os.path.getsize(out / name) > 0
    printed = capsys.readouterr().out
    assert "mean dh +" in printed and "net image motion rightward" in printed  # the bar moves right
    assert "precedence: --fps > --set fps= > the config's fps > the video's own rate > the default" in printed
    assert f"wrote {out}" in printed


def test_run_thesis_preset_frames_and_panel_frames(tmp_path, bar_clip):
    path, frames = bar_clip
    out = tmp_path / "thesis"
    args = ["run", "pixel-emd", str(path), "--out", str(out), "--preset", "thesis", "--frames", "2:10",
            "--panel-frames", "1,3", "--no-animation", "--save", "all,frames", "--dtype", "float64"]
    assert cli.main(args) == 0
    data = load(out)
    ref = golden.pixel_emd(frames[2:10], golden.PixelEMDParams.thesis())
    for name in PIXEL:
        np.testing.assert_array_equal(data[name], getattr(ref, name))
    np.testing.assert_array_equal(data["frames"], frames[2:10])
    assert data["metadata"]["frame_range"] == "2:10"
    assert files(out) == ["panel_0001.png", "panel_0003.png", "result.npz", "summary.txt"]


def test_run_estmd_equals_golden(tmp_path, target_clip):
    path, frames = target_clip
    out = tmp_path / "estmd"
    assert cli.main(["run", "estmd", str(path), "--out", str(out), "--fps", "60", "--panels", "2",
                     "--save", "all", "--dtype", "float64"]) == 0
    data = load(out)
    ref = golden.estmd(frames, golden.ESTMDParams(fps=60.0))
    for name in ESTMD:
        assert data[name].shape == frames.shape
        np.testing.assert_array_equal(data[name], getattr(ref, name))
    # peak: argmax per frame, NaN while the output is still all zero
    for t in range(frames.shape[0]):
        o = ref.output[t]
        if o.max() > 0:
            assert tuple(data["peak"][t]) == np.unravel_index(np.argmax(o), o.shape)
        else:
            assert np.isnan(data["peak"][t]).all()
    assert data["metadata"]["fps_source"] == "--fps"
    assert files(out) == ["animation.mp4", "panel_0004.png", "panel_0012.png", "result.npz", "summary.txt"]


def test_run_config_and_video_fps(tmp_path, bar_clip):
    _, frames = bar_clip
    video = tmp_path / "bar.mp4"
    h, w = frames.shape[1:]
    cmd = [imageio_ffmpeg.get_ffmpeg_exe(), "-v", "error", "-y", "-f", "rawvideo", "-pix_fmt", "gray",
           "-s", f"{w}x{h}", "-r", "25", "-i", "-", "-c:v", "libx264", "-pix_fmt", "yuv420p", str(video)]
    subprocess.run(cmd, input=frames.tobytes(), check=True)
    cfg = tmp_path / "rec.toml"
    cfg.write_text('pipeline = "pixel-emd"\n[params]\nfilters = "recursive"\n')
    out = tmp_path / "video"
    assert cli.main(["run", "pixel-emd", str(video), "--out", str(out), "--config", str(cfg), "--panels", "0",
                     "--no-animation", "--save", "hx,frames", "--dtype", "float64"]) == 0
    data = load(out)
    assert data["metadata"]["fps"] == 25.0 and data["metadata"]["fps_source"] == "video"
    ref = golden.pixel_emd(data["frames"], golden.PixelEMDParams.streaming(filters="recursive", fps=25.0))
    np.testing.assert_array_equal(data["hx"], ref.hx)
    out2 = tmp_path / "video2"
    assert cli.main(["run", "pixel-emd", str(video), "--out", str(out2), "--config", str(cfg), "--fps", "50",
                     "--panels", "0", "--no-animation", "--save", "hx"]) == 0
    data2 = load(out2)
    assert data2["metadata"]["fps"] == 50.0 and data2["metadata"]["fps_source"] == "--fps"
    assert not np.array_equal(data2["hx"], data["hx"])  # the recursive filters follow the rate


def test_rerun_into_an_existing_out_holds_exactly_one_run(tmp_path, bar_clip, target_clip):
    """Issue 12: a re-run left 8 old panels of another clip beside the new results."""
    out = tmp_path / "out"
    assert cli.main(["run", "estmd", str(target_clip[0]), "--out", str(out), "--panels", "8", "--no-animation"]) == 0
    assert len([f for f in files(out) if f.startswith("panel_")]) == 8
    assert cli.main(["run", "pixel-emd", str(bar_clip[0]), "--out", str(out), "--panels", "1",
                     "--no-animation"]) == 0
    meta = load(out)["metadata"]
    assert meta["pipeline"] == "pixel-emd"
    assert files(out) == [f"panel_{meta['panels'][0]:04d}.png", "result.npz", "summary.txt"]
    assert sorted(os.listdir(tmp_path)) == ["out"]  # no staging or old folder left


def test_out_folder_that_is_not_an_emdfx_output_is_refused(tmp_path, bar_clip, capsys):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    assert cli.main(["run", "pixel-emd", str(bar_clip[0]), "--out", str(out), "--no-animation"]) == 2
    err = capsys.readouterr().err
    assert "is not an emdfx output" in err and err.count("\n") == 1
    assert files(out) == ["notes.txt"] and sorted(os.listdir(tmp_path)) == ["mine"]


def test_out_whose_parent_is_not_writable(tmp_path, bar_clip, capsys, monkeypatch):
    """--out writable, parent not (issue 12: PermissionError after the compute)."""
    import emdfx_base.atomic as atomic

    parent = tmp_path / "ro"
    (parent / "out").mkdir(parents=True)
    (parent / "out" / "result.npz").write_text("old run")
    # The tests run as root, for whom chmod does not bite: make the parent read-only to emdfx.
    monkeypatch.setattr(atomic, "_writable", lambda folder: os.path.abspath(folder) != str(parent))
    assert cli.main(["run", "pixel-emd", str(bar_clip[0]), "--out", str(parent / "out"), "--panels", "1"]) == 0
    assert files(parent / "out") == ["animation.mp4", "panel_0006.png", "result.npz", "summary.txt"]
    assert sorted(os.listdir(parent)) == ["out"]
    # A new --out in that parent: refused before the model runs.
    calls = []
    monkeypatch.setattr(run_cmd, "open_model", lambda *a, **k: calls.append(1))
    assert cli.main(["run", "pixel-emd", str(bar_clip[0]), "--out", str(parent / "new")]) == 2
    assert "is not writable" in capsys.readouterr().err and not calls
    assert sorted(os.listdir(parent)) == ["out"]


def test_sigterm_during_run_leaves_nothing_and_exits_143(tmp_path, bar_clip):
    """SIGTERM mid-run (issue 12: a hidden staging folder with a truncated result.npz stayed)."""
    import signal
    import time

    flag = tmp_path / "writing"
    out = tmp_path / "out"
    # A hook: the child stops inside the staging folder, after a panel is written, and says so.
    code = (
        "import sys, time\n"
        "from emdfx import cli, pictures\n"
        "def hang(*a, **k):\n"
        f"    open({str(flag)!r}, 'w').close()\n"
        "    time.sleep(600)\n"
        "pictures.animation = hang\n"
        f"sys.exit(cli.main(['run', 'pixel-emd', {str(bar_clip[0])!r}, '--out', {str(out)!r}, '--panels', '2']))\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", code], cwd=tmp_path, stderr=subprocess.PIPE, text=True)
    def staged_panels():
        staged = [n for n in os.listdir(tmp_path) if n.startswith(".out.")]
        return staged, [n for n in os.listdir(tmp_path / staged[0]) if n.startswith("panel_")] if staged else []

    try:
        # (with more than one core the panels are drawn beside the animation: wait for both too)
        while not flag.exists() or len(staged_panels()[1]) < 2:
            assert proc.poll() is None, proc.stderr.read()
            time.sleep(0.05)
        staged, panels = staged_panels()
        assert len(staged) == 1 and len(panels) == 2   # two panels staged
        proc.send_signal(signal.SIGTERM)
        err = proc.communicate(timeout=120)[1]
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 143
    assert "terminated (SIGTERM)" in err and "Traceback" not in err
    assert sorted(os.listdir(tmp_path)) == ["writing"]      # no staging folder, no result


def test_stale_staging_of_a_killed_run_is_removed_by_the_next_run(tmp_path, bar_clip):
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    stale = tmp_path / f".out.{proc.pid}.abcd1234.tmp"   # what a SIGKILLed run leaves
    stale.mkdir()
    (stale / "result.npz").write_bytes(b"PK truncated")
    assert cli.main(["run", "pixel-emd", str(bar_clip[0]), "--out", str(tmp_path / "out"), "--panels", "0",
                     "--no-animation"]) == 0
    assert sorted(os.listdir(tmp_path)) == ["out"]


def _bad_inputs(tmp_path):
    np.save(tmp_path / "ndim.npy", np.zeros((4, 5), np.uint8))
    np.save(tmp_path / "int32.npy", np.zeros((3, 4, 5), np.int32))
    np.save(tmp_path / "nan.npy", np.full((3, 4, 5), np.nan))
    np.save(tmp_path / "empty.npy", np.zeros((0, 4, 5), np.uint8))
    np.save(tmp_path / "one.npy", np.zeros((1, 4, 5), np.uint8))
    (tmp_path / "junk.npy").write_bytes(b"\x93NUMPY garbage")
    (tmp_path / "corrupt.mp4").write_bytes(np.random.default_rng(0).bytes(3000))
    return {
        "ndim.npy": "expected a \\(T, H, W\\)", "int32.npy": "dtype int32", "nan.npy": "NaN",
        "empty.npy": "empty clip", "one.npy": "at least 2", "missing.npy": "no such file",
        "junk.npy": "not a readable .npy", "corrupt.mp4": "corrupt",
    }


@pytest.mark.parametrize("pipeline", ["pixel-emd", "estmd"])
def test_bad_input_exits_2_and_writes_nothing(tmp_path, capsys, pipeline):
    import re

    for name, match in _bad_inputs(tmp_path).items():
        out = tmp_path / f"out-{name}"
        code = cli.main(["run", pipeline, str(tmp_path / name), "--out", str(out)])
        err = capsys.readouterr().err.strip().splitlines()
        assert code == 2, name
        assert err[-1].startswith("emdfx run: error: ") and re.search(match, err[-1]), (name, err)
        assert name in err[-1]
        assert not out.exists(), name


def test_bad_parameters_exit_2(tmp_path, bar_clip, capsys):
    path, _ = bar_clip
    cases = [
        (["run", "estmd", str(path), "--preset", "thesis"], "pixel-emd only"),
        (["run", "pixel-emd", str(path), "--fps", "-5"], "fps"),
        (["run", "pixel-emd", str(path), "--frames", "5:2"], "empty range"),
        (["run", "pixel-emd", str(path), "--panel-frames", "3,99"], "outside the clip"),
        (["run", "pixel-emd", str(path), "--config", str(tmp_path / "none.toml")], "no such file"),
    ]
    for args, match in cases:
        out = tmp_path / "o"
        assert cli.main(args + ["--out", str(out)]) == 2, args
        assert match in capsys.readouterr().err
        assert not (out / "result.npz").exists()


def test_failure_while_writing_leaves_no_result(tmp_path, bar_clip, monkeypatch):
    path, _ = bar_clip
    out = tmp_path / "crash"

    def boom(*a, **k):
        raise RuntimeError("ffmpeg and GIF both failed")

    monkeypatch.setattr(run_cmd.pictures, "animation", boom)
    with pytest.raises(RuntimeError, match="both failed"):
        cli.main(["run", "pixel-emd", str(path), "--out", str(out)])
    assert not out.exists()
    assert os.listdir(tmp_path) == []  # the staging folder is gone too


def test_help_of_every_command(capsys):
    for argv in [["--help"]] + [[name, "--help"] for name in cli.COMMANDS]:
        with pytest.raises(SystemExit) as info:
            cli.main(argv)
        assert info.value.code == 0, argv
        text = capsys.readouterr().out
        assert text.startswith("usage: emdfx" + ("" if argv == ["--help"] else f" {argv[0]}")), argv
        if argv[0] in ("run", "demo"):
            assert "examples:" in text
    assert {"run", "demo"} <= set(cli.COMMANDS)


#: What ``emdfx run`` never needs: the hardware, the FPGA flow, the studies, Dask, scipy.ndimage.
NOT_IMPORTED_BY_RUN = ("amaranth", "hdl", "fpga", "studies", "dask", "distributed", "scipy.ndimage")


@pytest.mark.parametrize("argv, pictured", [
    (["estmd", "--model", "fixed", "--no-animation", "--panels", "0"], False),
    (["pixel-emd", "--model", "fixed", "--no-animation", "--panels", "0"], False),
    (["estmd", "--model", "fixed", "--jobs", "1"], True),
    (["pixel-emd", "--jobs", "1"], True),
    # --jobs 2: the ESTMD movie and panels are drawn in processes of their own (emdfx.movie_worker)
    (["estmd", "--model", "fixed", "--jobs", "2"], False),
])
def test_run_imports_only_what_it_needs(tmp_path, target_clip, argv, pictured):
    """A fresh process: ``emdfx run`` builds only its own parser, so the other commands' modules
    (and Amaranth, the studies, Dask behind them) are never loaded; matplotlib only for pictures
    drawn in the process itself."""
    path, _ = target_clip
    code = ("import json, sys\n"
            "from emdfx import cli\n"
            f"rc = cli.main(['run', {argv[0]!r}, {str(path)!r}, '--out', {str(tmp_path / 'o')!r}] + {argv[1:]!r})\n"
            "print(json.dumps([rc, sorted(sys.modules)]))\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert done.returncode == 0, done.stderr
    rc, modules = json.loads(done.stdout.splitlines()[-1])
    assert rc == 0
    loaded = [m for m in modules if any(m == n or m.startswith(n + ".") for n in NOT_IMPORTED_BY_RUN)]
    assert loaded == []
    assert ("matplotlib" in modules) == pictured
    assert "emdfx.commands.run" in modules and "emdfx.commands.sweep" not in modules


@pytest.mark.parametrize("pipeline", ["estmd", "pixel-emd"])
def test_cached_kernels_load_without_numbas_registries(tmp_path, target_clip, pipeline):
    """A fresh process: ``emdfx run --model fixed`` loads its cached kernels without numba's
    whole-target refresh (emdfx.numba_load), so neither numba's array-math registry nor
    scipy.linalg (numba's BLAS check) is imported, and the words are those of this process's model."""
    import fixedpoint
    from emdfx.models import integer_config

    path, frames = target_clip
    code = ("import json, sys\n"
            "from emdfx import cli\n"
            f"rc = cli.main(['run', {pipeline!r}, {str(path)!r}, '--out', sys.argv[1], '--model', 'fixed', "
            "'--no-animation', '--panels', '0', '--save', 'all'])\n"
            "print(json.dumps([rc, sorted(sys.modules)]))\n")
    for i in range(2):   # the first may compile (a fresh cache): the second loads from the cache
        out = tmp_path / f"o{i}"
        done = subprocess.run([sys.executable, "-c", code, str(out)], capture_output=True, text=True, cwd=tmp_path,
                              timeout=600)
        assert done.returncode == 0, done.stderr
    rc, modules = json.loads(done.stdout.splitlines()[-1])
    assert rc == 0
    import numba
    from emdfx.numba_load import CHECKED_NUMBA
    swapped = tuple(int(v) for v in numba.__version__.split(".")[:2]) in CHECKED_NUMBA
    # On a numba release the swap was not checked on, numba loads as it always did.
    assert ("numba.np.arraymath" not in modules and "scipy.linalg" not in modules) == swapped
    run = fixedpoint.estmd if pipeline == "estmd" else fixedpoint.pixel_emd
    ref = run(frames, integer_config(pipeline))
    data = load(out)
    name = "output" if pipeline == "estmd" else "d"
    np.testing.assert_array_equal(data[name], getattr(ref.to_float(), name).astype(np.float32))


def test_entry_point_subprocess(tmp_path, target_clip):
    exe = os.path.join(os.path.dirname(sys.executable), "emdfx")
    path, frames = target_clip
    out = tmp_path / "sub"
    ok = subprocess.run([exe, "run", "estmd", str(path), "--out", str(out), "--panels", "1"],
                        capture_output=True, text=True, cwd=tmp_path, timeout=120)
    assert ok.returncode == 0, ok.stderr
    assert "output: max" in ok.stdout
    data = load(out)
    np.testing.assert_array_equal(data["output"], golden.estmd(frames).output.astype(np.float32))  # the default dtype
    bad = subprocess.run([exe, "run", "estmd", str(tmp_path / "nope.npy"), "--out", str(tmp_path / "x")],
                         capture_output=True, text=True, cwd=tmp_path, timeout=120)
    assert bad.returncode == 2
    assert bad.stderr.strip().splitlines()[-1].startswith("emdfx run: error: ")
    assert "Traceback" not in bad.stderr


@pytest.mark.slow   # the whole demo: two Verilator builds
def test_demo_end_to_end(tmp_path, capsys):
    out = tmp_path / "demo"
    assert cli.main(["demo", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    summary = (out / "summary.txt").read_text()
    assert f"wrote {out}" in printed
    assert "target" in summary and "hit rate" in summary
    assert "matches the true motion" in summary and "expansion, as the true motion" in summary
    for step in ("pixel-emd-bar", "pixel-emd-looming", "estmd-target"):
        names = files(out / step)
        assert "result.npz" in names and "animation.mp4" in names
        assert sum(n.endswith(".png") for n in names) == 4
    # The hit rate, recomputed from result.npz (peak and true track, both in input pixels).
    data = load(out / "estmd-target")
    assert data["peak"].shape == data["track"].shape == (data["metadata"]["shape"][0], 2)
    dist = np.hypot(*(data["peak"][10:] - data["track"][10:]).T)
    rate = np.mean(np.nan_to_num(dist, nan=np.inf) <= 3.0)
    assert f"hit rate: {rate * 100:.0f}%" in summary
    assert sum(ln.rstrip().endswith(("hit", "miss")) for ln in summary.splitlines()) == len(dist)
    # The whole flow: integer models, hardware in the simulator, vectors verified and run in Verilator.
    assert "mask agreement 100.00%" in summary
    assert summary.count(": 0 mismatches") == 2 and "framing status clean" in summary
    for pipeline in ("pixel-emd", "estmd"):
        assert f"{pipeline}: vectors in vectors/{pipeline}/ verified (ok); Verilator testbench PASS, 0 mismatches" in summary
        assert "manifest.json" in files(out / "vectors" / pipeline)
    assert "all checks passed" in printed


@pytest.mark.parametrize("pipeline", ["pixel-emd", "estmd"])
def test_run_fixed_model_equals_direct_call(tmp_path, bar_clip, target_clip, pipeline):
    import fixedpoint

    path, frames = bar_clip if pipeline == "pixel-emd" else target_clip
    out = tmp_path / "fixed"
    names = PIXEL if pipeline == "pixel-emd" else ESTMD
    save = ",".join(("all",) + tuple(f"{n}_int" for n in names))
    assert cli.main(["run", pipeline, str(path), "--out", str(out), "--model", "fixed", "--panels", "1",
                     "--no-animation", "--save", save, "--dtype", "float64"]) == 0
    data = load(out)
    if pipeline == "pixel-emd":
        ref = fixedpoint.pixel_emd(frames, fixedpoint.PixelEMDConfig.default())
    else:
        ref = fixedpoint.estmd(frames, fixedpoint.ESTMDConfig.default())
    view = ref.to_float()
    for name in PIXEL if pipeline == "pixel-emd" else ESTMD:
        np.testing.assert_array_equal(data[f"{name}_int"], getattr(ref, name))  # the integer words
        np.testing.assert_array_equal(data[name], getattr(view, name))          # their golden-unit view
    assert data["metadata"]["overflow"] == dict(ref.overflow)
    assert data["metadata"]["model"] == "fixed"


def test_run_on_a_one_row_clip_writes_its_animation(tmp_path, capsys):
    """Issue 12: a (2, 1, 100000) clip failed in ffmpeg, then in the GIF fallback (two tracebacks)."""
    path = tmp_path / "thin.npy"
    np.save(path, np.random.default_rng(1).integers(0, 256, (2, 1, 100000), dtype=np.uint8))
    out = tmp_path / "out"
    assert cli.main(["run", "pixel-emd", str(path), "--out", str(out), "--panels", "1"]) == 0
    assert "Traceback" not in capsys.readouterr().err
    assert "animation.mp4" in files(out)
    clip, _ = read_clip(out / "animation.mp4")
    assert clip.shape[0] == 2 and max(clip.shape[1:]) <= 4096
