"""Orchestration: scene -> engine -> H5MD output, with progress, checkpoints and bit-identical resume.

A run is a *protocol* (what happens: fill and fall, settle/compact/relax a bed, a penetration stroke) driven in
chunks of ``output.force_interval_steps`` steps. Between chunks the protocol may change the scene (a plate's
velocity) from its own JSON-able state; wall/mesh forces are sampled; frames and checkpoints are written on a
fixed step schedule. Because every decision depends only on the engine state and the protocol state at a chunk
boundary, a run resumed from a checkpoint takes exactly the same steps as an uninterrupted one.

Output files: the run writes to a hidden working file ``.<name>.partial`` beside the target; on success it is
renamed onto the target (and the XDMF sidecar written), on a failure it is removed (no partial output), and
when the process is interrupted (Ctrl-C, SIGTERM: the file is closed cleanly) or killed it stays there, with its
checkpoint ``.<name>.partial.ckpt``, for ``dem-run run --resume <target>``. (A SIGKILL in the middle of an HDF5
write can leave the working file unreadable; the resume then says so.)
"""

from __future__ import annotations

import contextlib
import io
import json
import logging
import math
import os
import threading
import time as _time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from beakplanter.checks import inside_folder, read_text
from beakplanter.errors import InputError, SimulationError
from dem_run import h5md
from dem_run import materials as mt
from dem_run import scene as sc

log = logging.getLogger(__name__)

TEMPLATE_NAMES = ("single", "double", "triple")
#: auxiliary material for the compaction plate and the half model's symmetry wall: steel's elastic constants,
#: no adhesion, no friction (a plate must not lift soil; a symmetry plane must not shear it)
FRICTIONLESS = "frictionless"


# --- building the engine ------------------------------------------------------------------------------------

@dataclass
class Setup:
    """Everything the engine is built from, in SI units, plus the names a protocol needs."""

    scene: sc.Scene
    pairs: mt.PairArrays
    rayleigh: mt.RayleighReport
    planes: list  # [(point, normal, material index, name)]
    box_lo: np.ndarray
    box_hi: np.ndarray
    meshes: list = field(default_factory=list)  # [(vertices, triangles, material, times, vels, name[, hinge])]
    solid_volume: np.ndarray | None = None  # per clump [m^3], where known
    sleep: bool = False  # the engine runs with sleeping bodies: the awake fraction is sampled and framed

    @property
    def plane_names(self) -> list[str]:
        return [p[3] for p in self.planes]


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
    planes = [((0, 0, 0), (0, 0, 1), wall, "floor"),
              ((x0, 0, 0), (1, 0, 0), smooth if scene.bin.half_model else wall,
               "symmetry" if scene.bin.half_model else "wall_x_lo"),
              ((L / 2, 0, 0), (-1, 0, 0), wall, "wall_x_hi"),
              ((0, -W / 2, 0), (0, 1, 0), wall, "wall_y_lo"),
              ((0, W / 2, 0), (0, -1, 0), wall, "wall_y_hi"),
              ((0, 0, top_z), (0, 0, -1), smooth, "plate")]
    for i, w in enumerate(scene.walls):
        planes.append((np.asarray(w.point_mm) * 1e-3, np.asarray(w.normal, float), pa.index(w.material),
                       f"wall_{i}"))
    m = 4 * scene.particles.radius_range_m[1]
    lo = np.array([x0 - m, -W / 2 - m, -m])
    hi = np.array([L / 2 + m, W / 2 + m, max(top_z, extra_top) + m])
    return Setup(scene, pa, scene.rayleigh(), planes, lo, hi)


def _template_bounds() -> np.ndarray:
    from dem_run import clumps

    out = []
    for name in TEMPLATE_NAMES:
        t = clumps.template(name)
        out.append(float(np.max(np.linalg.norm(t.offsets, axis=1) + t.radii)))
    return np.array(out)


