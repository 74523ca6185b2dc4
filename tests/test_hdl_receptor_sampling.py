# amaranth: UnusedElaboratable=no
"""hdl.receptor_sampling: k x k block sums of a framed pixel stream, partial blocks dropped."""

import random

import numpy as np
import pytest
from amaranth.sim import Simulator

import golden
from fixedpoint import ESTMDConfig, estmd
from emdfx_base.errors import ParameterError
from hdl.receptor_sampling import ReceptorSampling
from hdl.retina_blur import RetinaBlur
from testvectors.stimuli import small_target

from .hdl_pipeline_harness import run_pipeline


def block_sums(frame, k):
    """docs/integer-model.md receptor_sampling, written with numpy."""
    h, w = frame.shape[0] // k, frame.shape[1] // k
    return frame[:h * k, :w * k].astype(np.int64).reshape(h, k, w, k).sum(axis=(1, 3))


def stream(dut, frames, seed, p_stall=0.3, p_gap=0.3):
    """Send the frames in raster order with sof/eol; collect (r, r_sof, r_eol) on en & valid_out."""
    rng = random.Random(seed)
    T, H, W = frames.shape
    pixels = [(int(frames[t, y, x]), int(y == 0 and x == 0), int(x == W - 1))
              for t in range(T) for y in range(H) for x in range(W)]
    got = []

    async def testbench(ctx):
        i = 0
        for _ in range(len(pixels) * 4 + 50):
            en = rng.random() >= p_stall
            feed = i < len(pixels) and rng.random() >= p_gap
            if en and ctx.get(dut.valid_out):
                got.append((ctx.get(dut.r), ctx.get(dut.r_sof), ctx.get(dut.r_eol)))
            ctx.set(dut.en, en)
            ctx.set(dut.valid, feed)
            p, sof, eol = pixels[i] if feed else (rng.randrange(256), rng.randrange(2), rng.randrange(2))
            ctx.set(dut.p, p)
            ctx.set(dut.sof, sof)
            ctx.set(dut.eol, eol)
            if en and feed:
                i += 1
            await ctx.tick()
        assert i == len(pixels)

    sim = Simulator(dut)
    sim.add_clock(1e-8)
    sim.add_testbench(testbench)
    sim.run()
    return got


@pytest.mark.parametrize("k, H, W", [(1, 3, 5), (2, 7, 9), (3, 7, 11), (4, 8, 8)])
def test_block_sums_of_several_frames(k, H, W):
    c = ESTMDConfig(golden.ESTMDParams(subsample=k))
    rng = np.random.default_rng(k)
    frames = rng.integers(0, 256, size=(3, H, W), dtype=np.uint8)
    frames[1] = 255  # the largest block sum
    dut = ReceptorSampling(c, W)
    got = stream(dut, frames, seed=k)
    h, w = H // k, W // k
    want = []
    for t in range(frames.shape[0]):
        R = block_sums(frames[t], k)
        want += [(int(R[y, x]), int(y == 0 and x == 0), int(x == w - 1)) for y in range(h) for x in range(w)]
    assert got == want
    assert max(r for r, _, _ in got) == 255 * k * k < 1 << dut.receptor_bits


def test_feeds_the_retina_blur_like_the_integer_model():
    # receptor sampling, then the 3x3 blur of the receptor frame: the integer model's retina words
    c = ESTMDConfig(golden.ESTMDParams(subsample=2))
    frames = small_target(T=2, H=14, W=18, seed=10).frames
    res = estmd(frames, c)
    got = stream(ReceptorSampling(c, frames.shape[2]), frames, seed=11)
    T, h, w = res.retina.shape
    R = np.array([r for r, _, _ in got], dtype=np.int64).reshape(T, h, w)
    pad = np.pad(R, ((0, 0), (1, 1), (1, 1)))
    windows = [{"window": pad[t, y:y + 3, x:x + 3].tolist()} for t in range(T) for y in range(h) for x in range(w)]
    out, _ = run_pipeline(RetinaBlur(c), windows, ["i"], seed=12)
    assert [o["i"] for o in out] == res.retina.ravel().tolist()


def test_sizes_and_refusal():
    c = ESTMDConfig(golden.ESTMDParams(subsample=4))
    dut = ReceptorSampling(c, 30)
    assert (dut.blocks, dut.receptor_bits, dut.line_memory_bits) == (7, 12, 84)
    with pytest.raises(ParameterError, match="narrower"):
        ReceptorSampling(c, 3)
