"""Accuracy versus bit width: run the integer model over many configurations (SPEC section 6).

:func:`run_sweep` runs the float golden model once on a clip, then the integer model once per
configuration, and records for each configuration one flat row (a dict) of metrics against the
golden model. :func:`write_report` turns the rows into ``results.csv``, ``results.json``, PNG plots
and ``report.md``. ``emdfx sweep`` (:mod:`emdfx.commands.sweep`) is the command-line front end.

Configurations
    :func:`vary_stage` sets one stage's ``frac_bits`` to each value of a list;
    :func:`vary_frac_bits` shifts every stage's ``frac_bits`` by each value of a list relative to
    the base config (``config.widen(bits)``, which stops at 0 fraction bits), or with
    ``absolute=True`` sets every stage's ``frac_bits`` to the value. A configuration the config
    class refuses (a format too narrow for its stage's range, a constant that does not fit, a word
    wider than 62 bits) becomes a :class:`Variant` with an ``error`` and, in the sweep, a row with
    that message and no metrics, instead of aborting the sweep.

Row fields (``None`` where a metric does not apply or the configuration was refused)
    ``index, label, pipeline, stage, mode, bits, width, error, formats``: what was varied
    (``stage`` is ``"*"`` for every stage; ``mode`` is ``frac_bits``, ``shift``, ``absolute`` or
    ``given``; ``bits`` is the value of the list; ``width`` the varied stage's word width);
    ``sqnr_db_<out>`` and ``max_err_lsb_<out>`` per output (pixelEMD ``dh, dv, c, d``; ESTMD
    ``output`` and the extras ``lmc, li_on``; LSB of the integer output's format, stage gain
    included); ``mask_agreement`` (pixelEMD); ``mi_bits_<out>``, ``mi_b_<out>`` and the reference
    ``mi_ref_bits_<out>`` (the golden output with itself: the most the estimator can find) for the
    main outputs (pixelEMD ``d, c``; ESTMD ``output``), on at most :data:`MI_MAX_SAMPLES` samples
    drawn once with a fixed seed; ``hit_rate`` and ``hit_rate_golden`` (ESTMD, when a track is
    given); ``overflow_total`` and ``overflow_<stage>``; ``memory_bits_per_pixel``
    (:func:`studies.metrics.memory_bits_per_pixel`); and ``cost_<key>`` for every key the
    optional ``cost_fn(config) -> dict`` returns.

Hardware cost hook
    ``cost_fn(config) -> dict`` (a module-level function or a ``functools.partial`` of one, so
    that it can be sent to worker processes) adds ``cost_*`` columns, each with its own
    cost-versus-accuracy plot. :func:`synth_cost` is the synthesis one (``emdfx sweep --synth
    DEVICE``): ``cost_lut4, cost_ff, cost_dsp, cost_bram, cost_external_stores`` from
    :func:`fpga.synth.synthesize` of the hardware at a small frame size (resources other
    than the frame stores barely depend on it), cached per (pipeline, config, size, device). The
    report's headline Pareto plot then is LUT4 against accuracy. Without a hook the only cost is
    the memory bits per pixel.

Parallelism
    ``jobs=N`` evaluates configurations in ``N`` spawned worker processes (spawn, not fork: numba
    and threads do not survive a fork reliably); ``scheduler="tcp://host:port"`` (or a
    ``dask.distributed.Client``) evaluates them on a Dask cluster. The clip and the golden arrays
    are sent once per worker (process initialiser / ``scatter(broadcast=True)``), the configs as
    their TOML text (:func:`studies.scheduling.run_tasks`). Rows come back in configuration order
    and are identical whichever way they are computed.
"""

import csv
import dataclasses
import io
import json
import math
import os

import numpy as np

import pipelines
from emdfx_base.atomic import atomic_dir
from emdfx_base.clip import check_clip
from emdfx_base.errors import InputError, ParameterError

from . import metrics, plots, response
from .mutual_information import MIN_SAMPLES, mutual_information
from .scheduling import run_tasks
from .plots import pareto_front

__all__ = ["Variant", "MI_MAX_SAMPLES", "vary_stage",
           "vary_frac_bits", "evaluate_config", "run_sweep", "pareto_front", "write_report", "synth_cost",
           "SYNTH_COST_KEYS", "DEFAULT_SYNTH_SIZE", "choose", "requirement", "cost_key", "accuracy_column",
           "COST_COLUMNS"]

#: Most samples the MI estimator sees per output (drawn without replacement, fixed seed).
MI_MAX_SAMPLES = 200_000
_MI_SEED = 0


