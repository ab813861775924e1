"""Figures of the established code beside ours: ``plm bench --reference PATH``.

``PATH`` holds the lines that ``../shared/peers/run.sh`` prints (LAMMPS on the same scenes as
our benchmarks, run in the same sitting on the same machine), for example::

    bonded_lattice 100k ranks=2 particles=99960 bonds=298613 bond_updates_per_s=3.940e+06
    granular_pile 100k ranks=2 particles=100000 particle_steps_per_s=4.231e+06

Each of our records of the same scene, size (particle counts within 5 %) and parallelism
(numba threads = MPI ranks) gains ``peer_ratio``: our throughput over the reference's. Scenes:
``bonded_lattice`` is `bench_solid`'s ``solid_bonds`` with rotation on (bond-updates/s);
``granular_pile`` is `bench_granular`'s ``settled_pile`` (particle-steps/s). Ratios, not
absolute figures, compare across days: this machine's speed drifts.
"""

from __future__ import annotations

# scene -> (our record's kernel, extra match on the record, the throughput field)
SCENES = {
    "bonded_lattice": ("solid_bonds", {"rotation": True}, "bond_updates_per_s"),
    "granular_pile": ("granular_contacts", {"case": "settled_pile"}, "particle_steps_per_s"),
}
SIZE_TOLERANCE = 0.05


class ReferenceError(ValueError):
    """A reference file that cannot be read as ``run.sh`` output (names the line)."""


def parse_reference(text: str, name: str = "reference") -> list[dict]:
    """The reference figures in ``text``: one dict per line (scene, ranks, particles, value)."""
    refs = []
    for number, line in enumerate(text.splitlines(), start=1):
        words = line.split()
        if not words or line.lstrip().startswith("#"):
            continue
        scene = words[0]
        if scene not in SCENES:
            raise ReferenceError(
                f"{name}:{number}: unknown scene {scene!r}; known: {', '.join(SCENES)}"
            )
        fields = dict(w.split("=", 1) for w in words[1:] if "=" in w)
        field = SCENES[scene][2]
        try:
            ranks, particles, value = (
                int(fields["ranks"]),
                int(fields["particles"]),
                float(fields[field]),
            )
        except (KeyError, ValueError):
            raise ReferenceError(
                f"{name}:{number}: needs ranks=N particles=N {field}=X, got {line.strip()!r}"
            ) from None
        if ranks < 1 or particles < 1 or not value > 0:
            raise ReferenceError(f"{name}:{number}: ranks, particles and {field} must be > 0")
        refs.append({"scene": scene, "ranks": ranks, "particles": particles, "value": value})
    if not refs:
        raise ReferenceError(f"{name}: no reference line (the output of run.sh)")
    return refs


def attach_peer_ratio(records: list[dict], refs: list[dict]) -> list[dict]:
    """Add ``peer_ratio`` to the records that match a reference; return the matched rows.

    Each row: ``{scene, n_particles, threads, ours, reference, peer_ratio}``.
    """
    rows = []
    for rec in records:
        for ref in refs:
            kernel, extra, field = SCENES[ref["scene"]]
            if rec.get("kernel") != kernel or any(rec.get(k) != v for k, v in extra.items()):
                continue
            n = rec.get("n_particles", 0)
            if abs(n - ref["particles"]) > SIZE_TOLERANCE * ref["particles"]:
                continue
            if rec.get("threads") != ref["ranks"] or field not in rec:
                continue
            ratio = rec[field] / ref["value"]
            rec["peer_ratio"] = ratio
            rows.append(
                {"scene": ref["scene"], "n_particles": n, "threads": rec["threads"],
                 "ours": rec[field], "reference": ref["value"], "peer_ratio": ratio}
            )  # fmt: skip
    return rows


def format_rows(rows: list[dict]) -> str:
    """The side-by-side table of `attach_peer_ratio`'s rows."""
    head = f"{'scene':16s} {'n':>8s} {'thr':>3s} {'ours':>11s} {'reference':>11s} {'ratio':>6s}"
    lines = ["ours beside the established code (same sitting; ratio = ours / reference)", head]
    for r in rows:
        lines.append(
            f"{r['scene']:16s} {r['n_particles']:8d} {r['threads']:3d} {r['ours']:11.3e} "
            f"{r['reference']:11.3e} {r['peer_ratio']:6.2f}"
        )
    if not rows:
        lines.append("(no record matched a reference line: same scene, size and parallelism)")
    return "\n".join(lines)
