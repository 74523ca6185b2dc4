"""Bit-width studies: accuracy metrics, mutual information, sweeps and the word-length search."""
