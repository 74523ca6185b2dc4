"""One module per ``emdfx`` subcommand; each defines ``add_parser(subparsers)`` and ``run(args)``."""
