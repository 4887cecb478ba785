"""Multi-sphere clump templates and the mass properties of a union of overlapping spheres.

A template is a rigid arrangement of component spheres in units of the component radius r: ``offsets`` (k, 3)
from the centre of mass, expressed in the principal frame, and ``radii`` (k,). A body of template T and scale r
(its component radius in metres) has mass ``rho * T.volume * r**3`` and principal inertia
``rho * T.inertia * r**5``. The volume and inertia are those of the *union* of the spheres (overlaps counted
once, docs/physics.md §9), computed by exact chord integration along z on a fine (x, y) midpoint grid: the
chord of the union through each column is the union of the spheres' chords, so only the 2-D quadrature is
approximate (relative error ~1e-5 at the default resolution, far inside V18's 0.2 %).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from beakplanter.errors import InputError

#: docs/physics.md §9 templates: single; double = two equal spheres 1.0 r apart; triple = triangle of side 1.0 r
TEMPLATE_NAMES = ("single", "double", "triple")


@dataclass(frozen=True)
class Template:
    """A rigid multi-sphere shape in units of the component radius r (centre of mass at the origin, principal axes).

    ``volume`` and ``inertia`` (principal moments, density 1, r = 1) are those of the union of the spheres.
    """

    name: str
    offsets: np.ndarray  # (k, 3) sphere centres relative to the COM, principal frame, units of r
    radii: np.ndarray  # (k,) sphere radii, units of r
    volume: float
    inertia: np.ndarray  # (3,) principal moments of inertia, density 1, units of r**5

    @property
    def n_spheres(self) -> int:
        return int(len(self.radii))


def union_mass_properties(centres, radii, n_grid: int = 1200):
    """Volume, centre of mass and inertia tensor (about the COM, density 1) of the union of spheres.

    Parameters: centres (k, 3), radii (k,). Returns ``(volume, com (3,), inertia (3, 3))``. Exact along z
    (union of the chords), midpoint rule on an ``n_grid`` x ``n_grid`` (x, y) grid.
    """
    c = np.asarray(centres, dtype=float).reshape(-1, 3)
    r = np.asarray(radii, dtype=float).reshape(-1)
    if len(c) != len(r) or len(r) == 0:
        raise InputError(f"clump: {len(c)} centres but {len(r)} radii; give one radius per sphere")
    if np.any(r <= 0):
        raise InputError("clump: a sphere radius is <= 0; radii must be positive")
    lo = (c[:, :2] - r[:, None]).min(axis=0)
    hi = (c[:, :2] + r[:, None]).max(axis=0)
    hx = (hi[0] - lo[0]) / n_grid
    hy = (hi[1] - lo[1]) / n_grid
    xs = lo[0] + (np.arange(n_grid) + 0.5) * hx
    ys = lo[1] + (np.arange(n_grid) + 0.5) * hy
    x, y = np.meshgrid(xs, ys, indexing="ij")
    x = x.ravel()
    y = y.ravel()
    # chord intervals [zlo, zhi] of every sphere through every column; empty where the column misses it
    d2 = (x[:, None] - c[None, :, 0]) ** 2 + (y[:, None] - c[None, :, 1]) ** 2
    h = np.sqrt(np.clip(r[None, :] ** 2 - d2, 0.0, None))
    hit = r[None, :] ** 2 - d2 > 0
    zlo = np.where(hit, c[None, :, 2] - h, np.inf)
    zhi = np.where(hit, c[None, :, 2] + h, -np.inf)
    order = np.argsort(zlo, axis=1)
    zlo = np.take_along_axis(zlo, order, axis=1)
    zhi = np.take_along_axis(zhi, order, axis=1)
    # merge the sorted intervals column by column (k is tiny: loop over spheres, vectorised over columns)
    m0 = np.zeros(len(x))  # integral of dz
    m1 = np.zeros(len(x))  # integral of z dz
    m2 = np.zeros(len(x))  # integral of z^2 dz
    cur_lo = zlo[:, 0].copy()
    cur_hi = zhi[:, 0].copy()

    def close(mask, a, b):
        a = np.where(mask, a, 0.0)
        b = np.where(mask, b, 0.0)
        m0[:] += b - a
        m1[:] += (b**2 - a**2) / 2
        m2[:] += (b**3 - a**3) / 3

    for k in range(1, len(r)):
        a, b = zlo[:, k], zhi[:, k]
        valid = np.isfinite(a)
        overl = valid & (a <= cur_hi)
        sep = valid & ~overl
        close(sep & np.isfinite(cur_lo), cur_lo, cur_hi)
        cur_hi = np.where(overl, np.maximum(cur_hi, b), np.where(sep, b, cur_hi))
        cur_lo = np.where(sep, a, cur_lo)
    close(np.isfinite(cur_lo), cur_lo, cur_hi)
    w = hx * hy
    vol = w * m0.sum()
    mx, my, mz = w * (x * m0).sum(), w * (y * m0).sum(), w * m1.sum()
    com = np.array([mx, my, mz]) / vol
    sxx = w * (x * x * m0).sum()
    syy = w * (y * y * m0).sum()
    szz = w * m2.sum()
    sxy = w * (x * y * m0).sum()
    sxz = w * (x * m1).sum()
    syz = w * (y * m1).sum()
    # second moments about the COM, then the inertia tensor
    s = np.array([[sxx, sxy, sxz], [sxy, syy, syz], [sxz, syz, szz]]) - vol * np.outer(com, com)
    inertia = np.trace(s) * np.eye(3) - s
    return float(vol), com, inertia


def make_template(name: str, centres, radii, n_grid: int = 1200) -> Template:
    """Build a template from sphere centres/radii (units of r): shift to the COM and rotate to principal axes."""
    c = np.asarray(centres, dtype=float).reshape(-1, 3)
    r = np.asarray(radii, dtype=float).reshape(-1)
    vol, com, inertia = union_mass_properties(c, r, n_grid)
    evals, evecs = np.linalg.eigh(inertia)
    if np.linalg.det(evecs) < 0:
        evecs[:, 0] = -evecs[:, 0]
    offsets = (c - com) @ evecs  # principal-frame coordinates
    offsets[np.abs(offsets) < 1e-12] = 0.0
    return Template(name=name, offsets=offsets, radii=r.copy(), volume=vol, inertia=evals.copy())


@functools.cache
def template(name: str) -> Template:
    """The named template of docs/physics.md §9: ``single``, ``double`` (1.0 r apart), ``triple`` (side 1.0 r)."""
    if name == "single":
        return Template("single", np.zeros((1, 3)), np.ones(1), 4.0 / 3.0 * np.pi, np.full(3, 8.0 * np.pi / 15.0))
    if name == "double":
        return make_template("double", [[-0.5, 0, 0], [0.5, 0, 0]], [1.0, 1.0])
    if name == "triple":
        h = np.sqrt(3.0) / 2.0
        return make_template("triple", [[-0.5, -h / 3, 0], [0.5, -h / 3, 0], [0.0, 2 * h / 3, 0]], [1.0, 1.0, 1.0])
    raise InputError(f"clump template {name!r} is unknown; use one of {', '.join(TEMPLATE_NAMES)}")
