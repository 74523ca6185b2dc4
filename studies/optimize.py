"""Greedy word-length search under an accuracy budget, as MATLAB's ``fxpopt`` (SPEC section 6).

:func:`optimize` starts from a configuration (the default formats) and narrows one stage at a time
while the integer model still meets the budget on the clip:

- every output of the pipeline's ``budget_outputs`` (:mod:`pipelines`) keeps an SQNR against the golden model of at least
  ``min_sqnr_db`` (pixelEMD ``d, c, dh, dv``; ESTMD ``output``);
- the pixelEMD hysteresis mask stays identical to the golden one;
- with ``min_hit_rate`` and a target ``track`` (ESTMD): the integer model's hit rate
  (:func:`studies.metrics.hit_rate`, the strongest output pixel within ``radius`` px of the
  track) stays at least ``min_hit_rate``. Either bound, or both, may be given: "the cheapest
  hardware that still finds my target" is ``min_hit_rate`` alone.

Per pass, stages are visited in cost order (the ones that weigh most in the objective first,
because the first stages narrowed use up the budget). For each stage the fraction bits are
lowered by bisection between 0 and the current value (every kept candidate is evaluated, so the
result meets the budget even where accuracy is not monotonic in the width), then the integer bits
one at a time; the config class refuses a format too narrow for its stage's known range
(:class:`emdfx_base.errors.ParameterError`), which ends the narrowing of that stage. Passes repeat
until no stage can lose a bit.

Objective ``"bits"`` ranks configurations by memory bits per pixel
(:func:`studies.metrics.memory_bits_per_pixel`), then by the sum of all word widths; any
narrowing that meets the budget is accepted. Objective ``"luts"`` ranks by synthesised
``LUT4 + dsp_weight * DSP`` (:func:`fpga.synth.synthesize_cached` of the hardware at a small
frame size, default :data:`DSP_LUT4_WEIGHT` = 100 LUT4 per DSP block, a rough price of an 18 x 18
multiplier built from LUTs on ECP5), then as ``"bits"``. Because each synthesis takes seconds,
only candidates that already meet the budget are synthesised: per stage, the accuracy search
narrows as for ``"bits"``, then the stage's narrowed configuration is synthesised once and kept
only if it costs less than the current one. Stages are visited in the ``"bits"`` order (a proxy:
ranking by LUTs would need a synthesis per stage and bit).

A budget the starting configuration already misses raises a ParameterError naming the output and
its SQNR, or the hit rate it reaches (rather than returning a configuration that does not meet the
budget).

Every configuration the search evaluates is kept, with its accuracy and cost, in
:attr:`OptimizeResult.history` (an :class:`Evaluation` each; a configuration met twice is
evaluated once): the points of the optimiser's Pareto plot, on which the result is the chosen
point.
"""

import dataclasses
import math

import numpy as np

import pipelines
from emdfx_base.clip import check_clip
from emdfx_base.errors import InputError, ParameterError

from . import metrics
from .metrics import width_sum
from .sweep import DEFAULT_SYNTH_SIZE

__all__ = ["OptimizeResult", "Evaluation", "SynthOptions", "OBJECTIVES", "optimize", "evaluate", "evaluate_full", "cost",
           "width_sum", "lut_cost", "DSP_LUT4_WEIGHT", "DEFAULT_DEVICE", "DEFAULT_SYNTH_SIZE", "history_rows",
           "write_history"]

OBJECTIVES = ("bits", "luts")
#: LUT4 one DSP block counts for in the "luts" objective.
DSP_LUT4_WEIGHT = 100
#: Device the "luts" objective synthesises for by default (frame size: the sweep's
#: ``DEFAULT_SYNTH_SIZE``).
DEFAULT_DEVICE = "ecp5-25k"


