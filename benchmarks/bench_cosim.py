"""Benchmark (not a test): Verilator co-simulation speed at 480x270 for each pipeline, configuration by configuration.

Exports a panning-texture clip (default 8 frames) once per pipeline, then builds that folder's
``tb.v + dut.v`` with its ``run_verilator.sh`` once per configuration (the opt-in settings the
script reads from the environment, :mod:`testvectors.verilator`), each in its own copy of the
folder, and runs every binary ``--repeat`` times, the configurations interleaved so that they see
the same load of the shared machine; the best CPU time (user + system) counts. Printed per
configuration: build wall and CPU time (apart from the run), the run's CPU time, the input pixel
rate of the whole run (process start-up, vector load, simulation; CPU time), the start-up and load
alone (the same binary with ``+timeout=1``: it loads, resets, stops at the first counted cycle),
and the ratio to ``before`` measured in the same run.

Configurations (``--configs``, comma-separated; default ``before,dut,cosim,sim``, ``all`` for every one):

    before        the build of the figures before issue #18: ``dut.v`` itself (``NETLIST=dut``,
                  the banked frame stores of synthesis), the script's flags at ``-O2`` (``NATIVE=0``),
                  the testbench's own ``$fread`` of the ``.bin`` images (``BIN_LOAD=fread``), the
                  main's ``Vtb::eval()`` loop (``EVAL=step``)
    dut           ``dut.v`` with the testbench's C++ loader of the ``.bin`` images (``$c``)
    cosim         ``dut_cosim.v`` (the same design with one memory per frame store, eleventh
                  session) with the loader: ``run_verilator(folder)``'s default, the one
                  ``--target`` checks (twelfth session: the model's eval function called directly,
                  ``-march=native``); cosim-fread: the same with ``$fread`` (the unbanked stores
                  alone); cosim-step: ``EVAL=step NATIVE=0``, the eleventh session's default;
                  cosim-portable: ``NATIVE=0``
    tb-only       the testbench alone: the design replaced by a stub of its ports (:func:`stub_dut`:
                  always ready, an output beat on every clock, so the checker compares every cycle;
                  its run fails, which is fine), run for the cycles of the design run before it in
                  the same round (``+timeout=``; without it the stub runs to the testbench's
                  timeout, 4x the cycles): the harness's own cost per cycle; tb-only-step: with
                  ``EVAL=step NATIVE=0``
    sim           as ``run_verilator(folder, netlist="sim")`` does it: the simulation
                  netlist ``dut_sim.v`` of ``dut_cosim.v`` (:mod:`testvectors.sim_netlist`, written
                  first; its Yosys CPU time is the ``netlist`` column, apart from the build) with
                  the script's flags and the C++ loader
    sim-fread     the netlist with ``$fread`` (the loader's share)
    lto           the netlist with link-time optimisation (``-CFLAGS -flto -LDFLAGS -flto``)
    sim-wreduce   the same from the earlier pass list with ``wreduce``
                  (:data:`testvectors.sim_netlist.WREDUCE_PASSES`, narrower registers; not proven)
    o3            the same with OPT_FAST=-O3 (portable)
    o3-native     the same with OPT_FAST="-O3 -march=native" (machine-specific, opt-in)
    verilator-O3  the same with VERILATOR_FLAGS=-O3
    threads-2     THREADS=2 (Verilator --threads 2) on the netlist; threads-2-dut the same on dut.v.
                  Runs interleaved like the others; a run past ``--thread-limit`` s wall stops the
                  configuration. Threaded runs are compared by wall time (two cores), the others by CPU.
    native        OPT_FAST="-O2 -march=native"; nosi: -fno-semantic-interposition
    pgo           gcc profile-guided optimisation: instrumented build, a training run of
                  TRAIN_CYCLES cycles, rebuild with -fprofile-use (see build())
    x-unique      --x-assign unique --x-initial unique (the script's are fast)
    inline-all, split-0, split-5k   --inline-mult 0, --output-split 0 (and -cfuncs 0), 5000
    dpi-none, spin-short, spin-long   with threads-2: --threads-dpi none, VL_LOCK_SPINS 500 / 5e6
    nooob         the two DFG rewrites that make bound-checked array reads unconditional off
                  (run_verilator.sh does it for dut_sim.v since the tenth session)
    script        this checkout's run_verilator.sh instead of the one of a kept export
    portable      NATIVE=0 (``-O2`` without ``-march=native``); step: EVAL=step (``Vtb::eval()``)

Fragments join with ``+`` (``script+nooob+native``): their settings merged.

Target (issue #18): ``cosim``, the flow's default, >= ``--target`` (2.0) times ``before`` for
every pipeline; exit status 1 below it (``--target 0`` only reports).

    python benchmarks/bench_cosim.py [--frames N] [--pipeline pixel-emd|estmd|all] [--configs LIST]

    python benchmarks/bench_cosim.py --instructions 20000   # also instructions per cycle (callgrind)

``--instructions CYCLES`` also counts, with valgrind's callgrind, the instructions of one simulated
cycle and of the start-up of each single-threaded binary (steady where CPU times of the shared
machine are not; blind to compiler flags that run the same instructions faster).

Measured (2-core machine shared with other jobs, load 6-10, 480x270x8, best of 5 interleaved
runs; docs/hardware.md "Co-simulation speed", ninth session): ``sim`` 1.62x (pixelEMD) and 1.28x
(ESTMD) in CPU time, 1.27x and 1.21x in instructions. The 2x target is not reached (exit status 1).
Tenth session (load 11-20, "Session 10" there): the netlist read past a memory (a Verilator DFG
bug); fixed, it is 1.38x (pixelEMD) in CPU time and runs more instructions than ``dut.v`` for the
ESTMD; ``-march=native`` 1.08-1.18x, PGO 0.91-1.11x, ``--threads 2`` 20x slower.
Eleventh session (load 3, "Session 11"): ``cosim`` (one memory per frame store) 3.29x for the
ESTMD (1.04 Mpx/s), 1.16x for the pixelEMD, whose ``tb-only`` run is 45 % of it (a stub run of 4x
the cycles: it ran to the timeout). Twelfth session (load 2-3, "Session 12"): the direct eval and
``-march=native``: ``cosim`` 2.94x (ESTMD), 1.45x (pixelEMD; ``tb-only`` 10 % of it at the
design's cycles), the netlist ``sim`` 2.80x (pixelEMD).

    python benchmarks/bench_cosim.py --workdir W --build-only --configs LIST      # nice -n 19
    python benchmarks/bench_cosim.py --workdir W --configs LIST --lock /tmp/bench.lock
"""

