# amaranth: UnusedElaboratable=no
"""Vector folders: contents equal the integer model, the manifest, verify() catches tampering, atomicity."""

import json
import os
import re
import shutil
import subprocess
import sys

import numpy as np
import pytest

import fixedpoint
from testvectors import export, stimuli, vectors


def clip(T=3, H=8, W=12, seed=0):
    return np.random.default_rng(seed).integers(0, 256, (T, H, W), dtype=np.uint8)


@pytest.fixture(scope="module")
def pixel_folder(tmp_path_factory):
    out = tmp_path_factory.mktemp("vec") / "pixel"
    frames = clip()
    vectors.write_vectors(out, "pixel-emd", frames, stall=0.25, seed=9)
    return out, frames


def test_files_and_manifest(pixel_folder):
    out, frames = pixel_folder
    m = json.loads((out / "manifest.json").read_text())
    assert sorted(m["files"]) == sorted(set(os.listdir(out)) - {"manifest.json"})
    assert m["pipeline"] == "pixel-emd"
    assert m["input"] == {"width": 12, "height": 8, "frames": 3, "beats": 288}
    # Default config: neighbourhood 26, so 3 input frames give 2 output frames.
    assert m["output"]["frames"] == 2 and m["output"]["beats"] == 2 * 96
    from hdl import PixelEMD
    d = PixelEMD(fixedpoint.PixelEMDConfig.default(), 12, 8)
    assert m["latency"] == d.latency and m["flush"] == d.flush
    assert fixedpoint.PixelEMDConfig.from_toml_string((out / "config.toml").read_text()) == fixedpoint.PixelEMDConfig.default()
    assert m["testbench"]["seed"] == 9 and m["testbench"]["stall"] == 0.25
    header = (out / "dut.v").read_text()
    assert "module emdfx_pixel_emd(" in header
    assert vectors.verify(out) == []


def test_hex_files_equal_the_integer_model(pixel_folder):
    out, frames = pixel_folder
    ref = fixedpoint.pixel_emd(frames, fixedpoint.PixelEMDConfig.default())
    m = json.loads((out / "manifest.json").read_text())
    f = {x["name"]: x for x in m["packing"]["expected"]["fields"]}
    words = export.read_hex(out / "expected.hex")
    assert len(words) == 2 * 96
    for name in ("mask", "dh", "dv", "c", "d"):
        lsb, width, signed = f[name]["lsb"], f[name]["width"], f[name]["signed"]
        got = []
        for w in words:  # decode by hand from the manifest's packing
            v = (w >> lsb) & ((1 << width) - 1)
            got.append(v - (1 << width) if signed and v >> (width - 1) else v)
        np.testing.assert_array_equal(np.array(got).reshape(2, 8, 12), getattr(ref, name)[:2])
    tuser, tlast = m["packing"]["expected"]["tuser_bit"], m["packing"]["expected"]["tlast_bit"]
    k = np.arange(len(words))
    np.testing.assert_array_equal([(w >> tuser) & 1 for w in words], k % 96 == 0)
    np.testing.assert_array_equal([(w >> tlast) & 1 for w in words], k % 12 == 11)
    stim = export.read_hex(out / "stimulus.hex")
    np.testing.assert_array_equal([w & 0xFF for w in stim], frames.reshape(-1))
    with np.load(out / "vectors.npz") as z:
        np.testing.assert_array_equal(z["frames"], frames)
        np.testing.assert_array_equal(z["expected_c"], ref.c[:2])


def test_coe_and_mif_hold_the_same_words(pixel_folder):
    out, _ = pixel_folder
    words = export.read_hex(out / "expected.hex")
    coe = (out / "expected.coe").read_text().split("memory_initialization_vector=\n")[1]
    assert [int(w, 16) for w in coe.rstrip(";\n").split(",\n")] == words
    mif = (out / "expected.mif").read_text().split("CONTENT BEGIN\n")[1].split("END;")[0]
    assert [int(line.split(":")[1].strip(" ;"), 16) for line in mif.strip().splitlines()] == words


def copy(src, dst):
    import shutil
    shutil.copytree(src, dst)
    return dst


def test_verify_catches_a_corrupted_file(pixel_folder, tmp_path):
    out = copy(pixel_folder[0], tmp_path / "v")
    path = out / "expected.hex"
    text = path.read_text()
    path.write_text(text[:-3] + ("0" if text[-3] != "0" else "1") + text[-2:])
    problems = vectors.verify(out)
    assert len(problems) == 1 and "expected.hex" in problems[0] and "sha256" in problems[0]
    (out / "tb.v").unlink()
    assert any("tb.v: missing" in p for p in vectors.verify(out))


