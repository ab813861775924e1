"""The solid benchmark machinery at a trivial size (no timing assertions)."""

from __future__ import annotations

import dataclasses

import numpy as np

from particle_lattice.benchmarks import bench_solid

FIELDS = {
    "kernel",
    "n_particles",
    "n_bonds",
    "threads",
    "rotation",
    "steps",
    "wall_s",
    "bond_updates_per_s",
    "particle_steps_per_s",
    "bytes_per_particle",
}


def _triangular_bond_count(nx, ny):
    # (nx - 1) bonds along each row, 2 nx - 1 between consecutive (shifted) rows.
    return (nx - 1) * ny + (ny - 1) * (2 * nx - 1)


def _explicit_nbytes(model):
    arrays = [getattr(model.particles, f.name) for f in dataclasses.fields(model.particles)]
    arrays += [
        getattr(model.bonds, f.name)
        for f in dataclasses.fields(model.bonds)
        if isinstance(getattr(model.bonds, f.name), np.ndarray)
    ]
    arrays += list(model.classes)
    arrays += [*model._csr, *model._scratch]
    return sum(a.nbytes for a in arrays)


def test_record_fields_and_consistency():
    nx, ny = bench_solid._lattice_shape(400)
    assert (nx, ny) == (20, 20)
    model = bench_solid.build_model(400, rotation=True)
    assert np.any(model.particles.velocity != 0)
    assert np.any(model.particles.spin != 0)
    rec = bench_solid.measure(model, threads=1, min_wall_s=0.0, repeats=1, steps=5)
    assert FIELDS <= set(rec)
    assert rec["kernel"] == bench_solid.KERNEL
    assert rec["n_particles"] == 400 == model.particles.n
    assert rec["n_bonds"] == _triangular_bond_count(nx, ny) == model.bonds.n
    assert model._csr[1].shape[0] == 2 * rec["n_bonds"]
    assert rec["threads"] == 1
    assert rec["rotation"] is True
    assert rec["steps"] == 5
    assert rec["wall_s"] > 0
    assert rec["other_cpu"] >= 0 or np.isnan(rec["other_cpu"])
    np.testing.assert_allclose(rec["bond_updates_per_s"], rec["n_bonds"] * 5 / rec["wall_s"])
    np.testing.assert_allclose(rec["particle_steps_per_s"], 400 * 5 / rec["wall_s"])
    # The walker finds at least every array the model is known to hold while stepping.
    np.testing.assert_allclose(rec["bytes_per_particle"] * 400, bench_solid.model_nbytes(model))
    assert bench_solid.model_nbytes(model) >= _explicit_nbytes(model)
    assert np.all(np.isfinite(model.particles.position))
    assert model.step_count >= 5 + 2  # warm-up plus the timed steps


def test_views_counted_once_and_table():
    a = np.zeros(100)
    holder = {"a": a, "view": a[10:20], "again": (a,)}
    seen: dict = {}
    bench_solid._collect_arrays(holder, seen)
    assert sum(x.nbytes for x in seen.values()) == a.nbytes

    model = bench_solid.build_model(400, rotation=False)
    rec = bench_solid.measure(model, threads=1, min_wall_s=0.0, repeats=2, steps=3)
    assert rec["rotation"] is False
    table = bench_solid.format_table([rec])
    assert "solid_bonds" in table
    assert "B/particle" in table
    assert "threads=1 rotation=off" in table
