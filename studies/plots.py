"""Pictures of the bit-width studies, made to be read at a glance.

- :func:`accuracy_figure`: accuracy against bits, one column per varied stage (or per group of
  configurations): SQNR of the main output in dB on top (all samples, and for the ESTMD the
  response region), the detection figures below (ESTMD: hit rate with the golden model's hit rate
  as a dashed line, and the peak agreement with the golden model; pixelEMD: mask agreement).
- :func:`pareto_figure`: a cost (memory bits per pixel, sum of word widths, LUT4, DSP) against an
  accuracy, every configuration grey, the Pareto front red, the chosen configuration (the
  optimiser's result, or the sweep's cheapest meeting the requirement) a large star with its label
  and coordinates, the requirement a dashed line.
- :func:`metric_figure`: one metric family (every ``sqnr_db_*`` column, say) against bits.

Each returns the matplotlib :class:`~matplotlib.figure.Figure` (and what it marked), and saves it
as PNG when given a path, so tests can look at the axes, labels, legends and marks.
Exact results (an SQNR of ``+inf``) are drawn at the top of the axis as triangles.
"""

import math

import numpy as np

from emdfx_base.errors import ParameterError

__all__ = ["accuracy_figure", "pareto_figure", "metric_figure", "pareto_front", "group_rows", "group_name",
           "new_figure", "CHOSEN_MARKER"]

#: Marker of the chosen configuration on a Pareto plot.
CHOSEN_MARKER = "*"


def _num(v):
    if v is None or isinstance(v, str):
        return math.nan
    return float(v)


