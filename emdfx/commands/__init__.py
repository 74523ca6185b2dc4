"""One module per ``emdfx`` subcommand; each defines ``add_parser(subparsers)`` and ``run(args)``."""


def add_clip_source(parser, input_help):
    """The ``INPUT | --stimulus NAME`` pair that every clip-taking command shares."""
    from testvectors.stimuli import STIMULI
    parser.add_argument("input", metavar="INPUT", nargs="?", default=None, help=input_help)
    parser.add_argument("--stimulus", choices=tuple(STIMULI), default=None, metavar="NAME",
                        help=f"generated clip: {', '.join(STIMULI)}")
