"""Tuning the ESTMD's parameters for the best hit rate on a clip with a truth track.

:func:`tune` searches the golden (or the integer) model's float parameters over :data:`SPACE`, a
table of parameter name -> candidate values, for the highest hit rate on the truth frames
(:func:`studies.score.score`); :func:`write_report` writes ``best.toml`` (a config ``emdfx run
estmd CLIP --config best.toml`` takes), ``trials.csv``, plots and ``report.md``. ``emdfx tune``
(:mod:`emdfx.commands.tune`) is the command-line front end.

The search, with a budget of ``trials`` evaluations:

1. ``default``: the base parameters (the defaults, or ``--config``, at the clip's frame rate).
2. ``random``: ``round(RANDOM_SHARE * trials)`` configurations drawn uniformly from the table
   (a seeded ``numpy.random.default_rng``).
3. ``coordinate``: from the best so far, one parameter at a time (in an order shuffled by the
   same generator, a new order each pass) every other candidate value is tried; the best one is
   kept when it beats the current configuration. It stops when the budget is spent or a whole
   pass improves nothing.

Each phase's configurations are decided before any of them is evaluated and the next step looks
only at the results, in trial order, so the search (and ``best.toml``) is the same for the same
seed whether the trials run in this process, in ``jobs`` processes or on a Dask cluster
(:func:`studies.scheduling.run_tasks`). A configuration is ranked by its hit rate on the search
frames, then by its lower median distance, then by its earlier trial; the ``holdout`` frames are
never looked at by the search, only scored and reported.

Speed: the golden model runs on the clip block-averaged once per ``subsample`` value and kept in
memory (in each worker), so a trial costs the model's stages after the receptor sampling only;
``golden.estmd`` on the averaged floats with ``subsample=1`` is bit-identical to it on the
frames with ``subsample=k`` (the averaging is the first thing it does), so the trial's score is
the one ``emdfx run`` then gets. The integer model (``model="fixed"``) runs on the frames.
"""

import csv
import dataclasses
import hashlib
import io
import math
import time

import numpy as np

import pipelines
from emdfx_base.atomic import atomic_dir
from emdfx_base.clip import check_clip, to_unit
from emdfx_base.errors import InputError, ParameterError
from emdfx_base.truth import peak_track
from golden.estmd import receptor_sampling

from . import score as scoring
from .scheduling import run_tasks

__all__ = ["SPACE", "RANDOM_SHARE", "MODELS", "search_space", "evaluate", "tune", "TuneResult", "write_report",
           "best_toml"]

#: The search space: parameter -> candidate values, in order (numbers ascending). A name that is
#: not a field of the parameter class (``li_scale`` before the inhibition kernel scale exists) is
#: left out by :func:`search_space`, so adding a parameter is one line here.
SPACE = {
    "subsample": (1, 2, 3, 4, 6),
    "blur_size": (1, 3, 5),
    "blur_sigma": (0.5, 1.0, 2.0),
    "tau_adapt": (50.0, 100.0, 200.0, 400.0, 750.0, 1500.0),
    "u": (0.5, 0.7, 1.0),
    "tau_delay": (1.0, 3.0, 10.0, 25.0),
    "tau_lmc": (20.0, 40.0, 80.0, 160.0),
    "tau_fast": (1.0, 3.0, 10.0),
    "tau_slow": (35.0, 70.0, 140.0, 280.0),
    "tau_lobula": (10.0, 25.0, 50.0, 100.0, 200.0, 400.0),
    "polarity": ("dark", "light", "both"),
    "li_scale": (1, 2, 3),
}
#: Share of the budget drawn at random before the coordinate search.
RANDOM_SHARE = 0.4
MODELS = ("golden", "fixed")
#: Bytes of block-averaged clips kept per process (the oldest subsample is dropped beyond).
CACHE_BYTES = 2 * 2 ** 30


def search_space(params_class=None, space=None):
    """:data:`SPACE` (or ``space``) restricted to the fields of ``params_class`` (ESTMDParams)."""
    cls = params_class or pipelines.ESTMD.params_class
    fields = {f.name for f in dataclasses.fields(cls)}
    table = SPACE if space is None else space
    out = {}
    for name, values in table.items():
        values = tuple(values)
        if not values:
            raise ParameterError(f"search space: {name} has no candidate values")
        if name in fields:
            out[name] = values
    return out


