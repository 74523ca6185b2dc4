"""Greedy word-length search under an accuracy budget, as MATLAB's ``fxpopt`` (SPEC section 6).

:func:`optimize` starts from a configuration (the default formats) and narrows one stage at a time
while the integer model still meets the budget on the clip:

- every output of :data:`BUDGET_OUTPUTS` keeps an SQNR against the golden model of at least
  ``min_sqnr_db`` (pixelEMD ``d, c, dh, dv``; ESTMD ``output``);
- the pixelEMD hysteresis mask stays identical to the golden one.

Per pass, stages are visited in cost order (the ones that weigh most in the objective first,
because the first stages narrowed use up the budget). For each stage the fraction bits are
lowered by bisection between 0 and the current value (every kept candidate is evaluated, so the
result meets the budget even where accuracy is not monotonic in the width), then the integer bits
one at a time; the config class refuses a format too narrow for its stage's known range
(:class:`golden.errors.ParameterError`), which ends the narrowing of that stage. Passes repeat
until no stage can lose a bit.

Objective ``"bits"`` ranks configurations by memory bits per pixel
(:func:`testvectors.metrics.memory_bits_per_pixel`), then by the sum of all word widths. Objective
``"luts"`` needs synthesis, which is not in the project yet: it raises a ParameterError.

A budget the starting configuration already misses raises a ParameterError naming the output and
its SQNR (rather than returning a configuration that does not meet the budget).
"""

import dataclasses
import math

import numpy as np

import fixedpoint
import golden
from golden.clip import check_clip
from golden.errors import InputError, ParameterError

from . import metrics

__all__ = ["OptimizeResult", "BUDGET_OUTPUTS", "OBJECTIVES", "PIPELINES", "optimize", "evaluate", "cost",
           "width_sum"]

PIPELINES = ("pixel-emd", "estmd")
OBJECTIVES = ("bits", "luts")
#: Outputs whose SQNR must meet the budget.
BUDGET_OUTPUTS = {"pixel-emd": ("d", "c", "dh", "dv"), "estmd": ("output",)}

_CONFIG_CLASS = {"pixel-emd": fixedpoint.PixelEMDConfig, "estmd": fixedpoint.ESTMDConfig}
_INT_MODEL = {"pixel-emd": fixedpoint.pixel_emd, "estmd": fixedpoint.estmd}
_GOLDEN_MODEL = {"pixel-emd": golden.pixel_emd, "estmd": golden.estmd}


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
    min_sqnr_db : float
    objective : str
    evaluations : int
        Integer-model runs the search made.
    passes : int
        Passes over the stages (the last one changed nothing).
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

    def stage_rows(self):
        """Per stage: ``{"stage", "default", "optimised", "default_width", "width"}`` (labels, widths)."""
        return [{"stage": s, "default": self.start.formats[s].label(), "optimised": self.config.formats[s].label(),
                 "default_width": self.start.formats[s].width, "width": self.config.formats[s].width}
                for s in self.config.STAGES]


def width_sum(config):
    """Sum of the word widths of every stage of ``config``."""
    return int(sum(f.width for f in config.formats.values()))


def cost(config, objective="bits"):
    """The objective as a tuple to minimise: ``(memory bits per pixel, width sum)`` for ``"bits"``.

    Raises
    ------
    ParameterError
        For ``"luts"`` (synthesis is not available yet) or an unknown objective.
    """
    if objective == "luts":
        raise ParameterError("objective 'luts' needs synthesis results (LUT counts), which are not available "
                             "in emdfx yet; use objective 'bits'")
    if objective != "bits":
        raise ParameterError(f"objective must be one of {', '.join(OBJECTIVES)}; got {objective!r}")
    return (metrics.memory_bits_per_pixel(config), width_sum(config))


def evaluate(pipeline, config, frames, gold):
    """SQNR per budget output and mask agreement of ``config``; ``None`` when the model refuses it.

    Parameters
    ----------
    gold : golden result of ``frames`` with ``config.params``.

    Returns
    -------
    (dict of str -> float, bool or None) or None
    """
    try:
        result = _INT_MODEL[pipeline](frames, config)
    except (ParameterError, InputError):
        return None
    view = result.to_float()
    sq = {name: metrics.sqnr_db(np.asarray(getattr(gold, name), dtype=np.float64),
                                np.asarray(getattr(view, name), dtype=np.float64))
          for name in BUDGET_OUTPUTS[pipeline]}
    mask = None
    if pipeline == "pixel-emd":
        mask = bool(np.array_equal(np.asarray(gold.mask), np.asarray(result.mask)))
    return sq, mask


