"""Proof (not a test): an exported top's simulation netlist ``dut_sim.v`` is equivalent to its source.

The source is what the netlist is made from: ``dut_cosim.v`` (the design with unbanked frame
stores) when the export has one, else ``dut.v`` (:func:`testvectors.sim_netlist.source_file`).

For each pipeline, exports a small vector folder (``--width`` x ``--height``, the AXI top as
``emdfx vectors`` writes it: line buffers, frame stores of one word per pixel, framing), makes its
simulation netlist (:func:`testvectors.sim_netlist.sim_verilog`, the passes that
``run_verilator(folder, netlist="sim")`` uses) and proves the two equivalent with
:func:`testvectors.sim_netlist.prove`: every register and named net paired, proven
combinationally or by induction over the paired state. The memories are mapped to flip-flops
for the proof, so the size is kept small; the passes do not depend on it. Minutes of Yosys CPU
per pipeline (``equiv_induct`` over the whole top), so it is not part of the test suite, whose
proofs run on small random designs, with a mutant that must fail.

    python benchmarks/prove_sim_netlist.py [--pipeline pixel-emd|estmd|all] [--width 3] [--height 2]
                                           [--keep DIR] [--timeout SECONDS]

Prints per pipeline the paired bits, how many needed the induction, the unproven ones and the Yosys
CPU time; exit status 1 when any bit stays unproven (``--keep DIR`` keeps ``equiv.log``).
Measured: docs/hardware.md, "Co-simulation speed".
"""

import argparse
import json
import os
import sys
import tempfile
import time

import pipelines
from testvectors import stimuli, vectors
from testvectors.sim_netlist import PASSES, prove, sim_verilog, source_file


def progress(line):
    print(line, file=sys.stderr, flush=True)


def prove_pipeline(name, args, workdir):
    folder = os.path.join(workdir, name, "vectors")
    frames = stimuli.make("small_target", T=2, H=args.height, W=args.width).frames
    vectors.write_vectors(folder, name, frames)
    source = source_file(folder)
    with open(os.path.join(folder, source)) as f:
        gold = f.read()
    with open(os.path.join(folder, "manifest.json")) as f:
        top = json.load(f)["module"]
    t0 = time.perf_counter()
    gate = sim_verilog(gold, top, source=source)
    progress(f"{name}: netlist of {source} {time.perf_counter() - t0:.1f} s; proving (minutes)")
    t0 = time.perf_counter()
    proof = prove(gold, gate, top, workdir=os.path.join(workdir, name, "proof"), timeout=args.timeout)
    return proof, time.perf_counter() - t0


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--pipeline", default="all", choices=("all", *pipelines.NAMES))
    ap.add_argument("--width", type=int, default=3)
    ap.add_argument("--height", type=int, default=2)
    ap.add_argument("--keep", metavar="DIR", help="keep the folders, netlists and equiv.log in DIR")
    ap.add_argument("--timeout", type=float, default=7200.0, metavar="S", help="wall seconds per proof (default 7200)")
    args = ap.parse_args()
    names = pipelines.NAMES if args.pipeline == "all" else (args.pipeline,)
    print(f"passes: {PASSES}")
    failed = []
    with tempfile.TemporaryDirectory() as tmp:
        workdir = args.keep or tmp
        for name in names:
            proof, wall = prove_pipeline(name, args, workdir)
            verdict = "PROVEN" if proof.proven else "NOT PROVEN"
            print(f"{name} {args.width}x{args.height}: {verdict}: {proof.cells} paired bits, "
                  f"{proof.by_induction} by induction, {proof.unproven} unproven; "
                  f"Yosys {proof.cpu_seconds:.0f} s CPU, {wall:.0f} s wall (load average {os.getloadavg()[0]:.1f})")
            if not proof.proven:
                print(proof.log[-1500:])
                failed.append(name)
    if failed:
        raise SystemExit(f"not proven: {', '.join(failed)}")


if __name__ == "__main__":
    main()
