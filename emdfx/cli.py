"""Entry point of the ``emdfx`` command.

Each subcommand lives in ``emdfx/commands/<name>.py`` with ``add_parser(subparsers)`` returning
its parser and ``run(args)`` returning the exit code. Bad input and bad parameters
(:class:`emdfx_base.errors.InputError`, :class:`emdfx_base.errors.ParameterError`) exit with code 2 and
a one-line message, never a traceback.
"""

import argparse
import importlib
import sys

from emdfx_base.errors import InputError, ParameterError

from . import __version__

# Order is the order of ``emdfx --help``.
COMMANDS = ["run", "demo", "sweep", "formats", "check", "vectors", "verify", "optimize", "synth"]


def build_parser():
    parser = argparse.ArgumentParser(
        prog="emdfx",
        description="Insect-inspired motion detectors: float golden model, bit-exact integer model, "
        "streaming FPGA hardware.",
    )
    parser.add_argument("--version", action="version", version=f"emdfx {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMANDS:
        module = importlib.import_module(f"emdfx.commands.{name.replace('-', '_')}")
        command = module.add_parser(sub)
        command.set_defaults(_run=module.run)
    return parser


def main(argv=None):
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args._run(args) or 0)
    except (InputError, ParameterError) as exc:
        print(f"emdfx {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"emdfx {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
