"""Tests of benchmarks/bench_fmax.py: its table of runs and its exit status, with fake results.

No synthesis or place and route runs here: ``synthesize`` is replaced by a function that
returns a result of the real shape with a chosen Fmax, and the real ``fpga.synth.verdict``
judges it.
"""

import importlib.util
import os

import pytest

import pipelines
from fpga.synth import DEVICES

_PATH = os.path.join(os.path.dirname(__file__), os.pardir, "benchmarks", "bench_fmax.py")


def _bench():
    spec = importlib.util.spec_from_file_location("bench_fmax", _PATH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _fake(fmax_by_design, lut4=1000, calls=None):
    """A ``synthesize`` stand-in: the given Fmax per design, ``lut4`` LUT4, at most capacity otherwise."""
    def synthesize(design, config, width, height, device, *, pnr, freq, workdir, seed, router):
        if calls is not None:
            calls.append((design, device, f"{width}x{height}", freq, seed, router))
        dev = DEVICES[device]
        return {"fmax_mhz": fmax_by_design.get(design), "freq_mhz": float(freq), "lut4": lut4, "carry": 10,
                "ff": 100, "dsp": 1, "bram": 1, "multiplier_mode": "dsp", "external_stores": False,
                "critical_path": "a -> b", "synth_seconds": 1.0, "pnr_seconds": 2.0,
                "capacity": {"lut4": dev.luts, "ff": dev.ffs, "dsp": dev.dsps, "bram": dev.brams}}
    return synthesize


def test_runs_cover_every_design_at_both_sizes_on_ecp5():
    bench = _bench()
    runs = {(design, size) for design, _, size in bench.RUNS}
    for design in (pipelines.PIXEL_EMD.name, pipelines.ESTMD.name, pipelines.PIXEL_EMD_AND_ESTMD.name):
        assert {(design, "16x12"), (design, "480x270")} <= runs
    assert all(device.startswith("ecp5-") and device in DEVICES for _, device, _ in bench.RUNS)
    # the combined design and the 480x270 ESTMD do not fit the 25k's 28 MULT18X18D: the 85k
    assert (pipelines.PIXEL_EMD_AND_ESTMD.name, "ecp5-85k", "480x270") in bench.RUNS
    assert (pipelines.ESTMD.name, "ecp5-85k", "480x270") in bench.RUNS


def test_exit_status_is_zero_at_the_target_and_one_below(monkeypatch, capsys):
    bench = _bench()
    at = {name: 150.0 for name in pipelines.DESIGN_NAMES}
    monkeypatch.setattr(bench, "synthesize", _fake(at))
    assert bench.main([]) == 0
    assert "below the" not in capsys.readouterr().out

    below = dict(at, **{pipelines.PIXEL_EMD_AND_ESTMD.name: 149.99})
    monkeypatch.setattr(bench, "synthesize", _fake(below))
    assert bench.main([]) == 1
    out = capsys.readouterr().out
    assert f"below the 150 MHz target or over the device: {pipelines.PIXEL_EMD_AND_ESTMD.name} 16x12, " \
           f"{pipelines.PIXEL_EMD_AND_ESTMD.name} 480x270" in out


@pytest.mark.parametrize("design", [pipelines.ESTMD.name, pipelines.PIXEL_EMD_AND_ESTMD.name])
def test_one_slow_run_of_a_design_fails_the_selection(monkeypatch, capsys, design):
    bench = _bench()
    monkeypatch.setattr(bench, "synthesize", _fake({design: 120.0}))
    assert bench.main(["--only", design, "--sizes", "480x270"]) == 1
    out = capsys.readouterr().out
    assert "Fmax  120.00 MHz (target >= 150, seed 1)" in out
    assert out.rstrip().endswith(f"below the 150 MHz target or over the device: {design} 480x270")


def test_an_unreported_fmax_or_a_design_over_the_device_fails(monkeypatch, capsys):
    bench = _bench()
    monkeypatch.setattr(bench, "synthesize", _fake({}))        # nextpnr reported no Fmax
    assert bench.main(["--only", pipelines.ESTMD.name, "--sizes", "16x12"]) == 1
    assert "Fmax not reported" in capsys.readouterr().out
    fast = {pipelines.ESTMD.name: 200.0}
    monkeypatch.setattr(bench, "synthesize", _fake(fast, lut4=DEVICES["ecp5-25k"].luts + 1))
    assert bench.main(["--only", pipelines.ESTMD.name, "--sizes", "16x12"]) == 1


def test_target_seed_and_router_reach_synthesize(monkeypatch, capsys):
    bench = _bench()
    calls = []
    monkeypatch.setattr(bench, "synthesize", _fake({pipelines.ESTMD.name: 130.0}, calls=calls))
    argv = ["--only", pipelines.ESTMD.name, "--target", "125", "--seed", "3", "--router", "router2"]
    assert bench.main(argv) == 0
    assert calls == [(pipelines.ESTMD.name, "ecp5-25k", "16x12", 125.0, 3, "router2"),
                     (pipelines.ESTMD.name, "ecp5-85k", "480x270", 125.0, 3, "router2")]
    capsys.readouterr()
