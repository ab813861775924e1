"""coupling package (see module docstrings)."""