import argparse
import contextlib
import fcntl
import hashlib
import json
import os
import re
import resource
import shutil
import subprocess
import sys
import tempfile
import time

import pipelines
from testvectors import stimuli, vectors
from testvectors.sim_netlist import PASSES, SIM_FILE, WREDUCE_PASSES, source_file, write_sim_netlist
from testvectors.verilator import SCRIPT, find_verilator

TARGET_RATIO = 2.0   # issue #18: twice the co-simulation Mpx/s of before, each pipeline
JOBS = 1             # compile jobs per build (the machine is shared; the build CPU time is what is compared)

CONFIGS = {
    "before": {"NETLIST": "dut", "BIN_LOAD": "fread", "EVAL": "step", "NATIVE": "0"},
    "dut": {"NETLIST": "dut"},
    "cosim": {"NETLIST": "cosim"},
    "cosim-fread": {"NETLIST": "cosim", "BIN_LOAD": "fread"},
    "cosim-step": {"NETLIST": "cosim", "EVAL": "step", "NATIVE": "0"},
    "cosim-portable": {"NETLIST": "cosim", "NATIVE": "0"},
    "tb-only": {"NETLIST": "cosim", "_stub": True},
    "tb-only-step": {"NETLIST": "cosim", "EVAL": "step", "NATIVE": "0", "_stub": True},
    "sim": {},
    "sim-fread": {"BIN_LOAD": "fread"},
    "lto": {"VERILATOR_FLAGS": "-CFLAGS -flto -LDFLAGS -flto"},
    "sim-wreduce": {"_passes": WREDUCE_PASSES},
    "o3": {"OPT_FAST": "-O3"},
    "native": {"OPT_FAST": "-march=native"},
    "o3-native": {"OPT_FAST": "-O3 -march=native"},
    "nosi": {"OPT_FAST": "-fno-semantic-interposition"},
    "pgo": {"_pgo": True},
    "verilator-O3": {"VERILATOR_FLAGS": "-O3"},
    "x-unique": {"VERILATOR_FLAGS": "--x-assign unique --x-initial unique"},
    "inline-all": {"VERILATOR_FLAGS": "--inline-mult 0"},
    "split-0": {"VERILATOR_FLAGS": "--output-split 0 --output-split-cfuncs 0"},
    "split-5k": {"VERILATOR_FLAGS": "--output-split 5000"},
    "threads-2": {"THREADS": "2"},
    "threads-2-dut": {"NETLIST": "dut", "THREADS": "2"},
    "dpi-none": {"VERILATOR_FLAGS": "--threads-dpi none"},
    "spin-short": {"VERILATOR_FLAGS": "-CFLAGS -DVL_LOCK_SPINS=500"},
    "spin-long": {"VERILATOR_FLAGS": "-CFLAGS -DVL_LOCK_SPINS=5000000"},
    "script": {"_script": True},
    "portable": {"NATIVE": "0"},
    "step": {"EVAL": "step"},
    "nooob": {"VERILATOR_FLAGS": "-fno-dfg-peephole-replace-cond-with-else-branch-zero "
                                 "-fno-dfg-peephole-replace-logand-with-and"},
}
"""Settings by name. A configuration of ``--configs`` is one name or several joined with ``+``
(``sim+o3-native+pgo``): their settings merged, ``OPT_FAST`` and ``VERILATOR_FLAGS`` joined
(``OPT_FAST`` gets the script's ``-O2`` unless a fragment names an ``-O`` level)."""