@dataclasses.dataclass(frozen=True)
class SynthOptions:
    """How the ``"luts"`` objective synthesises a candidate (:func:`lut_cost`).

    Attributes
    ----------
    device : str
        Device key of :data:`fpga.synth.DEVICES`.
    size : (int, int)
        Frame ``(width, height)`` synthesised.
    dsp_weight : float
        LUT4 one DSP block counts for.
    cache_dir : path or None
        Folder of the on-disk synthesis cache (None: in memory only).
    """

    device: str = DEFAULT_DEVICE
    size: tuple = DEFAULT_SYNTH_SIZE
    dsp_weight: float = DSP_LUT4_WEIGHT
    cache_dir: object = None

    def check(self):
        """Refuse an unknown device, a negative DSP weight or a bad frame size (ParameterError)."""
        from fpga.synth import DEVICES
        if self.device not in DEVICES:
            raise ParameterError(f"device {self.device!r}: expected one of {', '.join(DEVICES)}")
        w = self.dsp_weight
        if isinstance(w, bool) or not isinstance(w, (int, float)) or not w >= 0:
            raise ParameterError(f"dsp_weight must be a number >= 0, got {w!r}")
        size = self.size
        if len(tuple(size)) != 2 or not all(isinstance(v, (int, np.integer)) and v >= 2 for v in size):
            raise ParameterError(f"synth_size must be (width, height), both integers >= 2; got {size!r}")

    def lut_cost(self, config):
        """:func:`lut_cost` of ``config`` with these options."""
        return lut_cost(config, device=self.device, size=tuple(self.size), dsp_weight=self.dsp_weight,
                        cache_dir=self.cache_dir)


@dataclasses.dataclass(frozen=True)
class Evaluation:
    """One configuration the search evaluated.

    Attributes
    ----------
    config : PixelEMDConfig or ESTMDConfig
    sqnr_db : dict of str -> float
        SQNR per budget output.
    mask_identical : bool or None
        pixelEMD: the hysteresis mask equals the golden one; ESTMD None.
    hit_rate : float or None
        With a track (ESTMD), else None.
    memory_bits_per_pixel, width_sum : int
    meets : bool
        It meets every bound of the search.
    """

    config: object
    sqnr_db: dict
    mask_identical: object
    hit_rate: object
    memory_bits_per_pixel: int
    width_sum: int
    meets: bool = False

    @property
    def min_sqnr_db(self):
        """The worst SQNR over the budget outputs."""
        return min(self.sqnr_db.values())


@dataclasses.dataclass(frozen=True)
class OptimizeResult:
    """Outcome of :func:`optimize`.

    Attributes
    ----------
    config, start : PixelEMDConfig or ESTMDConfig
        The optimised configuration and the one the search started from.
    sqnr_db, start_sqnr_db : dict of str -> float
        SQNR per budget output of ``config`` / ``start`` on the clip.
    mask_identical : bool or None
        pixelEMD: the optimised mask equals the golden one (always true for a result); ESTMD None.
    memory_bits_per_pixel, start_memory_bits_per_pixel : int
    width_sum, start_width_sum : int
        Sum of the word widths of every stage.
    min_sqnr_db : float or None
        The SQNR bound (None: none).
    objective : str
    evaluations : int
        Integer-model runs the search made.
    passes : int
        Passes over the stages (the last one changed nothing).
    synth, start_synth : dict or None
        Objective ``"luts"``: ``{"lut4", "ff", "dsp", "bram", "external_stores", "lut_cost"}`` of
        ``config`` / ``start`` (``lut_cost = lut4 + dsp_weight * dsp``); None for ``"bits"``.
    syntheses : int
        Distinct configurations whose synthesis the search used (``"luts"``; cached ones included).
    min_hit_rate : float or None
        The hit-rate bound (None: none).
    hit_rate, start_hit_rate, golden_hit_rate : float or None
        Hit rate of ``config`` / ``start`` / the golden model on the track (None without one).
    history : tuple of Evaluation
        Every configuration evaluated, the start first.
    synth_history : dict
        ``config.to_toml()`` -> synthesis result (:func:`lut_cost`) of every configuration
        synthesised (``"luts"``).
    """

    config: object
    start: object
    sqnr_db: dict
    start_sqnr_db: dict
    mask_identical: object
    memory_bits_per_pixel: int
    start_memory_bits_per_pixel: int
    width_sum: int
    start_width_sum: int
    min_sqnr_db: float
    objective: str
    evaluations: int
    passes: int
    synth: dict = None
    start_synth: dict = None
    syntheses: int = 0
    min_hit_rate: object = None
    hit_rate: object = None
    start_hit_rate: object = None
    golden_hit_rate: object = None
    history: tuple = ()
    synth_history: dict = dataclasses.field(default_factory=dict)

    def stage_rows(self):
        """Per stage: ``{"stage", "default", "optimised", "default_width", "width"}`` (labels, widths)."""
        return [{"stage": s, "default": self.start.formats[s].label(), "optimised": self.config.formats[s].label(),
                 "default_width": self.start.formats[s].width, "width": self.config.formats[s].width}
                for s in self.config.STAGES]


