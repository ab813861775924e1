"""Closed-form references of the coupled cases: Terzaghi, Mandel, Lamé, Sneddon.

All in the 2D medium the lattice is: in-plane Lamé constants ``lam`` and ``shear`` [Pa] (for
the triangular lattice ``c12`` and ``c66`` of `solid.continuum`), stresses as force per in-plane
length per thickness [Pa], tension positive for stresses, pore pressure positive in
compression. The pore fluid has Biot coefficient 1 with incompressible grains, so the Biot
modulus is ``1 / M_b = phi / K_f`` (storage per unit volume of medium).

A 2D medium with constants ``(lam, shear)`` obeys the same in-plane equations as a plane-strain
3D medium with the same ``lam`` and ``shear`` (``eps_zz = 0``); `MandelConstants` uses that
equivalence to write Mandel's solution with the classical plane-strain constants.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq


# --- Terzaghi: 1D consolidation under a sudden load, drained top, undrained base ------------
def terzaghi_initial_pressure(
    load: float, constrained_modulus: float, porosity: float, fluid_bulk: float
) -> float:
    """Undrained pressure right after a sudden load ``p0 = sigma / (1 + phi M / K_f)`` [Pa].

    ``load`` is the applied compressive stress ``sigma`` [Pa] (> 0), ``constrained_modulus`` the
    skeleton's oedometric modulus ``M`` [Pa].
    """
    return load / (1.0 + porosity * constrained_modulus / fluid_bulk)


def terzaghi_consolidation_coefficient(
    mobility: float, constrained_modulus: float, porosity: float, fluid_bulk: float
) -> float:
    """``c_v = (k / mu) / (1 / M + phi / K_f)`` [m^2/s] (``mobility = k / mu`` [m^2/(Pa s)])."""
    return mobility / (1.0 / constrained_modulus + porosity / fluid_bulk)


def terzaghi_pressure(depth, time_factor: float, p0: float, height: float, terms: int = 400):
    """Pore pressure at ``depth`` below the drained top [m] at ``T_v = c_v t / H^2`` [Pa].

    ``p = sum_m (2 p0 / M) sin(M z / H) exp(-M^2 T_v)``, ``M = pi (2 m + 1) / 2``; ``H`` the
    drainage length (the column height: the base is undrained).
    """
    z = np.asarray(depth, dtype=np.float64) / height
    m = np.pi * (2 * np.arange(terms) + 1) / 2.0
    series = (2.0 / m)[:, None] * np.sin(np.outer(m, z)) * np.exp(-(m**2) * time_factor)[:, None]
    return p0 * series.sum(axis=0).reshape(np.shape(depth))


def terzaghi_degree(time_factor: float, terms: int = 400) -> float:
    """Average degree of consolidation ``U = 1 - sum_m (2 / M^2) exp(-M^2 T_v)`` [-]."""
    m = np.pi * (2 * np.arange(terms) + 1) / 2.0
    return float(1.0 - np.sum(2.0 / m**2 * np.exp(-(m**2) * time_factor)))


# --- Mandel: plane strain between rigid frictionless plates, drained sides -----------------
@dataclass(frozen=True)
class MandelConstants:
    """Classical plane-strain constants of a 2D medium with a pore fluid (Biot alpha = 1).

    Parameters
    ----------
    lam, shear : float
        In-plane Lamé constants of the drained skeleton [Pa].
    biot_modulus : float
        ``M_b = K_f / phi`` [Pa] (incompressible grains).
    mobility : float
        ``k / mu`` [m^2/(Pa s)].
    """

    lam: float
    shear: float
    biot_modulus: float
    mobility: float

    @property
    def poisson(self) -> float:
        """Drained plane-strain Poisson ratio ``nu = lam / (2 (lam + G))``."""
        return self.lam / (2.0 * (self.lam + self.shear))

    @property
    def bulk(self) -> float:
        """3D drained bulk modulus of the equivalent plane-strain medium ``lam + 2 G / 3``."""
        return self.lam + 2.0 * self.shear / 3.0

    @property
    def undrained_bulk(self) -> float:
        """``K_u = K + M_b`` [Pa]."""
        return self.bulk + self.biot_modulus

    @property
    def undrained_poisson(self) -> float:
        """``nu_u = (3 K_u - 2 G) / (2 (3 K_u + G))``."""
        ku, g = self.undrained_bulk, self.shear
        return (3 * ku - 2 * g) / (2 * (3 * ku + g))

    @property
    def skempton(self) -> float:
        """Skempton coefficient ``B = M_b / K_u``."""
        return self.biot_modulus / self.undrained_bulk

    @property
    def consolidation(self) -> float:
        """Mandel's consolidation coefficient ``c`` [m^2/s].

        ``c = 2 kappa B^2 G (1 - nu)(1 + nu_u)^2 / (9 (1 - nu_u)(nu_u - nu))``.
        """
        nu, nuu, b, g = self.poisson, self.undrained_poisson, self.skempton, self.shear
        return (
            2 * self.mobility * b**2 * g * (1 - nu) * (1 + nuu) ** 2 / (9 * (1 - nuu) * (nuu - nu))
        )

    def roots(self, count: int) -> np.ndarray:
        """The first ``count`` positive roots of ``tan a = (1 - nu) / (nu_u - nu) a``."""
        ratio = (1 - self.poisson) / (self.undrained_poisson - self.poisson)
        out = []
        for n in range(count):
            lo = n * np.pi + 1e-12
            hi = n * np.pi + np.pi / 2 - 1e-12
            out.append(
                brentq(
                    lambda a: math.sin(a) - ratio * a * math.cos(a),
                    lo + (1e-9 if n == 0 else 0),
                    hi,
                )
            )
        return np.array(out)


def mandel_pressure(
    x, time: float, half_load: float, half_width: float, c: MandelConstants, terms: int = 200
):
    """Mandel's pore pressure at ``x`` (from the centre) [Pa] at ``time`` [s].

    ``half_load`` is ``F``: the plates carry ``2 F`` per unit thickness over the width ``2 a``
    (mean compressive stress ``F / a``); ``half_width`` is ``a``.

    ``p = 2 F B (1 + nu_u) / (3 a) sum_n sin a_n / (a_n - sin a_n cos a_n)
    (cos(a_n x / a) - cos a_n) exp(-a_n^2 c t / a^2)``; at ``t = 0+`` it is the uniform
    undrained pressure ``F B (1 + nu_u) / (3 a)``.
    """
    xs = np.asarray(x, dtype=np.float64) / half_width
    a = c.roots(terms)
    coef = np.sin(a) / (a - np.sin(a) * np.cos(a))
    decay = np.exp(-(a**2) * c.consolidation * time / half_width**2)
    shape = np.cos(np.outer(a, xs)) - np.cos(a)[:, None]
    pre = 2 * half_load * c.skempton * (1 + c.undrained_poisson) / (3 * half_width)
    return (pre * (coef * decay) @ shape).reshape(np.shape(x))


def mandel_pressure_fd(
    x_out, times, half_load, half_width, c: MandelConstants, cells=400, steps=20000
):
    """Mandel's problem solved by finite differences of its 2D equations (a check of the series).

    Unknown ``p(x, t)`` on ``[0, a]`` (symmetric), plate strain ``eps(t)`` from the load balance
    ``eps = int p dx / (4 a (lam + G)) - 2 F (lam + 2 G) / (8 a G (lam + G))`` and storage
    ``(1 / (lam + 2 G) + 1 / M_b) dp/dt + 2 G / (lam + 2 G) deps/dt = kappa p''``, implicit in
    time with ``eps`` solved together; ``p(a) = 0``. Returns ``p`` at ``x_out`` for each time.
    """
    lam, g, mb, kap = c.lam, c.shear, c.biot_modulus, c.mobility
    a = half_width
    h = a / cells
    x = (np.arange(cells) + 0.5) * h  # cell centres; p = 0 at x = a
    s = 1.0 / (lam + 2 * g) + 1.0 / mb
    r = 2 * g / (lam + 2 * g)
    load = 2 * half_load
    # undrained start: eps0 with p0 uniform: solve the two relations at t = 0+
    # s p + r eps = 0 (no fluid has moved), eps = 2 a p / (4 a (lam + G)) - load coeff
    k1 = 2 * a / (4 * a * (lam + g))  # d eps / d p for uniform p (int over [-a, a])
    k0 = -load * (lam + 2 * g) / (8 * a * g * (lam + g))
    p0 = -r * k0 / (s + r * k1)
    p = np.full(cells, p0)
    eps = k0 + k1 * p0
    t_end = max(times)
    dt = t_end / steps
    # Laplacian with symmetry at 0 and Dirichlet 0 at a (cell-centred)
    main = np.full(cells, -2.0)
    main[0] = -1.0
    main[-1] = -3.0
    lap = (np.diag(main) + np.diag(np.ones(cells - 1), 1) + np.diag(np.ones(cells - 1), -1)) / h**2
    # eps_new = k0 + (2 h / (4 a (lam + G))) sum p_new (integral over [-a, a] = 2 h sum)
    w = np.full(cells, 2 * h / (4 * a * (lam + g)))
    a_mat = s * np.eye(cells) + r * np.outer(np.ones(cells), w) - dt * kap * lap
    inv = np.linalg.inv(a_mat)
    out = []
    t = 0.0
    targets = sorted(times)
    k = 0
    for _ in range(steps):
        rhs = s * p + r * eps - r * k0
        p = inv @ rhs
        eps = k0 + w @ p
        t += dt
        while k < len(targets) and t >= targets[k] - 1e-12 * t_end:
            out.append(np.interp(np.abs(x_out), np.append(x, a), np.append(p, 0.0)))
            k += 1
    return np.array(out), p0


# --- Lamé: thick cylinder under internal pressure ------------------------------------------
def lame_stresses(r, inner: float, outer: float, pressure: float):
    """Radial and hoop stress [Pa] (tension positive) of a ring under internal pressure.

    Ring ``a <= r <= b``, internal pressure ``p``, free outer surface:
    ``sigma_rr = -p a^2/(b^2 - a^2) (b^2/r^2 - 1)``, ``sigma_tt = p a^2/(b^2 - a^2) (b^2/r^2 + 1)``.
    """
    r = np.asarray(r, dtype=np.float64)
    f = pressure * inner**2 / (outer**2 - inner**2)
    return -f * (outer**2 / r**2 - 1.0), f * (outer**2 / r**2 + 1.0)


def lame_displacement(r, inner: float, outer: float, pressure: float, lam: float, shear: float):
    """Radial displacement [m] of the 2D ring under internal pressure.

    ``u = A r + C / r`` with ``2 (lam + G) A = p a^2 / (b^2 - a^2)`` and
    ``2 G C = p a^2 b^2 / (b^2 - a^2)``.
    """
    r = np.asarray(r, dtype=np.float64)
    f = pressure * inner**2 / (outer**2 - inner**2)
    return f / (2 * (lam + shear)) * r + f * outer**2 / (2 * shear) / r


# --- Sneddon: pressurised straight crack in an infinite plane -------------------------------
def sneddon_opening(x, half_length: float, pressure: float, lam: float, shear: float):
    """Opening [m] of a straight crack ``|x| < c`` under internal pressure ``p``.

    ``w = 4 p sqrt(c^2 - x^2) / E'`` with the 2D modulus ``E' = 4 G (lam + G) / (lam + 2 G)``.
    """
    x = np.asarray(x, dtype=np.float64)
    e2 = 4 * shear * (lam + shear) / (lam + 2 * shear)
    return 4 * pressure * np.sqrt(np.maximum(half_length**2 - x**2, 0.0)) / e2
