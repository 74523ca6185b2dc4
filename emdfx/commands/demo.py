"""``emdfx demo``: both pipelines on embedded synthetic clips, pictures and a checked summary.

The demo is a list of :class:`Step` objects (:data:`STEPS`); each runs something, writes its files
into its own sub-folder and returns summary lines. Later work appends steps (integer model,
hardware check, test vectors).

Steps:

1. ``pixel-emd-bar``: a bar moving right; where ``c`` and ``d`` peak and whether the mean ``dh``
   / ``dv`` signs match the true motion (+x, 0).
2. ``pixel-emd-looming``: the looming-boxes scene (the thesis's seq12 kind); the left half should
   move left (``dh < 0``) and the right half right (``dh > 0``): expansion.
3. ``estmd-target``: a small dark target over panning clutter; the output peak per frame against
   the true target position, and the hit rate (peak within 3 px of the target, after a 10-frame
   warm-up; SPEC section 6). The per-frame positions go to ``estmd-target/peaks.csv``.
4. ``integer``: the bit-exact integer models on the same clips against the golden ones: mask
   agreement and SQNR per output, and the ESTMD hit rate on the integer output.
5. ``hardware``: the Amaranth streaming hardware of both pipelines in the simulator, on a small
   crop of the same clips with 30 % random input gaps and output back-pressure, compared sample by
   sample with the integer model.
6. ``vectors``: test vectors of both pipelines exported (``dut.v``, ``tb.v``, ``.hex/.coe/.mif``,
   ``manifest.json``), re-verified (``emdfx verify``), and the self-checking testbench built and
   run in Verilator.

Everything is written atomically into ``--out`` (default ``./emdfx-demo``), ``summary.txt`` last.
Steps 4 and 5 write no files; their results are in ``summary.txt``.

Progress goes to stderr as whole lines (:class:`Progress`): a header per step, a note per
sub-step, the Verilator build's phase every few seconds, and a heartbeat whenever nothing else
was printed for :data:`HEARTBEAT` seconds, so the terminal is never silent for longer, also when
stderr is a file or a pipe.
"""

import argparse
import contextlib
import dataclasses
import os
import shutil
import sys
import threading
import time
from typing import Callable

import numpy as np

import pipelines
from emdfx_base.atomic import atomic_dir, atomic_write

from ..models import run_model
from .run import estmd_peaks, summarize, write_run

__all__ = ["Step", "STEPS", "add_parser", "run", "run_steps", "Progress", "HIT_RADIUS", "WARM_UP", "HEARTBEAT"]

HIT_RADIUS = 3.0   # px: a detection counts when the output peak is this close to the target
WARM_UP = 10       # frames ignored at the start while the ESTMD's filters settle
HEARTBEAT = 5.0    # s: the longest the demo stays silent on stderr
#: What the whole demo takes (measured: README "What the demo shows"); printed at the start.
EXPECTED_TIME = "100-150 s of CPU time (the first run compiles the integer model), 2-6 min by the clock"


@dataclasses.dataclass(frozen=True)
class Step:
    """One demo step.

    Parameters
    ----------
    name : str
        Sub-folder the step writes into (also its label in the summary).
    title : str
        One line saying what the step shows.
    fn : callable
        ``fn(ctx)``: does the work, writes into ``ctx.folder(name)``, and returns summary lines
        (printed and saved), or a pair ``(lines, detail)`` whose ``detail`` lines go to
        ``summary.txt`` only. ``ctx.say(line)`` reports a sub-step on stderr. Raising
        InputError/ParameterError stops the demo with exit code 2.
    """

    name: str
    title: str
    fn: Callable