def lut_cost(config, *, device=DEFAULT_DEVICE, size=DEFAULT_SYNTH_SIZE, dsp_weight=DSP_LUT4_WEIGHT,
             cache_dir=None):
    """Synthesised ``{"lut4", "ff", "dsp", "bram", "external_stores", "lut_cost"}`` of ``config``.

    ``lut_cost = lut4 + dsp_weight * dsp``; synthesis is cached
    (:func:`fpga.synth.synthesize_cached`).
    """
    from fpga import synth
    r = synth.synthesize_cached(config.PIPELINE, config, size[0], size[1], device, cache_dir=cache_dir)
    out = {k: int(r[k]) for k in ("lut4", "ff", "dsp", "bram")}
    out["external_stores"] = bool(r["external_stores"])
    out["lut_cost"] = out["lut4"] + dsp_weight * out["dsp"]
    return out


def cost(config, objective="bits", **synth_options):
    """The objective as a tuple to minimise.

    ``"bits"``: ``(memory bits per pixel, width sum)``; ``"luts"``: ``(LUT4 + dsp_weight * DSP,
    memory bits per pixel, width sum)``, synthesising ``config`` (``synth_options``: those of
    :func:`lut_cost`).

    Raises
    ------
    ParameterError
        For an unknown objective.
    """
    if objective not in OBJECTIVES:
        raise ParameterError(f"objective must be one of {', '.join(OBJECTIVES)}; got {objective!r}")
    bits = (metrics.memory_bits_per_pixel(config), width_sum(config))
    if objective == "bits":
        return bits
    return (lut_cost(config, **synth_options)["lut_cost"],) + bits


def evaluate(pipeline, config, frames, gold):
    """SQNR per budget output and mask agreement of ``config``; ``None`` when the model refuses it.

    Parameters
    ----------
    gold : golden result of ``frames`` with ``config.params``.

    Returns
    -------
    (dict of str -> float, bool or None) or None
    """
    ev = evaluate_full(pipeline, config, frames, gold)
    return None if ev is None else (ev.sqnr_db, ev.mask_identical)


def evaluate_full(pipeline, config, frames, gold, *, track=None, radius=metrics.SPEC_RADIUS,
                  norm=metrics.SPEC_NORM, warmup=10):
    """:func:`evaluate`, and the hit rate on ``track`` (ESTMD), as an :class:`Evaluation`.

    ``meets`` is left False (the bounds are the caller's). None when the model refuses ``config``.
    """
    p = pipelines.get(pipeline)
    try:
        result = p.int_model(frames, config)
    except (ParameterError, InputError):
        return None
    view = result.to_float()
    sq = {name: metrics.sqnr_db(np.asarray(getattr(gold, name), dtype=np.float64),
                                np.asarray(getattr(view, name), dtype=np.float64))
          for name in p.budget_outputs}
    mask = None
    if p.name == pipelines.PIXEL_EMD.name:
        mask = bool(np.array_equal(np.asarray(gold.mask), np.asarray(result.mask)))
    hit = None
    if track is not None and p.name == pipelines.ESTMD.name:
        hit = metrics.hit_rate(view.output, track, radius=radius, warmup=warmup,
                               subsample=config.params.subsample, norm=norm)
    return Evaluation(config, sq, mask, hit, metrics.memory_bits_per_pixel(config), width_sum(config))