def _template_volumes() -> np.ndarray:
    from dem_run import clumps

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
    vol = np.sum(_template_volumes()[parts["template"]] * parts["scale"] ** 3)
    L, W = scene.bin.length_mm * 1e-3, scene.bin.width_mm * 1e-3
    if scene.bin.half_model:
        L /= 2
    rb = _template_bounds()[parts["template"]] * parts["scale"]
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
    Returns the
    clump centres and the top of the highest sphere.
    """
    from dem_run import clumps

    L, W = scene.bin.length_mm * 1e-3, scene.bin.width_mm * 1e-3
    x0 = 0.0 if scene.bin.half_model else -L / 2
    tid, scale = parts["template"], parts["scale"]
    rb = _template_bounds()[tid] * scale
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
    from dem_run import clumps
    from dem_run.engine import Engine, EngineConfig, PairTable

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
                  planes=[(p[0], p[1], p[2]) for p in setup.planes],
                  meshes=[engine_mesh(m) for m in setup.meshes])


def engine_mesh(m: tuple) -> tuple:
    """The engine's mesh tuple of a Setup mesh: the first five entries, and the hinge where it has one."""
    return tuple(m[:5]) + ((m[6],) if len(m) > 6 and m[6] is not None else ())


def static_arrays(eng) -> dict:
    b = eng.bodies()
    sp = eng.spheres()
    return dict(species=b["template"], radius=b["scale"], mass=b["mass"], material=b["material"],
                sphere_radius=sp["radius"], sphere_body=sp["body"])


# --- the driver ---------------------------------------------------------------------------------------------

class Protocol:
    """What a run does. Subclasses keep all their decisions in ``self.state`` (JSON-able) so a resume repeats them.

    ``next_steps(eng, chunk)`` returns how many steps to take next (0 ends the run) and may change the scene;
    ``after(eng)`` updates the state after those steps; ``sample(eng)`` returns the observables to record.
    """

    kind = "run"
    total_steps: int | None = None  # for the ETA; None when the length is decided on the way

    def __init__(self):
        self.state: dict = {}

    def observables(self, setup: Setup) -> list[h5md.Observable]:
        obs = [h5md.Observable("kinetic_energy", (), "J")]
        if setup.sleep:
            obs.append(h5md.Observable("awake_fraction", (), "1"))
        obs += [h5md.Observable(f"{name}_force", (3,), "N") for name in setup.plane_names]
        for m in setup.meshes:
            obs += [h5md.Observable(f"{m[5]}_force", (3,), "N"), h5md.Observable(f"{m[5]}_torque", (3,), "N m"),
                    h5md.Observable(f"{m[5]}_offset", (3,), "m")]
            if len(m) > 6 and m[6] is not None:  # a hinged mesh: its torque is about the hinge, and its angle
                obs.append(h5md.Observable(f"{m[5]}_angle", (), "rad"))
        return obs

    def sample(self, eng, setup: Setup) -> dict:
        out = {"kinetic_energy": eng.kinetic_energy()}
        if setup.sleep:
            out["awake_fraction"] = eng.awake_fraction()
        for k, name in enumerate(setup.plane_names):
            out[f"{name}_force"] = eng.wall_force(k)
        for k, m in enumerate(setup.meshes):
            out[f"{m[5]}_force"] = eng.mesh_force(k)
            out[f"{m[5]}_offset"] = eng.mesh_offset(k)
            if eng.is_hinged(k):
                out[f"{m[5]}_torque"] = eng.mesh_hinge_torque(k)
                out[f"{m[5]}_angle"] = eng.mesh_angle(k)
            else:
                out[f"{m[5]}_torque"] = eng.mesh_torque(k)
        return out

    def next_steps(self, eng, chunk: int) -> int:  # pragma: no cover - abstract
        raise NotImplementedError

    def after(self, eng) -> None:
        pass

    def finish(self, eng, rf: h5md.RunFile, setup: Setup) -> dict:
        """Called once at the end; returns summary attributes for the file root."""
        return {}


class FixedDuration(Protocol):
    """Run for a fixed simulated time (``dem-run run``)."""

    kind = "run"

    def __init__(self, n_steps: int):
        super().__init__()
        self.total_steps = int(n_steps)

    def next_steps(self, eng, chunk):
        return int(min(chunk, self.total_steps - eng.step))


@dataclass
class Progress:
    step: int
    total_steps: int | None
    sim_time: float
    wall_s: float
    eta_s: float | None
    particles_per_s: float
    phase: str
    awake_fraction: float | None = None  # with sleeping bodies: the share of the bodies integrated now


