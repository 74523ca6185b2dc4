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


def test_atomic_dir_existing_folder_merges_marker_last(tmp_path, monkeypatch):
    final = tmp_path / "out"
    final.mkdir()
    (final / "keep.txt").write_text("mine")
    (final / "panel.png").write_text("old")
    (final / "result.npz").write_text("old")
    order = []
    real_replace = os.replace
    monkeypatch.setattr(os, "replace", lambda a, b: (order.append(os.path.basename(b)), real_replace(a, b)))
    with atomic_dir(final) as stage:
        for name in ("result.npz", "panel.png", "z.png"):
            with open(os.path.join(stage, name), "w") as fh:
                fh.write("new")
        os.mkdir(os.path.join(stage, "sub"))
        with open(os.path.join(stage, "sub", "result.npz"), "w") as fh:
            fh.write("new")
    assert order[-2:] == ["result.npz", "result.npz"]   # the commit markers go in last
    assert (final / "keep.txt").read_text() == "mine"     # other files are kept
    assert (final / "panel.png").read_text() == "new"
    assert (final / "result.npz").read_text() == "new"
    assert listing(tmp_path) == ["out/keep.txt", "out/panel.png", "out/result.npz", "out/sub/result.npz", "out/z.png"]


def test_check_out_dir(tmp_path):
    (tmp_path / "file").write_text("x")
    with pytest.raises(ParameterError, match="not a folder"):
        check_out_dir(tmp_path / "file")
    assert check_out_dir(tmp_path / "new" / "dir") == str(tmp_path / "new" / "dir")