def _meets(ev, min_sqnr_db, min_hit_rate=None):
    if ev is None:
        return False
    sq, mask, hit = ev.sqnr_db, ev.mask_identical, ev.hit_rate
    if mask is False:
        return False
    if min_sqnr_db is not None and not all(v >= min_sqnr_db for v in sq.values()):
        return False
    return min_hit_rate is None or (hit is not None and hit >= min_hit_rate)


def _narrowed(config, stage, **changes):
    """``config`` with one stage changed, or None when the config class refuses it."""
    try:
        return config.replace_format(stage, **changes)
    except ParameterError:
        return None


def _stage_order(config, objective):
    """Stages, heaviest first: objective saved by one fraction bit less, then pipeline order."""
    here = cost(config, objective)
    saved = {}
    for s in config.STAGES:
        f = config.formats[s]
        c = _narrowed(config, s, frac_bits=f.frac_bits - 1) if f.frac_bits > 0 else None
        saved[s] = (0, 0) if c is None else tuple(a - b for a, b in zip(here, cost(c, objective)))
    return sorted(config.STAGES, key=lambda s: tuple(-v for v in saved[s]))


def optimize(pipeline, frames, min_sqnr_db=None, *, start=None, objective="bits", golden_result=None, bisect=True,
             max_passes=50, stages=None, synth_options=None, min_hit_rate=None, track=None,
             radius=metrics.SPEC_RADIUS, norm=metrics.SPEC_NORM, warmup=10, progress=None):
    """Narrowest configuration (greedy, per stage) meeting an SQNR budget on one clip.

    Parameters
    ----------
    pipeline : {"pixel-emd", "estmd"}
    frames : ndarray of uint8, shape (T, H, W)
    min_sqnr_db : float or None
        Least SQNR in dB every output of the pipeline's ``budget_outputs`` must keep (None: no
        SQNR bound; then ``min_hit_rate`` is required).
    start : PixelEMDConfig or ESTMDConfig, optional
        Starting point (default: the default formats).
    objective : {"bits", "luts"}
        See :func:`cost` and the module docstring.
    golden_result : golden result, optional
        Of ``frames`` with ``start.params``; computed when not given.
    bisect : bool
        Lower fraction bits by bisection first (fewer runs); False steps one bit at a time only.
    max_passes : int
        Safety bound on passes over the stages.
    stages : sequence of str, optional
        Only narrow these stages (default: all).
    synth_options : SynthOptions, optional
        Objective ``"luts"``: the device, frame size, DSP weight and cache folder of the
        syntheses (default: ``SynthOptions()``).
    min_hit_rate : float, optional
        ESTMD: least hit rate (fraction of scored frames, 0 to 1) on ``track``.
    track : array_like (T, 2), optional
        True target centre per frame in input pixels (NaN: not scored); needed by ``min_hit_rate``
        and, when given, reported.
    radius, norm, warmup : see :func:`studies.metrics.hit_rate`
        SPEC's rule by default (Euclidean, 3 px); the real clips' truth tracks use box, 6 px.
    progress : callable, optional
        ``progress(line)`` after each stage of each pass (``emdfx optimize`` prints it on stderr).

    Returns
    -------
    OptimizeResult

    Raises
    ------
    ParameterError
        Unknown pipeline, objective, stage or device, a non-finite budget, or a starting
        configuration that misses the budget already (the message names the output).
    """
    p = pipelines.get(pipeline)
    start = _check_start(p, start)
    synth_options = SynthOptions() if synth_options is None else synth_options
    stages = _check_options(p, start, objective, stages, min_sqnr_db, synth_options, min_hit_rate)
    frames = check_clip(frames, allow_float=False)
    track = _check_track(p, frames, track, min_hit_rate)
    gold = golden_result if golden_result is not None else p.golden_model(frames, start.params)
    scoring = {"track": track, "radius": radius, "norm": norm, "warmup": warmup}
    golden_hit = None
    if track is not None:
        golden_hit = metrics.hit_rate(np.asarray(gold.output), track, subsample=start.params.subsample, **{
            k: v for k, v in scoring.items() if k != "track"})

    history = {}   # to_toml() -> Evaluation (None: refused), in evaluation order

    def run(cfg):
        key = cfg.to_toml()
        if key not in history:
            ev = evaluate_full(pipeline, cfg, frames, gold, **scoring)
            history[key] = None if ev is None else dataclasses.replace(
                ev, meets=_meets(ev, min_sqnr_db, min_hit_rate))
        return history[key]

    def ok(cfg):
        ev = run(cfg)
        return ev is not None and ev.meets

    start_ev = run(start)
    _check_reachable(start_ev, min_sqnr_db, min_hit_rate, golden_hit)

    synthesised = {}

    def synth_of(cfg):
        key = cfg.to_toml()
        if key not in synthesised:
            synthesised[key] = synth_options.lut_cost(cfg)
        return synthesised[key]

    def better(trial, current):
        if objective == "bits":
            return True   # narrower never costs more memory or width
        return (synth_of(trial)["lut_cost"],) + cost(trial, "bits") < \
            (synth_of(current)["lut_cost"],) + cost(current, "bits")

    start_synth = synth_of(start) if objective == "luts" else None
    config = start
    # "luts" visits stages in the "bits" order too: ranking by LUTs would need a synthesis per stage.
    order = [s for s in _stage_order(start, "bits") if stages is None or s in stages]
    passes = 0
    while passes < max_passes:
        passes += 1
        changed = False
        for stage in order:
            current = config
            config = _narrow_stage(config, stage, ok, bisect)
            # Keep the stage's narrowing only if it lowers the objective ("luts": synthesised).
            if config != current and not better(config, current):
                config = current
            changed = changed or config != current
            if progress is not None:
                progress(f"optimize: pass {passes}, stage {stage}: {current.formats[stage].label()} -> "
                         f"{config.formats[stage].label()} ({len(history)} runs so far)")
        if not changed:
            break

    end = run(config)
    return OptimizeResult(
        config=config, start=start, sqnr_db=end.sqnr_db, start_sqnr_db=start_ev.sqnr_db,
        mask_identical=end.mask_identical,
        memory_bits_per_pixel=end.memory_bits_per_pixel,
        start_memory_bits_per_pixel=start_ev.memory_bits_per_pixel,
        width_sum=end.width_sum, start_width_sum=start_ev.width_sum,
        min_sqnr_db=None if min_sqnr_db is None else float(min_sqnr_db),
        objective=objective, evaluations=len(history), passes=passes,
        synth=synth_of(config) if objective == "luts" else None, start_synth=start_synth,
        syntheses=len(synthesised), min_hit_rate=None if min_hit_rate is None else float(min_hit_rate),
        hit_rate=end.hit_rate, start_hit_rate=start_ev.hit_rate, golden_hit_rate=golden_hit,
        history=tuple(ev for ev in history.values() if ev is not None), synth_history=dict(synthesised))


