# amaranth: UnusedElaboratable=no
"""hdl.pixel_emd: the streaming pixelEMD is bit-exact with fixedpoint.pixel_emd.

Every configuration kind (FIR and recursive, neighbourhoods 26/18/8, shifts 1 and 2, the three
c poolings, default and narrow formats with floor/half_even rounding and wrap), on random clips
and named stimuli, without and with random input gaps and output back-pressure, around framing
faults and resets, plus throughput, the documented numbers and Verilog export.
"""


import numpy as np
import pytest
from amaranth.back import verilog
from amaranth.hdl import Module
from amaranth.lib import wiring

from fixedpoint import Format, PixelEMDConfig
from golden import PixelEMDParams
from emdfx_base.errors import ParameterError
from hdl import FrameStore, PixelEMD
from hdl.isqrt import Isqrt
from hdl.pooling import STEPS_PER_STAGE, Pooling
from hdl.simulate import frame_beats, simulate_stream, split_frames, results_to_arrays
from testvectors import stimuli

from .hdl_helpers import (FAULTS, assert_same, docstring_lag_table, evaluate_lag, expected_after_fault, fault_pixels,
                          faulty_beats, model_outputs, run_pixel_emd)


def narrow(params):
    """Narrow formats with every rounding rule and wrap where the range allows it."""
    cfg = PixelEMDConfig(params).widen(-6)
    changes = {
        "hx": dict(rounding="half_even"), "gx": dict(rounding="floor"),
        "lp_state": dict(rounding="half_even"),
        "y": dict(rounding="half_even", overflow="wrap"),
        "direction": dict(rounding="floor", overflow="wrap"),
        "correlation": dict(rounding="half_even"),
        "d": dict(rounding="half_even"), "c": dict(rounding="half_up", overflow="wrap"),
    }
    for stage, kw in changes.items():
        cfg = cfg.replace_format(stage, **kw)
    return cfg


def config(name):
    filters, nb, shift, pool, formats = name.split("-")
    params = PixelEMDParams(filters={"fir": "fir", "rec": "recursive"}[filters], neighborhood=int(nb),
                            shift=int(shift), c_pool=pool)
    return PixelEMDConfig(params) if formats == "default" else narrow(params)


CONFIGS = [
    "fir-26-1-vector-default", "fir-18-2-sum-default", "fir-8-1-product-default",
    "rec-26-1-vector-default", "rec-18-2-product-default", "rec-8-1-sum-default",
    "fir-26-2-vector-narrow", "rec-8-1-product-narrow", "fir-18-1-sum-narrow", "rec-26-2-vector-narrow",
]


def random_clip(seed, T=5, H=6, W=8):
    """Noise with moving structure, so every stage sees non-zero values."""
    rng = np.random.default_rng(seed)
    base = rng.integers(0, 256, (H, W + T))
    clip = np.stack([np.roll(base, t, axis=1)[:, :W] for t in range(T)])
    noise = rng.integers(-40, 41, clip.shape)
    return np.clip(clip + noise, 0, 255).astype(np.uint8)


def check(cfg, frames, **kw):
    hw = run_pixel_emd(cfg, frames, **kw)
    want = model_outputs(frames, cfg)
    assert_same(hw.arrays, want)
    assert hw.incomplete == 0 and not any(hw.status.values())
    return hw, want


@pytest.mark.parametrize("name", CONFIGS)
def test_bit_exact_on_random_clips(name):
    cfg = config(name)
    _, want = check(cfg, random_clip(len(name)))
    assert want["mask"].any() and want["d"].any() and want["c"].any()


@pytest.mark.parametrize("shape, kw", [
    ((4, 1, 2), {}),                                          # the smallest frame: one line of two pixels
    ((4, 3, 4), {"shift": 3, "neighborhood": 18}),            # neighbours beyond the frame
    ((4, 4, 5), {"h_len": 1, "g_len": 1, "g_delay": 0}),      # no mask history: a zero-width store
    ((4, 2, 2), {"filters": "recursive"}),
])
def test_bit_exact_on_tiny_frames(shape, kw):
    frames = np.random.default_rng(3).integers(0, 256, shape, dtype=np.uint8)
    check(PixelEMDConfig(PixelEMDParams(**kw)), frames, stall=0.3, seed=1)


@pytest.mark.parametrize("name", ["fir-26-1-vector-default", "rec-18-1-vector-default", "fir-8-2-sum-narrow"])
@pytest.mark.parametrize("stimulus, size, kw", [("moving_bar", (6, 8), {}), ("panning_texture", (6, 8), {}),
                                                ("looming_boxes", (8, 12), {"approach_speed": 0.15})])
