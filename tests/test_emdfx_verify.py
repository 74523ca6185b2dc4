"""emdfx verify: exit 0 on a good folder, 1 naming the file on any difference."""

import json
import shutil

import pytest

from emdfx.cli import main
from testvectors import stimuli, vectors


def test_verify_command(tmp_path, capsys):
    out = tmp_path / "v"
    vectors.write_vectors(out, "estmd", stimuli.make("small_target", T=2, H=6, W=8).frames)
    assert main(["verify", str(out)]) == 0
    assert "ok" in capsys.readouterr().out
    path = out / "stimulus.mif"
    path.write_text(path.read_text().replace("CONTENT BEGIN", "CONTENT  BEGIN"))
    assert main(["verify", str(out)]) == 1
    text = capsys.readouterr().out
    assert "stimulus.mif" in text and "FAIL" in text
    (out / "manifest.json").write_text(json.dumps({"files": {}}))
    assert main(["verify", str(out)]) == 1
    assert main(["verify", str(tmp_path / "nothing")]) == 2      # not a folder: bad input
    assert "no such folder" in capsys.readouterr().err


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    out = tmp_path_factory.mktemp("vec") / "v"
    vectors.write_vectors(out, "pixel-emd", stimuli.make("moving_bar", T=3, H=6, W=8).frames, stall=0.25, seed=3,
                          source="moving_bar")
    return out


def copy(folder, tmp_path):
    shutil.copytree(folder, tmp_path / "v")
    return tmp_path / "v"


def manifest(out):
    return json.loads((out / "manifest.json").read_text())


def test_verify_reports_an_extra_file(folder, tmp_path, capsys):
    out = copy(folder, tmp_path)
    (out / "notes.txt").write_text("mine")
    assert main(["verify", str(out)]) == 1
    assert "notes.txt: not listed in the manifest (an extra file)" in capsys.readouterr().out
    (out / "notes.txt").unlink()
    (out / "obj_dir").mkdir()                    # what run_verilator.sh builds is no extra file
    (out / "iverilog.log").write_text("PASS")
    assert main(["verify", str(out)]) == 0


@pytest.mark.parametrize("change, match", [
    (lambda m: m.update(files=list(m["files"])), "'files' must be an object, got"),
    (lambda m: m["files"].update({"dut.v": "abc"}), "files['dut.v'] must be an object with \"sha256\""),
    (lambda m: m["files"]["dut.v"].update(bytes="12"), "files['dut.v'] must be an object"),
    (lambda m: m.pop("pipeline"), "no 'pipeline'"),
    (lambda m: m["input"].update(width="8"), "'input.width' must be an integer"),
    (lambda m: m.update(testbench=[]), "'testbench' must be an object"),
    (lambda m: m.update(latency=True), "'latency' must be an integer"),
])
def test_verify_checks_the_manifest_layout(folder, tmp_path, capsys, change, match):
    out = copy(folder, tmp_path)
    m = manifest(out)
    change(m)
    (out / "manifest.json").write_text(json.dumps(m))
    assert main(["verify", str(out)]) == 1
    text = capsys.readouterr().out
    assert "malformed manifest" in text and match in text and "Traceback" not in text
    (out / "manifest.json").write_text("[1, 2]")
    assert main(["verify", str(out)]) == 1
    assert "the top level must be an object" in capsys.readouterr().out


def _rehash(out, name):
    m = manifest(out)
    m["files"][name] = {"sha256": vectors._sha256(out / name), "bytes": (out / name).stat().st_size}
    (out / "manifest.json").write_text(json.dumps(m, indent=2) + "\n")


def test_verify_rebuild_catches_an_edited_dut_with_its_hash_updated(folder, tmp_path, capsys):
    assert main(["verify", "--rebuild", str(folder)]) == 0
    assert "ok (rebuilt: identical)" in capsys.readouterr().out
    out = copy(folder, tmp_path)
    dut = out / "dut.v"
    dut.write_text(dut.read_text().replace("endmodule", "  // harmless?\nendmodule", 1))
    _rehash(out, "dut.v")
    assert main(["verify", str(out)]) == 0       # the checksums agree: plain verify cannot see it
    capsys.readouterr()
    assert main(["verify", "--rebuild", str(out)]) == 1
    text = capsys.readouterr().out
    assert "dut.v: differs from the design re-elaborated from config.toml" in text
    assert text.count("FAIL") == 1


def test_verify_rebuild_catches_edited_expected_words(folder, tmp_path, capsys):
    out = copy(folder, tmp_path)
    hexfile = out / "expected.hex"
    lines = hexfile.read_text().splitlines()
    k = next(i for i, ln in enumerate(lines) if ln and not ln.startswith("//"))
    lines[k] = format(int(lines[k], 16) ^ 1 << 8, "0" + str(len(lines[k])) + "x")
    hexfile.write_text("\n".join(lines) + "\n")
    _rehash(out, "expected.hex")
    assert main(["verify", "--rebuild", str(out)]) == 1
    text = capsys.readouterr().out
    assert "expected.hex" in text and "Traceback" not in text


def test_verify_help_is_plain_text(capsys):
    with pytest.raises(SystemExit):
        main(["verify", "--help"])
    text = capsys.readouterr().out
    assert "--rebuild" in text and "manifest.json" in text
    for markup in ("``", ":func:", ":class:", ":mod:"):
        assert markup not in text