@dataclasses.dataclass(frozen=True)
class Variant:
    """One configuration of a sweep, or the reason it could not be built.

    Attributes
    ----------
    label : str
        Short name used in tables and plots, e.g. ``"y.frac_bits=10"``, ``"shift -4"``.
    stage : str
        The varied stage, ``"*"`` when every stage was changed, ``""`` for a given config.
    mode : {"frac_bits", "shift", "absolute", "given"}
    bits : int or None
        The value from the sweep list (frac bits, or the shift).
    config : PixelEMDConfig or ESTMDConfig or None
        ``None`` when the config class refused it.
    error : str
        The refusal message (empty when ``config`` is set).
    """

    label: str
    stage: str
    mode: str
    bits: object
    config: object = None
    error: str = ""


def _check_pipeline(pipeline):
    return pipelines.get(pipeline).name


def _check_base(base):
    if not isinstance(base, pipelines.CONFIG_CLASSES):
        raise ParameterError(f"base must be a PixelEMDConfig or ESTMDConfig, got {type(base).__name__}")
    return base


def _int_value(v, what):
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)):
        raise ParameterError(f"{what}: expected integers, got {v!r}")
    return int(v)


def vary_stage(base, stage, values):
    """One :class:`Variant` per value: ``base`` with ``stage``'s ``frac_bits`` set to it.

    Raises
    ------
    ParameterError
        For an unknown stage (the whole sweep is wrong, not one configuration).
    """
    _check_base(base)
    if stage not in base.formats:
        raise ParameterError(f"unknown stage {stage!r}; stages of {base.PIPELINE}: {', '.join(base.STAGES)}")
    out = []
    for v in values:
        v = _int_value(v, f"stage {stage} frac_bits")
        label = f"{stage}.frac_bits={v}"
        try:
            cfg = base.replace_format(stage, frac_bits=v)
        except ParameterError as exc:
            out.append(Variant(label, stage, "frac_bits", v, None, str(exc)))
        else:
            out.append(Variant(label, stage, "frac_bits", v, cfg))
    return out


def vary_frac_bits(base, values, *, absolute=False):
    """One :class:`Variant` per value, changing every stage's ``frac_bits`` at once.

    Parameters
    ----------
    base : PixelEMDConfig or ESTMDConfig
    values : sequence of int
        Shifts relative to ``base`` (``base.widen(v)``: negative narrows, a stage stops at 0
        fraction bits), or with ``absolute`` the fraction bits every stage gets.
    absolute : bool
    """
    _check_base(base)
    out = []
    for v in values:
        v = _int_value(v, "frac_bits")
        if absolute:
            label, mode = f"frac_bits={v}", "absolute"
        else:
            label, mode = f"shift {v:+d}", "shift"
        try:
            if absolute:
                formats = {k: dataclasses.replace(f, frac_bits=v) for k, f in base.formats.items()}
                cfg = type(base)(base.params, formats)
            else:
                cfg = base.widen(v)
        except ParameterError as exc:
            out.append(Variant(label, "*", mode, v, None, str(exc)))
        else:
            out.append(Variant(label, "*", mode, v, cfg))
    return out


# --------------------------------------------------------------------------------------------
# One configuration


def _mi_index(size):
    """Fixed sample of at most MI_MAX_SAMPLES flat indices (all of them when fewer)."""
    if size <= MI_MAX_SAMPLES:
        return None
    rng = np.random.default_rng(_MI_SEED)
    return np.sort(rng.choice(size, MI_MAX_SAMPLES, replace=False))


def _mi_samples(a, index):
    flat = np.asarray(a, dtype=np.float64).ravel()
    return flat if index is None else flat[index]


def _mi(ref, test, index):
    if ref.size < MIN_SAMPLES:
        return None
    return mutual_information(_mi_samples(ref, index), _mi_samples(test, index))


def golden_arrays(pipeline, result):
    """The golden arrays a sweep compares, as a dict of float64 arrays (from a golden result)."""
    p = pipelines.get(pipeline)
    names = ("mask",) + p.sqnr_outputs if p.name == pipelines.PIXEL_EMD.name else p.sqnr_outputs
    out = {}
    for name in names:
        if not hasattr(result, name):
            raise ParameterError(f"golden_result has no attribute {name!r}; it must be a golden {pipeline} result")
        out[name] = np.asarray(getattr(result, name), dtype=np.float64)
    return out


