"""The study pictures: files written, the named parts there, the chosen point where it belongs."""

import math

import numpy as np
import pytest

from emdfx_base.errors import ParameterError
from studies import plots

PNG = b"\x89PNG\r\n\x1a\n"


def _row(i, stage, mode, bits, **metrics):
    return {"index": i, "label": f"{stage}.frac_bits={bits}" if mode == "frac_bits" else f"shift {bits:+d}",
            "pipeline": "estmd", "stage": stage, "mode": mode, "bits": bits, "error": "", **metrics}


ROWS = [
    _row(0, "lmc", "frac_bits", 4, sqnr_db_output=2.0, region_sqnr_db_output=2.5, hit_rate=0.5, peak_agreement=0.4,
         hit_rate_golden=0.9),
    _row(1, "lmc", "frac_bits", 8, sqnr_db_output=26.0, region_sqnr_db_output=27.0, hit_rate=0.9,
         peak_agreement=0.95, hit_rate_golden=0.9),
    _row(2, "*", "shift", -4, sqnr_db_output=50.0, region_sqnr_db_output=51.0, hit_rate=0.9, peak_agreement=1.0,
         hit_rate_golden=0.9),
    _row(3, "*", "shift", 0, sqnr_db_output=math.inf, region_sqnr_db_output=math.inf, hit_rate=0.9,
         peak_agreement=1.0, hit_rate_golden=0.9),
    {"index": 4, "label": "refused", "pipeline": "estmd", "stage": "lmc", "mode": "frac_bits", "bits": 99,
     "error": "too wide"},
]


def _legend(ax):
    leg = ax.get_legend()
    return [t.get_text() for t in leg.get_texts()] if leg is not None else []


def test_accuracy_figure_has_a_column_per_stage(tmp_path):
    path = tmp_path / "accuracy.png"
    fig = plots.accuracy_figure(ROWS, path)
    assert path.read_bytes()[:8] == PNG
    axes = fig.axes
    assert len(axes) == 4                                   # 2 rows x 2 groups (the refused row is left out)
    top = [a for a in axes if a.get_ylabel() == "SQNR (dB)"]
    bottom = [a for a in axes if a.get_ylabel() == "fraction of frames"]
    assert len(top) == len(bottom) == 2
    assert [a.get_xlabel() for a in top] == ["lmc frac_bits", "all stages, frac_bits shift"]
    for ax in top:
        assert _legend(ax) == ["output, all samples", "output, response region"]
    for ax in bottom:
        assert _legend(ax) == ["hit rate (target track)", "peak = golden peak", "golden hit rate 0.90"]
        assert ax.get_ylim() == pytest.approx((-0.03, 1.05))
    # The hit-rate line of the lmc column goes through the rows' values, at their bits.
    line = bottom[0].get_lines()[0]
    assert line.get_xdata().tolist() == [4.0, 8.0] and line.get_ydata().tolist() == [0.5, 0.9]
    # The exact SQNR (+inf) is drawn at the top as a triangle, above every finite value.
    tri = [ln for ln in top[1].get_lines() if ln.get_marker() == "^"]
    assert tri and tri[0].get_ydata()[0] > 51.0
    assert "exact" in fig._suptitle.get_text()


def test_accuracy_figure_needs_rows():
    with pytest.raises(ParameterError, match="no valid rows"):
        plots.accuracy_figure(ROWS[4:])


def test_pareto_figure_marks_the_chosen_point(tmp_path):
    points = [("a", 10, 0.2), ("b", 20, 0.9), ("c", 30, 0.8), ("d", 40, 1.0), ("e", None, 1.0), ("f", 5, math.nan)]
    path = tmp_path / "p.png"
    fig, info = plots.pareto_figure(points, "memory (bits)", "hit rate", path, chosen=1,
                                    requirement=(0.85, "required: hit rate >= 0.85"))
    assert path.read_bytes()[:8] == PNG
    assert info["front"] == ["a", "b", "d"]
    assert info["chosen"] == (20.0, 0.9) and info["chosen_label"] == "b"
    ax = fig.axes[0]
    assert ax.get_xlabel() == "memory (bits)" and ax.get_ylabel() == "hit rate"
    assert _legend(ax) == ["configurations", "Pareto front", "required: hit rate >= 0.85", "chosen: b"]
    stars = [ln for ln in ax.get_lines() if ln.get_marker() == plots.CHOSEN_MARKER]
    assert len(stars) == 1
    assert (stars[0].get_xdata()[0], stars[0].get_ydata()[0]) == (20.0, 0.9)
    texts = [t.get_text() for t in ax.texts]
    assert "chosen: b\n(20, 0.9)" in texts
    # The dashed requirement line sits at the required accuracy.
    req = [ln for ln in ax.get_lines() if ln.get_linestyle() == "--"]
    assert req and np.allclose(req[0].get_ydata(), 0.85)


def test_pareto_figure_without_choice_and_with_exact_points():
    fig, info = plots.pareto_figure([("x", 1, 10.0), ("y", 2, math.inf)], "cost", "SQNR (dB)")
    assert info["front"] == ["x", "y"] and info["chosen"] is None
    ax = fig.axes[0]
    assert "exact drawn at top" in ax.get_ylabel()
    assert not [ln for ln in ax.get_lines() if ln.get_marker() == plots.CHOSEN_MARKER]


def test_pareto_front_hand_computed():
    cost = [1, 2, 2, 3, 4, None, 5]
    value = [10.0, 5.0, 12.0, 12.0, math.inf, 99.0, math.nan]
    assert plots.pareto_front(cost, value) == [0, 2, 4]


def test_metric_figure(tmp_path):
    fig = plots.metric_figure(ROWS, "peak_agreement", ["peak_agreement"], "peak agreement", tmp_path / "m.png")
    ax = fig.axes[0]
    assert ax.get_ylabel() == "peak agreement"
    assert sorted(_legend(ax)) == ["peak_agreement (all stages, frac_bits shift)", "peak_agreement (lmc frac_bits)"]
