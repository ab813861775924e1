"""XDMF descriptions of a result file for ParaView, and VTU export through meshio.

Beside ``OUT.h5`` the writer puts one XDMF file per kind of object, each a temporal collection
with one grid per frame that points into the HDF5 file (docs/results.md):

- ``OUT.particles.xdmf``: particles as points (``Polyvertex``) with ``radius``, ``velocity``,
  ``spin``, ``grain``, ``id``;
- ``OUT.bonds.xdmf``: bonds as lines between particle centres with ``state`` (0 intact,
  1 yielded, 2 separated), ``mode`` (0 none, 1 tensile, 2 shear), ``normal_force`` [N] (positive
  in tension), ``shear_force`` [N] and ``moment`` [N m];
- ``OUT.contacts.xdmf``: touching contacts as lines with their normal force [N] (negative in
  compression) and shear force [N] (force chains);
- ``OUT.fluid.xdmf``: the fluid mesh as triangles with the nodal ``pressure`` [Pa].

The particle positions change every frame, so every grid has its own geometry. In ParaView open
the files (all at once works), and for the particles use the "Point Gaussian" representation
scaled by ``radius`` (or a Glyph filter with sphere glyphs scaled by ``radius``, factor 2).
"""

from __future__ import annotations

import os
from xml.sax.saxutils import escape

import numpy as np

from ._files import write_atomically
from .output import ResultFile, frame_group_name

__all__ = ["export_vtu", "write_xdmf", "xdmf_paths", "xdmf_text"]

_TYPES = {
    "f8": ("Float", "8"),
    "i8": ("Int", "8"),
    "i4": ("Int", "4"),
    "i1": ("Char", "1"),
}

# kind -> (topology group, topology dataset, XDMF topology, size column, attributes)
# attributes: (group, dataset, dtype, components, centre, field that enables it)
_KINDS = {
    "particles": (
        "particles",
        "vertex",
        "Polyvertex",
        "n_particles",
        (
            ("particles", "radius", "f8", 1, "Node", "radius"),
            ("particles", "velocity", "f8", 2, "Node", "velocity"),
            ("particles", "spin", "f8", 1, "Node", "spin"),
            ("particles", "grain", "i4", 1, "Node", "grain"),
            ("particles", "id", "i8", 1, "Node", None),
        ),
    ),
    "bonds": (
        "bonds",
        "pairs",
        "Polyline",
        "n_bonds",
        (
            ("bonds", "state", "i1", 1, "Cell", "bonds"),
            ("bonds", "mode", "i1", 1, "Cell", "bonds"),
            ("bonds", "normal_force", "f8", 1, "Cell", "bond_forces"),
            ("bonds", "shear_force", "f8", 1, "Cell", "bond_forces"),
            ("bonds", "moment", "f8", 1, "Cell", "bond_forces"),
        ),
    ),
    "contacts": (
        "contacts",
        "pairs",
        "Polyline",
        "n_contacts",
        (
            ("contacts", "normal_force", "f8", 1, "Cell", "contacts"),
            ("contacts", "shear_force", "f8", 1, "Cell", "contacts"),
        ),
    ),
    "fluid": (
        "fluid",
        "triangles",
        "Triangle",
        "n_triangles",
        (("fluid", "pressure", "f8", 1, "Node", "pressure"),),
    ),
}
_KIND_FIELD = {"particles": None, "bonds": "bonds", "contacts": "contacts", "fluid": "pressure"}
_TOPOLOGY_REF = {"particles": "particles_from", "bonds": "bonds_from", "fluid": "mesh_from"}


def xdmf_paths(h5_path: str) -> dict:
    """The XDMF file of each kind beside ``h5_path`` (``OUT.h5`` -> ``OUT.particles.xdmf``)."""
    stem = os.path.splitext(os.path.abspath(h5_path))[0]
    return {kind: f"{stem}.{kind}.xdmf" for kind in _KINDS}


def _item(h5_name: str, path: str, dims: tuple, dtype: str) -> str:
    nt, prec = _TYPES[dtype]
    d = " ".join(str(int(v)) for v in dims)
    return (
        f'<DataItem Dimensions="{d}" NumberType="{nt}" Precision="{prec}" Format="HDF">'
        f"{escape(h5_name)}:/{path}</DataItem>"
    )


def _kinds_present(rows: list, fields) -> list:
    out = ["particles"]
    if "bonds" in fields:
        out.append("bonds")
    if "contacts" in fields:
        out.append("contacts")
    if "pressure" in fields and any(r["mesh_from"] >= 0 for r in rows):
        out.append("fluid")
    return out


