"""The pipeline registry: every fact that differs between the pixelEMD and the ESTMD, once.

One frozen :class:`Pipeline` per motion detector names its golden model and parameter class, its
integer model and config class, its hardware top level, the outputs it saves and the ones the
studies compare, and the stimulus it is shown by default. Everything that takes a pipeline name
(the CLI, the vector export, the studies, the FPGA flow) looks it up here with :func:`get`;
adding a pipeline means adding one entry to :data:`PIPELINES`
(``tests/test_architecture.py`` checks that no other module spells a pipeline name).

Layer: above ``hdl`` (the hardware classes live there) and below everything that uses the
registry. The golden and integer models are imported at the top; the hardware is imported
when :attr:`Pipeline.hardware` is first read, so that commands which never build hardware do
not load Amaranth.
"""

import dataclasses

import fixedpoint
import golden
from emdfx_base.errors import ParameterError
from golden.pixel_emd import PRESETS as PIXEL_EMD_PRESETS

__all__ = ["Pipeline", "PIXEL_EMD", "ESTMD", "PIPELINES", "NAMES", "CONFIG_CLASSES", "get",
           "CombinedDesign", "PIXEL_EMD_AND_ESTMD", "DESIGNS", "DESIGN_NAMES", "get_design"]


@dataclasses.dataclass(frozen=True)
class Pipeline:
    """One motion detector in its three forms, and what the tools need to know about it.

    Attributes
    ----------
    name : str
        The command-line name (``emdfx run NAME``), also ``config_class.PIPELINE``.
    golden_model, params_class
        The float model ``(frames, params) -> result`` and its parameter dataclass.
    golden_stepper
        The float model over a clip in chunks of frames, state carried (``Stepper(params)``).
    int_model, config_class
        The bit-exact integer model ``(frames_u8, config) -> IntResult`` and its config class.
    int_stepper
        The integer model over a clip in chunks of frames (``Stepper(config)``).
    hardware_name : str
        The top-level class in :mod:`hdl` (see :attr:`hardware`).
    outputs : tuple of str
        The attributes SPEC section 7 names, in the order they are saved.
    sqnr_outputs : tuple of str
        Outputs the sweep compares by SQNR and max error.
    mi_outputs : tuple of str
        Main outputs: mutual information in the sweep; the first is the accuracy axis of the
        cost plots.
    budget_outputs : tuple of str
        Outputs whose SQNR the word-length search keeps above its budget.
    presets : tuple of str
        Named parameter sets of ``params_class`` (``--preset``); empty when there are none.
    default_stimulus : str
        The :mod:`testvectors.stimuli` clip the sweep and the optimiser use unless told otherwise.
    chunk_bytes_per_pixel : int
        Peak working memory of ``emdfx run`` per input pixel of one frame in a chunk (model
        arrays, temporaries, float views, saved float32 copies; measured with
        ``benchmarks/bench_memory.py``, rounded up), from which the chunk length is chosen.
    """

    name: str
    golden_model: object
    params_class: type
    golden_stepper: type
    int_model: object
    config_class: type
    int_stepper: type
    hardware_name: str
    outputs: tuple
    sqnr_outputs: tuple
    mi_outputs: tuple
    budget_outputs: tuple
    presets: tuple
    default_stimulus: str
    chunk_bytes_per_pixel: int

    @property
    def hardware(self):
        """The :mod:`hdl` top-level class ``(config, width, height, *, external_stores=False)``."""
        import hdl
        return getattr(hdl, self.hardware_name)


PIXEL_EMD = Pipeline(
    name=fixedpoint.PixelEMDConfig.PIPELINE,
    golden_model=golden.pixel_emd, params_class=golden.PixelEMDParams, golden_stepper=golden.PixelEMDStepper,
    int_model=fixedpoint.pixel_emd, config_class=fixedpoint.PixelEMDConfig, int_stepper=fixedpoint.PixelEMDStepper,
    hardware_name="PixelEMD",
    outputs=golden.PixelEMDResult.SPEC_ATTRIBUTES,
    sqnr_outputs=("dh", "dv", "c", "d"),
    mi_outputs=("d", "c"),
    budget_outputs=("d", "c", "dh", "dv"),
    presets=PIXEL_EMD_PRESETS,
    default_stimulus="moving_bar",
    chunk_bytes_per_pixel=400,
)

