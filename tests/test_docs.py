"""The code in README.md and docs/coupling.md runs as printed."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("page", ["README.md", "docs/coupling.md"])
def test_python_blocks_run(page, capsys):
    blocks = re.findall(r"```python\n(.*?)```", (ROOT / page).read_text(), re.S)
    assert blocks, f"{page} has no python block"
    for code in blocks:
        exec(compile(code, page, "exec"), {})
    assert capsys.readouterr().out  # each example prints its result
