"""One module per ``emdfx`` subcommand; each defines ``add_parser(subparsers)`` and ``run(args)``."""

from emdfx_base.errors import ParameterError


def add_clip_source(parser, input_help):
    """The ``INPUT | --stimulus NAME`` pair that every clip-taking command shares."""
    from testvectors.stimuli import STIMULI
    parser.add_argument("input", metavar="INPUT", nargs="?", default=None, help=input_help)
    parser.add_argument("--stimulus", choices=tuple(STIMULI), default=None, metavar="NAME",
                        help=f"generated clip: {', '.join(STIMULI)}")


def clip_from_args(args):
    """The clip of ``INPUT | --stimulus NAME`` cropped to ``--frames``, ``--width``, ``--height``;
    returns ``(frames, source)``. Shared by ``check`` and ``vectors``."""
    import numpy as np

    from testvectors import stimuli

    from ..io import read_clip

    if (args.input is None) == (args.stimulus is None):
        raise ParameterError("give either INPUT or --stimulus NAME")
    for name, lo in (("width", 2), ("height", 1), ("frames", 2)):
        if getattr(args, name) is not None and getattr(args, name) < lo:   # None: the clip's own
            raise ParameterError(f"--{name} must be >= {lo}, got {getattr(args, name)}")
    if not 0.0 <= args.stall < 1.0:
        raise ParameterError(f"--stall must be in [0, 1), got {args.stall}")
    if args.stimulus is not None:
        clip = stimuli.make(args.stimulus, T=args.frames, H=args.height, W=args.width).frames
        return clip, args.stimulus
    clip, _ = read_clip(args.input, frames=slice(0, args.frames))
    if clip.shape[0] < 2:
        raise ParameterError(f"{args.input}: needs at least 2 frames, got {clip.shape[0]}")
    clip = np.ascontiguousarray(clip[:, :args.height, :args.width])
    if clip.shape[2] < 2:
        raise ParameterError(f"{args.input}: frames must be at least 2 pixels wide")
    return clip, args.input
