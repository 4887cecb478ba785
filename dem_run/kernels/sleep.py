"""Sleeping bodies: which bodies the step integrates and which contacts it evaluates (docs/dem_engine.md, Sleeping).

Every body has a state ``sstate`` (int8):

* ``AWAKE`` (2): integrated; all its contacts are evaluated.
* ``WATCHED`` (1): asleep (not integrated, at rest), but in the neighbour list of an awake body: all its contacts are
  evaluated, so that its net force is known every step and it wakes (``wake_by_force``) as soon as that force
  exceeds ``wake_force_fraction`` m g (it fell asleep below half of that).
* ``ASLEEP`` (0): at rest, not integrated; its contacts with other ``ASLEEP`` bodies are left out of the step (their
  histories stay as they were), and so are its planes and meshes when every sphere of its wall block sleeps.

The decisions are serial scans over the bodies and the neighbour list, made at fixed points of the trajectory: the
full decision (``sleep_decide``: who falls asleep, who wakes by the swept range of a mesh or by the speed of an awake
partner) every ``sleep_check_steps`` steps of the global step count, the watch (``sleep_watch``) after every list
rebuild, the row and block flags (``sleep_rows``) whenever the list or the states change. None of them depends on
the thread count or on how a run is cut into calls, so neither does the trajectory.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

ASLEEP, WATCHED, AWAKE = 0, 1, 2


@njit(cache=True)
def sleep_rows(sstate, s_body, nbr_ptr, nbr_j, mc_ptr, mc_out, s_row, blk_on, block):
    """Derived flags: ``s_row[i]`` = 1 where sphere i's list row holds a contact to evaluate (its body or a partner
    is not ASLEEP); ``blk_on[w]`` = 1 where wall block w (``block`` consecutive spheres) holds a sphere of a body
    that is not ASLEEP. The mesh outputs of ASLEEP spheres are cleared (they touch no mesh: a body in a mesh's
    reach is awake; the force pass leaves them out), so that the mesh totals never read a stale row."""
    ns = s_body.shape[0]
    for i in range(ns):
        on = sstate[s_body[i]] != ASLEEP
        if not on:
            for k in range(mc_ptr[i], mc_ptr[i + 1]):
                mc_out[k, 6] = 0.0
            for k in range(nbr_ptr[i], nbr_ptr[i + 1]):
                if sstate[s_body[nbr_j[k]]] != ASLEEP:
                    on = True
                    break
        s_row[i] = 1 if on else 0
    nblk = (ns + block - 1) // block
    for w in range(nblk):
        on = False
        for i in range(w * block, min(ns, (w + 1) * block)):
            if sstate[s_body[i]] != ASLEEP:
                on = True
                break
        blk_on[w] = 1 if on else 0


@njit(cache=True)
def sleep_watch(sstate, s_body, nbr_ptr, nbr_j):
    """Mark WATCHED every sleeping body that shares a list pair with an awake one, ASLEEP every other sleeper."""
    for b in range(sstate.shape[0]):
        if sstate[b] == WATCHED:
            sstate[b] = ASLEEP
    for i in range(s_body.shape[0]):
        bi = s_body[i]
        ai = sstate[bi] == AWAKE
        for k in range(nbr_ptr[i], nbr_ptr[i + 1]):
            bj = s_body[nbr_j[k]]
            aj = sstate[bj] == AWAKE
            if ai and not aj:
                sstate[bj] = WATCHED
            elif aj and not ai:
                sstate[bi] = WATCHED


@njit(cache=True)
def _max_speed(prof_ptr, prof_t, prof_v, m, ta, tb, col_all):
    """The largest |velocity| (``col_all``) or |column 0| of mesh m's profile over [ta, tb]: the profile is linear
    between knots, so the largest value lies at an end of the interval or at a knot inside it."""
    a = prof_ptr[m]
    e = prof_ptr[m + 1]
    best = 0.0
    for side in range(2):
        t = ta if side == 0 else tb
        if t <= prof_t[a]:
            k0, k1, s = a, a, 0.0
        elif t >= prof_t[e - 1]:
            k0, k1, s = e - 1, e - 1, 0.0
        else:
            k0 = a
            while k0 + 1 < e and prof_t[k0 + 1] <= t:
                k0 += 1
            k1 = k0 + 1
            dtk = prof_t[k1] - prof_t[k0]
            s = (t - prof_t[k0]) / dtk if dtk > 0.0 else 1.0
        u0 = prof_v[k0, 0] + s * (prof_v[k1, 0] - prof_v[k0, 0])
        u1 = prof_v[k0, 1] + s * (prof_v[k1, 1] - prof_v[k0, 1])
        u2 = prof_v[k0, 2] + s * (prof_v[k1, 2] - prof_v[k0, 2])
        best = max(best, math.sqrt(u0 * u0 + u1 * u1 + u2 * u2) if col_all else abs(u0))
    for k in range(a, e):
        if ta < prof_t[k] < tb:
            u0, u1, u2 = prof_v[k, 0], prof_v[k, 1], prof_v[k, 2]
            best = max(best, math.sqrt(u0 * u0 + u1 * u1 + u2 * u2) if col_all else abs(u0))
    return best


@njit(cache=True)
def mesh_reach(tri, tri_mesh, mesh_off, mesh_rot, col_rmax, prof_ptr, prof_t, prof_v, prof_w, nmesh, ta, tb, extra,
               lo, hi):
    """The cells of a grid over the domain [lo, hi] that a mesh may reach over [ta, tb]: ``(grid (nx, ny, nz) uint8,
    cell size)``. A cell is marked where it overlaps a triangle's bounding box now, grown by its mesh's largest speed
    (plus, for a hinged mesh, its largest angular speed times ``mesh_rot[m, col_rmax]``, the farthest vertex from
    the axis; 0 without a hinge) times tb - ta, plus ``extra``. Cells are half the smallest growth (at most ~4
    million of them), so the marked region follows the mesh's surface within one cell."""
    grow = np.empty(max(nmesh, 1))
    gmin = np.inf
    for m in range(nmesh):
        speed = _max_speed(prof_ptr, prof_t, prof_v, m, ta, tb, True)
        if mesh_rot[m, col_rmax] != 0.0:
            speed += _max_speed(prof_ptr, prof_t, prof_w, m, ta, tb, False) * mesh_rot[m, col_rmax]
        grow[m] = speed * (tb - ta) + extra
        gmin = min(gmin, grow[m])
    cell = max(0.5 * gmin, 1e-6) if nmesh > 0 else 1.0
    n = np.empty(3, np.int64)
    while True:
        total = 1.0
        for c in range(3):
            total *= math.floor((hi[c] - lo[c]) / cell) + 1.0
        if total <= 4.0e6:
            break
        cell *= 1.26
    for c in range(3):
        n[c] = int(math.floor((hi[c] - lo[c]) / cell)) + 1
    grid = np.zeros((n[0], n[1], n[2]), np.uint8)
    for t in range(tri.shape[0]):
        m = tri_mesh[t]
        a = np.empty(3, np.int64)
        b = np.empty(3, np.int64)
        for c in range(3):
            p_lo = min(tri[t, 0, c], tri[t, 1, c], tri[t, 2, c]) + mesh_off[m, c] - grow[m]
            p_hi = max(tri[t, 0, c], tri[t, 1, c], tri[t, 2, c]) + mesh_off[m, c] + grow[m]
            a[c] = min(max(int(math.floor((p_lo - lo[c]) / cell)), 0), n[c] - 1)
            b[c] = min(max(int(math.floor((p_hi - lo[c]) / cell)), 0), n[c] - 1)
        for ix in range(a[0], b[0] + 1):
            for iy in range(a[1], b[1] + 1):
                for iz in range(a[2], b[2] + 1):
                    grid[ix, iy, iz] = 1
    return grid, cell