def _reference(pipeline, gold, track, subsample, warmup, radius, norm="euclidean"):
    """Per-clip numbers that do not depend on the configuration."""
    ref = {}
    for name in pipelines.get(pipeline).mi_outputs:
        r = gold[name]
        mi = _mi(r, r, _mi_index(r.size))
        ref[f"mi_ref_bits_{name}"] = None if mi is None else mi.bits
    if pipeline == pipelines.ESTMD.name:
        out = gold["output"]
        region, floor = response.response_region(out, warmup=warmup)
        scored = out[warmup:]
        ref["region_fraction"] = float(np.count_nonzero(region)) / scored.size if scored.size else math.nan
        mi = response.region_mutual_information(out, out, region, floor)
        ref["region_mi_ref_bits_output"] = None if mi is None else mi.bits
        if track is not None:
            ref["hit_rate_golden"] = metrics.hit_rate(out, track, radius=radius, warmup=warmup,
                                                      subsample=subsample, norm=norm)
    return ref


def _response_row(gold_output, output, subsample, warmup, norm):
    """The :mod:`studies.response` fields of one ESTMD configuration."""
    region, floor = response.response_region(gold_output, warmup=warmup)
    mi = response.region_mutual_information(gold_output, output, region, floor)
    return {
        "region_sqnr_db_output": response.region_sqnr_db(gold_output, output, region),
        "region_mi_bits_output": None if mi is None else mi.bits,
        "peak_agreement": response.peak_agreement(gold_output, output, warmup=warmup),
        "peak_agreement_1": response.peak_agreement(gold_output, output, tolerance=1, warmup=warmup),
        "peak_distance_px": response.peak_distance(gold_output, output, subsample=subsample, warmup=warmup,
                                                   norm=norm),
    }


def evaluate_config(pipeline, config, frames, gold, *, track=None, warmup=10, radius=3, cost_fn=None,
                    norm="euclidean"):
    """Metrics of one configuration against the golden arrays (the config-dependent row fields).

    Parameters
    ----------
    pipeline : {"pixel-emd", "estmd"}
    config : PixelEMDConfig or ESTMDConfig
    frames : ndarray of uint8, shape (T, H, W)
    gold : dict of str -> ndarray
        From :func:`golden_arrays`.
    track : ndarray (T, 2) or None
        True target centre (ESTMD hit rate).
    warmup, radius, norm : see :func:`studies.metrics.hit_rate`
    cost_fn : callable, optional
        ``cost_fn(config) -> dict``; its items become ``cost_<key>`` fields.

    Returns
    -------
    dict
        Metric fields; on a ParameterError or InputError of the integer model, ``{"error": msg}``.
    """
    p = pipelines.get(pipeline)
    try:
        result = p.int_model(frames, config)
    except (ParameterError, InputError) as exc:
        return {"error": f"integer model refused the configuration: {exc}"}
    view = result.to_float()
    row = {}
    for name in p.sqnr_outputs:
        ref, test = gold[name], getattr(view, name)
        if ref.shape != test.shape:
            return {"error": f"output {name}: golden shape {ref.shape} differs from integer shape {test.shape}"}
        row[f"sqnr_db_{name}"] = metrics.sqnr_db(ref, test)
        row[f"max_err_lsb_{name}"] = metrics.max_abs_error_lsb(ref, test, result.formats[name])
    if p.name == pipelines.PIXEL_EMD.name:
        row["mask_agreement"] = metrics.mask_agreement(gold["mask"], result.mask)
    for name in p.mi_outputs:
        ref = gold[name]
        mi = _mi(ref, getattr(view, name), _mi_index(ref.size))
        row[f"mi_bits_{name}"] = None if mi is None else mi.bits
        row[f"mi_b_{name}"] = None if mi is None else mi.b
    if p.name == pipelines.ESTMD.name:
        row.update(_response_row(gold["output"], view.output, config.params.subsample, warmup, norm))
        if track is not None:
            row["hit_rate"] = metrics.hit_rate(view.output, track, radius=radius, warmup=warmup,
                                               subsample=config.params.subsample, norm=norm)
    row["overflow_total"] = int(sum(result.overflow.values()))
    for stage, n in result.overflow.items():
        row[f"overflow_{stage}"] = int(n)
    row["memory_bits_per_pixel"] = metrics.memory_bits_per_pixel(config)
    row["width_sum"] = metrics.width_sum(config)
    if cost_fn is not None:
        for key, value in dict(cost_fn(config)).items():
            row[f"cost_{key}"] = value
    return row