def _check_start(p, start):
    """``start``, or the default config of pipeline ``p`` when None."""
    cls = p.config_class
    if start is None:
        return cls.default()
    if not isinstance(start, cls):
        raise ParameterError(f"start must be a {cls.__name__}, got {type(start).__name__}")
    return start


def _check_options(p, start, objective, stages, min_sqnr_db, synth_options, min_hit_rate=None):
    """Refuse bad options of :func:`optimize` before any model run; returns ``stages`` as a tuple."""
    if objective not in OBJECTIVES:
        raise ParameterError(f"objective must be one of {', '.join(OBJECTIVES)}; got {objective!r}")
    if min_sqnr_db is None and min_hit_rate is None:
        raise ParameterError("give a budget: min_sqnr_db, min_hit_rate or both")
    if stages is not None:
        stages = tuple(stages)
        unknown = [s for s in stages if s not in start.STAGES]
        if unknown or not stages:
            raise ParameterError(f"stages: unknown {', '.join(map(repr, unknown)) or '(none given)'}; stages of "
                                 f"{p.name}: {', '.join(start.STAGES)}")
    if objective == "luts":
        if not isinstance(synth_options, SynthOptions):
            raise ParameterError(f"synth_options must be a SynthOptions, got {type(synth_options).__name__}")
        synth_options.check()
    if min_sqnr_db is not None and (
            isinstance(min_sqnr_db, bool) or not isinstance(min_sqnr_db, (int, float, np.integer, np.floating))
            or not math.isfinite(min_sqnr_db)):
        raise ParameterError(f"min_sqnr_db must be a finite number of dB, got {min_sqnr_db!r}")
    return stages


