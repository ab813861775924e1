"""Run every verification case at its small size; full sizes are opt-in (``-m full``)."""

import importlib

import pytest

from particle_lattice.verification._harness import all_cases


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
