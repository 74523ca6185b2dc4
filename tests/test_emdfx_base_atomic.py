"""Tests of emdfx_base.atomic: complete outputs or none, never partial ones."""

import os

import pytest

from emdfx_base.atomic import atomic_dir, atomic_path, atomic_write, check_out_dir
from emdfx_base.errors import ParameterError


def listing(folder):
    return sorted(os.path.relpath(os.path.join(r, n), folder) for r, _, ns in os.walk(folder) for n in ns)


def test_atomic_write_success_and_failure(tmp_path):
    target = tmp_path / "a.txt"
    with atomic_write(target, "w") as fh:
        fh.write("one")
        assert not target.exists()          # invisible until complete
    assert target.read_text() == "one"
    with pytest.raises(RuntimeError):
        with atomic_write(target, "w") as fh:
            fh.write("two, half")
            raise RuntimeError("disk full")
    assert target.read_text() == "one"      # the old content survives a failed write
    assert listing(tmp_path) == ["a.txt"]    # and no temporary is left


def test_atomic_path_keeps_suffix_and_mode(tmp_path):
    with atomic_path(tmp_path / "r.npz") as tmp:
        assert tmp.endswith(".npz") and os.path.dirname(tmp) == str(tmp_path)
        with open(tmp, "w") as fh:
            fh.write("x")
    mask = os.umask(0)
    os.umask(mask)
    assert os.stat(tmp_path / "r.npz").st_mode & 0o777 == 0o666 & ~mask  # not mkstemp's 0600


def test_atomic_dir_new_folder(tmp_path):
    final = tmp_path / "deep" / "out"
    with atomic_dir(final) as stage:
        (open(os.path.join(stage, "result.npz"), "w")).close()
        assert not final.exists()
    assert listing(final) == ["result.npz"]
    assert listing(tmp_path) == ["deep/out/result.npz"]


def test_atomic_dir_failure_leaves_nothing(tmp_path):
    final = tmp_path / "out"
    with pytest.raises(ValueError):
        with atomic_dir(final) as stage:
            with open(os.path.join(stage, "panel.png"), "w") as fh:
                fh.write("p")
            raise ValueError("model failed")
    assert not final.exists()
    assert listing(tmp_path) == []


def test_atomic_dir_existing_output_is_replaced_as_a_whole(tmp_path):
    final = tmp_path / "out"
    final.mkdir()
    for name in ("keep.txt", "panel_0001.png", "result.npz"):
        (final / name).write_text("old")
    with atomic_dir(final) as stage:
        for name in ("result.npz", "panel_0007.png"):
            with open(os.path.join(stage, name), "w") as fh:
                fh.write("new")
        assert (final / "panel_0001.png").read_text() == "old"   # untouched until the commit
    assert listing(final) == ["panel_0007.png", "result.npz"]      # nothing of the earlier run
    assert (final / "result.npz").read_text() == "new"
    assert listing(tmp_path) == ["out/panel_0007.png", "out/result.npz"]


def test_atomic_dir_refuses_a_folder_that_is_not_an_emdfx_output(tmp_path):
    final = tmp_path / "mine"
    final.mkdir()
    (final / "thesis.tex").write_text("precious")
    with pytest.raises(ParameterError, match="not an emdfx output"):
        with atomic_dir(final):
            raise AssertionError("must not start")
    assert listing(tmp_path) == ["mine/thesis.tex"]
    with atomic_dir(tmp_path / "empty") as stage:        # an empty folder is fine
        open(os.path.join(stage, "result.npz"), "w").close()
    (tmp_path / "vec").mkdir()
    (tmp_path / "vec" / "manifest.json").write_text("{}")
    with atomic_dir(tmp_path / "vec", last=("manifest.json",)) as stage:   # another emdfx output
        open(os.path.join(stage, "manifest.json"), "w").close()
    assert listing(tmp_path / "vec") == ["manifest.json"]


