# amaranth: UnusedElaboratable=no
"""hdl.fdsr: the comparator-selected FDSR step against the doc and fixedpoint.estmd."""

import random

import numpy as np
import pytest

from fixedpoint import ESTMDConfig, Format, estmd
from fixedpoint.formats import round_shift
from hdl.const_product import MULTIPLIER_MODES
from hdl.fdsr import FDSR
from testvectors.stimuli import small_target

from .hdl_pipeline_harness import run_pipeline

OUTPUTS = ["f", "overflow.fdsr_state", "overflow.fdsr"]


def reference(c, v, s, first):
    """docs/integer-model.md, fdsr (per channel v), written out."""
    fm, al = c.formats, c.alphas
    L, S, F = fm["lmc"], fm["fdsr_state"], fm["fdsr"]
    vs = int(round_shift(np.int64(v), L.scale - S.scale, S.round_code))
    if first:
        (s_new,), n_s = S.convert([vs], S.scale)
        return {"f": 0, "s_out": int(s_new), "overflow.fdsr_state": n_s, "overflow.fdsr": 0}
    d = vs - s
    f, n_f = 0, 0
    if d > 0:
        a = al["a_fast"]
        (f,), n_f = F.convert([c.constants["abar"].word * d], fm["abar"].scale + S.scale)
    else:
        a = al["a_slow"]
    (s_new,), n_s = S.convert([s + int(round_shift(np.int64(a * d), fm["alpha"].scale, S.round_code))], S.scale)
    return {"f": int(f), "s_out": int(s_new), "overflow.fdsr_state": n_s, "overflow.fdsr": n_f}


NARROW = {
    "lmc": Format(True, 2, 7, rounding="floor"),  # v up to 4: the u1.9 state wraps
    "fdsr_state": Format(False, 1, 9, rounding="half_even", overflow="wrap"),
    "alpha": Format(False, 0, 12, rounding="floor"),
    "abar": Format(False, 0, 12, rounding="half_up", gain=16),
    "fdsr": Format(False, 0, 6, rounding="floor", overflow="wrap", gain=16),
}


@pytest.mark.parametrize("mode", MULTIPLIER_MODES)
@pytest.mark.parametrize("formats", [None, NARROW], ids=["default", "narrow"])
def test_random_samples_with_stalls(formats, mode):
    c = ESTMDConfig(None, formats)
    fm = c.formats
    L, S = fm["lmc"], fm["fdsr_state"]
    rng = random.Random(60)
    # channel inputs are never negative (lmc words of max(Y, 0)); states over the whole word
    samples = [{"v": rng.randrange(L.hi + 1), "s_in": rng.randrange(S.hi + 1), "first": int(rng.random() < 0.1)}
               for _ in range(800)]
    # d = 0 (slow coefficient, no output), d = +1 LSB, and the extreme differences
    samples += [{"v": 8, "s_in": 8 << (S.scale - L.scale), "first": 0},
                {"v": 8, "s_in": (8 << (S.scale - L.scale)) - 1, "first": 0},
                {"v": L.hi, "s_in": 0, "first": 0}, {"v": 0, "s_in": S.hi, "first": 0},
                {"v": L.hi, "s_in": 0, "first": 1}]
    dut = FDSR(c, multiplier_mode=mode)
    got, lat = run_pipeline(dut, samples, OUTPUTS, state_outputs=["s_out"], seed=61)
    want = [reference(c, s["v"], s["s_in"], s["first"]) for s in samples]
    assert got == want
    assert set(lat) == {dut.latency}
    assert got[-5]["f"] == 0 and got[-3]["f"] > 0 and got[-2]["f"] == 0 and got[-1]["f"] == 0
    if formats is NARROW:  # v up to 4 into a u1.9 state; f of large steps wraps in u0.6 * 2**16
        assert sum(g["overflow.fdsr_state"] for g in got) > 0
        assert sum(g["overflow.fdsr"] for g in got) > 0


def test_matches_the_integer_model_on_a_clip():
    c = ESTMDConfig.default()
    res = estmd(small_target(T=6, H=8, W=12, seed=6).frames, c)
    T, h, w = res.lmc.shape
    lmc = c.formats["lmc"]
    total_state = total_f = 0
    for name, channel in (("f_on", np.maximum(res.lmc, 0)),
                          ("f_off", lmc.convert(np.maximum(-res.lmc, 0), lmc.scale)[0])):
        samples = [{"v": int(channel[t, y, x]), "first": int(t == 0)}
                   for t in range(T) for y in range(h) for x in range(w)]
        got, _ = run_pipeline(FDSR(c), samples, OUTPUTS, feedback={"s_in": "s_out"}, period=h * w, seed=62)
        assert [g["f"] for g in got] == getattr(res, name).ravel().tolist()
        assert getattr(res, name).max() > 0
        total_state += sum(g["overflow.fdsr_state"] for g in got)
        total_f += sum(g["overflow.fdsr"] for g in got)
    assert (total_state, total_f) == (res.overflow["fdsr_state"], res.overflow["fdsr"])


def test_multiplier_widths():
    c = ESTMDConfig.default()
    fm = c.formats
    dut = FDSR(c)
    # v' holds the unsigned magnitude of a channel word, shifted to the state's scale
    v_bits = fm["lmc"].width - 1 + fm["fdsr_state"].scale - fm["lmc"].scale
    d_bits = max(v_bits, fm["fdsr_state"].width) + 1
    assert dut.multipliers == {"S: a_fast|a_slow x d": (fm["alpha"].width, d_bits),
                               "f: abar x d (d > 0)": (fm["abar"].width, d_bits - 1)}
    assert dut.state_bits == fm["fdsr_state"].width
