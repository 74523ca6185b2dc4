"""emdfx.commands.run_many: ``emdfx run --jobs`` and many clips (a folder of videos, --inputs,
processes or a Dask cluster), each clip's result equal to its one-clip run."""

import os

import numpy as np
import pytest

from emdfx import cli
from emdfx.commands import run_many
from testvectors import stimuli


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    d = tmp_path_factory.mktemp("clips")
    for i in range(3):
        np.save(d / f"t{i}.npy", stimuli.small_target(T=9, H=20, W=24, seed=i).frames)
    return d


def quiet(*args):
    return ["run", *map(str, args), "--panels", "0", "--no-animation", "--model", "fixed"]


def arrays(out):
    with np.load(os.path.join(out, "result.npz")) as z:
        return {k: z[k] for k in z.files if k != "metadata"}


def same(a, b):
    assert sorted(a) == sorted(b)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


@pytest.fixture(scope="module")
def singles(folder, tmp_path_factory):
    base = tmp_path_factory.mktemp("single")
    out = {}
    for i in range(3):
        assert cli.main(quiet("estmd", folder / f"t{i}.npy", "--out", base / f"t{i}")) == 0
        out[f"t{i}"] = arrays(base / f"t{i}")
    return out


def test_one_clip_on_two_threads_equals_one_thread(folder, singles, tmp_path):
    assert cli.main(quiet("estmd", folder / "t0.npy", "--out", tmp_path / "j2", "--jobs", "2")) == 0
    same(arrays(tmp_path / "j2"), singles["t0"])


def test_folder_of_clips_in_two_processes_one_subfolder_each(folder, singles, tmp_path):
    out = tmp_path / "many"
    assert cli.main(quiet("estmd", folder, "--out", out, "--jobs", "2")) == 0
    assert sorted(os.listdir(out)) == ["clips.txt", "t0", "t1", "t2"]
    for name, ref in singles.items():
        same(arrays(out / name), ref)
    rows = [line.split("\t") for line in (out / "clips.txt").read_text().splitlines()[1:]]
    assert [(r[0], os.path.basename(r[1]), r[2]) for r in rows] == [(f"t{i}", f"t{i}.npy", "ok") for i in range(3)]
    assert not any(".tmp" in r[3] for r in rows)  # messages name the final folder, not the staging one
    # run again into the same folder: replaced as a whole
    assert cli.main(quiet("estmd", folder, "--out", out)) == 0
    assert sorted(os.listdir(out)) == ["clips.txt", "t0", "t1", "t2"]


def test_inputs_list_with_a_bad_clip_reports_it_and_runs_the_others(folder, singles, tmp_path):
    lst = tmp_path / "list.txt"
    lst.write_text(f"# two clips and a missing one\n{folder / 't1.npy'}\n\nmissing.npy\n{folder / 't1.npy'}\n")
    out = tmp_path / "many"
    assert cli.main(quiet("estmd", "--inputs", lst, "--out", out)) == 1
    assert sorted(os.listdir(out)) == ["clips.txt", "t1", "t1-2"]  # the repeated name numbered
    same(arrays(out / "t1"), singles["t1"])
    same(arrays(out / "t1-2"), singles["t1"])
    status = [line.split("\t")[2] for line in (out / "clips.txt").read_text().splitlines()[1:]]
    assert status == ["ok", "failed", "ok"]


def test_dask_cluster_runs_one_clip_per_task(folder, singles, tmp_path):
    from dask.distributed import Client, LocalCluster

    with LocalCluster(n_workers=1, processes=False, threads_per_worker=1, dashboard_address=None,
                      host="127.0.0.1", protocol="tcp") as cluster:
        args = cli.build_parser().parse_args(quiet("estmd", folder, "--out", tmp_path / "d"))
        with Client(cluster, set_as_default=False) as client:
            assert run_many.run_many(args, run_many.clip_list(args), scheduler=client) == 0
    for name, ref in singles.items():
        same(arrays(tmp_path / "d" / name), ref)


def test_subfolder_names_and_folder_rules(tmp_path):
    assert run_many.subfolders(["a/x.mp4", "b/x.mp4", "c/y.npy", "x.avi"]) == ["x", "x-2", "y", "x-3"]
    (tmp_path / "imgs").mkdir()
    (tmp_path / "imgs" / "f1.png").write_bytes(b"")
    (tmp_path / "imgs" / "v.mp4").write_bytes(b"")
    assert run_many._folder_clips(tmp_path / "imgs") is None  # images: one clip of frames
    (tmp_path / "vids").mkdir()
    (tmp_path / "vids" / "v.mp4").write_bytes(b"")
    assert run_many._folder_clips(tmp_path / "vids") == [str(tmp_path / "vids" / "v.mp4")]