def _check_track(p, frames, track, min_hit_rate):
    """The track as a float (T, 2) array (or None); checks ``min_hit_rate`` against it."""
    if min_hit_rate is not None:
        if p.name != pipelines.ESTMD.name:
            raise ParameterError(f"min_hit_rate applies to the {pipelines.ESTMD.name} only")
        if isinstance(min_hit_rate, bool) or not isinstance(min_hit_rate, (int, float, np.integer, np.floating)) \
                or not 0.0 <= min_hit_rate <= 1.0:
            raise ParameterError(f"min_hit_rate must be a fraction of frames in [0, 1], got {min_hit_rate!r}")
        if track is None:
            raise ParameterError("min_hit_rate needs a target track (track=...)")
    if track is None:
        return None
    track = np.asarray(track, dtype=np.float64)
    if track.shape != (frames.shape[0], 2):
        raise InputError(f"track must have shape ({frames.shape[0]}, 2), got {track.shape}")
    return track


def _check_reachable(start_ev, min_sqnr_db, min_hit_rate=None, golden_hit=None):
    """Refuse a budget the starting configuration misses already, naming the output or the hit rate."""
    if _meets(start_ev, min_sqnr_db, min_hit_rate):
        return
    if start_ev is None:
        raise ParameterError("the integer model refuses the starting configuration")
    if start_ev.mask_identical is False:
        raise ParameterError("budget not reachable: the starting configuration's hysteresis mask already "
                             "differs from the golden model's")
    sq = start_ev.sqnr_db
    if min_sqnr_db is not None and not all(v >= min_sqnr_db for v in sq.values()):
        worst = min(sq, key=sq.get)
        raise ParameterError(f"budget of {float(min_sqnr_db):g} dB not reachable: the starting configuration "
                             f"reaches only {sq[worst]:.2f} dB on output {worst!r}; narrowing cannot add accuracy")
    golden = "" if golden_hit is None else f" (the golden model: {golden_hit:.3f})"
    raise ParameterError(f"hit rate of {float(min_hit_rate):g} not reachable: the starting configuration finds the "
                         f"target in {start_ev.hit_rate:.3f} of the scored frames{golden}; narrowing the formats "
                         "will not make the detector better: change the model's parameters")


def _narrow_stage(config, stage, ok, bisect):
    """``config`` with ``stage`` as narrow as ``ok(config)`` allows: fraction bits first, then integer bits."""
    # Fraction bits: bisection for the lowest value that still meets the budget.
    f = config.formats[stage].frac_bits
    lo, hi = 0, f  # hi is known good
    if not bisect:
        lo = max(0, f - 1)
    while lo < hi:
        mid = (lo + hi) // 2
        cand = _narrowed(config, stage, frac_bits=mid)
        if cand is not None and ok(cand):
            hi = mid
        else:
            lo = mid + 1
    if hi < f:
        config = _narrowed(config, stage, frac_bits=hi)
    # Integer bits: one at a time, until the config refuses (range) or the budget breaks.
    while config.formats[stage].int_bits > 0:
        cand = _narrowed(config, stage, int_bits=config.formats[stage].int_bits - 1)
        if cand is None or not ok(cand):
            break
        config = cand
    return config


# --------------------------------------------------------------------------------------------
# What the search saw: the table of evaluations and the Pareto pictures


def _accuracy(result):
    """``(name, label, value of an Evaluation)``: the hit rate when the search had a hit-rate bound
    (or a track without an SQNR bound), else the worst budget SQNR."""
    if result.min_hit_rate is not None or (result.min_sqnr_db is None and result.hit_rate is not None):
        return "hit_rate", "hit rate (fraction of frames)", lambda ev: ev.hit_rate
    return "min_sqnr_db", "worst SQNR of the budget outputs (dB)", lambda ev: ev.min_sqnr_db


