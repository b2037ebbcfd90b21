"""Brains: avoid-and-wander, the fixed-time brain loop with localization, sweeps and experiments."""
