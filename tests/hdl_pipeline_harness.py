"""Test driver for the enable-gated ESTMD arithmetic pipelines (not a test module itself).

Every unit in ``hdl/`` built on :func:`hdl.delay.delay` has the ports ``en``, ``valid`` and
``valid_out``: a sample enters in a cycle with ``en & valid`` and leaves ``latency`` enabled cycles
later, in a cycle with ``en & valid_out``. :func:`run_pipeline` drives a list of samples through a
unit with random stalls (``en`` low) and bubbles (``valid`` low, inputs set to random garbage), and
returns the output samples in order.
"""

import random

from amaranth.sim import Simulator

__all__ = ["run_pipeline", "random_word"]


def random_word(rng, signal):
    """A random integer in the range of ``signal``'s shape."""
    shape = signal.shape()
    if shape.signed:
        return rng.randrange(-(1 << (shape.width - 1)), 1 << (shape.width - 1))
    return rng.randrange(0, 1 << shape.width)


def run_pipeline(dut, samples, outputs, *, seed=0, p_stall=0.3, p_bubble=0.2, max_cycles=None):
    """Feed ``samples`` (dicts port -> int) into ``dut``; return a dict per output sample.

    Parameters
    ----------
    dut : wiring.Component
        Unit with ``en``, ``valid``, ``valid_out`` ports.
    samples : list of dict
        Input port values of each sample, in order.
    outputs : sequence of str
        Output ports to record for every sample leaving the unit.
    seed : int
        Seed of the stall/bubble/garbage pattern.
    p_stall, p_bubble : float
        Probability of ``en`` low and of an input bubble in a cycle.
    max_cycles : int, optional
        Give up after that many cycles (default: generous bound from the sample count).

    Returns
    -------
    results : list of dict
        ``{port: value}`` for every sample leaving the unit, in order.
    latencies : list of int
        Number of enabled cycles between each sample entering and leaving.
    """
    rng = random.Random(seed)
    inputs = sorted({k for s in samples for k in s})
    results, latencies = [], []
    enter_at = []  # enabled-cycle index at which each sample entered
    if max_cycles is None:
        max_cycles = 200 + int(len(samples) / max(0.05, (1 - p_stall) * (1 - p_bubble)) * 3)

    async def testbench(ctx):
        i = 0
        enabled = 0
        for _ in range(max_cycles):
            if len(results) == len(samples):
                return
            en = rng.random() >= p_stall
            feed = i < len(samples) and rng.random() >= p_bubble
            ctx.set(dut.en, en)
            ctx.set(dut.valid, feed)
            if en and feed:
                for k in inputs:
                    ctx.set(getattr(dut, k), samples[i][k])
            else:
                for k in inputs:
                    ctx.set(getattr(dut, k), random_word(rng, getattr(dut, k)))
            if en and ctx.get(dut.valid_out):
                results.append({k: ctx.get(getattr(dut, k)) for k in outputs})
                latencies.append(enabled - enter_at[len(results) - 1])
            if en and feed:
                enter_at.append(enabled)
                i += 1
            if en:
                enabled += 1
            await ctx.tick()
        raise AssertionError(f"only {len(results)} of {len(samples)} samples left the unit in {max_cycles} cycles")

    sim = Simulator(dut)
    sim.add_clock(1e-8)
    sim.add_testbench(testbench)
    sim.run()
    return results, latencies
