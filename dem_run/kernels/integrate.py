"""The step loop: forces, integration, neighbour rebuilds and the stability watch, many steps per call.

``run_steps`` is the only entry point the engine calls; it advances up to ``ipar[I_NSTEPS]`` steps and returns
``(status, steps_done, info)``. Nothing in the loop allocates except a list rebuild (every few tens of steps).

Integrators (``ipar[I_INTEG]``):
* 0 ``euler`` (semi-implicit): F(x_n, v_n); v_{n+1} = v_n + F dt/m; x_{n+1} = x_n + v_{n+1} dt;
  L_{n+1} = L_n + T dt; q_{n+1} = exp(omega(q*, L_{n+1}) dt) q_n with q* = exp(omega(q_n, L_{n+1}) dt/2) q_n
  (midpoint rule: a torque-free asymmetric body keeps its energy to 1e-6 over 10^4 steps instead of drifting
  at first order; for spheres omega does not depend on q and this is the plain exponential update).
* 1 ``verlet`` (velocity Verlet): half kick with F_n, drift, F_{n+1} (velocity-dependent terms see v_{n+1/2}),
  half kick; the same midpoint rotation with L_{n+1/2}.
* 2 ``explicit-euler``: F(x_n, v_n); x_{n+1} = x_n + v_n dt; q by exp(omega_n dt); then v, L updated.
omega = R I^-1 R^T L (world angular momentum L, principal inertia I); the quaternion update is the exact
exponential of the rotation vector omega dt, renormalised.

Rolling friction (``ipar[I_ROLL]``):
* 0 ``edem`` (EDEM standard, default): each contact adds mu_r F_N |arm| to the body's rolling magnitude M; the
  torque -M u acts along the unit angular velocity u the body would have after this step's other torques, and is
  limited so that it never reverses the angular velocity along u within the step (it brings it to rest at most).
* 1 ``relative`` (LIGGGHTS ``rolling_friction cdt``): a sphere pair exchanges the torque mu_r F_N R* w/|w| with
  w = omega_i - omega_j, its component along the normal removed (-tau on i, +tau on j); a wall or mesh contact
  gives mu_r F_N |arm| omega/|omega|, normal part removed. No limit: the torque chatters at rest, as LIGGGHTS'.
  The pair torque needs p_out columns 7-9 (the engine allocates them in this mode only).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from dem_run.kernels import neighbors
from dem_run.kernels.contact import (
    MT_BETA,
    MT_E,
    MT_G,
    MT_GAMMA,
    MT_KJ,
    MT_MU,
    MT_MUR,
    MT_RT,
    contact_force_k,
    jkr_delta_c,
    pair_table,
)
from dem_run.kernels.mesh import contact_kept, sphere_on_triangle
from dem_run.kernels.sleep import mesh_reach, sleep_decide, sleep_rows, sleep_watch, wake_by_force

N_FPAR = 24
F_DT, F_GX, F_SKIN, F_MARGIN, F_LO, F_HI, F_WATCH, F_EFAC, F_TIME = 0, 1, 4, 5, 6, 9, 12, 13, 14
# sleeping (kernels/sleep.py): sleep speed [m/s], sleep time [s], wake speed [m/s], wake force fraction, and the
# distance [m] around a mesh's reach inside which bodies stay awake
F_SLEEP, F_WAKE_DIST = 16, 20
N_IPAR = 16
I_CONTACT, I_FLIMIT, I_INTEG, I_NSTEPS, I_CHECK, I_BUILD, I_FVALID, I_NMESH, I_ROLL = 0, 1, 2, 3, 4, 5, 6, 7, 8
# I_SLEEP: 1 with sleeping on; I_SLEEP_EVERY: steps between sleep decisions (of the global step count, which starts
# this call at I_STEP0); I_SLEEP_SYNC: at the start of the call, 1 re-derives the row and block flags (the list or
# the order changed), 2 the watch as well (the states changed); I_WALL_ALL: 1 evaluates every wall block at the
# first force pass (the frozen per-block plane sums are not valid: new order, new engine)
I_SLEEP, I_SLEEP_EVERY, I_STEP0, I_SLEEP_SYNC, I_WALL_ALL = 9, 10, 11, 12, 13

OK, NAN, OVERLAP, ESCAPE, ENERGY, OVERFLOW_PAIRS, OVERFLOW_MESH = 0, 1, 2, 3, 4, 5, 6

# columns of ``mesh_rot`` (one row per mesh): a hinged mesh turns about the axis through ROT_HX (mesh frame, so the
# axis translates with the mesh) along the unit vector ROT_AX, by the angle ROT_ANG (ROT_ANG_REF at the last list
# build), at the angular speed ROT_W; ROT_RMAX is its farthest vertex from the axis, ROT_ON is 1 for a hinged mesh.
# A mesh without a hinge has a row of zeros and costs one comparison per step and per mesh contact.
ROT_AX, ROT_HX, ROT_ANG, ROT_ANG_REF, ROT_W, ROT_RMAX, ROT_ON = 0, 3, 6, 7, 8, 9, 10
N_ROT = 11

# mean spheres per task of the pair pass: pairs inside a block accumulate in place; in Morton order most pairs do
# (bed20k: see docs/dem_performance.md), and 1024 still gives ~100 tasks for 100,000 spheres
PAIR_BLOCK = 1024
# bodies / spheres per task of the parallel scans (the rebuild check, the watch)
SCAN_BLOCK = 4096


@njit(cache=True, inline="always")
def _quat_rotate(w, x, y, z, v0, v1, v2):
    """v + 2 w (u x v) + 2 u x (u x v) with u = (x, y, z): the rotation of v by the unit quaternion (w, u)."""
    c0 = y * v2 - z * v1
    c1 = z * v0 - x * v2
    c2 = x * v1 - y * v0
    return (v0 + 2.0 * (w * c0 + y * c2 - z * c1),
            v1 + 2.0 * (w * c1 + z * c0 - x * c2),
            v2 + 2.0 * (w * c2 + x * c1 - y * c0))


@njit(cache=True, inline="always")
def rotate(q, b, v0, v1, v2):
    """R(q_b) v."""
    return _quat_rotate(q[b, 0], q[b, 1], q[b, 2], q[b, 3], v0, v1, v2)


@njit(cache=True, inline="always")
def rotate_inv(q, b, v0, v1, v2):
    """R(q_b)^T v (the conjugate quaternion)."""
    return _quat_rotate(q[b, 0], -q[b, 1], -q[b, 2], -q[b, 3], v0, v1, v2)


@njit(cache=True, inline="always")
def omega_of(q, L, inertia, b):
    """World angular velocity of body b: R I^-1 R^T L (L / I for an isotropic body: spheres, most of a bed)."""
    i0 = inertia[b, 0]
    if i0 == inertia[b, 1] and i0 == inertia[b, 2]:
        return L[b, 0] / i0, L[b, 1] / i0, L[b, 2] / i0
    l0, l1, l2 = rotate_inv(q, b, L[b, 0], L[b, 1], L[b, 2])
    return rotate(q, b, l0 / inertia[b, 0], l1 / inertia[b, 1], l2 / inertia[b, 2])


@njit(cache=True, inline="always")
def omega_inv(q, L, inv_inertia, b):
    """omega_of from the inverse principal moments (multiplications where omega_of divides; the step loop's form)."""
    j0 = inv_inertia[b, 0]
    if j0 == inv_inertia[b, 1] and j0 == inv_inertia[b, 2]:
        return L[b, 0] * j0, L[b, 1] * j0, L[b, 2] * j0
    l0, l1, l2 = rotate_inv(q, b, L[b, 0], L[b, 1], L[b, 2])
    return rotate(q, b, l0 * j0, l1 * inv_inertia[b, 1], l2 * inv_inertia[b, 2])


@njit(cache=True)
def omega_all(q, L, inertia):
    nb = q.shape[0]
    out = np.empty((nb, 3))
    for b in range(nb):
        out[b, 0], out[b, 1], out[b, 2] = omega_of(q, L, inertia, b)
    return out


@njit(cache=True, parallel=True)
def omega_into(q, L, inv_inertia, out):
    for b_s in prange(q.shape[0]):
        b = np.uint64(b_s)
        out[b, 0], out[b, 1], out[b, 2] = omega_inv(q, L, inv_inertia, b)


@njit(cache=True, inline="always")
def quat_advance(q, b, w0, w1, w2, h, out, ob):
    """out[ob] = exp(omega h) q[b] (world-frame rotation applied on the left), renormalised."""
    w2n = w0 * w0 + w1 * w1 + w2 * w2
    qw, qx, qy, qz = q[b, 0], q[b, 1], q[b, 2], q[b, 3]
    x2 = 0.25 * w2n * h * h  # (half angle)^2
    # below a half angle of 1e-18 the rotation moves no component of q by more than 1e-18, under 1 % of an ulp of
    # the components that matter: q is kept (a bed under EDEM rolling friction holds most spheres at rest, where
    # the rolling limit leaves |omega| ~ 1e-15 rad/s)
    if x2 > 1e-36:
        if x2 < 2.5e-3:
            # half angle < 0.05: Taylor series of cos x and sin(x)/x to x^8 (next terms < 3e-21): no sqrt, sin, cos
            cw = 1.0 - x2 * (1.0 / 2.0 - x2 * (1.0 / 24.0 - x2 * (1.0 / 720.0 - x2 * (1.0 / 40320.0))))
            s = 0.5 * h * (1.0 - x2 * (1.0 / 6.0 - x2 * (1.0 / 120.0 - x2 * (1.0 / 5040.0 - x2 * (1.0 / 362880.0)))))
        else:
            wn = math.sqrt(w2n)
            half = 0.5 * wn * h
            cw = math.cos(half)
            s = math.sin(half) / wn
        dw, dx, dy, dz = cw, w0 * s, w1 * s, w2 * s
        nw = dw * qw - dx * qx - dy * qy - dz * qz
        nx = dw * qx + dx * qw + dy * qz - dz * qy
        ny = dw * qy - dx * qz + dy * qw + dz * qx
        nz = dw * qz + dx * qy - dy * qx + dz * qw
    else:
        nw, nx, ny, nz = qw, qx, qy, qz
    # renormalised by one Newton step for 1/sqrt about 1: the product of unit quaternions leaves |q|^2 = 1 + e with
    # e ~ 1e-16 (round-off), so the step's error (3/8) e^2 is far below round-off, with no sqrt and no division
    nn = 1.5 - 0.5 * (nw * nw + nx * nx + ny * ny + nz * nz)
    out[ob, 0] = nw * nn
    out[ob, 1] = nx * nn
    out[ob, 2] = ny * nn
    out[ob, 3] = nz * nn


@njit(cache=True, parallel=True)
def sphere_positions(x, q, s_body, s_off, s_x):
    for s_s in prange(s_x.shape[0]):
        s = np.uint64(s_s)
        b = np.uint64(s_body[s])
        o0, o1, o2 = rotate(q, b, s_off[s, 0], s_off[s, 1], s_off[s, 2])
        s_x[s, 0] = x[b, 0] + o0
        s_x[s, 1] = x[b, 1] + o1
        s_x[s, 2] = x[b, 2] + o2


@njit(cache=True)
def profile_velocity(prof_ptr, prof_t, prof_v, m, t):
    """Velocity of mesh m at time t: linear between knots, constant outside."""
    a = prof_ptr[m]
    e = prof_ptr[m + 1]
    if t <= prof_t[a]:
        return prof_v[a, 0], prof_v[a, 1], prof_v[a, 2]
    if t >= prof_t[e - 1]:
        return prof_v[e - 1, 0], prof_v[e - 1, 1], prof_v[e - 1, 2]
    k = a
    while k + 1 < e and prof_t[k + 1] <= t:
        k += 1
    dtk = prof_t[k + 1] - prof_t[k]
    s = (t - prof_t[k]) / dtk if dtk > 0.0 else 1.0
    return (prof_v[k, 0] + s * (prof_v[k + 1, 0] - prof_v[k, 0]),
            prof_v[k, 1] + s * (prof_v[k + 1, 1] - prof_v[k, 1]),
            prof_v[k, 2] + s * (prof_v[k + 1, 2] - prof_v[k, 2]))


@njit(cache=True)
def profile_displacement(prof_ptr, prof_t, prof_v, m, ta, tb):
    """Integral of the velocity profile of mesh m over [ta, tb]: exact, since the velocity is linear between
    knots and each piece is integrated by its midpoint value."""
    a = prof_ptr[m]
    e = prof_ptr[m + 1]
    d0 = 0.0
    d1 = 0.0
    d2 = 0.0
    t0 = ta
    for k in range(a, e + 1):
        t1 = prof_t[k] if k < e else tb
        if t1 <= t0:
            continue
        if t1 > tb:
            t1 = tb
        v0, v1, v2 = profile_velocity(prof_ptr, prof_t, prof_v, m, 0.5 * (t0 + t1))
        d0 += (t1 - t0) * v0
        d1 += (t1 - t0) * v1
        d2 += (t1 - t0) * v2
        t0 = t1
        if t0 >= tb:
            break
    return d0, d1, d2


@njit(cache=True)
def rotate_mesh(tri0, tri, tri_mesh, mesh_rot, m):
    """Set mesh m's triangles to its reference triangles turned by ROT_ANG about its hinge (Rodrigues' formula,
    from the reference each time, so the result depends on the angle alone: a resumed run sets the same
    coordinates)."""
    k0, k1, k2 = mesh_rot[m, ROT_AX], mesh_rot[m, ROT_AX + 1], mesh_rot[m, ROT_AX + 2]
    h0, h1, h2 = mesh_rot[m, ROT_HX], mesh_rot[m, ROT_HX + 1], mesh_rot[m, ROT_HX + 2]
    c = math.cos(mesh_rot[m, ROT_ANG])
    s = math.sin(mesh_rot[m, ROT_ANG])
    u = 1.0 - c
    r00, r01, r02 = c + u * k0 * k0, u * k0 * k1 - s * k2, u * k0 * k2 + s * k1
    r10, r11, r12 = u * k1 * k0 + s * k2, c + u * k1 * k1, u * k1 * k2 - s * k0
    r20, r21, r22 = u * k2 * k0 - s * k1, u * k2 * k1 + s * k0, c + u * k2 * k2
    for t in range(tri0.shape[0]):
        if tri_mesh[t] != m:
            continue
        for v in range(3):
            p0 = tri0[t, v, 0] - h0
            p1 = tri0[t, v, 1] - h1
            p2 = tri0[t, v, 2] - h2
            tri[t, v, 0] = h0 + r00 * p0 + r01 * p1 + r02 * p2
            tri[t, v, 1] = h1 + r10 * p0 + r11 * p1 + r12 * p2
            tri[t, v, 2] = h2 + r20 * p0 + r21 * p1 + r22 * p2


@njit(cache=True, parallel=True)
def _install_list(new_ptr, new_j, new_xi, new_a, new_f, n, nbr_ptr, nbr_j, h_xi, h_a, h_flag, s_x, x_ref):
    """Copy the rebuilt list and its histories into the engine's buffers, and the positions into x_ref, in
    parallel (~4 MB for 20k spheres: serial copies were a sixth of a rebuild at 2 threads)."""
    for k in prange(n):
        nbr_j[k] = new_j[k]
        h_xi[k, 0] = new_xi[k, 0]
        h_xi[k, 1] = new_xi[k, 1]
        h_xi[k, 2] = new_xi[k, 2]
        h_a[k] = new_a[k]
        h_flag[k] = new_f[k]
    for i in prange(s_x.shape[0]):
        nbr_ptr[i] = new_ptr[i]
        x_ref[i, 0] = s_x[i, 0]
        x_ref[i, 1] = s_x[i, 1]
        x_ref[i, 2] = s_x[i, 2]
    nbr_ptr[s_x.shape[0]] = new_ptr[s_x.shape[0]]


@njit(cache=True)
def _rebuild(fpar, s_x, s_rad, s_body, nbr_ptr, nbr_j, h_xi, h_a, h_flag, rev_ptr, rev_pair, x_ref,
             tri, tri_mesh, mesh_off, mesh_off_ref, mesh_rot, mc_ptr, mc_tri, mc_xi, mc_a, mc_flag):
    """Rebuild both lists around the current positions, carrying the history over; returns a status."""
    ns = s_x.shape[0]
    skin = fpar[F_SKIN]
    margin = fpar[F_MARGIN]
    rmax = 0.0
    for i in range(ns):
        rmax = max(rmax, s_rad[i])
    extra = margin + skin
    lo, cs, nc = neighbors.grid_for(s_x, 2.0 * rmax + extra, ns)
    cell_of, cell_start, cell_items = neighbors.bin_spheres(s_x, lo, cs, nc)
    new_ptr = np.empty(ns + 1, np.int64)
    new_j = np.empty(nbr_j.shape[0], nbr_j.dtype)
    n = neighbors.build_pairs(s_x, s_rad, s_body, cell_of, cell_start, cell_items, nc, extra, new_ptr, new_j)
    if n < 0:
        return OVERFLOW_PAIRS
    new_xi = np.empty((n, 3))
    new_a = np.empty(n)
    new_f = np.empty(n, h_flag.dtype)
    neighbors.merge_history(nbr_ptr, nbr_j, h_xi, h_a, h_flag, new_ptr, new_j, new_xi, new_a, new_f)
    nt = tri.shape[0]
    if nt > 0:
        tstart, titems = neighbors.bin_triangles(tri, tri_mesh, mesh_off, lo, cs, nc, rmax + extra)
        new_mptr = np.empty(ns + 1, np.int64)
        new_t = np.empty(mc_tri.shape[0], np.int64)
        m = neighbors.build_mesh_candidates(s_x, s_rad, cell_of, tstart, titems, tri, tri_mesh, mesh_off, extra,
                                            new_mptr, new_t)
        if m < 0:
            return OVERFLOW_MESH
        new_mxi = np.empty((m, 3))
        new_ma = np.empty(m)
        new_mf = np.empty(m, np.int64)
        neighbors.merge_history(mc_ptr, mc_tri, mc_xi, mc_a, mc_flag, new_mptr, new_t, new_mxi, new_ma, new_mf)
        mc_ptr[:] = new_mptr
        mc_tri[:m] = new_t[:m]
        mc_xi[:m] = new_mxi
        mc_a[:m] = new_ma
        mc_flag[:m] = new_mf
    _install_list(new_ptr, new_j, new_xi, new_a, new_f, n, nbr_ptr, nbr_j, h_xi, h_a, h_flag, s_x, x_ref)
    neighbors.build_reverse(nbr_ptr, nbr_j, ns, rev_ptr, rev_pair, PAIR_BLOCK)
    mesh_off_ref[:] = mesh_off
    for mm in range(mesh_rot.shape[0]):
        mesh_rot[mm, ROT_ANG_REF] = mesh_rot[mm, ROT_ANG]
    return OK


@njit(cache=True, inline="always")
def relative_rolling_torque(w0, w1, w2, n0, n1, n2, magnitude):
    """``magnitude`` w/|w| with its component along the unit normal n removed (zero if w = 0)."""
    wn = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
    if wn == 0.0:
        return 0.0, 0.0, 0.0
    c = magnitude / wn
    t0, t1, t2 = c * w0, c * w1, c * w2
    tn = t0 * n0 + t1 * n1 + t2 * n2
    return t0 - tn * n0, t1 - tn * n1, t2 - tn * n2


@njit(cache=True, inline="always")
def add_wall_rolling(s_ext, i, roll, omg, b, n0, n1, n2, magnitude):
    """A wall or mesh contact's rolling term for sphere i of body b: EDEM adds ``magnitude`` (mu_r F_N |arm|) to
    the body's rolling magnitude; "relative" applies it at once against omega, normal part removed."""
    if roll == 0:
        s_ext[i, 6] += magnitude
    else:
        tr0, tr1, tr2 = relative_rolling_torque(omg[b, 0], omg[b, 1], omg[b, 2], n0, n1, n2, magnitude)
        s_ext[i, 3] -= tr0
        s_ext[i, 4] -= tr1
        s_ext[i, 5] -= tr2


@njit(cache=True, inline="always")
def cross(a0, a1, a2, f0, f1, f2):
    """a x f: the torque of force f at arm a."""
    return a1 * f2 - a2 * f1, a2 * f0 - a0 * f2, a0 * f1 - a1 * f0


@njit(cache=True, inline="always")
def add_wall_contact(s_ext, i, fx, fy, fz, a0, a1, a2, roll, omg, b, n0, n1, n2, magnitude):
    """A plane's or mesh's force on sphere i into its row of s_ext: the force, its torque about the body's COM
    (arm a), and the rolling torque of the given magnitude (add_wall_rolling)."""
    t0, t1, t2 = cross(a0, a1, a2, fx, fy, fz)
    s_ext[i, 0] += fx
    s_ext[i, 1] += fy
    s_ext[i, 2] += fz
    s_ext[i, 3] += t0
    s_ext[i, 4] += t1
    s_ext[i, 5] += t2
    add_wall_rolling(s_ext, i, roll, omg, b, n0, n1, n2, magnitude)


@njit(cache=True, inline="always")
def hinge_torque_along_axis(mesh_force, mesh_torque, mesh_rot, m):
    """The torque on mesh m about its hinge axis: (T - h x F) . axis, T being the torque about the mesh origin."""
    h0, h1, h2 = mesh_rot[m, ROT_HX], mesh_rot[m, ROT_HX + 1], mesh_rot[m, ROT_HX + 2]
    c0, c1, c2 = cross(h0, h1, h2, mesh_force[m, 0], mesh_force[m, 1], mesh_force[m, 2])
    return ((mesh_torque[m, 0] - c0) * mesh_rot[m, ROT_AX] + (mesh_torque[m, 1] - c1) * mesh_rot[m, ROT_AX + 1]
            + (mesh_torque[m, 2] - c2) * mesh_rot[m, ROT_AX + 2])


@njit(cache=True, parallel=True)
def compute_forces(fpar, ipar, mt, x, v, omg, F, T, Mroll, mass,
                   body_first, s_body, s_rad, s_mat, s_x, s_ext,
                   nbr_ptr, nbr_j, h_xi, h_a, h_flag, rev_ptr, rev_pair, p_out,
                   pl_p, pl_n, pl_v, pl_mat, pl_xi, pl_a, pl_flag, pl_part, pl_force,
                   tri, tri_mesh, tri_nbr, vt_ptr, vt_tri, tri_vid, mesh_mat, mesh_off, mesh_vel, mesh_rot,
                   mc_ptr, mc_tri, mc_xi, mc_a, mc_flag, mc_out, mesh_force, mesh_torque, sstate, s_row, blk_on):
    """All contact forces for the current positions; fills F, T (about each COM), Mroll and the wall totals.

    With sleeping on (ipar[I_SLEEP]) it leaves out the wall blocks whose bodies all sleep (``blk_on``; their plane
    sums in pl_part stay as they were), the ASLEEP spheres touching no plane, the list rows without a contact to
    evaluate (``s_row``), the pairs of two ASLEEP bodies and the gather of ASLEEP bodies (kernels/sleep.py)."""
    sleep_on = ipar[I_SLEEP] != 0
    skip_walls = sleep_on and ipar[I_WALL_ALL] == 0
    dt = fpar[F_DT]
    margin = fpar[F_MARGIN]
    model = ipar[I_CONTACT]
    flim = ipar[I_FLIMIT]
    roll = ipar[I_ROLL]
    ns = s_x.shape[0]
    nb = x.shape[0]
    npl = pl_p.shape[0]
    # --- planes and meshes, per sphere (each sphere owns its row of s_ext, zeroed here), in fixed blocks of
    # PAIR_BLOCK rows: each block sums its plane forces into its rows of pl_part (the wall totals then add
    # nblk_w * npl rows, not ns * npl)
    nblk_w = (ns + PAIR_BLOCK - 1) // PAIR_BLOCK
    for wb in prange(nblk_w):
        if skip_walls and blk_on[wb] == 0:
            continue
        for pp in range(npl):
            for c in range(3):
                pl_part[wb * npl + pp, c] = 0.0
        for i_s in range(wb * PAIR_BLOCK, min(ns, (wb + 1) * PAIR_BLOCK)):
            i = np.uint64(i_s)
            if sleep_on and sstate[np.uint64(s_body[i])] == 0:
                # an ASLEEP sphere that touches no plane adds nothing here (planes move only with every body awake;
                # it is out of every mesh's reach) and its row is not read: left out
                touching = False
                for p_s in range(npl):
                    if pl_flag[np.uint64(i_s * npl + p_s)] != 0:
                        touching = True
                if not touching:
                    continue
            for c in range(7):
                s_ext[i, c] = 0.0
            b = np.uint64(s_body[i])
            r = s_rad[i]
            mi = np.uint64(s_mat[i])
            for p_s in range(npl):
                p = np.uint64(p_s)
                kk = np.uint64(i_s * npl + p_s)
                dist = ((s_x[i, 0] - pl_p[p, 0]) * pl_n[p, 0] + (s_x[i, 1] - pl_p[p, 1]) * pl_n[p, 1]
                        + (s_x[i, 2] - pl_p[p, 2]) * pl_n[p, 2])
                delta = r - dist
                if delta < -margin and pl_flag[kk] == 0:
                    continue  # the wall total skips rows whose flag is 0
                n0, n1, n2 = pl_n[p, 0], pl_n[p, 1], pl_n[p, 2]
                c0 = s_x[i, 0] - n0 * dist
                c1 = s_x[i, 1] - n1 * dist
                c2 = s_x[i, 2] - n2 * dist
                a0, a1, a2 = c0 - x[b, 0], c1 - x[b, 1], c2 - x[b, 2]
                vr0 = v[b, 0] + omg[b, 1] * a2 - omg[b, 2] * a1 - pl_v[p, 0]
                vr1 = v[b, 1] + omg[b, 2] * a0 - omg[b, 0] * a2 - pl_v[p, 1]
                vr2 = v[b, 2] + omg[b, 0] * a1 - omg[b, 1] * a0 - pl_v[p, 2]
                mp = np.uint64(pl_mat[p])
                fx, fy, fz, fN, act = contact_force_k(model, flim, dt, n0, n1, n2, delta, vr0, vr1, vr2, r, mass[b],
                                                    mt[mi, mp, MT_E], mt[mi, mp, MT_G], mt[mi, mp, MT_GAMMA],
                                                    mt[mi, mp, MT_BETA], mt[mi, mp, MT_MU], mt[mi, mp, MT_KJ],
                                                    mt[mi, mp, MT_RT],
                                                    pl_xi, kk, pl_a, pl_flag)
                if act:
                    pw = np.uint64(wb * npl + p_s)
                    pl_part[pw, 0] += fx
                    pl_part[pw, 1] += fy
                    pl_part[pw, 2] += fz
                    add_wall_contact(s_ext, i, fx, fy, fz, a0, a1, a2, roll, omg, b, n0, n1, n2,
                                     mt[mi, mp, MT_MUR] * fN * math.sqrt(a0 * a0 + a1 * a1 + a2 * a2))
            tol2 = (1e-8 * r) ** 2
            k_lo = mc_ptr[i]
            k_hi = mc_ptr[i_s + 1]
            # pass 1: closest points and the region/duplicate rule (mc_out[k, 6] = 2: kept)
            for k in range(k_lo, k_hi):
                for c in range(8):
                    mc_out[k, c] = 0.0
                t = mc_tri[k]
                m = tri_mesh[t]
                px, py, pz, cx, cy, cz, reg = sphere_on_triangle(s_x, i, mesh_off, tri_mesh, tri, t)
                e0, e1, e2 = px - cx, py - cy, pz - cz
                dist = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
                keep = dist > 0.0 and (r - dist >= -margin or mc_flag[k] != 0)
                if keep:
                    keep = contact_kept(px, py, pz, tri, t, reg, cx, cy, cz, tri_nbr, tri_vid, vt_ptr, vt_tri, tol2)
                if keep:
                    for k2 in range(k_lo, k):
                        if mc_out[k2, 6] != 0.0 and tri_mesh[mc_tri[k2]] == m:
                            q0 = mc_out[k2, 3] - cx
                            q1 = mc_out[k2, 4] - cy
                            q2 = mc_out[k2, 5] - cz
                            if q0 * q0 + q1 * q1 + q2 * q2 <= tol2:
                                keep = False
                                break
                mc_out[k, 3] = cx
                mc_out[k, 4] = cy
                mc_out[k, 5] = cz
                if keep:
                    mc_out[k, 6] = 2.0
            # pass 2: a contact that moved to a neighbouring facet inherits the spring of the one it left
            for k in range(k_lo, k_hi):
                if mc_out[k, 6] == 0.0 or mc_flag[k] != 0:
                    continue
                m = tri_mesh[mc_tri[k]]
                for k2 in range(k_lo, k_hi):
                    if mc_out[k2, 6] == 0.0 and mc_flag[k2] != 0 and tri_mesh[mc_tri[k2]] == m:
                        mc_xi[k, 0] = mc_xi[k2, 0]
                        mc_xi[k, 1] = mc_xi[k2, 1]
                        mc_xi[k, 2] = mc_xi[k2, 2]
                        mc_a[k] = mc_a[k2]
                        mc_flag[k] = mc_flag[k2]
                        mc_flag[k2] = 0
                        break
            # pass 3: forces of the kept contacts; the others forget their history
            for k in range(k_lo, k_hi):
                if mc_out[k, 6] == 0.0:
                    mc_xi[k, 0] = 0.0
                    mc_xi[k, 1] = 0.0
                    mc_xi[k, 2] = 0.0
                    mc_a[k] = 0.0
                    mc_flag[k] = 0
                    continue
                mc_out[k, 6] = 0.0
                t = mc_tri[k]
                m = tri_mesh[t]
                cx, cy, cz = mc_out[k, 3], mc_out[k, 4], mc_out[k, 5]
                e0 = s_x[i, 0] - mesh_off[m, 0] - cx
                e1 = s_x[i, 1] - mesh_off[m, 1] - cy
                e2 = s_x[i, 2] - mesh_off[m, 2] - cz
                dist = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
                delta = r - dist
                n0, n1, n2 = e0 / dist, e1 / dist, e2 / dist
                a0 = cx + mesh_off[m, 0] - x[b, 0]
                a1 = cy + mesh_off[m, 1] - x[b, 1]
                a2 = cz + mesh_off[m, 2] - x[b, 2]
                mv0, mv1, mv2 = mesh_vel[m, 0], mesh_vel[m, 1], mesh_vel[m, 2]
                wm = mesh_rot[m, ROT_W]
                if wm != 0.0:
                    # a turning mesh's surface moves at v + w x (c - hinge) (docs/dem_engine.md, hinged meshes)
                    w0, w1, w2 = wm * mesh_rot[m, ROT_AX], wm * mesh_rot[m, ROT_AX + 1], wm * mesh_rot[m, ROT_AX + 2]
                    l0, l1, l2 = cx - mesh_rot[m, ROT_HX], cy - mesh_rot[m, ROT_HX + 1], cz - mesh_rot[m, ROT_HX + 2]
                    mv0 += w1 * l2 - w2 * l1
                    mv1 += w2 * l0 - w0 * l2
                    mv2 += w0 * l1 - w1 * l0
                vr0 = v[b, 0] + omg[b, 1] * a2 - omg[b, 2] * a1 - mv0
                vr1 = v[b, 1] + omg[b, 2] * a0 - omg[b, 0] * a2 - mv1
                vr2 = v[b, 2] + omg[b, 0] * a1 - omg[b, 1] * a0 - mv2
                mm = mesh_mat[m]
                fx, fy, fz, fN, act = contact_force_k(model, flim, dt, n0, n1, n2, delta, vr0, vr1, vr2, r, mass[b],
                                                    mt[mi, mm, MT_E], mt[mi, mm, MT_G], mt[mi, mm, MT_GAMMA],
                                                    mt[mi, mm, MT_BETA], mt[mi, mm, MT_MU], mt[mi, mm, MT_KJ],
                                                    mt[mi, mm, MT_RT],
                                                    mc_xi, k, mc_a, mc_flag)
                if not act:
                    continue
                mc_out[k, 0] = fx
                mc_out[k, 1] = fy
                mc_out[k, 2] = fz
                mc_out[k, 6] = 1.0
                mc_out[k, 7] = mt[mi, mm, MT_MUR] * fN * math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
                add_wall_contact(s_ext, i, fx, fy, fz, a0, a1, a2, roll, omg, b, n0, n1, n2, mc_out[k, 7])
    # --- sphere-sphere: one pass per pair over ceil(ns / PAIR_BLOCK) blocks of consecutive spheres of equal work
    # (neighbors.block_start; one block per task). A pair whose both spheres lie in the block adds its force, torque
    # about each body's COM and rolling magnitude straight to both rows of s_ext; a pair that crosses blocks adds
    # i's share and leaves j's in its p_out row for the gather (the cross reverse list). Blocks do not depend on the
    # thread count, so neither do the sums.
    nblk = (ns + PAIR_BLOCK - 1) // PAIR_BLOCK
    for blk in prange(nblk):
        lo = neighbors.block_start(nbr_ptr, ns, nblk, blk)
        hi = neighbors.block_start(nbr_ptr, ns, nblk, blk + 1)
        for i_s in range(lo, hi):
            # unsigned indices: numba adds no negative-index wrap-around to their array accesses (~20 per contact)
            i = np.uint64(i_s)
            if sleep_on and s_row[i] == 0:
                continue
            bi = np.uint64(s_body[i])
            ri = s_rad[i]
            mi = np.uint64(s_mat[i])
            act_i = (not sleep_on) or sstate[bi] != 0
            for k_s in range(nbr_ptr[i], nbr_ptr[i_s + 1]):
                k = np.uint64(k_s)
                j_s = nbr_j[k]
                j = np.uint64(j_s)
                if not act_i and sstate[np.uint64(s_body[j])] == 0:
                    continue  # two ASLEEP bodies: left out, history kept
                d0 = s_x[i, 0] - s_x[j, 0]
                d1 = s_x[i, 1] - s_x[j, 1]
                d2 = s_x[i, 2] - s_x[j, 2]
                dsq = d0 * d0 + d1 * d1 + d2 * d2
                rj = s_rad[j]
                reach = ri + rj + margin
                # the range test on the squared distance: the ~half of the slots out of range skip the square root
                if dsq > reach * reach and h_flag[k] == 0:
                    continue  # out of range (flag 0: the gather skips the row)
                dist = math.sqrt(dsq)
                delta = ri + rj - dist
                bj = np.uint64(s_body[j])
                mj = np.uint64(s_mat[j])
                inv = 1.0 / dist
                n0 = d0 * inv
                n1 = d1 * inv
                n2 = d2 * inv
                lever = ri - 0.5 * delta
                c0 = s_x[i, 0] - n0 * lever
                c1 = s_x[i, 1] - n1 * lever
                c2 = s_x[i, 2] - n2 * lever
                ai0, ai1, ai2 = c0 - x[bi, 0], c1 - x[bi, 1], c2 - x[bi, 2]
                aj0, aj1, aj2 = c0 - x[bj, 0], c1 - x[bj, 1], c2 - x[bj, 2]
                vr0 = ((v[bi, 0] + omg[bi, 1] * ai2 - omg[bi, 2] * ai1)
                       - (v[bj, 0] + omg[bj, 1] * aj2 - omg[bj, 2] * aj1))
                vr1 = ((v[bi, 1] + omg[bi, 2] * ai0 - omg[bi, 0] * ai2)
                       - (v[bj, 1] + omg[bj, 2] * aj0 - omg[bj, 0] * aj2))
                vr2 = ((v[bi, 2] + omg[bi, 0] * ai1 - omg[bi, 1] * ai0)
                       - (v[bj, 2] + omg[bj, 0] * aj1 - omg[bj, 1] * aj0))
                R = ri * rj / (ri + rj)
                ms = mass[bi] * mass[bj] / (mass[bi] + mass[bj])
                fx, fy, fz, fN, act = contact_force_k(model, flim, dt, n0, n1, n2, delta, vr0, vr1, vr2, R, ms,
                                                    mt[mi, mj, MT_E], mt[mi, mj, MT_G], mt[mi, mj, MT_GAMMA],
                                                    mt[mi, mj, MT_BETA], mt[mi, mj, MT_MU], mt[mi, mj, MT_KJ],
                                                    mt[mi, mj, MT_RT],
                                                    h_xi, k, h_a, h_flag)
                if not act:
                    continue
                mr = mt[mi, mj, MT_MUR] * fN if roll == 0 else 0.0
                tr0 = tr1 = tr2 = 0.0
                if roll != 0:
                    tr0, tr1, tr2 = relative_rolling_torque(omg[bi, 0] - omg[bj, 0], omg[bi, 1] - omg[bj, 1],
                                                            omg[bi, 2] - omg[bj, 2], n0, n1, n2,
                                                            mt[mi, mj, MT_MUR] * fN * R)
                s_ext[i, 0] += fx
                s_ext[i, 1] += fy
                s_ext[i, 2] += fz
                s_ext[i, 3] += ai1 * fz - ai2 * fy - tr0
                s_ext[i, 4] += ai2 * fx - ai0 * fz - tr1
                s_ext[i, 5] += ai0 * fy - ai1 * fx - tr2
                if mr != 0.0:
                    # a one-sphere body's arm is |lever| (its centre is the COM; lever < 0 for a centre inside the
                    # other sphere); no square root for it
                    if body_first[bi + np.uint64(1)] - body_first[bi] == 1:
                        s_ext[i, 6] += mr * abs(lever)
                    else:
                        s_ext[i, 6] += mr * math.sqrt(ai0 * ai0 + ai1 * ai1 + ai2 * ai2)
                if j_s < hi:
                    s_ext[j, 0] -= fx
                    s_ext[j, 1] -= fy
                    s_ext[j, 2] -= fz
                    s_ext[j, 3] -= aj1 * fz - aj2 * fy - tr0
                    s_ext[j, 4] -= aj2 * fx - aj0 * fz - tr1
                    s_ext[j, 5] -= aj0 * fy - aj1 * fx - tr2
                    if mr != 0.0:
                        if body_first[bj + np.uint64(1)] - body_first[bj] == 1:
                            s_ext[j, 6] += mr * abs(dist - lever)
                        else:
                            s_ext[j, 6] += mr * math.sqrt(aj0 * aj0 + aj1 * aj1 + aj2 * aj2)
                else:
                    # force on i, contact point, mu_r F_N (and the relative rolling torque on i) for j's gather
                    p_out[k, 0] = fx
                    p_out[k, 1] = fy
                    p_out[k, 2] = fz
                    p_out[k, 3] = c0
                    p_out[k, 4] = c1
                    p_out[k, 5] = c2
                    p_out[k, 6] = mr
                    if roll != 0:
                        p_out[k, 7] = tr0
                        p_out[k, 8] = tr1
                        p_out[k, 9] = tr2
    # --- gather per body (sequential order inside a body: results independent of the thread count)
    g0, g1, g2 = fpar[F_GX], fpar[F_GX + 1], fpar[F_GX + 2]
    for b_s in prange(nb):
        b = np.uint64(b_s)
        if sleep_on and sstate[b] == 0:
            continue  # an ASLEEP body's force is not needed (its rows were not all evaluated)
        f0 = mass[b] * g0
        f1 = mass[b] * g1
        f2 = mass[b] * g2
        t0 = 0.0
        t1 = 0.0
        t2 = 0.0
        mr = 0.0
        xb0, xb1, xb2 = x[b, 0], x[b, 1], x[b, 2]
        for s_s in range(body_first[b], body_first[b_s + 1]):
            s = np.uint64(s_s)
            f0 += s_ext[s, 0]
            f1 += s_ext[s, 1]
            f2 += s_ext[s, 2]
            t0 += s_ext[s, 3]
            t1 += s_ext[s, 4]
            t2 += s_ext[s, 5]
            mr += s_ext[s, 6]
            # the pairs from another block where s is j: force and pair torque reversed
            for q in range(rev_ptr[s], rev_ptr[s_s + 1]):
                k = np.uint64(rev_pair[q])
                if h_flag[k] == 0:
                    continue
                fx, fy, fz = -p_out[k, 0], -p_out[k, 1], -p_out[k, 2]
                a0, a1, a2 = p_out[k, 3] - xb0, p_out[k, 4] - xb1, p_out[k, 5] - xb2
                f0 += fx
                f1 += fy
                f2 += fz
                t0 += a1 * fz - a2 * fy
                t1 += a2 * fx - a0 * fz
                t2 += a0 * fy - a1 * fx
                mr += p_out[k, 6] * math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
                if roll != 0:
                    t0 += p_out[k, 7]
                    t1 += p_out[k, 8]
                    t2 += p_out[k, 9]
        F[b, 0] = f0
        F[b, 1] = f1
        F[b, 2] = f2
        T[b, 0] = t0
        T[b, 1] = t1
        T[b, 2] = t2
        Mroll[b] = mr
    # --- totals on the geometry (sequential: deterministic sums)
    for p in range(npl):
        pl_force[p, 0] = 0.0
        pl_force[p, 1] = 0.0
        pl_force[p, 2] = 0.0
    for wb in range(nblk_w):
        for p in range(npl):
            pl_force[p, 0] -= pl_part[wb * npl + p, 0]
            pl_force[p, 1] -= pl_part[wb * npl + p, 1]
            pl_force[p, 2] -= pl_part[wb * npl + p, 2]
    nmesh = mesh_force.shape[0]
    for m in range(nmesh):
        for c in range(3):
            mesh_force[m, c] = 0.0
            mesh_torque[m, c] = 0.0
    for k in range(mc_ptr[ns]):
        if mc_out[k, 6] != 0.0:
            m = tri_mesh[mc_tri[k]]
            fx, fy, fz = -mc_out[k, 0], -mc_out[k, 1], -mc_out[k, 2]
            cx, cy, cz = mc_out[k, 3], mc_out[k, 4], mc_out[k, 5]
            t0, t1, t2 = cross(cx, cy, cz, fx, fy, fz)
            mesh_force[m, 0] += fx
            mesh_force[m, 1] += fy
            mesh_force[m, 2] += fz
            mesh_torque[m, 0] += t0
            mesh_torque[m, 1] += t1
            mesh_torque[m, 2] += t2


@njit(cache=True, parallel=True)
def kick(x, q, v, L, F, T, Mroll, inv_mass, inv_inertia, h, sstate, sleep_on):
    """v += F h/m; L += T h, then the limited rolling torque (see the module docstring); inverse mass and moments.
    With ``sleep_on`` only the AWAKE bodies (sstate 2)."""
    for b_s in prange(x.shape[0]):
        if sleep_on and sstate[b_s] != 2:
            continue
        kick_body(q, v, L, F, T, Mroll, inv_mass, inv_inertia, h, np.uint64(b_s))


@njit(cache=True, inline="always")
def kick_body(q, v, L, F, T, Mroll, inv_mass, inv_inertia, h, b):
    """kick's update of body b (kick and advance_euler share it)."""
    im = h * inv_mass[b]
    v[b, 0] += F[b, 0] * im
    v[b, 1] += F[b, 1] * im
    v[b, 2] += F[b, 2] * im
    L[b, 0] += T[b, 0] * h
    L[b, 1] += T[b, 1] * h
    L[b, 2] += T[b, 2] * h
    rolling_limit(q, L, Mroll, inv_inertia, h, b)


@njit(cache=True, inline="always")
def rolling_limit(q, L, Mroll, inv_inertia, h, b):
    """The EDEM rolling torque -M u over h, limited so that it at most stops the spin along u (module docstring)."""
    M = Mroll[b]
    if M > 0.0:
        w0, w1, w2 = omega_inv(q, L, inv_inertia, b)
        wn = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
        if wn > 0.0:
            iw = 1.0 / wn
            u0, u1, u2 = w0 * iw, w1 * iw, w2 * iw
            j0 = inv_inertia[b, 0]
            if j0 == inv_inertia[b, 1] and j0 == inv_inertia[b, 2]:
                c = j0  # u^T I^-1 u of a unit u
            else:
                b0, b1, b2 = rotate_inv(q, b, u0, u1, u2)
                c = b0 * b0 * j0 + b1 * b1 * inv_inertia[b, 1] + b2 * b2 * inv_inertia[b, 2]
            mmax = wn / (h * c)
            if M > mmax:
                M = mmax
            L[b, 0] -= M * h * u0
            L[b, 1] -= M * h * u1
            L[b, 2] -= M * h * u2


@njit(cache=True, parallel=True)
def drift(x, q, v, L, inv_inertia, dt, midpoint, qtmp, sstate, sleep_on):
    """x += v dt; q advanced by the exact exponential (midpoint omega for ``midpoint``); inverse moments. With
    ``sleep_on`` only the AWAKE bodies."""
    for b_s in prange(x.shape[0]):
        if sleep_on and sstate[b_s] != 2:
            continue
        drift_body(x, q, v, L, inv_inertia, dt, midpoint, qtmp, np.uint64(b_s))


@njit(cache=True, inline="always")
def drift_body(x, q, v, L, inv_inertia, dt, midpoint, qtmp, b):
    """drift's update of body b (drift and advance_euler share it)."""
    x[b, 0] += v[b, 0] * dt
    x[b, 1] += v[b, 1] * dt
    x[b, 2] += v[b, 2] * dt
    w0, w1, w2 = omega_inv(q, L, inv_inertia, b)
    # an isotropic body's omega does not depend on q: its midpoint omega is the same (exact, not a shortcut)
    if midpoint and not (inv_inertia[b, 0] == inv_inertia[b, 1] and inv_inertia[b, 0] == inv_inertia[b, 2]):
        quat_advance(q, b, w0, w1, w2, 0.5 * dt, qtmp, b)
        w0, w1, w2 = omega_inv(qtmp, L, inv_inertia, b)
    quat_advance(q, b, w0, w1, w2, dt, q, b)


@njit(cache=True, parallel=True)
def advance_euler(x, q, v, L, F, T, Mroll, inv_mass, inv_inertia, dt, qtmp, body_first, s_off, s_x, omg, sstate,
                  sleep_on):
    """One semi-implicit Euler update in one pass over the bodies: kick (dt), drift (midpoint rotation), then the
    bodies' sphere centres and angular velocities; the same arithmetic as kick, drift, sphere_positions and
    omega_into one after the other (bit-identical), reading each body's state once instead of four times, which
    the memory-bound 2-thread step feels most. With ``sleep_on`` only the AWAKE bodies (a sleeper's centres and
    omega = 0 stay as they are)."""
    for b_s in prange(x.shape[0]):
        b = np.uint64(b_s)
        if sleep_on and sstate[b] != 2:
            continue
        kick_body(q, v, L, F, T, Mroll, inv_mass, inv_inertia, dt, b)
        drift_body(x, q, v, L, inv_inertia, dt, True, qtmp, b)
        s_lo = body_first[b]
        s_hi = body_first[b_s + 1]
        if s_hi - s_lo == 1 and s_off[np.uint64(s_lo), 0] == 0.0 and s_off[np.uint64(s_lo), 1] == 0.0 \
                and s_off[np.uint64(s_lo), 2] == 0.0:
            # a one-sphere body: its centre is the COM (rotating a zero offset gives exactly 0)
            s = np.uint64(s_lo)
            s_x[s, 0] = x[b, 0]
            s_x[s, 1] = x[b, 1]
            s_x[s, 2] = x[b, 2]
        else:
            for s_s in range(s_lo, s_hi):
                s = np.uint64(s_s)
                o0, o1, o2 = rotate(q, b, s_off[s, 0], s_off[s, 1], s_off[s, 2])
                s_x[s, 0] = x[b, 0] + o0
                s_x[s, 1] = x[b, 1] + o1
                s_x[s, 2] = x[b, 2] + o2
        omg[b, 0], omg[b, 1], omg[b, 2] = omega_inv(q, L, inv_inertia, b)


@njit(cache=True)
def _advance_meshes(prof_ptr, prof_t, prof_v, prof_w, mesh_off, mesh_rot, tri0, tri, tri_mesh, nmesh, t, dt):
    for m in range(nmesh):
        d0, d1, d2 = profile_displacement(prof_ptr, prof_t, prof_v, m, t, t + dt)
        mesh_off[m, 0] += d0
        mesh_off[m, 1] += d1
        mesh_off[m, 2] += d2
        if mesh_rot[m, ROT_ON] != 0.0:
            da, _, _ = profile_displacement(prof_ptr, prof_t, prof_w, m, t, t + dt)
            if da != 0.0:
                mesh_rot[m, ROT_ANG] += da
                rotate_mesh(tri0, tri, tri_mesh, mesh_rot, m)


@njit(cache=True)
def _set_mesh_vel(prof_ptr, prof_t, prof_v, prof_w, mesh_vel, mesh_rot, nmesh, t):
    for m in range(nmesh):
        mesh_vel[m, 0], mesh_vel[m, 1], mesh_vel[m, 2] = profile_velocity(prof_ptr, prof_t, prof_v, m, t)
        if mesh_rot[m, ROT_ON] != 0.0:
            mesh_rot[m, ROT_W] = profile_velocity(prof_ptr, prof_t, prof_w, m, t)[0]


@njit(cache=True, parallel=True)
def _largest_displacement(s_x, x_ref, v, omg, F, mass, s_body, s_off, dt, predict):
    """The largest sphere displacement since the last rebuild (with ``predict``, a bound that includes the coming
    step's motion): per block of SCAN_BLOCK spheres in parallel, then the largest of the blocks (a maximum is
    exact, so the decision does not depend on the thread count)."""
    ns = s_x.shape[0]
    nblk = (ns + SCAN_BLOCK - 1) // SCAN_BLOCK
    part = np.zeros(nblk + 1)
    for blk in prange(nblk):
        m = 0.0
        lo = blk * SCAN_BLOCK
        hi = min(ns, (blk + 1) * SCAN_BLOCK)
        if not predict:
            # the largest squared displacement, one square root at the end
            for s in range(lo, hi):
                d2 = ((s_x[s, 0] - x_ref[s, 0]) ** 2 + (s_x[s, 1] - x_ref[s, 1]) ** 2
                      + (s_x[s, 2] - x_ref[s, 2]) ** 2)
                if d2 > m:
                    m = d2
        else:
            for s in range(lo, hi):
                d = math.sqrt((s_x[s, 0] - x_ref[s, 0]) ** 2 + (s_x[s, 1] - x_ref[s, 1]) ** 2
                              + (s_x[s, 2] - x_ref[s, 2]) ** 2)
                b = s_body[s]
                h = 0.5 * dt / mass[b]
                u = math.sqrt((v[b, 0] + F[b, 0] * h) ** 2 + (v[b, 1] + F[b, 1] * h) ** 2
                              + (v[b, 2] + F[b, 2] * h) ** 2)
                w = math.sqrt(omg[b, 0] ** 2 + omg[b, 1] ** 2 + omg[b, 2] ** 2)
                o = math.sqrt(s_off[s, 0] ** 2 + s_off[s, 1] ** 2 + s_off[s, 2] ** 2)
                d += 1.05 * (u + 2.0 * w * o) * dt
                m = max(m, d)
        part[blk] = m
    r = 0.0
    for blk in range(nblk):
        r = max(r, part[blk])
    return r if predict else math.sqrt(r)


@njit(cache=True)
def _need_rebuild(s_x, x_ref, v, omg, F, mass, s_body, s_off, s_rad, mesh_off, mesh_off_ref, mesh_rot, prof_ptr,
                  prof_t, prof_v, prof_w, nmesh, t, dt, skin, predict):
    """Whether the lists must be rebuilt now so that they stay valid for this step's force evaluation.

    With ``predict`` (velocity Verlet, forces after the drift) the bound includes this step's motion."""
    dmax = _largest_displacement(s_x, x_ref, v, omg, F, mass, s_body, s_off, dt, predict)
    mmax = 0.0
    for m in range(nmesh):
        e0 = mesh_off[m, 0] - mesh_off_ref[m, 0]
        e1 = mesh_off[m, 1] - mesh_off_ref[m, 1]
        e2 = mesh_off[m, 2] - mesh_off_ref[m, 2]
        if predict:
            d0, d1, d2 = profile_displacement(prof_ptr, prof_t, prof_v, m, t, t + dt)
            e0 += d0
            e1 += d1
            e2 += d2
        e = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
        if mesh_rot[m, ROT_ON] != 0.0:
            # a turn by da moves no vertex farther than rmax |da| (the chord is shorter than the arc)
            da = mesh_rot[m, ROT_ANG] - mesh_rot[m, ROT_ANG_REF]
            if predict:
                da += profile_displacement(prof_ptr, prof_t, prof_w, m, t, t + dt)[0]
            e += abs(da) * mesh_rot[m, ROT_RMAX]
        mmax = max(mmax, e)
    return dmax + mmax > 0.5 * skin


@njit(cache=True)
def _contact_energy(delta, R, E, g):
    """Upper bound of the energy a contact can release: Hertz elastic energy plus the JKR well depth."""
    dp = max(delta, 0.0)
    u = 8.0 / 15.0 * E * math.sqrt(R) * dp**2.5
    if g > 0.0:
        u += 9.0 * math.pi * g * R * (-jkr_delta_c(R, E, g))
    return u


@njit(cache=True, parallel=True)
def _watch_scan(fpar, Es, gam, x, v, L, q, inertia, mass, s_rad, s_mat, s_x, nbr_ptr, nbr_j, h_flag,
                pl_p, pl_n, pl_mat, pl_flag, tri, tri_mesh, mesh_mat, mesh_off, mc_ptr, mc_tri, mc_flag):
    """The watch's scans, per block of SCAN_BLOCK bodies / spheres in parallel: ``(bad_body, ke, escape, pair_i,
    pair_j, pair_ratio, wall_i, wall_code, wall_ratio, store)``, each per block (index arrays -1 where none): the
    first non-finite body, the kinetic energy, the first sphere outside the bounds, the first pair and the first
    plane (code -1) or mesh (-2) contact beyond the overlap limit, in the serial loops' order, and the energy bound
    of the active contacts."""
    lo = fpar[F_LO:F_LO + 3]
    hi = fpar[F_HI:F_HI + 3]
    watch = fpar[F_WATCH]
    nb = x.shape[0]
    ns = s_x.shape[0]
    npl = pl_p.shape[0]
    nbb = (nb + SCAN_BLOCK - 1) // SCAN_BLOCK
    nbs = (ns + SCAN_BLOCK - 1) // SCAN_BLOCK
    bad_body = np.full(nbb + 1, -1, np.int64)
    ke = np.zeros(nbb + 1)
    for blk in prange(nbb):
        e = 0.0
        for b in range(blk * SCAN_BLOCK, min(nb, (blk + 1) * SCAN_BLOCK)):
            finite = True
            for d in range(3):
                if not (math.isfinite(x[b, d]) and math.isfinite(v[b, d]) and math.isfinite(L[b, d])):
                    finite = False
            if not finite:
                if bad_body[blk] < 0:
                    bad_body[blk] = b
                continue
            w0, w1, w2 = omega_of(q, L, inertia, b)
            e += 0.5 * mass[b] * (v[b, 0] ** 2 + v[b, 1] ** 2 + v[b, 2] ** 2)
            e += 0.5 * (w0 * L[b, 0] + w1 * L[b, 1] + w2 * L[b, 2])
        ke[blk] = e
    escape = np.full(nbs + 1, -1, np.int64)
    pair_i = np.full(nbs + 1, -1, np.int64)
    pair_j = np.full(nbs + 1, -1, np.int64)
    pair_ratio = np.zeros(nbs + 1)
    wall_i = np.full(nbs + 1, -1, np.int64)
    wall_code = np.zeros(nbs + 1, np.int64)
    wall_ratio = np.zeros(nbs + 1)
    store = np.zeros(nbs + 1)
    for blk in prange(nbs):
        st = 0.0
        for i in range(blk * SCAN_BLOCK, min(ns, (blk + 1) * SCAN_BLOCK)):
            if escape[blk] < 0:
                for d in range(3):
                    if s_x[i, d] < lo[d] or s_x[i, d] > hi[d]:
                        escape[blk] = i
            ri = s_rad[i]
            for k in range(nbr_ptr[i], nbr_ptr[i + 1]):
                if h_flag[k] == 0:
                    continue
                j = nbr_j[k]
                dd = math.sqrt((s_x[i, 0] - s_x[j, 0]) ** 2 + (s_x[i, 1] - s_x[j, 1]) ** 2
                               + (s_x[i, 2] - s_x[j, 2]) ** 2)
                delta = ri + s_rad[j] - dd
                rmin = min(ri, s_rad[j])
                if delta > watch * rmin and pair_i[blk] < 0:
                    pair_i[blk] = i
                    pair_j[blk] = j
                    pair_ratio[blk] = delta / rmin
                R = ri * s_rad[j] / (ri + s_rad[j])
                st += _contact_energy(delta, R, Es[s_mat[i], s_mat[j]], gam[s_mat[i], s_mat[j]])
            for p in range(npl):
                if pl_flag[i * npl + p] == 0:
                    continue
                dist = ((s_x[i, 0] - pl_p[p, 0]) * pl_n[p, 0] + (s_x[i, 1] - pl_p[p, 1]) * pl_n[p, 1]
                        + (s_x[i, 2] - pl_p[p, 2]) * pl_n[p, 2])
                if ri - dist > watch * ri and wall_i[blk] < 0:
                    wall_i[blk] = i
                    wall_code[blk] = -1
                    wall_ratio[blk] = (ri - dist) / ri
                st += _contact_energy(ri - dist, ri, Es[s_mat[i], pl_mat[p]], gam[s_mat[i], pl_mat[p]])
            for k in range(mc_ptr[i], mc_ptr[i + 1]):
                if mc_flag[k] == 0:
                    continue
                t = mc_tri[k]
                m = tri_mesh[t]
                px, py, pz, cx, cy, cz, reg = sphere_on_triangle(s_x, i, mesh_off, tri_mesh, tri, t)
                dist = math.sqrt((px - cx) ** 2 + (py - cy) ** 2 + (pz - cz) ** 2)
                if ri - dist > watch * ri and wall_i[blk] < 0:
                    wall_i[blk] = i
                    wall_code[blk] = -2
                    wall_ratio[blk] = (ri - dist) / ri
                mm = mesh_mat[m]
                st += _contact_energy(ri - dist, ri, Es[s_mat[i], mm], gam[s_mat[i], mm])
        store[blk] = st
    return bad_body, ke, escape, pair_i, pair_j, pair_ratio, wall_i, wall_code, wall_ratio, store


@njit(cache=True, inline="always")
def _first_found(per_block):
    """The first block whose entry of a _watch_scan index array is set (>= 0), or -1 (the last entry is spare)."""
    for blk in range(per_block.shape[0] - 1):
        if per_block[blk] >= 0:
            return blk
    return -1


@njit(cache=True)
def _watch(fpar, ipar, Es, gam, x, v, L, q, inertia, mass, s_body, s_rad, s_mat, s_x, nbr_ptr, nbr_j, h_flag,
           pl_p, pl_n, pl_mat, pl_flag, tri, tri_mesh, mesh_mat, mesh_off, mc_ptr, mc_tri, mc_flag, info, ke_ref,
           w_in):
    """Stability checks; returns ``(status, ke, store)`` (store: elastic + cohesive energy bound of the contacts).

    In order: a non-finite body state (NAN), a sphere outside the bounds (ESCAPE), a pair overlap beyond the limit,
    then a plane or mesh one (OVERLAP), the kinetic energy above its budget (ENERGY); each reports its first case
    in sphere order. The scans run in parallel (_watch_scan); the sums add the blocks in a fixed order."""
    bad_body, ke_b, escape, pair_i, pair_j, pair_ratio, wall_i, wall_code, wall_ratio, store_b = _watch_scan(
        fpar, Es, gam, x, v, L, q, inertia, mass, s_rad, s_mat, s_x, nbr_ptr, nbr_j, h_flag,
        pl_p, pl_n, pl_mat, pl_flag, tri, tri_mesh, mesh_mat, mesh_off, mc_ptr, mc_tri, mc_flag)
    if _first_found(bad_body) >= 0:
        return NAN, 0.0, 0.0
    ke = 0.0
    for blk in range(ke_b.shape[0] - 1):
        ke += ke_b[blk]
    blk = _first_found(escape)
    if blk >= 0:
        s = escape[blk]
        info[1] = s
        info[3] = s_x[s, 0]
        info[4] = s_x[s, 1]
        info[5] = s_x[s, 2]
        return ESCAPE, ke, 0.0
    for first, second, ratio in ((pair_i, pair_j, pair_ratio), (wall_i, wall_code, wall_ratio)):
        blk = _first_found(first)
        if blk >= 0:
            info[0] = ratio[blk]
            info[1] = first[blk]
            info[2] = second[blk]
            return OVERLAP, ke, 0.0
    store = 0.0
    for blk in range(store_b.shape[0] - 1):
        store += store_b[blk]
    if ke_ref >= 0.0 and ke > fpar[F_EFAC] * (ke_ref + max(w_in, 0.0)) + 1e-300:
        info[0] = ke
        info[1] = ke_ref
        return ENERGY, ke, store
    return OK, ke, store


@njit(cache=True)
def _potential(x, mass, fpar):
    pe = 0.0
    for b in range(x.shape[0]):
        pe -= mass[b] * (fpar[F_GX] * x[b, 0] + fpar[F_GX + 1] * x[b, 1] + fpar[F_GX + 2] * x[b, 2])
    return pe


@njit(cache=True)
def run_steps(fpar, ipar, clock, Es, Gs, gam, beta, mu, mur,
              x, q, v, L, F, T, Mroll, mass, inertia,
              body_first, s_body, s_off, s_rad, s_mat, s_x,
              nbr_ptr, nbr_j, h_xi, h_a, h_flag, rev_ptr, rev_pair, p_out, x_ref,
              pl_p, pl_n, pl_v, pl_mat, pl_xi, pl_a, pl_flag, pl_force,
              tri, tri_mesh, tri_nbr, vt_ptr, vt_tri, tri_vid, mesh_mat,
              prof_ptr, prof_t, prof_v, mesh_off, mesh_vel, mesh_off_ref,
              mc_ptr, mc_tri, mc_xi, mc_a, mc_flag, mc_out, mesh_force, mesh_torque, prof_w, mesh_rot, tri0,
              pl_part, sstate, quiet, f_sleep, b_reach, s_row, blk_on):
    """Advance up to ipar[I_NSTEPS] steps; returns ``(status, steps_done, info (8,))``; clock[0] is the time.

    ``pl_part`` holds each wall block's plane sums (kept between calls: a block of sleeping bodies keeps its own);
    ``sstate, quiet, f_sleep, b_reach, s_row, blk_on`` are the sleeping state (kernels/sleep.py), read only with
    ipar[I_SLEEP] = 1. Each step: list rebuild if due (then the watch), the sleep decision on the steps that are a
    multiple of ipar[I_SLEEP_EVERY], the forces, the wake of watched bodies by their force, the update."""
    info = np.zeros(8)
    dt = fpar[F_DT]
    skin = fpar[F_SKIN]
    integ = ipar[I_INTEG]
    nsteps = ipar[I_NSTEPS]
    check = ipar[I_CHECK]
    nmesh = ipar[I_NMESH]
    nb = x.shape[0]
    ns = s_x.shape[0]
    npl = pl_p.shape[0]
    t = clock[0]
    omg = np.empty((nb, 3))
    s_ext = np.empty((ns, 7))
    qtmp = np.empty((nb, 4))
    mt = pair_table(Es, Gs, gam, beta, mu, mur)
    # the integrator multiplies by these where it would divide by mass and moments (per body, once per call)
    inv_mass = 1.0 / mass
    inv_inertia = 1.0 / inertia
    sleep_on = ipar[I_SLEEP] != 0
    every = max(1, ipar[I_SLEEP_EVERY])
    step0 = ipar[I_STEP0]
    grav = math.sqrt(fpar[F_GX] ** 2 + fpar[F_GX + 1] ** 2 + fpar[F_GX + 2] ** 2)
    fpar_s = np.empty(6)
    for c in range(4):
        fpar_s[c] = fpar[F_SLEEP + c]
    fpar_s[4] = grav
    fpar_s[5] = fpar[F_MARGIN]
    wake_lim = fpar[F_SLEEP + 3] * grav
    reach_max = 0.0
    for b in range(nb):
        reach_max = max(reach_max, b_reach[b])
    # a body is kept awake where its centre is this close to a mesh's (grown) triangles
    reach_extra = fpar[F_WAKE_DIST] + fpar[F_MARGIN] + skin + reach_max
    dom_lo = fpar[F_LO:F_LO + 3]
    dom_hi = fpar[F_HI:F_HI + 3]
    planes_move = False
    for p in range(npl):
        for c in range(3):
            if pl_v[p, c] != 0.0:
                planes_move = True
    sphere_positions(x, q, s_body, s_off, s_x)
    omega_into(q, L, inv_inertia, omg)
    _set_mesh_vel(prof_ptr, prof_t, prof_v, prof_w, mesh_vel, mesh_rot, nmesh, t)
    sync = ipar[I_SLEEP_SYNC]
    if ipar[I_BUILD] != 0:
        st = _rebuild(fpar, s_x, s_rad, s_body, nbr_ptr, nbr_j, h_xi, h_a, h_flag, rev_ptr, rev_pair, x_ref,
                      tri, tri_mesh, mesh_off, mesh_off_ref, mesh_rot, mc_ptr, mc_tri, mc_xi, mc_a, mc_flag)
        if st != OK:
            return st, 0, info
        sync = 2
    if sleep_on and sync != 0:
        if sync == 2:
            sleep_watch(sstate, s_body, nbr_ptr, nbr_j)
        sleep_rows(sstate, s_body, nbr_ptr, nbr_j, mc_ptr, mc_out, s_row, blk_on, PAIR_BLOCK)
    forces_known = ipar[I_FVALID] != 0 or integ == 1
    if integ == 1 and ipar[I_FVALID] == 0:
        compute_forces(fpar, ipar, mt, x, v, omg, F, T, Mroll, mass,
                       body_first, s_body, s_rad, s_mat, s_x, s_ext,
                       nbr_ptr, nbr_j, h_xi, h_a, h_flag, rev_ptr, rev_pair, p_out,
                       pl_p, pl_n, pl_v, pl_mat, pl_xi, pl_a, pl_flag, pl_part, pl_force,
                       tri, tri_mesh, tri_nbr, vt_ptr, vt_tri, tri_vid, mesh_mat, mesh_off, mesh_vel, mesh_rot,
                       mc_ptr, mc_tri, mc_xi, mc_a, mc_flag, mc_out, mesh_force, mesh_torque, sstate, s_row, blk_on)
        ipar[I_WALL_ALL] = 0
    ke_ref = -1.0
    pe_ref = _potential(x, mass, fpar)
    w_in = 0.0
    store = 0.0
    done = 0
    for _step in range(nsteps):
        if _need_rebuild(s_x, x_ref, v, omg, F, mass, s_body, s_off, s_rad, mesh_off, mesh_off_ref, mesh_rot,
                         prof_ptr, prof_t, prof_v, prof_w, nmesh, t, dt, skin, integ == 1):
            st = _rebuild(fpar, s_x, s_rad, s_body, nbr_ptr, nbr_j, h_xi, h_a, h_flag, rev_ptr, rev_pair, x_ref,
                          tri, tri_mesh, mesh_off, mesh_off_ref, mesh_rot, mc_ptr, mc_tri, mc_xi, mc_a, mc_flag)
            if st != OK:
                clock[0] = t
                return st, done, info
            if sleep_on:
                sleep_watch(sstate, s_body, nbr_ptr, nbr_j)
                sleep_rows(sstate, s_body, nbr_ptr, nbr_j, mc_ptr, mc_out, s_row, blk_on, PAIR_BLOCK)
        if sleep_on and (step0 + done) % every == 0:
            # the meshes' reach until the next decision (from the last step's pose: its last forces were there)
            reach, cell = mesh_reach(tri, tri_mesh, mesh_off, mesh_rot, ROT_RMAX, prof_ptr, prof_t, prof_v, prof_w,
                                     nmesh, t - dt, t + (every + 1) * dt, reach_extra, dom_lo, dom_hi)
            sleep_decide(fpar_s, t, dt, every, x, v, L, omg, F, mass, b_reach, sstate, quiet, f_sleep,
                         s_body, s_x, s_rad, nbr_ptr, nbr_j, h_flag, reach, cell, dom_lo, nmesh, planes_move,
                         forces_known)
            sleep_rows(sstate, s_body, nbr_ptr, nbr_j, mc_ptr, mc_out, s_row, blk_on, PAIR_BLOCK)
        if integ == 1:
            kick(x, q, v, L, F, T, Mroll, inv_mass, inv_inertia, 0.5 * dt, sstate, sleep_on)
            drift(x, q, v, L, inv_inertia, dt, True, qtmp, sstate, sleep_on)
            _advance_meshes(prof_ptr, prof_t, prof_v, prof_w, mesh_off, mesh_rot, tri0, tri, tri_mesh, nmesh, t, dt)
            for p in range(npl):
                for c in range(3):
                    pl_p[p, c] += pl_v[p, c] * dt
            t += dt
            _set_mesh_vel(prof_ptr, prof_t, prof_v, prof_w, mesh_vel, mesh_rot, nmesh, t)
            sphere_positions(x, q, s_body, s_off, s_x)
            omega_into(q, L, inv_inertia, omg)
            compute_forces(fpar, ipar, mt, x, v, omg, F, T, Mroll, mass,
                           body_first, s_body, s_rad, s_mat, s_x, s_ext,
                           nbr_ptr, nbr_j, h_xi, h_a, h_flag, rev_ptr, rev_pair, p_out,
                           pl_p, pl_n, pl_v, pl_mat, pl_xi, pl_a, pl_flag, pl_part, pl_force,
                           tri, tri_mesh, tri_nbr, vt_ptr, vt_tri, tri_vid, mesh_mat, mesh_off, mesh_vel, mesh_rot,
                           mc_ptr, mc_tri, mc_xi, mc_a, mc_flag, mc_out, mesh_force, mesh_torque, sstate, s_row,
                           blk_on)
            forces_known = True
            if sleep_on:
                ipar[I_WALL_ALL] = 0
                wake_by_force(F, mass, sstate, quiet, wake_lim)
            kick(x, q, v, L, F, T, Mroll, inv_mass, inv_inertia, 0.5 * dt, sstate, sleep_on)
        else:
            compute_forces(fpar, ipar, mt, x, v, omg, F, T, Mroll, mass,
                           body_first, s_body, s_rad, s_mat, s_x, s_ext,
                           nbr_ptr, nbr_j, h_xi, h_a, h_flag, rev_ptr, rev_pair, p_out,
                           pl_p, pl_n, pl_v, pl_mat, pl_xi, pl_a, pl_flag, pl_part, pl_force,
                           tri, tri_mesh, tri_nbr, vt_ptr, vt_tri, tri_vid, mesh_mat, mesh_off, mesh_vel, mesh_rot,
                           mc_ptr, mc_tri, mc_xi, mc_a, mc_flag, mc_out, mesh_force, mesh_torque, sstate, s_row,
                           blk_on)
            forces_known = True
            if sleep_on:
                ipar[I_WALL_ALL] = 0
                wake_by_force(F, mass, sstate, quiet, wake_lim)
            if integ == 0:
                advance_euler(x, q, v, L, F, T, Mroll, inv_mass, inv_inertia, dt, qtmp, body_first, s_off, s_x,
                              omg, sstate, sleep_on)
            else:
                drift(x, q, v, L, inv_inertia, dt, False, qtmp, sstate, sleep_on)
                kick(x, q, v, L, F, T, Mroll, inv_mass, inv_inertia, dt, sstate, sleep_on)
                sphere_positions(x, q, s_body, s_off, s_x)
                omega_into(q, L, inv_inertia, omg)
            _advance_meshes(prof_ptr, prof_t, prof_v, prof_w, mesh_off, mesh_rot, tri0, tri, tri_mesh, nmesh, t, dt)
            for p in range(npl):
                for c in range(3):
                    pl_p[p, c] += pl_v[p, c] * dt
            t += dt
            _set_mesh_vel(prof_ptr, prof_t, prof_v, prof_w, mesh_vel, mesh_rot, nmesh, t)
        # work done on the particles by moving walls and meshes (the watch's energy budget)
        for p in range(npl):
            w_in -= (pl_force[p, 0] * pl_v[p, 0] + pl_force[p, 1] * pl_v[p, 1] + pl_force[p, 2] * pl_v[p, 2]) * dt
        for m in range(nmesh):
            w_in -= (mesh_force[m, 0] * mesh_vel[m, 0] + mesh_force[m, 1] * mesh_vel[m, 1]
                     + mesh_force[m, 2] * mesh_vel[m, 2]) * dt
            if mesh_rot[m, ROT_W] != 0.0:
                w_in -= hinge_torque_along_axis(mesh_force, mesh_torque, mesh_rot, m) * mesh_rot[m, ROT_W] * dt
        done += 1
        if done % check == 0 or done == nsteps:
            pe = _potential(x, mass, fpar)
            budget = w_in + (pe_ref - pe) + store
            st, ke, store = _watch(fpar, ipar, Es, gam, x, v, L, q, inertia, mass, s_body, s_rad, s_mat, s_x,
                                   nbr_ptr, nbr_j, h_flag, pl_p, pl_n, pl_mat, pl_flag, tri, tri_mesh, mesh_mat,
                                   mesh_off, mc_ptr, mc_tri, mc_flag, info, ke_ref, budget)
            if st != OK:
                clock[0] = t
                return st, done, info
            ke_ref = ke
            pe_ref = pe
            w_in = 0.0
    clock[0] = t
    return OK, done, info
