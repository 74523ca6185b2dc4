"""The ``emdfx`` command line and its file handling: reading clips, writing results and pictures.

The models themselves live in the top-level packages ``golden`` (float reference),
``fixedpoint`` (bit-exact integer model), ``hdl`` (Amaranth hardware) and ``testvectors``
(stimuli, vector export, co-simulation, studies).
"""

__version__ = "0.2.0"