#: Synthesis results that become ``cost_<key>`` columns (:func:`synth_cost`).
SYNTH_COST_KEYS = ("lut4", "ff", "dsp", "bram", "external_stores")
#: Frame size synthesised by :func:`synth_cost` unless told otherwise (width, height).
DEFAULT_SYNTH_SIZE = (16, 12)


def synth_cost(config, *, device, width=DEFAULT_SYNTH_SIZE[0], height=DEFAULT_SYNTH_SIZE[1], cache_dir=None):
    """Synthesis cost of ``config``'s hardware for the ``cost_fn`` hook of :func:`run_sweep`.

    Use as ``functools.partial(synth_cost, device="ecp5-25k")``. Calls
    :func:`fpga.synth.synthesize_cached` (in memory per process, and in ``cache_dir`` if
    given) and returns ``{"lut4", "ff", "dsp", "bram": int, "external_stores": bool}``.
    """
    from fpga import synth
    r = synth.synthesize_cached(config.PIPELINE, config, width, height, device, cache_dir=cache_dir)
    return {k: (bool(r[k]) if k == "external_stores" else int(r[k])) for k in SYNTH_COST_KEYS}


# --------------------------------------------------------------------------------------------
# Workers (module level so that spawned processes and Dask workers can import them; the
# scheduling itself is studies.scheduling.run_tasks)


def _evaluate_payload(payload, item):
    """One configuration's metrics; ``item`` is the config, or its TOML text in a worker."""
    pipeline = payload["pipeline"]
    config = item if not isinstance(item, str) else pipelines.get(pipeline).config_class.from_toml_string(item)
    return evaluate_config(pipeline, config, payload["frames"], payload["gold"], track=payload["track"],
                           warmup=payload["warmup"], radius=payload["radius"], cost_fn=payload["cost_fn"],
                           norm=payload["norm"])


def _progress_bar(total, enabled, pipeline):
    from tqdm import tqdm
    # disable=None hides the bar when stderr is not a terminal (CI logs, pipes).
    return tqdm(total=total, desc=f"sweep {pipeline}", unit="config", disable=None if enabled else True)


def _as_variants(configs):
    out = []
    for i, c in enumerate(configs):
        if isinstance(c, Variant):
            out.append(c)
        elif isinstance(c, pipelines.CONFIG_CLASSES):
            out.append(Variant(f"config {i}", "", "given", None, c))
        else:
            raise ParameterError(f"configs[{i}]: expected a Variant or a config, got {type(c).__name__}")
    return out


def _formats_text(config):
    return " ".join(f"{k}={f.label()}" for k, f in config.formats.items())


