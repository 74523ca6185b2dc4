# amaranth: UnusedElaboratable=no
"""hdl.power_table: both Lipetz lookups against config.power_table and the pow_addr rule."""

import random
from types import SimpleNamespace

import numpy as np
import pytest

from fixedpoint import ESTMDConfig, Format
from emdfx_base.errors import ParameterError
from hdl.power_table import PowerTable

from .hdl_pipeline_harness import run_pipeline


def reference(config, i, l):
    f = config.formats
    table = config.power_table
    ai, ni = f["pow_addr"].convert(np.array([i]), f["retina"].scale)
    al, nl = f["pow_addr"].convert(np.array([l]), f["adapt_state"].scale)
    return {"iu": int(table[ai[0]]), "lu": int(table[al[0]]), "overflow.pow_addr_i": ni, "overflow.pow_addr_l": nl}


def check(config, pairs, seed):
    dut = PowerTable(config)
    samples = [{"i": i, "l": l} for i, l in pairs]
    outs = ["iu", "lu", "overflow.pow_addr_i", "overflow.pow_addr_l"]
    got, lat = run_pipeline(dut, samples, outs, seed=seed)
    assert got == [reference(config, i, l) for i, l in pairs]
    assert set(lat) == {dut.latency}
    return got


def test_default_config_every_address_and_saturating_l():
    config = ESTMDConfig.default()
    f = config.formats
    assert f["retina"].scale == f["pow_addr"].scale  # the default addresses I without rounding
    rng = random.Random(10)
    top_l = f["adapt_state"].hi
    n_i = f["retina"].hi + 1
    # every I word once; L over its whole range, including the rounded-up words that saturate
    pairs = [(i, rng.randrange(top_l + 1)) for i in range(n_i)]
    shift = f["adapt_state"].scale - f["pow_addr"].scale
    edge = (top_l + 1) - (1 << (shift - 1))  # depth - 1/2 addresses: the first L that rounds to depth
    pairs += [(0, top_l), (0, edge), (0, edge - 1), (0, (1 << (shift - 1)) - 1), (0, 1 << (shift - 1))]
    got = check(config, pairs, seed=11)
    assert [g["iu"] for g in got[:n_i]] == [int(v) for v in config.power_table[:n_i]]
    # L words within half an address LSB of the top round up past the table: saturated, flagged
    assert [g["overflow.pow_addr_l"] for g in got[-5:]] == [1, 1, 0, 0, 0]
    assert got[-5]["lu"] == int(config.power_table[-1])
    assert got[-1]["lu"] == int(config.power_table[1]) and got[-2]["lu"] == int(config.power_table[0])


@pytest.mark.parametrize("addr", [Format(False, 6, 3, rounding="floor", overflow="wrap"),
                                  Format(False, 8, 2, rounding="half_even", overflow="saturate")])
def test_narrow_address_formats(addr):
    config = ESTMDConfig(None, {"pow_addr": addr, "pow_data": Format(False, 0, 10, rounding="floor")})
    f = config.formats
    rng = random.Random(12)
    pairs = [(rng.randrange(f["retina"].hi + 1), rng.randrange(f["adapt_state"].hi + 1)) for _ in range(1500)]
    got = check(config, pairs, seed=13)
    if addr.wrap:  # I above 2**6 grey levels wraps in a u6.3 address
        assert sum(g["overflow.pow_addr_i"] for g in got) > 0


def test_refuses_signed_address():
    # the config classes refuse it too; the unit does not rely on that
    base = ESTMDConfig.default()
    fm = dict(base.formats)
    fm["pow_addr"] = Format(True, 7, 4, unit=fm["retina"].unit)
    with pytest.raises(ParameterError, match="pow_addr"):
        PowerTable(SimpleNamespace(formats=fm, power_table=np.zeros(1 << 12, dtype=np.int64)))