def test_atomic_dir_parent_not_writable_stages_inside(tmp_path, monkeypatch):
    """--out writable, its parent not: stage inside --out, old content out, markers last."""
    import emdfx_base.atomic as atomic

    final = tmp_path / "out"
    final.mkdir()
    (final / "panel_0001.png").write_text("old")
    (final / "result.npz").write_text("old")
    monkeypatch.setattr(atomic, "_writable", lambda folder: os.path.abspath(folder) != str(tmp_path))
    order = []
    real_replace = os.replace
    monkeypatch.setattr(os, "replace", lambda a, b: (order.append(os.path.relpath(b, final)), real_replace(a, b)))
    with atomic_dir(final) as stage:
        assert os.path.dirname(stage) == str(final)    # not in the (unwritable) parent
        for name in ("result.npz", "panel_0002.png", "z.png"):
            with open(os.path.join(stage, name), "w") as fh:
                fh.write("new")
        os.mkdir(os.path.join(stage, "sub"))
        with open(os.path.join(stage, "sub", "result.npz"), "w") as fh:
            fh.write("new")
    assert order == ["panel_0002.png", "z.png", "result.npz", "sub/result.npz"]   # commit markers last
    assert listing(tmp_path) == ["out/panel_0002.png", "out/result.npz", "out/sub/result.npz", "out/z.png"]
    # A missing --out under an unwritable parent is refused before any work.
    with pytest.raises(ParameterError, match="not writable"):
        check_out_dir(tmp_path / "new")


def _dead_pid():
    import subprocess
    import sys

    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_stale_temporaries_of_dead_runs_are_removed(tmp_path):
    dead = _dead_pid()
    live = os.getppid()
    stale_dir = tmp_path / f".out.{dead}.abcd1234.tmp"
    stale_dir.mkdir()
    (stale_dir / "result.npz").write_text("truncated")
    stale_old = tmp_path / f".out.{dead}.abcd1234.old"
    stale_old.mkdir()
    stale_file = tmp_path / f".r.npz.{dead}.zz_x9y8w.tmp.npz"
    stale_file.write_text("half")
    alive = tmp_path / f".out.{live}.abcd1234.tmp"      # another run, still going
    alive.mkdir()
    other = tmp_path / f".other.{dead}.abcd1234.tmp"    # another target's: not ours to judge
    other.mkdir()
    with atomic_dir(tmp_path / "out") as stage:
        open(os.path.join(stage, "result.npz"), "w").close()
    with atomic_path(tmp_path / "r.npz") as tmp:
        open(tmp, "w").close()
    assert sorted(os.listdir(tmp_path)) == sorted([alive.name, other.name, "out", "r.npz"])


def test_staging_names_carry_the_pid(tmp_path):
    with atomic_dir(tmp_path / "out") as stage:
        assert os.path.basename(stage).startswith(f".out.{os.getpid()}.")
    with atomic_path(tmp_path / "a.png") as tmp:
        assert os.path.basename(tmp).startswith(f".a.png.{os.getpid()}.")
        open(tmp, "w").close()


def test_check_out_dir(tmp_path):
    (tmp_path / "file").write_text("x")
    with pytest.raises(ParameterError, match="not a folder"):
        check_out_dir(tmp_path / "file")
    assert check_out_dir(tmp_path / "new" / "dir") == str(tmp_path / "new" / "dir")


def test_synth_cache_survives_the_replacement(tmp_path, monkeypatch):
    import emdfx_base.atomic as atomic

    for inside in (False, True):
        final = tmp_path / f"sweep{inside}"
        (final / "synth_cache").mkdir(parents=True)
        (final / "synth_cache" / "k.json").write_text("{}")
        (final / "report.md").write_text("old")
        (final / "old.png").write_text("old")
        if inside:
            monkeypatch.setattr(atomic, "_writable", lambda folder: os.path.abspath(folder) != str(tmp_path))
        with atomic_dir(final, last=("report.md",)) as stage:
            open(os.path.join(stage, "report.md"), "w").close()
        assert listing(final) == ["report.md", "synth_cache/k.json"]