def test_verify_catches_a_tampered_manifest(pixel_folder, tmp_path):
    out = copy(pixel_folder[0], tmp_path / "v")
    mpath = out / "manifest.json"
    m = json.loads(mpath.read_text())
    m["latency"] += 1
    mpath.write_text(json.dumps(m))
    problems = vectors.verify(out)
    assert len(problems) == 1 and "latency" in problems[0] and "manifest.json" in problems[0]

    m["latency"] -= 1
    m["packing"]["expected"]["fields"][1]["lsb"] = 2
    mpath.write_text(json.dumps(m))
    assert any("packing.expected" in p for p in vectors.verify(out))

    m = json.loads((pixel_folder[0] / "manifest.json").read_text())
    m["files"]["dut.v"]["sha256"] = "0" * 64
    mpath.write_text(json.dumps(m))
    assert vectors.verify(out) == [f"{out / 'dut.v'}: sha256 differs from the manifest"]
    mpath.write_text("{not json")
    assert "not valid JSON" in vectors.verify(out)[0]


def test_verify_catches_a_consistent_looking_but_wrong_config(pixel_folder, tmp_path):
    # config.toml rewritten *and* its checksum updated: the manifest's config no longer matches.
    out = copy(pixel_folder[0], tmp_path / "v")
    cfg = (out / "config.toml").read_text().replace("shift = 1", "shift = 2")
    assert "shift = 2" in cfg
    (out / "config.toml").write_text(cfg)
    m = json.loads((out / "manifest.json").read_text())
    m["files"]["config.toml"] = {"sha256": vectors._sha256(out / "config.toml"), "bytes": len(cfg.encode())}
    (out / "manifest.json").write_text(json.dumps(m))
    problems = vectors.verify(out)
    assert any("config.toml: differs from the manifest's config" in p for p in problems)


def test_failed_export_leaves_nothing(tmp_path, monkeypatch):
    def boom(*a, **k):
        raise RuntimeError("disk full")
    monkeypatch.setattr(export, "mif_text", boom)
    with pytest.raises(RuntimeError, match="disk full"):
        vectors.write_vectors(tmp_path / "out", "pixel-emd", clip())
    assert os.listdir(tmp_path) == []


def test_estmd_folder_matches_the_integer_model(tmp_path):
    frames = stimuli.make("small_target", T=3, H=8, W=12).frames
    m = vectors.write_vectors(tmp_path / "e", "estmd", frames)
    cfg = fixedpoint.ESTMDConfig.default()
    ref = fixedpoint.estmd(frames, cfg)
    k = cfg.params.subsample
    assert m["output"]["frames"] == 3 and m["output"]["width"] == 12 // k
    words = export.read_hex(tmp_path / "e" / "expected.hex")
    f = m["packing"]["expected"]["fields"]
    assert [x["name"] for x in f] == ["output"]
    got = np.array([w & ((1 << f[0]["width"]) - 1) for w in words]).reshape(ref.output.shape)
    np.testing.assert_array_equal(got, ref.output)
    assert vectors.verify(tmp_path / "e") == []


def test_bad_arguments(tmp_path):
    from emdfx_base.errors import InputError, ParameterError
    with pytest.raises(ParameterError, match="pipeline"):
        vectors.write_vectors(tmp_path / "x", "nope", clip())
    with pytest.raises(ParameterError, match="stall"):
        vectors.write_vectors(tmp_path / "x", "pixel-emd", clip(), stall=1.0)
    with pytest.raises(ParameterError, match="config"):
        vectors.write_vectors(tmp_path / "x", "estmd", clip(), fixedpoint.PixelEMDConfig.default())
    with pytest.raises(InputError):
        vectors.write_vectors(tmp_path / "x", "pixel-emd", clip().astype(np.float32))
    assert not (tmp_path / "x").exists()


