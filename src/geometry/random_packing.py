"""Random dense polydisperse disk packings filling a rectangle.

The packing is the jammed state of soft frictionless disks in a rigid box, found by energy
minimisation (FIRE) at a small prescribed confining pressure, then shrunk to zero overlap. The
kernels below are private numba functions on plain arrays; `random_packing` validates its
arguments, orchestrates them and returns a `Packing` in Morton order. Units SI ([m]).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from scipy.spatial import cKDTree

from .bonding import morton_order
from .packing import Packing

#: Recommended relative gap tolerance for `geometry.find_bonds` on a `random_packing`: pairs
#: whose gap is at most 1 % of the sum of their radii are bonded. With it the interior mean
#: coordination is at least 4 (measured 4.1-4.25, see `random_packing`).
RECOMMENDED_BOND_GAP = 1e-2

#: Allowed range of ``radius_max / radius_min``.
RADIUS_RATIO_RANGE = (1.0, 3.0)

_TARGET_OVERLAP = 1e-4  # mean contact overlap / contact distance at the confining pressure
_SCALE_WINDOW = 4e-3  # accepted excess radius scale s - 1 of the jammed packing
_PHI_GUESS = 0.835  # first guess of the packing fraction, sets the first number of disks
_MAX_ROUNDS = 20  # number-of-disks adjustment rounds before giving up


# ---------------------------------------------------------------------------------------------
# numba kernels (array-only)
# ---------------------------------------------------------------------------------------------


@njit(cache=True)
def _soft_disk_forces(x, r0, s, pair_i, pair_j, width, height, force, periodic=False):
    """Harmonic soft-disk forces of the pairs and the four walls; returns ``(energy, dU/ds)``.

    Disk ``i`` has radius ``s r0[i]``. For a pair with overlap ``ov = s (r0_i + r0_j) - d > 0``
    the energy is ``ov^2 / 2`` (unit stiffness) and the force pushes the disks apart along the
    centre line; a disk overlapping a wall of the box ``[0, width] x [0, height]`` by
    ``ov = s r0_i - (distance to the wall)`` gets ``ov^2 / 2`` likewise. ``force`` (n, 2) is
    overwritten with ``-dU/dx``; the returned ``dU/ds`` is the generalised force on the radius
    scale ``s``. With ``periodic`` the box is a periodic cell instead: pair vectors are taken
    as minimum images and there are no walls.
    """
    n = x.shape[0]
    force[:, :] = 0.0
    energy = 0.0
    du_ds = 0.0
    for b in range(pair_i.shape[0]):
        i = pair_i[b]
        j = pair_j[b]
        dx = x[j, 0] - x[i, 0]
        dy = x[j, 1] - x[i, 1]
        if periodic:
            dx -= width * np.round(dx / width)
            dy -= height * np.round(dy / height)
        sig0 = r0[i] + r0[j]
        sig = s * sig0
        d2 = dx * dx + dy * dy
        if d2 < sig * sig and d2 > 0.0:
            d = math.sqrt(d2)
            ov = sig - d
            energy += 0.5 * ov * ov
            du_ds += ov * sig0
            fx = ov * dx / d
            fy = ov * dy / d
            force[i, 0] -= fx
            force[i, 1] -= fy
            force[j, 0] += fx
            force[j, 1] += fy
    if periodic:
        return energy, du_ds
    for i in range(n):
        ri = s * r0[i]
        ov = ri - x[i, 0]
        if ov > 0.0:
            force[i, 0] += ov
            energy += 0.5 * ov * ov
            du_ds += ov * r0[i]
        ov = x[i, 0] + ri - width
        if ov > 0.0:
            force[i, 0] -= ov
            energy += 0.5 * ov * ov
            du_ds += ov * r0[i]
        ov = ri - x[i, 1]
        if ov > 0.0:
            force[i, 1] += ov
            energy += 0.5 * ov * ov
            du_ds += ov * r0[i]
        ov = x[i, 1] + ri - height
        if ov > 0.0:
            force[i, 1] -= ov
            energy += 0.5 * ov * ov
            du_ds += ov * r0[i]
    return energy, du_ds


@njit(cache=True)
def _fire_relax(
    x, v, r0, scale_state, fire_state, pair_i, pair_j, width, height,
    x_ref, s_ref, skin, target_force_s, mass_s, force_tol, force_tol_s, max_steps,
    centre_stiffness=0.0, periodic=False,
):  # fmt: skip
    """FIRE minimisation of ``U(x, s) - target_force_s * s`` over positions and radius scale.

    The radius scale ``s`` is a degree of freedom of mass ``mass_s``; at a minimum the disks
    are jammed with ``dU/ds = target_force_s``, a small confining pressure. ``mass_s <= 0``
    keeps ``s`` fixed (plain energy minimisation). Disk masses are 1.
    FIRE (Bitzek et al., PRL 97, 170201, 2006) with semi-implicit Euler steps.

    ``x`` (n, 2) and ``v`` (n, 2) are positions and velocities, ``scale_state = [s, v_s]``,
    ``fire_state = [dt, alpha, n_positive]``; all are updated in place. Stops when the largest
    disk force is below ``force_tol`` and ``|dU/ds - target_force_s| < force_tol_s`` (status
    0), when the pair list built at ``x_ref, s_ref`` with skin ``skin`` may miss a contact
    (status 1), or after ``max_steps`` steps (status 2). Returns ``(status, steps)``.
    ``centre_stiffness > 0`` adds a weak pull ``-centre_stiffness (x - box centre)`` on every
    disk (an isotropic inward compaction). ``periodic``: the box is a periodic cell
    (`_soft_disk_forces`).
    """
    n = x.shape[0]
    force = np.zeros((n, 2))
    dt_max = 0.25
    n_min = 5
    f_inc = 1.1
    f_dec = 0.5
    alpha_start = 0.1
    f_alpha = 0.99
    fixed_scale = mass_s <= 0.0
    root_m = math.sqrt(mass_s) if not fixed_scale else 1.0
    r0_max = 0.0
    for i in range(n):
        r0_max = max(r0_max, r0[i])
    dt = fire_state[0]
    alpha = fire_state[1]
    n_positive = int(fire_state[2])
    status = 2
    step = 0
    while step < max_steps:
        s = scale_state[0]
        energy, du_ds = _soft_disk_forces(x, r0, s, pair_i, pair_j, width, height, force, periodic)
        if centre_stiffness > 0.0:
            for i in range(n):
                force[i, 0] -= centre_stiffness * (x[i, 0] - 0.5 * width)
                force[i, 1] -= centre_stiffness * (x[i, 1] - 0.5 * height)
        # generalised coordinate sigma = s sqrt(mass_s) has unit mass
        f_sig = 0.0 if fixed_scale else (target_force_s - du_ds) / root_m
        f_max2 = 0.0
        for i in range(n):
            f_max2 = max(f_max2, force[i, 0] ** 2 + force[i, 1] ** 2)
        scale_ok = fixed_scale or abs(target_force_s - du_ds) < force_tol_s
        if f_max2 < force_tol * force_tol and scale_ok:
            status = 0
            break
        power = f_sig * scale_state[1]
        for i in range(n):
            power += force[i, 0] * v[i, 0] + force[i, 1] * v[i, 1]
        if power > 0.0:
            n_positive += 1
            if n_positive > n_min:
                dt = min(dt * f_inc, dt_max)
                alpha *= f_alpha
        else:
            n_positive = 0
            dt *= f_dec
            alpha = alpha_start
            v[:, :] = 0.0
            scale_state[1] = 0.0
        # semi-implicit Euler with FIRE velocity mixing
        v2 = 0.0
        f2 = f_sig * f_sig
        for i in range(n):
            v[i, 0] += dt * force[i, 0]
            v[i, 1] += dt * force[i, 1]
            v2 += v[i, 0] ** 2 + v[i, 1] ** 2
            f2 += force[i, 0] ** 2 + force[i, 1] ** 2
        scale_state[1] += dt * f_sig
        v2 += scale_state[1] ** 2
        if f2 > 0.0:
            mix = alpha * math.sqrt(v2 / f2)
            for i in range(n):
                v[i, 0] = (1.0 - alpha) * v[i, 0] + mix * force[i, 0]
                v[i, 1] = (1.0 - alpha) * v[i, 1] + mix * force[i, 1]
            scale_state[1] = (1.0 - alpha) * scale_state[1] + mix * f_sig
        disp2 = 0.0
        for i in range(n):
            x[i, 0] += dt * v[i, 0]
            x[i, 1] += dt * v[i, 1]
            dx = x[i, 0] - x_ref[i, 0]
            dy = x[i, 1] - x_ref[i, 1]
            disp2 = max(disp2, dx * dx + dy * dy)
        scale_state[0] += dt * scale_state[1] / root_m
        step += 1
        growth = max(0.0, scale_state[0] - s_ref) * 2.0 * r0_max
        if 2.0 * math.sqrt(disp2) + growth > skin:
            status = 1
            break
    fire_state[0] = dt
    fire_state[1] = alpha
    fire_state[2] = n_positive
    return status, step


# ---------------------------------------------------------------------------------------------
# orchestration
# ---------------------------------------------------------------------------------------------


def _candidate_pairs(x, r0, s, skin, box=None):
    """Pairs ``(i, j)`` whose surfaces are closer than ``skin`` at radius scale ``s``.

    ``box = (width, height)``: distances are minimum images in that periodic box.
    """
    if box is None:
        tree = cKDTree(x)
    else:
        tree = cKDTree(np.mod(x, box), boxsize=box)
    pairs = tree.query_pairs(2.0 * s * r0.max() + skin, output_type="ndarray")
    if pairs.shape[0] == 0:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty
    i = pairs[:, 0].astype(np.int64)
    j = pairs[:, 1].astype(np.int64)
    delta = x[j] - x[i]
    if box is not None:
        delta -= box * np.round(delta / box)
    d = np.linalg.norm(delta, axis=1)
    keep = d < s * (r0[i] + r0[j]) + skin
    i, j = i[keep], j[keep]
    order = np.lexsort((j, i))
    return np.ascontiguousarray(i[order]), np.ascontiguousarray(j[order])


def _jam(x, r0, s, width, height, max_steps, quench=True, force_tol_rel=5.0, periodic=False):
    """Relax disks ``(x, s r0)`` to a jammed state at the target confining pressure.

    With ``quench`` the disks are first relaxed at fixed ``s`` (a quench of an over-compressed
    random state); then the radius scale follows the pressure control of `_fire_relax`.
    Disks are put in Morton order before each stage for memory locality. Returns
    ``(x, r0, s, steps)`` with ``x, r0`` in the new order. ``periodic``: the box is a periodic
    cell (no walls, minimum-image pairs; positions are mapped back into it per stage).
    """
    box = np.array([width, height]) if periodic else None
    n = x.shape[0]
    mean_sq = float(np.mean(r0**2))
    mean_r0 = float(np.mean(r0))
    # about 2 n contacts of squared length (r0_i + r0_j)^2 ~ 4 <r0^2> each
    target_force_s = _TARGET_OVERLAP * 8.0 * mean_sq * n
    mass_s = 4e3 * mean_sq * n
    scale_state = np.array([s, 0.0])
    skin = 0.5 * mean_r0
    steps_done = 0
    stages = [(0.0, 1e-2 * mean_r0)] if quench else []
    stages.append((mass_s, force_tol_rel * _TARGET_OVERLAP * mean_r0))
    for stage_mass, force_tol in stages:
        if periodic:
            x = np.mod(x, box)
        order = morton_order(x)
        x = np.ascontiguousarray(x[order])
        r0 = np.ascontiguousarray(r0[order])
        v = np.zeros_like(x)
        fire_state = np.array([0.05, 0.1, 0.0])
        while steps_done < max_steps:
            pair_i, pair_j = _candidate_pairs(x, r0, scale_state[0], skin, box)
            status, steps = _fire_relax(
                x, v, r0, scale_state, fire_state, pair_i, pair_j, width, height,
                x.copy(), scale_state[0], skin, target_force_s, stage_mass, force_tol,
                0.05 * target_force_s, max_steps - steps_done, 0.0, periodic,
            )  # fmt: skip
            steps_done += steps
            if status == 0:
                break
            # adapt the skin: few steps per pair list -> wider skin, many -> narrower
            if steps < 20:
                skin = min(1.5 * skin, 1.0 * mean_r0)
            elif steps > 100:
                skin = max(skin / 1.5, 0.15 * mean_r0)
    return x, r0, float(scale_state[0]), steps_done


def _compact(x, radii, width, height, overlap_tolerance, max_steps):
    """Relax disks of fixed ``radii`` under a weak pull to the box centre, remove overlaps.

    The pull is set so that the mean contact overlap near the centre is about
    ``overlap_tolerance / 40`` of the mean radius. Returns new ``(x, radii)``.
    """
    mean_r = float(np.mean(radii))
    size = max(width, height)
    # pressure at the centre ~ stiffness size^2 / (16 mean_r) contact forces of ~ 2 mean_r overlap
    target = overlap_tolerance / 40.0 * mean_r
    centre_stiffness = 16.0 * target / size**2
    order = morton_order(x)
    x = np.ascontiguousarray(x[order])
    radii = np.ascontiguousarray(radii[order])
    v = np.zeros_like(x)
    scale_state = np.array([1.0, 0.0])
    fire_state = np.array([0.05, 0.1, 0.0])
    skin = 0.3 * mean_r
    steps_done = 0
    while steps_done < max_steps:
        pair_i, pair_j = _candidate_pairs(x, radii, 1.0, skin)
        status, steps = _fire_relax(
            x, v, radii, scale_state, fire_state, pair_i, pair_j, width, height,
            x.copy(), 1.0, skin, 0.0, 0.0, 0.02 * target, 1.0, max_steps - steps_done,
            centre_stiffness,
        )  # fmt: skip
        steps_done += steps
        if status == 0:
            break
    # push wall contacts back inside (a shift far below the pair tolerance), then trim pairs
    x = np.clip(x, radii[:, None], np.array([width, height]) - radii[:, None])
    radii = radii - _overlap_removal(x, radii, width, height, 0.5 * overlap_tolerance)
    return x, radii


def _trimmed_radii(x, radii, r_lo, width, height, residual_fraction):
    """Radii reduced by `_overlap_removal`, keeping them ``>= r_lo`` where the partner can give.

    A disk that would fall below ``r_lo`` keeps ``r_lo`` and its partners in the offending
    pairs lose the remaining excess instead. Disks may still end below ``r_lo`` (the caller
    checks); pair and wall overlaps are within bounds in every case.
    """
    trimmed = radii - _overlap_removal(x, radii, width, height, residual_fraction)
    short = trimmed < r_lo
    if not np.any(short):
        return trimmed
    wall_gap = np.minimum.reduce([x[:, 0], width - x[:, 0], x[:, 1], height - x[:, 1]])
    raised = np.where(short & (wall_gap >= r_lo), r_lo, trimmed)
    pair_i, pair_j = _candidate_pairs(x, raised, 1.0, 0.0)
    d = np.linalg.norm(x[pair_j] - x[pair_i], axis=1)
    allowed = residual_fraction * np.minimum(raised[pair_i], raised[pair_j])
    excess = np.maximum(raised[pair_i] + raised[pair_j] - d - allowed, 0.0)
    extra = np.zeros_like(raised)
    fixed = raised == r_lo
    # the raised disk keeps its radius, the partner takes the whole excess
    np.maximum.at(extra, pair_j[fixed[pair_i] & ~fixed[pair_j]],
                  excess[fixed[pair_i] & ~fixed[pair_j]])  # fmt: skip
    np.maximum.at(extra, pair_i[fixed[pair_j] & ~fixed[pair_i]],
                  excess[fixed[pair_j] & ~fixed[pair_i]])  # fmt: skip
    both = fixed[pair_i] & fixed[pair_j] & (excess > 0)
    raised = raised - extra
    if np.any(both):
        return trimmed  # two raised disks overlap: give up, the caller sees radii < r_lo
    return raised


def _overlap_removal(x, radii, width, height, residual_fraction):
    """Radius reductions that leave no pair overlap above ``residual_fraction min(r_i, r_j)``.

    Each disk loses half of the largest excess overlap of its pairs, and all of its excess over
    the walls (no wall overlap is kept), so that every pair and wall is within bounds after the
    reduction. Returns the reductions, shape (n,).
    """
    reduction = np.maximum.reduce(
        [radii - x[:, 0], x[:, 0] + radii - width, radii - x[:, 1], x[:, 1] + radii - height,
         np.zeros_like(radii)]
    )  # fmt: skip
    pair_i, pair_j = _candidate_pairs(x, radii, 1.0, 0.0)
    if pair_i.size:
        d = np.linalg.norm(x[pair_j] - x[pair_i], axis=1)
        allowed = residual_fraction * np.minimum(radii[pair_i], radii[pair_j])
        excess = np.maximum(radii[pair_i] + radii[pair_j] - d - allowed, 0.0)
        np.maximum.at(reduction, pair_i, 0.5 * excess)
        np.maximum.at(reduction, pair_j, 0.5 * excess)
    return reduction


def _void_centres(x, radii, width, height, count, rng, periodic=False):
    """Up to ``count`` well separated points of large clearance to the disks and walls.

    ``periodic``: the box is a periodic cell (minimum-image distances, no walls).
    """
    n_candidates = 64 * count + 256
    points = rng.uniform((0.0, 0.0), (width, height), size=(n_candidates, 2))
    k = min(8, x.shape[0])
    if periodic:
        box = np.array([width, height])
        tree = cKDTree(np.mod(x, box), boxsize=box)
    else:
        tree = cKDTree(x)
    dist, idx = tree.query(points, k=k)
    dist = dist.reshape(n_candidates, k)
    idx = idx.reshape(n_candidates, k)
    clearance = np.min(dist - radii[idx], axis=1)
    if not periodic:
        walls = np.minimum.reduce(
            [points[:, 0], width - points[:, 0], points[:, 1], height - points[:, 1]]
        )
        clearance = np.minimum(clearance, walls)
    # best candidate per cell of side 4 r_max, so that the chosen points are spread out
    cell_size = 4.0 * radii.max()
    cell = np.floor(points / cell_size).astype(np.int64)
    cell_id = cell[:, 0] * (int(height / cell_size) + 2) + cell[:, 1]
    order = np.lexsort((-clearance, cell_id))
    first = np.ones(order.size, dtype=bool)
    first[1:] = cell_id[order][1:] != cell_id[order][:-1]
    best = order[first]
    best = best[np.argsort(-clearance[best], kind="stable")][:count]
    return points[best]


def _check_finite_positive(name, value):
    if not (np.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")


def random_packing(
    width: float,
    height: float,
    radius_min: float,
    radius_max: float,
    seed: int | np.random.Generator = 0,
    *,
    overlap_tolerance: float = 1e-3,
    max_disks: int = 2_000_000,
) -> Packing:
    """Random dense polydisperse packing of disks filling ``[0, width] x [0, height]``.

    Algorithm (a jamming protocol for soft frictionless disks, cf. O'Hern et al., PRE 68,
    011306, 2003):

    1. Draw ``n = 0.84 width height / (pi <r^2>)`` radii ``r0`` uniformly in
       ``[radius_min, radius_max]`` and uniformly random centres (``numpy.random.Generator``
       seeded with ``seed``), with all radii scaled by ``s`` so that the disks would cover
       90 % of the box: a strongly over-compressed random state.
    2. Quench: minimise the harmonic overlap energy of the disks and the four rigid walls at
       fixed ``s`` with FIRE (Bitzek et al., PRL 97, 170201, 2006).
    3. Decompress: the radius scale ``s`` becomes a degree of freedom under a small prescribed
       confining pressure (mean contact overlap ``1e-4`` of the contact distance), and FIRE
       relaxes positions and ``s`` together to a jammed state at that pressure.
    4. Match the box: the jammed radii are ``s r0``; unless ``1 <= s <= 1 + w`` (window
       ``w = max(0.004, 1/n)``) and no radius would fall below ``radius_min`` in step 5,
       random disks are removed (too many) or disks are inserted at the largest voids (too
       few), the last one chosen by area to match the predicted need, and step 3 is repeated
       from the current state.
    5. Radii ``min(s r0, radius_max)`` minus a per-disk trim that removes every wall overlap
       and every pair overlap above ``overlap_tolerance / 2`` of the smaller radius (each disk
       loses half of its largest excess; a disk that would go below ``radius_min`` keeps it
       and its partner loses the excess). If the window was missed (only for small boxes),
       an inward compaction at fixed radii (a weak pull to the box centre) closes the uniform
       gaps and leaves the slack at the walls.
    6. Rattlers (disks with fewer than 3 neighbours within `RECOMMENDED_BOND_GAP`) move to the
       centre of their cage and grow to fill it, up to ``radius_max``; about 0.5-4 % of the
       disks, so the largest radii are slightly over-represented.
    7. Put the disks in Morton order (`geometry.morton_order`).

    The radii are thus uniform in ``[s radius_min, s radius_max]`` clipped at ``radius_max``
    (``1 <= s <= 1.004`` for 10^3 disks or more), apart from the rattlers of step 6; every
    radius lies in ``[radius_min, radius_max]``. Neighbour lists come from
    ``scipy.spatial.cKDTree`` with an adaptive skin; the FIRE loop is a serial numba kernel, so
    a packing depends only on ``seed`` and the arguments, not on the thread count.

    Measured (seed 0, square box, ratio 1:1.5 / 1:3): packing fraction 0.820 / 0.832 at 10^3
    disks, 0.840 / 0.842 at 10^4, 0.837 / 0.845 at 10^5; largest pair overlap
    ``overlap_tolerance / 2`` of the smaller radius, no wall overlap; interior mean
    coordination with ``find_bonds(packing, RECOMMENDED_BOND_GAP)`` 4.11-4.24. Wall time on
    one core: about 0.5-1 s for 10^3 disks, 1.5-4 s for 10^4, 45-70 s for 10^5 (the last on a
    loaded machine; one FIRE step costs about 1-2 ms at 10^5 disks).

    Parameters
    ----------
    width, height : float
        Size of the rectangle [m], each at least ``4 radius_max``.
    radius_min, radius_max : float
        Range of the disk radii [m], ``0 < radius_min <= radius_max <= 3 radius_min``.
    seed : int or numpy.random.Generator
        Seed of the random generator; the same seed gives the same packing.
    overlap_tolerance : float
        Largest allowed overlap of a pair, as a fraction of the smaller radius, in
        ``(0, 0.1]``; the packing keeps overlaps below half of it.
    max_disks : int
        Refuse a box that would need more disks than this (guards against unit mistakes).

    Returns
    -------
    Packing
        Disk centres [m] inside the rectangle (each at least its radius from every wall) and
        radii [m], in Morton order.

    Raises
    ------
    ValueError
        For a parameter outside its range; the message names it, its value and the range.
    """
    for name, value in (("width", width), ("height", height), ("radius_min", radius_min),
                        ("radius_max", radius_max)):  # fmt: skip
        _check_finite_positive(name, value)
    ratio = radius_max / radius_min
    lo, hi = RADIUS_RATIO_RANGE
    if not (lo <= ratio <= hi * (1.0 + 1e-12)):
        raise ValueError(
            f"radius_max / radius_min must be in [{lo:g}, {hi:g}], got {ratio:g} "
            f"(radius_min={radius_min!r}, radius_max={radius_max!r})"
        )
    if min(width, height) < 4.0 * radius_max:
        raise ValueError(
            f"width and height must be >= 4 radius_max = {4.0 * radius_max:g}, "
            f"got width={width!r}, height={height!r}"
        )
    if not (0.0 < overlap_tolerance <= 0.1):
        raise ValueError(f"overlap_tolerance must be in (0, 0.1], got {overlap_tolerance!r}")
    mean_sq = (radius_min**2 + radius_min * radius_max + radius_max**2) / 3.0
    n_disks = max(int(round(_PHI_GUESS * width * height / (np.pi * mean_sq))), 2)
    if n_disks > max_disks:
        raise ValueError(
            f"max_disks must be at least the number of disks the box needs, about {n_disks}, "
            f"got {max_disks} (check the units of width, height and the radii)"
        )
    rng = np.random.default_rng(seed)

    # work in units of the mean radius
    unit = 0.5 * (radius_min + radius_max)
    box_w, box_h = width / unit, height / unit
    r_lo, r_hi = radius_min / unit, radius_max / unit
    r0 = rng.uniform(r_lo, r_hi, n_disks)
    x = rng.uniform((0.0, 0.0), (box_w, box_h), size=(n_disks, 2))
    s = np.sqrt(0.9 * box_w * box_h / np.sum(np.pi * r0**2))
    max_steps = 200_000
    x, r0, s, _ = _jam(x, r0, s, box_w, box_h, max_steps)
    # one disk is about 1/n of the area: small packings need a wider window to hit
    window = max(_SCALE_WINDOW, 1.0 / n_disks)
    s_target = 1.0 + 0.5 * window
    best = None  # smallest valid scale seen, used if the window is never hit
    for round_index in range(_MAX_ROUNDS + 100):
        radii = _trimmed_radii(x, np.minimum(s * r0, r_hi), r_lo, box_w, box_h,
                               0.5 * overlap_tolerance)  # fmt: skip
        # effective scale: the smallest final radius must stay >= radius_min
        s_eff = min(s, float(np.min(radii / r0)))
        if s_eff >= 1.0:
            if s <= 1.0 + window:
                break
            if best is None or s < best[0]:
                best = (s, x.copy(), radii.copy())
            if round_index >= _MAX_ROUNDS:
                s, x, radii = best
                break
        area = np.pi * r0**2
        s_guess = s_eff if s_eff < 1.0 else s
        missing = np.sum(area) * ((s_guess / s_target) ** 2 - 1.0)  # > 0: insert, < 0: remove
        if missing < 0.0:
            x, r0 = _remove_area(x, r0, -missing, rng)
        else:
            x, r0 = _insert_area(x, r0, s, missing, r_lo, r_hi, box_w, box_h, rng)
        x, r0, s, _ = _jam(x, r0, s, box_w, box_h, max_steps, quench=False)
    else:
        raise RuntimeError(  # pragma: no cover - removing disks always ends the loop
            f"random_packing did not match the box (radius scale {s:g})"
        )
    radii = np.maximum(radii, r_lo)  # round-off only: s_eff >= 1 above
    if s > 1.0 + _SCALE_WINDOW:
        # the slack is spread as uniform gaps: close them by an inward compaction at fixed
        # radii, which moves the slack to the walls; keep it only if it is valid
        x_c, radii_c = _compact(x, radii, box_w, box_h, overlap_tolerance, max_steps)
        if np.all(radii_c >= r_lo):
            x, radii = x_c, radii_c
    x, radii = _fill_cages(x, radii, r_lo, r_hi, box_w, box_h)
    order = morton_order(x)
    radii = radii[order] * unit
    positions = np.clip(x[order] * unit, radii[:, None], [width, height] - radii[:, None])
    return Packing(positions, radii)


def _fill_cages(x, radii, r_lo, r_hi, width, height, periodic=False):
    """Move each rattler (fewer than 3 near contacts) to the centre of its cage and grow it.

    The centre is the point of largest clearance to the neighbouring disk surfaces and walls,
    found by gradient ascent on a soft minimum of the clearances; the disk then takes that
    clearance as its radius (within ``[r_lo, r_hi]``, and never smaller than before).
    ``periodic``: the box is a periodic cell (minimum images, no walls).
    """
    tol = RECOMMENDED_BOND_GAP
    box = np.array([width, height]) if periodic else None
    pair_i, pair_j = _candidate_pairs(x, radii, 1.0 + tol, 0.0, box)
    degree = np.bincount(np.concatenate([pair_i, pair_j]), minlength=x.shape[0])
    rattlers = np.flatnonzero(degree < 3)
    if rattlers.size == 0:
        return x, radii
    x = x.copy()
    radii = radii.copy()
    k = min(12, x.shape[0])
    # neighbours of the rattlers (the rattler itself excluded), fixed during the search
    tree = cKDTree(x, boxsize=box) if periodic else cKDTree(x)
    _, nbr = tree.query(x[rattlers], k=k)
    nbr = nbr.reshape(rattlers.size, k)[:, 1:]
    centres = x[nbr]
    if periodic:  # the images of the neighbours next to the rattler
        offset = centres - x[rattlers][:, None, :]
        centres = x[rattlers][:, None, :] + offset - box * np.round(offset / box)
    reach = radii[nbr]
    p = x[rattlers].copy()
    wall_normals = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
    temperature = 0.02 * r_lo
    step = 0.05 * r_lo
    for it in range(400):
        delta = p[:, None, :] - centres
        dist = np.linalg.norm(delta, axis=2)
        clear = dist - reach
        grads = delta / dist[:, :, None]
        if not periodic:
            walls = np.stack([p[:, 0], width - p[:, 0], p[:, 1], height - p[:, 1]], 1)
            clear = np.concatenate([clear, walls], axis=1)
            grads = np.concatenate(
                [grads, np.broadcast_to(wall_normals, (p.shape[0], 4, 2))], axis=1
            )
        weight = np.exp(-(clear - clear.min(axis=1, keepdims=True)) / temperature)
        weight /= weight.sum(axis=1, keepdims=True)
        direction = np.einsum("nk,nkd->nd", weight, grads)
        p += step * direction
        if it % 100 == 99:
            step *= 0.5
            temperature *= 0.5
    dist = np.linalg.norm(p[:, None, :] - centres, axis=2)
    clearance = np.min(dist - reach, axis=1)
    if periodic:
        p = np.mod(p, box)
    else:
        clearance = np.minimum(
            clearance,
            np.min(np.stack([p[:, 0], width - p[:, 0], p[:, 1], height - p[:, 1]], 1), axis=1),
        )
    grown = np.clip(clearance, r_lo, r_hi)
    moved = rattlers[grown >= radii[rattlers]]
    x_old, radii_old = x.copy(), radii.copy()
    better = grown >= radii[rattlers]
    x[moved] = p[better]
    radii[moved] = grown[better]
    # two neighbouring rattlers may have grown into each other: put such pairs back
    for _ in range(10):
        pair_i, pair_j = _candidate_pairs(x, radii, 1.0, 0.0, box)
        delta = x[pair_j] - x[pair_i]
        if periodic:
            delta -= box * np.round(delta / box)
        d = np.linalg.norm(delta, axis=1)
        bad = radii[pair_i] + radii[pair_j] - d > 1e-9 * np.minimum(radii[pair_i], radii[pair_j])
        bad &= np.isin(pair_i, moved) | np.isin(pair_j, moved)
        if not np.any(bad):
            break
        back = np.intersect1d(np.concatenate([pair_i[bad], pair_j[bad]]), moved)
        x[back] = x_old[back]
        radii[back] = radii_old[back]
        moved = np.setdiff1d(moved, back)
    return x, radii


def _remove_area(x, r0, area_to_remove, rng):
    """Remove random disks of total area close to ``area_to_remove`` (at least one disk)."""
    area = np.pi * r0**2
    candidates = rng.permutation(r0.size)
    cumulative = np.cumsum(area[candidates])
    k = int(np.searchsorted(cumulative, area_to_remove))  # the first k are below the target
    removed = list(candidates[:k])
    rest = area_to_remove - (cumulative[k - 1] if k else 0.0)
    others = candidates[k:]
    # the last one best matches the remaining area (or none if that is closer)
    best = others[np.argmin(np.abs(area[others] - rest))]
    if abs(area[best] - rest) < rest or not removed:
        removed.append(best)
    keep = np.ones(r0.size, dtype=bool)
    keep[removed] = False
    return np.ascontiguousarray(x[keep]), np.ascontiguousarray(r0[keep])


def _insert_area(x, r0, s, area_to_add, r_lo, r_hi, width, height, rng, periodic=False):
    """Insert disks of total area close to ``area_to_add`` at the largest voids."""
    radii_new = []
    remaining = area_to_add
    while remaining > 0.5 * np.pi * r_lo**2 or not radii_new:
        r = rng.uniform(r_lo, r_hi)
        if np.pi * r * r > remaining:
            r = float(np.clip(np.sqrt(remaining / np.pi), r_lo, r_hi))
        radii_new.append(r)
        remaining -= np.pi * r * r
    centres = _void_centres(x, s * r0, width, height, len(radii_new), rng, periodic)
    radii_new = np.array(radii_new[: centres.shape[0]])
    return (np.ascontiguousarray(np.vstack([x, centres])),
            np.ascontiguousarray(np.concatenate([r0, radii_new])))  # fmt: skip


def packing_fraction(packing: Packing, width: float, height: float) -> float:
    """Fraction of the rectangle ``[0, width] x [0, height]`` [m] covered by the disks."""
    return float(np.sum(np.pi * packing.radius**2) / (width * height))


def periodic_random_packing(
    width: float,
    height: float,
    radius_min: float,
    radius_max: float,
    seed: int | np.random.Generator = 0,
    *,
    overlap_tolerance: float = 1e-3,
    max_disks: int = 2_000_000,
) -> tuple[Packing, np.ndarray]:
    """Random dense polydisperse packing of disks in the periodic cell ``width x height``.

    The jamming protocol of `random_packing` (steps 1-4: an over-compressed random state,
    a FIRE quench, the decompression to a small confining pressure with the radius scale
    ``s`` as a degree of freedom, and disks removed or inserted at the largest voids until
    ``1 <= s <= 1 + w``), with minimum-image distances in the periodic cell instead of
    walls. The drawn radii ``r0`` are uniform in ``[radius_min, radius_max / (1 + w)]``
    (``w = max(0.004, 1/n)``), so the jammed radii ``s r0`` lie in ``[radius_min,
    radius_max]`` and touch: every pair overlap above ``overlap_tolerance / 2`` of the smaller
    radius is trimmed off (each disk loses half of its largest excess; radii then clipped
    into the range). Then, as step 6 of `random_packing`, the rattlers (fewer than three
    neighbours within `RECOMMENDED_BOND_GAP`) move to the centre of their cage and grow to fill
    it (minimum images, no walls); no inward compaction (step 5 needs walls; the cell has no
    slack to move). Disks in Morton order, centres inside
    ``[0, width) x [0, height)``. Bond it with
    ``geometry.find_periodic_bonds(packing, cell, RECOMMENDED_BOND_GAP)``.

    Parameters
    ----------
    width, height : float
        Size of the periodic cell [m], each at least ``8 radius_max`` (the contact search of
        a periodic model needs the cell to be more than twice its reach).
    radius_min, radius_max : float
        Range of the disk radii [m], ``0 < radius_min <= radius_max <= 3 radius_min``.
    seed : int or numpy.random.Generator
        Seed of the random generator; the same seed gives the same packing.
    overlap_tolerance : float
        Largest allowed pair overlap, as a fraction of the smaller radius, in ``(0, 0.1]``.
    max_disks : int
        Refuse a cell that would need more disks than this.

    Returns
    -------
    (Packing, cell)
        The disks and the cell matrix ``diag(width, height)`` (2, 2) [m].
    """
    for name, value in (("width", width), ("height", height), ("radius_min", radius_min),
                        ("radius_max", radius_max)):  # fmt: skip
        _check_finite_positive(name, value)
    ratio = radius_max / radius_min
    lo, hi = RADIUS_RATIO_RANGE
    if not (lo <= ratio <= hi * (1.0 + 1e-12)):
        raise ValueError(
            f"radius_max / radius_min must be in [{lo:g}, {hi:g}], got {ratio:g} "
            f"(radius_min={radius_min!r}, radius_max={radius_max!r})"
        )
    if min(width, height) < 8.0 * radius_max:
        raise ValueError(
            f"width and height must be >= 8 radius_max = {8.0 * radius_max:g} for a periodic "
            f"cell, got width={width!r}, height={height!r}"
        )
    if not (0.0 < overlap_tolerance <= 0.1):
        raise ValueError(f"overlap_tolerance must be in (0, 0.1], got {overlap_tolerance!r}")
    mean_sq = (radius_min**2 + radius_min * radius_max + radius_max**2) / 3.0
    n_disks = max(int(round(_PHI_GUESS * width * height / (np.pi * mean_sq))), 2)
    if n_disks > max_disks:
        raise ValueError(
            f"max_disks must be at least the number of disks the cell needs, about {n_disks}, "
            f"got {max_disks} (check the units of width, height and the radii)"
        )
    rng = np.random.default_rng(seed)
    unit = 0.5 * (radius_min + radius_max)
    box_w, box_h = width / unit, height / unit
    window = max(_SCALE_WINDOW, 1.0 / n_disks)
    r_lo, r_hi = radius_min / unit, radius_max / unit
    r_draw = r_hi / (1.0 + window)
    r0 = rng.uniform(r_lo, r_draw, n_disks)
    x = rng.uniform((0.0, 0.0), (box_w, box_h), size=(n_disks, 2))
    s = np.sqrt(0.9 * box_w * box_h / np.sum(np.pi * r0**2))
    max_steps = 200_000
    x, r0, s, _ = _jam(x, r0, s, box_w, box_h, max_steps, periodic=True)
    s_target = 1.0 + 0.5 * window
    for _ in range(_MAX_ROUNDS + 100):
        if 1.0 <= s <= 1.0 + window:
            break
        missing = np.sum(np.pi * r0**2) * ((s / s_target) ** 2 - 1.0)
        if missing < 0.0:
            x, r0 = _remove_area(x, r0, -missing, rng)
        else:
            x, r0 = _insert_area(x, r0, s, missing, r_lo, r_draw, box_w, box_h, rng, True)
        x, r0, s, _ = _jam(x, r0, s, box_w, box_h, max_steps, quench=False, periodic=True)
    else:
        raise RuntimeError(  # pragma: no cover
            f"periodic_random_packing did not match the cell (radius scale {s:g})"
        )
    box = np.array([box_w, box_h])
    x = np.mod(x, box)
    radii = s * r0
    pair_i, pair_j = _candidate_pairs(x, radii, 1.0, 0.0, box)
    if pair_i.size:
        delta = x[pair_j] - x[pair_i]
        delta -= box * np.round(delta / box)
        d = np.linalg.norm(delta, axis=1)
        allowed = 0.5 * overlap_tolerance * np.minimum(radii[pair_i], radii[pair_j])
        excess = np.maximum(radii[pair_i] + radii[pair_j] - d - allowed, 0.0)
        reduction = np.zeros_like(radii)
        np.maximum.at(reduction, pair_i, 0.5 * excess)
        np.maximum.at(reduction, pair_j, 0.5 * excess)
        radii = radii - reduction
    radii = np.clip(radii, r_lo, r_hi)
    x, radii = _fill_cages(x, radii, r_lo, r_hi, box_w, box_h, periodic=True)
    order = morton_order(x)
    positions = np.mod(x[order] * unit, [width, height])
    return Packing(positions, radii[order] * unit), np.diag([float(width), float(height)])