@dataclass
class RunResult:
    path: Path
    steps: int
    sim_time_s: float
    wall_time_s: float
    n_bodies: int
    n_spheres: int
    summary: dict

    @property
    def particle_steps_per_s(self) -> float:
        return self.n_bodies * self.steps / self.wall_time_s if self.wall_time_s > 0 else float("nan")


def work_path(out: str | os.PathLike) -> Path:
    out = Path(out)
    return out.with_name(f".{out.name}.partial")


def drive(eng, protocol: Protocol, setup: Setup, rf: h5md.RunFile, *, progress: Callable | None = None,
          wall_before: float = 0.0) -> tuple[float, dict]:
    """Advance ``eng`` under ``protocol``, recording into ``rf``; returns (wall seconds incl. earlier, summary)."""
    out = setup.scene.output
    dt = setup.rayleigh.dt_s
    chunk = max(1, int(out.force_interval_steps))
    frame_every = max(chunk, int(round(out.frame_interval_s / dt / chunk)) * chunk)
    ckpt_every = max(chunk, int(round(out.checkpoint_interval_s / dt / chunk)) * chunk)
    t0 = _time.perf_counter()
    last_report = t0
    start_step = eng.step
    first = None
    if eng.step == 0:
        rf.write_frame(eng.step, eng.time, eng.bodies(), eng.spheres())
    while True:
        n = protocol.next_steps(eng, chunk)
        if n <= 0:
            break
        before = eng.step
        eng.run(n)
        if first is None:  # the first chunk carries the JIT compile or cache load: keep it out of the rate
            first = (eng.step, _time.perf_counter())
        protocol.after(eng)
        for name, val in protocol.sample(eng, setup).items():
            rf.sample(name, eng.step, eng.time, val)
        if eng.step // frame_every > before // frame_every:
            rf.write_frame(eng.step, eng.time, eng.bodies(), eng.spheres())
        if eng.step // ckpt_every > before // ckpt_every:
            wall = wall_before + _time.perf_counter() - t0
            rf.write_checkpoint(eng.step, eng.time, eng.get_state(),
                                {"protocol": protocol.state, "wall_s": wall})
        now = _time.perf_counter()
        if progress is not None and now - last_report >= out.progress_interval_s:
            last_report = now
            done = eng.step - start_step
            rate = done / (now - t0) if now > t0 else 0.0
            eta = (protocol.total_steps - eng.step) / rate if protocol.total_steps and rate > 0 else None
            progress(Progress(eng.step, protocol.total_steps, eng.time, wall_before + now - t0, eta,
                              rate * eng.n_bodies, protocol.state.get("phase", protocol.kind),
                              eng.awake_fraction() if setup.sleep else None))
        if _TERMINATE_REQUESTED.is_set():
            raise Terminated()
    # the last state is always a frame
    steps = rf.h5["particles/soil/position/step"]
    if steps.shape[0] == 0 or int(steps[-1]) != eng.step:
        rf.write_frame(eng.step, eng.time, eng.bodies(), eng.spheres())
    t_end = _time.perf_counter()
    wall = wall_before + t_end - t0
    summary = protocol.finish(eng, rf, setup)
    if first is not None and eng.step > first[0] and t_end > first[1]:
        summary["steady_steps_per_s"] = (eng.step - first[0]) / (t_end - first[1])
        summary["first_chunk_s"] = first[1] - t0
    return wall, summary


