"""``emdfx run`` on all cores and over many clips: ``--jobs``, ``--inputs``, ``--scheduler``.

- ``--jobs N`` is the number of cores to use; the default is the cores this process may run on
  (:func:`default_jobs`: ``os.sched_getaffinity``, which follows ``taskset``, cgroup cpusets and
  a batch system's binding, so a task given one core runs on one).
- One clip, ``--jobs N``: the integer models' numba kernels run the rows of each frame on ``N``
  threads (``numba.set_num_threads``; at most ``NUMBA_NUM_THREADS``, which numba fixes when it
  starts), the frames in order, and each chunk's saving and deflate run beside the next chunk's
  model (:func:`emdfx.commands.run.stream_run`); ``--jobs 1`` runs all of it in one thread. The
  results are the same for any ``N``.
- Many clips: INPUT a folder of videos (video files and no images; a folder of images stays one
  clip), or ``--inputs LIST`` (a text file, one clip per line; ``#`` comments and blank lines
  skipped; relative paths from the list's folder). One clip per task, ``--jobs N`` worker
  processes (each clip run as ``--jobs 1``: one thread) or the Dask ``--scheduler`` (as ``emdfx sweep``); clip
  ``path/to/name.mp4`` goes to ``OUT/name/`` (a numbered suffix when two clips share a name),
  and ``OUT/clips.txt`` (one line per clip: its subfolder, input, status and last line). The
  whole folder is staged and moved in when every clip is done, ``clips.txt`` last
  (:func:`emdfx_base.atomic.atomic_dir`). A clip that fails is reported in
  ``clips.txt`` and makes the exit status 1; the others are still run.
"""

import contextlib
import io
import os
import sys

from emdfx_base.atomic import atomic_dir, check_out_dir
from emdfx_base.errors import InputError, ParameterError

from ..io import IMAGE_EXTENSIONS, VIDEO_EXTENSIONS

__all__ = ["add_options", "default_jobs", "set_threads", "clip_list", "is_many", "run_many", "subfolders"]

#: Inputs of a folder of clips (a .npy is a clip too).
CLIP_EXTENSIONS = VIDEO_EXTENSIONS + (".npy",)


def add_options(p):
    """Add ``--jobs``, ``--inputs`` and ``--scheduler`` to the ``emdfx run`` parser."""
    p.add_argument("--jobs", type=int, default=None, metavar="N",
                   help="cores to use (default: the cores this process may run on). One clip: the integer "
                        "models' rows on N threads and each chunk saved beside the next one's model (1: all in "
                        "one thread); the same results for any N. Many clips: N worker processes, one "
                        "single-threaded clip each")
    p.add_argument("--inputs", metavar="LIST", default=None,
                   help="text file of clips, one per line (INPUT is then omitted or '-'); each clip's "
                        "results go to OUT/<clip name>/")
    p.add_argument("--scheduler", metavar="ADDRESS", default=None,
                   help="many clips: Dask scheduler, e.g. tcp://host:8786 (needs the 'sweep' extra); "
                        "overrides --jobs")


