"""emdfx_base.deflate_zip: members deflated piece by piece in threads make a zip that zipfile,
numpy.load and unzip read, with the right CRC-32; crc32_combine against zlib."""

import io
import os
import shutil
import subprocess
import zipfile
import zlib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from emdfx_base import deflate_zip
from emdfx_base.atomic import atomic_write
from emdfx_base.deflate_zip import DeflateZip, crc32_combine, deflate_piece


@settings(max_examples=200, deadline=None)
@given(a=st.binary(max_size=300), b=st.binary(max_size=300))
def test_crc32_combine_is_the_crc_of_the_concatenation(a, b):
    assert crc32_combine(zlib.crc32(a), zlib.crc32(b), len(b)) == zlib.crc32(a + b)


def test_crc32_combine_of_long_runs():
    rng = np.random.default_rng(0)
    for n in (1, 7, 8, 1000, 1 << 16, (1 << 20) + 3):
        a, b = rng.bytes(int(rng.integers(0, 50))), rng.bytes(n)
        assert crc32_combine(zlib.crc32(a), zlib.crc32(b), n) == zlib.crc32(a + b), n


def test_sync_flushed_pieces_and_a_final_block_are_one_deflate_stream():
    rng = np.random.default_rng(1)
    pieces = [rng.bytes(100), b"", bytes(5000), rng.integers(0, 3, 3000, dtype=np.uint8).tobytes()]
    stream = b"".join(deflate_piece(p, 1)[0] for p in pieces) + deflate_zip._FINAL_BLOCK
    d = zlib.decompressobj(-15)
    assert d.decompress(stream) == b"".join(pieces) and d.eof and d.unused_data == b""


def _zip(tmp_path, members, heads, threads, piece, names=None):
    z = DeflateZip(str(tmp_path), threads=threads, level=1, piece=piece)
    try:
        for name, chunks in members.items():
            for c in chunks:
                z.add(name, c)
        buf = io.BytesIO()
        z.write(buf, list(names or dict.fromkeys(list(members) + list(heads))), heads)
    finally:
        z.close()
    assert os.listdir(tmp_path) == []   # the spool files are gone
    return buf.getvalue()


@settings(max_examples=30, deadline=None)
@given(sizes=st.lists(st.lists(st.integers(0, 3000), max_size=4), min_size=1, max_size=4),
       threads=st.integers(0, 3), piece=st.sampled_from([1, 7, 256, 1 << 20]), seed=st.integers(0, 2 ** 32 - 1),
       head=st.binary(max_size=40))
def test_zipfile_reads_every_member_with_its_crc(tmp_path_factory, sizes, threads, piece, seed, head):
    rng = np.random.default_rng(seed)
    members = {f"m{i}.bin": [rng.integers(0, 4, n, dtype=np.uint8).tobytes() for n in chunks]
               for i, chunks in enumerate(sizes)}
    data = _zip(tmp_path_factory.mktemp("z"), members, {"m0.bin": head}, threads, piece)
    with zipfile.ZipFile(io.BytesIO(data)) as zf:
        assert zf.testzip() is None   # every CRC-32 checked
        assert zf.namelist() == list(members)
        for name, chunks in members.items():
            expected = (head if name == "m0.bin" else b"") + b"".join(chunks)
            assert zf.read(name) == expected
            info = zf.getinfo(name)
            assert info.compress_type == zipfile.ZIP_DEFLATED and info.file_size == len(expected)


def test_inline_deflate_makes_the_archive_of_the_threads_byte_for_byte(tmp_path, monkeypatch):
    # threads=0 (emdfx run --jobs 1: one core, no helper thread) deflates each piece in add():
    # the same pieces in the same order, so the same bytes as any pool of threads.
    monkeypatch.setattr(deflate_zip.time, "localtime", lambda: __import__("time").gmtime(0))
    rng = np.random.default_rng(3)
    members = {f"m{i}.bin": [rng.integers(0, 5, int(n), dtype=np.uint8).tobytes() for n in rng.integers(0, 5000, 4)]
               for i in range(3)}
    archives = []
    for threads in (0, 1, 3):
        (tmp_path / f"t{threads}").mkdir()
        archives.append(_zip(tmp_path / f"t{threads}", members, {"m1.bin": b"head"}, threads, 999))
    assert archives[0] == archives[1] == archives[2]
    with zipfile.ZipFile(io.BytesIO(archives[0])) as zf:
        assert zf.testzip() is None and zf.read("m1.bin") == b"head" + b"".join(members["m1.bin"])


def test_numpy_load_and_unzip_read_an_npz(tmp_path):
    a = np.random.default_rng(2).normal(size=(5, 7, 9)).astype(np.float32)
    b = np.arange(12, dtype=np.int64).reshape(3, 4)
    header = io.BytesIO()
    np.lib.format.write_array_header_2_0(header, {"descr": "<f4", "fortran_order": False, "shape": a.shape})
    small = io.BytesIO()
    np.lib.format.write_array(small, b, allow_pickle=False)
    spool = tmp_path / "spool"
    spool.mkdir()
    z = DeflateZip(str(spool), threads=2, piece=100)
    for t in range(a.shape[0]):
        z.add("a.npy", a[t])
    path = tmp_path / "r.npz"
    with atomic_write(path) as fh:
        z.write(fh, ["a.npy", "b.npy"], {"a.npy": header.getvalue(), "b.npy": small.getvalue()})
    z.close()
    with np.load(path, allow_pickle=False) as npz:
        assert npz.files == ["a", "b"]
        np.testing.assert_array_equal(npz["a"], a)
        np.testing.assert_array_equal(npz["b"], b)
    if shutil.which("unzip"):
        r = subprocess.run(["unzip", "-t", str(path)], capture_output=True, text=True)
        assert r.returncode == 0 and "No errors detected" in r.stdout, r.stdout + r.stderr


def test_zip64_end_records_when_the_archive_needs_them(tmp_path, monkeypatch):
    # Past 65534 members (or 4 GiB) the end record is ZIP64; zipfile reads both forms.
    z = DeflateZip(str(tmp_path), threads=1)
    names = [f"{i}" for i in range(0xFFFF)]
    buf = io.BytesIO()
    z.write(buf, names, {n: n.encode() for n in names[:3]})
    z.close()
    data = buf.getvalue()
    assert data[-22:-18] == b"PK\x05\x06" and b"PK\x06\x06" in data[-120:]
    with zipfile.ZipFile(io.BytesIO(data)) as zf:
        assert len(zf.namelist()) == 0xFFFF
        assert zf.read("2") == b"2" and zf.read("70") == b""


def test_an_interrupted_write_leaves_no_file(tmp_path, monkeypatch):
    spool = tmp_path / "spool"
    spool.mkdir()
    z = DeflateZip(str(spool), threads=2)
    z.add("a", b"x" * 1000)
    path = tmp_path / "r.npz"

    def interrupted(src, dst, length=0):   # part of the member written, then Ctrl-C
        dst.write(src.read(3))
        raise KeyboardInterrupt

    monkeypatch.setattr(deflate_zip.shutil, "copyfileobj", interrupted)
    with pytest.raises(KeyboardInterrupt):
        with atomic_write(path) as fh:
            z.write(fh, ["a"])
    z.close()
    assert sorted(os.listdir(tmp_path)) == ["spool"] and os.listdir(spool) == []
