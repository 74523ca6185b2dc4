"""The result of an integer model run: integer arrays, their formats, and the overflow report."""

from types import MappingProxyType, SimpleNamespace

import numpy as np

from emdfx_base.errors import ParameterError

__all__ = ["IntResult", "select_outputs"]


def select_outputs(outputs, known, model):
    """The names of ``outputs`` (None: all of ``known``; a str: one name) in ``known``'s order.

    Raises :class:`ParameterError` naming ``model`` for an unknown name or an empty selection.
    """
    if outputs is None:
        return tuple(known)
    outputs = (outputs,) if isinstance(outputs, str) else tuple(outputs)
    unknown = [n for n in outputs if n not in known]
    if unknown:
        raise ParameterError(f"outputs: unknown {model} output(s) {', '.join(map(repr, unknown))}; "
                             f"choose from {', '.join(known)}")
    if not outputs:
        raise ParameterError("outputs: name at least one")
    return tuple(n for n in known if n in outputs)


class IntResult:
    """Integer outputs of ``fixedpoint.pixel_emd`` or ``fixedpoint.estmd``.

    Attributes
    ----------
    <name> : int64 ndarray
        One attribute per output, under the golden model's names (``mask, hx, ..., d`` or
        ``photoreceptor, lmc, ..., output``).
    formats : mapping
        Output name -> :class:`~fixedpoint.formats.Format` of its words (``None`` for the mask).
    overflow : mapping
        Stage name -> number of samples saturated or wrapped in that stage (0 when none).
    config : PixelEMDConfig or ESTMDConfig
        The configuration that produced it.
    """

    def __init__(self, arrays, formats, overflow, config):
        self._arrays = dict(arrays)
        self.formats = MappingProxyType(dict(formats))
        self.overflow = MappingProxyType({k: int(v) for k, v in overflow.items()})
        self.config = config
        for name, value in self._arrays.items():
            setattr(self, name, value)

    @property
    def names(self):
        return tuple(self._arrays)

    def arrays(self):
        """Dict of the integer arrays."""
        return dict(self._arrays)

    def to_float(self):
        """Float64 view in golden units (stage gains and units divided out), same attribute names."""
        view = {}
        for name, words in self._arrays.items():
            fmt = self.formats.get(name)
            view[name] = words.astype(np.float64) if fmt is None else fmt.to_float(words)
        ns = SimpleNamespace(**view)
        ns.arrays = lambda: dict(view)
        return ns

    @property
    def total_overflow(self):
        return sum(self.overflow.values())

    def overflow_report(self):
        """One line per stage that overflowed (empty string when none did)."""
        lines = []
        for stage, n in self.overflow.items():
            if n:
                fmt = self.config.formats[stage]
                lines.append(f"{stage}: {n} samples {'wrapped' if fmt.wrap else 'saturated'} ({fmt.describe()})")
        return "\n".join(lines)
