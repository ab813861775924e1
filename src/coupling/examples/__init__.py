"""Example scene files shipped with the package (``plm examples``, ``plm run --example``).

Each example is a TOML scene file (docs/scenes.md) in this folder; its ``[scene]``
``description`` is the one-line summary ``plm examples`` prints.
"""

from __future__ import annotations

import math
import os
import tomllib

__all__ = ["EXAMPLES", "SIZES", "example_path", "example_sizes", "example_summary", "example_text"]

_FOLDER = os.path.dirname(os.path.abspath(__file__))

#: Names of the shipped examples, in the order ``plm examples`` lists them.
EXAMPLES = (
    "bench-blast",
    "bench-section",
    "block-caving",
    "patch",
    "saturated-column",
    "single-hole",
    "two-holes",
)


def example_path(name: str, parser=None) -> str:
    """Path of the example ``name``; unknown names list the known ones."""
    if name not in EXAMPLES:
        message = f"unknown example {name!r}; known: {', '.join(EXAMPLES)}"
        if parser is not None:
            parser.error(message)
        raise ValueError(message)
    return os.path.join(_FOLDER, f"{name}.toml")


#: Finer variants (``plm run --example NAME --size fine``): dotted scene keys and their values.
#: ``fine``: the disks of half the radius over the same domain; ``medium``: the radius divided by
#: sqrt(2) (twice the disks), the middle of three particle sizes for convergence.
SIZES = {
    "single-hole": {"fine": {"packing.radius": 0.0025, "packing.nx": 300, "packing.ny": 347}},
    "two-holes": {"fine": {"packing.radius": 0.0025, "packing.nx": 360, "packing.ny": 300}},
    "bench-blast": {"fine": {"packing.radius": 0.0375, "packing.nx": 640, "packing.ny": 462}},
    "bench-section": {
        "medium": {"packing.radius": 0.055 / math.sqrt(2.0), "packing.nx": 361, "packing.ny": 298},
        "fine": {"packing.radius": 0.0275, "packing.nx": 510, "packing.ny": 421},
    },
}


def example_sizes(name: str) -> tuple:
    """The sizes of the example ``name``, coarsest first: ``("coarse", ...)``."""
    order = ("medium", "fine")
    return ("coarse", *sorted(SIZES.get(name, {}), key=order.index))


def example_text(name: str, size: str = "coarse") -> str:
    """The scene file of the example ``name`` at ``size`` (``coarse``: the file as shipped)."""
    with open(example_path(name), encoding="utf-8") as fh:
        text = fh.read()
    if size == "coarse":
        return text
    if size not in SIZES.get(name, {}):
        raise ValueError(
            f"example {name!r} has no size {size!r}; it has: {', '.join(example_sizes(name))}"
        )
    from ..sweep import _dump_toml, _set_key

    data = tomllib.loads(text)
    for key, value in SIZES[name][size].items():
        _set_key(data, key, value)
    data["scene"]["name"] = f"{data['scene']['name']}-{size}"
    return _dump_toml(data)


def example_summary(name: str) -> str:
    """The ``[scene]`` description of an example."""
    return tomllib.loads(example_text(name))["scene"].get("description", "")
