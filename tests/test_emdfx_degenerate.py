"""Tests of emdfx.degenerate: the warnings for a result that looks degenerate."""

import numpy as np

import pipelines
from emdfx.degenerate import Degeneracy, reference_peak
from golden import ESTMDParams, PixelEMDParams

ESTMD, PIXEL = pipelines.ESTMD.name, pipelines.PIXEL_EMD.name


def _warn(pipeline, arrays, model="golden", params=None, lsb=None, chunks=2):
    params = params or (ESTMDParams() if pipeline == ESTMD else PixelEMDParams())
    d = Degeneracy(pipeline, model, params, lsb=lsb)
    name = "output" if pipeline == ESTMD else "d"
    for part in np.array_split(arrays, chunks):
        d.add({name: part})
    return d.warnings()


def test_a_good_result_gives_no_warning():
    out = np.zeros((6, 20, 30))
    out[:, 10, 15] = 1e-14          # a real 30 fps response in the middle of every frame
    assert _warn(ESTMD, out) == []


def test_no_response():
    (w,) = _warn(ESTMD, np.zeros((6, 20, 30)))
    assert w == "WARNING: no frame has a response: output is 0 in all 6 frames"
    (w,) = _warn(PIXEL, np.zeros((6, 20, 30)))
    assert w.startswith("WARNING: no frame has a response: d is 0")


def test_numerical_noise_golden_and_fixed():
    ref = reference_peak(ESTMD, ESTMDParams())
    assert 1e-14 < ref < 1e-12          # the 30 fps synthetic target (docs/models.md: ~4e-14)
    out = np.zeros((4, 10, 10))
    out[:, 5, 5] = 1e-30
    (w,) = _warn(ESTMD, out)
    assert "output never rises above numerical noise: its maximum 1e-30" in w
    out[:, 5, 5] = 3e-16                 # 1 LSB of a 2^-52 format: noise for the integer model
    (w,) = _warn(ESTMD, out, model="fixed", lsb=2.0 ** -51)
    assert "never rises above numerical noise" in w and "1 LSB of its format" in w
    assert _warn(ESTMD, out * 100, model="fixed", lsb=2.0 ** -51) == []


def test_peak_on_the_border():
    out = np.zeros((10, 20, 30))
    out[:6, 0, 12] = 1.0               # 6 of 10 frames peak on the top row
    out[6:, 10, 12] = 1.0
    (w,) = _warn(PIXEL, out)
    assert w.startswith("WARNING: the d peak sits on the frame border") and "in 6 of 10 responding frames" in w
    out[5, 0, 12] = 0.0
    out[5, 10, 12] = 1.0               # 5 of 10: not most
    assert _warn(PIXEL, out) == []


def test_few_frames_respond():
    out = np.zeros((10, 20, 30))
    out[:2, 10, 12] = 0.5
    (w,) = _warn(PIXEL, out)
    assert w.startswith("WARNING: only 2 of 10 frames respond (d > 0); the streaming thresholds are absolute")
    assert "--set tl=0.0125 --set th=0.0625" in w
    out[:3, 10, 12] = 0.5
    assert _warn(PIXEL, out) == []     # 3 of 10 is not few
    est = np.zeros((10, 20, 30))
    est[:1, 10, 12] = 1e-14
    assert _warn(ESTMD, est) == ["WARNING: only 1 of 10 frames respond (output > 0)"]
