"""The one place that maps ``(pipeline, model)`` to a function, for every command.

:func:`run_model` builds the parameters (preset, then a TOML config, then the frame rate), runs
the model and returns plain arrays and a JSON-able info dict, so ``run``, ``demo`` and later
commands never import a model directly.

Models:

- ``"golden"``: :func:`golden.pixel_emd` / :func:`golden.estmd`; the arrays are the SPEC
  attributes in float64.
- ``"fixed"``: :func:`fixedpoint.pixel_emd` / :func:`fixedpoint.estmd`; the arrays are the float
  view in golden units under the SPEC names (so pictures and comparisons work unchanged) plus the
  integer words as ``<name>_int``; ``info["overflow"]`` is the per-stage overflow count.

The TOML ``--config`` file has the layout of ``fixedpoint``'s ``to_toml()``: an optional
``pipeline = "pixel-emd" | "estmd"`` and a ``[params]`` table with fields of
:class:`golden.PixelEMDParams` / :class:`golden.ESTMDParams` (top-level keys are taken as the
parameters when there is no ``[params]`` table). The golden model ignores ``[formats]``; the fixed
model reads the whole file with ``.from_toml()``.

Frame-rate precedence: ``fps`` (``--fps``), then the config's ``fps``, then ``clip_fps`` (the
video's own), then the parameter default; ``info["fps_source"]`` says which one won.
"""

import dataclasses
import math
import time
import tomllib

import pipelines
from emdfx_base.errors import InputError, ParameterError

__all__ = ["PIPELINES", "MODELS", "PRESETS", "SPEC_ATTRIBUTES", "golden_params", "run_model"]

PIPELINES = pipelines.NAMES
MODELS = ("golden", "fixed")
#: Every preset of any pipeline (``--preset`` choices; :func:`golden_params` checks the pipeline's own).
PRESETS = tuple(dict.fromkeys(name for p in pipelines.PIPELINES.values() for name in p.presets))

#: The attributes SPEC section 7 names, per pipeline, in the order they are saved.
SPEC_ATTRIBUTES = {name: p.outputs for name, p in pipelines.PIPELINES.items()}


def _check_choice(what, value, options):
    if value not in options:
        raise ParameterError(f"{what} must be one of {', '.join(options)}; got {value!r}")


