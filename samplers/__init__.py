"""samplers package (being built)."""
