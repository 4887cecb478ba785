"""Sphere–triangle geometry: closest point with its Voronoi region, and the de-duplication rule.

Region codes of ``closest_point``: 0 = face interior, 1/2/3 = edge (v0v1, v1v2, v2v0), 4/5/6 = vertex v0/v1/v2.
A sphere's contact with triangle t is kept when (docs/physics.md §7: a sphere touching two facets of a flat
surface feels one contact):
* the closest point is on t's face; or
* it is on an edge and the triangle across that edge has the same closest point (the point is a local minimum of
  the distance to the surface, as on a convex edge; on a flat or concave edge the sphere is then over the edge
  itself); or
* it is on a vertex and every triangle sharing the vertex has that vertex as its closest point too;
(a closest point on an edge or vertex that is not a local minimum belongs to a facet the sphere is not over: on a
fine flat mesh, the edges of facets next to the one under the sphere are within reach but are not contacts)
then, of the kept contacts of one sphere whose closest points coincide (a shared edge or vertex seen from two
triangles), only the lowest triangle index counts.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def closest_point(px, py, pz, tri, t):
    """Closest point of triangle ``tri[t]`` (3, 3) to p: ``(cx, cy, cz, region)`` (Ericson, RTCD 5.1.5)."""
    ax, ay, az = tri[t, 0, 0], tri[t, 0, 1], tri[t, 0, 2]
    bx, by, bz = tri[t, 1, 0], tri[t, 1, 1], tri[t, 1, 2]
    cx, cy, cz = tri[t, 2, 0], tri[t, 2, 1], tri[t, 2, 2]
    abx, aby, abz = bx - ax, by - ay, bz - az
    acx, acy, acz = cx - ax, cy - ay, cz - az
    apx, apy, apz = px - ax, py - ay, pz - az
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0.0 and d2 <= 0.0:
        return ax, ay, az, 4
    bpx, bpy, bpz = px - bx, py - by, pz - bz
    d3 = abx * bpx + aby * bpy + abz * bpz
    d4 = acx * bpx + acy * bpy + acz * bpz
    if d3 >= 0.0 and d4 <= d3:
        return bx, by, bz, 5
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        v = d1 / (d1 - d3)
        return ax + v * abx, ay + v * aby, az + v * abz, 1
    cpx, cpy, cpz = px - cx, py - cy, pz - cz
    d5 = abx * cpx + aby * cpy + abz * cpz
    d6 = acx * cpx + acy * cpy + acz * cpz
    if d6 >= 0.0 and d5 <= d6:
        return cx, cy, cz, 6
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        w = d2 / (d2 - d6)
        return ax + w * acx, ay + w * acy, az + w * acz, 3
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        return bx + w * (cx - bx), by + w * (cy - by), bz + w * (cz - bz), 2
    denom = 1.0 / (va + vb + vc)
    v = vb * denom
    w = vc * denom
    return ax + abx * v + acx * w, ay + aby * v + acy * w, az + abz * v + acz * w, 0



@njit(cache=True, inline="always")
def sphere_on_triangle(s_x, i, mesh_off, tri_mesh, tri, t):
    """Sphere i's centre in the frame of triangle t's mesh (p = x_i - mesh offset) and its closest point on t:
    ``(px, py, pz, cx, cy, cz, region)``; what the mesh pass, the candidate scan and the watch all start from."""
    m = tri_mesh[t]
    px = s_x[i, 0] - mesh_off[m, 0]
    py = s_x[i, 1] - mesh_off[m, 1]
    pz = s_x[i, 2] - mesh_off[m, 2]
    cx, cy, cz, reg = closest_point(px, py, pz, tri, t)
    return px, py, pz, cx, cy, cz, reg

@njit(cache=True)
def contact_kept(px, py, pz, tri, t, region, cx, cy, cz, tri_nbr, tri_vid, vt_ptr, vt_tri, tol2):
    """Whether the contact of point p (in the mesh's vertex frame) with triangle t survives the region rule."""
    if region == 0:
        return True
    if region <= 3:
        t2 = tri_nbr[t, region - 1]
        if t2 < 0:
            return True
        qx, qy, qz, r2 = closest_point(px, py, pz, tri, t2)
        dx, dy, dz = qx - cx, qy - cy, qz - cz
        return dx * dx + dy * dy + dz * dz <= tol2
    v = tri_vid[t, region - 4]
    for kk in range(vt_ptr[v], vt_ptr[v + 1]):
        t2 = vt_tri[kk]
        if t2 == t:
            continue
        qx, qy, qz, r2 = closest_point(px, py, pz, tri, t2)
        dx, dy, dz = qx - cx, qy - cy, qz - cz
        if dx * dx + dy * dy + dz * dz > tol2:
            return False
    return True


@njit(cache=True)
def spheres_near_triangles(pos, reach, tri):
    """Boolean mask (ns,): sphere s has a point of some triangle within ``reach[s]`` of its centre (brute force
    over triangles whose bounding box is in reach; used once per query, not per step)."""
    ns = pos.shape[0]
    nt = tri.shape[0]
    out = np.zeros(ns, np.bool_)
    lo = np.empty((nt, 3))
    hi = np.empty((nt, 3))
    for t in range(nt):
        for d in range(3):
            lo[t, d] = min(tri[t, 0, d], tri[t, 1, d], tri[t, 2, d])
            hi[t, d] = max(tri[t, 0, d], tri[t, 1, d], tri[t, 2, d])
    for s in range(ns):
        r = reach[s]
        for t in range(nt):
            if (pos[s, 0] < lo[t, 0] - r or pos[s, 0] > hi[t, 0] + r or pos[s, 1] < lo[t, 1] - r
                    or pos[s, 1] > hi[t, 1] + r or pos[s, 2] < lo[t, 2] - r or pos[s, 2] > hi[t, 2] + r):
                continue
            cx, cy, cz, reg = closest_point(pos[s, 0], pos[s, 1], pos[s, 2], tri, t)
            dx, dy, dz = pos[s, 0] - cx, pos[s, 1] - cy, pos[s, 2] - cz
            if math.sqrt(dx * dx + dy * dy + dz * dz) < r:
                out[s] = True
                break
    return out