def execute(out: str | os.PathLike, *, schema: str, setup: Setup, eng, protocol: Protocol, provenance: dict,
            parameters: dict, progress: Callable | None = None, resume: bool = False,
            write_extra: Callable | None = None) -> RunResult:
    """Run ``protocol`` on ``eng`` into ``out`` atomically (see the module docstring); resumable."""
    out = Path(out)
    folder = out.parent if str(out.parent) else Path(".")
    if not folder.is_dir():
        raise InputError(f"{out}: folder {folder} does not exist; create it first")
    work = work_path(out)
    wall_before = 0.0
    if resume:
        try:
            rf = h5md.RunFile(work, "r+")
        except OSError:
            raise InputError(f"{work}: the interrupted run's file is unreadable (truncated or torn: the process was "
                             f"probably killed mid-write); start the run again") from None
        try:
            try:
                step, t, state, driver = rf.read_checkpoint()
            except (OSError, KeyError, ValueError):
                raise InputError(f"{rf.ckpt_path}: the checkpoint is unreadable (truncated or torn: the process was "
                                 f"probably killed mid-write); start the run again") from None
            eng.set_state(state)
            protocol.state = driver["protocol"]
            wall_before = float(driver.get("wall_s", 0.0))
            log.info("resuming %s from step %d (t = %.6g s)", out, step, t)
        except BaseException:
            rf.close()
            raise
    else:
        rf = h5md.RunFile.create(work, schema=schema, scene_dict=setup.scene.to_dict(), parameters=parameters,
                                 provenance=provenance, static=static_arrays(eng), box_lo=setup.box_lo,
                                 box_hi=setup.box_hi, observables=protocol.observables(setup),
                                 awake_frames=setup.sleep)
        rf.set_attrs("/", driver_kind=protocol.kind)
        if write_extra is not None:
            write_extra(rf)
        rf.write_checkpoint(eng.step, eng.time, eng.get_state(), {"protocol": protocol.state, "wall_s": 0.0})
    try:
        with _term_as_interrupt():
            wall, summary = drive(eng, protocol, setup, rf, progress=progress, wall_before=wall_before)
        steps = eng.step
        if setup.sleep:  # the time mean over the samples (those before a resume included)
            rf.flush()
            awake = rf.h5["observables/awake_fraction/value"][()]
            summary["awake_fraction_mean"] = float(np.mean(awake)) if len(awake) else 1.0
        res = RunResult(out, steps, eng.time, wall, eng.n_bodies, eng.n_spheres, summary)
        rf.set_attrs("/", steps=int(steps), sim_time_s=float(eng.time), wall_time_s=float(wall),
                     n_bodies=int(eng.n_bodies), n_spheres=int(eng.n_spheres),
                     particle_steps_per_s=float(res.particle_steps_per_s), summary_json=json.dumps(summary),
                     steady_steps_per_s=float(summary.get("steady_steps_per_s", float("nan"))),
                     first_chunk_s=float(summary.get("first_chunk_s", float("nan"))),
                     **({"awake_fraction_mean": summary["awake_fraction_mean"]} if setup.sleep else {}))
        times = rf.h5["particles/spheres/position/time"][()]
        rf.close()
        rf.drop_checkpoint()  # a finished file is not resumable; its final state is its last frame
    except (KeyboardInterrupt, SystemExit):
        rf.close()
        log.warning("interrupted; resume with 'dem-run run --resume %s'", out)
        raise
    except BaseException:
        rf.close()
        rf.drop_checkpoint()
        with contextlib.suppress(FileNotFoundError):
            work.unlink()
        raise
    os.replace(work, out)
    h5md.write_xdmf(h5md.xdmf_path(out), out.name, times, eng.n_spheres)
    return res


class Terminated(KeyboardInterrupt):
    """SIGTERM during a run: handled like Ctrl-C, so the HDF5 file is closed cleanly and stays resumable."""


_TERMINATE_REQUESTED = threading.Event()


@contextlib.contextmanager
def _term_as_interrupt():
    import signal

    if threading.current_thread() is not threading.main_thread():
        yield
        return

    # Raising from the handler can land inside a weakref callback or an h5py write, where the exception is
    # swallowed or leaves the file torn; so the first SIGTERM only asks, and drive() stops at the next chunk
    # boundary. A second SIGTERM raises at once.
    def handler(signum, frame):
        if _TERMINATE_REQUESTED.is_set():
            raise Terminated()
        _TERMINATE_REQUESTED.set()

    _TERMINATE_REQUESTED.clear()
    old = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)
        asked = _TERMINATE_REQUESTED.is_set()
        _TERMINATE_REQUESTED.clear()
    if asked:  # a SIGTERM that came after the last chunk boundary is still honoured
        raise Terminated()