def _budget(result):
    parts = [] if result.min_hit_rate is None else [f"hit rate >= {result.min_hit_rate:g}"]
    if result.min_sqnr_db is not None:
        parts.append(f"SQNR >= {result.min_sqnr_db:g} dB")
    return " and ".join(parts)


def history_rows(result):
    """One dict per :attr:`OptimizeResult.history` entry: ``label`` (``#k``, the start ``#0``), its
    accuracy, costs, whether it meets the budget, is the result, and its formats."""
    rows = []
    for k, ev in enumerate(result.history):
        row = {"label": f"#{k}", "start": ev.config == result.start, "chosen": ev.config == result.config,
               "meets": ev.meets, "hit_rate": ev.hit_rate}
        row.update({f"sqnr_db_{o}": v for o, v in ev.sqnr_db.items()})
        row["min_sqnr_db"] = ev.min_sqnr_db
        row.update(memory_bits_per_pixel=ev.memory_bits_per_pixel, width_sum=ev.width_sum)
        syn = result.synth_history.get(ev.config.to_toml())
        row["lut_cost"] = None if syn is None else syn["lut_cost"]
        row["formats"] = " ".join(f"{s}={f.label()}" for s, f in ev.config.formats.items())
        rows.append(row)
    return rows


def write_history(result, folder):
    """Write ``evaluations.csv`` and one ``pareto_<cost>.png`` per cost into ``folder`` (each file atomic).

    Costs: ``memory_bits_per_pixel`` and ``width_sum``, and ``lut_cost`` (LUT4 + weight x DSP)
    for objective ``"luts"`` (the synthesised configurations only). Accuracy: the hit rate with a
    hit-rate bound, else the worst budget SQNR. Every evaluated configuration is a grey point,
    the Pareto front red, the result a star labelled ``chosen: #k (optimised)``, the bound a dashed
    line.

    Returns
    -------
    dict
        ``{"files": {name: path}, "fronts": {cost: [labels]}, "chosen": {cost: (x, y)}}``.
    """
    import csv
    import os

    from emdfx_base.atomic import atomic_write

    from . import plots

    rows = history_rows(result)
    name, acc_label, _ = _accuracy(result)
    files, fronts, chosen = {}, {}, {}
    cols = list(rows[0]) if rows else []
    path = os.path.join(folder, "evaluations.csv")
    with atomic_write(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=cols, lineterminator="\n")
        w.writeheader()
        for r in rows:
            w.writerow({c: ("" if r[c] is None else r[c]) for c in cols})
    files["evaluations.csv"] = path
    bound = result.min_hit_rate if name == "hit_rate" else result.min_sqnr_db
    line = None if bound is None else (
        bound, f"required: hit rate >= {bound:g}" if name == "hit_rate" else f"required: worst SQNR >= {bound:g} dB")
    labels = {"memory_bits_per_pixel": "frame store (bits per pixel)", "width_sum": "sum of word widths (bits)",
              "lut_cost": "LUT4 + dsp_weight x DSP (synthesis)"}
    for cost_col in ("memory_bits_per_pixel", "width_sum", "lut_cost"):
        use = [r for r in rows if r[cost_col] is not None]
        pts = [(r["label"] + (" (optimised)" if r["chosen"] else " (start)" if r["start"] else ""), r[cost_col],
                r[name]) for r in use]
        if not pts:
            continue
        idx = next((i for i, p in enumerate(pts) if p[0].endswith("(optimised)")), None)
        fig, info = plots.pareto_figure(
            pts, labels[cost_col], acc_label, chosen=idx, requirement=line, feasible=[r["meets"] for r in use],
            title=f"optimize ({result.objective}): {len(pts)} configurations evaluated\nbudget: {_budget(result)}")
        png = os.path.join(folder, f"pareto_{cost_col}.png")
        with atomic_write(png, "wb") as fh:
            fig.savefig(fh, format="png")
        files[f"pareto_{cost_col}.png"] = png
        fronts[cost_col], chosen[cost_col] = info["front"], info["chosen"]
    return {"files": files, "fronts": fronts, "chosen": chosen}
