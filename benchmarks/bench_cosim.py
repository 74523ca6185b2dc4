"""Benchmark (not a test): Verilator co-simulation speed at 480x270 for each pipeline, split by phase.

Exports a panning-texture clip (default 8 frames), builds the testbench with Verilator and runs it
(``--repeat`` times, best kept); prints export and build wall times, the run's wall and CPU time and
the simulated input pixel rate (the whole run: process start-up, vector load, simulation; build
excluded). Target: >= 2 Mpx/s (CPU; exit status 1 below it, `--target` sets it). To split the run by phase it also builds a load-only testbench
(the same memories and load code, then ``$finish``; the same runtime-library flags as
``run_verilator.sh``) and times it with no load (process start-up), with the ``.bin`` ``$fread``
load the testbench uses under Verilator, and with the ``$readmemh`` ``.hex`` load (the fallback,
and what Icarus uses); simulation = run - start-up - bin load.
CPU times matter on a shared machine: wall time includes waiting for the processor, and even CPU
time varies by 10-20% from run to run while another job runs, hence best of ``--repeat``.

Measured on the 2-core build machine (CPU seconds of one run at 480x270x8, best of 11 interleaved
runs of the same exported folder; see :mod:`testvectors.verilator` for what each flag does):

    ==========================================  =====================  =====================
    run_verilator.sh                            ESTMD                  pixelEMD
    ==========================================  =====================  =====================
    ``--binary`` (``--timing``, ``#5`` clock)   0.54 s, 1.92 Mpx/s     0.42 s, 2.47 Mpx/s
    clock from the C++ main, no ``--timing``    0.45 s, 2.30 Mpx/s     0.31 s, 3.34 Mpx/s
    ==========================================  =====================  =====================

    python benchmarks/bench_cosim.py [--frames N] [--pipeline pixel-emd|estmd|all] [--stall P]
"""

import argparse
import os
import re
import resource
import subprocess
import tempfile
import time

import pipelines
from testvectors import stimuli, vectors
from testvectors.verilator import find_verilator, run_verilator

TARGET_MPX = 2.0   # issue #6: co-simulation Mpx/s at 480x270, each pipeline

LOAD_ONLY = r"""module tb;
  parameter N_IN = {n_in};
  parameter N_OUT = {n_out};
  parameter IN_BITS = {in_bits};
  parameter OUT_BITS = {out_bits};
  reg [IN_BITS-1:0] stim [0:N_IN-1];
  reg [OUT_BITS-1:0] expect_mem [0:N_OUT-1];
  integer fd, got;
  initial begin
    if ($test$plusargs("hex")) begin
      $readmemh("../stimulus.hex", stim);
      $readmemh("../expected.hex", expect_mem);
    end else if (!$test$plusargs("none")) begin
      fd = $fopen("../stimulus.bin", "rb"); got = $fread(stim, fd); $fclose(fd);
      fd = $fopen("../expected.bin", "rb"); got = $fread(expect_mem, fd); $fclose(fd);
    end
    $display("%h %h", stim[N_IN-1], expect_mem[N_OUT-1]);
    $finish;
  end
endmodule
"""


def timed(cmd, cwd, repeat):
    """Best (wall, cpu) seconds of ``repeat`` runs of ``cmd`` (cpu = the child's user + system)."""
    best = None
    for _ in range(repeat):
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        p = subprocess.run(cmd, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        wall = time.perf_counter() - t0
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        if p.returncode != 0:
            raise SystemExit(f"{' '.join(cmd)} failed:\n{p.stdout[-2000:]}")
        cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
        best = (wall, cpu) if best is None or cpu < best[1] else best
    return best


def load_only(folder, repeat):
    """``{phase: (wall, cpu)}`` of the load-only testbench: start-up, bin load, hex load."""
    text = open(os.path.join(folder, "tb.v")).read()
    params = {k: int(re.search(rf"parameter {k} = (\d+);", text).group(1))
              for k in ("N_IN", "N_OUT", "IN_BITS", "OUT_BITS")}
    sub = os.path.join(folder, "load_only")
    os.makedirs(sub)
    with open(os.path.join(sub, "tb.v"), "w") as fh:
        fh.write(LOAD_ONLY.format(n_in=params["N_IN"], n_out=params["N_OUT"], in_bits=params["IN_BITS"],
                                  out_bits=params["OUT_BITS"]))
    subprocess.run([find_verilator(), "--binary", "-O2", "--top-module", "tb", "--Mdir", "obj", "-o", "Vload",
                    "-MAKEFLAGS", "OPT_GLOBAL=-O2", "-MAKEFLAGS", "CFG_CXXFLAGS_PCH_I=-include", "tb.v"],
                   cwd=sub, check=True,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return {phase: timed(["./obj/Vload", *plus], sub, repeat)
            for phase, plus in (("start-up", ["+none"]), ("bin load", []), ("hex load", ["+hex"]))}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=8)
    ap.add_argument("--width", type=int, default=480)
    ap.add_argument("--height", type=int, default=270)
    ap.add_argument("--pipeline", default="all", choices=("all", *pipelines.NAMES))
    ap.add_argument("--stall", type=float, default=0.0)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--target", type=float, default=TARGET_MPX, metavar="MPX",
                    help=f"least CPU Mpx/s of every pipeline (default {TARGET_MPX:g}); exit status 1 below it")
    args = ap.parse_args()
    slow = []
    frames = stimuli.make("panning_texture", T=args.frames, H=args.height, W=args.width).frames
    names = pipelines.NAMES if args.pipeline == "all" else (args.pipeline,)
    px = frames.size
    for name in names:
        with tempfile.TemporaryDirectory() as tmp:
            folder = f"{tmp}/v"
            t0 = time.perf_counter()
            vectors.write_vectors(folder, name, frames, stall=args.stall)
            export_s = time.perf_counter() - t0
            run = run_verilator(folder)
            if not run.passed:
                raise SystemExit(f"{name}: co-simulation FAILED\n{run.output[-2000:]}")
            wall, cpu = timed(["./obj_dir/Vtb"], folder, args.repeat)
            phases = load_only(folder, args.repeat)
            print(f"{name:10s} {args.width}x{args.height}x{args.frames}: export {export_s:6.1f} s, "
                  f"build {run.build_seconds:6.1f} s, run wall {wall:5.2f} s / cpu {cpu:5.2f} s -> "
                  f"{px / wall / 1e6:5.2f} Mpx/s wall, {px / cpu / 1e6:5.2f} Mpx/s cpu (target >= {args.target:g})")
            if px / cpu / 1e6 < args.target:
                slow.append(name)
            start, binload = phases["start-up"][1], phases["bin load"][1] - phases["start-up"][1]
            hexload = phases["hex load"][1] - phases["start-up"][1]
            print(f"{'':10s} cpu by phase: start-up {start:5.3f} s, bin load {binload:5.3f} s "
                  f"(hex load would be {hexload:5.3f} s), simulation {cpu - start - binload:5.3f} s "
                  f"-> {px / max(cpu - start - binload, 1e-9) / 1e6:5.2f} Mpx/s simulation only")
    if slow:
        raise SystemExit(f"below the {args.target:g} Mpx/s target: {', '.join(slow)}")


if __name__ == "__main__":
    main()