def test_bit_exact_on_named_stimuli(name, stimulus, size, kw):
    H, W = size
    frames = stimuli.make(stimulus, T=5, H=H, W=W, **kw).frames
    _, want = check(config(name), frames)
    assert want["mask"].any()


@pytest.mark.parametrize("name, seed", [("fir-26-1-vector-default", 1), ("rec-26-2-product-narrow", 2),
                                        ("fir-18-2-sum-default", 3), ("rec-8-1-vector-narrow", 4)])
def test_bit_exact_under_gaps_and_back_pressure(name, seed):
    hw, _ = check(config(name), random_clip(seed), stall=0.35, seed=seed)
    frames = 5 - hw.design.frame_delay
    # The stalls really slowed it down (1.3: since session 10 the output queue's 8 entries absorb
    # more of the back-pressure than the two-entry slice did; fir-18-2-sum, seed 3: 1.37).
    assert hw.cycles > 1.3 * frames * hw.design.period


@pytest.mark.parametrize("name", ["fir-8-1-vector-default", "rec-26-1-sum-default"])
@pytest.mark.parametrize("kind", list(FAULTS))
def test_framing_fault_sets_status_and_resynchronises(name, kind):
    cfg = config(name)
    # tall enough that the output (flush beats behind the input) is already out at the fault
    frames = random_clip(7, T=6, H=11, W=7)
    beats, good, restart = faulty_beats(frames, kind, 2)
    hw = run_pixel_emd(cfg, beats=beats, width=7, height=11, stall=0.3, seed=5)
    assert hw.design.flush < 10 * 7
    assert hw.status == {k: int(k == FAULTS[kind]) for k in FAULTS}
    # The output frame in flight (8: the broken frame's, 26: its predecessor's) is completed:
    # the model's up to the first padding beat, zeros after; every frame is well formed.
    pixels = fault_pixels(kind, 11, 7)
    padded_from = None if pixels is None else pixels - hw.design.flush
    assert_same(hw.arrays, expected_after_fault(frames, cfg, good, restart, padded_from=padded_from))
    assert hw.incomplete == 0


@pytest.mark.parametrize("name", ["fir-18-1-vector-default", "rec-26-2-vector-default"])
def test_reset_mid_frame_recovers_at_next_sof(name):
    cfg = config(name)
    frames = random_clip(8, T=6, H=5, W=7)
    reset_at = 2 * 35 + 4 * 7 + 3          # frame 2, last line
    hw = run_pixel_emd(cfg, beats=frame_beats(frames), width=7, height=5, stall=0.3, seed=6, resets=[reset_at])
    assert not any(hw.status.values())
    assert_same(hw.arrays, expected_after_fault(frames, cfg, 2, 3))


@pytest.mark.parametrize("name", ["fir-26-1-vector-default", "rec-8-2-product-default"])
def test_throughput_is_one_pixel_per_clock_plus_flush(name):
    cfg = config(name)
    W, H = 10, 7
    frames = random_clip(9, T=4, H=H, W=W)
    hw = run_pixel_emd(cfg, frames)
    d = hw.design
    p = cfg.params
    q = Isqrt.lag_for(Pooling.root_widths(cfg)[0], STEPS_PER_STAGE)
    assert d.flush == (p.shift + 1) * W + p.shift + 26 + q      # the documented formula
    # Input sof acceptances: the input slice takes frame 1's sof as soon as frame 0's last
    # pixel leaves it (before the flush); from then on one frame cycle apart.
    per_frame = np.diff(hw.sof_cycles)
    assert list(per_frame) == [W * H] + [W * H + d.flush] * 2
    assert d.latency == d.flush + 1


def test_documented_memory_numbers():
    W = 20
    for nb, bits in ((8, 8), (18, 9), (26, 11)):
        assert PixelEMD(config(f"fir-{nb}-1-vector-default"), W, 5).store_bits["pixel_store"] == bits
    fir, rec = config("fir-26-1-vector-default"), config("rec-26-2-vector-default")
    assert PixelEMD(fir, W, 5).store_bits["filter_store"] == 10
    assert PixelEMD(rec, W, 5).store_bits["filter_store"] == 3 * rec.formats["lp_state"].width
    d = PixelEMD(rec, W, 5)
    f, s = rec.formats, 2
    mask_beats = d.lags["pooling"] - d.lags["filters_in"]
    dir_beats = d.lags["pooling"] - d.lags["emd_products"]
    want = (2 * W * 3 + 2 * s * W * f["gx"].width + s * W * f["hx"].width
            + (mask_beats - 2) + (2 * f["direction"].width * (dir_beats - 2) if dir_beats >= 4 else 0))
    assert d.line_buffer_bits == want


