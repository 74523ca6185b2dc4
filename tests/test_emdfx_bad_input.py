"""Every row of docs/bad-input.md, run as written: its exit code, its one-line message, no
traceback, and nothing written.

The table is the test's case list: a row added to the document is tested, a message changed in
the code fails here until the document says it too. The files the rows name are made by
:func:`make_files` (described at the top of the document).
"""

import json
import os
import re
import shlex
import shutil
from pathlib import Path

import numpy as np
import pytest

import emdfx_base.atomic as atomic
from emdfx import cli
from testvectors import stimuli, vectors

DOC = Path(__file__).resolve().parents[1] / "docs" / "bad-input.md"
ROW = re.compile(r"^\| `(?P<cmd>emdfx [^`]+)` \| (?P<rc>\d+) \| `(?P<msg>.+)` \|$")


def rows():
    out = []
    for line in DOC.read_text().splitlines():
        m = ROW.match(line.strip())
        if m:
            out.append((m["cmd"].replace("\\|", "|"), int(m["rc"]), m["msg"].replace("\\|", "|")))
    return out


def test_the_table_is_there_and_parses():
    table = [ln for ln in DOC.read_text().splitlines() if ln.startswith("| `emdfx ")]
    assert len(table) == len(rows()) >= 40   # every table line is a row the test understands


def make_files(folder):
    """The files the rows of docs/bad-input.md name."""
    rng = np.random.default_rng(0)
    np.save(folder / "clip.npy", rng.integers(0, 256, (6, 12, 16), dtype=np.uint8))
    np.save(folder / "five.npy", rng.integers(0, 256, (3, 12, 16, 5), dtype=np.uint8))
    configs = {
        "signed.toml": '[formats.hx]\nsigned = "yes"\nint_bits = 1\nfrac_bits = 16\n',
        "shift.toml": "[params]\nshift = 100\n",
        "shift_text.toml": '[params]\nshift = "2"\n',
        "fps_text.toml": '[params]\nfps = "30"\n',
        "unknown.toml": "[params]\nfoo = 1\n",
        "tl.toml": "[params]\ntl = -1.0\n",
        "broken.toml": "[params\n",
        "estmd_wide.toml": 'pipeline = "estmd"\n[params]\nsubsample = 9\n',
        "li_zero.toml": 'pipeline = "estmd"\n[params]\nli_scale = 0\n',
        "li_wide.toml": 'pipeline = "estmd"\n[params]\nli_scale = 3\n',
    }
    for name, text in configs.items():
        (folder / name).write_text(text)
    (folder / "binary.toml").write_bytes(b"\x00\xff\xfe")
    (folder / "track.csv").write_text("frame,row,col\n" + "".join(f"{t},5,{2 * t}\n" for t in range(6)))
    (folder / "far.csv").write_text("frame,row,col\n100,5,5\n")
    (folder / "header.csv").write_text("t,y,x\n1,2,3\n")
    for name, arrays in (("scored", {"peak": np.zeros((6, 2))}), ("nopeak", {})):
        (folder / name).mkdir()
        meta = {"pipeline": "estmd", "input": str(folder / "clip.npy"), "frame_range": None, "params": {"subsample": 1}}
        np.savez(folder / name / "result.npz", metadata=np.array(json.dumps(meta)), **arrays)
    (folder / "late.csv").write_text("frame,row,col\n50,6,8\n51,6,9\n")
    (folder / "afile").write_text("a file")
    (folder / "afolder").mkdir()
    (folder / "ro").mkdir()                       # read-only to emdfx (see run_row)
    (folder / "mine").mkdir()
    (folder / "mine" / "thesis.tex").write_text("precious")
    vec = folder / "vec"
    vectors.write_vectors(vec, "pixel-emd", stimuli.make("moving_bar", T=3, H=6, W=8).frames)
    shutil.copytree(vec, folder / "vec_list")
    m = json.loads((vec / "manifest.json").read_text())
    m["files"] = sorted(m["files"])
    (folder / "vec_list" / "manifest.json").write_text(json.dumps(m))
    shutil.copytree(vec, folder / "vec_extra")
    (folder / "vec_extra" / "notes.txt").write_text("mine")
    shutil.rmtree(vec)


def listing(folder):
    return sorted(os.path.relpath(os.path.join(r, n), folder) for r, ds, ns in os.walk(folder) for n in ns + ds)


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    folder = tmp_path_factory.mktemp("bad-input")
    make_files(folder)
    return folder


@pytest.mark.parametrize("cmd, rc, msg", rows(), ids=[r[0] for r in rows()])
def test_row(work, monkeypatch, capsys, cmd, rc, msg):
    monkeypatch.chdir(work)
    # The tests run as root, for whom permissions do not bite: "ro" plays a read-only folder.
    writable = atomic._writable
    monkeypatch.setattr(atomic, "_writable", lambda f: os.path.basename(os.path.abspath(f)) != "ro" and writable(f))
    before = listing(work)
    try:
        code = cli.main(shlex.split(cmd)[1:])
    except SystemExit as exc:  # argparse's own errors
        code = exc.code
    cap = capsys.readouterr()
    text = (cap.out + cap.err).replace(f"{work}/", "").replace(str(work), ".")
    assert "Traceback" not in text
    assert code == rc, text
    assert msg in text.splitlines(), text
    assert listing(work) == before       # nothing written, nothing half-written
