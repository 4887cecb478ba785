"""``dem-run bed``: fill, settle, compact, lift and relax a soil bin (docs/physics.md §13).

1. Fill: random non-overlapping insertion of the clumps into a column over the bin (``dem_run.assemble``); while
   the column falls, speeds are capped at ``bed.fill_max_speed_m_s`` (a gentle deposition; see ``_cap_speed``).
2. Settle under gravity until the kinetic energy per particle is below ½·m̄·v² (``bed.settle_rms_velocity_m_s``)
   and the bed height changed by less than ``bed.settle_height_tol_mm`` since the previous check, at two
   consecutive checks (the paper's "low and nearly constant kinetic energy and no obvious change in bed height").
3. Compact: a flat plate (frictionless and non-cohesive, so that it does not lift soil when it retracts) starts
   above the highest particle, comes down at ``bed.compact_approach_speed_m_s`` to one radius above the bulk top
   of the bed (the 99.9th percentile of the particle tops: clumps stuck on the steel walls by adhesion can stand
   far above it, 130 mm in the 100,000-clump bed, and a plate at ``compact_speed_m_s`` from there never reached
   the soil within ``compact_max_s``), then at ``bed.compact_speed_m_s`` until the pressure on it reaches
   ``bed.compact_pressure_kPa``, stays there for ``bed.compact_hold_s``, then lifts clear of the bed.
4. Relax for ``bed.relax_s``.

The bed file (schema ``dem_run.bed/1``, ``dem_run.formats.read_bed``) records the scene, the seed, every phase's
timing and the final state (``/bed``); ``bed_key`` is the hash of everything the bed depends on, so a bed with the
same parameters and seed is reused instead of rebuilt. The job's spec (recorded for a resume) is the scene, where it
came from and the seed.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from beakplanter import __version__
from beakplanter.errors import InputError
from dem_run import assemble, h5md
from dem_run import driver as dv
from dem_run import formats as fmt
from dem_run import scene as sc
from dem_run.assemble import PLATE

log = logging.getLogger(__name__)

BED_SECTIONS = ("materials", "interactions", "particles", "bin", "bed")


def bed_key(scene: sc.Scene, seed: int) -> str:
    """What a bed depends on: soil, particles, bin, bed protocol, the physics switches of the solver, the seed."""
    s = scene.solver
    solver = dict(dt_fraction=s.dt_fraction, integrator=s.integrator, contact=s.contact,
                  friction_limit=s.friction_limit, skin=s.skin)
    if s.rolling != "edem":  # keys of beds made before the switch existed stay valid
        solver["rolling"] = s.rolling
    return scene.digest(BED_SECTIONS, seed=int(seed), solver=solver, version=__version__)


def surface_height(pos: np.ndarray, radius: np.ndarray, lo_xy, hi_xy, cell: float) -> float:
    """Bed surface: the median over a grid of columns (``cell`` wide) of the highest sphere top in each column."""
    lo_xy = np.asarray(lo_xy, float)
    hi_xy = np.asarray(hi_xy, float)
    n = np.maximum(1, ((hi_xy - lo_xy) / cell).astype(int))
    ij = np.clip(((pos[:, :2] - lo_xy) / (hi_xy - lo_xy) * n).astype(int), 0, n - 1)
    flat = ij[:, 0] * n[1] + ij[:, 1]
    top = np.full(n[0] * n[1], -np.inf)
    np.maximum.at(top, flat, pos[:, 2] + radius)
    top = top[np.isfinite(top)]
    return float(np.median(top)) if len(top) else 0.0


def bin_xy(scene: sc.Scene):
    L, W = scene.bin.length_mm * 1e-3, scene.bin.width_mm * 1e-3
    x0 = 0.0 if scene.bin.half_model else -L / 2
    return (x0, -W / 2), (L / 2, W / 2), (L / 2 - x0) * W


#: how fast the speed cap opens up with height above the expected bed top [1/s]: particles high in the poured
#: column fall quickly and are braked to ``fill_max_speed_m_s`` as they near the pile; a gradient of 5/s keeps the
#: speed difference between neighbours a particle diameter apart well below the cap
FILL_BRAKE_RATE = 5.0


def _cap_speed(eng, vmax: float, z_bed: float = np.inf) -> None:
    """Scale down bodies faster than ``vmax + FILL_BRAKE_RATE·(z − z_bed)⁺`` (spin with them) while the column falls.

    The soil is soft (G = 1.5 MPa): a free fall of the inserted column would hit the floor at several m/s and
    overlap by more than the stability watch allows, so the fill is a gentle, artificial deposition; the bed
    then settles, is compacted and relaxes under its own dynamics.
    """
    eng.cap_speeds(vmax, FILL_BRAKE_RATE, z_bed)


def _plane_point(eng, k) -> np.ndarray:
    return eng.plane(k)[0]


class BedProtocol(dv.Protocol):
    kind = "bed"

    def __init__(self, setup: dv.Setup, mean_mass: float):
        super().__init__()
        s = setup.scene
        self.setup = setup
        self.spec = s.bed
        self.dt = setup.rayleigh.dt_s
        self.plate = setup.plane_names.index(PLATE)
        self.lo_xy, self.hi_xy, self.area = bin_xy(s)
        self.cell = 2 * s.particles.mean_diameter_m
        self.ke_limit = 0.5 * mean_mass * self.spec.settle_rms_velocity_m_s ** 2
        self.check_steps = max(1, int(round(self.spec.settle_check_s / self.dt)))
        self.r_max = s.particles.radius_range_m[1]
        # a loose bed (solid fraction 0.4) is higher than the final one: braking starts early rather than late
        self.z_bed_estimate = float(np.sum(setup.solid_volume) / (0.4 * self.area))
        self.state = dict(phase="settle", clamp=True, next_check=self.check_steps, last_height=None, stable=0,
                          settled=False, settle_time_s=None, phase_until=None, pressure_max_Pa=0.0,
                          compact_start_s=None, compact_reached_s=None, lift_done_s=None, approach_start_s=None,
                          approach_to_z=None)

    def observables(self, setup):
        return super().observables(setup) + [h5md.Observable("plate_pressure", (), "Pa")]

    def sample(self, eng, setup):
        out = super().sample(eng, setup)
        out["plate_pressure"] = self.pressure(eng)
        return out

    def pressure(self, eng) -> float:
        return float(eng.wall_force(self.plate)[2] / self.area)

    def height(self, eng) -> float:
        sp = eng.spheres()
        return surface_height(sp["pos"], sp["radius"], self.lo_xy, self.hi_xy, self.cell)

    def top(self, eng) -> float:
        sp = eng.spheres()
        return float(np.max(sp["pos"][:, 2] + sp["radius"]))

    def bulk_top(self, eng) -> float:
        sp = eng.spheres()
        return float(np.percentile(sp["pos"][:, 2] + sp["radius"], 99.9))

    def next_steps(self, eng, chunk):
        st = self.state
        ph = st["phase"]
        if ph == "done":
            return 0
        if ph == "settle":
            return int(max(1, min(chunk, st["next_check"] - eng.step)))
        return chunk

    def _set_plate(self, eng, z: float, vz: float) -> None:
        eng.set_plane(self.plate, (0.0, 0.0, z), (0.0, 0.0, -1.0), (0.0, 0.0, vz))

    def after(self, eng):
        st = self.state
        sp = self.spec
        t = eng.time
        ph = st["phase"]
        if ph == "settle" and st["clamp"]:
            _cap_speed(eng, sp.fill_max_speed_m_s, self.z_bed_estimate)
        if ph == "settle" and eng.step >= st["next_check"]:
            st["next_check"] = eng.step + self.check_steps
            h = self.height(eng)
            ke = eng.kinetic_energy() / eng.n_bodies
            calm = ke < self.ke_limit
            steady = st["last_height"] is not None and abs(h - st["last_height"]) < sp.settle_height_tol_mm * 1e-3
            if st["clamp"] and calm:
                st["clamp"] = False  # from here on the bed settles by its own dynamics
                calm = False
            st["stable"] = st["stable"] + 1 if (calm and steady) else 0
            st["last_height"] = h
            log.debug("settle t=%.3f s: KE/particle %.3g J (limit %.3g), height %.4f m", t, ke, self.ke_limit, h)
            if st["stable"] >= 2 or t >= sp.settle_max_s:
                st["settled"] = st["stable"] >= 2
                st["settle_time_s"] = t
                if not st["settled"]:
                    log.warning("bed not settled after %.3g s (KE/particle %.3g J, limit %.3g J); continuing",
                                t, ke, self.ke_limit)
                if sp.compact_pressure_kPa > 0:
                    start = self.top(eng) + 0.25 * self.r_max
                    target = self.bulk_top(eng) + self.r_max
                    if start > target and sp.compact_approach_speed_m_s > sp.compact_speed_m_s:
                        st["phase"] = "approach"
                        st["approach_start_s"] = t
                        st["approach_to_z"] = target
                        self._set_plate(eng, start, -sp.compact_approach_speed_m_s)
                    else:
                        st["phase"] = "compact"
                        st["compact_start_s"] = t
                        self._set_plate(eng, start, -sp.compact_speed_m_s)
                else:
                    self._start_relax(eng)
        elif ph == "approach":
            z = _plane_point(eng, self.plate)[2]
            if z <= st["approach_to_z"] or self.pressure(eng) >= 0.5 * sp.compact_pressure_kPa * 1e3:
                st["phase"] = "compact"
                st["compact_start_s"] = t
                self._set_plate(eng, z, -sp.compact_speed_m_s)
        elif ph == "compact":
            p = self.pressure(eng)
            st["pressure_max_Pa"] = max(st["pressure_max_Pa"], p)
            if p >= sp.compact_pressure_kPa * 1e3:
                st["phase"] = "hold"
                st["compact_reached_s"] = t
                st["phase_until"] = t + sp.compact_hold_s
                self._set_plate(eng, _plane_point(eng, self.plate)[2], 0.0)
            elif t - st["compact_start_s"] > sp.compact_max_s:
                log.warning("plate pressure %.3g kPa below the target %.3g kPa after %.3g s; lifting the plate",
                            p / 1e3, sp.compact_pressure_kPa, sp.compact_max_s)
                self._start_lift(eng)
        elif ph == "hold":
            st["pressure_max_Pa"] = max(st["pressure_max_Pa"], self.pressure(eng))
            if t >= st["phase_until"]:
                self._start_lift(eng)
        elif ph == "lift":
            z = _plane_point(eng, self.plate)[2]
            if z > self.top(eng) and abs(self.pressure(eng)) < 1e-12:
                # clear of the soil (the plate has no adhesion range): park it well above the bed
                self._set_plate(eng, self.park_z, 0.0)
                st["lift_done_s"] = t
                self._start_relax(eng)
        elif ph == "relax" and t >= st["phase_until"]:
            st["phase"] = "done"

    @property
    def park_z(self) -> float:
        return float(self.setup.planes[self.plate].point[2])

    def _start_lift(self, eng):
        self.state["phase"] = "lift"
        self._set_plate(eng, _plane_point(eng, self.plate)[2], self.spec.compact_speed_m_s)

    def _start_relax(self, eng):
        self.state["phase"] = "relax"
        self.state["phase_until"] = eng.time + self.spec.relax_s

    def finish(self, eng, rf, setup):
        st = self.state
        sp = eng.spheres()
        b = eng.bodies()
        h = surface_height(sp["pos"], sp["radius"], self.lo_xy, self.hi_xy, self.cell)
        mass = float(b["mass"].sum())
        pairs, overlap = eng.contact_pairs()
        touching = pairs[overlap > 0]
        bodies = np.sort(sp["body"][touching], axis=1) if len(touching) else np.zeros((0, 2), np.int64)
        bodies = bodies[bodies[:, 0] != bodies[:, 1]] if len(bodies) else bodies
        n_contacts = len(np.unique(bodies, axis=0)) if len(bodies) else 0
        summary = dict(surface_z_m=h, top_z_m=float(np.max(sp["pos"][:, 2] + sp["radius"])),
                       bulk_density_kg_m3=mass / (self.area * h) if h > 0 else float("nan"),
                       coordination_number=2.0 * n_contacts / eng.n_bodies, total_mass_kg=mass,
                       n_bodies=int(eng.n_bodies), n_spheres=int(eng.n_spheres),
                       ke_per_particle_J=eng.kinetic_energy() / eng.n_bodies, bed_time_s=float(eng.time),
                       **{k: v for k, v in st.items() if k not in ("next_check", "stable", "phase_until")})
        fmt.write_bed(rf, eng.get_state(), b, summary)
        return summary


def build(scene: sc.Scene, seed: int, threads: int | None = None, key: str | None = None) -> dv.Built:
    """Setup, engine and protocol of a bed: the clumps inserted in a column over the bin, the plate parked above."""
    rng = np.random.default_rng(seed)
    parts = assemble.draw_particles(scene, rng)
    pos, top = assemble.insert_particles(scene, parts, rng)
    setup = assemble.bin_setup(scene, top_z=top + scene.particles.radius_range_m[1])
    setup.solid_volume = assemble.template_volumes()[parts["template"]] * parts["scale"] ** 3
    eng = assemble.make_engine(setup, dict(pos=pos, quat=parts["quat"], template=parts["template"],
                                           scale=parts["scale"]), threads)
    proto = BedProtocol(setup, float(np.mean(eng.body_masses())))
    key = bed_key(scene, seed) if key is None else key

    def extra(rf):
        rf.set_attrs("/", bed_key=key)

    return dv.Built(setup, eng, proto, assemble.run_parameters(setup, seed, bed_key=key), extra)


def _rebuild(spec: dict, threads: int | None) -> dv.Built:
    return build(sc.from_dict(spec["scene"], spec.get("source", "<resumed bed>")), int(spec["seed"]), threads)


JOB = dv.Job("bed", h5md.BED_SCHEMA, _rebuild)


def existing_bed(out: Path, key: str) -> bool:
    if not out.is_file():
        return False
    try:
        data = h5md.open_run(out, h5md.BED_SCHEMA)
    except InputError:
        return False
    return data.attrs.get("bed_key") == key


def make_bed(scene_ref: str, out: str, *, seed: int = 0, threads: int | None = None, overrides=(),
             provenance: dict, progress=None, force: bool = False) -> dv.RunResult | None:
    """Build the bed into ``out``; returns None when ``out`` already holds a bed with the same key (reused)."""
    scene = sc.load(scene_ref, list(overrides))
    key = bed_key(scene, seed)
    outp = Path(out)
    if not force and existing_bed(outp, key):
        log.info("%s: a bed with the same parameters and seed exists (bed_key %s...); reusing it", out, key[:12])
        return None
    spec = {"scene": scene.to_dict(), "source": scene.source, "seed": seed}
    return dv.start(out, JOB, spec, build(scene, seed, threads, key), provenance=provenance, progress=progress)