def load_config(path, pipeline):
    """The ``[params]`` table of a TOML config as a dict (see the module docstring)."""
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except FileNotFoundError:
        raise InputError(f"--config {path}: no such file") from None
    except OSError as exc:
        raise InputError(f"--config {path}: cannot read ({exc.strerror or exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"--config {path}: not valid TOML ({exc})") from None
    declared = data.get("pipeline", pipeline)
    if declared != pipeline:
        raise ParameterError(f"--config {path}: the file is for pipeline {declared!r}, not {pipeline!r}")
    if "params" in data:
        params = data["params"]
        if not isinstance(params, dict):
            raise ParameterError(f"--config {path}: [params] must be a table")
    else:
        params = {k: v for k, v in data.items() if k != "pipeline" and not isinstance(v, dict)}
    return dict(params)


def golden_params(pipeline, *, preset=None, config_path=None, fps=None, clip_fps=None):
    """Build the golden parameter object; returns ``(params, fps_source)``.

    Raises
    ------
    ParameterError
        For an unknown pipeline or preset, a preset given to the ESTMD, an unknown config key, or
        any value the parameter class refuses.
    """
    _check_choice("pipeline", pipeline, PIPELINES)
    cls = pipelines.get(pipeline).params_class
    fields = {f.name for f in dataclasses.fields(cls)}
    kwargs = load_config(config_path, pipeline) if config_path else {}
    unknown = sorted(set(kwargs) - fields)
    if unknown:
        raise ParameterError(
            f"--config {config_path}: unknown {pipeline} parameter(s) {', '.join(unknown)}; "
            f"valid: {', '.join(sorted(fields))}")
    if preset is not None:
        presets = pipelines.get(pipeline).presets
        if not presets:
            with_presets = ", ".join(n for n, p in pipelines.PIPELINES.items() if p.presets)
            raise ParameterError(f"--preset applies to {with_presets} only (the {pipeline} has one parameter set)")
        _check_choice("--preset", preset, presets)
        kwargs["preset"] = preset
    if fps is not None:
        source = "--fps"
    elif "fps" in kwargs:
        source = "config"
    elif clip_fps is not None:
        source = "video"
    else:
        source = "default"
    chosen = fps if fps is not None else kwargs.get("fps", clip_fps)
    if chosen is not None:
        if not (isinstance(chosen, (int, float)) and math.isfinite(chosen) and chosen > 0):
            raise ParameterError(f"fps must be a positive number of frames per second, got {chosen!r}")
        kwargs["fps"] = float(chosen)
    try:
        params = cls(**kwargs)
    except TypeError as exc:  # a wrongly typed value the dataclass cannot take
        raise ParameterError(f"{pipeline} parameters: {exc}") from None
    return params, source


def integer_config(pipeline, path=None, params=None):
    """The integer-model config of ``pipeline``: the TOML file at ``path``, else the default
    formats (for ``params`` when given). The one place the CLI turns ``--config`` into a config."""
    cls = pipelines.get(pipeline).config_class
    return cls.default(params) if not path else cls.from_toml(str(path))


def _fixed_config(pipeline, params, config_path, preset, fps_source):
    """The integer model's config: the TOML file's, else the default formats for ``params``."""
    if not config_path:
        return integer_config(pipeline, None, params)
    config = integer_config(pipeline, config_path)
    if preset is not None and config.params.preset != preset:
        raise ParameterError(f"--preset {preset} disagrees with --config {config_path} "
                             f"(its preset is {config.params.preset!r})")
    if fps_source in ("--fps", "video") and config.params.fps != params.fps:
        config = config.replace_params(fps=params.fps)
    return config


def run_model(pipeline, model, frames, *, preset=None, config_path=None, fps=None, clip_fps=None):
    """Run one model on a uint8 ``(T, H, W)`` clip.

    Parameters
    ----------
    pipeline : {"pixel-emd", "estmd"}
    model : {"golden", "fixed"}
    frames : ndarray of uint8, shape (T, H, W)
    preset : {"streaming", "thesis"}, optional
        pixelEMD only; default the parameter class's (``"streaming"``).
    config_path : str, optional
        TOML configuration (see the module docstring).
    fps : float, optional
        Explicit frame rate (``--fps``); wins over everything.
    clip_fps : float, optional
        The clip's own frame rate, used when neither ``fps`` nor the config sets one.

    Returns
    -------
    arrays : dict of str -> ndarray
        SPEC attributes (float64, golden units); for ``"fixed"`` also ``<name>_int``.
    info : dict
        JSON-able: pipeline, model, params, fps, fps_source, seconds, and for ``"fixed"`` the
        overflow counts and the stage formats.
    """
    _check_choice("pipeline", pipeline, PIPELINES)
    _check_choice("--model", model, MODELS)
    params, fps_source = golden_params(pipeline, preset=preset, config_path=config_path, fps=fps,
                                       clip_fps=clip_fps)
    info = {"pipeline": pipeline, "model": model, "config": str(config_path) if config_path else None}
    start = time.perf_counter()
    if model == "golden":
        result = pipelines.get(pipeline).golden_model(frames, params)
        arrays = {name: getattr(result, name) for name in SPEC_ATTRIBUTES[pipeline]}
    else:
        config = _fixed_config(pipeline, params, config_path, preset, fps_source)
        params = config.params
        result = pipelines.get(pipeline).int_model(frames, config)
        view = result.to_float()
        arrays = {}
        for name in SPEC_ATTRIBUTES[pipeline]:
            arrays[name] = getattr(view, name)
            arrays[f"{name}_int"] = getattr(result, name)
        info["overflow"] = {k: int(v) for k, v in result.overflow.items()}
        info["formats"] = {k: (f.label() if f is not None else None) for k, f in result.formats.items()}
    info["seconds"] = time.perf_counter() - start
    info["params"] = _jsonable(dataclasses.asdict(params))
    info["fps"] = params.fps
    info["fps_source"] = fps_source
    return arrays, info


def _jsonable(d):
    return {k: (v if isinstance(v, (bool, int, float, str)) or v is None else repr(v)) for k, v in d.items()}
