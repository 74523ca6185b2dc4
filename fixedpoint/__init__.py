"""The bit-exact integer models: the arithmetic the hardware does, in numba kernels.

``pixel_emd(frames_u8, config)`` and ``estmd(frames_u8, config)`` take uint8 clips and a
:class:`PixelEMDConfig` / :class:`ESTMDConfig` (float parameters + one :class:`Format` per stage)
and return an :class:`IntResult`: integer arrays under the golden names, ``.to_float()`` in golden
units, ``.overflow`` per stage. ``docs/integer-model.md`` defines every stage exactly.
"""

from .config import Constant, ESTMDConfig, PixelEMDConfig
from .estmd import estmd
from .formats import Format
from .pixel_emd import pixel_emd
from .result import IntResult

__all__ = ["Format", "Constant", "PixelEMDConfig", "ESTMDConfig", "IntResult", "pixel_emd", "estmd"]
