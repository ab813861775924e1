"""The plm command line: argument errors exit 2 before any work, outputs are atomic."""

import json
import os
import subprocess
import sys

import pytest

from particle_lattice.coupling import cli


def _run(*argv):
    return subprocess.run(
        [sys.executable, "-m", "particle_lattice.coupling.cli", *argv],
        capture_output=True,
        text=True,
        timeout=600,
    )


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["bench", "no_such_bench"], "unknown benchmark"),
        (["bench", "--threads", "0"], "thread count must be an integer >= 1"),
        (["bench", "--threads", "two"], "thread count must be an integer"),
        (["verify", "no_such_case"], "unknown verification case"),
        (["verify", "--size", "huge"], "invalid choice"),
        (["verify", "--json", "/no/such/folder/out.json"], "does not exist"),
        (["bench", "--json", "/"], "is a folder"),
        (["frobnicate"], "invalid choice"),
    ],
)
def test_argument_errors_exit_2_with_a_message_and_no_traceback(argv, message):
    r = _run(*argv)
    assert r.returncode == 2
    assert message in r.stderr
    assert "Traceback" not in r.stderr
    assert "usage: plm" in r.stderr


def test_threads_then_a_benchmark_name_parses():
    args = cli.build_parser().parse_args(["bench", "--threads", "1", "bench_fluid"])
    assert args.threads == [1]
    assert args.benchmarks == ["bench_fluid"]
    args = cli.build_parser().parse_args(["bench", "--threads", "1,2", "--threads", "3"])
    assert args.threads == [1, 2, 3]


def test_unknown_names_list_the_known_ones():
    r = _run("bench", "no_such_bench")
    assert "bench_solid" in r.stderr
    r = _run("verify", "nope")
    assert "patch_triangular" in r.stderr


def test_verify_writes_its_json_atomically(tmp_path):
    out = tmp_path / "records.json"
    out.write_text("old content")
    r = _run("verify", "--size", "small", "darcy_operator_identity", "--json", str(out))
    assert r.returncode == 0, r.stderr
    records = json.loads(out.read_text())
    assert records
    assert {rec["case"] for rec in records} == {"darcy_operator_identity"}
    assert not [f for f in os.listdir(tmp_path) if f.startswith(".plm-")]


def test_write_atomically_leaves_the_old_file_when_interrupted(tmp_path, monkeypatch):
    out = tmp_path / "x.json"
    out.write_text("old")

    def boom(src, dst):
        raise KeyboardInterrupt

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(KeyboardInterrupt):
        cli.write_atomically(str(out), "new")
    assert out.read_text() == "old"
    assert os.listdir(tmp_path) == ["x.json"]


def test_write_atomically_gives_the_permissions_of_a_plain_write(tmp_path):
    plain, atomic = tmp_path / "plain.txt", tmp_path / "atomic.txt"
    plain.write_text("x")
    cli.write_atomically(str(atomic), "x")
    assert atomic.read_text() == "x"
    assert (atomic.stat().st_mode & 0o777) == (plain.stat().st_mode & 0o777)
