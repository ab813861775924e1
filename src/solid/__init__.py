"""solid package (see module docstrings)."""
