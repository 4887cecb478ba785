"""Slow, obvious references for the dem-run contact kernels (pure Python/numpy, no numba).

Written from docs/physics.md §3-§5, without sharing code with ``dem_run.kernels``: bisection for the JKR contact
radius, vector algebra for the tangential spring, O(N^2) loops over all pairs, closest point on a triangle by
projection and clamping onto the edges.
"""

from __future__ import annotations

import math

import numpy as np


def jkr_constants(R, E, g):
    """(delta_c, delta_min, a_min) of the EDEM JKR law."""
    ac = ((9 * math.pi * g * R * R / (2 * E)) * (0.75 - 1 / math.sqrt(2))) ** (1 / 3)
    dc = ac * ac / R - math.sqrt(4 * math.pi * g * ac / E)
    am = (math.pi * g * R * R / (4 * E)) ** (1 / 3)
    dm = am * am / R - math.sqrt(4 * math.pi * g * am / E)
    return dc, dm, am


def jkr_radius_bisect(delta, R, E, g, tol=1e-15):
    """Largest root a of delta = a^2/R - sqrt(4 pi g a/E), by bisection above the turning point."""
    _, _, am = jkr_constants(R, E, g)

    def f(a):
        return a * a / R - math.sqrt(4 * math.pi * g * a / E) - delta

    lo = am
    hi = max(2 * am, math.sqrt(R * max(delta, 0)) * 2 + 4 * am)
    while f(hi) < 0:
        hi *= 2
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if f(mid) > 0:
            hi = mid
        else:
            lo = mid
        if hi - lo < tol * hi:
            break
    return 0.5 * (lo + hi)


def normal_ref(model, delta, R, E, g, touched):
    """(active, a, F_el, F_rep, touched) as docs/physics.md §3 states it."""
    if model == 1 or g <= 0:
        if delta <= 0:
            return False, 0.0, 0.0, 0.0, 0
        a = math.sqrt(R * delta)
        f = 4 * E * a**3 / (3 * R)
        return True, a, f, f, 1
    dc, dm, _ = jkr_constants(R, E, g)
    if model == 2:
        if (touched == 0 and delta < 0) or delta <= dm:
            return False, 0.0, 0.0, 0.0, 0
    elif delta < dc:
        return False, 0.0, 0.0, 0.0, 0
    a = jkr_radius_bisect(delta, R, E, g)
    frep = 4 * E * a**3 / (3 * R)
    return True, a, frep - 4 * math.sqrt(math.pi * g * E * a**3), frep, 1


def contact_ref(model, flimit, dt, n, delta, vr, R, m, E, G, g, beta, mu, xi, touched=0):
    """Force on i of one contact: returns (force (3,), F_N, active, xi_new (3,), touched_new)."""
    n = np.asarray(n, float)
    vr = np.asarray(vr, float)
    xi = np.asarray(xi, float).copy()
    active, a, f_el, f_rep, touched = normal_ref(model, delta, R, E, g, touched)
    if not active:
        return np.zeros(3), 0.0, False, np.zeros(3), 0
    k = 2 * math.sqrt(5 / 6)
    eta_n = -k * beta * math.sqrt(2 * E * a * m)
    eta_t = -k * beta * math.sqrt(8 * G * a * m)
    st = 8 * G * a
    vn = float(vr @ n)
    vt = vr - vn * n
    mag = np.linalg.norm(xi)
    if mag > 0:
        xi = xi - (xi @ n) * n
        # rotate into the tangent plane keeping the length; a spring along the normal is dropped
        xi = xi * (mag / np.linalg.norm(xi)) if np.linalg.norm(xi) > 1e-6 * mag else np.zeros(3)  # |.|^2 > 1e-12
    xi = xi + vt * dt
    ft = -st * xi - eta_t * vt
    if flimit == 0:
        fN = f_rep
    elif flimit == 1:
        fN = abs(f_el + 6 * math.pi * g * R)
    else:
        fN = max(f_el, 0.0)
    if np.linalg.norm(ft) > mu * fN:
        ft = ft * (mu * fN / np.linalg.norm(ft))
        xi = -(ft + eta_t * vt) / st
    return (f_el - eta_n * vn) * n + ft, fN, True, xi, touched


def closest_point_ref(p, a, b, c):
    """Closest point on triangle abc to p: the plane projection if inside, else the best edge point."""
    p, a, b, c = (np.asarray(z, float) for z in (p, a, b, c))
    nrm = np.cross(b - a, c - a)
    nrm /= np.linalg.norm(nrm)
    q = p - ((p - a) @ nrm) * nrm
    inside = all(np.cross(v1 - v0, q - v0) @ nrm >= 0 for v0, v1 in ((a, b), (b, c), (c, a)))
    if inside:
        return q
    best, bd = None, np.inf
    for v0, v1 in ((a, b), (b, c), (c, a)):
        e = v1 - v0
        t = np.clip((p - v0) @ e / (e @ e), 0, 1)
        r = v0 + t * e
        d = np.linalg.norm(p - r)
        if d < bd:
            best, bd = r, d
    return best


def brute_force_sphere_forces(pos, vel, rad, mass, mat, pairs, model, flimit, dt):
    """Net contact force on every (single-sphere) body from an O(N^2) loop over all pairs, zero history,
    bodies not rotating. ``pairs`` is the engine's PairTable. Returns (forces (n, 3), contact set {(i, j)})."""
    n = len(pos)
    out = np.zeros((n, 3))
    touching = set()
    for i in range(n):
        for j in range(i + 1, n):
            d = pos[i] - pos[j]
            dist = np.linalg.norm(d)
            delta = rad[i] + rad[j] - dist
            nvec = d / dist
            R = rad[i] * rad[j] / (rad[i] + rad[j])
            ms = mass[i] * mass[j] / (mass[i] + mass[j])
            mi, mj = mat[i], mat[j]
            g = pairs.gamma[mi, mj] if model != 1 else 0.0
            f, _, act, _, _ = contact_ref(model, flimit, dt, nvec, delta, vel[i] - vel[j], R, ms,
                                          pairs.E_star[mi, mj], pairs.G_star[mi, mj], g, pairs.beta[mi, mj],
                                          pairs.mu[mi, mj], np.zeros(3))
            if act:
                touching.add((i, j))
                out[i] += f
                out[j] -= f
    return out, touching
