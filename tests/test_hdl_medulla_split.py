# amaranth: UnusedElaboratable=no
"""hdl.medulla_split: on = max(Y, 0), off = fit_lmc(max(-Y, 0)), every word of small lmc formats."""

import pytest

from fixedpoint import ESTMDConfig, Format
from hdl.medulla_split import MedullaSplit

from .hdl_pipeline_harness import run_pipeline


@pytest.mark.parametrize("lmc", [Format(True, 1, 5, overflow="saturate"), Format(True, 1, 6, overflow="wrap")])
def test_every_word(lmc):
    c = ESTMDConfig(None, {"lmc": lmc})
    words = list(range(lmc.lo, lmc.hi + 1))
    dut = MedullaSplit(c)
    got, lat = run_pipeline(dut, [{"y": y} for y in words], ["on", "off", "overflow.lmc"], seed=50)
    want = []
    for y in words:
        (off,), n = lmc.convert([max(-y, 0)], lmc.scale)
        want.append({"on": max(y, 0), "off": int(off), "overflow.lmc": n})
    assert got == want
    assert set(lat) == {1}
    assert sum(g["overflow.lmc"] for g in got) == 1  # only -lo does not fit
    assert got[0]["off"] == (lmc.hi if lmc.overflow == "saturate" else lmc.lo)


def test_default_config_corners():
    c = ESTMDConfig.default()
    lmc = c.formats["lmc"]
    ys = [0, 1, -1, lmc.hi, lmc.lo, lmc.lo + 1, 12345, -54321]
    got, _ = run_pipeline(MedullaSplit(c), [{"y": y} for y in ys], ["on", "off", "overflow.lmc"], seed=51)
    assert [(g["on"], g["off"], g["overflow.lmc"]) for g in got] == [
        (0, 0, 0), (1, 0, 0), (0, 1, 0), (lmc.hi, 0, 0), (0, lmc.hi, 1), (0, lmc.hi, 0), (12345, 0, 0), (0, 54321, 0)]