def default_jobs():
    """The ``--jobs`` default: the number of cores this process may run on (its CPU affinity)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):   # no sched_getaffinity (macOS, Windows)
        return max(1, os.cpu_count() or 1)


def set_threads(jobs):
    """Run the numba kernels on ``jobs`` threads (clipped to ``NUMBA_NUM_THREADS``); returns the count.

    Sets ``OMP_WAIT_POLICY=passive`` unless the environment sets it, before numba starts its
    OpenMP threads (the first call starts them): a worker then sleeps between two kernel calls
    instead of spinning, and leaves its core to the saving and the deflate of the chunk before
    (:func:`emdfx.commands.run.stream_run`). Spinning, ``emdfx run --jobs 2`` took 6.1 CPU ms a
    frame against 3.0 at ``--jobs 1`` (120 frames of 480x270, load 9); passive, 4.5 against 4.1.
    """
    os.environ.setdefault("OMP_WAIT_POLICY", "passive")
    import numba

    n = max(1, min(int(jobs), numba.config.NUMBA_NUM_THREADS))
    numba.set_num_threads(n)
    return n


def _folder_clips(folder):
    names = sorted(os.listdir(folder))
    clips = [os.path.join(folder, n) for n in names if os.path.splitext(n)[1].lower() in CLIP_EXTENSIONS]
    images = [n for n in names if os.path.splitext(n)[1].lower() in IMAGE_EXTENSIONS]
    return clips if clips and not images else None


def clip_list(args):
    """The clips of ``args`` (``--inputs`` or a folder of videos), or None for one clip."""
    if args.inputs is not None:
        if args.input not in (None, "-"):
            raise ParameterError("give either INPUT or --inputs LIST, not both")
        try:
            with open(args.inputs, encoding="utf-8") as fh:
                lines = fh.read().splitlines()
        except OSError as exc:
            raise InputError(f"--inputs {args.inputs}: cannot read the list ({exc.strerror})") from None
        base = os.path.dirname(os.path.abspath(args.inputs))
        clips = []
        for line in lines:
            line = line.split("#", 1)[0].strip()
            if line:
                clips.append(line if os.path.isabs(line) else os.path.join(base, line))
        if not clips:
            raise InputError(f"--inputs {args.inputs}: the list names no clip")
        return clips
    if args.input in (None, "-"):
        raise ParameterError("give INPUT (a clip or a folder of videos) or --inputs LIST")
    if os.path.isdir(args.input):
        return _folder_clips(args.input)
    return None


def is_many(args):
    return clip_list(args) is not None


def subfolders(clips):
    """``OUT`` subfolder name of each clip: its file name without extension, numbered when repeated."""
    seen, out = {}, []
    for clip in clips:
        stem = os.path.splitext(os.path.basename(os.path.normpath(clip)))[0] or "clip"
        n = seen.get(stem, 0)
        seen[stem] = n + 1
        out.append(stem if n == 0 else f"{stem}-{n + 1}")
    return out


def _task(args_dict):
    """One clip in a worker: the one-clip ``emdfx run`` (``args._run``, set by the CLI's parser);
    returns ``(status, message)``."""
    args = _Namespace(**args_dict)
    set_threads(1)
    buf = io.StringIO()
    try:
        with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(io.StringIO()):
            args._run(args)
    except (InputError, ParameterError) as exc:
        return "failed", str(exc).splitlines()[0]
    return "ok", buf.getvalue().strip().splitlines()[-1] if buf.getvalue().strip() else "ok"


class _Namespace:
    def __init__(self, **kw):
        self.__dict__.update(kw)


def _clip_task(payload, args_dict):
    """:func:`_task` in the shape of :func:`studies.scheduling.run_tasks` (no shared payload)."""
    return _task(args_dict)


def run_many(args, clips, scheduler=None):
    """Run every clip of ``clips`` into ``args.out/<name>/``; write ``clips.txt``. Exit status 0 or 1.

    ``scheduler``: a ``dask.distributed.Client`` (tests) instead of ``args.scheduler``.
    """
    if args.jobs is None:
        args.jobs = default_jobs()
    if args.jobs < 1:
        raise ParameterError(f"--jobs must be >= 1, got {args.jobs}")
    out = check_out_dir(args.out, markers=("clips.txt",))
    names = subfolders(clips)
    done = [0]

    def report(i, result):
        done[0] += 1
        print(f"emdfx run: clip {done[0]}/{len(clips)} {names[i]}: {result[0]} ({result[1]})", file=sys.stderr,
              flush=True)

    print(f"emdfx run {args.pipeline}: {len(clips)} clips into {out}", file=sys.stderr, flush=True)
    scheduler = scheduler if scheduler is not None else args.scheduler
    # The whole folder is staged and moved in when every clip is done, clips.txt last.
    with atomic_dir(out, last=("clips.txt",)) as staging:
        tasks = []
        for clip, name in zip(clips, names):
            d = dict(vars(args))
            d.update(input=clip, out=os.path.join(staging, name), inputs=None, jobs=1, scheduler=None)
            tasks.append(d)
        from studies.scheduling import run_tasks
        # One clip per task: in this process, in --jobs worker processes, or on the Dask cluster.
        results = run_tasks(_clip_task, tasks, {}, jobs=args.jobs if len(clips) > 1 else 1, scheduler=scheduler,
                            on_result=report)
        lines = [f"{name}\t{clip}\t{results[i][0]}\t{results[i][1].replace(staging, out)}"
                 for i, (clip, name) in enumerate(zip(clips, names))]
        with open(os.path.join(staging, "clips.txt"), "w", encoding="utf-8") as fh:
            fh.write("\n".join(["# subfolder\tinput\tstatus\tmessage"] + lines) + "\n")
    failed = [names[i] for i in range(len(clips)) if results[i][0] != "ok"]
    print(f"wrote {out}: {len(clips) - len(failed)} of {len(clips)} clips, clips.txt"
          + (f"; failed: {', '.join(failed)}" if failed else ""))
    return 1 if failed else 0