def run_sweep(pipeline, frames, configs, *, golden_result=None, track=None, jobs=1, scheduler=None,
              progress=True, cost_fn=None, warmup=10, radius=3, norm="euclidean"):
    """Evaluate integer-model configurations against the golden model on one clip.

    Parameters
    ----------
    pipeline : {"pixel-emd", "estmd"}
    frames : ndarray of uint8, shape (T, H, W)
    configs : sequence of Variant or config
        From :func:`vary_stage` / :func:`vary_frac_bits`, or plain configs. All valid ones must
        share the same float parameters (a sweep changes formats only).
    golden_result : golden result, optional
        ``golden.pixel_emd`` / ``golden.estmd`` of ``frames`` with those parameters; computed
        here when not given.
    track : array_like (T, 2), optional
        True target centre per frame (ESTMD hit rate).
    jobs : int
        Worker processes (1: in this process).
    scheduler : str or dask.distributed.Client, optional
        Dask scheduler address (``"tcp://host:8786"``) or a client; overrides ``jobs``.
    progress : bool
        tqdm bar on stderr (hidden when stderr is not a terminal).
    cost_fn : callable, optional
        Hardware-cost hook ``cost_fn(config) -> dict`` (module docstring).
    warmup, radius, norm : see :func:`studies.metrics.hit_rate` (SPEC: Euclidean, 3 px; the real
        clips' truth tracks are scored with ``norm="box"``, 6 px)

    Returns
    -------
    list of dict
        One row per configuration, in order (fields: module docstring).
    """
    _check_pipeline(pipeline)
    frames = check_clip(frames, allow_float=False)
    if isinstance(jobs, bool) or not isinstance(jobs, (int, np.integer)) or jobs < 1:
        raise ParameterError(f"jobs must be an integer >= 1, got {jobs!r}")
    if track is not None:
        track = np.asarray(track, dtype=np.float64)
        if track.shape != (frames.shape[0], 2):
            raise InputError(f"track must have shape ({frames.shape[0]}, 2), got {track.shape}")
    variants = _as_variants(configs)
    cls = pipelines.get(pipeline).config_class
    valid = [(i, v.config) for i, v in enumerate(variants) if v.config is not None]
    for i, cfg in valid:
        if not isinstance(cfg, cls):
            raise ParameterError(f"configs[{i}] is a {type(cfg).__name__}; the {pipeline} sweep needs {cls.__name__}")
        if cfg.params != valid[0][1].params:
            raise ParameterError(f"configs[{i}] has other float parameters than configs[{valid[0][0]}]; "
                                 "a sweep varies formats only")
        if jobs > 1 or scheduler is not None:
            # Workers rebuild configs from TOML: make sure that is the same config.
            if cls.from_toml_string(cfg.to_toml()) != cfg:
                raise ParameterError(f"configs[{i}] does not round-trip through TOML; cannot send it to a worker")

    results, reference = {}, {}
    if valid:
        params = valid[0][1].params
        if golden_result is None:
            golden_result = pipelines.get(pipeline).golden_model(frames, params)
        gold = golden_arrays(pipeline, golden_result)
        for name, a in gold.items():
            if a.shape[0] != frames.shape[0]:
                raise InputError(f"golden_result.{name} has {a.shape[0]} frames; the clip has {frames.shape[0]}")
        subsample = getattr(params, "subsample", 1)
        reference = _reference(pipeline, gold, track, subsample, warmup, radius, norm)
        payload = {"pipeline": pipeline, "frames": frames, "gold": gold, "track": track, "warmup": warmup,
                   "radius": radius, "cost_fn": cost_fn, "norm": norm}
        bar = _progress_bar(len(valid), progress, pipeline)
        try:
            parallel = scheduler is not None or jobs > 1   # workers get the configs as TOML text
            done = run_tasks(_evaluate_payload, [cfg.to_toml() if parallel else cfg for _, cfg in valid], payload,
                             jobs=jobs, scheduler=scheduler, on_result=lambda i, r: bar.update(1))
            results = {i: r for (i, _), r in zip(valid, done)}
        finally:
            bar.close()

    rows = []
    for i, v in enumerate(variants):
        row = {"index": i, "label": v.label, "pipeline": pipeline, "stage": v.stage, "mode": v.mode,
               "bits": v.bits, "width": None, "error": v.error, "formats": None}
        if v.config is not None:
            if v.stage in v.config.formats:
                row["width"] = v.config.formats[v.stage].width
            row["formats"] = _formats_text(v.config)
            metrics_row = dict(results[i])
            row["error"] = metrics_row.pop("error", "")
            if not row["error"]:
                row.update(reference)
                row.update(metrics_row)
        rows.append(row)
    return rows


# --------------------------------------------------------------------------------------------
# Report


def _columns(rows):
    cols = []
    for row in rows:
        for k in row:
            if k not in cols:
                cols.append(k)
    return cols


def _json_value(v):
    if isinstance(v, float) and not math.isfinite(v):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf")
    if isinstance(v, np.generic):
        return _json_value(v.item())
    return v


def _csv_value(v):
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ("nan" if math.isnan(v) else ("inf" if v > 0 else "-inf"))
    return v


def _num(v):
    if v is None or isinstance(v, str):
        return math.nan
    return float(v)


#: Cost columns of the Pareto plots, headline first (those a sweep has; LUT4 and DSP with --synth).
COST_COLUMNS = ("cost_lut4", "cost_dsp", "memory_bits_per_pixel", "width_sum")


def cost_key(row):
    """What :func:`choose` minimises: ``(LUT4, DSP, memory bits per pixel, sum of widths)``, the
    synthesis columns only when the rows have them (missing ones count as 0)."""
    return tuple(_num(row.get(c)) if row.get(c) is not None else 0.0 for c in COST_COLUMNS)


def requirement(rows, *, min_hit_rate=None, min_sqnr_db=None):
    """The requirement :func:`choose` applies, as ``{"min_hit_rate", "min_sqnr_db", "text"}``.

    Without either bound but with a hit rate in the rows, the hit rate must reach the golden
    model's (``hit_rate_golden``): the cheapest hardware that finds the target as often as the
    float model. Without either and without a hit rate there is no requirement (None).
    """
    if min_hit_rate is None and min_sqnr_db is None:
        golden = next((r["hit_rate_golden"] for r in rows if r.get("hit_rate_golden") is not None), None)
        if golden is None or math.isnan(_num(golden)):
            return None
        return {"min_hit_rate": float(golden), "min_sqnr_db": None,
                "text": f"hit rate >= golden model's {float(golden):.3g}"}
    parts = []
    if min_hit_rate is not None:
        parts.append(f"hit rate >= {float(min_hit_rate):g}")
    if min_sqnr_db is not None:
        parts.append(f"SQNR >= {float(min_sqnr_db):g} dB")
    return {"min_hit_rate": min_hit_rate, "min_sqnr_db": min_sqnr_db, "text": " and ".join(parts)}


