"""Neighbour search: a cell list over the spheres' bounding box, Verlet lists with a skin, history carried over.

Sphere pairs are kept as a half list in CSR form: for sphere i, ``nbr_j[nbr_ptr[i]:nbr_ptr[i + 1]]`` holds the
partners j > i (ascending, other bodies only) whose surfaces are closer than the JKR range plus the skin. Sphere–
triangle candidates are kept the same way (``mc_ptr``, ``mc_tri``, ascending triangle ids). Because both lists are
sorted, the contact history of a rebuilt list is copied from the old one by a merge, key (i, j) or (i, t): no
hashing, and the history survives any number of rebuilds. Builds are two-pass (count, then fill) so threads never
share a write; a list that would exceed its buffer returns -1 and the caller enlarges the buffers.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from dem_run.kernels.mesh import sphere_on_triangle

# scratch slots per sphere in the one-scan pair build (a settled bed of r 1.5-3 mm has ~4 partners j > i per
# sphere at a 1.5 mm skin, at most ~15); more only costs that sphere a second scan
PAIR_SCRATCH = 24


@njit(cache=True)
def sort_run(out, base, n):
    """Insertion sort of out[base:base + n]: lists are short, and sorted lists make the history merge linear."""
    for a in range(base + 1, base + n):
        v = out[a]
        b = a - 1
        while b >= base and out[b] > v:
            out[b + 1] = out[b]
            b -= 1
        out[b + 1] = v


@njit(cache=True)
def grid_for(s_x, cs_min, ns_target):
    """Cell grid over the spheres' bounding box: ``(lo (3,), cs, nc (3,))`` with cell size >= cs_min and at most
    ~4 cells per sphere (larger cells where the spheres are sparse)."""
    ns = s_x.shape[0]
    lo = np.empty(3)
    hi = np.empty(3)
    for d in range(3):
        lo[d] = s_x[0, d]
        hi[d] = s_x[0, d]
    for i in range(ns):
        for d in range(3):
            v = s_x[i, d]
            if v < lo[d]:
                lo[d] = v
            if v > hi[d]:
                hi[d] = v
    cs = cs_min
    while True:
        ok = True
        total = 1.0
        for d in range(3):
            total *= math.floor((hi[d] - lo[d]) / cs) + 1.0
        if total > 4.0 * ns_target + 64.0:
            ok = False
        if ok:
            break
        cs *= 1.26
    nc = np.empty(3, np.int64)
    for d in range(3):
        nc[d] = int(math.floor((hi[d] - lo[d]) / cs)) + 1
    return lo, cs, nc


@njit(cache=True)
def bin_spheres(s_x, lo, cs, nc):
    """Counting sort of spheres into cells: ``(cell_of (ns,), cell_start (ncell + 1), cell_items (ns,))``."""
    ns = s_x.shape[0]
    ncell = nc[0] * nc[1] * nc[2]
    cell_of = np.empty(ns, np.int64)
    cnt = np.zeros(ncell + 1, np.int64)
    for i in range(ns):
        cx = min(max(int((s_x[i, 0] - lo[0]) / cs), 0), nc[0] - 1)
        cy = min(max(int((s_x[i, 1] - lo[1]) / cs), 0), nc[1] - 1)
        cz = min(max(int((s_x[i, 2] - lo[2]) / cs), 0), nc[2] - 1)
        c = (cx * nc[1] + cy) * nc[2] + cz
        cell_of[i] = c
        cnt[c + 1] += 1
    for c in range(ncell):
        cnt[c + 1] += cnt[c]
    fill = cnt[:-1].copy()
    items = np.empty(ns, np.int64)
    for i in range(ns):
        c = cell_of[i]
        items[fill[c]] = i
        fill[c] += 1
    return cell_of, cnt, items


@njit(cache=True)
def _scan_pairs(i, s_x, s_rad, s_body, cell_of, cell_start, cell_rec, nc, extra, out, base, cap):
    """Count the partners j > i of sphere i and write the first ``cap`` of them, sorted, into out[base:];
    returns the count (all of them, also beyond ``cap``). ``out[base + cap]`` must exist: it takes the stores of
    the candidates that are no partner. cell_rec: centre, radius, index and body of each cell entry, in cell order
    (contiguous per cell)."""
    c = cell_of[i]
    cz = c % nc[2]
    cy = (c // nc[2]) % nc[1]
    cx = c // (nc[1] * nc[2])
    n = 0
    xi0, xi1, xi2 = s_x[i, 0], s_x[i, 1], s_x[i, 2]
    ri_extra = s_rad[i] + extra
    fi = float(i)
    bi = float(s_body[i])
    for ax in range(max(cx - 1, 0), min(cx + 2, nc[0])):
        for ay in range(max(cy - 1, 0), min(cy + 2, nc[1])):
            # the three cells along z are consecutive in cell order, so their entries are one contiguous run
            c0 = (ax * nc[1] + ay) * nc[2]
            k_lo = cell_start[c0 + max(cz - 1, 0)]
            k_hi = cell_start[c0 + min(cz + 2, nc[2])]
            for kk_s in range(k_lo, k_hi):
                kk = np.uint64(kk_s)
                d0 = cell_rec[kk, 0] - xi0
                d1 = cell_rec[kk, 1] - xi1
                d2 = cell_rec[kk, 2] - xi2
                rc = ri_extra + cell_rec[kk, 3]
                j = cell_rec[kk, 4]
                # no branch: every candidate is stored at the next free slot, which only a partner advances (~4
                # of ~80 candidates are partners, at random: a branch there mispredicts; -21 % on the scan)
                hit = (d0 * d0 + d1 * d1 + d2 * d2 < rc * rc) & (j > fi) & (cell_rec[kk, 5] != bi)
                out[base + min(n, cap)] = np.int64(j)
                n += np.int64(hit)
    sort_run(out, base, min(n, cap))
    return n


@njit(cache=True, parallel=True)
def build_pairs(s_x, s_rad, s_body, cell_of, cell_start, cell_items, nc, extra, new_ptr, new_j):
    """Fill the CSR half list (new_ptr, new_j); returns the number of pairs or -1 if new_j is too small.

    One scan per sphere writes its partners into a scratch row of PAIR_SCRATCH slots while counting them (a
    separate counting scan would double the cost of the build, ~2/3 of which is the cell scan); the rows are then
    packed into CSR. A sphere with more partners than that is scanned again into a row of its own size. The scan
    reads the candidates' centres, radii, indices and bodies from one copy in cell order, so each cell is one
    contiguous run of one array instead of a gather from the sphere arrays (indices and bodies as exact floats).
    """
    ns = s_x.shape[0]
    cap = PAIR_SCRATCH
    row = cap + 1  # + the slot that takes the stores of non-partners once a row is full
    cell_rec = np.empty((ns, 6))
    for kk in prange(ns):
        j = cell_items[kk]
        cell_rec[kk, 0] = s_x[j, 0]
        cell_rec[kk, 1] = s_x[j, 1]
        cell_rec[kk, 2] = s_x[j, 2]
        cell_rec[kk, 3] = s_rad[j]
        cell_rec[kk, 4] = float(j)
        cell_rec[kk, 5] = float(s_body[j])
    cnt = np.empty(ns, np.int64)
    scratch = np.empty(ns * row, np.int64)
    for i in prange(ns):
        cnt[i] = _scan_pairs(i, s_x, s_rad, s_body, cell_of, cell_start, cell_rec, nc, extra, scratch, i * row, cap)
    new_ptr[0] = 0
    for i in range(ns):
        new_ptr[i + 1] = new_ptr[i] + cnt[i]
    if new_ptr[ns] > new_j.shape[0]:
        return -1
    for i in prange(ns):
        base = new_ptr[i]
        n = cnt[i]
        if n <= cap:
            for a in range(n):
                new_j[base + a] = scratch[i * row + a]
        else:
            full = np.empty(n + 1, np.int64)
            _scan_pairs(i, s_x, s_rad, s_body, cell_of, cell_start, cell_rec, nc, extra, full, 0, n)
            for a in range(n):
                new_j[base + a] = full[a]
    return new_ptr[ns]


@njit(cache=True, parallel=True)
def merge_history(old_ptr, old_key, old_xi, old_a, old_f, new_ptr, new_key, new_xi, new_a, new_f):
    """Copy the history of every (row, key) present in both sorted CSR lists; new entries start at zero."""
    nrow = new_ptr.shape[0] - 1
    for i in prange(nrow):
        a = old_ptr[i]
        ae = old_ptr[i + 1]
        for k in range(new_ptr[i], new_ptr[i + 1]):
            key = new_key[k]
            while a < ae and old_key[a] < key:
                a += 1
            if a < ae and old_key[a] == key:
                new_xi[k, 0] = old_xi[a, 0]
                new_xi[k, 1] = old_xi[a, 1]
                new_xi[k, 2] = old_xi[a, 2]
                new_a[k] = old_a[a]
                new_f[k] = old_f[a]
            else:
                new_xi[k, 0] = 0.0
                new_xi[k, 1] = 0.0
                new_xi[k, 2] = 0.0
                new_a[k] = 0.0
                new_f[k] = 0


@njit(cache=True, inline="always")
def block_start(ptr, nrow, nblk, b):
    """First row of pair block b of nblk: the blocks split rows + list slots (the pair pass's work) evenly.

    Equal work per block, not equal rows, because threads take equal numbers of blocks (static schedule): a bed's
    last, partial block of rows and its looser top layers left 2 threads at 52:48 with equal rows. The bounds
    depend on the list only, never on the thread count, so neither do the sums."""
    if b <= 0:
        return 0
    if b >= nblk:
        return nrow
    target = (b * (ptr[nrow] + nrow)) // nblk
    lo = 0
    hi = nrow
    while lo < hi:  # the smallest i with ptr[i] + i >= target (strictly increasing in i)
        mid = (lo + hi) // 2
        if ptr[mid] + mid >= target:
            hi = mid
        else:
            lo = mid + 1
    return lo


@njit(cache=True)
def block_of_rows(ptr, nrow, nblk):
    """The pair block (block_start) of every row."""
    out = np.empty(nrow, np.int64)
    for b in range(nblk):
        for i in range(block_start(ptr, nrow, nblk, b), block_start(ptr, nrow, nblk, b + 1)):
            out[i] = b
    return out


@njit(cache=True)
def build_reverse(ptr, key, nrow, rev_ptr, rev_pair, block):
    """For each j, the pair ids (ascending) where j is the second sphere and the first lies in another of the
    ceil(nrow / block) pair blocks (block_start): the pairs compute_forces leaves to the gather."""
    blk = block_of_rows(ptr, nrow, (nrow + block - 1) // block)
    for j in range(nrow + 1):
        rev_ptr[j] = 0
    for i in range(nrow):
        for k in range(ptr[i], ptr[i + 1]):
            j = key[k]
            if blk[i] != blk[j]:
                rev_ptr[j + 1] += 1
    for j in range(nrow):
        rev_ptr[j + 1] += rev_ptr[j]
    fill = rev_ptr[:-1].copy()
    for i in range(nrow):
        for k in range(ptr[i], ptr[i + 1]):
            j = key[k]
            if blk[i] != blk[j]:
                rev_pair[fill[j]] = k
                fill[j] += 1


@njit(cache=True)
def bin_triangles(tri, tri_mesh, mesh_off, lo, cs, nc, reach):
    """Cells touched by each triangle's bounding box (translated by its mesh offset, inflated by reach):
    ``(cell_start (ncell + 1), cell_tris)``."""
    nt = tri.shape[0]
    ncell = nc[0] * nc[1] * nc[2]
    cnt = np.zeros(ncell + 1, np.int64)
    rng = np.empty((nt, 6), np.int64)
    for t in range(nt):
        m = tri_mesh[t]
        inside = True
        for d in range(3):
            mn = min(tri[t, 0, d], tri[t, 1, d], tri[t, 2, d]) + mesh_off[m, d] - reach
            mx = max(tri[t, 0, d], tri[t, 1, d], tri[t, 2, d]) + mesh_off[m, d] + reach
            a = int(math.floor((mn - lo[d]) / cs))
            b = int(math.floor((mx - lo[d]) / cs))
            if b < 0 or a > nc[d] - 1:
                inside = False
            rng[t, 2 * d] = max(a, 0)
            rng[t, 2 * d + 1] = min(b, nc[d] - 1)
        if not inside:
            rng[t, 0] = 1
            rng[t, 1] = 0
            continue
        for ax in range(rng[t, 0], rng[t, 1] + 1):
            for ay in range(rng[t, 2], rng[t, 3] + 1):
                for az in range(rng[t, 4], rng[t, 5] + 1):
                    cnt[(ax * nc[1] + ay) * nc[2] + az + 1] += 1
    for c in range(ncell):
        cnt[c + 1] += cnt[c]
    fill = cnt[:-1].copy()
    items = np.empty(cnt[ncell], np.int64)
    for t in range(nt):
        for ax in range(rng[t, 0], rng[t, 1] + 1):
            for ay in range(rng[t, 2], rng[t, 3] + 1):
                for az in range(rng[t, 4], rng[t, 5] + 1):
                    c = (ax * nc[1] + ay) * nc[2] + az
                    items[fill[c]] = t
                    fill[c] += 1
    return cnt, items


@njit(cache=True)
def _scan_tris(i, s_x, s_rad, cell_of, tcell_start, tcell_items, tri, tri_mesh, mesh_off, extra, out, base, write):
    c = cell_of[i]
    n = 0
    for kk in range(tcell_start[c], tcell_start[c + 1]):
        t = tcell_items[kk]
        px, py, pz, cx, cy, cz, reg = sphere_on_triangle(s_x, i, mesh_off, tri_mesh, tri, t)
        rc = s_rad[i] + extra
        if (px - cx) ** 2 + (py - cy) ** 2 + (pz - cz) ** 2 < rc * rc:
            if write:
                out[base + n] = t
            n += 1
    if write:
        sort_run(out, base, n)
    return n


@njit(cache=True, parallel=True)
def build_mesh_candidates(s_x, s_rad, cell_of, tcell_start, tcell_items, tri, tri_mesh, mesh_off, extra,
                          new_ptr, new_t):
    """CSR sphere -> candidate triangles within the range; returns the count or -1 if new_t is too small."""
    ns = s_x.shape[0]
    cnt = np.empty(ns, np.int64)
    dummy = np.empty(1, np.int64)
    for i in prange(ns):
        cnt[i] = _scan_tris(i, s_x, s_rad, cell_of, tcell_start, tcell_items, tri, tri_mesh, mesh_off, extra,
                            dummy, 0, False)
    new_ptr[0] = 0
    for i in range(ns):
        new_ptr[i + 1] = new_ptr[i] + cnt[i]
    if new_ptr[ns] > new_t.shape[0]:
        return -1
    for i in prange(ns):
        _scan_tris(i, s_x, s_rad, cell_of, tcell_start, tcell_items, tri, tri_mesh, mesh_off, extra, new_t,
                   new_ptr[i], True)
    return new_ptr[ns]


@njit(cache=True)
def active_pairs(nbr_ptr, nbr_j, h_flag, s_x, s_rad):
    """Pairs of the list whose contact is active (history flag set): ``(i, j, overlap)``."""
    ns = nbr_ptr.shape[0] - 1
    n = 0
    for k in range(nbr_ptr[ns]):
        if h_flag[k] != 0:
            n += 1
    ii = np.empty(n, np.int64)
    jj = np.empty(n, np.int64)
    dd = np.empty(n)
    m = 0
    for i in range(ns):
        for k in range(nbr_ptr[i], nbr_ptr[i + 1]):
            if h_flag[k] != 0:
                j = nbr_j[k]
                d = math.sqrt((s_x[i, 0] - s_x[j, 0]) ** 2 + (s_x[i, 1] - s_x[j, 1]) ** 2
                              + (s_x[i, 2] - s_x[j, 2]) ** 2)
                ii[m] = i
                jj[m] = j
                dd[m] = s_rad[i] + s_rad[j] - d
                m += 1
    return ii, jj, dd
