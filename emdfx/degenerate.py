"""Warnings for a result that looks degenerate, for ``summary.txt`` and stderr.

:class:`Degeneracy` is fed the main output of a run chunk by chunk (the ESTMD's ``output``, the
pixelEMD's ``d``) and says, at the end, when:

- **no frame has a response**: the output is zero everywhere;
- **the output never rises above numerical noise**: for the integer model, no word exceeds
  :data:`NOISE_LSBS` LSBs of its format; for the golden model, the clip's maximum stays below
  :data:`NOISE_RELATIVE` times a reference, the output of the same parameters on the synthetic
  small target (ESTMD; its scale changes by orders of magnitude with the frame rate and the time
  constants) or the outputs' full scale 1 (pixelEMD);
- **the peak sits on the frame border** in more than :data:`BORDER_SHARE` of the responding
  frames: within :data:`BORDER` output pixels of an edge, typically an edge effect or a scene
  moving in from one side rather than a target;
- **few frames respond**: fewer than :data:`FEW_SHARE` of them (for the pixelEMD, whose
  thresholds are absolute, with a hint to lower them for a low-contrast or high-frame-rate clip).
"""

import numpy as np

import pipelines

__all__ = ["Degeneracy", "reference_peak", "NOISE_LSBS", "NOISE_RELATIVE", "BORDER", "BORDER_SHARE", "FEW_SHARE"]

NOISE_LSBS = 1
NOISE_RELATIVE = 1e-9
BORDER = 1
BORDER_SHARE = 0.5
FEW_SHARE = 0.25
#: The main output each pipeline is judged by.
MAIN = {pipelines.PIXEL_EMD.name: "d", pipelines.ESTMD.name: "output"}


def reference_peak(pipeline, params):
    """The scale a real response has under ``params``: the ESTMD's maximum output on the
    synthetic small target (64 x 128, 40 frames) at the same parameters; 1 for the pixelEMD."""
    if pipeline != pipelines.ESTMD.name:
        return 1.0
    from testvectors import stimuli

    stim = stimuli.small_target(T=40, H=64, W=128, fps=params.fps)
    out = pipelines.get(pipeline).golden_model(stim.frames, params).output
    return float(out.max())


class Degeneracy:
    """Accumulates what the checks need, a chunk at a time (:meth:`add`); :meth:`warnings` at the end.

    Parameters
    ----------
    pipeline : str
    model : {"golden", "fixed"}
    params : golden parameter object of the run
    lsb : float, optional
        The fixed model's output LSB in golden units (the noise floor of the integer words).
    """

    def __init__(self, pipeline, model, params, lsb=None):
        self.pipeline, self.model, self.params, self.lsb = pipeline, model, params, lsb
        self.name = MAIN[pipeline]
        self.frames = self.responding = self.on_border = 0
        self.maximum = 0.0

    def add(self, arrays):
        """Take the next output frames (a dict holding the main output, ``(n, h, w)``)."""
        a = np.asarray(arrays[self.name])
        n = a.shape[0]
        if not n:
            return
        flat = a.reshape(n, -1)
        idx = np.argmax(flat, axis=1)
        top = flat[np.arange(n), idx]
        self.maximum = max(self.maximum, float(top.max()))
        live = top > 0
        y, x = np.unravel_index(idx, a.shape[1:])
        h, w = a.shape[1:]
        edge = (y < BORDER) | (y >= h - BORDER) | (x < BORDER) | (x >= w - BORDER)
        self.responding += int(live.sum())
        self.on_border += int((live & edge).sum())
        self.frames += n

    def noise_floor(self):
        """The largest output that is still numerical noise (golden units)."""
        if self.model == "fixed" and self.lsb:
            return NOISE_LSBS * self.lsb
        return NOISE_RELATIVE * reference_peak(self.pipeline, self.params)

    def warnings(self):
        """The warning lines (empty when nothing looks wrong)."""
        out = []
        if not self.frames:
            return out
        if not self.responding:
            out.append(f"WARNING: no frame has a response: {self.name} is 0 in all {self.frames} frames")
            return out
        floor = self.noise_floor()
        if self.maximum <= floor:
            what = (f"{NOISE_LSBS} LSB of its format" if self.model == "fixed" and self.lsb
                    else f"{NOISE_RELATIVE:g} x the {self._reference_words()}")
            out.append(f"WARNING: {self.name} never rises above numerical noise: its maximum {self.maximum:.3g} "
                       f"is below {floor:.3g} ({what})")
        if self.responding < FEW_SHARE * self.frames:
            hint = ""
            if self.pipeline == pipelines.PIXEL_EMD.name and getattr(self.params, "preset", "") == "streaming":
                hint = (f"; the streaming thresholds are absolute (tl {self.params.tl:g}, th {self.params.th:g} of full "
                        "scale per frame): a low-contrast or high-frame-rate clip may need lower ones, e.g. "
                        f"--set tl={self.params.tl / 4:g} --set th={self.params.th / 4:g}")
            out.append(f"WARNING: only {self.responding} of {self.frames} frames respond ({self.name} > 0)" + hint)
        if self.on_border > BORDER_SHARE * self.responding:
            out.append(f"WARNING: the {self.name} peak sits on the frame border (within {BORDER} px of an edge) "
                       f"in {self.on_border} of {self.responding} responding frames: an edge effect or motion "
                       "entering from a side, not a target")
        return out

    def _reference_words(self):
        if self.pipeline == pipelines.ESTMD.name:
            return "peak on the synthetic small target at these parameters"
        return "outputs' full scale 1"