def choose(rows, *, min_hit_rate=None, min_sqnr_db=None):
    """Index of the cheapest valid row meeting the requirement (:func:`requirement`), or None.

    ``min_hit_rate`` bounds ``hit_rate`` (rows without one fail it); ``min_sqnr_db`` bounds the
    SQNR of every budget output of the pipeline (:data:`pipelines.Pipeline.budget_outputs`; the
    ESTMD: ``output``). Cheapest by :func:`cost_key`; ties go to the first row.
    """
    req = requirement(rows, min_hit_rate=min_hit_rate, min_sqnr_db=min_sqnr_db)
    if req is None:
        return None
    best = None
    for i, r in enumerate(rows):
        if _meets(r, req) and (best is None or cost_key(r) < cost_key(rows[best])):
            best = i
    return best


def _meets(row, req):
    """The valid ``row`` meets the requirement ``req`` (:func:`requirement`)."""
    if row.get("error"):
        return False
    if req["min_hit_rate"] is not None and not _num(row.get("hit_rate")) >= req["min_hit_rate"]:
        return False
    if req["min_sqnr_db"] is not None:
        outs = pipelines.get(row["pipeline"]).budget_outputs
        if not all(_num(row.get(f"sqnr_db_{o}")) >= req["min_sqnr_db"] for o in outs):
            return False
    return True


_FAMILIES = (
    ("sqnr_db", "SQNR (dB)", False),
    ("region_sqnr_db", "SQNR over the response region (dB)", False),
    ("max_err_lsb", "max |error| (output LSBs)", True),
    ("mi_bits", "mutual information float/integer (bits)", False),
    ("region_mi_bits", "MI over the response region, log values (bits)", False),
    ("mask_agreement", "mask agreement (fraction)", False),
    ("hit_rate", "hit rate (fraction of frames)", False),
    ("peak_agreement", "peak agreement with the golden model (fraction of frames)", False),
    ("peak_distance_px", "distance integer peak to golden peak (input px, mean)", False),
    ("overflow_total", "overflowed samples (all stages)", False),
    ("memory_bits_per_pixel", "frame store (bits per pixel)", False),
    ("width_sum", "sum of word widths (bits)", False),
)

_COST_LABELS = {"cost_lut4": "LUT4 (synthesis)", "cost_dsp": "DSP blocks (synthesis)",
                "memory_bits_per_pixel": "frame store (bits per pixel)", "width_sum": "sum of word widths (bits)"}


def _fmt_cell(v):
    if v is None:
        return ""
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return f"{v:.4g}"
    return str(v).replace("|", "\\|")


def accuracy_column(rows):
    """The accuracy of the Pareto plots: ``hit_rate`` when the rows have one, else the SQNR of the
    pipeline's main output (``sqnr_db_d`` / ``sqnr_db_output``)."""
    if any(r.get("hit_rate") is not None for r in rows):
        return "hit_rate"
    pipeline = rows[0].get("pipeline")
    return f"sqnr_db_{pipelines.PIPELINES.get(pipeline, pipelines.PIXEL_EMD).mi_outputs[0]}"


