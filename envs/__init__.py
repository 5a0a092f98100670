"""envs package (being built)."""
