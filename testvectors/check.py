"""The streaming hardware against the integer model, sample by sample (``emdfx check``'s library half).

:func:`check_hardware` runs a pipeline's hardware in the Amaranth simulator (:mod:`hdl.simulate`,
random input gaps and output back-pressure) on a clip and compares every output sample with the
pipeline's integer model on the same clip and config (:func:`compare`). The command line
(:mod:`emdfx.commands.check`) reads the arguments and prints the :class:`Check`.
"""

import dataclasses

import numpy as np

import pipelines

__all__ = ["Check", "check_hardware", "compare", "FIRST"]

FIRST = 10  # mismatches listed


@dataclasses.dataclass(frozen=True)
class Check:
    """Outcome of :func:`check_hardware`.

    Attributes
    ----------
    hw : hdl.simulate result
        ``arrays``, ``status`` (framing errors), ``cycles``, ``design``.
    want : dict of str -> ndarray
        The integer model's arrays the hardware is compared with, ``n_out`` frames each.
    names : tuple of str
        The compared outputs, in report order.
    n_out : int
        Output frames expected.
    counts : dict of str -> int
        Mismatching samples per output (missing frames count in full).
    first : list of tuple
        Up to :data:`FIRST` ``(name, t, y, x, hardware, model)``, in frame order.
    """

    hw: object
    want: dict
    names: tuple
    n_out: int
    counts: dict
    first: list

    @property
    def mismatches(self):
        return sum(self.counts.values())

    @property
    def framing_errors(self):
        """Names of the framing status flags the hardware raised."""
        return [k for k, v in self.hw.status.items() if v]


def compare(hw, ref):
    """Mismatches between hardware and model arrays ``{name: (T, H, W)}``.

    Frames the hardware did not deliver count as mismatching in full. Returns
    ``(counts, first)``: per-output mismatch counts and up to :data:`FIRST` tuples
    ``(name, t, y, x, hardware, model)`` in frame order.
    """
    counts, first = {}, []
    for name, want in ref.items():
        got = hw[name]
        n = min(got.shape[0], want.shape[0])
        bad = got[:n] != want[:n]
        counts[name] = int(np.count_nonzero(bad)) + int(want[n:].size) + int(got[n:].size)
        for t, y, x in np.argwhere(bad):
            first.append((int(t), int(y), int(x), name, int(got[t, y, x]), int(want[t, y, x])))
    first.sort()
    return counts, [(name, t, y, x, g, w) for t, y, x, name, g, w in first[:FIRST]]


def check_hardware(pipeline, config, frames, *, stall=0.0, seed=0, vcd=None):
    """Run ``pipeline``'s hardware on ``frames`` and compare it with the integer model.

    Parameters
    ----------
    pipeline : str
        A name of :data:`pipelines.PIPELINES`.
    config : PixelEMDConfig or ESTMDConfig
    frames : ndarray of uint8, shape (T, H, W)
    stall : float
        Probability of an input gap and of output back-pressure per cycle.
    seed : int
        Seed of the stall patterns.
    vcd : str, optional
        Write a VCD trace of the run there.

    Returns
    -------
    Check
        The pixelEMD compares every field of its result (``T - frame_delay`` frames); the ESTMD
        its output and the debug taps ``lmc, li_on, li_off`` (``T`` frames).
    """
    p = pipelines.get(pipeline)
    if p.name == pipelines.ESTMD.name:
        from hdl.simulate import ESTMD_DEBUG_NAMES as names
        from hdl.simulate import run_estmd
        hw = run_estmd(config, frames, stall=stall, seed=seed, vcd=vcd, debug=True)
        n_out = frames.shape[0]
    else:
        from hdl.simulate import RESULT_NAMES as names
        from hdl.simulate import run_pixel_emd
        hw = run_pixel_emd(config, frames, stall=stall, seed=seed, vcd=vcd)
        n_out = frames.shape[0] - hw.design.frame_delay
    ref = p.int_model(frames, config)
    want = {name: getattr(ref, name)[:n_out] for name in names}
    counts, first = compare(hw.arrays, want)
    return Check(hw, want, tuple(names), n_out, counts, first)
