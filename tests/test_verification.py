"""Run every verification case at its small size; full sizes are opt-in (``-m full``)."""

import importlib
from pathlib import Path

import pytest

from particle_lattice import verification
from particle_lattice.verification._harness import CASE_MODULES, all_cases, run_cases


def test_every_case_file_is_registered_and_imports():
    folder = Path(verification.__file__).parent
    files = {p.stem for p in folder.glob("*.py") if not p.stem.startswith("_")}
    assert files - {"__init__", "__main__"} == set(CASE_MODULES)
    assert all_cases() == list(CASE_MODULES)


def test_unknown_case_is_refused_with_the_known_names():
    with pytest.raises(ValueError, match="patch_triangular"):
        run_cases(["no_such_case"], size="small")


@pytest.mark.parametrize("name", all_cases())
def test_case_small(name):
    module = importlib.import_module(f"particle_lattice.verification.{name}")
    records = module.run(size="small")
    assert records, f"{name} produced no records"
    failed = [r for r in records if r.passed is False]
    assert not failed, "\n".join(
        f"{r.case}: {r.metric} = {r.error:.3e} > {r.tolerance}" for r in failed
    )


@pytest.mark.full
@pytest.mark.parametrize("name", all_cases())
def test_case_full(name):
    module = importlib.import_module(f"particle_lattice.verification.{name}")
    failed = [r for r in module.run(size="full") if r.passed is False]
    assert not failed
