# amaranth: UnusedElaboratable=no
"""hdl.divider: the pipelined photoreceptor divider against the formula of docs/integer-model.md."""

import itertools
import random
from types import SimpleNamespace

import pytest

from fixedpoint import ESTMDConfig, Format
from fixedpoint.estmd import lipetz_divide
from emdfx_base.errors import ParameterError
from hdl.divider import Divider

from .hdl_pipeline_harness import run_pipeline


def reference(iu, lu, out):
    """``fit_photoreceptor(floor(Iu 2**S / (Iu + Lu)))``, ``0/0 -> 2**(S-1)``, and its overflow."""
    S = out.scale
    q = (1 << (S - 1)) if iu + lu == 0 else (iu << S) // (iu + lu)
    word, count = out.convert([q], S)
    return int(word[0]), count


def check(config, pairs, seed, **kw):
    dut = Divider(config)
    out = config.formats["photoreceptor"]
    samples = [{"iu": a, "lu": b} for a, b in pairs]
    got, lat = run_pipeline(dut, samples, ["p", "overflow.photoreceptor"], seed=seed, **kw)
    want = [reference(a, b, out) for a, b in pairs]
    assert [g["p"] for g in got] == [w[0] for w in want]
    assert [g["overflow.photoreceptor"] for g in got] == [w[1] for w in want]
    assert set(lat) == {dut.latency}
    return got


def narrow(pow_data, photoreceptor):
    return ESTMDConfig(None, {"pow_data": pow_data, "photoreceptor": photoreceptor})


def test_exhaustive_5_bit_operands_with_stalls():
    config = narrow(Format(False, 0, 5), Format(False, 1, 5, rounding="half_even", overflow="wrap"))
    pairs = list(itertools.product(range(32), repeat=2))
    check(config, pairs, seed=1)


def test_exhaustive_with_gain_in_the_result_scale():
    # S = frac_bits + gain = 6: the quotient scale follows the format's scale, not its fraction bits.
    config = narrow(Format(False, 0, 4), Format(False, 2, 5, gain=1))
    assert Divider(config).quotient_bits == 7
    check(config, list(itertools.product(range(16), repeat=2)), seed=2, p_stall=0.0, p_bubble=0.0)


@pytest.mark.parametrize("overflow", ["wrap", "saturate"])
def test_result_fit_overflows_are_flagged(overflow):
    # A result format too narrow for 1.0 (the config classes refuse it; the fit logic must still
    # follow the rule): Lu = 0 gives the quotient 2**S, one past the word.
    out = Format(False, 0, 4, overflow=overflow)
    config = SimpleNamespace(formats={"pow_data": Format(False, 0, 4), "photoreceptor": out})
    got = check(config, list(itertools.product(range(16), repeat=2)), seed=3)
    assert sum(g["overflow.photoreceptor"] for g in got) == 15  # Iu = 1..15 with Lu = 0


def test_default_config_random_and_corners():
    config = ESTMDConfig.default()
    top = (1 << config.formats["pow_data"].width) - 1
    rng = random.Random(4)
    pairs = [(0, 0), (0, 1), (1, 0), (top, 0), (0, top), (top, top), (top, top - 1), (1, 1)]
    pairs += [(rng.randrange(top + 1), rng.randrange(top + 1)) for _ in range(600)]
    # operands of very different size: quotients near 0 and near 2**S
    pairs += [(rng.randrange(16), rng.randrange(top + 1)) for _ in range(100)]
    pairs += [(rng.randrange(top + 1), rng.randrange(16)) for _ in range(100)]
    got = check(config, pairs, seed=5)
    S = config.formats["photoreceptor"].scale
    # the integer model's own divide step gives the same words (no fit changes them here)
    assert [g["p"] for g in got] == [int(lipetz_divide(a, b, S)) for a, b in pairs]
    assert got[0]["p"] == 1 << (S - 1) and got[1]["p"] == 0 and got[2]["p"] == 1 << S
    dut = Divider(config)
    assert dut.latency == S + 3 and dut.quotient_bits == S + 1


def test_refuses_a_result_scale_without_a_half():
    out = Format(False, 1, 0)
    config = SimpleNamespace(formats={"pow_data": Format(False, 0, 4), "photoreceptor": out})
    with pytest.raises(ParameterError, match="photoreceptor"):
        Divider(config)
