"""The float golden models: the reference every other model is checked against.

``pixel_emd`` (Funni 2019, SPEC section 2) and ``estmd`` (Wang et al.'s layers with Wiederman's
adaptation, SPEC section 3), each with a frozen parameter dataclass and a stepper (``PixelEMDStepper``,
``ESTMDStepper``) that runs a long clip in chunks of frames with its state carried. Float64
throughout. Bad input raises :mod:`emdfx_base.errors`' ``InputError`` / ``ParameterError``.
"""

from .estmd import ESTMDParams, ESTMDResult, ESTMDStepper, estmd
from .pixel_emd import PixelEMDParams, PixelEMDResult, PixelEMDStepper, pixel_emd

__all__ = [
    "PixelEMDParams", "PixelEMDResult", "PixelEMDStepper", "pixel_emd",
    "ESTMDParams", "ESTMDResult", "ESTMDStepper", "estmd",
]