class WithStores(wiring.Component):
    """A PixelEMD with external frame-store ports, wired to on-chip FrameStores from outside."""

    def __init__(self, cfg, W, H):
        self.design = PixelEMD(cfg, W, H, external_stores=True)
        self.period = self.design.period
        super().__init__({})
        self.i, self.o = self.design.i, self.design.o
        self.status, self.overflow = self.design.status, self.design.overflow

    def elaborate(self, platform):
        m = Module()
        m.submodules.design = d = self.design
        m.submodules.pixel_store = ps = FrameStore(d.pixel_store_shape, d.width * d.height)
        m.submodules.filter_store = fs = FrameStore(d.filter_store_shape, d.width * d.height)
        wiring.connect(m, d.pixel_store, ps.port)
        wiring.connect(m, d.filter_store, fs.port)
        return m


def test_external_frame_stores():
    cfg = config("rec-18-1-vector-default")
    frames = random_clip(10, T=4, H=5, W=6)
    dut = WithStores(cfg, 6, 5)
    run = simulate_stream(dut, frame_beats(frames), stall=0.3, seed=1, expect=4 * 30)
    done, incomplete = split_frames(run.outputs, 6, 5)
    assert incomplete == 0
    assert_same(results_to_arrays(done, 5, 6), model_outputs(frames, cfg))


class Unchecked(PixelEMDConfig):
    """A config whose formats may be too narrow for their stage (to provoke overflow)."""

    def _validate(self):
        self.constants


def test_overflow_flags_follow_the_integer_model():
    base = PixelEMDConfig(PixelEMDParams(neighborhood=8, c_pool="product"))
    formats = dict(base.formats)
    formats.update(direction=Format(True, -2, 12, overflow="wrap"), d=Format(False, -2, 10),
                   correlation=Format(False, -3, 14))
    cfg = Unchecked(base.params, formats)
    frames = random_clip(11)
    hw = run_pixel_emd(cfg, frames, stall=0.2, seed=2)
    ref = model_outputs(frames, cfg)
    assert_same(hw.arrays, ref)
    from fixedpoint import pixel_emd
    counts = pixel_emd(frames, cfg).overflow
    assert hw.overflow == {stage: int(n > 0) for stage, n in counts.items()}
    assert 0 < sum(hw.overflow.values()) < len(hw.overflow)


@pytest.mark.parametrize("name, external", [("fir-26-1-vector-default", False), ("rec-18-2-sum-narrow", True)])
def test_verilog_export(name, external):
    design = PixelEMD(config(name), 12, 5, external_stores=external)
    text = verilog.convert(design, name="pixel_emd")
    header = text[text.index("module pixel_emd("):].split(";", 1)[0]
    for port in ("i__payload", "i__valid", "i__ready", "o__payload", "o__valid", "o__ready", "status", "overflow"):
        assert port in header
    assert ("pixel_store__read_addr" in header) == external


def test_bad_parameters_are_refused():
    with pytest.raises(ParameterError, match="width"):
        PixelEMD(PixelEMDConfig.default(), 1, 5)
    with pytest.raises(ParameterError, match="PixelEMDConfig"):
        PixelEMD(PixelEMDParams(), 8, 6)


@pytest.mark.parametrize("params, width", [
    (PixelEMDParams(), 6), (PixelEMDParams(filters="recursive", neighborhood=8, shift=2), 16),
    (PixelEMDParams(c_pool="sum", shift=3), 11), (PixelEMDParams(c_pool="product", neighborhood=18), 7),
])
def test_docstring_lag_table_is_the_design(params, width):
    # The stage table of the module docstring, evaluated for this config and width, is the
    # design's lags (so the documentation cannot drift from the hardware).
    import importlib
    cfg = PixelEMDConfig(params)
    d = PixelEMD(cfg, width, 5)
    n = Pooling.root_widths(cfg)[0]
    q = -(-(-(-n // 2)) // STEPS_PER_STAGE) - 1           # ceil(ceil(n / 2) / k) - 1
    rows = docstring_lag_table(importlib.import_module("hdl.pixel_emd").__doc__)
    assert sorted(key for _, key, _ in rows) == sorted(d.lags)
    for lag, key, _ in rows:
        assert evaluate_lag(lag, {"W": width, "s": params.shift, "q": q}) == d.lags[key], key
