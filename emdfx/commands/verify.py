"""``emdfx verify DIR``: re-check a test-vector folder against its manifest.

Every file listed in ``manifest.json`` must exist with its size and sha256, and the content must
agree with the manifest (config, geometry, word counts and packings, latency; see
:func:`testvectors.vectors.verify`). Prints each problem with the file it concerns and exits 1 on
any; exits 0 and prints ``ok`` otherwise.
"""

import argparse

__all__ = ["add_parser", "run"]


def add_parser(sub):
    p = sub.add_parser("verify", help="re-check the checksums and consistency of a test-vector folder",
                       description=__doc__.split("\n\n", 1)[1],
                       epilog="exit status: 0 all good, 1 on any difference.",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("folder", metavar="DIR", help="folder written by emdfx vectors")
    return p


def run(args):
    from testvectors.vectors import verify

    problems = verify(args.folder)
    for line in problems:
        print(f"emdfx verify: FAIL: {line}")
    if problems:
        print(f"emdfx verify: {len(problems)} problem(s) in {args.folder}")
        return 1
    print(f"emdfx verify: ok: {args.folder}")
    return 0
