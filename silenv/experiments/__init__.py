"""Experiments over many runs: sweeps (local pool, Ray), their tables and plots, and the speed benchmark."""