def _canonical(values, base):
    """Parameters that do not change the model are set to the base value (``blur_sigma`` without a
    blur), so equivalent configurations are one trial."""
    values = dict(values)
    if values.get("blur_size") == 1 and "blur_sigma" in values:
        values["blur_sigma"] = getattr(base, "blur_sigma")
    return values


def _key(values):
    return tuple(sorted((k, repr(v)) for k, v in values.items()))


# --------------------------------------------------------------------------------------------
# One trial (module level: workers import it)

_SAMPLED = {}   # (clip key, subsample) -> block-averaged clip, per process


def _sampled(payload, k):
    key = (payload["clip_key"], k)
    if key not in _SAMPLED:
        x = receptor_sampling(to_unit(payload["frames"]), k)
        while _SAMPLED and sum(a.nbytes for a in _SAMPLED.values()) + x.nbytes > CACHE_BYTES:
            _SAMPLED.pop(next(iter(_SAMPLED)))
        _SAMPLED[key] = x
    return _SAMPLED[key]


def _output(payload, params):
    p = pipelines.ESTMD
    if payload["model"] == "fixed":
        return p.int_model(payload["frames"], p.config_class.default(params)).to_float().output
    x = _sampled(payload, params.subsample)
    return p.golden_model(x, dataclasses.replace(params, subsample=1)).output


def evaluate(payload, values):
    """Score one configuration: ``values`` (a dict of parameters) replace those of ``payload["base"]``.

    ``payload`` holds ``frames`` (uint8 ``(T, H, W)``), ``clip_key``, ``truth`` ``(T, 2)``,
    ``search`` and ``holdout`` (boolean ``(T,)``), ``base`` (parameters), ``model``, ``radius``,
    ``norm``, ``warmup``. Returns a dict: ``hit_rate``, ``median_distance``, ``mean_distance``,
    ``scored`` (search frames), ``holdout_hit_rate``, ``holdout_scored``, ``peaks`` ``(T, 2)``,
    ``seconds``, ``error`` (empty, or why the model refused the configuration).
    """
    start = time.perf_counter()
    try:
        params = dataclasses.replace(payload["base"], **values)
        output = _output(payload, params)
    except (ParameterError, InputError) as exc:
        return {"error": str(exc), "seconds": time.perf_counter() - start}
    peaks = peak_track(output, params.subsample)
    opts = {"radius": payload["radius"], "norm": payload["norm"], "warmup": payload["warmup"]}
    s = scoring.score(peaks, payload["truth"], select=payload["search"], **opts)
    row = {"hit_rate": s["hit_rate"], "median_distance": s["median_distance"], "mean_distance": s["mean_distance"],
           "scored": s["scored"], "error": "", "peaks": peaks}
    if payload["holdout"] is not None:
        h = scoring.score(peaks, payload["truth"], select=payload["holdout"], **opts)
        row["holdout_hit_rate"], row["holdout_scored"] = h["hit_rate"], h["scored"]
    else:
        row["holdout_hit_rate"], row["holdout_scored"] = math.nan, 0
    row["seconds"] = time.perf_counter() - start
    return row


# --------------------------------------------------------------------------------------------
# The search


@dataclasses.dataclass
class TuneResult:
    """What :func:`tune` found.

    Attributes
    ----------
    rows : list of dict
        One per trial, in trial order: ``index, phase, values`` (every searched parameter's value)
        and the fields of :func:`evaluate` (``peaks`` included).
    best : int
        Index of the best trial.
    params : golden parameter object
        The best trial's full parameters.
    base : golden parameter object
    space : dict
        The searched table (:func:`search_space`).
    converged : bool
        The coordinate search stopped because a whole pass improved nothing (not the budget).
    seconds : float
        Wall time of the search.
    settings : dict
        ``trials, seed, model, radius, norm, warmup, jobs``.
    """

    rows: list
    best: int
    params: object
    base: object
    space: dict
    converged: bool
    seconds: float
    settings: dict

    @property
    def default(self):
        """The base configuration's row (trial 0)."""
        return self.rows[0]


