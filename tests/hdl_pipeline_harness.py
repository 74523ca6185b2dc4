"""Test driver for the enable-gated ESTMD arithmetic pipelines (not a test module itself).

Every unit in ``hdl/`` built on :func:`hdl.delay.delay` has the ports ``en``, ``valid`` and
``valid_out``: a sample enters in a cycle with ``en & valid`` and leaves ``latency`` enabled cycles
later, in a cycle with ``en & valid_out`` (state outputs: ``en & state_valid``). :func:`run_pipeline` drives a list of samples through a
unit with random stalls (``en`` low) and bubbles (``valid`` low, inputs set to random garbage), and
returns the output samples in order.
"""

import random

from amaranth.sim import Simulator

__all__ = ["run_pipeline", "random_word"]


def _flat(port, value=None):
    """Pairs ``(signal, value)`` of a port that may be a (nested) list of signals."""
    if isinstance(port, (list, tuple)):
        out = []
        for k, p in enumerate(port):
            out += _flat(p, None if value is None else value[k])
        return out
    return [(port, value)]


def _get(ctx, port):
    if isinstance(port, (list, tuple)):
        return [_get(ctx, p) for p in port]
    return ctx.get(port)


def member(dut, name):
    """The port ``name`` of ``dut``; ``"overflow.li"`` is the field ``li`` of the ``overflow`` struct."""
    port = dut
    for part in name.split("."):
        port = getattr(port, part)
    return port


def random_word(rng, signal):
    """A random integer in the range of ``signal``'s shape."""
    shape = signal.shape()
    if shape.signed:
        return rng.randrange(-(1 << (shape.width - 1)), 1 << (shape.width - 1))
    return rng.randrange(0, 1 << shape.width)


def run_pipeline(dut, samples, outputs, *, state_outputs=(), feedback=None, period=None, seed=0,
                 p_stall=0.3, p_bubble=0.2, max_cycles=None):
    """Feed ``samples`` (dicts port -> int) into ``dut``; return a dict per output sample.

    Parameters
    ----------
    dut : wiring.Component
        Unit with ``en``, ``valid``, ``valid_out`` ports (and ``state_valid`` for states).
    samples : list of dict
        Input port values of each sample, in order (nested lists for array ports).
    outputs : sequence of str
        Output ports to record for every sample leaving the unit (``en & valid_out``).
    state_outputs : sequence of str
        State output ports, recorded for every sample in a cycle with ``en & state_valid`` and
        merged into that sample's dict.
    feedback : dict, optional
        ``{state_in_port: state_out_port}``: emulate the top level's frame store. Sample ``i``
        reads ``state_in_port`` from slot ``i % period`` of a software store (random words before
        the first write), and the state output of sample ``j`` is written back to slot
        ``j % period``, so frame ``t + 1`` sees the states the unit computed in frame ``t``.
    period : int
        Pixels per frame (slots of the store); needed with ``feedback``.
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
    feedback = dict(feedback or {})
    state_outputs = list(dict.fromkeys(list(state_outputs) + list(feedback.values())))
    inputs = sorted({k for s in samples for k in s} | set(feedback))
    store = {k: [random_word(rng, member(dut, k)) for _ in range(period or 0)] for k in feedback}
    results, latencies, states = [], [], []
    enter_at = []  # enabled-cycle index at which each sample entered
    if max_cycles is None:
        max_cycles = 200 + int(len(samples) / max(0.05, (1 - p_stall) * (1 - p_bubble)) * 3)

    async def testbench(ctx):
        i = 0
        enabled = 0
        for _ in range(max_cycles):
            if len(results) == len(samples) and (not state_outputs or len(states) == len(samples)):
                for r, st in zip(results, states):
                    r.update(st)
                return
            en = rng.random() >= p_stall
            feed = i < len(samples) and rng.random() >= p_bubble
            # outputs first (they are registers): a state written back now is read back now
            if en and ctx.get(dut.valid_out):
                results.append({k: _get(ctx, member(dut, k)) for k in outputs})
                latencies.append(enabled - enter_at[len(results) - 1])
            if state_outputs and en and ctx.get(dut.state_valid):
                st = {k: _get(ctx, member(dut, k)) for k in state_outputs}
                for k_in, k_out in feedback.items():
                    store[k_in][len(states) % period] = st[k_out]
                states.append(st)
            ctx.set(dut.en, en)
            ctx.set(dut.valid, feed)
            if en and feed:
                sample = dict(samples[i])
                for k in feedback:
                    sample[k] = store[k][i % period]
                for k in inputs:
                    for sig, v in _flat(member(dut, k), sample[k]):
                        ctx.set(sig, v)
            else:
                for k in inputs:
                    for sig, _ in _flat(member(dut, k)):
                        ctx.set(sig, random_word(rng, sig))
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
