# amaranth: UnusedElaboratable=no
"""hdl.retina_blur: the Gaussian weighted sum of a window against config.gauss_weights and fixedpoint.estmd."""

import random
from types import SimpleNamespace

import numpy as np
import pytest

import golden
from fixedpoint import ESTMDConfig, Format, estmd
from hdl.retina_blur import RetinaBlur
from testvectors.stimuli import small_target

from .hdl_pipeline_harness import run_pipeline


def reference(c, window):
    acc = int(np.sum(c.gauss_weights * np.asarray(window, dtype=np.int64)))
    (i,), n = c.formats["retina"].convert([acc], c.formats["gauss"].scale)
    return {"i": int(i), "overflow.retina": n}


def check(c, windows, seed):
    dut = RetinaBlur(c)
    got, lat = run_pipeline(dut, [{"window": w} for w in windows], ["i", "overflow.retina"], seed=seed)
    assert got == [reference(c, w) for w in windows]
    assert set(lat) == {dut.latency}
    return dut, got


def random_windows(rng, n, size, hi):
    return [[[rng.randrange(hi + 1) for _ in range(size)] for _ in range(size)] for _ in range(n)]


def test_default_config():
    c = ESTMDConfig.default()
    rng = random.Random(90)
    flat = [[255] * 3 for _ in range(3)]
    dut, got = check(c, random_windows(rng, 600, 3, 255) + [flat], seed=91)
    # unit DC gain: a flat 255 window gives exactly 255 grey levels
    assert got[-1]["i"] == 255 << c.formats["retina"].scale
    # 2 (group sums of 4 cells, 2-input adders) + 4 (constant products) + 1 (their sum)
    # + 2 (rounding, overflow rule)
    assert dut.latency == 9 and len(dut.groups) == 3


@pytest.mark.parametrize("params, formats", [
    (golden.ESTMDParams(blur_size=5, blur_sigma=1.5, subsample=2),
     {"retina": Format(False, 10, 3, rounding="half_even", unit=1 / (255 * 4)),
      "gauss": Format(False, 0, 10, rounding="floor")}),
    (golden.ESTMDParams(blur_size=3, blur_sigma=0.6),
     {"retina": Format(False, 8, 1, rounding="floor", overflow="wrap", unit=1 / 255)}),
], ids=["5x5-subsample2-half_even", "3x3-floor-wrap"])
def test_other_kernels_and_roundings(params, formats):
    c = ESTMDConfig(params, formats)
    rng = random.Random(92)
    dut, _ = check(c, random_windows(rng, 500, params.blur_size, 255 * params.subsample ** 2), seed=93)
    assert dut.receptor_bits == (255 * params.subsample ** 2).bit_length()


@pytest.mark.parametrize("overflow", ["wrap", "saturate"])
def test_overflow_rule(overflow):
    # a retina too narrow for 255 grey levels (refused by the config classes): the rule still holds
    base = ESTMDConfig.default()
    fm = dict(base.formats)
    fm["retina"] = Format(False, 6, 2, overflow=overflow, unit=1 / 255)
    c = SimpleNamespace(params=base.params, gauss_weights=base.gauss_weights, formats=fm)
    _, got = check(c, random_windows(random.Random(94), 300, 3, 255), seed=95)
    assert sum(g["overflow.retina"] for g in got) > 100


def test_matches_the_integer_model_on_a_clip():
    c = ESTMDConfig.default()
    clip = small_target(T=3, H=9, W=13, seed=9).frames
    res = estmd(clip, c)
    pad = np.pad(clip.astype(np.int64), ((0, 0), (1, 1), (1, 1)))
    T, h, w = clip.shape
    windows = [pad[t, y:y + 3, x:x + 3].tolist() for t in range(T) for y in range(h) for x in range(w)]
    dut = RetinaBlur(c)
    got, _ = run_pipeline(dut, [{"window": win} for win in windows], ["i", "overflow.retina"], seed=96)
    assert [g["i"] for g in got] == res.retina.ravel().tolist()
    assert sum(g["overflow.retina"] for g in got) == res.overflow["retina"]