def _rank(row):
    """Sort key, larger is better: hit rate, then lower median distance, then earlier trial."""
    if row.get("error"):
        return (-1.0, -math.inf, -row["index"])
    hr = row["hit_rate"]
    md = row["median_distance"]
    return (-1.0 if math.isnan(hr) else hr, -math.inf if math.isnan(md) else -md, -row["index"])


def _check_int(name, v, lo):
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
        raise ParameterError(f"{name} must be an integer >= {lo}, got {v!r}")
    return int(v)


def _valid(base, values, model, shape):
    """None if ``values`` make a configuration the model can run on frames of ``shape``, else why not."""
    try:
        params = dataclasses.replace(base, **values)
        H, W = shape
        if H < params.subsample or W < 2 * params.subsample:
            return f"subsample={params.subsample} leaves fewer than 2 receptors per row"
        # Every candidate must also make an integer-model config: best.toml then serves both models.
        pipelines.ESTMD.config_class.default(params)
    except (ParameterError, InputError, TypeError) as exc:
        return str(exc)
    return None


def tune(frames, truth, *, base=None, holdout=None, space=None, trials=40, seed=0, jobs=1, scheduler=None,
         model="golden", radius=scoring.DEFAULT_RADIUS, norm=scoring.DEFAULT_NORM, warmup=scoring.DEFAULT_WARMUP,
         progress=None):
    """Search the ESTMD's parameters for the best hit rate on a clip with a truth track.

    Parameters
    ----------
    frames : ndarray of uint8, shape (T, H, W)
    truth : array_like, shape (T, 2)
        Target centre ``(row, col)`` in input pixels per frame, NaN where unknown.
    base : ESTMDParams, optional
        Where the search starts (trial 0) and the parameters it does not search (``fps``!).
    holdout : array_like of bool (T,), optional
        Frames kept out of the search, scored and reported on their own.
    space : dict, optional
        Parameter -> candidate values (default :data:`SPACE`), see :func:`search_space`.
    trials : int
        Evaluation budget, the base configuration included (>= 1).
    seed : int
        Seed of the random phase and of the coordinate order.
    jobs, scheduler
        Worker processes, or a Dask scheduler address / client (:func:`studies.scheduling.run_tasks`).
    model : {"golden", "fixed"}
    radius, norm, warmup
        The hit rule (:func:`studies.score.score`).
    progress : callable, optional
        Called with one line of text per finished trial.

    Returns
    -------
    TuneResult
    """
    start = time.perf_counter()
    frames = check_clip(frames, allow_float=False)
    truth = np.asarray(truth, dtype=np.float64)
    if truth.shape != (frames.shape[0], 2):
        raise InputError(f"truth must have shape ({frames.shape[0]}, 2), got {truth.shape}")
    trials = _check_int("trials", trials, 1)
    seed = _check_int("seed", seed, 0)
    jobs = _check_int("jobs", jobs, 1)
    if model not in MODELS:
        raise ParameterError(f"model must be one of {', '.join(MODELS)}, got {model!r}")
    base = base if base is not None else pipelines.ESTMD.params_class(fps=30.0)
    table = search_space(type(base), space)
    holdout = None if holdout is None else np.asarray(holdout, dtype=bool)
    if holdout is not None and holdout.shape != (frames.shape[0],):
        raise InputError(f"holdout must have shape ({frames.shape[0]},), got {holdout.shape}")
    search = np.ones(frames.shape[0], dtype=bool) if holdout is None else ~holdout
    if not scoring.scored_frames(truth, warmup, search).any():
        raise InputError("no truth frame left to search on (after the warm-up and the holdout)")
    base_values = {name: getattr(base, name) for name in table}
    clip_key = hashlib.blake2b(np.ascontiguousarray(frames).data, digest_size=16).hexdigest()
    payload = {"frames": frames, "clip_key": clip_key,
               "truth": truth, "search": search, "holdout": holdout, "base": base, "model": model,
               "radius": radius, "norm": norm, "warmup": warmup}
    rng = np.random.default_rng(seed)
    rows, seen = [], {}
    say = progress or (lambda line: None)

    def run_batch(phase, batch):
        batch = batch[:trials - len(rows)]
        if not batch:
            return []
        first = len(rows)
        for values in batch:
            seen[_key(values)] = None

        def report(i, r):
            say(_progress_line(first + i, trials, phase, values=batch[i], base=base_values, row=r))

        results = run_tasks(evaluate, [_changes(v, base_values) for v in batch], payload, jobs=jobs,
                            scheduler=scheduler, on_result=report)
        for values, r in zip(batch, results):
            rows.append(dict(r, index=len(rows), phase=phase, values=values))
            seen[_key(values)] = len(rows) - 1
        return rows[first:]

    def fresh(values):
        values = _canonical(values, base)
        if _key(values) in seen or _valid(base, values, model, frames.shape[1:]) is not None:
            return None
        return values

    run_batch("default", [dict(base_values)])
    batch, keys = [], set()
    n_random = min(int(round(RANDOM_SHARE * trials)), trials - 1)
    for _ in range(50 * n_random):
        if len(batch) >= n_random:
            break
        values = fresh({name: values[int(rng.integers(len(values)))] for name, values in table.items()})
        if values is not None and _key(values) not in keys:
            keys.add(_key(values))
            batch.append(values)
    run_batch("random", batch)
    converged = False
    while len(rows) < trials:
        improved = False
        for name in [list(table)[i] for i in rng.permutation(len(table))]:
            if len(rows) >= trials:
                break
            current = max(rows, key=_rank)
            batch = []
            for v in table[name]:
                values = fresh(dict(current["values"], **{name: v}))
                if values is not None and _key(values) not in {_key(b) for b in batch}:
                    batch.append(values)
            run_batch("coordinate", batch)
            improved |= _rank(max(rows, key=_rank)) > _rank(current)
        if not improved:
            converged = len(rows) < trials
            break
    best = max(rows, key=_rank)
    settings = {"trials": trials, "seed": seed, "model": model, "radius": float(radius), "norm": norm,
                "warmup": int(warmup), "jobs": jobs, "scheduler": None if scheduler is None else str(scheduler)}
    return TuneResult(rows=rows, best=best["index"], params=dataclasses.replace(base, **best["values"]), base=base,
                      space=table, converged=converged, seconds=time.perf_counter() - start, settings=settings)


