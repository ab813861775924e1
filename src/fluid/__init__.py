"""fluid package (see module docstrings)."""
