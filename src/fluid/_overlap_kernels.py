"""Numba kernels of the dual-cell overlap between two meshes of the same nodes (private).

Used by `fluid.transfer` only (called from Python, plain arrays in and out; the clipping runs
in blocks, in parallel or not, and its rows come out in block order: results do not depend on
the thread count).

Geometry. The barycentric dual cell of node ``a`` is the union, over its triangles, of the
quadrilateral ``a``, midpoint of ``ab``, centroid, midpoint of ``ca`` (docs/fluid.md). Inside a
counter-clockwise triangle ``v0 v1 v2`` the quadrilateral of ``v_k`` is the triangle cut by the
two medians through ``v_{k+1}`` and ``v_{k+2}`` on the side of ``v_k``: a convex polygon, so the
overlap of two quadrilaterals is found by clipping (Sutherland-Hodgman) with half-planes. For
a pair of triangles (old ``T``, new ``U``) that no edge separates: ``P = T cap U`` (three
clips), then for each old quadrilateral ``P_i = P cap Q_i`` (two clips) and the first two new
ones ``P_i cap Q'_j`` (two more each); the third new quadrilateral takes the rest of ``P_i``.
Triangles present in both meshes with the same three nodes at the same positions overlap only
themselves, quadrilateral for quadrilateral, and skip the clipping.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

#: Polygon capacity of the clipping buffers. A convex polygon cut by a line gains at most one
#: vertex, so a triangle clipped by 7 half-planes has at most 10; round-off on a polygon with
#: vertices on the line can add a few more, and `_clip` never writes past the buffer.
_CAP = 32


@njit(cache=True)
def match_triangles(old_pts, old_tri, new_pts, new_tri, new_indptr, new_indices, old_match):
    """``old_match[t]``: the new triangle with the same nodes at the same positions, or -1."""
    for t in range(old_tri.shape[0]):
        a, b, c = old_tri[t, 0], old_tri[t, 1], old_tri[t, 2]
        old_match[t] = -1
        same_place = True
        for v in (a, b, c):
            if old_pts[v, 0] != new_pts[v, 0] or old_pts[v, 1] != new_pts[v, 1]:
                same_place = False
        if not same_place:
            continue
        for e in range(new_indptr[a], new_indptr[a + 1]):
            u = new_indices[e]
            hits = 0
            for k in range(3):
                w = new_tri[u, k]
                if w == a or w == b or w == c:
                    hits += 1
            if hits == 3:
                old_match[t] = u
                break


@njit(cache=True)
def _clip(px, py, m, ax, ay, dx, dy, sgn, qx, qy):
    """Clip polygon ``p[:m]`` to ``sgn * cross(d, x - a) >= 0``; result in ``q``, returns count."""
    k = 0
    if m == 0:
        return 0
    cap = qx.shape[0] - 1
    for i in range(m):
        if k >= cap:  # degenerate by round-off: the sliver lost is below the clip's precision
            break
        j = i + 1 if i + 1 < m else 0
        si = sgn * (dx * (py[i] - ay) - dy * (px[i] - ax))
        sj = sgn * (dx * (py[j] - ay) - dy * (px[j] - ax))
        if si >= 0.0:
            qx[k] = px[i]
            qy[k] = py[i]
            k += 1
        if (si >= 0.0) != (sj >= 0.0):
            s = si / (si - sj)
            qx[k] = px[i] + s * (px[j] - px[i])
            qy[k] = py[i] + s * (py[j] - py[i])
            k += 1
    return k


@njit(cache=True)
def _area(px, py, m):
    """Shoelace area of the polygon ``p[:m]`` (positive when counter-clockwise) [m^2]."""
    s = 0.0
    for i in range(m):
        j = i + 1 if i + 1 < m else 0
        s += px[i] * py[j] - px[j] * py[i]
    return 0.5 * s


@njit(cache=True)
def _median_lines(vx, vy, lines):
    """``lines[k] = (x, y, dx, dy)``: the median of triangle ``v`` through its vertex ``k``."""
    for k in range(3):
        b = (k + 1) % 3
        c = (k + 2) % 3
        lines[k, 0] = vx[k]
        lines[k, 1] = vy[k]
        lines[k, 2] = 0.5 * (vx[b] + vx[c]) - vx[k]
        lines[k, 3] = 0.5 * (vy[b] + vy[c]) - vy[k]


@njit(cache=True)
def _side_of(lines, j, x, y):
    """Sign (+1 or -1) of the side of median ``j`` on which the point ``(x, y)`` lies."""
    s = lines[j, 2] * (y - lines[j, 1]) - lines[j, 3] * (x - lines[j, 0])
    return 1.0 if s >= 0.0 else -1.0


@njit(cache=True)
def _quad_clip(px, py, m, vx, vy, lines, k, bx, by, qx, qy):
    """Clip ``p[:m]`` to the quadrilateral of vertex ``k`` of triangle ``v``; result in ``q``."""
    j1 = (k + 1) % 3
    j2 = (k + 2) % 3
    s1 = _side_of(lines, j1, vx[k], vy[k])
    s2 = _side_of(lines, j2, vx[k], vy[k])
    m1 = _clip(px, py, m, lines[j1, 0], lines[j1, 1], lines[j1, 2], lines[j1, 3], s1, bx, by)
    return _clip(bx, by, m1, lines[j2, 0], lines[j2, 1], lines[j2, 2], lines[j2, 3], s2, qx, qy)


@njit(cache=True)
def _separated(ax, ay, bx, by):
    """True when an edge of one counter-clockwise triangle has the other wholly on its outside.

    Two triangles whose interiors meet have no such edge (separating-axis theorem for convex
    polygons, the edges' normals being the candidate axes); touching along an edge or at a
    vertex counts as separated (no area in common).
    """
    for first in range(2):
        for k in range(3):
            k1 = (k + 1) % 3
            if first == 0:
                px, py, dx, dy = ax[k], ay[k], ax[k1] - ax[k], ay[k1] - ay[k]
            else:
                px, py, dx, dy = bx[k], by[k], bx[k1] - bx[k], by[k1] - by[k]
            outside = True
            for j in range(3):
                if first == 0:
                    c = dx * (by[j] - py) - dy * (bx[j] - px)
                else:
                    c = dx * (ay[j] - py) - dy * (ax[j] - px)
                if c > 0.0:
                    outside = False
                    break
            if outside:
                return True
    return False


@njit(cache=True)
def _candidate_grid(new_pts, new_tri, new_sel):
    """Bounding boxes of the triangles ``new_sel`` and a uniform grid over them.

    Returns ``(box, gx0, gx1, gy0, gy1, h, nx, ny, counts, members)``: the boxes
    ``(x0, x1, y0, y1)``, the grid's extent and cell size ``h`` (about the mean box size) and
    its cells' members in CSR form (``members[counts[c]:counts[c + 1]]``).
    """
    n_new = new_sel.shape[0]
    # bounding boxes of the new triangles and the grid
    box = np.empty((n_new, 4))
    size = 0.0
    for i in range(n_new):
        u = new_sel[i]
        x0 = min(new_pts[new_tri[u, 0], 0], new_pts[new_tri[u, 1], 0], new_pts[new_tri[u, 2], 0])
        x1 = max(new_pts[new_tri[u, 0], 0], new_pts[new_tri[u, 1], 0], new_pts[new_tri[u, 2], 0])
        y0 = min(new_pts[new_tri[u, 0], 1], new_pts[new_tri[u, 1], 1], new_pts[new_tri[u, 2], 1])
        y1 = max(new_pts[new_tri[u, 0], 1], new_pts[new_tri[u, 1], 1], new_pts[new_tri[u, 2], 1])
        box[i, 0], box[i, 1], box[i, 2], box[i, 3] = x0, x1, y0, y1
        size += max(x1 - x0, y1 - y0)
    gx0, gx1 = box[:, 0].min(), box[:, 1].max()
    gy0, gy1 = box[:, 2].min(), box[:, 3].max()
    h = size / n_new
    if not h > 0.0:
        h = 1.0
    while (gx1 - gx0) / h * ((gy1 - gy0) / h) > 4.0 * n_new + 16.0:
        h *= 2.0
    nx = int((gx1 - gx0) / h) + 1
    ny = int((gy1 - gy0) / h) + 1
    counts = np.zeros(nx * ny + 1, dtype=np.int64)
    for i in range(n_new):
        for cx in range(int((box[i, 0] - gx0) / h), int((box[i, 1] - gx0) / h) + 1):
            for cy in range(int((box[i, 2] - gy0) / h), int((box[i, 3] - gy0) / h) + 1):
                counts[cy * nx + cx + 1] += 1
    for c in range(nx * ny):
        counts[c + 1] += counts[c]
    fill = counts[:-1].copy()
    members = np.empty(counts[-1], dtype=np.int64)
    for i in range(n_new):
        for cx in range(int((box[i, 0] - gx0) / h), int((box[i, 1] - gx0) / h) + 1):
            for cy in range(int((box[i, 2] - gy0) / h), int((box[i, 3] - gy0) / h) + 1):
                members[fill[cy * nx + cx]] = i
                fill[cy * nx + cx] += 1
    return box, gx0, gx1, gy0, gy1, h, nx, ny, counts, members


@njit(cache=True)
def _clip_block(lo, hi, old_pts, old_tri, old_sel, new_pts, new_tri, new_sel, grid,
                old_node, new_node, area, start, stop):  # fmt: skip
    """Pieces of the old triangles ``old_sel[lo:hi]`` into rows ``start:stop`` of the outputs.

    Returns ``(end, pairs, full)``: the row after the last piece written, the overlapping
    pairs, and whether the rows ran out (the block is then to be redone with more room).
    """
    box, gx0, gx1, gy0, gy1, h, nx, ny, counts, members = grid
    n_new = new_sel.shape[0]
    stamp = np.full(n_new, -1, dtype=np.int64)
    count = start
    pairs = 0
    # buffers
    tx = np.empty(_CAP)
    ty = np.empty(_CAP)
    px = np.empty(_CAP)
    py = np.empty(_CAP)
    ax = np.empty(_CAP)
    ay = np.empty(_CAP)
    bx = np.empty(_CAP)
    by = np.empty(_CAP)
    cx_ = np.empty(_CAP)
    cy_ = np.empty(_CAP)
    qx = np.empty(_CAP)
    qy = np.empty(_CAP)
    old_lines = np.empty((3, 4))
    new_lines = np.empty((3, 4))
    ovx = np.empty(3)
    ovy = np.empty(3)
    nvx = np.empty(3)
    nvy = np.empty(3)
    for io in range(lo, hi):
        t = old_sel[io]
        ox0 = min(old_pts[old_tri[t, 0], 0], old_pts[old_tri[t, 1], 0], old_pts[old_tri[t, 2], 0])
        ox1 = max(old_pts[old_tri[t, 0], 0], old_pts[old_tri[t, 1], 0], old_pts[old_tri[t, 2], 0])
        oy0 = min(old_pts[old_tri[t, 0], 1], old_pts[old_tri[t, 1], 1], old_pts[old_tri[t, 2], 1])
        oy1 = max(old_pts[old_tri[t, 0], 1], old_pts[old_tri[t, 1], 1], old_pts[old_tri[t, 2], 1])
        if ox1 < gx0 or ox0 > gx1 or oy1 < gy0 or oy0 > gy1:
            continue
        # local coordinates about the old triangle's first vertex: the clipping round-off is
        # then relative to the triangle's size, not to the distance from the origin
        x_ref = old_pts[old_tri[t, 0], 0]
        y_ref = old_pts[old_tri[t, 0], 1]
        for k in range(3):
            ovx[k] = old_pts[old_tri[t, k], 0] - x_ref
            ovy[k] = old_pts[old_tri[t, k], 1] - y_ref
        _median_lines(ovx, ovy, old_lines)
        c0 = max(0, int((ox0 - gx0) / h))
        c1 = min(nx - 1, int((ox1 - gx0) / h))
        r0 = max(0, int((oy0 - gy0) / h))
        r1 = min(ny - 1, int((oy1 - gy0) / h))
        for cy in range(r0, r1 + 1):
            for cx in range(c0, c1 + 1):
                cell = cy * nx + cx
                for e in range(counts[cell], counts[cell + 1]):
                    i = members[e]
                    if stamp[i] == io:
                        continue
                    stamp[i] = io
                    if box[i, 1] < ox0 or box[i, 0] > ox1 or box[i, 3] < oy0 or box[i, 2] > oy1:
                        continue
                    u = new_sel[i]
                    for k in range(3):
                        nvx[k] = new_pts[new_tri[u, k], 0] - x_ref
                        nvy[k] = new_pts[new_tri[u, k], 1] - y_ref
                    if _separated(ovx, ovy, nvx, nvy):
                        continue
                    # P = T_old cap T_new: clip the old triangle by the new triangle's edges
                    for k in range(3):
                        tx[k] = ovx[k]
                        ty[k] = ovy[k]
                    m = 3
                    for k in range(3):
                        k1 = (k + 1) % 3
                        ex = nvx[k1] - nvx[k]
                        ey = nvy[k1] - nvy[k]
                        if k % 2 == 0:
                            m = _clip(tx, ty, m, nvx[k], nvy[k], ex, ey, 1.0, px, py)
                        else:
                            m = _clip(px, py, m, nvx[k], nvy[k], ex, ey, 1.0, tx, ty)
                    # after the three clips the result is in px, py
                    if m < 3 or not _area(px, py, m) > 0.0:
                        continue
                    pairs += 1
                    _median_lines(nvx, nvy, new_lines)
                    for ko in range(3):
                        mo = _quad_clip(px, py, m, ovx, ovy, old_lines, ko, bx, by, ax, ay)
                        if mo < 3 or not _area(ax, ay, mo) > 0.0:
                            continue
                        rest = _area(ax, ay, mo)
                        for kn in range(3):
                            if kn < 2:
                                mn = _quad_clip(
                                    ax, ay, mo, nvx, nvy, new_lines, kn, cx_, cy_, qx, qy
                                )
                                piece = _area(qx, qy, mn) if mn >= 3 else 0.0
                                rest -= max(piece, 0.0)
                            else:  # the third new quadrilateral holds the rest
                                piece = rest
                            if not piece > 0.0:
                                continue
                            if count == stop:
                                return count, pairs, True  # out of room: the caller retries
                            old_node[count] = old_tri[t, ko]
                            new_node[count] = new_tri[u, kn]
                            area[count] = piece
                            count += 1
    return count, pairs, False


#: Old triangles per block of `clipped_pieces`, and rows reserved per old triangle (6.7 pieces
#: each were measured after a shear band; a block that needs more is redone with room to spare).
_CLIP_BLOCK = 256
_ROWS_PER_TRIANGLE = 12


@njit(cache=True)
def _clip_blocks(old_pts, old_tri, old_sel, new_pts, new_tri, new_sel, grid, first, last,
                 old_node, new_node, area, end, pairs, full):  # fmt: skip
    """Blocks ``first:last`` serially (see `clipped_pieces`)."""
    n_old = old_sel.shape[0]
    rows = _CLIP_BLOCK * _ROWS_PER_TRIANGLE
    for b in range(first, last):
        lo, hi = b * _CLIP_BLOCK, min(n_old, (b + 1) * _CLIP_BLOCK)
        end[b], pairs[b], full[b] = _clip_block(
            lo, hi, old_pts, old_tri, old_sel, new_pts, new_tri, new_sel, grid,
            old_node, new_node, area, b * rows, (b + 1) * rows,
        )  # fmt: skip


@njit(cache=True, parallel=True)
def _clip_blocks_parallel(old_pts, old_tri, old_sel, new_pts, new_tri, new_sel, grid,
                          n_blocks, old_node, new_node, area, end, pairs, full):  # fmt: skip
    """`_clip_blocks` over the numba threads (each block writes its own rows)."""
    n_old = old_sel.shape[0]
    rows = _CLIP_BLOCK * _ROWS_PER_TRIANGLE
    for b in prange(n_blocks):
        lo, hi = b * _CLIP_BLOCK, min(n_old, (b + 1) * _CLIP_BLOCK)
        end[b], pairs[b], full[b] = _clip_block(
            lo, hi, old_pts, old_tri, old_sel, new_pts, new_tri, new_sel, grid,
            old_node, new_node, area, b * rows, (b + 1) * rows,
        )  # fmt: skip


@njit(cache=True)
def _gather_blocks(old_pts, old_tri, old_sel, new_pts, new_tri, new_sel, grid, n_blocks,
                   old_node, new_node, area, end, pairs, full):  # fmt: skip
    """Redo the blocks that ran out of rows with room to spare; pack all rows in block order."""
    n_old = old_sel.shape[0]
    rows = _CLIP_BLOCK * _ROWS_PER_TRIANGLE
    redone = {}  # block -> its rows, for the rare block that ran out
    for b in range(n_blocks):
        if full[b]:
            lo, hi = b * _CLIP_BLOCK, min(n_old, (b + 1) * _CLIP_BLOCK)
            room = rows
            again = True
            while again:
                room *= 4
                o = np.empty(room, dtype=np.int64)
                nn = np.empty(room, dtype=np.int64)
                a = np.empty(room)
                stop, pairs[b], again = _clip_block(
                    lo, hi, old_pts, old_tri, old_sel, new_pts, new_tri, new_sel, grid,
                    o, nn, a, 0, room,
                )  # fmt: skip
            redone[b] = (o[:stop], nn[:stop], a[:stop])
    total = 0
    for b in range(n_blocks):
        total += redone[b][0].shape[0] if full[b] else end[b] - b * rows
    out_o = np.empty(total, dtype=np.int64)
    out_n = np.empty(total, dtype=np.int64)
    out_a = np.empty(total)
    at = 0
    for b in range(n_blocks):
        if full[b]:
            o, nn, a = redone[b]
        else:
            o = old_node[b * rows : end[b]]
            nn = new_node[b * rows : end[b]]
            a = area[b * rows : end[b]]
        k = o.shape[0]
        out_o[at : at + k] = o
        out_n[at : at + k] = nn
        out_a[at : at + k] = a
        at += k
    return out_o, out_n, out_a, pairs.sum()


def clipped_pieces(old_pts, old_tri, old_sel, new_pts, new_tri, new_sel, parallel=False):
    """Overlap areas of the quadrilaterals of triangles ``old_sel`` with those of ``new_sel``.

    Returns ``(old_node, new_node, area, pairs)``: one row per non-empty piece (the old
    quadrilateral's node, the new one's, the overlap area [m^2]) and the number of triangle
    pairs that overlapped. Candidate pairs come from a uniform grid over the bounding boxes
    of the new triangles (cell about the mean box size). The old triangles are taken in blocks
    of ``_CLIP_BLOCK``, on the numba threads with ``parallel``; the rows come out in the same
    order either way (so the same floats downstream).
    """
    n_old, n_new = old_sel.shape[0], new_sel.shape[0]
    if n_new == 0 or n_old == 0:
        return np.empty(0, np.int64), np.empty(0, np.int64), np.empty(0), 0
    grid = _candidate_grid(new_pts, new_tri, new_sel)
    n_blocks = (n_old + _CLIP_BLOCK - 1) // _CLIP_BLOCK
    rows = n_blocks * _CLIP_BLOCK * _ROWS_PER_TRIANGLE
    o, n, a = np.empty(rows, np.int64), np.empty(rows, np.int64), np.empty(rows)
    end = np.empty(n_blocks, np.int64)
    pairs = np.empty(n_blocks, np.int64)
    full = np.empty(n_blocks, np.bool_)
    args = (old_pts, old_tri, old_sel, new_pts, new_tri, new_sel, grid)
    if parallel:
        _clip_blocks_parallel(*args, n_blocks, o, n, a, end, pairs, full)
    else:
        _clip_blocks(*args, 0, n_blocks, o, n, a, end, pairs, full)
    return _gather_blocks(*args, n_blocks, o, n, a, end, pairs, full)


@njit(cache=True)
def accumulate(
    old_tri,
    old_tri_area,
    match,
    piece_old,
    piece_new,
    piece_area,
    mass,
    old_area,
    old_roles,
    new_roles,
    new_mass,
    covered_mass,
    covered_old_area,
    covered_new_area,
    prescribed_exchange,
):
    """Add every piece's share ``mass[b] |piece| / |C_b|`` to its new node (rule 1).

    The pieces are the quadrilaterals of matched triangles (old triangle ``t`` with
    ``match[t] >= 0``: node to itself, a third of the area) and the clipped ``piece_*`` rows.
    Also sums, per node, the mass and the area of each old cell that went somewhere and the
    area of each new cell that was covered. Returns ``(to_prescribed, from_prescribed)``: the
    mass moved from free (role 1) to prescribed (role 2) nodes and back; the same split by
    prescribed node is added to ``prescribed_exchange`` (positive on the new prescribed node
    that received free mass, negative on the old prescribed node that gave mass to a free one).
    """
    to_p = 0.0
    from_p = 0.0
    for t in range(old_tri.shape[0]):
        if match[t] < 0:
            continue
        third = old_tri_area[t] / 3.0
        for k in range(3):
            b = old_tri[t, k]
            w = mass[b] * third / old_area[b]
            new_mass[b] += w
            covered_mass[b] += w
            covered_old_area[b] += third
            covered_new_area[b] += third
            if old_roles[b] == 1 and new_roles[b] == 2:
                to_p += w
                prescribed_exchange[b] += w
            elif old_roles[b] == 2 and new_roles[b] == 1:
                from_p += w
                prescribed_exchange[b] -= w
    for e in range(piece_old.shape[0]):
        b = piece_old[e]
        a = piece_new[e]
        w = mass[b] * piece_area[e] / old_area[b]
        new_mass[a] += w
        covered_mass[b] += w
        covered_old_area[b] += piece_area[e]
        covered_new_area[a] += piece_area[e]
        if old_roles[b] == 1 and new_roles[a] == 2:
            to_p += w
            prescribed_exchange[a] += w
        elif old_roles[b] == 2 and new_roles[a] == 1:
            from_p += w
            prescribed_exchange[b] -= w
    return to_p, from_p