def write_report(rows, out_dir, *, meta=None, min_hit_rate=None, min_sqnr_db=None):
    """Write ``results.csv``, ``results.json``, the PNG plots and ``report.md`` into ``out_dir``.

    Everything is staged in a temporary sibling folder and moved in when complete, ``report.md``
    last (:func:`emdfx_base.atomic.atomic_dir`). Non-finite numbers are written as ``inf``, ``-inf``,
    ``nan`` (strings in the JSON, which has no such numbers).

    Pictures: ``accuracy.png`` (:func:`studies.plots.accuracy_figure`: SQNR and hit rate / peak
    agreement against bits, one column per varied stage), one ``pareto_<cost>.png`` per cost
    column (:data:`COST_COLUMNS` the rows have) against :func:`accuracy_column`, with the choice
    of :func:`choose` marked, and one PNG per metric family against bits.

    Parameters
    ----------
    rows : list of dict
        From :func:`run_sweep`.
    out_dir : str or os.PathLike
    meta : dict, optional
        JSON-able description of the sweep (clip, base config, ...), stored in ``results.json``
        and listed at the top of the report.
    min_hit_rate, min_sqnr_db : float, optional
        The requirement of the marked choice (:func:`choose`).

    Returns
    -------
    dict
        File name -> final path.
    """
    if not rows:
        raise ParameterError("write_report: no rows")
    meta = dict(meta or {})
    pipeline = rows[0].get("pipeline")
    cols = _columns(rows)
    acc_col = accuracy_column(rows)
    req = requirement(rows, min_hit_rate=min_hit_rate, min_sqnr_db=min_sqnr_db)
    chosen = choose(rows, min_hit_rate=min_hit_rate, min_sqnr_db=min_sqnr_db)
    with atomic_dir(out_dir, last=("report.md",)) as stage:
        written = _write_tables(stage, rows, cols, meta)
        pictures, fronts = _write_plots(stage, rows, cols, acc_col, chosen, req)
        written.extend(p for p, _ in pictures)
        with open(os.path.join(stage, "report.md"), "w") as fh:
            fh.write("\n".join(_report_lines(rows, cols, meta, pipeline, acc_col, pictures, fronts, chosen, req)))
        written.append("report.md")
    final = os.path.abspath(os.fspath(out_dir))
    return {name: os.path.join(final, name) for name in written}


def _write_tables(stage, rows, cols, meta):
    """``results.csv`` and ``results.json`` in ``stage``; returns their names."""
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=cols, lineterminator="\n")
    writer.writeheader()
    for r in rows:
        writer.writerow({c: _csv_value(r.get(c)) for c in cols})
    with open(os.path.join(stage, "results.csv"), "w", newline="") as fh:
        fh.write(buf.getvalue())
    doc = {"meta": {k: _json_value(v) for k, v in meta.items()},
           "columns": cols, "rows": [{c: _json_value(r.get(c)) for c in cols} for r in rows]}
    with open(os.path.join(stage, "results.json"), "w") as fh:
        json.dump(doc, fh, indent=1, allow_nan=False)
        fh.write("\n")
    return ["results.csv", "results.json"]


def _label(col):
    return {"hit_rate": "hit rate (fraction of frames)"}.get(col, col.replace("_", " "))


def _write_plots(stage, rows, cols, acc_col, chosen, req):
    """``accuracy.png``, one cost-versus-accuracy PNG per cost column, one PNG per metric family.

    Returns ``(pictures, fronts)``: ``[(file name, caption)]`` and ``{cost column: Pareto labels}``.
    """
    pictures = []
    if plots.group_rows(rows):
        main = pipelines.PIPELINES.get(rows[0].get("pipeline"), pipelines.PIXEL_EMD).mi_outputs[0]
        plots.accuracy_figure(rows, os.path.join(stage, "accuracy.png"), main=main)
        pictures.append(("accuracy.png", "accuracy against bit width, per varied stage"))
    fronts = {}
    # Every numeric cost column (a flag, external stores, is no axis), LUT4 and DSP first.
    extra = [c for c in cols if c.startswith("cost_") and c not in COST_COLUMNS and
             not all(isinstance(r.get(c), (bool, np.bool_)) for r in rows if r.get(c) is not None)]
    cost_cols = [c for c in COST_COLUMNS[:2] if c in cols] + extra + list(COST_COLUMNS[2:])
    for cost_col in cost_cols:
        ok = [i for i, r in enumerate(rows) if not r.get("error") and r.get(cost_col) is not None]
        if not ok:
            continue
        points = [(rows[i]["label"], rows[i].get(cost_col), rows[i].get(acc_col)) for i in ok]
        feasible = None if req is None else [_meets(rows[i], req) for i in ok]
        mark = ok.index(chosen) if chosen in ok else None
        line = None
        if req is not None and acc_col == "hit_rate" and req["min_hit_rate"] is not None:
            line = (float(req["min_hit_rate"]), f"required: {req['text']}")
        name = f"pareto_{cost_col}.png"
        _, info = plots.pareto_figure(points, _COST_LABELS.get(cost_col, _label(cost_col)), _label(acc_col),
                                      os.path.join(stage, name),
                                      chosen=mark, requirement=line, feasible=feasible)
        fronts[cost_col] = info["front"]
        pictures.append((name, f"cost ({cost_col}) against accuracy ({acc_col}), Pareto front in red"
                         + (", the choice starred" if info["chosen"] is not None else "")))
    for family, ylabel, log in _FAMILIES:
        exact = family in ("hit_rate", "peak_distance_px", "memory_bits_per_pixel", "width_sum", "overflow_total")
        fam_cols = [c for c in cols if c == family or (not exact and c.startswith(family + "_"))]
        fam_cols = [c for c in fam_cols if not c.startswith(("mi_ref_", "region_mi_ref_")) and c != "hit_rate_golden"]
        if not any(not math.isnan(_num(r.get(c))) for r in rows for c in fam_cols if not r.get("error")):
            continue
        name = f"{family}.png"
        plots.metric_figure(rows, family, fam_cols, ylabel, os.path.join(stage, name), log=log)
        pictures.append((name, ylabel + " against bit width"))
    return pictures, fronts


