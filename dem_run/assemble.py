"""Building a run: the soil bin's planes and materials, the clumps drawn and inserted, and the engine of a Setup.

The jobs (``dem_run.run``, ``dem_run.bed``, ``dem_run.penetrate``) assemble their :class:`dem_run.driver.Setup`
from these pieces and :func:`make_engine` turns it into an :class:`dem_run.engine.Engine`.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from beakplanter.errors import InputError, SimulationError
from dem_run import clumps
from dem_run import materials as mt
from dem_run import scene as sc
from dem_run.clumps import TEMPLATE_NAMES
from dem_run.driver import Plane, Setup
from dem_run.engine import Engine, EngineConfig, PairTable

#: auxiliary material for the compaction plate and the half model's symmetry wall: steel's elastic constants,
#: no adhesion, no friction (a plate must not lift soil; a symmetry plane must not shear it)
FRICTIONLESS = "frictionless"
#: the compaction plate's plane (parked above the soil outside the bed protocol)
PLATE = "plate"


def material_setup(scene: sc.Scene) -> mt.PairArrays:
    soil = scene.particles.material
    wall = scene.material(scene.bin.wall_material)
    aux = mt.Material(FRICTIONLESS, wall.density, wall.shear_modulus, wall.poisson)
    e_wall = {i.key: i for i in scene.interactions}[tuple(sorted((soil, wall.name)))].restitution
    aux_it = mt.Interaction(soil, FRICTIONLESS, 0.0, e_wall, 0.0, 0.0)
    return scene.pair_arrays([aux], [aux_it])


def bin_setup(scene: sc.Scene, top_z: float, extra_top: float = 0.0) -> Setup:
    """Bin planes (floor, four walls or three plus a symmetry wall) and a parked compaction plate at ``top_z``."""
    pa = material_setup(scene)
    L, W = scene.bin.length_mm * 1e-3, scene.bin.width_mm * 1e-3
    wall = pa.index(scene.bin.wall_material)
    smooth = pa.index(FRICTIONLESS)
    x0 = 0.0 if scene.bin.half_model else -L / 2
    planes = [Plane((0, 0, 0), (0, 0, 1), wall, "floor"),
              Plane((x0, 0, 0), (1, 0, 0), smooth if scene.bin.half_model else wall,
                    "symmetry" if scene.bin.half_model else "wall_x_lo"),
              Plane((L / 2, 0, 0), (-1, 0, 0), wall, "wall_x_hi"),
              Plane((0, -W / 2, 0), (0, 1, 0), wall, "wall_y_lo"),
              Plane((0, W / 2, 0), (0, -1, 0), wall, "wall_y_hi"),
              Plane((0, 0, top_z), (0, 0, -1), smooth, PLATE)]
    for i, w in enumerate(scene.walls):
        planes.append(Plane(np.asarray(w.point_mm) * 1e-3, np.asarray(w.normal, float), pa.index(w.material),
                            f"wall_{i}"))
    m = 4 * scene.particles.radius_range_m[1]
    lo = np.array([x0 - m, -W / 2 - m, -m])
    hi = np.array([L / 2 + m, W / 2 + m, max(top_z, extra_top) + m])
    return Setup(scene, pa, scene.rayleigh(), planes, lo, hi)


def template_bounds() -> np.ndarray:
    """Bounding radius of each template (in units of its component radius), in template-id order."""
    out = []
    for name in TEMPLATE_NAMES:
        t = clumps.template(name)
        out.append(float(np.max(np.linalg.norm(t.offsets, axis=1) + t.radii)))
    return np.array(out)


def template_volumes() -> np.ndarray:
    """Volume of each template (in units of its component radius cubed), in template-id order."""
    return np.array([clumps.template(n).volume for n in TEMPLATE_NAMES])


def draw_particles(scene: sc.Scene, rng: np.random.Generator) -> dict:
    """Templates (by the mix), component radii (uniform) and random orientations of ``particles.count`` clumps."""
    p = scene.particles
    n = p.count
    tid = rng.choice(3, size=n, p=np.asarray(p.mix) / np.sum(p.mix))
    r0, r1 = p.radius_range_m
    scale = rng.uniform(r0, r1, size=n)
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1)[:, None]
    return dict(template=tid.astype(np.int64), scale=scale, quat=q)


def insertion_height(scene: sc.Scene, parts: dict) -> float:
    """Height of the column that holds the clumps at a solid fraction of ``particles.insert_packing``."""
    vol = np.sum(template_volumes()[parts["template"]] * parts["scale"] ** 3)
    L, W = scene.bin.length_mm * 1e-3, scene.bin.width_mm * 1e-3
    if scene.bin.half_model:
        L /= 2
    rb = template_bounds()[parts["template"]] * parts["scale"]
    return float(vol / (scene.particles.insert_packing * L * W) + 2 * rb.max())


def _quat_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors v (n, k, 3) by unit quaternions q (n, 4) = (w, x, y, z)."""
    w, u = q[:, None, :1], q[:, None, 1:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def insert_particles(scene: sc.Scene, parts: dict, rng: np.random.Generator, z0: float = 0.0,
                     height: float | None = None, max_rounds: int = 600) -> tuple[np.ndarray, float]:
    """Random non-overlapping insertion of the clumps (their component spheres, as oriented) into the bin.

    Random sequential addition in batches: every round proposes a position for each clump still waiting and
    accepts those whose spheres clear the placed spheres and the spheres of earlier proposals in the same round.
    After ten rounds that each place less than 1 % of the waiting clumps, the rest go into a new layer on top.
    Returns the clump centres and the top of the highest sphere.
    """
    L, W = scene.bin.length_mm * 1e-3, scene.bin.width_mm * 1e-3
    x0 = 0.0 if scene.bin.half_model else -L / 2
    tid, scale = parts["template"], parts["scale"]
    rb = template_bounds()[tid] * scale
    n = len(rb)
    if np.any(2 * rb > min(L / 2 - x0 if scene.bin.half_model else L, W)):
        raise InputError(f"{scene.source}: particles are larger than the bin; enlarge bin.length_mm/width_mm or "
                         f"lower particles.size_max_mm/coarse_grain")
    temps = [clumps.template(nm) for nm in TEMPLATE_NAMES]
    off = np.zeros((n, 3, 3))
    rad = np.zeros((n, 3))  # 0 marks an absent sphere
    for t, tp in enumerate(temps):
        sel = tid == t
        k = tp.n_spheres
        off[sel, :k] = tp.offsets[None] * scale[sel, None, None]
        rad[sel, :k] = tp.radii[None] * scale[sel, None]
    off = _quat_rotate(parts["quat"], off)
    r_sph = float(rad.max())
    H = insertion_height(scene, parts) if height is None else height
    pos = np.full((n, 3), np.nan)
    waiting = np.argsort(-scale, kind="stable")  # big first: they are the hard ones to fit
    placed_c = np.zeros((0, 3))
    placed_r = np.zeros(0)
    rbmax = float(rb.max())
    zlo = 0.0
    idle = 0
    for _ in range(max_rounds):
        if len(waiting) == 0:
            break
        m = len(waiting)
        r = scale[waiting]  # centre margin; the spheres themselves are checked against the walls below
        cand = np.column_stack([
            rng.uniform(x0 + r, L / 2 - r),
            rng.uniform(-W / 2 + r, W / 2 - r),
            z0 + rng.uniform(np.maximum(zlo, r), np.maximum(H - r, np.maximum(zlo, r) + 1e-12)),
        ])
        cs = cand[:, None, :] + off[waiting]  # (m, 3, 3) candidate sphere centres
        cr = rad[waiting]
        present = cr > 0
        owner = np.broadcast_to(np.arange(m)[:, None], (m, 3))[present]
        sc_ = cs[present]
        sr = cr[present]
        inside = ((sc_[:, 0] - sr >= x0) & (sc_[:, 0] + sr <= L / 2) & (sc_[:, 1] - sr >= -W / 2)
                  & (sc_[:, 1] + sr <= W / 2) & (sc_[:, 2] - sr >= z0))
        ok = np.ones(m, bool)
        ok[owner[~inside]] = False
        if len(placed_r):
            near = cKDTree(sc_).sparse_distance_matrix(cKDTree(placed_c), 2 * r_sph, output_type="ndarray")
            if len(near):
                hit = near["v"] < sr[near["i"]] + placed_r[near["j"]]
                ok[owner[near["i"][hit]]] = False
        keep = ok[owner]
        idx = np.flatnonzero(keep)
        if len(idx) > 1:
            pairs = cKDTree(sc_[idx]).query_pairs(2 * r_sph, output_type="ndarray")
            if len(pairs):
                a, b = idx[pairs[:, 0]], idx[pairs[:, 1]]
                other = owner[a] != owner[b]
                clash = other & (np.linalg.norm(sc_[a] - sc_[b], axis=1) < sr[a] + sr[b])
                ok[np.maximum(owner[a], owner[b])[clash]] = False
        new = waiting[ok]
        pos[new] = cand[ok]
        newsph = ok[owner]
        placed_c = np.concatenate([placed_c, sc_[newsph]])
        placed_r = np.concatenate([placed_r, sr[newsph]])
        waiting = waiting[~ok]
        idle = idle + 1 if len(new) < 0.01 * m else 0
        if idle >= 10:  # the column is full: open a new layer on top for the rest
            zlo = H - rbmax
            H += 2 * rbmax
            idle = 0
    if len(waiting):
        raise SimulationError(f"{scene.source}: could not insert {len(waiting)} of {n} particles without overlap; "
                              f"lower particles.insert_packing")
    return pos, float(np.max(placed_c[:, 2] + placed_r))


def sleep_config(scene: sc.Scene) -> dict:
    """The engine's sleeping settings from ``[solver]`` (SI units)."""
    s = scene.solver
    dist = s.wake_distance_mm * 1e-3 if s.wake_distance_mm >= 0 else scene.particles.mean_diameter_m
    return dict(sleep=s.sleep, sleep_speed=s.sleep_speed_m_s, sleep_time=s.sleep_time_s, wake_speed=s.wake_speed_m_s,
                wake_force_fraction=s.wake_force_fraction, wake_distance=dist, sleep_check_steps=s.sleep_check_steps)


def make_engine(setup: Setup, bodies: dict, threads: int | None = None, sleep: bool = False):
    """An :class:`dem_run.engine.Engine` for ``setup`` with ``bodies`` (pos, quat, vel, omega, template, scale).

    ``sleep``: take the sleeping settings of ``[solver]`` (a penetration, ``dem-run run``); a bed is prepared with
    every body awake."""
    s = setup.scene
    pa = setup.pairs
    pairs = PairTable.from_materials(density=pa.density, nu=pa.nu, G=pa.G, pair_gamma=pa.pair_gamma,
                                     pair_e=pa.pair_e, pair_mu=pa.pair_mu, pair_mu_r=pa.pair_mu_r)
    cfg = EngineConfig(dt=setup.rayleigh.dt_s, domain_lo=tuple(setup.box_lo), domain_hi=tuple(setup.box_hi),
                       integrator=s.solver.integrator, contact=s.solver.contact,
                       friction_limit=s.solver.friction_limit, rolling=s.solver.rolling,
                       skin=s.solver.skin * s.particles.radius_range_m[0],
                       threads=threads if threads else (s.solver.threads or None),
                       watch_overlap=s.solver.watch_overlap,
                       sort_interval=None if s.solver.sort_interval < 0 else s.solver.sort_interval,
                       **sleep_config(s) if sleep else {})
    nb = len(bodies["pos"])
    soil = pa.index(s.particles.material)
    return Engine(cfg, pairs, body_pos=bodies["pos"], body_quat=bodies["quat"], body_vel=bodies.get("vel"),
                  body_omega=bodies.get("omega"), body_template=bodies["template"], body_scale=bodies["scale"],
                  templates=[clumps.template(n) for n in TEMPLATE_NAMES],
                  body_material=np.full(nb, soil, np.int64),
                  planes=[(p.point, p.normal, p.material) for p in setup.planes], meshes=list(setup.meshes))


def run_parameters(setup: Setup, seed: int, **extra) -> dict:
    """The ``/parameters`` every run file records: seed, time step, planes, box, materials (and ``extra``)."""
    rep = setup.rayleigh
    return dict(seed=int(seed), dt_s=rep.dt_s, rayleigh_s=rep.rayleigh_s, rayleigh_radius_m=rep.radius_m,
                dt_fraction=rep.dt_fraction, planes=setup.plane_names, box_lo=[float(x) for x in setup.box_lo],
                box_hi=[float(x) for x in setup.box_hi],
                materials=setup.pairs.names, **extra)