@njit(cache=True)
def sleep_decide(fpar_s, t, dt, steps, x, v, L, omg, F, mass, b_reach, sstate, quiet, f_sleep,
                 s_body, s_x, s_rad, nbr_ptr, nbr_j, h_flag, reach, cell, lo, nmesh, planes_move, forces_known):
    """The decision made every ``steps`` steps; ``fpar_s`` = (sleep speed, sleep time, wake speed, force fraction,
    |g|, contact margin).

    1. A body whose centre lies in a cell a mesh may reach (``reach``, from ``mesh_reach`` with the bodies' largest
       reach in its growth; cells of size ``cell`` from ``lo``) or any body while a plane moves is awake, its quiet
       time 0.
    2. An awake body slower than the sleep speed (its spin times its reach included) with a net force below half
       the force fraction of its weight adds ``steps`` to its quiet time, otherwise the count restarts; once the
       quiet time reaches the sleep time it falls asleep: v = L = 0, and the force it slept with is kept. Not
       before the first force evaluation (``forces_known``): F is not known then.
    3. A sleeping body within contact range of an awake one whose surface moves at the contact point faster than
       the wake speed wakes.
    4. The watch (``sleep_watch``)."""
    vs, ts, vw, ff, g, margin = fpar_s[0], fpar_s[1], fpar_s[2], fpar_s[3], fpar_s[4], fpar_s[5]
    nb = x.shape[0]
    for b in range(nb):
        keep = planes_move
        if not keep and nmesh > 0:
            ix = min(max(int(math.floor((x[b, 0] - lo[0]) / cell)), 0), reach.shape[0] - 1)
            iy = min(max(int(math.floor((x[b, 1] - lo[1]) / cell)), 0), reach.shape[1] - 1)
            iz = min(max(int(math.floor((x[b, 2] - lo[2]) / cell)), 0), reach.shape[2] - 1)
            keep = reach[ix, iy, iz] != 0
        if keep:
            sstate[b] = AWAKE
            quiet[b] = 0
            continue
        if sstate[b] != AWAKE or not forces_known:
            continue
        sp = math.sqrt(v[b, 0] ** 2 + v[b, 1] ** 2 + v[b, 2] ** 2)
        spin = math.sqrt(omg[b, 0] ** 2 + omg[b, 1] ** 2 + omg[b, 2] ** 2) * b_reach[b]
        fn = math.sqrt(F[b, 0] ** 2 + F[b, 1] ** 2 + F[b, 2] ** 2)
        if sp < vs and spin < vs and fn < 0.5 * ff * mass[b] * g:
            quiet[b] += steps
            if quiet[b] * dt >= ts:
                sstate[b] = ASLEEP
                for c in range(3):
                    v[b, c] = 0.0
                    L[b, c] = 0.0
                    omg[b, c] = 0.0
                    f_sleep[b, c] = F[b, c]
        else:
            quiet[b] = 0
    for i in range(s_body.shape[0]):
        bi = s_body[i]
        ri = s_rad[i]
        for k in range(nbr_ptr[i], nbr_ptr[i + 1]):
            j = nbr_j[k]
            bj = s_body[j]
            ai = sstate[bi] == AWAKE
            if ai == (sstate[bj] == AWAKE):
                continue
            d0 = s_x[i, 0] - s_x[j, 0]
            d1 = s_x[i, 1] - s_x[j, 1]
            d2 = s_x[i, 2] - s_x[j, 2]
            dist = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
            if dist > ri + s_rad[j] + margin and h_flag[k] == 0:
                continue
            lever = ri - 0.5 * (ri + s_rad[j] - dist)
            inv = 1.0 / dist if dist > 0.0 else 0.0
            c0 = s_x[i, 0] - d0 * inv * lever
            c1 = s_x[i, 1] - d1 * inv * lever
            c2 = s_x[i, 2] - d2 * inv * lever
            a = bi if ai else bj
            sl = bj if ai else bi
            a0, a1, a2 = c0 - x[a, 0], c1 - x[a, 1], c2 - x[a, 2]
            u0 = v[a, 0] + omg[a, 1] * a2 - omg[a, 2] * a1
            u1 = v[a, 1] + omg[a, 2] * a0 - omg[a, 0] * a2
            u2 = v[a, 2] + omg[a, 0] * a1 - omg[a, 1] * a0
            if u0 * u0 + u1 * u1 + u2 * u2 > vw * vw:
                sstate[sl] = AWAKE
                quiet[sl] = 0
    sleep_watch(sstate, s_body, nbr_ptr, nbr_j)


@njit(cache=True)
def wake_by_force(F, mass, sstate, quiet, limit_per_kg):
    """Every step after the forces: a WATCHED body whose net force (every contact evaluated, the body at rest)
    exceeds ``limit_per_kg`` x its mass (the force fraction times |g|; it fell asleep below half of it) wakes at
    once: loaded by an awake neighbour, or its support gone. Returns how many woke."""
    n = 0
    for b in range(sstate.shape[0]):
        if sstate[b] == WATCHED:
            lim = limit_per_kg * mass[b]
            if F[b, 0] * F[b, 0] + F[b, 1] * F[b, 1] + F[b, 2] * F[b, 2] > lim * lim:
                sstate[b] = AWAKE
                quiet[b] = 0
                n += 1
    return n