def _changes(values, base_values):
    return {k: v for k, v in values.items() if v != base_values[k]}


def _fmt(v):
    if isinstance(v, float):
        return "nan" if math.isnan(v) else f"{v:g}"
    return str(v)


def _describe(values, base_values):
    ch = _changes(values, base_values)
    return " ".join(f"{k}={_fmt(v)}" for k, v in ch.items()) or "(base)"


def _progress_line(i, total, phase, *, values, base, row):
    head = f"trial {i + 1}/{total} {phase}: {_describe(values, base)}"
    if row.get("error"):
        return f"{head}: refused ({row['error']})"
    hold = "" if not row.get("holdout_scored") else f", holdout {_fmt(round(row['holdout_hit_rate'], 3))}"
    return (f"{head}: hit rate {_fmt(round(row['hit_rate'], 3))}{hold}, median distance "
            f"{_fmt(round(row['median_distance'], 1))} px ({row['seconds']:.1f} s)")


# --------------------------------------------------------------------------------------------
# Output


def best_toml(result, comment=()):
    """``best.toml``: the best parameters as an integer-model configuration with the default
    formats (the golden model reads its ``[params]``, the integer model all of it)."""
    text = pipelines.ESTMD.config_class.default(result.params).to_toml()
    return "".join(f"# {line}\n" for line in comment) + text


CSV_FIELDS = ("index", "phase", "hit_rate", "holdout_hit_rate", "median_distance", "mean_distance", "scored",
              "holdout_scored", "seconds", "error")


