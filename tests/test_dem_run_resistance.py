"""Y1 against physics on one small bed: flat-ended punches of two diameters pushed into the same settled bed.

Bearing capacity of a cohesionless bed (Terzaghi): a punch of diameter D at depth z carries an end load
q A with q = sigma_v(z) N_q + gamma D N_gamma / 2 (A = pi D^2 / 4, sigma_v = gamma z) plus shaft friction
~ pi D z^2, so

* at a fixed depth, doubling D multiplies the resistance by between 2 (the perimeter: shaft friction only) and
  8 (D^3: the self-weight wedge term only);
* for a fixed punch, going k times deeper multiplies it by more than 1 (it grows) and at most k^2 (shaft
  friction, z^2; the end load grows at most as z).

The bed is non-cohesive (gamma = 0), as the bands assume; the punches are steel meshes moved at a constant speed.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from dem_run.engine import Engine, EngineConfig, PairTable, rayleigh_step

R_MEAN, HALF = 1.5e-3, 0.03  # sphere radius; half-width of the square bin [m]
SPEED = 0.2  # m/s


def _pairs():
    return PairTable.from_materials(density=[2760, 7800], G=[1.5e6, 70e9], nu=[0.35, 0.3],
                                    pair_gamma=np.zeros((2, 2)), pair_e=[[0.3, 0.3], [0.3, 0.3]],
                                    pair_mu=[[0.5, 0.5], [0.5, 0.5]], pair_mu_r=[[0.05, 0.05], [0.05, 0.05]])


def _config():
    dt = 0.2 * rayleigh_step(0.9 * R_MEAN, 2760, 1.5e6, 0.35)
    # the soft soil (E = 4 MPa) under a punch reaches overlaps of 10-50 % of r: the soil deforming, not a blow-up
    return EngineConfig(dt=dt, contact="hertz-mindlin", domain_lo=(-HALF, -HALF, -0.01),
                        domain_hi=(HALF, HALF, 0.1), watch_overlap=0.6)


BIN = [((0, 0, 0), (0, 0, 1), 1), ((-HALF, 0, 0), (1, 0, 0), 1), ((HALF, 0, 0), (-1, 0, 0), 1),
       ((0, -HALF, 0), (0, 1, 0), 1), ((0, HALF, 0), (0, -1, 0), 1)]


@pytest.fixture(scope="module")
def bed():
    """About 1,150 spheres (r = 1.35-1.65 mm) poured from a jittered lattice into a 40 x 40 mm bin and settled."""
    rng = np.random.default_rng(3)
    g = np.arange(-HALF + 1.8e-3, HALF - 1.7e-3, 3.4e-3)
    X, Y, Z = np.meshgrid(g, g, 1.8e-3 + 3.4e-3 * np.arange(7), indexing="ij")
    pos = np.column_stack([X.ravel(), Y.ravel(), Z.ravel()]) + rng.uniform(-1e-4, 1e-4, (X.size, 3))
    rad = rng.uniform(0.9, 1.1, len(pos)) * R_MEAN
    eng = Engine(_config(), _pairs(), body_pos=pos, body_scale=rad, planes=BIN)
    eng.run(int(0.3 / eng.cfg.dt))
    b = eng.bodies()
    assert np.sqrt(np.mean(np.sum(b["vel"] ** 2, axis=1))) < 0.02  # come to rest (rms 2 cm/s)
    top = b["pos"][:, 2] + rad
    surface = float(np.median(top[top > np.percentile(top, 80)]))
    return b["pos"], rad, surface


def _punch(diameter, tip_z):
    import trimesh

    c = trimesh.creation.cylinder(radius=diameter / 2, height=0.04, sections=32)
    v = np.asarray(c.vertices) + [0, 0, tip_z + 0.02]
    return v, np.asarray(c.faces)


def _push(bed, diameter, depth):
    """Mean resistance in 1 mm windows of depth as the punch goes from 1 mm above the surface to ``depth``."""
    pos, rad, surface = bed
    v, t = _punch(diameter, surface + 1e-3)
    eng = Engine(_config(), _pairs(), body_pos=pos, body_scale=rad, planes=BIN,
                 meshes=[(v, t, 1, [0.0], [[0, 0, -SPEED]])])
    n = int(math.ceil((depth + 1e-3) / SPEED / eng.cfg.dt))
    depth_m, f = [], []
    for _ in range(n // 5):
        eng.run(5)
        depth_m.append(-1e-3 - eng.mesh_offset(0)[2])
        f.append(eng.mesh_force(0)[2])
    return np.asarray(depth_m), np.asarray(f)


def _windows(depth_m, force, ranges_mm):
    d = depth_m * 1e3
    return np.array([force[(d > lo) & (d <= hi)].mean() for lo, hi in ranges_mm])


def test_resistance_grows_with_depth_and_cross_section(bed):
    """Mean resistance over the upper and the lower half of a 9 mm stroke (depth centres 2.5 and 6.75 mm: a
    factor k = 2.7 deeper) for punches of 10 and 20 mm (3 and 7 grain diameters): deeper is more and at most k^2
    (shaft friction); twice as wide is 2 (perimeter) to 8 (D^3) times more. Grain-scale stick-slip makes the force
    at any one depth scatter by a factor 2-5 in a bed this coarse, so the bands apply to the half-stroke means."""
    pos, rad, surface = bed
    assert 0.015 < surface < 0.03
    halves = ((0.5, 4.5), (4.5, 9.0))
    k = (sum(halves[1]) / 2) / (sum(halves[0]) / 2)
    curves = {d: _push(bed, d * 1e-3, 9.5e-3) for d in (10.0, 20.0)}
    res = {d: _windows(*curves[d], halves) for d in curves}
    for d, (dep, f) in curves.items():
        # little before the punch reaches the median surface (a grain may stand a radius proud of it)
        assert np.max(np.abs(f[dep < -0.5e-3])) < 0.05 * res[d][-1], d
    for d, (f1, f2) in res.items():
        assert f1 > 0 and 1.0 < f2 / f1 <= k * k, (d, f1, f2)
    for j in range(len(halves)):
        assert 2.0 <= res[20.0][j] / res[10.0][j] <= 8.0, (halves[j], res)