def test_frame_stores_have_no_initialiser(pixel_folder):
    # Yosys read_verilog time grows about quadratically with the initialised words (issue 17):
    # the frame stores (one word per pixel, 12 x 8 = 96 words) are declared without one.
    out, _ = pixel_folder
    text = (out / "dut.v").read_text()
    stores = re.findall(r"^  reg \[\d+:0\] (\S+) \[95:0\];\n(.*)$", text, re.M)
    assert len(stores) == 2                       # pixel_store and filter_store
    for name, after in stores:
        assert "initial" not in after
        assert not re.search(rf"^\s+{re.escape(name)}\[\d+\] = ", text, re.M)
    # Memories other than the stores (line buffers, delay rings) keep theirs.
    assert "initial begin" in text


@pytest.mark.slow   # a 480x270 export
def test_full_size_export_is_small(tmp_path):
    # 480 x 270 pixelEMD: 7.7 MB of dut.v with the store initialisers, about 0.5 MB without.
    frames = clip(T=2, H=270, W=480)
    vectors.write_vectors(tmp_path / "big", "pixel-emd", frames)
    size = os.path.getsize(tmp_path / "big" / "dut.v")
    assert size < 1_000_000, size


def _numba_cache_only(folder, names):
    """copytree's ignore: no Python bytecode (its code objects name the original paths, and
    Amaranth's source locations come from them), but numba's kernel cache (``*.nbi``, ``*.nbc``)
    is kept. Its entries are keyed by the function's code and its source file's size and mtime
    (copytree keeps both), not by the path, so the copy's export loads the pixelEMD kernel the
    fixture's export compiled instead of compiling it afresh (30 s, the whole of this test); the
    kernel's words are the same either way."""
    if os.path.basename(folder) == "__pycache__":
        return [n for n in names if not n.endswith((".nbi", ".nbc"))]
    return [n for n in names if n == "__pycache__" and not any(
        f.endswith((".nbi", ".nbc")) for f in os.listdir(os.path.join(folder, n)))]


def test_dut_has_no_machine_paths_and_hashes_the_same_from_another_checkout(pixel_folder, tmp_path):
    out, frames = pixel_folder
    text = (out / "dut.v").read_text()
    assert "src" not in re.findall(r"\(\*\s*(\w+)", text)    # no src attribute at all
    for path in (os.path.dirname(os.path.dirname(vectors.__file__)), os.path.dirname(os.__file__), sys.prefix):
        assert path not in text
    # The same export from a copy of the sources in another folder.
    root = os.path.dirname(os.path.dirname(os.path.abspath(vectors.__file__)))
    copy = tmp_path / "elsewhere"
    for package in ("golden", "fixedpoint", "hdl", "testvectors", "emdfx"):
        shutil.copytree(os.path.join(root, package), copy / package, ignore=_numba_cache_only)
    np.save(tmp_path / "frames.npy", frames)
    code = ("import sys, numpy as np; from testvectors import vectors; "
            "assert vectors.__file__.startswith(sys.argv[2]); "
            "vectors.write_vectors(sys.argv[1], 'pixel-emd', np.load(sys.argv[3]), stall=0.25, seed=9)")
    env = dict(os.environ, PYTHONPATH=str(copy))
    subprocess.run([sys.executable, "-c", code, str(tmp_path / "vec2"), str(copy), str(tmp_path / "frames.npy")],
                   cwd=copy, env=env, check=True, timeout=600)
    here = json.loads((out / "manifest.json").read_text())["files"]
    there = json.loads((tmp_path / "vec2" / "manifest.json").read_text())["files"]
    assert here == there


@pytest.mark.parametrize("external", [False, True])
def test_builder_output_is_what_the_writer_writes(tmp_path, external):
    frames = clip(T=2)
    built = vectors.build_vectors("pixel-emd", frames, stall=0.25, seed=9, source="s", external_stores=external)
    m = vectors.write_vectors(tmp_path / "v", "pixel-emd", frames, stall=0.25, seed=9, source="s",
                              external_stores=external)
    assert m == built.manifest
    assert list(built.files)[-1] == "manifest.json"
    assert sorted(built.files) == sorted(os.listdir(tmp_path / "v"))
    for name, content in built.files.items():
        assert (tmp_path / "v" / name).read_bytes() == content, name
        assert os.access(tmp_path / "v" / name, os.X_OK) == (name in built.executable), name
    assert built.executable == {"run_verilator.sh", "run_iverilog.sh", "run_cocotb.py", "test_dut.py"}
    assert bool(m["external_stores"]) == external
    assert vectors.verify(tmp_path / "v") == []
    # The rebuild takes the folder's frame-store choice from its manifest.
    assert vectors.rebuild(tmp_path / "v") == []
