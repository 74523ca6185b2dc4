"""A zip archive whose members are deflated in threads while their data still arrives.

:mod:`zipfile` deflates one member at a time, in the calling thread, when the archive is written.
:class:`DeflateZip` instead takes each member's data piece by piece (:meth:`DeflateZip.add`) and
deflates every piece in a thread pool at once (zlib releases the GIL), the way ``pigz`` does:

- each piece is a raw deflate stream of its own ended by a sync flush (an empty stored block that
  ends it on a byte boundary, not marked final), so the pieces of a member, concatenated in order
  and followed by one empty final block, are one valid deflate stream (no back-reference crosses
  a piece: each is deflated without the previous piece's window, a few bytes lost per MiB);
- with ``threads=0`` every piece is deflated at once in the caller's thread instead (no pool, no
  helper thread: one core, e.g. ``emdfx run --jobs 1``), the same pieces and the same bytes;
- each piece's CRC-32 is computed in its thread and the member's CRC-32 is combined from them
  (:func:`crc32_combine`, zlib's method);
- the compressed pieces go to a spool file per member as they complete (in order), so memory
  stays bounded by the pieces in flight, not by the archive;
- :meth:`DeflateZip.write` writes the archive: each member's local header (the sizes and CRC
  known by then), an optional head deflated last but stored first (e.g. an ``.npy`` header that
  needs the final shape), the spooled pieces, and the central directory. Every member carries
  ZIP64 size fields (as ``zipfile``'s ``force_zip64``), the end record is ZIP64 when the
  archive needs it.

:mod:`zipfile` and ``numpy.load`` read the result (``tests/test_emdfx_base_deflate_zip.py``).
Write it through :func:`emdfx_base.atomic.atomic_write` so that an interrupted write leaves no
partial file.
"""

import collections
import functools
import os
import shutil
import struct
import tempfile
import time
import zlib
from concurrent.futures import ThreadPoolExecutor

__all__ = ["DeflateZip", "crc32_combine", "deflate_piece", "PIECE_BYTES", "STRATEGY"]

#: Bytes of a member's data deflated as one piece (one thread's task).
PIECE_BYTES = 1 << 22
_FINAL_BLOCK = b"\x03\x00"  # an empty fixed-Huffman block marked final
_U32 = 0xFFFFFFFF


#: zlib's strategy: run-length matches only (distance 1) and Huffman-coded literals. On the
#: arrays ``emdfx run`` saves it is 1.2-3.2x faster than the default strategy at level 1, and
#: the files are about as large: the ESTMD output (float32, 98 % zeros) 537 against 458 MB/s,
#: 1.10 against 1.67 MB for 96 frames of 480x270; the golden ``lmc`` 129 against 40 MB/s, 0.851
#: against 0.854 of its size; ``photoreceptor`` 88 against 36 MB/s, 0.790 against 0.762; the
#: pixelEMD's ``c`` 653 against 654 MB/s (session 9, one core, load 5). Float words rarely
#: repeat at longer distances, so the hash search of the default strategy seldom pays.
STRATEGY = zlib.Z_RLE


def deflate_piece(data, level):
    """``(compressed, crc32, length)`` of one piece: raw deflate (:data:`STRATEGY`), sync-flushed,
    not final."""
    c = zlib.compressobj(level, zlib.DEFLATED, -15, 8, STRATEGY)
    return c.compress(data) + c.flush(zlib.Z_SYNC_FLUSH), zlib.crc32(data), len(data)


def _gf2_times(mat, vec):
    """The 32x32 GF(2) matrix ``mat`` (a list of 32 column words) times the word ``vec``."""
    out = 0
    i = 0
    while vec:
        if vec & 1:
            out ^= mat[i]
        vec >>= 1
        i += 1
    return out


@functools.lru_cache(maxsize=1)
def _zeros_operators():
    """``ops[k]``: the matrix that advances a CRC-32 register over ``2**k`` zero bytes (k < 64)."""
    op = [0xEDB88320] + [1 << n for n in range(31)]  # one zero bit
    for _ in range(3):  # 2, 4, 8 zero bits: one zero byte
        op = [_gf2_times(op, op[n]) for n in range(32)]
    ops = [op]
    for _ in range(63):
        op = [_gf2_times(op, op[n]) for n in range(32)]
        ops.append(op)
    return ops


def crc32_combine(crc1, crc2, len2):
    """The CRC-32 of ``A + B`` from ``crc1 = crc32(A)``, ``crc2 = crc32(B)`` and ``len2 = len(B)``
    (zlib's ``crc32_combine``: ``crc1`` advanced over ``len2`` zero bytes, one precomputed
    operator for each set bit of ``len2``, then xor ``crc2``)."""
    ops = _zeros_operators()
    k = 0
    while len2 > 0:
        if len2 & 1:
            crc1 = _gf2_times(ops[k], crc1)
        len2 >>= 1
        k += 1
    return crc1 ^ crc2


class _Member:
    def __init__(self, spool):
        self.spool = spool          # open binary file of the compressed pieces, in order
        self.pending = collections.deque()   # futures of pieces not yet spooled
        self.crc = 0
        self.size = 0
        self.compressed = 0


