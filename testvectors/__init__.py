"""Stimuli and test vectors: named synthetic clips, vector export for FPGA flows ($readmemh, .coe,
.mif), hardware-versus-integer-model checks, and the accuracy-versus-bit-width studies."""
