"""plm bench --reference: our records beside the established code's figures."""

import inspect
import subprocess
import sys

import pytest

from particle_lattice.benchmarks import peers

RUN_SH = """\
bonded_lattice 100k ranks=1 particles=99960 bonds=298613 bond_updates_per_s=2.047e+06
bonded_lattice 100k ranks=2 particles=99960 bonds=298613 bond_updates_per_s=3.940e+06
granular_pile 100k ranks=1 particles=100000 particle_steps_per_s=2.574e+06
granular_pile 100k ranks=2 particles=100000 particle_steps_per_s=4.231e+06
"""


def records():
    solid = [
        {"kernel": "solid_bonds", "n_particles": n, "threads": t, "rotation": rot,
         "bond_updates_per_s": 1e7 * t * (2 if rot else 1)}
        for n in (10000, 100000) for t in (1, 2) for rot in (True, False)
    ]  # fmt: skip
    granular = [
        {"kernel": "granular_contacts", "case": case, "n_particles": 99093, "threads": t,
         "particle_steps_per_s": 5e6 * t}
        for case in ("settled_pile", "trapdoor_flow") for t in (1, 2)
    ]  # fmt: skip
    return solid + granular


def test_ratios_go_to_the_records_of_the_same_scene_size_and_parallelism():
    recs = records()
    rows = peers.attach_peer_ratio(recs, peers.parse_reference(RUN_SH))
    got = {(r["scene"], r["threads"]): r["peer_ratio"] for r in rows}
    assert got == pytest.approx(
        {
            ("bonded_lattice", 1): 2e7 / 2.047e6,
            ("bonded_lattice", 2): 4e7 / 3.940e6,
            ("granular_pile", 1): 5e6 / 2.574e6,
            ("granular_pile", 2): 1e7 / 4.231e6,
        }
    )
    with_ratio = [r for r in recs if "peer_ratio" in r]
    assert len(with_ratio) == 4  # not 10^4, not rotation off, not the trapdoor
    assert all(r["n_particles"] > 90000 for r in with_ratio)
    assert "ratio" in peers.format_rows(rows)


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ("", "no reference line"),
        ("bonded_lattice 100k ranks=2 particles=99960\n", "needs ranks=N particles=N"),
        ("granular_pile 100k ranks=two particles=1 particle_steps_per_s=1\n", "needs"),
        ("sph 100k ranks=1 particles=1 x=1\n", "unknown scene 'sph'"),
        ("granular_pile 100k ranks=0 particles=10 particle_steps_per_s=1e6\n", "must be > 0"),
    ],
)
def test_a_bad_reference_file_is_refused_naming_the_line(text, words):
    with pytest.raises(peers.ReferenceError, match=words):
        peers.parse_reference(text, "ref.txt")


def test_the_command_line_refuses_a_bad_reference_before_any_work(tmp_path):
    ref = tmp_path / "ref.txt"
    ref.write_text("granular_pile 100k ranks=2\n")
    r = subprocess.run(
        [sys.executable, "-m", "particle_lattice.coupling.cli", "bench", "bench_solid",
         "--reference", str(ref)],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert r.returncode == 2
    assert "ref.txt:1" in r.stderr
    assert "Traceback" not in r.stderr
    assert "bench_solid:" not in r.stderr  # nothing ran


def test_the_matched_fields_are_the_ones_our_benchmarks_write():
    # the scene table names record fields by string: they must exist in the benchmark that
    # writes that kernel's records
    from particle_lattice.benchmarks import bench_granular, bench_solid

    sources = {"solid_bonds": inspect.getsource(bench_solid),
               "granular_contacts": inspect.getsource(bench_granular)}  # fmt: skip
    for kernel, extra, field in peers.SCENES.values():
        src = sources[kernel]
        assert f'"{kernel}"' in src
        assert f'"{field}"' in src
        for key, value in extra.items():
            assert f'"{key}"' in src
            if isinstance(value, str):
                assert f'"{value}"' in src