def _report_lines(rows, cols, meta, pipeline, acc_col, pictures, fronts, chosen, req):
    """The lines of ``report.md``: the sweep, the table of rows, the choice, the Pareto fronts, the pictures."""
    lines = [f"# Accuracy versus bit width: {pipeline}", ""]
    for k, v in meta.items():
        lines.append(f"- {k}: {_fmt_cell(_json_value(v)) if not isinstance(v, str) else v}")
    n_err = sum(1 for r in rows if r.get("error"))
    lines.append(f"- configurations: {len(rows)} ({n_err} refused)")
    ref_cols = [c for c in cols if c.startswith(("mi_ref_bits_", "region_mi_ref_bits_"))
                or c in ("hit_rate_golden", "region_fraction")]
    for c in ref_cols:
        vals = [r[c] for r in rows if r.get(c) is not None]
        if vals:
            lines.append(f"- {c} (golden reference): {_fmt_cell(vals[0])}")
    lines.append("")
    table_cols = ["label", "bits", "width"] + [c for c in cols if c.startswith("sqnr_db_")] + \
                 [c for c in ("region_sqnr_db_output", "hit_rate", "peak_agreement", "peak_agreement_1",
                              "peak_distance_px", "region_mi_bits_output") if c in cols] + \
                 [c for c in cols if c.startswith("mi_bits_")] + \
                 [c for c in ("mask_agreement", "overflow_total", "memory_bits_per_pixel", "width_sum") if c in cols] + \
                 [c for c in cols if c.startswith("cost_")] + ["error"]
    lines.append("| " + " | ".join(table_cols) + " |")
    lines.append("|" + "---|" * len(table_cols))
    if "hit_rate_golden" in cols:
        golden = next(r["hit_rate_golden"] for r in rows if r.get("hit_rate_golden") is not None)
        ref = {"label": "golden model (float)", "hit_rate": golden, "peak_agreement": 1.0, "peak_agreement_1": 1.0,
               "peak_distance_px": 0.0}
        lines.append("| " + " | ".join(_fmt_cell(ref.get(c)) for c in table_cols) + " |")
    for r in rows:
        lines.append("| " + " | ".join(_fmt_cell(r.get(c)) for c in table_cols) + " |")
    lines.append("")
    lines.append("Full columns (max error in LSBs, per-stage overflow, MI interpolation weights, formats) "
                 "are in `results.csv` and `results.json`. The metrics are described in `studies/response.py` "
                 "and `studies/metrics.py`.")
    lines.append("")
    if req is not None:
        if chosen is None:
            lines.append(f"No configuration meets {req['text']}.")
        else:
            c = rows[chosen]
            lines.append(f"Cheapest configuration meeting {req['text']}: **{c['label']}** ({acc_col} "
                         f"{_fmt_cell(c.get(acc_col))}, memory {c.get('memory_bits_per_pixel')} bits/pixel, "
                         f"sum of widths {c.get('width_sum')}"
                         + (f", LUT4 {c['cost_lut4']}" if c.get("cost_lut4") is not None else "") + ").")
        lines.append("")
    for cost_col, front in fronts.items():
        lines.append(f"Pareto front for {cost_col} against {acc_col}: {', '.join(front) if front else '(none)'}.")
    if not any(c.startswith("cost_") for c in cols):
        lines.append("")
        lines.append("No synthesis cost (LUT/FF/DSP/BRAM) in this report: the cost axes are the frame-store "
                     "memory per pixel and the sum of word widths only (`emdfx sweep --synth DEVICE`, or "
                     "`run_sweep(..., cost_fn=synth_cost)`, adds synthesis columns).")
    lines.append("")
    for name, caption in pictures:
        lines.append(f"## {caption}")
        lines.append("")
        lines.append(f"![{caption}]({name})")
        lines.append("")
    return lines