def trials_csv(result):
    """The trials as CSV text: one row per trial, every searched parameter's value."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    names = list(result.space)
    w.writerow(list(CSV_FIELDS[:2]) + names + list(CSV_FIELDS[2:]))
    for r in result.rows:
        w.writerow([r["index"], r["phase"]] + [r["values"][n] for n in names]
                   + [_csv_value(r.get(k)) for k in CSV_FIELDS[2:]])
    return buf.getvalue()


def _csv_value(v):
    if v is None:
        return ""
    if isinstance(v, float):
        return "" if math.isnan(v) else repr(round(v, 6))
    return v


def summary_lines(result, meta=None):
    """The text of ``summary.txt`` (also printed by ``emdfx tune``)."""
    meta = meta or {}
    d, b = result.default, result.rows[result.best]
    s = result.settings
    base_values = {name: getattr(result.base, name) for name in result.space}
    rule = (f"hit: strongest output pixel (receptor block centre in input pixels) within {s['radius']:g} px of the "
            f"truth ({'in both row and column' if s['norm'] == 'box' else 'Euclidean'}, norm {s['norm']}); "
            f"frames >= {s['warmup']} of the processed range")
    lines = [f"emdfx tune estmd ({s['model']} model): {meta.get('clip', '')}".rstrip(": "), rule]
    for key in ("frames", "truth", "holdout", "fps"):
        if key in meta:
            lines.append(f"{key}: {meta[key]}")
    lines.append(f"{len(result.rows)} trials (budget {s['trials']}, seed {s['seed']}"
                 + ("; converged" if result.converged else "") + f") in {result.seconds:.1f} s")

    def fig(row, what):
        if row.get("error"):
            return f"{what}: refused ({row['error']})"
        out = f"{what}: hit rate {row['hit_rate']:.3f} on {row['scored']} search frames"
        if row["holdout_scored"]:
            out += f", holdout {row['holdout_hit_rate']:.3f} on {row['holdout_scored']} frames"
        return out + f"; median distance {row['median_distance']:.2f} px"

    lines.append(fig(d, "default (trial 1)"))
    lines.append(fig(b, f"best (trial {b['index'] + 1})") + f": {_describe(b['values'], base_values)}")
    return lines


def _plots(result, stage, meta):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    rows = [r for r in result.rows if not r.get("error")]
    idx = np.array([r["index"] + 1 for r in rows])
    hr = np.array([r["hit_rate"] for r in rows])
    hold = np.array([r["holdout_hit_rate"] for r in rows])
    files = []

    fig = Figure(figsize=(7, 3.6), dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    colours = {"default": "black", "random": "tab:blue", "coordinate": "tab:orange"}
    for phase, c in colours.items():
        sel = np.array([r["phase"] == phase for r in rows], dtype=bool)
        if sel.any():
            ax.scatter(idx[sel], hr[sel], s=18, color=c, label=f"{phase} (search frames)")
    if np.isfinite(hold).any():
        ax.scatter(idx, hold, s=14, marker="x", color="tab:green", label="holdout frames")
    ax.plot(idx, np.maximum.accumulate(np.nan_to_num(hr, nan=0.0)), color="grey", lw=1, label="best so far")
    ax.axvline(result.best + 1, color="red", lw=0.8, ls="--", label=f"best (trial {result.best + 1})")
    ax.set_xlabel("trial")
    ax.set_ylabel("hit rate")
    ax.set_ylim(-0.02, 1.02)
    ax.set_title("hit rate per trial", fontsize=10)
    ax.legend(fontsize=7, loc="lower right")
    fig.savefig(f"{stage}/trials.png", format="png")
    files.append("trials.png")

    names = list(result.space)
    ncol = 4
    nrow = -(-len(names) // ncol)
    fig = Figure(figsize=(3.0 * ncol, 2.4 * nrow), dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrow, ncol, squeeze=False).ravel()
    best = result.rows[result.best]["values"]
    for ax, name in zip(axes, names):
        cands = list(result.space[name])
        pos = {repr(v): i for i, v in enumerate(cands)}
        xs = [pos.get(repr(r["values"][name]), -1) for r in rows]
        jitter = (np.arange(len(rows)) % 5 - 2) * 0.05
        ax.scatter(np.array(xs) + jitter, hr, s=10, color="tab:blue", alpha=0.7)
        bx = pos.get(repr(best[name]), -1)
        ax.scatter([bx], [result.rows[result.best]["hit_rate"]], s=60, facecolor="none", edgecolor="red", lw=1.5)
        ax.set_xticks(range(len(cands)))
        ax.set_xticklabels([_fmt(v) for v in cands], fontsize=7)
        ax.set_ylim(-0.02, 1.02)
        ax.set_title(name, fontsize=9)
        ax.tick_params(labelsize=7)
    for ax in axes[len(names):]:
        ax.set_visible(False)
    fig.suptitle("hit rate (search frames) per parameter value; red: best", fontsize=9)
    fig.savefig(f"{stage}/parameters.png", format="png")
    files.append("parameters.png")

    first = int(meta.get("first_frame", 0))
    tracks = meta.get("distance_tracks", {})
    series = [(label, tracks[label], c) for label, c in (("default", "grey"), ("best", "tab:red")) if label in tracks]
    if series:
        holdout = meta.get("holdout_mask")
        h = np.flatnonzero(holdout) + first if holdout is not None and np.any(holdout) else None
        scoring.distance_plot(f"{stage}/distance.png", np.arange(first, first + len(series[0][1])), series,
                              radius=result.settings["radius"], norm=result.settings["norm"],
                              title="per-frame distance: default and best",
                              shade=None if h is None else (h[0], h[-1], "holdout"))
        files.append("distance.png")
    return files


def write_report(result, out, meta=None):
    """Write ``best.toml``, ``trials.csv``, ``summary.txt``, plots and ``report.md`` (last) into ``out``.

    ``meta`` may hold ``clip``, ``frames``, ``truth``, ``holdout``, ``fps`` (text for the
    summary), ``first_frame`` (clip frame of the first processed frame) and ``command``.
    """
    meta = dict(meta or {})
    truth = meta.pop("truth_track", None)
    tracks = {}   # per-frame distances for the plot; the result's rows are left as they are
    for label, row in (("default", result.default), ("best", result.rows[result.best])):
        if truth is not None and "peaks" in row:
            d = scoring.score(row["peaks"], truth, radius=result.settings["radius"], norm=result.settings["norm"],
                              warmup=0)["distance"]
            tracks[label] = np.where(scoring.scored_frames(truth, result.settings["warmup"]), d, np.nan)
    meta["distance_tracks"] = tracks
    lines = summary_lines(result, meta)
    comment = [f"emdfx tune: best of {len(result.rows)} trials (seed {result.settings['seed']}); "
               f"hit rate {result.rows[result.best]['hit_rate']:.3f} on the search frames"]
    with atomic_dir(out, last=("report.md",)) as stage:
        with open(f"{stage}/best.toml", "w", encoding="utf-8") as f:
            f.write(best_toml(result, comment))
        with open(f"{stage}/trials.csv", "w", encoding="utf-8", newline="") as f:
            f.write(trials_csv(result))
        with open(f"{stage}/summary.txt", "w", encoding="utf-8") as f:
            f.write("\n".join(lines) + "\n")
        pictures = _plots(result, stage, meta)
        report = ["# emdfx tune estmd", ""] + [f"- {line}" for line in lines]
        if meta.get("command"):
            report += ["", "```", meta["command"], "```"]
        report += ["", "Best configuration: [best.toml](best.toml) (`emdfx run estmd CLIP --config best.toml`); "
                   "every trial: [trials.csv](trials.csv).", "", "## Search space", "",
                   "| parameter | candidates | base | best |", "|---|---|---|---|"]
        best = result.rows[result.best]["values"]
        for name, values in result.space.items():
            report.append(f"| `{name}` | {', '.join(_fmt(v) for v in values)} | {_fmt(getattr(result.base, name))} "
                          f"| {_fmt(best[name])} |")
        captions = {"trials.png": "Hit rate per trial", "parameters.png": "Hit rate per parameter value",
                    "distance.png": "Per-frame distance, default and best"}
        for name in pictures:
            report += ["", f"## {captions[name]}", "", f"![{captions[name]}]({name})"]
        with open(f"{stage}/report.md", "w", encoding="utf-8") as f:
            f.write("\n".join(report) + "\n")
    return lines
