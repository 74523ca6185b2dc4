"""Tests of emdfx demo's step runner: progress lines while a step is silent, step headers, files."""

import csv
import io
import threading

import numpy as np

from emdfx.commands import demo


class _Stream(io.StringIO):
    """A non-terminal stream that signals when a heartbeat line has been written to it."""

    def __init__(self):
        super().__init__()
        self.heartbeat = threading.Event()

    def write(self, text):
        if "still working" in text:
            self.heartbeat.set()
        return super().write(text)

    def isatty(self):
        return False


def test_silent_step_gets_heartbeat_lines(tmp_path):
    stream = _Stream()
    ctx = demo.Context(root=str(tmp_path), progress=demo.Progress(stream, interval=0.05))

    def silent(ctx):
        # Finishes only once the heartbeat has spoken (no wall-clock assertion; a hang would fail).
        assert stream.heartbeat.wait(60), "no heartbeat while the step was silent"
        return ["silent step done"]

    def talking(ctx):
        ctx.say("sub-step one")
        (tmp_path / "talking").mkdir()
        return ["talked"], ["detail line"]

    steps = [demo.Step("silent", "a step that prints nothing", silent),
             demo.Step("talking", "a step that says what it does", talking)]
    lines, detail = demo.run_steps(steps, ctx)
    printed = stream.getvalue().splitlines()
    assert printed[0] == "[1/2] a step that prints nothing"
    assert printed[1].startswith("    ... still working (") and printed[1].endswith(" s into this step)")
    assert "[2/2] a step that says what it does" in printed
    assert "    sub-step one" in printed
    assert all(line == line.strip("\r") for line in printed)  # whole lines, no carriage returns
    # The summary names a step's folder only when the step wrote one.
    assert lines[0].startswith("[1] a step that prints nothing  (") and "silent/" not in lines[0]
    assert lines[3].startswith("[2] a step that says what it does  (talking/, ")
    assert lines[1] == "    silent step done" and "    detail line" in detail and "    detail line" not in lines
    # The heartbeat thread is gone once the steps are done.
    assert not any(t.name == "emdfx-demo-heartbeat" for t in threading.enumerate())


def test_heartbeat_stays_quiet_while_a_step_talks(tmp_path):
    stream = _Stream()
    progress = demo.Progress(stream, interval=3600.0)
    ctx = demo.Context(root=str(tmp_path), progress=progress)
    lines, _ = demo.run_steps([demo.Step("quick", "quick", lambda ctx: ["ok"])], ctx)
    assert stream.getvalue() == "[1/1] quick\n" and lines[1] == "    ok"


def test_vectors_step_reports_the_verilator_build(tmp_path, monkeypatch):
    # The demo hands run_verilator a progress callback that prints through ctx.say.
    import testvectors.vectors
    import testvectors.verilator

    seen = {}

    def fake_run_verilator(folder, **kwargs):
        kwargs["progress"]("3 s: Verilator build, verilating")
        seen["interval"] = kwargs["interval"]
        return testvectors.verilator.CosimRun(True, 0, 0, "PASS", 1.0, 0.1, [])

    monkeypatch.setattr(testvectors.verilator, "run_verilator", fake_run_verilator)
    monkeypatch.setattr(testvectors.vectors, "write_vectors", lambda folder, *a, **k: None)
    monkeypatch.setattr(testvectors.vectors, "verify", lambda folder: [])
    monkeypatch.setattr(demo, "_crop", lambda ctx, name: None)
    monkeypatch.setattr(demo, "_estmd_crop", lambda ctx: None)
    stream = _Stream()
    ctx = demo.Context(root=str(tmp_path), progress=demo.Progress(stream, interval=3600.0))
    lines = demo.step_vectors(ctx)
    printed = stream.getvalue()
    assert "    pixel-emd: 3 s: Verilator build, verilating\n" in printed
    assert "    estmd: 3 s: Verilator build, verilating\n" in printed
    assert 0 < seen["interval"] < demo.HEARTBEAT  # build lines come before the heartbeat would
    assert all("PASS" in line for line in lines)


def test_estmd_step_writes_the_per_frame_positions(tmp_path):
    ctx = demo.Context(root=str(tmp_path), progress=demo.Progress(_Stream(), interval=3600.0))
    lines, detail = demo.step_estmd_target(ctx)
    assert any("estmd-target/peaks.csv" in line for line in lines)
    with open(tmp_path / "estmd-target" / "peaks.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    data = np.load(tmp_path / "estmd-target" / "result.npz")
    track, peak = data["track"], data["peak"]
    assert len(rows) == len(track) == len(detail) - 1
    for t, row in enumerate(rows):
        assert int(row["frame"]) == t
        np.testing.assert_allclose([float(row["target_y"]), float(row["target_x"])], track[t], atol=5e-4)
        dist = float(np.hypot(*(peak[t] - track[t])))
        if np.isnan(peak[t, 0]):  # no response in this frame (the first: the FDSR starts at 0)
            assert row["peak_y"] == row["peak_x"] == row["distance"] == ""
        else:
            np.testing.assert_allclose([float(row["peak_y"]), float(row["peak_x"])], peak[t], atol=5e-4)
            assert abs(float(row["distance"]) - dist) <= 5e-4
        want = "warm-up" if t < demo.WARM_UP else ("hit" if dist <= demo.HIT_RADIUS else "miss")
        assert row["counted"] == want
    hits = sum(row["counted"] == "hit" for row in rows)
    assert f"hit rate: {hits / (len(rows) - demo.WARM_UP) * 100:.0f}%" in lines[1]
