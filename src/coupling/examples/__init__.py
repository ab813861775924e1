"""Example scene files shipped with the package (``plm examples``, ``plm run --example``).

Each example is a TOML scene file (docs/scenes.md) in this folder; its ``[scene]``
``description`` is the one-line summary ``plm examples`` prints.
"""

from __future__ import annotations

import os
import tomllib

__all__ = ["EXAMPLES", "example_path", "example_summary", "example_text"]

_FOLDER = os.path.dirname(os.path.abspath(__file__))

#: Names of the shipped examples, in the order ``plm examples`` lists them.
EXAMPLES = ("block-caving", "patch", "saturated-column")


def example_path(name: str, parser=None) -> str:
    """Path of the example ``name``; unknown names list the known ones."""
    if name not in EXAMPLES:
        message = f"unknown example {name!r}; known: {', '.join(EXAMPLES)}"
        if parser is not None:
            parser.error(message)
        raise ValueError(message)
    return os.path.join(_FOLDER, f"{name}.toml")


def example_text(name: str) -> str:
    """The scene file of the example ``name``."""
    with open(example_path(name), encoding="utf-8") as fh:
        return fh.read()


def example_summary(name: str) -> str:
    """The ``[scene]`` description of an example."""
    return tomllib.loads(example_text(name))["scene"].get("description", "")
