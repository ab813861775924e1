"""Slow numpy reference of one bond pass (docs/design.md, bonds), for testing the numba kernel."""

import numpy as np

INTACT, YIELDED, SEPARATED = 0, 1, 2


def reference_bond_pass(
    time, dt, position, velocity, spin, radius, bonds, table, rotation=True, viscous=True
):
    """Return (out, force, moment, state, mode) after one bond update, plain numpy per bond."""
    nb = bonds.n
    out = np.zeros((nb, 4))
    force = bonds.force.copy()
    moment = bonds.moment.copy()
    state = bonds.state.copy()
    mode = bonds.mode.copy()
    for b in range(nb):
        if state[b] == SEPARATED:
            continue
        i, j, k = bonds.i[b], bonds.j[b], bonds.bond_class[b]
        dxv = position[j] - position[i]
        d = np.hypot(*dxv)
        n = dxv / d
        s = np.array([-n[1], n[0]])
        ai = d * radius[i] / (radius[i] + radius[j])
        aj = d * radius[j] / (radius[i] + radius[j])
        g = velocity[j] - velocity[i]
        if rotation:
            g = g - (ai * spin[i] + aj * spin[j]) * s
            dw = spin[j] - spin[i]
            dphi = 0.5 * (spin[i] + spin[j]) * dt
        else:
            dw = 0.0
            dphi = np.dot(g, s) * dt / d
        # exact-norm rotation by the Cayley form of angle dphi
        h = 0.5 * dphi
        c, sn = (1 - h * h) / (1 + h * h), 2 * h / (1 + h * h)
        f = np.array([[c, -sn], [sn, c]]) @ force[b]
        gn, gs = g @ n, g @ s
        f = f + (table.ks[k] * (g - gn * n) + table.kn[k] * gn * n) * dt
        m = moment[b] + d * d * table.kr[k] * dw * dt
        fn, fs = f @ n, f @ s
        alpha, tphi = table.alpha[k], table.tan_phi[k]
        if state[b] == INTACT:
            fe = fn + 2 * alpha / d * abs(m)
            if fe > table.tensile_force[k]:
                state[b], mode[b] = YIELDED, 1
            elif abs(fs) > table.cohesion_force[k] - tphi * fe:
                state[b], mode[b] = YIELDED, 2
        if state[b] == YIELDED:
            if fn >= 0:
                state[b] = SEPARATED
                force[b] = 0.0
                moment[b] = 0.0
                continue
            if alpha > 0 and table.kr[k] > 0:
                cap = -fn * d / (2 * alpha)
                m = np.clip(m, -cap, cap)
            fe = fn + 2 * alpha / d * abs(m)
            if table.ks[k] > 0:
                fs = np.clip(fs, tphi * fe, -tphi * fe)
        force[b] = fn * n + fs * s
        moment[b] = m
        if viscous:
            fn = fn + table.eta_n[k] * gn
            fs = fs + table.eta_s[k] * gs
            m = m + d * d * table.eta_r[k] * dw
        ftot = fn * n + fs * s
        out[b] = [ftot[0], ftot[1], ai * fs + m, aj * fs - m]
    return out, force, moment, state, mode
