"""``emdfx verify DIR``: re-check a test-vector folder against its manifest.

Every file listed in ``manifest.json`` must exist with its size and sha256, no other file may be
in the folder (the build products of ``run_verilator.sh`` / ``run_iverilog.sh`` aside), and the
content must agree with the manifest (config, geometry, word counts and packings, latency; see
:func:`testvectors.vectors.verify`). ``--rebuild`` also re-exports the folder from its own
``config.toml`` and stimulus (:func:`testvectors.vectors.rebuild`) and compares ``dut.v``, the
expected outputs and every other file byte for byte. Prints each problem with the file it
concerns and exits 1 on any; exits 0 and prints ``ok`` otherwise.
"""

import argparse
import os

from emdfx_base.errors import InputError

__all__ = ["add_parser", "run"]

DESCRIPTION = """\
Re-check a test-vector folder written by emdfx vectors against its manifest.json: every listed
file must exist with its size and sha256, no other file may be there (what run_verilator.sh and
run_iverilog.sh build aside), and the content must agree with the manifest (config, geometry,
word counts and packings, latency).

--rebuild also re-elaborates dut.v from the folder's config.toml, recomputes the expected
outputs from its stimulus with the integer model, and compares them and every other file byte
for byte with a fresh export (catches a dut.v edited with its hash updated in the manifest)."""


def add_parser(sub):
    p = sub.add_parser("verify", help="re-check the checksums and consistency of a test-vector folder",
                       description=DESCRIPTION,
                       epilog="exit status: 0 all good, 1 on any difference, 2 when DIR is not a folder.",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("folder", metavar="DIR", help="folder written by emdfx vectors")
    p.add_argument("--rebuild", action="store_true",
                   help="also re-export from config.toml and the stimulus and compare byte for byte")
    return p


def run(args):
    from testvectors.vectors import rebuild, verify

    if not os.path.isdir(args.folder):
        raise InputError(f"{args.folder}: {'not a folder' if os.path.exists(args.folder) else 'no such folder'}")
    problems = verify(args.folder)
    if not problems and args.rebuild:
        problems = rebuild(args.folder)
    for line in problems:
        print(f"emdfx verify: FAIL: {line}")
    if problems:
        print(f"emdfx verify: {len(problems)} problem(s) in {args.folder}")
        return 1
    print(f"emdfx verify: ok{' (rebuilt: identical)' if args.rebuild else ''}: {args.folder}")
    return 0