def _meets(ev, min_sqnr_db):
    if ev is None:
        return False
    sq, mask = ev
    return mask is not False and all(v >= min_sqnr_db for v in sq.values())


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


def optimize(pipeline, frames, min_sqnr_db, *, start=None, objective="bits", golden_result=None, bisect=True,
             max_passes=50):
    """Narrowest configuration (greedy, per stage) meeting an SQNR budget on one clip.

    Parameters
    ----------
    pipeline : {"pixel-emd", "estmd"}
    frames : ndarray of uint8, shape (T, H, W)
    min_sqnr_db : float
        Least SQNR in dB every output of :data:`BUDGET_OUTPUTS` must keep.
    start : PixelEMDConfig or ESTMDConfig, optional
        Starting point (default: the default formats).
    objective : {"bits", "luts"}
        See :func:`cost`; ``"luts"`` raises.
    golden_result : golden result, optional
        Of ``frames`` with ``start.params``; computed when not given.
    bisect : bool
        Lower fraction bits by bisection first (fewer runs); False steps one bit at a time only.
    max_passes : int
        Safety bound on passes over the stages.

    Returns
    -------
    OptimizeResult

    Raises
    ------
    ParameterError
        Unknown pipeline or objective, ``"luts"``, a non-finite budget, or a starting
        configuration that misses the budget already (the message names the output).
    """
    if pipeline not in PIPELINES:
        raise ParameterError(f"pipeline must be one of {', '.join(PIPELINES)}; got {pipeline!r}")
    cls = _CONFIG_CLASS[pipeline]
    if start is None:
        start = cls.default()
    if not isinstance(start, cls):
        raise ParameterError(f"start must be a {cls.__name__}, got {type(start).__name__}")
    cost(start, objective)  # refuses "luts" and unknown objectives before any work
    if isinstance(min_sqnr_db, bool) or not isinstance(min_sqnr_db, (int, float, np.integer, np.floating)) \
            or not math.isfinite(min_sqnr_db):
        raise ParameterError(f"min_sqnr_db must be a finite number of dB, got {min_sqnr_db!r}")
    frames = check_clip(frames, allow_float=False)
    gold = golden_result if golden_result is not None else _GOLDEN_MODEL[pipeline](frames, start.params)

    n_eval = 0

    def ok(cfg):
        nonlocal n_eval
        n_eval += 1
        return _meets(evaluate(pipeline, cfg, frames, gold), min_sqnr_db)

    start_ev = evaluate(pipeline, start, frames, gold)
    n_eval += 1
    if not _meets(start_ev, min_sqnr_db):
        if start_ev is None:
            raise ParameterError("the integer model refuses the starting configuration")
        sq, mask = start_ev
        if mask is False:
            raise ParameterError("budget not reachable: the starting configuration's hysteresis mask already "
                                 "differs from the golden model's")
        worst = min(sq, key=sq.get)
        raise ParameterError(f"budget of {float(min_sqnr_db):g} dB not reachable: the starting configuration "
                             f"reaches only {sq[worst]:.2f} dB on output {worst!r}; narrowing cannot add accuracy")

    config = start
    order = _stage_order(start, objective)
    passes = 0
    while passes < max_passes:
        passes += 1
        changed = False
        for stage in order:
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
                changed = True
            # Integer bits: one at a time, until the config refuses (range) or the budget breaks.
            while config.formats[stage].int_bits > 0:
                cand = _narrowed(config, stage, int_bits=config.formats[stage].int_bits - 1)
                if cand is None or not ok(cand):
                    break
                config = cand
                changed = True
        if not changed:
            break

    sq, mask = evaluate(pipeline, config, frames, gold)
    return OptimizeResult(
        config=config, start=start, sqnr_db=sq, start_sqnr_db=start_ev[0], mask_identical=mask,
        memory_bits_per_pixel=metrics.memory_bits_per_pixel(config),
        start_memory_bits_per_pixel=metrics.memory_bits_per_pixel(start),
        width_sum=width_sum(config), start_width_sum=width_sum(start), min_sqnr_db=float(min_sqnr_db),
        objective=objective, evaluations=n_eval, passes=passes)