def resume_info(out: str | os.PathLike) -> tuple[Path, dict]:
    """The working file of an interrupted run and its recorded run description (``resume_json``)."""
    out = Path(out)
    work = work_path(out)
    if not work.is_file():
        if out.is_file():
            raise InputError(f"{out}: the run already finished (nothing to resume)")
        raise InputError(f"{out}: no interrupted run found ({work.name} is missing); start it with 'dem-run run'")
    import h5py

    try:
        f = h5py.File(work, "r")
    except OSError:
        raise InputError(f"{work}: the interrupted run's file is unreadable (truncated or torn: the process was "
                         f"probably killed mid-write); start the run again") from None
    with f:
        if "resume_json" not in f.attrs or not work.with_name(work.name + ".ckpt").is_file():
            raise InputError(f"{work}: has no checkpoint to resume from; start the run again")
        return work, json.loads(f.attrs["resume_json"])


# --- `dem-run run`: fill a bin and run for solver.duration_s --------------------------------------------

def scene_path(scene: sc.Scene, name: str, key: str) -> Path:
    """A file a scene names: relative to the scene file's folder only, and refused if it leaves that folder.

    A preset names no files; a path given to a preset with --set is the user's own, relative to the working folder.
    """
    if scene.source.startswith("preset:") or not scene.source or scene.source.startswith("<"):
        return Path(name)
    return inside_folder(name, Path(scene.source).parent, f"{scene.source}: {key}")


def load_meshes(scene: sc.Scene, pa: mt.PairArrays) -> list:
    from dem_run.penetrate import load_stl

    meshes = []
    for i, m in enumerate(scene.meshes):
        path = scene_path(scene, m.file, f"meshes[{i}].file")
        verts, tris = load_stl(path, check_planter=False)
        verts = verts + np.asarray(m.position_mm) * 1e-3
        hinge = None
        if m.hinge_axis:
            from dem_run.engine import Hinge

            hinge = Hinge(point=tuple(1e-3 * np.asarray(m.hinge_point_mm, float)), axis=tuple(m.hinge_axis),
                          angular_velocity=tuple(m.angular_velocity_rad_s))
        meshes.append((verts, tris, pa.index(m.material), np.asarray(m.motion_times_s),
                       np.asarray(m.motion_velocity_m_s), f"mesh_{i}", hinge))
    return meshes


PARTICLE_COLUMNS = ["x_mm", "y_mm", "z_mm", "template", "radius_mm"]


def read_particle_list(scene: sc.Scene) -> dict:
    """The explicit particle list of ``particles.file``: positions [m], templates, component radii [m], quaternions."""
    import csv

    path = scene_path(scene, scene.particles.file, "particles.file")
    if not path.is_file():
        raise InputError(f"{scene.source}: particles.file = {scene.particles.file!r}: no such file ({path})")
    rows = list(csv.reader(io.StringIO(read_text(path, "particle list", "list x_mm,y_mm,z_mm,template,radius_mm"))))
    if not rows or rows[0][:5] != PARTICLE_COLUMNS or len(rows[0]) not in (5, 9):
        raise InputError(f"{path}: expected the header {','.join(PARTICLE_COLUMNS)}[,qw,qx,qy,qz]; got "
                         f"{','.join(rows[0]) if rows else 'an empty file'}")
    body = rows[1:]
    if not body:
        raise InputError(f"{path}: lists no particles")
    names = {n: i for i, n in enumerate(TEMPLATE_NAMES)}
    pos, tid, rad, quat = [], [], [], []
    for k, row in enumerate(body, start=2):
        try:
            x, y, z, r = float(row[0]), float(row[1]), float(row[2]), float(row[4])
            t = names[row[3]] if row[3] in names else int(row[3])
            q = [float(v) for v in row[5:9]] if len(row) >= 9 else [1.0, 0.0, 0.0, 0.0]
        except (ValueError, IndexError):
            raise InputError(f"{path}: line {k}: expected numbers (template: single/double/triple or 0-2)") from None
        if not (r > 0 and math.isfinite(r)):
            raise InputError(f"{path}: line {k}: radius_mm = {row[4]}: radii must be > 0")
        if t not in (0, 1, 2):
            raise InputError(f"{path}: line {k}: template {row[3]!r}: use single, double or triple")
        if not np.linalg.norm(q) > 0:
            raise InputError(f"{path}: line {k}: the quaternion is zero")
        pos.append((x * 1e-3, y * 1e-3, z * 1e-3))
        tid.append(t)
        rad.append(r * 1e-3)
        quat.append(q)
    q = np.asarray(quat, float)
    return dict(pos=np.asarray(pos), template=np.asarray(tid, np.int64), scale=np.asarray(rad),
                quat=q / np.linalg.norm(q, axis=1)[:, None])