def xdmf_text(h5_name: str, rows: list, fields, kind: str) -> str:
    """The XDMF document of one kind for the frames ``rows`` (`ResultWriter.index_rows`)."""
    topo_group, topo_name, topo_type, size_col, attributes = _KINDS[kind]
    lines = [
        '<?xml version="1.0" encoding="utf-8"?>',
        '<Xdmf Version="3.0">',
        "  <Domain>",
        f'    <Grid Name="{kind}" GridType="Collection" CollectionType="Temporal">',
    ]
    for k, row in enumerate(rows):
        n_points = int(row["n_particles"])
        n_cells = int(row[size_col])
        ref = _TOPOLOGY_REF.get(kind)
        holder = int(row[ref]) if ref else k
        if kind == "fluid" and holder < 0:
            continue
        frame = frame_group_name(k)
        topo_frame = frame_group_name(holder)
        pfrom = frame_group_name(int(row["particles_from"]))
        nodes = {"Polyvertex": 1, "Polyline": 2, "Triangle": 3}[topo_type]
        tdims = (n_cells,) if nodes == 1 else (n_cells, nodes)
        tdtype = "i4"
        lines += [
            f'      <Grid Name="{kind}_{k:06d}" GridType="Uniform">',
            f'        <Time Value="{float(row["time"])!r}"/>',
            f'        <Topology TopologyType="{topo_type}" NumberOfElements="{n_cells}" '
            f'NodesPerElement="{nodes}">',
            "          " + _item(h5_name, f"{topo_frame}/{topo_group}/{topo_name}", tdims, tdtype),
            "        </Topology>",
            '        <Geometry GeometryType="XY">',
            "          " + _item(h5_name, f"{frame}/particles/position", (n_points, 2), "f8"),
            "        </Geometry>",
        ]
        for group, name, dtype, comps, centre, need in attributes:
            if need is not None and need not in fields:
                continue
            rows_n = n_points if centre == "Node" else n_cells
            topo = name in ("radius", "grain", "id")
            where = pfrom if topo else frame
            dims = (rows_n,) if comps == 1 else (rows_n, comps)
            atype = "Scalar" if comps == 1 else "Vector"
            lines += [
                f'        <Attribute Name="{name}" AttributeType="{atype}" Center="{centre}">',
                "          " + _item(h5_name, f"{where}/{group}/{name}", dims, dtype),
                "        </Attribute>",
            ]
        lines.append("      </Grid>")
    lines += ["    </Grid>", "  </Domain>", "</Xdmf>", ""]
    return "\n".join(lines)


def write_xdmf(h5_path: str, rows: list, fields) -> list[str]:
    """Write the XDMF files of the frames ``rows`` beside ``h5_path``; return their paths."""
    name = os.path.basename(h5_path)
    paths = xdmf_paths(h5_path)
    out = []
    for kind in _kinds_present(rows, fields):
        write_atomically(paths[kind], xdmf_text(name, rows, fields, kind))
        out.append(paths[kind])
    return out


def write_xdmf_for(results: ResultFile) -> list[str]:
    """(Re)write the XDMF files of a result file from its frame index."""
    idx = results.index()
    rows = [{k: v[i].item() for k, v in idx.items()} for i in range(results.n_frames)]
    return write_xdmf(results.path, rows, results.fields)


def export_vtu(results: ResultFile, folder: str, frames=None) -> list[str]:
    """Write VTU files (meshio) of the frames and a ParaView ``.pvd`` index per kind.

    Files: ``<stem>.<kind>.<frame>.vtu`` for kind particles, bonds, contacts and fluid, with
    the fields of the XDMF description, and ``<stem>.<kind>.pvd`` listing them with their
    times. Returns the paths written.
    """
    import meshio

    stem = os.path.splitext(os.path.basename(results.path))[0]
    ks = range(results.n_frames) if frames is None else frames
    written: list[str] = []
    series: dict[str, list] = {}
    for k in ks:
        fr = results.frame(k)
        p = fr["particles"]
        pts = np.zeros((p["position"].shape[0], 3))
        pts[:, :2] = p["position"]
        meshes = {}
        pdata = {
            name: p[name]
            for name in ("radius", "spin", "grain", "id")
            if name in p and p[name].shape[0] == pts.shape[0]
        }
        if "velocity" in p:
            v = np.zeros_like(pts)
            v[:, :2] = p["velocity"]
            pdata["velocity"] = v
        verts = np.arange(pts.shape[0]).reshape(-1, 1)
        meshes["particles"] = meshio.Mesh(pts, [("vertex", verts)], point_data=pdata)
        b = fr["bonds"]
        if b is not None and "pairs" in b:
            cdata = {
                name: [b[name]]
                for name in ("state", "mode", "normal_force", "shear_force", "moment")
                if name in b
            }
            meshes["bonds"] = meshio.Mesh(pts, [("line", b["pairs"])], cell_data=cdata)
        c = fr["contacts"]
        if c is not None and "pairs" in c:
            cdata = {name: [c[name]] for name in ("normal_force", "shear_force") if name in c}
            meshes["contacts"] = meshio.Mesh(pts, [("line", c["pairs"])], cell_data=cdata)
        fl = fr["fluid"]
        if fl is not None and "triangles" in fl:
            meshes["fluid"] = meshio.Mesh(
                pts, [("triangle", fl["triangles"])], point_data={"pressure": fl["pressure"]}
            )
        for kind, mesh in meshes.items():
            path = os.path.join(folder, f"{stem}.{kind}.{k:06d}.vtu")
            meshio.write(path, mesh, file_format="vtu")
            written.append(path)
            series.setdefault(kind, []).append((fr["time"], os.path.basename(path)))
    for kind, entries in series.items():
        path = os.path.join(folder, f"{stem}.{kind}.pvd")
        body = "\n".join(
            f'    <DataSet timestep="{t!r}" part="0" file="{escape(name)}"/>' for t, name in entries
        )
        write_atomically(
            path,
            '<?xml version="1.0"?>\n<VTKFile type="Collection" version="0.1">\n  <Collection>\n'
            f"{body}\n  </Collection>\n</VTKFile>\n",
        )
        written.append(path)
    return written