class Progress:
    """Whole progress lines on a stream (default: the current ``sys.stderr``), and a heartbeat.

    :meth:`step` prints a step header, :meth:`say` a note. While :meth:`beating` is active, a
    background thread prints ``... still working (N s into this step)`` whenever nothing was
    printed for ``interval`` seconds. No carriage returns or bars: a log file or a pipe gets the
    same lines as a terminal.
    """

    def __init__(self, stream=None, interval=HEARTBEAT):
        self.stream = stream
        self.interval = float(interval)
        self._lock = threading.Lock()
        self._last = self._step_start = time.monotonic()
        self._stop = threading.Event()

    def _write(self, line):
        stream = self.stream if self.stream is not None else sys.stderr
        with self._lock:
            stream.write(line + "\n")
            stream.flush()
            self._last = time.monotonic()

    def step(self, line):
        """A step header; the heartbeat counts from here."""
        self._step_start = time.monotonic()
        self._write(line)

    def say(self, line):
        """A note within the current step (indented under its header)."""
        self._write("    " + line)

    def _beat(self):
        while not self._stop.wait(max(0.0, self._last + self.interval - time.monotonic())):
            if time.monotonic() - self._last >= self.interval:
                self._write(f"    ... still working ({time.monotonic() - self._step_start:.0f} s into this step)")

    @contextlib.contextmanager
    def beating(self):
        """The heartbeat thread runs inside the ``with`` block."""
        self._stop.clear()
        thread = threading.Thread(target=self._beat, name="emdfx-demo-heartbeat", daemon=True)
        thread.start()
        try:
            yield self
        finally:
            self._stop.set()
            thread.join()


@dataclasses.dataclass
class Context:
    """What a step gets: the staging root, a place to share results between steps, progress."""

    root: str
    progress: Progress = dataclasses.field(default_factory=Progress)
    shared: dict = dataclasses.field(default_factory=dict)

    def folder(self, name):
        return os.path.join(self.root, name)

    def say(self, line):
        self.progress.say(line)


def _run_stimulus(ctx, name, pipeline, stim, *, model="golden", truth=None, panels=4):
    """Run one pipeline on a stimulus and write its result folder; returns ``(arrays, info)``."""
    T, H, W = stim.frames.shape
    ctx.say(f"{pipeline} {model} model on {stim.name} ({T} frames of {W}x{H})")
    arrays, info = run_model(pipeline, model, stim.frames, fps=stim.fps)
    info.update(input=f"stimulus {stim.name}", stimulus=stim.name, stimulus_params=_jsonable(stim.params),
                shape=list(stim.frames.shape), command="emdfx demo")
    lines = [f"{pipeline} ({model}) on {stim.name}: {stim.description}"] + summarize(pipeline, arrays, info)
    extra = None if truth is None else {"track": np.asarray(truth, dtype=np.float64)}
    ctx.say(f"writing {name}/: result.npz, {panels} panels, animation.mp4")
    write_run(ctx.folder(name), pipeline, stim.frames, arrays, info, panels=panels, truth=truth,
              summary_lines=lines, extra=extra, progress=False)
    ctx.shared[name] = (stim, arrays, info)
    return arrays, info


def _jsonable(d):
    return {k: (v if isinstance(v, (bool, int, float, str)) or v is None else repr(v)) for k, v in d.items()}


def _sign_word(v, pos, neg):
    return pos if v > 0 else neg if v < 0 else "zero"


def _mean(v):
    """A mean for the summary: float noise (|v| < 1e-12, e.g. +7.5e-22 from cancelling terms) is 0."""
    return "0" if abs(v) < 1e-12 else f"{v:+.3g}"


def _peak(a):
    t, y, x = np.unravel_index(int(np.argmax(a)), a.shape)
    return int(t), int(y), int(x)


def step_pixel_emd_bar(ctx):
    from testvectors import stimuli

    stim = stimuli.moving_bar(T=24, H=48, W=64, direction="right", speed=1.0, width=3)
    arrays, _ = _run_stimulus(ctx, "pixel-emd-bar", pipelines.PIXEL_EMD.name, stim)
    dh, dv = float(arrays["dh"].mean()), float(arrays["dv"].mean())
    ok = dh > 0 and abs(dv) < 1e-3 * abs(dh)
    tc, yc, xc = _peak(arrays["c"])
    td, yd, xd = _peak(arrays["d"])
    return [
        f"stimulus: {stim.description}; true motion +x (rightward)",
        f"c peaks at frame {tc} (y {yc}, x {xc}); d peaks at frame {td} (y {yd}, x {xd})",
        f"mean dh {_mean(dh)} ({_sign_word(dh, 'rightward', 'leftward')}), mean dv {_mean(dv)}: "
        + ("matches the true motion" if ok else "DOES NOT match the true motion (+x)"),
    ]