class DeflateZip:
    """Members deflated in ``threads`` threads as they are added; :meth:`write` makes the zip.

    Parameters
    ----------
    folder : str
        Where the spool files go (one per member; removed by :meth:`close`).
    threads : int
        Deflating threads (they run beside the caller's own work); 0 deflates each piece in
        :meth:`add`, in the caller's thread (the same archive, byte for byte).
    level : int
        zlib compression level.
    piece : int
        Bytes per piece (:data:`PIECE_BYTES`).
    """

    def __init__(self, folder, threads=1, level=1, piece=PIECE_BYTES):
        self.level, self.piece = int(level), int(piece)
        self.threads = max(0, int(threads))
        self._dir = tempfile.mkdtemp(prefix=".deflate.", dir=folder)
        self._pool = ThreadPoolExecutor(self.threads, thread_name_prefix="deflate") if self.threads else None
        self._members = {}
        self._in_flight = collections.deque()   # (member, future), oldest first

    def add(self, name, data):
        """Append ``data`` (bytes-like; kept referenced until deflated) to member ``name``."""
        member = self._members.get(name)
        if member is None:
            member = self._members[name] = _Member(open(os.path.join(self._dir, f"{len(self._members)}.z"), "wb"))
        view = memoryview(data).cast("B")
        if self._pool is None:  # inline: the caller's thread deflates, nothing kept in flight
            for start in range(0, len(view), self.piece):
                self._spool(member, *deflate_piece(view[start:start + self.piece], self.level))
            return
        for start in range(0, len(view), self.piece):
            fut = self._pool.submit(deflate_piece, view[start:start + self.piece], self.level)
            member.pending.append(fut)
            self._in_flight.append(member)
            # At most 4 pieces a thread (and 2) in flight: memory stays bounded, and the caller
            # waits only when the threads fall behind.
            while len(self._in_flight) > 4 * self.threads + 2:
                self._drain(self._in_flight.popleft(), wait=True)
            self._drain(member, wait=False)

    def _drain(self, member, wait):
        """Spool the member's completed pieces, in order (``wait``: at least the oldest one)."""
        while member.pending and (wait or member.pending[0].done()):
            self._spool(member, *member.pending.popleft().result())
            wait = False

    @staticmethod
    def _spool(member, data, crc, n):
        """Append one deflated piece to the member's spool, its CRC-32 and sizes to the member's."""
        member.spool.write(data)
        member.crc = crc32_combine(member.crc, crc, n)
        member.size += n
        member.compressed += len(data)

    def write(self, fh, names, heads=None):
        """Write the archive of members ``names`` (in that order) to the binary file ``fh``.

        ``heads``: ``{name: bytes}`` stored before the member's added data (deflated here). A
        name in ``heads`` need not have been added. Waits for the pieces still in flight.
        """
        heads = heads or {}
        for name in names:
            member = self._members.get(name)
            if member is not None:
                while member.pending:
                    self._drain(member, wait=True)
                member.spool.flush()
        self._in_flight.clear()
        now = time.localtime()
        dos_time = now.tm_hour << 11 | now.tm_min << 5 | now.tm_sec // 2
        dos_date = (max(now.tm_year, 1980) - 1980) << 9 | now.tm_mon << 5 | now.tm_mday
        directory = []
        offset = fh.tell()
        empty = _Member(None)  # a member with a head only
        for name in names:
            member = self._members.get(name, empty)
            head, head_crc, head_n = deflate_piece(heads.get(name, b""), self.level)
            crc = crc32_combine(head_crc, member.crc, member.size)
            size = head_n + member.size
            compressed = len(head) + member.compressed + len(_FINAL_BLOCK)
            encoded = name.encode("utf-8")
            flags = 0x800  # names in UTF-8
            extra = struct.pack("<HHQQ", 1, 16, size, compressed)
            fh.write(struct.pack("<IHHHHHIIIHH", 0x04034B50, 45, flags, 8, dos_time, dos_date, crc, _U32, _U32,
                                 len(encoded), len(extra)) + encoded + extra)
            fh.write(head)
            if member.spool is not None:
                with open(member.spool.name, "rb") as spool:
                    shutil.copyfileobj(spool, fh, 1 << 18)
            fh.write(_FINAL_BLOCK)
            directory.append((encoded, flags, crc, size, compressed, offset))
            offset = fh.tell()
        cd_start = offset
        for encoded, flags, crc, size, compressed, at in directory:
            extra = struct.pack("<HHQQQ", 1, 24, size, compressed, at)
            fh.write(struct.pack("<IHHHHHHIIIHHHHHII", 0x02014B50, 3 << 8 | 45, 45, flags, 8, dos_time, dos_date, crc,
                                 _U32, _U32, len(encoded), len(extra), 0, 0, 0, 0o644 << 16, _U32) + encoded + extra)
        cd_end = fh.tell()
        n = len(directory)
        if n >= 0xFFFF or cd_start >= _U32 or cd_end - cd_start >= _U32:
            fh.write(struct.pack("<IQHHIIQQQQ", 0x06064B50, 44, 45, 45, 0, 0, n, n, cd_end - cd_start, cd_start))
            fh.write(struct.pack("<IIQI", 0x07064B50, 0, cd_end, 1))
            fh.write(struct.pack("<IHHHHIIH", 0x06054B50, 0, 0, 0xFFFF, 0xFFFF, _U32, _U32, 0))
        else:
            fh.write(struct.pack("<IHHHHIIH", 0x06054B50, 0, 0, n, n, cd_end - cd_start, cd_start, 0))

    def close(self):
        """Stop the threads and remove the spool files."""
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
        for member in self._members.values():
            member.spool.close()
        shutil.rmtree(self._dir, ignore_errors=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
