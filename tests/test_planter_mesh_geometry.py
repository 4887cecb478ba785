"""planter-mesh geometry: closed meshes, volumes, bounding box, valves, wall thickness, plug seat, resolution.

The reference quantities here are computed independently of planter_mesh: the profile mapping of
docs/planter_mesh.md ("Profile mapping") is re-implemented below, the conical shell's cavity is integrated from its
rulings, the wall is measured by brute-force search over the exact outer surface and the plug is lowered step by step.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh

from planter_mesh.mesh import Resolution, make_planter
from planter_mesh.profile import Geometry, Profile, analyse

# The paper's Table 1 (term 1 = base-side rise) and its optimum: a2, b2, c2 at the desirability corner
# (docs/optimize.md), a1, b1, c1 fixed at the centre of Table 2.
DESIGNS = {
    "S1": (0.9851, 0.9078, 0.4116, 0.30348, 0.2880, 0.1851),
    "S2": (0.9894, 0.9900, 0.3577, 0.3574, 0.3532, 0.1847),
    "S3": (0.9722, 0.9272, 0.3673, 0.4918, 0.3462, 0.1861),
    "S4": (0.9486, 0.8856, 0.4189, 0.3559, 0.2378, 0.1322),
    "optimum": (0.969, 0.9378, 0.3883, 0.3048, 0.3532, 0.1861),
}
GEOM = Geometry()


def _profile(name: str) -> Profile:
    return Profile.cone() if name == "conventional" else Profile.from_flat(DESIGNS[name], label=name)


_CACHE: dict = {}


def planter(name: str, res: Resolution | None = None):
    key = (name, res)
    if key not in _CACHE:
        _CACHE[key] = make_planter(_profile(name), GEOM, res or Resolution.make())
    return _CACHE[key]


def ref_halfwidth(name: str, z: np.ndarray) -> np.ndarray:
    """Normalised outer half-width R(z), written from the docs/planter_mesh.md formula, not from planter_mesh."""
    z = np.asarray(z, float)
    hb = GEOM.bill_length_mm
    if name == "conventional":
        return np.minimum(z / hb, 1.0)
    p = DESIGNS[name]

    def f(x):
        return sum(p[i] * np.exp(-(((x - p[i + 1]) / p[i + 2]) ** 2)) for i in (0, 3))

    xs = np.linspace(0, 1, 200001)
    fs = f(xs)
    k = int(np.argmax(fs))
    zeta = np.minimum(z / hb, xs[k])
    return np.where(z / hb >= xs[k], 1.0, (f(zeta) - f(0.0)) / (fs[k] - f(0.0)))


ALL = [*DESIGNS, "conventional"]


@pytest.mark.parametrize("name", ALL)
def test_body_and_valves_are_closed_and_outward(name):
    p = planter(name)
    body = trimesh.Trimesh(p.body.vertices, p.body.faces, process=False)
    assert body.is_watertight and body.is_winding_consistent
    assert body.volume > 0 and body.euler_number == 2
    assert len(body.split(only_watertight=False)) == 1
    for side, v in p.valves.items():
        tm = trimesh.Trimesh(v.vertices, v.faces, process=False)
        assert tm.is_watertight and tm.is_winding_consistent and tm.volume > 0, side
        x = v.vertices[:, 0]
        assert (x >= -1e-9).all() if side == "a" else (x <= 1e-9).all()
    assert sum(p.valve_volumes_mm3.values()) == pytest.approx(p.volume_mm3, rel=1e-9)
    assert p.valve_volumes_mm3["a"] == pytest.approx(p.valve_volumes_mm3["b"], rel=1e-9)


@pytest.mark.parametrize("name", ALL)
def test_bounding_box_within_paper_tolerance(name):
    p = planter(name)
    want_lo = np.array([-55.0, -50.0, 0.0])
    want_hi = np.array([55.0, 50.0, 250.0])
    assert np.abs(p.bbox_min_mm - want_lo).max() <= 0.5
    assert np.abs(p.bbox_max_mm - want_hi).max() <= 0.5


@pytest.mark.parametrize("name", ALL)
def test_outer_vertices_lie_on_the_designed_surface(name):
    p = planter(name)
    v = p.body.vertices[1:1 + (len(p.outer_rings_z) - 1) * p.n_segments]
    r = ref_halfwidth(name, v[:, 2])
    e = (v[:, 0] / (55 * r)) ** 2 + (v[:, 1] / (50 * r)) ** 2
    assert np.abs(e - 1).max() < 2e-4


def _polar_radius(x, y, phi):
    """Radius of a closed star-shaped curve (x, y) in the directions phi."""
    p = np.arctan2(y, x) % (2 * np.pi)
    o = np.argsort(p)
    pp, rr = p[o], np.hypot(x, y)[o]
    return np.interp(phi, np.concatenate([pp - 2 * np.pi, pp, pp + 2 * np.pi]), np.tile(rr, 3))


def conical_shell_volume(t=2.0, hb=238.0, h=250.0, hx=55.0, hy=50.0) -> float:
    """Elliptic cone (apex at the origin) with a vertical collar, minus its erosion by t.

    Outer: pi*hx*hy*hb/3 + pi*hx*hy*(h - hb), analytic. Inner: a cone's unit normal is constant along each
    ruling, so the offset surface is each ruling moved by -t*n; its sections are integrated numerically
    (the collar's sections are the 2-D offset of the ellipse; at the corner the nearer of the two counts).
    """
    outer = math.pi * hx * hy * hb / 3 + math.pi * hx * hy * (h - hb)
    th = np.linspace(0, 2 * np.pi, 2049)[:-1]
    c, s = np.cos(th), np.sin(th)
    sx, sy = hx / hb, hy / hb
    n_cone = np.stack([sy * c, sx * s, -sx * sy * np.ones_like(c)])
    n_cone /= np.linalg.norm(n_cone, axis=0)
    n_col = np.stack([hy * c, hx * s])
    n_col /= np.linalg.norm(n_col, axis=0)
    phi = np.linspace(0, 2 * np.pi, 4097)[:-1]
    r_col = _polar_radius(hx * c - t * n_col[0], hy * s - t * n_col[1], phi)

    def area(zs):
        z = zs + t * n_cone[2]  # the source height on the outer cone of each offset point at height zs
        x, y = z * sx * c - t * n_cone[0], z * sy * s - t * n_cone[1]
        cone_ok = bool((z <= hb).all())
        if zs < hb and (x[0] <= 0 or y[len(th) // 4] <= 0):
            return 0.0  # below the cavity
        r = _polar_radius(x, y, phi) if cone_ok else None
        if zs >= hb:
            r = r_col if r is None else np.minimum(r, r_col)
        return 0.5 * float(np.mean(r**2)) * 2 * np.pi

    zz = np.concatenate([np.linspace(0, hb, 2381), np.linspace(hb, h, 241)[1:]])
    inner = float(np.trapezoid([area(z) for z in zz], zz))
    return outer - inner


def test_conventional_volume_matches_the_analytic_conical_shell():
    v_ref = conical_shell_volume()
    p = planter("conventional")
    assert p.volume_mm3 == pytest.approx(v_ref, rel=0.005)
    assert p.mass_kg == pytest.approx(v_ref * 7850e-9, rel=0.005)
    # The faceted sections are inscribed polygons: about 0.3 % of area is lost, on both surfaces.
    assert p.volume_mm3 < v_ref


def test_optimum_mass_is_the_papers_676_g():
    # The paper's CAD model: 0.676 kg. The default bill length (238 mm) was chosen for that (docs/planter_mesh.md).
    assert planter("optimum").mass_kg == pytest.approx(0.676, rel=0.01)


def _brute_thickness(name: str, pts: np.ndarray) -> np.ndarray:
    """Distance from each point to the exact outer surface by dense local search (slow, obvious)."""
    out = []
    for p in pts:
        th0 = math.atan2(p[1] / 50, p[0] / 55)
        z = np.arange(max(p[2] - 5, 0), min(p[2] + 5, 250) + 1e-9, 0.01)
        th = th0 + np.linspace(-0.15, 0.15, 301)
        r = ref_halfwidth(name, z)
        x = 55 * r[:, None] * np.cos(th)[None]
        y = 50 * r[:, None] * np.sin(th)[None]
        d2 = (x - p[0]) ** 2 + (y - p[1]) ** 2 + (z[:, None] - p[2]) ** 2
        out.append(math.sqrt(d2.min()))
    return np.array(out)


@pytest.mark.parametrize("name", ALL)
def test_wall_thickness_is_two_mm(name):
    p = planter(name)
    w = p.wall_thickness_mm
    assert 1.95 <= w["min"] <= w["median"] <= w["max"] <= 2.05
    assert w["median"] == pytest.approx(2.0, abs=0.005)
    # The faceted wall (inner vertices to the outer facets of the mesh itself).
    assert 1.95 <= w["mesh_min"] <= w["mesh_median"] <= w["mesh_max"] <= 2.05
    # Independent check of the measurement on a spread of inner vertices (floor ring to rim).
    n = p.n_segments
    first = 1 + (len(p.outer_rings_z) - 1) * n
    inner = p.body.vertices[first:first + len(p.inner_rings_z) * n]
    rng = np.random.default_rng(0)
    pick = inner[rng.choice(len(inner), 24, replace=False)]
    pick = np.concatenate([pick, inner[:n:5]])  # the floor ring, where the cavity is most eccentric
    t = _brute_thickness(name, pick)
    assert t.min() >= 1.95 and t.max() <= 2.05


def _lower_plug(z, rho, rb=5.0, rt=15.0, hp=40.0, rim=250.0, step=0.01):
    """Lower the plug from above the rim in small steps until it touches the cavity wall."""
    h = np.linspace(0, hp, 401)
    r = rb + (rt - rb) * h / hp
    zb = rim + 1
    while zb > z[0]:
        nxt = zb - step
        zz = nxt + h
        inside = zz <= rim
        if np.any(r[inside] > np.interp(zz[inside], z, rho) + 1e-9):
            return zb
        zb = nxt
    return z[0]


@pytest.mark.parametrize("name", ALL)
def test_plug_seat_matches_stepwise_lowering(name):
    s = analyse(_profile(name), GEOM)
    rho = np.minimum(s.x_inner, s.y_inner)
    assert s.plug.bottom_z_mm == pytest.approx(_lower_plug(s.z_inner, rho), abs=0.06)
    assert s.plug.enters and s.plug.top_z_mm <= 250


def test_plug_seat_conventional_is_analytic():
    # The cone's cavity widens more slowly (0.21/mm) than the plug (0.25/mm): the plug's top rim touches.
    sy = 50 / GEOM.bill_length_mm
    top = (15 + 2 * math.hypot(1, sy)) / sy
    s = analyse(Profile.cone(), GEOM)
    assert s.plug.top_z_mm == pytest.approx(top, abs=0.05)
    assert s.plug.waist_z_mm is None and not s.plug.blocked_by_waist


@pytest.mark.parametrize("name,bottom", [("S2", 97.3), ("S4", 64.4)])
def test_dip_profiles_make_a_waist_that_holds_the_plug_up(name, bottom):
    # docs/planter_mesh.md: S2 stops the plug at z 97-137 mm, S4 at 64-104 mm.
    s = analyse(_profile(name), GEOM)
    assert s.plug.blocked_by_waist
    assert s.plug.waist_half_width_mm < 15
    assert s.plug.bottom_z_mm == pytest.approx(bottom, abs=1.0)


@pytest.mark.parametrize("name", ["S1", "optimum"])
def test_monotone_profiles_let_the_plug_down(name):
    s = analyse(_profile(name), GEOM)
    assert not s.plug.blocked_by_waist
    assert s.plug.bottom_z_mm < 45


@pytest.mark.parametrize("name", ["S1", "S4", "conventional"])
def test_default_resolution_meets_the_export_tolerances(name):
    p = planter(name)
    assert p.n_segments % 4 == 0
    assert 55 * (1 - math.cos(math.pi / p.n_segments)) <= 0.154  # ring sagitta at the widest section
    assert 360 / p.n_segments * 55 / 50 <= 10.0
    # Meridian chord deviation, measured against the exact curve between consecutive rings.
    for zr, axis in ((p.outer_rings_z, 55.0),):
        for z0, z1 in zip(zr[:-1], zr[1:], strict=True):
            zz = np.linspace(z0, z1, 200)
            x = axis * ref_halfwidth(name, zz)
            x0, x1 = x[0], x[-1]
            d = np.array([z1 - z0, x1 - x0])
            dev = np.abs((x - x0) * d[0] - (zz - z0) * d[1]) / np.hypot(*d)
            assert dev.max() <= 0.154 + 1e-6, (z0, z1)


def _edges(mesh) -> np.ndarray:
    f = mesh.faces
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    return np.linalg.norm(mesh.vertices[e[:, 0]] - mesh.vertices[e[:, 1]], axis=1)


def test_max_edge_bounds_every_edge_and_coarsens():
    counts = []
    for e in (3.0, 6.0, 12.0, 24.0):
        p = planter("S1", Resolution.make(max_edge_mm=e))
        assert _edges(p.body).max() <= e + 1e-9
        assert trimesh.Trimesh(p.body.vertices, p.body.faces, process=False).is_watertight
        counts.append(p.body.n_triangles)
    assert counts == sorted(counts, reverse=True) and len(set(counts)) == len(counts)
    # The default mesh has long meridian slivers; only a large edge limit has fewer triangles than it.
    assert counts[-1] < planter("S1").body.n_triangles


def test_mass_changes_with_the_design():
    masses = {name: planter(name).mass_kg for name in ALL}
    assert len({round(m, 4) for m in masses.values()}) == len(masses)
    assert all(0.5 < m < 0.9 for m in masses.values())
