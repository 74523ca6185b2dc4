"""The bit-exact integer models: the arithmetic the hardware does, in numba kernels.

``pixel_emd(frames_u8, config)`` and ``estmd(frames_u8, config)`` take uint8 clips and a
:class:`PixelEMDConfig` / :class:`ESTMDConfig` (float parameters + one :class:`Format` per stage)
and return an :class:`IntResult`: integer arrays under the golden names, ``.to_float()`` in golden
units, ``.overflow`` per stage.
``PixelEMDStepper(config)`` / ``ESTMDStepper(config)`` run a long clip in chunks of frames with
the state carried (``.process(chunk)``, ``.flush()``), bit for bit the whole-clip results. ``docs/integer-model.md`` defines every stage exactly.
"""

from .config import Constant, ESTMDConfig, PixelEMDConfig
from .estmd import ESTMDStepper, estmd
from .formats import Format
from .pixel_emd import PixelEMDStepper, pixel_emd
from .result import IntResult

__all__ = ["Format", "Constant", "PixelEMDConfig", "ESTMDConfig", "IntResult", "pixel_emd", "estmd",
           "PixelEMDStepper", "ESTMDStepper"]