ESTMD = Pipeline(
    name=fixedpoint.ESTMDConfig.PIPELINE,
    golden_model=golden.estmd, params_class=golden.ESTMDParams, golden_stepper=golden.ESTMDStepper,
    int_model=fixedpoint.estmd, config_class=fixedpoint.ESTMDConfig, int_stepper=fixedpoint.ESTMDStepper,
    hardware_name="ESTMD",
    outputs=("photoreceptor", "lmc", "f_on", "f_off", "li_on", "li_off", "output"),
    sqnr_outputs=("output", "lmc", "li_on"),
    mi_outputs=("output",),
    budget_outputs=("output",),
    presets=(),
    default_stimulus="small_target",
    chunk_bytes_per_pixel=300,
)

#: Every pipeline by name, in the order the command line lists them.
PIPELINES = {p.name: p for p in (PIXEL_EMD, ESTMD)}
#: The pipeline names (``argparse`` choices).
NAMES = tuple(PIPELINES)
#: The integer-model config classes (``isinstance`` checks of "any pipeline's config").
CONFIG_CLASSES = tuple(p.config_class for p in PIPELINES.values())


def get(name, what="pipeline"):
    """The :class:`Pipeline` called ``name``.

    Raises
    ------
    ParameterError
        ``"<what> must be one of pixel-emd, estmd; got 'name'"`` for any other value.
    """
    try:
        return PIPELINES[name]
    except (KeyError, TypeError):
        raise ParameterError(f"{what} must be one of {', '.join(NAMES)}; got {name!r}") from None


@dataclasses.dataclass(frozen=True)
class CombinedDesign:
    """A hardware top level that runs several pipelines side by side on one input stream.

    Only hardware (``emdfx synth``, the tests): each part keeps its own golden and integer
    models, and each output stream of the design is bit-exact with its part's integer model.

    Attributes
    ----------
    name : str
        The design name (``emdfx synth NAME``).
    parts : tuple of Pipeline
        The pipelines, in the order the hardware takes their configs.
    hardware_name : str
        The top-level class in :mod:`hdl`, ``(*configs, width, height, *, external_stores=False,
        multiplier_mode="dsp")``.
    """

    name: str
    parts: tuple
    hardware_name: str

    @property
    def hardware(self):
        """The :mod:`hdl` top-level class."""
        import hdl
        return getattr(hdl, self.hardware_name)

    def default_configs(self):
        """The parts' default integer-model configs, in :attr:`parts` order."""
        return tuple(p.config_class.default() for p in self.parts)


#: The pixelEMD and the ESTMD on the same pixels (motion and small targets from one camera).
PIXEL_EMD_AND_ESTMD = CombinedDesign(name=f"{PIXEL_EMD.name}+{ESTMD.name}", parts=(PIXEL_EMD, ESTMD),
                                     hardware_name="PixelEMDAndESTMD")

#: Every hardware top level by name: the pipelines, then the combined designs.
DESIGNS = {**PIPELINES, PIXEL_EMD_AND_ESTMD.name: PIXEL_EMD_AND_ESTMD}
#: The design names (``emdfx synth`` choices).
DESIGN_NAMES = tuple(DESIGNS)


def get_design(name, what="design"):
    """The :class:`Pipeline` or :class:`CombinedDesign` called ``name`` (``ParameterError`` else)."""
    try:
        return DESIGNS[name]
    except (KeyError, TypeError):
        raise ParameterError(f"{what} must be one of {', '.join(DESIGN_NAMES)}; got {name!r}") from None
