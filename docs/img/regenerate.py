"""Regenerate the README's pictures from synthetic stimuli (no real clip needed).

    python docs/img/regenerate.py

Writes, with the golden models and the panels ``emdfx run`` draws:

- ``docs/img/estmd-target.png``: the ESTMD on the demo's small dark target over panning clutter,
  frame 37, with the true target's track;
- ``docs/img/pixel-emd-looming.png``: the pixelEMD on the demo's looming boxes, frame 18: the
  direction as optic-flow colours (expansion: leftward on the left, rightward on the right).
"""

import os

from emdfx import pictures
from emdfx.commands.run import estmd_peaks
from emdfx.models import run_model
from testvectors import stimuli

import pipelines

HERE = os.path.dirname(os.path.abspath(__file__))


def main():
    stim = stimuli.small_target(T=60, H=64, W=128, size=2, polarity="dark", background="clutter",
                                target_velocity=(0.3, 1.2), background_velocity=(0.0, -1.0))
    arrays, _ = run_model(pipelines.ESTMD.name, "golden", stim.frames, fps=stim.fps)
    t = 37
    peak = estmd_peaks(arrays["output"])[t]
    pictures.estmd_panel(os.path.join(HERE, "estmd-target.png"), stim.frames[t], arrays["output"][t], t=t,
                         peak=peak, truth=stim.track[t], track=stim.track[:t + 1],
                         title="ESTMD (golden model) on a 2 px dark target over panning clutter")
    stim = stimuli.looming_boxes()
    arrays, info = run_model(pipelines.PIXEL_EMD.name, "golden", stim.frames, fps=stim.fps)
    t = 18
    pictures.pixel_emd_panel(os.path.join(HERE, "pixel-emd-looming.png"), stim.frames[t], arrays["c"][t],
                             arrays["d"][t], arrays["dh"][t], arrays["dv"][t], t=t, preset=info["params"]["preset"],
                             title="pixelEMD (golden model) on looming boxes: the image expands")
    for name in ("estmd-target.png", "pixel-emd-looming.png"):
        path = os.path.join(HERE, name)
        print(f"wrote {path} ({os.path.getsize(path) / 1024:.0f} kB)")


if __name__ == "__main__":
    main()
