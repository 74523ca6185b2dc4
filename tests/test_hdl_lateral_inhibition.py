# amaranth: UnusedElaboratable=no
"""hdl.lateral_inhibition: the 5x5 kernel arithmetic against golden's kernel and fixedpoint.estmd."""

import random
from types import SimpleNamespace

import numpy as np
import pytest

from fixedpoint import ESTMDConfig, Format, estmd
from golden.estmd import LI_KERNEL
from hdl.lateral_inhibition import LateralInhibition
from testvectors.stimuli import small_target

from .hdl_pipeline_harness import run_pipeline


def reference(c, window):
    """``q_li(max(sum K * window, 0), fdsr.scale)`` with golden's kernel as integers."""
    acc = int(np.sum(np.asarray(LI_KERNEL, dtype=np.int64) * np.asarray(window, dtype=np.int64)))
    (g,), n = c.formats["li"].convert([max(acc, 0)], c.formats["fdsr"].scale)
    return {"g": int(g), "overflow.li": n}


def random_windows(rng, hi, n):
    out = []
    for _ in range(n):
        w = [[rng.randrange(hi + 1) for _ in range(5)] for _ in range(5)]
        kind = rng.random()
        if kind < 0.3:  # a lone peak: the ring is quiet
            w = [[rng.randrange(8) for _ in range(5)] for _ in range(5)]
            w[2][2] = rng.randrange(hi // 2, hi + 1)
        elif kind < 0.5:  # a frame corner: zero padding on two sides
            for i in range(5):
                for j in range(5):
                    if i < 2 or j < 2:
                        w[i][j] = 0
        out.append(w)
    return out


def check(c, windows, seed):
    dut = LateralInhibition(c)
    got, lat = run_pipeline(dut, [{"window": w} for w in windows], ["g", "overflow.li"], seed=seed)
    assert got == [reference(c, w) for w in windows]
    assert set(lat) == {dut.latency}
    return got


def test_default_config_random_windows():
    c = ESTMDConfig.default()
    hi = c.formats["fdsr"].hi
    rng = random.Random(70)
    full = [[hi] * 5 for _ in range(5)]
    peak = [[0] * 5 for _ in range(5)]
    peak[2][2] = hi
    got = check(c, random_windows(rng, hi, 600) + [full, peak], seed=71)
    assert got[-2]["g"] == 0 and got[-1]["g"] == 2 * hi  # no overflow: li holds 2 * max(f)
    assert any(g["g"] > 0 for g in got[:-2]) and any(g["g"] == 0 for g in got[:-2])


@pytest.mark.parametrize("li", [Format(False, 0, 8, rounding="floor", overflow="wrap", gain=16),
                                Format(False, 0, 7, rounding="half_even", overflow="saturate", gain=16)])
def test_narrow_result_rounds_and_overflows(li):
    # li narrower than 2 * max(f) (refused by the config classes): exercises the rule anyway;
    # u0.7 also drops one bit with half_even
    c = SimpleNamespace(formats={"fdsr": Format(False, 0, 8, gain=16), "li": li})
    rng = random.Random(72)
    got = check(c, random_windows(rng, 255, 500), seed=73)
    assert sum(g["overflow.li"] for g in got) > 0


def test_matches_the_integer_model_on_a_clip():
    c = ESTMDConfig.default()
    res = estmd(small_target(T=5, H=9, W=11, seed=7).frames, c)
    for f_name, g_name in (("f_on", "li_on"), ("f_off", "li_off")):
        f = getattr(res, f_name)
        T, h, w = f.shape
        pad = np.pad(f, ((0, 0), (2, 2), (2, 2)))
        windows = [pad[t, y:y + 5, x:x + 5].tolist() for t in range(T) for y in range(h) for x in range(w)]
        dut = LateralInhibition(c)
        got, _ = run_pipeline(dut, [{"window": win} for win in windows], ["g", "overflow.li"], seed=74)
        assert [g["g"] for g in got] == getattr(res, g_name).ravel().tolist()
        assert getattr(res, g_name).max() > 0
    assert res.overflow["li"] == 0