def build_run(scene: sc.Scene, seed: int, threads: int | None = None):
    """Setup, engine and protocol of ``dem-run run``: particles inserted in the bin (or listed), walls, meshes."""
    rng = np.random.default_rng(seed)
    if scene.particles.file:
        parts = read_particle_list(scene)
        pos = parts["pos"]
        top = float(np.max(pos[:, 2] + _template_bounds()[parts["template"]] * parts["scale"]))
    else:
        parts = draw_particles(scene, rng)
        pos, top = insert_particles(scene, parts, rng)
    setup = bin_setup(scene, top_z=top + scene.particles.radius_range_m[1])
    if scene.particles.file:  # the time step comes from the smallest listed radius
        r_min = float(parts["scale"].min())
        setup.rayleigh = mt.time_step(r_min, scene.material(scene.particles.material), scene.solver.dt_fraction,
                                      scene.solver.max_dt_fraction)
        setup.box_hi[2] = max(setup.box_hi[2], top + 4 * float(parts["scale"].max()))
    setup.meshes = load_meshes(scene, setup.pairs)
    if setup.meshes:
        top = max(float(m[0][:, 2].max()) for m in setup.meshes)
        setup.box_hi[2] = max(setup.box_hi[2], top)
    setup.sleep = scene.solver.sleep
    eng = make_engine(setup, dict(pos=pos, quat=parts["quat"], template=parts["template"], scale=parts["scale"]),
                      threads, sleep=setup.sleep)
    n_steps = int(math.ceil(scene.solver.duration_s / setup.rayleigh.dt_s))
    return setup, eng, FixedDuration(n_steps)


def run_parameters(setup: Setup, seed: int, **extra) -> dict:
    rep = setup.rayleigh
    return dict(seed=int(seed), dt_s=rep.dt_s, rayleigh_s=rep.rayleigh_s, rayleigh_radius_m=rep.radius_m,
                dt_fraction=rep.dt_fraction, planes=setup.plane_names, box_lo=[float(x) for x in setup.box_lo],
                box_hi=[float(x) for x in setup.box_hi],
                materials=setup.pairs.names, **extra)


def run_scene(scene_ref: str, out: str, *, seed: int = 0, threads: int | None = None, overrides=(),
              provenance: dict, progress: Callable | None = None) -> RunResult:
    scene = sc.load(scene_ref, list(overrides))
    setup, eng, proto = build_run(scene, seed, threads)
    resume = {"command": "run", "scene": scene.to_dict(), "source": scene.source, "seed": seed}

    def extra(rf):
        rf.set_attrs("/", resume_json=resume)

    return execute(out, schema=h5md.RUN_SCHEMA, setup=setup, eng=eng, protocol=proto, provenance=provenance,
                   parameters=run_parameters(setup, seed), progress=progress, write_extra=extra)


def resume_run(out: str, *, threads: int | None = None, progress: Callable | None = None) -> RunResult:
    """Continue an interrupted ``run``, ``bed`` or ``penetrate`` from its last checkpoint."""
    work, info = resume_info(out)
    cmd = info.get("command")
    if cmd == "run":
        scene = sc.from_dict(info["scene"], info.get("source", str(work)))
        setup, eng, proto = build_run(scene, int(info["seed"]), threads)
        import h5py

        with h5py.File(work, "r") as f:
            prov = json.loads(f["parameters"].attrs["provenance_json"])
        return execute(out, schema=h5md.RUN_SCHEMA, setup=setup, eng=eng, protocol=proto, provenance=prov,
                       parameters={}, progress=progress, resume=True)
    if cmd == "bed":
        from dem_run import bed

        return bed.resume_bed(out, info, threads=threads, progress=progress)
    if cmd == "penetrate":
        from dem_run import penetrate

        return penetrate.resume_penetrate(out, info, threads=threads, progress=progress)
    raise InputError(f"{work}: unknown run kind {cmd!r}; start it again")