def new_figure(size=(6.4, 4.2), nrows=1, ncols=1):
    """A constrained-layout Agg figure and its axes (a 2-D array when ``nrows * ncols > 1``)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    fig = Figure(figsize=size, dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    if nrows == ncols == 1:
        return fig, fig.add_subplot(1, 1, 1)
    return fig, fig.subplots(nrows, ncols, squeeze=False)


def pareto_front(cost, value):
    """Indices of the Pareto-optimal points: no other point is as cheap and more accurate.

    Minimises ``cost``, maximises ``value`` (``+inf`` counts as best); points with a NaN or None
    are ignored. Returned in increasing cost.
    """
    pts = []
    for i, (c, v) in enumerate(zip(cost, value)):
        if c is None or v is None:
            continue
        c, v = float(c), float(v)
        if math.isnan(c) or math.isnan(v):
            continue
        pts.append((c, -v, i))
    pts.sort()
    front, best = [], -math.inf
    for c, negv, i in pts:
        if -negv > best:
            front.append(i)
            best = -negv
    return front


def group_rows(rows):
    """Valid sweep rows grouped by ``(stage, mode)``, in first-appearance order."""
    groups = {}
    for r in rows:
        if r.get("error"):
            continue
        groups.setdefault((r["stage"], r["mode"]), []).append(r)
    return groups


def group_name(key):
    """What a group varied, e.g. ``"lmc frac_bits"``, ``"all stages, frac_bits shift"``."""
    stage, mode = key
    return {"frac_bits": f"{stage} frac_bits", "shift": "all stages, frac_bits shift",
            "absolute": "all stages, frac_bits", "given": "given configs"}[mode]


def _x(grp):
    return np.array([_num(r["bits"]) if r["bits"] is not None else float(r["index"]) for r in grp])


def _capped(y, cap):
    """``y`` with +inf drawn at ``cap`` and -inf left out; and where the +inf were."""
    inf = np.isposinf(y)
    return np.where(inf, cap, np.where(np.isneginf(y), np.nan, y)), inf


def _cap(values):
    finite = [v for v in values if math.isfinite(v)]
    return (max(finite) + 6.0) if finite else 1.0


def _line(ax, x, y, cap, label, **style):
    shown, inf = _capped(y, cap)
    style = {"marker": "o", **style}
    line, = ax.plot(x, shown, label=label, **style)
    if inf.any():
        ax.plot(x[inf], shown[inf], linestyle="none", marker="^", markersize=10, color=line.get_color())
    return bool(inf.any())


def accuracy_figure(rows, path=None, *, main="output"):
    """Accuracy against bits, one column per varied stage.

    Parameters
    ----------
    rows : list of dict
        Sweep rows (:func:`studies.sweep.run_sweep`).
    path : str or os.PathLike, optional
        Where to save the PNG.
    main : str
        The output whose SQNR is drawn (``sqnr_db_<main>``, and ``region_sqnr_db_<main>`` when
        the rows have it).

    Returns
    -------
    Figure
        ``2 x groups`` axes: row 0 SQNR (dB), row 1 the detection figures (fractions, 0 to 1).
    """
    groups = group_rows(rows)
    if not groups:
        raise ParameterError("accuracy_figure: no valid rows")
    n = len(groups)
    fig, axes = new_figure((max(4.2 * n, 6.4), 6.4), 2, n)
    sq_cols = [c for c in (f"sqnr_db_{main}", f"region_sqnr_db_{main}") if any(c in r for r in rows)]
    sq_label = {f"sqnr_db_{main}": f"{main}, all samples", f"region_sqnr_db_{main}": f"{main}, response region"}
    cap = _cap([_num(r.get(c)) for g in groups.values() for r in g for c in sq_cols])
    frac_cols = [(c, lab, st) for c, lab, st in (
        ("hit_rate", "hit rate (target track)", {"linewidth": 2.5}),
        ("peak_agreement", "peak = golden peak", {"linestyle": "--", "marker": "s", "markersize": 4}),
        ("mask_agreement", "mask agreement", {})) if any(c in r for r in rows)]
    golden = next((r["hit_rate_golden"] for r in rows if r.get("hit_rate_golden") is not None), None)
    drew_inf = False
    for j, (key, grp) in enumerate(groups.items()):
        x = _x(grp)
        top, bottom = axes[0, j], axes[1, j]
        for c in sq_cols:
            drew_inf |= _line(top, x, np.array([_num(r.get(c)) for r in grp]), cap, sq_label[c])
        top.set_title(group_name(key), fontsize=10)
        top.set_ylabel("SQNR (dB)")
        top.set_xlabel(group_name(key))
        for c, lab, style in frac_cols:
            _line(bottom, x, np.array([_num(r.get(c)) for r in grp]), 1.0, lab, **style)
        if golden is not None and math.isfinite(_num(golden)):
            bottom.axhline(golden, color="k", linestyle="--", linewidth=1, label=f"golden hit rate {golden:.2f}")
        bottom.set_ylim(-0.03, 1.05)
        bottom.set_ylabel("fraction of frames")
        bottom.set_xlabel(group_name(key))
        for ax in (top, bottom):
            ax.grid(True, alpha=0.3)
            if ax.get_legend_handles_labels()[0]:
                ax.legend(fontsize=7)
    fig.suptitle("accuracy against bit width" + ("  (triangles: exact, SQNR +inf)" if drew_inf else ""),
                 fontsize=11)
    if path is not None:
        fig.savefig(path)
    return fig


def pareto_figure(points, cost_label, acc_label, path=None, *, chosen=None, requirement=None, title=None,
                  feasible=None):
    """One cost against one accuracy, the Pareto front and the chosen configuration.

    Parameters
    ----------
    points : sequence of (str, float, float)
        ``(label, cost, accuracy)`` per configuration (None or NaN: left out).
    cost_label, acc_label : str
        Axis labels.
    path : str or os.PathLike, optional
    chosen : int, optional
        Index into ``points`` of the chosen configuration: drawn as a large star, labelled
        ``chosen: LABEL`` with its coordinates.
    requirement : (float, str), optional
        ``(accuracy, text)``: a dashed horizontal line at the required accuracy.
    title : str, optional
    feasible : sequence of bool, optional
        Per point: it meets every bound of the choice (some bounds, an SQNR say, may not be on
        this axis). The others are drawn as light crosses, "misses the requirement", and the
        front is drawn through the feasible points only. Default: all feasible.

    Returns
    -------
    (Figure, dict)
        ``{"front": [labels on the front, cheapest first], "chosen": (cost, accuracy as drawn) or
        None, "chosen_label": str or None}``.
    """
    fig, ax = new_figure()
    ok = [(i, p) for i, p in enumerate(points)
          if math.isfinite(_num(p[1])) and not math.isnan(_num(p[2]))]
    cost = np.array([_num(p[1]) for _, p in ok])
    acc = np.array([_num(p[2]) for _, p in ok])
    feas = np.array([True if feasible is None else bool(feasible[i]) for i, _ in ok], dtype=bool)
    cap = _cap(acc.tolist())
    shown, inf = _capped(acc, cap)
    ax.scatter(cost[feas], shown[feas], color="0.45", zorder=2,
               label="configurations" if feasible is None else "meets the requirement")
    if not feas.all():
        ax.scatter(cost[~feas], shown[~feas], color="0.75", marker="x", label="misses the requirement", zorder=2)
    front = pareto_front(np.where(feas, cost, np.nan).tolist(), acc.tolist())
    if front:
        pos = np.array(front)
        ax.plot(cost[pos], shown[pos], color="tab:red", marker="o", drawstyle="steps-post", label="Pareto front",
                zorder=3)
        for i in pos:
            if ok[i][0] != chosen:   # the chosen point gets its own label
                ax.annotate(ok[i][1][0], (cost[i], shown[i]), textcoords="offset points", xytext=(4, -10),
                            fontsize=7, color="tab:red")
    if requirement is not None:
        ax.axhline(requirement[0], color="tab:blue", linestyle="--", linewidth=1, label=requirement[1], zorder=1)
    info = {"front": [ok[i][1][0] for i in front], "chosen": None, "chosen_label": None}
    if chosen is not None:
        where = [k for k, (i, _) in enumerate(ok) if i == chosen]
        if where:
            k = where[0]
            cx, cy = float(cost[k]), float(shown[k])
            label = points[chosen][0]
            ax.plot([cx], [cy], linestyle="none", marker=CHOSEN_MARKER, markersize=18, color="gold",
                    markeredgecolor="k", label=f"chosen: {label}", zorder=5)
            ytext = "exact" if inf[k] else f"{acc[k]:.3g}"
            # Text towards the middle of the axes, so that it stays inside them.
            x0, x1 = np.nanmin(cost), np.nanmax(cost)
            y0, y1 = np.nanmin(shown), np.nanmax(shown)
            right = x1 > x0 and (cx - x0) > 0.6 * (x1 - x0)
            high = y1 > y0 and (cy - y0) > 0.6 * (y1 - y0)
            ax.annotate(f"chosen: {label}\n({cx:g}, {ytext})", (cx, cy), textcoords="offset points",
                        xytext=(-14 if right else 14, -30 if high else 14), ha="right" if right else "left",
                        fontsize=8, fontweight="bold", arrowprops={"arrowstyle": "-", "color": "k"}, zorder=6,
                        bbox={"boxstyle": "round", "fc": "white", "ec": "0.6", "alpha": 0.9})
            info.update(chosen=(cx, cy), chosen_label=label)
    ax.set_xlabel(cost_label)
    ax.set_ylabel(acc_label + (" (exact drawn at top)" if inf.any() else ""))
    ax.set_title(title or f"cost against accuracy: {cost_label} vs {acc_label}", fontsize=10)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    if path is not None:
        fig.savefig(path)
    return fig, info


def metric_figure(rows, family, columns, ylabel, path=None, *, log=False):
    """One metric family (e.g. every ``sqnr_db_*`` column) against bits, one line per group and column."""
    fig, ax = new_figure()
    groups = group_rows(rows)
    cap = _cap([_num(r.get(c)) for g in groups.values() for r in g for c in columns])
    drew_inf = False
    finite = []
    for key, grp in groups.items():
        x = _x(grp)
        for col in columns:
            y = np.array([_num(r.get(col)) for r in grp])
            if np.all(np.isnan(y)):
                continue
            finite.extend(v for v in y if math.isfinite(v))
            name = col[len(family) + 1:] if col.startswith(family + "_") else col
            label = f"{name} ({group_name(key)})" if len(groups) > 1 else name
            drew_inf |= _line(ax, x, y, cap, label)
    if log and finite and min(finite) > 0:
        ax.set_yscale("log")
    xlabels = {group_name(k) for k in groups}
    ax.set_xlabel("fraction bits" + (f" ({', '.join(sorted(xlabels))})" if xlabels else ""))
    ax.set_ylabel(ylabel)
    ax.set_title(ylabel + " against bit width" + ("\n(triangles: exact, +inf)" if drew_inf else ""), fontsize=10)
    ax.grid(True, alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8)
    if path is not None:
        fig.savefig(path)
    return fig
