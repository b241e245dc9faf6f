"""Measurements of speed and fidelity, shared by ``wr2l bench`` and the benchmark scripts in ``experiments/``."""