TRAIN_CYCLES = 50000
"""Cycles of the ``pgo`` training run (``+timeout=``: about 5 % of a 480x270x8 run, its first frame)."""


def settings(config):
    """The merged settings of a configuration name (fragments joined with ``+``)."""
    merged = {}
    for part in config.split("+"):
        for key, value in CONFIGS[part].items():
            if key in ("OPT_FAST", "VERILATOR_FLAGS") and key in merged:
                merged[key] = f"{merged[key]} {value}"
            else:
                merged[key] = value
    if "OPT_FAST" in merged and not re.search(r"(^|\s)-O", merged["OPT_FAST"]):
        merged["OPT_FAST"] = f"-O2 {merged['OPT_FAST']}"
    return merged


def timed(cmd, cwd, env=None, timeout=None, check=True, output=None):
    """(wall, cpu) seconds of one run of ``cmd`` (cpu = the child's user + system); None on timeout.

    ``output``: a list that receives the run's stdout."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    try:
        p = subprocess.run(cmd, cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                           timeout=timeout)
    except subprocess.TimeoutExpired:
        return None
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if output is not None:
        output.append(p.stdout)
    if check and (p.returncode != 0 or "PASS" not in p.stdout):
        raise SystemExit(f"{' '.join(cmd)} in {cwd} failed:\n{p.stdout[-2000:]}")
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def instructions(folder, cycles):
    """(per-cycle, start-up and load) instructions of ``folder``'s binary from two ``callgrind`` runs.

    The runs stop at ``+timeout=cycles`` and ``+timeout=2*cycles`` (failing, which is fine: the
    count is what is wanted); the difference over ``cycles`` is the instructions of one simulated
    cycle, both ``eval()`` calls and the testbench included, and the rest of the first run is the
    start-up and vector load. Instruction counts do not depend on the load of the machine, so
    they compare configurations that differ in generated code (netlist, Verilator options) where
    the CPU times of a shared machine are noisy; they say nothing about compiler flags that change
    how fast the same instructions run.
    """
    counts = []
    for n in (cycles, 2 * cycles):
        p = subprocess.run(["valgrind", "--tool=callgrind", "--callgrind-out-file=/dev/null", "./obj_dir/Vtb",
                            f"+timeout={n}"], cwd=folder, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        m = re.search(r"Collected : (\d+)", p.stderr)
        if "Process terminating with default action of signal" in p.stderr:
            # e.g. SIGSEGV: an out-of-bounds read of the generated code past the model's allocation,
            # which a native run may survive (the memory after it happens to be mapped)
            raise SystemExit(f"callgrind in {folder}: the binary crashed:\n{p.stderr[-2000:]}")
        if m is None:
            raise SystemExit(f"callgrind in {folder} failed:\n{p.stderr[-2000:]}")
        counts.append(int(m.group(1)))
    per_cycle = (counts[1] - counts[0]) / cycles
    full = subprocess.run(["./obj_dir/Vtb"], cwd=folder, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    run_cycles = int(re.search(r"in (\d+) cycles", full.stdout).group(1))
    start = counts[0] - per_cycle * cycles
    return per_cycle, start, per_cycle * run_cycles + start


def _env(settings_):
    env = dict(os.environ, VERILATOR=find_verilator(), BUILD_ONLY="1", JOBS=str(JOBS),
               **{k: v for k, v in settings_.items() if not k.startswith("_")})
    env["PATH"] = os.path.dirname(sys.executable) + os.pathsep + env.get("PATH", "")
    return env


def _build_once(folder, env):
    out = timed(["nice", "-n", "10", "sh", "run_verilator.sh"], folder, env, check=False)
    if not os.path.exists(os.path.join(folder, "obj_dir", "Vtb")):
        log = open(os.path.join(folder, "obj_dir.build.log")).read()[-2000:]
        raise SystemExit(f"build of {folder} failed:\n{log}")
    return out


def build(folder, settings_):
    """Build ``folder`` with its run_verilator.sh under ``settings_``; (wall, cpu) seconds.

    ``pgo`` (gcc profile-guided optimisation of the generated C++, as Verilator's guide describes
    it): an instrumented build (``-fprofile-generate``, compiling and linking), a training run of
    :data:`TRAIN_CYCLES` cycles (its ``.gcda`` profiles land next to the objects), the objects
    deleted and the model rebuilt with ``-fprofile-use -fprofile-correction``. The times are the
    sum of the three steps.
    """
    if not settings_.get("_pgo"):
        return _build_once(folder, _env(settings_))
    fast = settings_.get("OPT_FAST", "-O2")
    flags = settings_.get("VERILATOR_FLAGS", "")
    gen = dict(settings_, OPT_FAST=f"{fast} -fprofile-generate",
               VERILATOR_FLAGS=f"{flags} -LDFLAGS -fprofile-generate".strip())
    w1, c1 = _build_once(folder, _env(gen))
    w2, c2 = timed(["./obj_dir/Vtb", f"+timeout={TRAIN_CYCLES}"], folder, check=False)
    obj = os.path.join(folder, "obj_dir")
    if not any(f.endswith(".gcda") for f in os.listdir(obj)):
        raise SystemExit(f"pgo: the training run in {folder} wrote no .gcda profile")
    for f in os.listdir(obj):
        if f.endswith(".o") or f.endswith(".a") or f == "Vtb":
            os.remove(os.path.join(obj, f))
    use = dict(settings_, OPT_FAST=f"{fast} -fprofile-use -fprofile-correction -Wno-missing-profile")
    w3, c3 = _build_once(folder, _env(use))
    return w1 + w2 + w3, c1 + c2 + c3


def stub_dut(text):
    """A stand-in for the Verilog design ``text``: its top module's ports, no logic but one register.

    Always ready for input, an output beat on every clock (the input pixel of the clock before
    in ``tdata``'s low bits, so the word changes), status and overflow 0: with it the testbench
    takes an input beat and compares an output beat on every clock, as it does at most in a real
    run, and what the binary costs a cycle is the testbench's, the C++ main's and Verilator's own.
    """
    head = re.search(r"^module\s+(\S+)\(([^)]*)\);\n(.*?)^endmodule", text, re.M | re.S)
    decls = [line for line in head.group(3).splitlines() if re.match(r"\s*(input|output)\b", line)]
    widths = {m.group(2): m.group(1) or "" for m in
              (re.match(r"\s*output\s+(\[[^\]]+\]\s*)?(\S+);", d) for d in decls) if m}
    body = [f"  {d.strip()}" for d in decls]
    body.append("  reg [7:0] last = 0;")
    body.append("  always @(posedge aclk) last <= s_axis_tdata;")
    for name, width in widths.items():
        value = {"s_axis_tready": "1'b1", "m_axis_tvalid": "1'b1"}.get(name, "last" if name.endswith("tdata") else "0")
        body.append(f"  assign {name} = {value};")
    return f"module {head.group(1)}({head.group(2)});\n" + "\n".join(body) + "\nendmodule\n"


def progress(line):
    print(line, file=sys.stderr, flush=True)


def _stimulus_tag(frames, args):
    return f"panning_texture {frames.shape[0]} {frames.shape[2]}x{frames.shape[1]} stall {args.stall}"


def prepare(name, frames, configs, args, top):
    """Export once and build every configuration under ``top``; returns folders, builds, netlist CPU.

    With ``--workdir`` the export and each build are kept and reused by a later run of the same
    stimulus and settings (``.export-done`` and ``build.json`` record them), so the builds can run
    niced apart from the timed runs.
    """
    src = os.path.join(top, "export")
    tag = _stimulus_tag(frames, args)
    done = os.path.join(src, ".export-done")
    if not (os.path.exists(done) and open(done).read().strip() == tag):
        shutil.rmtree(src, ignore_errors=True)
        t0 = time.perf_counter()
        progress(f"{name}: exporting {frames.shape[2]}x{frames.shape[1]}x{frames.shape[0]}")
        vectors.write_vectors(src, name, frames, stall=args.stall)
        with open(done, "w") as f:
            f.write(tag + "\n")
        progress(f"{name}: export {time.perf_counter() - t0:.1f} s")
    folders, builds, netlist_cpu = {}, {}, {}
    for c in configs:
        st = settings(c)
        folders[c] = os.path.join(top, c)
        record = os.path.join(folders[c], "build.json")
        key = {"stimulus": tag, "settings": {k: str(v) for k, v in st.items()}}
        if os.path.exists(record) and os.path.exists(os.path.join(folders[c], "obj_dir", "Vtb")):
            with open(record) as f:
                kept = json.load(f)
            if kept["key"] == key:
                builds[c], netlist_cpu[c] = tuple(kept["build"]), kept["netlist"]
                progress(f"{name}: {c}: kept build ({builds[c][1]:.1f} s CPU)")
                continue
        shutil.rmtree(folders[c], ignore_errors=True)
        shutil.copytree(src, folders[c], copy_function=shutil.copy2)   # mtimes kept: .bin not older than .hex
        netlist_cpu[c] = 0.0
        if st.get("_script"):
            # this checkout's run_verilator.sh instead of the one the export wrote (an export kept
            # in --workdir from an older checkout)
            with open(os.path.join(folders[c], "run_verilator.sh"), "w") as f:
                f.write(SCRIPT)
        if st.get("_stub"):
            design = os.path.join(folders[c], source_file(folders[c]))
            with open(design) as f:
                text = stub_dut(f.read())
            with open(design, "w") as f:
                f.write(text)
        if st.get("NETLIST") not in ("dut", "cosim"):
            # as run_verilator() does: the simulation netlist first (Yosys, timed apart); the passes
            # are deterministic, so a netlist already made from this export with the same passes
            # is copied (its Yosys time reported again)
            passes = st.get("_passes", PASSES)
            key_text = f"{source_file(folders[c])} {passes}"   # made from dut_cosim.v when the export has one
            made = os.path.join(top, f"netlist-{hashlib.sha256(key_text.encode()).hexdigest()[:12]}")
            if os.path.exists(made + ".json"):
                shutil.copy2(made + ".v", os.path.join(folders[c], SIM_FILE))
                with open(made + ".json") as f:
                    netlist_cpu[c] = json.load(f)["cpu"]
            else:
                before = resource.getrusage(resource.RUSAGE_CHILDREN)
                write_sim_netlist(folders[c], passes=passes)
                after = resource.getrusage(resource.RUSAGE_CHILDREN)
                netlist_cpu[c] = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
                shutil.copy2(os.path.join(folders[c], SIM_FILE), made + ".v")
                with open(made + ".json", "w") as f:
                    json.dump({"cpu": netlist_cpu[c], "passes": passes}, f)
            progress(f"{name}: {SIM_FILE} for {c}: {netlist_cpu[c]:.1f} s CPU")
        shown = ' '.join(f'{k}={v!r}' for k, v in st.items() if not k.startswith('_') or v is True)
        progress(f"{name}: building {c} ({shown or 'as exported'})")
        builds[c] = build(folders[c], st)
        progress(f"{name}: build {c} {builds[c][0]:.1f} s wall, {builds[c][1]:.1f} s CPU")
        with open(record, "w") as f:
            json.dump({"key": key, "build": builds[c], "netlist": netlist_cpu[c]}, f)
    return folders, builds, netlist_cpu


@contextlib.contextmanager
def locked(path):
    """An exclusive ``flock`` on ``path`` (none when ``path`` is None): the timed runs only."""
    if path is None:
        yield
        return
    with open(path, "a") as f:
        progress(f"waiting for {path}")
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            progress(f"holding {path}; uptime: {subprocess.run(['uptime'], stdout=subprocess.PIPE, text=True).stdout.strip()}")
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def bench_pipeline(name, frames, configs, args):
    """Rows ``(config, build_wall, build_cpu, run_cpu, load_cpu, netlist_cpu, run_wall)`` (run_cpu None: stopped)."""
    px = frames.size
    with tempfile.TemporaryDirectory() as tmp:
        top = os.path.join(args.workdir, name) if args.workdir else tmp
        os.makedirs(top, exist_ok=True)
        folders, builds, netlist_cpu = prepare(name, frames, configs, args, top)
        if args.build_only:
            return [(c, *builds[c], None, None, netlist_cpu[c], None) for c in configs]
        run, wall, load = {c: None for c in configs}, {c: None for c in configs}, {c: None for c in configs}
        stopped = set()
        # The stub runs as many cycles as the design did: it never ends by itself (an output
        # beat on every clock, so the checker never sees the idle cycles that end a run) and
        # would run to the timeout, 4x the design's cycles at 480x270x8 (the eleventh session's
        # tb-only figures were of such runs). Stubs run last in each round, after a design.
        order = sorted(configs, key=lambda c: bool(settings(c).get("_stub")))
        design_cycles = None
        with locked(args.lock):
            load_avg = os.getloadavg()
            for k in range(args.repeat):
                progress(f"{name}: runs {k + 1}/{args.repeat}")
                for c in order:
                    if c in stopped:
                        continue
                    threaded = bool(settings(c).get("THREADS"))
                    stub = bool(settings(c).get("_stub"))
                    if stub and design_cycles is None:
                        raise SystemExit("a tb-only configuration needs a design configuration in --configs "
                                         "(its cycle count is the stub's run length)")
                    out = []
                    r = timed(["./obj_dir/Vtb", *([f"+timeout={design_cycles}"] if stub else [])], folders[c],
                              timeout=args.thread_limit if threaded else None,
                              check=not stub, output=out)   # the stub's run fails by design
                    if not stub and out:
                        design_cycles = int(re.search(r"in (\d+) cycles", out[0]).group(1))
                    if r is None:
                        progress(f"{name}: {c} stopped after {args.thread_limit:g} s wall")
                        stopped.add(c)
                        run[c] = wall[c] = None
                        continue
                    wall[c] = r[0] if wall[c] is None else min(wall[c], r[0])
                    run[c] = r[1] if run[c] is None else min(run[c], r[1])
                    lo = timed(["./obj_dir/Vtb", "+timeout=1"], folders[c], check=False)
                    load[c] = lo[1] if load[c] is None else min(load[c], lo[1])
            load_avg = (load_avg[0], os.getloadavg()[0])
        counted = {}
        if args.instructions:
            for c in configs:
                if not settings(c).get("THREADS"):
                    progress(f"{name}: callgrind {c}")
                    counted[c] = instructions(folders[c], args.instructions)
        rows = [(c, *builds[c], run[c], load[c], netlist_cpu[c], wall[c]) for c in configs]
    ref_name = args.reference
    ref, ref_wall = run.get(ref_name), wall.get(ref_name)
    print(f"\n{name} {frames.shape[2]}x{frames.shape[1]}x{frames.shape[0]} ({px} input pixels), "
          f"best of {args.repeat}:")
    print(f"  (load average {load_avg[0]:.1f} at the first run, {load_avg[1]:.1f} after the last; netlist: Yosys "
          f"CPU seconds of {SIM_FILE}, 0 for dut.v; Mpx/s from CPU time, and from wall time (Mpx/s wall); "
          f"'vs {ref_name}' from CPU time, from wall time for threaded runs)")
    print(f"  {'configuration':22s} {'netlist':>8s} {'build wall':>10s} {'build cpu':>9s} {'run cpu':>8s} "
          f"{'run wall':>8s} {'Mpx/s':>6s} {'Mpx/s wall':>10s} {'load+start':>10s} {'vs ' + ref_name:>10s}")
    for c, bw, bc, rc, lc, nc, rw in rows:
        if rc is None:
            print(f"  {c:22s} {nc:7.1f}s {bw:9.1f}s {bc:8.1f}s "
                  f"{'>' + format(args.thread_limit, 'g') + ' s wall (stopped)':>35s}")
            continue
        threaded = bool(settings(c).get("THREADS"))
        t, t_ref = (rw, ref_wall) if threaded else (rc, ref)
        ratio = f"{t_ref / t:9.2f}x" if t_ref else ""
        lcs = f"{lc:9.3f}s" if lc is not None else ""
        print(f"  {c:22s} {nc:7.1f}s {bw:9.1f}s {bc:8.1f}s {rc:7.3f}s {rw:7.3f}s {px / t / 1e6:6.2f} "
              f"{px / rw / 1e6:10.2f} {lcs:>10s} {ratio:>10s}")
    if counted:
        ref_i = counted.get(ref_name, (None, None, None))[0]
        print(f"  instructions (callgrind, +timeout={args.instructions} and {2 * args.instructions}; "
              "independent of the load):")
        ref_run = counted.get(ref_name, (None, None, None))[2]
        for c, (per, start, whole) in counted.items():
            ratio = f"{ref_i / per:6.2f}x" if ref_i else ""
            whole_ratio = f"{ref_run / whole:6.2f}x" if ref_run else ""
            print(f"  {c:22s} {per:8.0f} per cycle {ratio:>7s} {start / 1e6:7.0f} M start+load "
                  f"{whole / 1e9:7.2f} G whole run {whole_ratio:>7s} (vs {ref_name})")
    return rows


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=8)
    ap.add_argument("--width", type=int, default=480)
    ap.add_argument("--height", type=int, default=270)
    ap.add_argument("--pipeline", default="all", choices=("all", *pipelines.NAMES))
    ap.add_argument("--stall", type=float, default=0.0)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--instructions", type=int, default=0, metavar="CYCLES",
                    help="also count instructions per simulated cycle with valgrind's callgrind "
                         "(runs of CYCLES and 2*CYCLES cycles; 0: off, the default)")
    ap.add_argument("--configs", default="before,dut,cosim,sim",
                    help=f"comma-separated from {', '.join(CONFIGS)}, or all (default before,dut,cosim,sim)")
    ap.add_argument("--thread-limit", type=float, default=60.0, metavar="S",
                    help="wall seconds after which a threaded run is stopped (default 60)")
    ap.add_argument("--target", type=float, default=TARGET_RATIO, metavar="RATIO",
                    help=f"least ratio --best/--reference of every pipeline (default {TARGET_RATIO:g}); exit status 1 "
                         "below it; 0 only reports")
    ap.add_argument("--best", default="cosim", metavar="CONFIG",
                    help="the configuration --target checks (default cosim, the flow's default)")
    ap.add_argument("--reference", default="before", metavar="CONFIG",
                    help="the configuration the ratios are taken to (default before, the issue's baseline)")
    ap.add_argument("--workdir", metavar="DIR",
                    help="keep the export and the builds in DIR/<pipeline>/ and reuse them when the stimulus and "
                         "settings match (build niced with --build-only, then time)")
    ap.add_argument("--build-only", action="store_true", help="export and build, no runs")
    ap.add_argument("--lock", metavar="FILE",
                    help="hold an exclusive flock on FILE during the timed runs only (e.g. /tmp/bench.lock)")
    args = ap.parse_args()
    configs = list(CONFIGS) if args.configs == "all" else [c.strip() for c in args.configs.split(",") if c.strip()]
    bad = [c for c in configs if any(part not in CONFIGS for part in c.split("+"))]
    if bad:
        ap.error(f"unknown configuration {', '.join(bad)} (known: {', '.join(CONFIGS)}, joined with +)")
    if args.build_only:
        args.target = 0
    if args.target and not {args.reference, args.best} <= set(configs):
        ap.error(f"--target needs the configurations {args.reference} and {args.best} (or --target 0)")
    frames = stimuli.make("panning_texture", T=args.frames, H=args.height, W=args.width).frames
    names = pipelines.NAMES if args.pipeline == "all" else (args.pipeline,)
    slow = []
    for name in names:
        rows = {r[0]: r for r in bench_pipeline(name, frames, configs, args)}
        if args.target:
            col = 6 if settings(args.best).get("THREADS") else 3   # wall time for threaded runs
            best = rows[args.best][col]
            ratio = rows[args.reference][col] / best if best else 0.0   # None: a threaded run stopped
            if ratio < args.target:
                slow.append(f"{name} {ratio:.2f}x")
    if slow:
        raise SystemExit(f"below the {args.target:g}x target ({args.best} vs {args.reference}): {', '.join(slow)}")

if __name__ == "__main__":
    main()