def step_pixel_emd_looming(ctx):
    from testvectors import stimuli

    stim = stimuli.looming_boxes()
    arrays, _ = _run_stimulus(ctx, "pixel-emd-looming", pipelines.PIXEL_EMD.name, stim)
    W = stim.frames.shape[2]
    left, right = float(arrays["dh"][..., : W // 2].mean()), float(arrays["dh"][..., W // 2:].mean())
    ok = left < 0 < right
    tc, yc, xc = _peak(arrays["c"])
    td, yd, xd = _peak(arrays["d"])
    return [
        f"stimulus: {stim.description}; the camera moves forward, so the image expands",
        f"c peaks at frame {tc} (y {yc}, x {xc}); d peaks at frame {td} (y {yd}, x {xd})",
        f"mean dh: left half {left:+.3g} ({_sign_word(left, 'rightward', 'leftward')}), right half "
        f"{right:+.3g} ({_sign_word(right, 'rightward', 'leftward')}): "
        + ("expansion, as the true motion" if ok else "NOT the expansion of the true motion"),
    ]


def step_estmd_target(ctx):
    from testvectors import stimuli

    stim = stimuli.small_target(T=60, H=64, W=128, size=2, polarity="dark", background="clutter",
                                target_velocity=(0.3, 1.2), background_velocity=(0.0, -1.0))
    arrays, info = _run_stimulus(ctx, "estmd-target", pipelines.ESTMD.name, stim, truth=stim.track)
    peaks = estmd_peaks(arrays["output"], int(info["params"]["subsample"]))
    dist = np.hypot(*(peaks - stim.track).T)
    valid = dist[WARM_UP:]
    hits = np.nan_to_num(valid, nan=np.inf) <= HIT_RADIUS
    lines = [f"stimulus: {stim.description}",
             f"hit rate: {hits.mean() * 100:.0f}% of frames {WARM_UP}..{len(dist) - 1} have the output peak within "
             f"{HIT_RADIUS:g} px of the target (median distance {np.nanmedian(valid):.2f} px)",
             "per-frame target and peak positions: estmd-target/peaks.csv (and the table in the top-level summary.txt)"]
    detail = [f"{'frame':>5}  {'target (y, x)':>14}  {'peak (y, x)':>14}  {'distance':>8}"]
    for t in range(len(dist)):
        target = f"({stim.track[t, 0]:5.1f}, {stim.track[t, 1]:5.1f})"
        peak = "(none)" if np.isnan(peaks[t, 0]) else f"({peaks[t, 0]:5.1f}, {peaks[t, 1]:5.1f})"
        far = "-" if not np.isfinite(dist[t]) else f"{dist[t]:.2f}"
        mark = "" if t < WARM_UP else ("  hit" if np.isfinite(dist[t]) and dist[t] <= HIT_RADIUS else "  miss")
        detail.append(f"{t:5d}  {target:>14}  {peak:>14}  {far:>8}{mark}")
    _write_peaks_csv(os.path.join(ctx.folder("estmd-target"), "peaks.csv"), stim.track, peaks, dist)
    ctx.shared["estmd_hit_rate"] = float(hits.mean())
    return lines, detail


def _write_peaks_csv(path, track, peaks, dist):
    """One row per frame: true target and output peak (input pixels), distance, hit/miss/warm-up."""
    rows = ["frame,target_y,target_x,peak_y,peak_x,distance,counted"]
    for t in range(len(dist)):
        counted = "warm-up" if t < WARM_UP else ("hit" if np.isfinite(dist[t]) and dist[t] <= HIT_RADIUS else "miss")
        cells = [f"{v:.3f}" if np.isfinite(v) else "" for v in (*track[t], *peaks[t], dist[t])]
        rows.append(",".join([str(t), *cells, counted]))
    with atomic_write(path, "w", encoding="utf-8") as fh:
        fh.write("\n".join(rows) + "\n")


HW_CROP = (5, 10, 12)  # frames, rows, columns of the hardware crop: the simulator runs ~1k cycles/s
HW_STALL = 0.3


def _crop(ctx, name):
    stim = ctx.shared[name][0]
    T, H, W = HW_CROP
    return np.ascontiguousarray(stim.frames[:T, :H, :W])


def _estmd_crop(ctx):
    """The ESTMD crop centred on the target's position in the first frame (so it has signal)."""
    stim = ctx.shared["estmd-target"][0]
    T, H, W = HW_CROP
    y, x = (int(round(v)) for v in stim.track[0])
    y0 = min(max(0, y - H // 2), stim.frames.shape[1] - H)
    x0 = min(max(0, x - W // 2), stim.frames.shape[2] - W)
    return np.ascontiguousarray(stim.frames[:T, y0:y0 + H, x0:x0 + W])


#: Run in a process of its own from the demo's start (:func:`_start_estmd_compile`): the integer
#: ESTMD's numba kernels on the default config, compiled into numba's on-disk cache (or read from
#: it). On a first run that compilation (about 40 s of one core) then overlaps steps 1-3 and the
#: pixelEMD kernel's compilation on the other core instead of following them; step 4 loads the
#: kernel from the cache. The words are the same: one compiled kernel, whichever process made it.
_COMPILE_ESTMD = ("import numpy as np, fixedpoint; "
                  "fixedpoint.estmd(np.zeros((2, 8, 8), np.uint8), fixedpoint.ESTMDConfig.default())")


def _start_estmd_compile():
    """The :data:`_COMPILE_ESTMD` process (its output discarded), importing this demo's own ``fixedpoint``."""
    import subprocess

    from ..child import spawn_python
    return spawn_python(["-c", _COMPILE_ESTMD], stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                        stderr=subprocess.DEVNULL)


def _stop(proc):
    """End a :func:`_start_estmd_compile` process that is still running (an interrupted or failed demo)."""
    if proc is not None and proc.poll() is None:
        proc.kill()
        proc.wait()


def step_integer(ctx):
    import fixedpoint
    from studies.metrics import hit_rate, mask_agreement, sqnr_db

    lines = []
    stim, gold, _ = ctx.shared["pixel-emd-looming"]
    ctx.say("pixelEMD integer model on the looming boxes (a first run compiles the numba kernels; "
            "they are cached for later runs)")
    fixed = fixedpoint.pixel_emd(stim.frames, fixedpoint.PixelEMDConfig.default()).to_float()
    agree = mask_agreement(gold["mask"], fixed.mask)
    sq = {name: sqnr_db(gold[name], getattr(fixed, name)) for name in ("dh", "dv", "c", "d")}
    lines.append(f"pixelEMD on looming boxes: mask agreement {agree * 100:.2f}%, SQNR "
                 + ", ".join(f"{k} {v:.1f} dB" for k, v in sq.items()))
    stim, gold, _ = ctx.shared["estmd-target"]
    ctx.say("ESTMD integer model on the small target (same: compiled on a first run)")
    compiling = ctx.shared.get("estmd_compile")
    if compiling is not None:
        compiling.wait()   # its kernel is in the cache now (if it failed, the call below compiles)
    fixed = fixedpoint.estmd(stim.frames, fixedpoint.ESTMDConfig.default()).to_float()
    rate = hit_rate(fixed.output, stim.track, radius=HIT_RADIUS, warmup=WARM_UP)
    lines.append(f"ESTMD on the small target: output SQNR {sqnr_db(gold['output'], fixed.output):.1f} dB, "
                 f"hit rate on the integer output {rate * 100:.0f}%")
    ctx.shared["integer_ok"] = agree == 1.0 and min(sq.values()) >= 60
    return lines


def step_hardware(ctx):
    import fixedpoint
    from hdl.simulate import RESULT_NAMES, run_estmd, run_pixel_emd
    from testvectors.check import compare

    lines, total = [], 0
    clip = _crop(ctx, "pixel-emd-bar")
    config = fixedpoint.PixelEMDConfig.default()
    ctx.say(f"pixelEMD hardware: elaborating and simulating a {clip.shape[2]}x{clip.shape[1]} crop of the bar, "
            f"{clip.shape[0]} frames, {HW_STALL:.0%} stalls")
    hw = run_pixel_emd(config, clip, stall=HW_STALL, seed=1)
    ref = fixedpoint.pixel_emd(clip, config)
    n = clip.shape[0] - hw.design.frame_delay
    counts, _ = compare(hw.arrays, {k: getattr(ref, k)[:n] for k in RESULT_NAMES})
    total += sum(counts.values()) + int(any(hw.status.values()))
    lines.append(f"pixelEMD hardware, {clip.shape[2]}x{clip.shape[1]} crop of the bar, {n} output frames, "
                 f"{HW_STALL:.0%} stalls: {sum(counts.values())} mismatches in {sum(v.size for v in hw.arrays.values())} "
                 f"samples, framing status {'clean' if not any(hw.status.values()) else hw.status}")
    clip = _estmd_crop(ctx)
    config = fixedpoint.ESTMDConfig.default()
    ctx.say(f"ESTMD hardware: elaborating and simulating a {clip.shape[2]}x{clip.shape[1]} crop around the target, "
            f"{clip.shape[0]} frames, {HW_STALL:.0%} stalls")
    hw = run_estmd(config, clip, stall=HW_STALL, seed=1)
    ref = fixedpoint.estmd(clip, config)
    counts, _ = compare(hw.arrays, {"output": ref.output})
    total += sum(counts.values()) + int(any(hw.status.values()))
    lines.append(f"ESTMD hardware, {clip.shape[2]}x{clip.shape[1]} crop around the target, {clip.shape[0]} frames, "
                 f"{HW_STALL:.0%} stalls: {sum(counts.values())} mismatches, framing status {'clean' if not any(hw.status.values()) else hw.status}")
    ctx.shared["hardware_mismatches"] = total
    return lines


def step_vectors(ctx):
    from concurrent.futures import ThreadPoolExecutor

    from testvectors.vectors import verify, write_vectors
    from testvectors.verilator import run_verilator

    def build_and_run(pipeline, folder):
        # Progress a little more often than the heartbeat, which then stays quiet during builds.
        cosim = run_verilator(folder, progress=lambda line: ctx.say(f"{pipeline}: {line}"), interval=HEARTBEAT * 0.8)
        shutil.rmtree(os.path.join(folder, "obj_dir"), ignore_errors=True)  # ~200 MB of C++ build; run_verilator.sh rebuilds it
        return cosim

    lines, failures, exported = [], 0, []
    # The Verilator builds (C++ compilers, JOBS=2) run one after the other in a thread while this
    # one exports the next pipeline's vectors (Python and Yosys on one core), so the ESTMD's export
    # overlaps the pixelEMD's build instead of following it; each folder is the same either way.
    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="emdfx-demo-verilator") as builds:
        for pipeline, clip in ((pipelines.PIXEL_EMD.name, _crop(ctx, "pixel-emd-bar")),
                               (pipelines.ESTMD.name, _estmd_crop(ctx))):
            folder = os.path.join(ctx.folder("vectors"), pipeline)
            ctx.say(f"{pipeline}: exporting test vectors (dut.v, tb.v, .hex/.coe/.mif) into vectors/{pipeline}/")
            write_vectors(folder, pipeline, clip, stall=HW_STALL, seed=1, source="emdfx demo")
            exported.append((pipeline, verify(folder), builds.submit(build_and_run, pipeline, folder)))
        for pipeline, problems, build in exported:
            cosim = build.result()
            failures += len(problems) + (0 if cosim.passed else 1)
            lines.append(f"{pipeline}: vectors in vectors/{pipeline}/ verified ({'ok' if not problems else problems[0]}); "
                         f"Verilator testbench {'PASS' if cosim.passed else 'FAIL'}, {cosim.mismatches} mismatches "
                         f"(build {cosim.build_seconds:.0f} s, run {cosim.run_seconds:.1f} s)")
    ctx.shared["vector_failures"] = failures
    return lines


STEPS = [
    Step("pixel-emd-bar", "pixelEMD: a bar moving right", step_pixel_emd_bar),
    Step("pixel-emd-looming", "pixelEMD: looming boxes (expansion)", step_pixel_emd_looming),
    Step("estmd-target", "ESTMD: a small target over moving clutter", step_estmd_target),
    Step("integer", "integer models against the golden models", step_integer),
    Step("hardware", "streaming hardware against the integer models (Amaranth simulator)", step_hardware),
    Step("vectors", "test vectors exported, verified, and run in Verilator", step_vectors),
]


DESCRIPTION = """\
Run both pipelines on embedded synthetic clips (no files needed) and write results, pictures
and a summary.txt that checks them: the pixelEMD's direction outputs against the true motion of a
moving bar and of a looming scene, and the ESTMD's output peak against the true position of a
small target over moving clutter (hit rate within 3 px after a 10-frame warm-up)."""

EPILOG = """\
examples:
  emdfx demo
  emdfx demo --out /tmp/emdfx-demo

the three model steps write a folder each (result.npz, panel PNGs, animation.mp4,
summary.txt; estmd-target/peaks.csv), vectors/ holds the exported test vectors, and the
overall summary.txt is written last. Progress lines go to stderr, at least one every
5 s. The whole demo takes
""" + EXPECTED_TIME + "."


def add_parser(sub):
    p = sub.add_parser("demo", help="both pipelines on built-in synthetic clips, with pictures",
                       description=DESCRIPTION, epilog=EPILOG,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default="emdfx-demo", metavar="DIR", help="output folder (default ./emdfx-demo)")
    return p


def run_steps(steps, ctx):
    """Run ``steps`` in order with progress on ``ctx.progress``; returns ``(lines, detail)``.

    ``lines`` are the summary printed at the end, ``detail`` the same plus the steps' detail
    tables (for ``summary.txt``). A step's header names its folder only when the step wrote one.
    """
    lines, detail = [], []
    with ctx.progress.beating():
        for i, step in enumerate(steps, 1):
            ctx.progress.step(f"[{i}/{len(steps)}] {step.title}")
            t0 = time.perf_counter()
            body = step.fn(ctx)
            body, extra = body if isinstance(body, tuple) else (body, [])
            where = f"{step.name}/, " if os.path.isdir(ctx.folder(step.name)) else ""
            head = [f"[{i}] {step.title}  ({where}{time.perf_counter() - t0:.1f} s)"]
            lines += head + [f"    {ln}" for ln in body] + [""]
            detail += head + [f"    {ln}" for ln in body + extra] + [""]
    return lines, detail


def run(args):
    start = time.perf_counter()
    out = os.path.abspath(args.out)
    lines = [f"emdfx demo: {len(STEPS)} steps, output in {out}", ""]
    progress = Progress()
    progress.step(f"emdfx demo: {len(STEPS)} steps into {out}; {EXPECTED_TIME}")
    compiling = _start_estmd_compile()
    try:
        with atomic_dir(out, last=("result.npz", "summary.txt")) as stage:
            ctx = Context(root=stage, progress=progress, shared={"estmd_compile": compiling})
            body, detail = run_steps(STEPS, ctx)
            detail = lines + detail  # summary.txt: the printed lines plus the steps' detail tables
            lines = lines + body
            failed = [what for what, bad in (
                ("integer model accuracy", not ctx.shared.get("integer_ok", True)),
                ("hardware vs integer model", ctx.shared.get("hardware_mismatches", 0)),
                ("vectors / Verilator", ctx.shared.get("vector_failures", 0))) if bad]
            verdict = "all checks passed" if not failed else "FAILED: " + ", ".join(failed)
            tail = f"{verdict}; done in {time.perf_counter() - start:.1f} s; wrote {out}"
            lines.append(tail)
            detail.append(tail)
            with atomic_write(os.path.join(stage, "summary.txt"), "w", encoding="utf-8") as fh:
                fh.write("\n".join(detail) + "\n")
    finally:
        _stop(compiling)
    print("\n".join(lines))
    return 1 if failed else 0
