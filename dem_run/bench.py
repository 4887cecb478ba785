"""Side-by-side throughput of dem-run and LIGGGHTS on the same scenes.

Scenes are named after the peer decks in ``benchmarks/peers/liggghts`` (``benchmarks/peers/README.md``):

* ``bed20k`` / ``bed50k``: a settled bed of 20,000 / 50,000 spheres (radius 1.5-3.0 mm in LIGGGHTS' 6 equal-number
  bins) in a 0.30 x 0.20 m steel bin, 2000 steps. dem-run: EDEM Hertz-Mindlin + JKR + rolling friction (Table 3);
  LIGGGHTS: hertz + history + sjkr + cdt with the pull-off-matched k of ``benchmarks/peers/README.md``.
* ``bed20k-plain``: the same bed, Hertz-Mindlin only (no cohesion, no rolling friction) in both codes.
* ``clumps7k``: 7000 rigid rods of three spheres (r = 2 mm, 2 mm apart) settling from their insertion, 4000 steps.
* ``tiny``: 600 spheres for tests (no peer deck: dem-run only).

The same initial state goes into both codes: LIGGGHTS settles (or inserts) once, its dump (positions, radii,
velocities, angular velocities) is loaded into :class:`dem_run.engine.Engine`, and its restart file is what the
LIGGGHTS timing run reads. Without LIGGGHTS the bed comes from a jittered lattice settled by dem-run itself
(``Bed.source`` says which). Beds are cached in the work folder (``$DEM_BENCH_WORK`` or ``build/dem_bench``).

Throughput is particle-steps per wall second of the timed loop: spheres (clump members included) x steps / s.
dem-run times ``Engine.run(steps)`` after one untimed step (JIT load, first list build); LIGGGHTS' figure comes
from its "Loop time" line. Peak memory is the peak resident set of the process (dem-run: Python + numba + the
engine; LIGGGHTS: the sum over its MPI ranks).

Library functions only (no printing); the click command ``bench`` at the bottom is registered in ``dem_run.cli``
and also runs as ``python -m dem_run.bench``.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import os
import re
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import click
import numpy as np

from beakplanter.errors import InputError, SimulationError

log = logging.getLogger(__name__)

DT = 6.47855e-5  # s, the paper's step (20 % of the Rayleigh time at the mean radius)
SKIN = 0.0015  # m, LIGGGHTS "neighbor 0.0015 bin" in every peer deck
RADIUS_BINS = (0.001625, 0.001875, 0.002125, 0.002375, 0.002625, 0.002875)  # m, settle.in's 6 templates
CLUMP_R = 0.002  # m, ms_test.in: 3 spheres of r = 2 mm, centres 2 mm apart on a line
SCHEMA = "dem_run.bench/1"
# LIGGGHTS' settled SJKR beds hold overlaps of 7 % (median) to 17 % (max) of the smaller radius (E = 4 MPa soil under
# a 40-90 mm column): the engine's default 10 % watch would stop at step 1, so the benchmark watches at 30 %.
WATCH_OVERLAP = 0.3
# internal Morton re-ordering every this many steps (EngineConfig.sort_interval, where the engine has it): the
# benchmark measures the engine as designed, not its (off) default; DEM_BENCH_SORT_INTERVAL overrides, 0 = off
SORT_INTERVAL = 1000


@dataclass(frozen=True)
class Scene:
    """A benchmark scene: what to build and how many steps to time."""

    name: str
    kind: str  # "bed" or "clumps"
    count: int  # spheres (bed) or clumps
    box: tuple  # (Lx, Ly, Lz) [m]
    steps: int
    contact: str = "edem-jkr"
    rolling: bool = True
    rolling_model: str = "edem"  # EngineConfig.rolling
    bed: str | None = None  # the bed (scene name) it loads; None: its own
    peer: str | None = "liggghts"
    settle_steps: int = 12000  # LIGGGHTS: 4000 + 8000 as in the peers' settle runs; also the dem-run fallback
    fill: float = 0.30

    @property
    def bed_name(self) -> str:
        return self.bed or self.name


SCENES = {
    "bed20k": Scene("bed20k", "bed", 20000, (0.30, 0.20, 0.30), 2000),
    "bed50k": Scene("bed50k", "bed", 50000, (0.30, 0.20, 0.30), 2000),
    "bed20k-plain": Scene("bed20k-plain", "bed", 20000, (0.30, 0.20, 0.30), 2000, contact="hertz-mindlin",
                          rolling=False, bed="bed20k"),
    "clumps7k": Scene("clumps7k", "clumps", 7000, (0.30, 0.20, 0.30), 4000, settle_steps=0),
    "tiny": Scene("tiny", "bed", 600, (0.05, 0.05, 0.10), 20, peer=None, settle_steps=300),
}
BENCH_SCENES = ("bed20k", "bed50k", "bed20k-plain", "clumps7k")


@dataclass
class Bed:
    """Initial state: one row per sphere; ``body`` groups clump members (consecutive rows)."""

    pos: np.ndarray  # (n, 3) m
    radius: np.ndarray  # (n,) m
    vel: np.ndarray  # (n, 3) m/s
    omega: np.ndarray  # (n, 3) rad/s
    body: np.ndarray  # (n,) int, body id of each sphere
    box: tuple
    source: str  # "liggghts", "dem-run lattice settle", "liggghts-derived (tiled/cropped)"
    restart: Path | None = None  # LIGGGHTS restart holding the same state (bed scenes)

    @property
    def n_spheres(self) -> int:
        return len(self.radius)


@dataclass
class DemResult:
    scene: str
    particles: int
    threads: int
    steps: int
    wall_s: float
    particle_steps_per_s: float
    peak_rss_mb: float
    baseline_rss_mb: float
    state_mb: float
    first_step_s: float
    bed_source: str
    contact: str
    extra: dict = field(default_factory=dict)


@dataclass
class PeerResult:
    name: str
    processes: int
    particles: int
    steps: int
    loop_s: float
    particle_steps_per_s: float
    peak_rss_mb: float
    log: str
    cpu_share: float | None = None


# ---------------------------------------------------------------------------------------------- locations
def repo_root() -> Path:
    return Path(__file__).resolve().parents[1]


def work_dir(work=None) -> Path:
    p = Path(work or os.environ.get("DEM_BENCH_WORK") or repo_root() / "build" / "dem_bench")
    p.mkdir(parents=True, exist_ok=True)
    return p


def decks_dir() -> Path:
    d = Path(os.environ.get("DEM_BENCH_PEERS") or repo_root() / "benchmarks" / "peers") / "liggghts"
    if not (d / "settle.in").is_file():
        raise InputError(f"bench: LIGGGHTS decks not found in {d}; run from a source checkout or set "
                         "DEM_BENCH_PEERS to the folder holding liggghts/settle.in")
    return d


def get_scene(name: str) -> Scene:
    if name not in SCENES:
        raise InputError(f"bench: unknown scene {name!r}; use one of {', '.join(SCENES)}")
    return SCENES[name]


def liggghts_available() -> bool:
    """LIGGGHTS (and mpirun for 2 processes) on PATH; ``DEM_BENCH_NO_PEER=1`` hides it (tests)."""
    if os.environ.get("DEM_BENCH_NO_PEER"):
        return False
    return shutil.which("liggghts") is not None


# ---------------------------------------------------------------------------------------------- LIGGGHTS
LOOP_RE = re.compile(r"Loop time of ([0-9.eE+-]+) on (\d+) procs? (?:\(\d+ OpenMP threads\) )?for (\d+) steps "
                     r"with (\d+) atoms")


def parse_loop_times(text: str) -> list[tuple[float, int, int, int]]:
    """``(loop_s, procs, steps, atoms)`` for every "Loop time" line of a LIGGGHTS/LAMMPS log."""
    return [(float(m[1]), int(m[2]), int(m[3]), int(m[4])) for m in LOOP_RE.finditer(text)]


def _mpi_cmd(procs: int, argv: list[str], rss_prefix: Path) -> list[str]:
    """The command line for ``procs`` ranks, each wrapped in /usr/bin/time so every rank's peak RSS is known."""
    timer = shutil.which("time") or ("/usr/bin/time" if Path("/usr/bin/time").exists() else None)
    inner = " ".join(_q(a) for a in argv)
    if timer:
        rank = "${OMPI_COMM_WORLD_RANK:-${PMI_RANK:-0}}"
        inner = f"{timer} -f '%e %U %S %M' -o {_q(str(rss_prefix))}.{rank} {inner}"
    cmd = ["sh", "-c", inner]
    if procs > 1:
        mpirun = shutil.which("mpirun")
        if mpirun is None:
            raise InputError("bench: mpirun not found; install openmpi-bin for the 2-process LIGGGHTS runs")
        cmd = [mpirun, "--allow-run-as-root", "--bind-to", "none", "-np", str(procs)] + cmd
    return cmd


def _q(s: str) -> str:
    return "'" + s.replace("'", "'\\''") + "'"


def run_liggghts(deck: str, variables: dict, procs: int, log_path: Path, timeout: float | None = None) -> tuple:
    """Run one LIGGGHTS deck; returns ``(log text, peak RSS MB summed over ranks)``. Raises SimulationError."""
    d = decks_dir()
    argv = ["liggghts", "-in", deck, "-log", str(log_path)]
    for k, v in variables.items():
        argv += ["-var", k, str(v)]
    rss_prefix = log_path.with_suffix(".rss")
    for old in log_path.parent.glob(rss_prefix.name + ".*"):
        old.unlink()
    env = dict(os.environ, OMPI_MCA_mpi_yield_when_idle=os.environ.get("OMPI_MCA_mpi_yield_when_idle", "0"))
    with open(log_path.with_suffix(".screen"), "w") as screen:
        p = subprocess.Popen(_mpi_cmd(procs, argv, rss_prefix), cwd=d, stdin=subprocess.DEVNULL, stdout=screen,
                             stderr=subprocess.STDOUT, env=env)
        try:
            _, status, ru = os.wait4(p.pid, 0)
        except BaseException:
            p.kill()
            raise
        p.returncode = os.waitstatus_to_exitcode(status)
    text = log_path.read_text(errors="replace") if log_path.exists() else ""
    if p.returncode != 0:
        tail = log_path.with_suffix(".screen").read_text(errors="replace").strip().splitlines()[-1:]
        raise SimulationError(f"bench: liggghts -in {deck} failed (exit {p.returncode}) : {' '.join(tail)}; "
                              f"see {log_path.with_suffix('.screen')}")
    ranks = [[float(w) for w in f.read_text().split()[-4:]] for f in log_path.parent.glob(rss_prefix.name + ".*")
             if f.read_text().strip()]
    rss_kb = sum(r[3] for r in ranks) if ranks else float(ru.ru_maxrss)
    # CPU share of the ranks over their whole life (setup included): shows contention from other jobs
    share = statistics.mean((r[1] + r[2]) / r[0] for r in ranks if r[0] > 0) if ranks else None
    return text, rss_kb / 1024.0, share


def _bed_paths(work: Path, bed: str) -> dict:
    b = work / "beds"
    b.mkdir(parents=True, exist_ok=True)
    return dict(restart=b / f"{bed}.restart", dump=b / f"{bed}.restart.dump", log=b / f"{bed}.settle.log",
                npz=b / f"{bed}.demrun.npz", clumps=b / f"{bed}.insert.dump", clumps_log=b / f"{bed}.insert.log")


def settle_with_liggghts(scene: Scene, work: Path) -> Path:
    """Settle (bed) or insert (clumps) once with LIGGGHTS; returns the dump. Cached."""
    paths = _bed_paths(work, scene.bed_name)
    if scene.kind == "clumps":
        if not paths["clumps"].exists():
            lx, ly, lz = scene.box
            run_liggghts("ms_test.in", dict(Nc=scene.count, Lx=lx, Ly=ly, Lz=lz, nbench=1, dodump=1,
                                            dumpfile=paths["clumps"]), 1, paths["clumps_log"])
        return paths["clumps"]
    if not (paths["restart"].exists() and paths["dump"].exists()):
        lx, ly, lz = scene.box
        run_liggghts("settle.in", dict(N=scene.count, Lx=lx, Ly=ly, Lz=lz, fill=scene.fill, nbench=4000,
                                       nfull=max(scene.settle_steps - 4000, 1), restart=paths["restart"],
                                       tag=f"settle-{scene.bed_name}"), 1, paths["log"])
    return paths["dump"]


def read_dump(path: Path) -> dict:
    """Columns of a LIGGGHTS ``write_dump custom`` file as arrays (rows sorted by id)."""
    with open(path) as f:
        lines = f.readlines()
    i = next(k for k, ln in enumerate(lines) if ln.startswith("ITEM: ATOMS"))
    cols = lines[i].split()[2:]
    data = np.loadtxt(lines[i + 1:], ndmin=2)
    if data.shape[1] != len(cols):
        raise InputError(f"bench: {path}: {data.shape[1]} columns but the header names {len(cols)}")
    out = {c: data[:, k] for k, c in enumerate(cols)}
    order = np.argsort(out["id"], kind="stable")
    return {c: v[order] for c, v in out.items()}


def bed_from_dump(path: Path, scene: Scene, restart: Path | None = None) -> Bed:
    d = read_dump(path)
    n = len(d["id"])
    pos = np.stack([d["x"], d["y"], d["z"]], axis=1)
    vel = np.stack([d["vx"], d["vy"], d["vz"]], axis=1)
    om = np.stack([d["omegax"], d["omegay"], d["omegaz"]], axis=1) if "omegax" in d else np.zeros((n, 3))
    if scene.kind == "clumps":
        if n % 3:
            raise InputError(f"bench: {path}: {n} spheres is not a whole number of 3-sphere clumps")
        body = np.repeat(np.arange(n // 3), 3)
        gap = np.linalg.norm(pos[1::3] - pos[0::3], axis=1)
        if np.max(np.abs(gap - CLUMP_R)) > 1e-6:
            raise InputError(f"bench: {path}: consecutive ids are not the clumps' spheres (gap {gap.max():.3g} m)")
    else:
        body = np.arange(n)
    return Bed(pos=pos, radius=d["radius"].copy(), vel=vel, omega=om, body=body, box=scene.box, source="liggghts",
               restart=restart)


def lattice_bed(scene: Scene, seed: int = 0) -> Bed:
    """Spheres (radii from the 6 bins) on a jittered cubic lattice above the floor: the no-LIGGGHTS start."""
    rng = np.random.default_rng(seed)
    lx, ly, _ = scene.box
    a = 2.0 * max(RADIUS_BINS) * 1.1
    nx, ny = int((lx - a) // a), int((ly - a) // a)
    nz = int(math.ceil(scene.count / (nx * ny)))
    g = np.stack(np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij"), -1).reshape(-1, 3)
    g = g[np.lexsort((g[:, 1], g[:, 0], g[:, 2]))][:scene.count]
    pos = (g + 1.0) * a + rng.uniform(-0.04, 0.04, g.shape) * a
    radius = np.asarray(RADIUS_BINS)[rng.integers(0, len(RADIUS_BINS), len(pos))]
    n = len(pos)
    return Bed(pos=pos, radius=radius, vel=np.zeros((n, 3)), omega=np.zeros((n, 3)), body=np.arange(n),
               box=scene.box, source="dem-run lattice settle")


def load_bed(scene: Scene, work=None, use_peer: bool | None = None) -> Bed:
    """The scene's initial state (cached): LIGGGHTS' bed where LIGGGHTS runs, else a dem-run-settled lattice."""
    work = work_dir(work)
    base = get_scene(scene.bed_name) if scene.bed else scene
    use_peer = liggghts_available() and base.peer is not None if use_peer is None else use_peer
    paths = _bed_paths(work, base.name)
    if use_peer:
        dump = settle_with_liggghts(base, work)
        return bed_from_dump(dump, base, restart=paths["restart"] if base.kind == "bed" else None)
    if base.kind == "clumps":
        raise InputError("bench: clumps7k needs LIGGGHTS for its insertion (fix insert/pack); install liggghts")
    if paths["npz"].exists():
        z = np.load(paths["npz"])
        return Bed(pos=z["pos"], radius=z["radius"], vel=z["vel"], omega=z["omega"], body=z["body"], box=base.box,
                   source=str(z["source"]))
    bed = lattice_bed(base)
    eng = make_engine(base, bed, threads=None)
    eng.run(base.settle_steps)
    sp, bo = eng.spheres(), eng.bodies()
    bed = Bed(pos=sp["pos"], radius=sp["radius"], vel=bo["vel"], omega=bo["omega"], body=np.arange(len(bo["vel"])),
              box=base.box, source=f"dem-run lattice settle ({base.settle_steps} steps)")
    tmp = paths["npz"].with_name(paths["npz"].stem + f".tmp-{os.getpid()}.npz")
    np.savez(tmp, pos=bed.pos, radius=bed.radius, vel=bed.vel, omega=bed.omega, body=bed.body, source=bed.source)
    os.replace(tmp, paths["npz"])
    return bed


def scaled_bed(bed: Bed, n_target: int) -> Bed:
    """A bed of about ``n_target`` spheres cut from (x < f Lx) or tiled from (nx x ny copies side by side) ``bed``.

    Settled beds of any size without settling again: a cut face loses its wall support and creeps a little, tile
    seams overlap by at most the two wall overlaps. The box follows (the walls move to the new faces).
    """
    lx, ly, lz = bed.box
    n = bed.n_spheres
    if n_target <= n:
        order = np.argsort(bed.pos[:, 0], kind="stable")[:n_target]
        keep = np.sort(order)
        cut = float(bed.pos[order[-1], 0] + bed.radius[order[-1]]) if n_target < n else lx
        return dataclasses.replace(bed, pos=bed.pos[keep], radius=bed.radius[keep], vel=bed.vel[keep],
                                   omega=bed.omega[keep], body=np.arange(len(keep)), box=(cut, ly, lz), restart=None,
                                   source=bed.source + f" (cut to {len(keep)})")
    k = int(math.ceil(n_target / n))
    nx = int(math.ceil(math.sqrt(k * ly / lx)))
    nx = max(1, min(nx, k))
    ny = int(math.ceil(k / nx))
    shifts = [(i * lx, j * ly, 0.0) for j in range(ny) for i in range(nx)][:k]
    pos = np.concatenate([bed.pos + np.array(sh) for sh in shifts])
    big = dataclasses.replace(bed, pos=pos, radius=np.tile(bed.radius, k), vel=np.tile(bed.vel, (k, 1)),
                              omega=np.tile(bed.omega, (k, 1)), body=np.arange(k * n),
                              box=(nx * lx, ny * ly, lz), restart=None, source=bed.source + f" (tiled {nx}x{ny})")
    return scaled_bed(big, n_target) if k * n > n_target else big


# ---------------------------------------------------------------------------------------------- dem-run
def pair_table(scene: Scene):
    """Table 3 soil (material 0) and steel (1); the plain scene drops rolling friction (and JKR via the model)."""
    from dem_run import materials
    from dem_run.engine import PairTable

    pa = materials.pair_arrays(list(materials.TABLE3_MATERIALS), list(materials.TABLE3_INTERACTIONS))
    kw = pa.as_kwargs()
    if not scene.rolling:
        kw["pair_mu_r"] = np.zeros_like(kw["pair_mu_r"])
    return PairTable.from_materials(density=pa.density, **kw)


def rod_template():
    from dem_run import clumps

    # n_grid 400: mass properties to ~1e-4 (plenty for a benchmark) without the 1200^2 grid's 300 MB peak
    return clumps.make_template("rod3", [[-1.0, 0, 0], [0, 0, 0], [1.0, 0, 0]], [1.0, 1.0, 1.0], n_grid=400)


def _align_quats(u0: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Unit quaternions (w, x, y, z) rotating the unit vector u0 onto each row of d (unit vectors)."""
    c = d @ u0
    ax = np.cross(np.broadcast_to(u0, d.shape), d)
    q = np.concatenate([(1.0 + c)[:, None], ax], axis=1)
    anti = 1.0 + c < 1e-12  # opposite: rotate by pi about any axis normal to u0
    if np.any(anti):
        perp = np.cross(u0, [0.0, 0.0, 1.0] if abs(u0[2]) < 0.9 else [1.0, 0.0, 0.0])
        q[anti] = np.concatenate([[0.0], perp / np.linalg.norm(perp)])
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def engine_bodies(scene: Scene, bed: Bed) -> dict:
    """Engine keyword arguments for the bed's bodies (single spheres, or rods from consecutive sphere triples)."""
    from dem_run import clumps

    if scene.kind != "clumps":
        n = bed.n_spheres
        return dict(body_pos=bed.pos, body_vel=bed.vel, body_omega=bed.omega, body_scale=bed.radius,
                    body_template=np.zeros(n, np.int64), templates=[clumps.template("single")],
                    body_material=np.zeros(n, np.int64))
    t = rod_template()
    p = bed.pos.reshape(-1, 3, 3)
    com = p.mean(axis=1)
    d = p[:, 2] - p[:, 0]
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    u0 = t.offsets[2] - t.offsets[0]
    u0 = u0 / np.linalg.norm(u0)
    nb = len(com)
    return dict(body_pos=com, body_quat=_align_quats(u0, d), body_vel=bed.vel.reshape(-1, 3, 3).mean(axis=1),
                body_omega=np.zeros((nb, 3)), body_scale=np.full(nb, CLUMP_R),
                body_template=np.zeros(nb, np.int64), templates=[t], body_material=np.zeros(nb, np.int64))


def sort_interval() -> int:
    return int(os.environ.get("DEM_BENCH_SORT_INTERVAL", SORT_INTERVAL))


def dem_skin() -> float:
    """dem-run's Verlet skin [m]: the peer decks' 1.5 mm unless DEM_BENCH_SKIN sets another (LIGGGHTS keeps its
    deck's); a skin is a numerical choice of each code, not physics (docs/dem_performance.md)."""
    v = float(os.environ.get("DEM_BENCH_SKIN", SKIN))
    if not v > 0:
        raise InputError(f"DEM_BENCH_SKIN={v}: the skin must be > 0 m")
    return v


def make_engine(scene: Scene, bed: Bed, threads: int | None = None, order: str = "as-given", meshes=()):
    """An Engine for the scene: the bed's bodies, five steel walls (floor and sides; open top), dt, skin.

    ``order`` "morton" re-orders single-sphere bodies along a Z-order curve first (profiling experiment only);
    ``meshes`` are passed through (Engine's mesh tuples, steel).
    """
    from dem_run.engine import Engine, EngineConfig

    lx, ly, lz = scene.box
    kw = engine_bodies(scene, bed)
    if order == "morton" and scene.kind != "clumps":
        perm = morton_order(kw["body_pos"], 2.0 * SKIN + 2 * max(RADIUS_BINS))
        for k in ("body_pos", "body_vel", "body_omega", "body_scale", "body_template", "body_material"):
            kw[k] = kw[k][perm]
    extra = {}
    if "sort_interval" in {f.name for f in dataclasses.fields(EngineConfig)}:
        extra["sort_interval"] = sort_interval()
    cfg = EngineConfig(dt=DT, domain_lo=(-0.02, -0.02, -0.02), domain_hi=(lx + 0.02, ly + 0.02, lz + 0.5),
                       integrator="euler", contact=scene.contact, friction_limit="edem", skin=dem_skin(),
                       threads=threads, rolling=scene.rolling_model,
                       watch_overlap=WATCH_OVERLAP, **extra)
    steel = 1
    planes = [((0, 0, 0), (0, 0, 1), steel), ((0, 0, 0), (1, 0, 0), steel), ((lx, 0, 0), (-1, 0, 0), steel),
              ((0, 0, 0), (0, 1, 0), steel), ((0, ly, 0), (0, -1, 0), steel)]
    return Engine(cfg, pair_table(scene), planes=planes, meshes=meshes, **kw)


def cone_mesh(diameter=0.1, height=0.1, nseg=64):
    """The peers' tool (tools/make_tool_stl.py): a closed cone, tip at the origin, base disc at z = height."""
    r = diameter / 2.0
    ang = 2 * np.pi * np.arange(nseg) / nseg
    verts = np.vstack([[0.0, 0.0, 0.0], [0.0, 0.0, height],
                       np.stack([r * np.cos(ang), r * np.sin(ang), np.full(nseg, height)], axis=1)])
    i = np.arange(nseg)
    a, b = 2 + i, 2 + (i + 1) % nseg
    tris = np.concatenate([np.stack([np.zeros(nseg, int), b, a], 1), np.stack([np.ones(nseg, int), a, b], 1)])
    return verts, tris


def with_cone(bed: Bed, tip_depth: float = 0.025, speed: float = 0.1):
    """The bed with the cone's tip ``tip_depth`` below the bed top at the box centre, moving down at ``speed``.

    Spheres the cone would overlap are removed (a hole the shape of the tool), so the mesh contacts start
    gentle but the candidate lists are those of a tool in the bed. Returns ``(bed, meshes)``.
    """
    lx, ly, _ = bed.box
    top = float(np.percentile(bed.pos[:, 2] + bed.radius, 99))
    tip = np.array([lx / 2, ly / 2, top - tip_depth])
    verts, tris = cone_mesh()
    tan_a = 0.5  # base radius / height
    cos_a = 1.0 / math.sqrt(1.0 + tan_a**2)
    rel = bed.pos - tip
    rho = np.hypot(rel[:, 0], rel[:, 1])
    gap = (rho - np.maximum(rel[:, 2], 0.0) * tan_a) * cos_a
    below = rel[:, 2] < 0
    gap = np.where(below, np.hypot(rho, rel[:, 2]), gap)
    keep = gap > 1.05 * bed.radius
    nb = dataclasses.replace(bed, pos=bed.pos[keep], radius=bed.radius[keep], vel=bed.vel[keep],
                             omega=bed.omega[keep], body=np.arange(int(keep.sum())), restart=None,
                             source=bed.source + " + cone hole")
    return nb, [(verts + tip, tris, 1, [0.0], [[0.0, 0.0, -speed]])]


def output_costs(eng, reps: int = 5) -> dict:
    """Seconds per call of the state queries an output frame uses, and of one gzip-4 H5MD-like frame write."""
    import h5py

    pc = time.perf_counter
    out = {}
    for name, fn in (("spheres()", eng.spheres), ("bodies()", eng.bodies), ("get_state()", eng.get_state),
                     ("kinetic_energy()", eng.kinetic_energy)):
        t0 = pc()
        for _ in range(reps):
            fn()
        out[name] = (pc() - t0) / reps
    sp, bo = eng.spheres(), eng.bodies()
    with tempfile.TemporaryDirectory() as d:
        with h5py.File(Path(d) / "frame.h5", "w") as f:
            n = len(sp["pos"])
            dsets = [f.create_dataset(k, shape=(0, n, 3), maxshape=(None, n, 3), chunks=(1, n, 3), dtype="f8",
                                      compression="gzip", compression_opts=4) for k in ("position", "velocity")]
            t0 = pc()
            for r in range(reps):
                for ds, arr in zip(dsets, (sp["pos"], np.repeat(bo["vel"], 1, axis=0)), strict=True):
                    ds.resize(r + 1, axis=0)
                    ds[r] = arr
                f.flush()
            out["h5 frame (position+velocity, gzip 4)"] = (pc() - t0) / reps
    return out


def morton_order(pos: np.ndarray, cell: float) -> np.ndarray:
    """Permutation sorting points by the Z-order (Morton) key of their cell."""
    c = np.floor((pos - pos.min(axis=0)) / cell).astype(np.uint64)
    key = np.zeros(len(pos), np.uint64)
    for bit in range(21):
        for d in range(3):
            key |= ((c[:, d] >> np.uint64(bit)) & np.uint64(1)) << np.uint64(3 * bit + d)
    return np.argsort(key, kind="stable")


def _rss_now_mb() -> float:
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    except OSError:
        return float("nan")


def _process_age_s() -> float:
    """Seconds since this process started (Linux /proc; NaN elsewhere)."""
    try:
        with open("/proc/self/stat") as f:
            start_ticks = int(f.read().rsplit(")", 1)[1].split()[19])
        with open("/proc/uptime") as f:
            up = float(f.read().split()[0])
        return up - start_ticks / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return float("nan")


def _peak_rss_mb() -> float:
    ru = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return ru / 1024.0 if sys.platform != "darwin" else ru / 2**20


def state_bytes(eng) -> int:
    """Bytes held in the engine's numpy arrays (state, lists, histories)."""
    return eng.state_bytes()


def measure_dem(scene: Scene, threads: int | None, steps: int | None = None, bed: Bed | None = None,
                work=None, order: str = "as-given", relax: int = 0) -> DemResult:
    """Build the engine on the scene's bed, take one untimed step (+ ``relax`` more), time ``steps`` steps.

    ``relax``: untimed steps that let the peer's bed relax into dem-run's contact law first (the SJKR-settled
    bed is not quite in JKR equilibrium; see docs/dem_performance.md). Runs in this process.
    """
    steps = scene.steps if steps is None else int(steps)
    if bed is None:
        bed = load_bed(scene, work)
    import numba

    from dem_run.kernels import integrate  # noqa: F401  (numba and the kernel modules count as baseline)

    base_rss = _rss_now_mb()
    eng = make_engine(scene, bed, threads, order=order)
    t0 = time.perf_counter()
    eng.run(1)
    first = time.perf_counter() - t0
    ready = _process_age_s()
    if relax > 0:
        eng.run(int(relax))
    t0 = time.perf_counter()
    c0 = time.process_time()
    eng.run(steps)
    wall = time.perf_counter() - t0
    cpu = time.process_time() - c0

    nthreads = numba.get_num_threads()
    ns = eng.n_spheres
    return DemResult(scene=scene.name, particles=ns, threads=nthreads, steps=steps, wall_s=wall,
                     particle_steps_per_s=ns * steps / wall if wall > 0 else float("nan"),
                     peak_rss_mb=_peak_rss_mb(), baseline_rss_mb=base_rss, state_mb=state_bytes(eng) / 2**20,
                     first_step_s=first, bed_source=bed.source, contact=scene.contact,
                     extra=dict(pairs_in_list=eng.list_sizes()["pairs"], kinetic_energy_J=eng.kinetic_energy(),
                                order=order, since_start_s=ready, cpu_s=cpu, relax_steps=int(relax),
                                sort_interval=int(getattr(eng.cfg, "sort_interval", 0)), skin_m=eng.skin,
                                threading_layer=numba.threading_layer(),
                                cpu_share=cpu / wall / max(nthreads, 1) if wall > 0 else None))


def measure_dem_subprocess(scene: str, threads: int, steps: int | None = None, work=None,
                           env: dict | None = None, timeout: float | None = None, relax: int = 0) -> dict:
    """:func:`measure_dem` in a fresh Python process (so its peak RSS is this run's alone); returns the JSON."""
    cmd = [sys.executable, "-m", "dem_run.bench", scene, "--threads", str(threads), "--json"]
    if steps is not None:
        cmd += ["--steps", str(steps)]
    if work is not None:
        cmd += ["--work", str(work)]
    if relax:
        cmd += ["--relax", str(int(relax))]
    e = dict(os.environ, **(env or {}))
    e.setdefault("NUMBA_CACHE_DIR", str(repo_root() / ".numba_cache"))
    t0 = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True, env=e, timeout=timeout, cwd=repo_root())
    wall = time.perf_counter() - t0
    if p.returncode != 0:
        last = (p.stderr.strip().splitlines() or ["(no output)"])[-1]
        raise SimulationError(f"bench: dem-run worker for {scene} ({threads} threads) failed: {last}")
    out = json.loads(p.stdout)
    out["process_wall_s"] = wall
    return out


def measure_peer(scene: Scene, procs: int, work=None, steps: int | None = None) -> PeerResult:
    """Time the scene's LIGGGHTS deck with ``procs`` MPI ranks (same bed / insertion as dem-run gets)."""
    if not liggghts_available():
        raise InputError("bench: liggghts is not installed (apt-get install liggghts openmpi-bin)")
    work = work_dir(work)
    base = get_scene(scene.bed_name) if scene.bed else scene
    steps = scene.steps if steps is None else int(steps)
    logs = work / "logs"
    logs.mkdir(exist_ok=True)
    stamp = time.strftime("%Y%m%dT%H%M%S")
    log_path = logs / f"liggghts_{scene.name}_np{procs}_{stamp}_{os.getpid()}.log"
    lx, ly, lz = scene.box
    coh, rf = ("sjkr", "cdt") if scene.contact != "hertz-mindlin" else ("off", "off")
    if scene.kind == "clumps":
        var = dict(Nc=scene.count, Lx=lx, Ly=ly, Lz=lz, nbench=steps, coh=coh, rf=rf)
        text, rss, share = run_liggghts("ms_test.in", var, procs, log_path)
    else:
        settle_with_liggghts(base, work)
        restart = _bed_paths(work, base.name)["restart"]
        var = dict(restart=restart, Lx=lx, Ly=ly, nsteps=steps, coh=coh, rf=rf, tag=f"bench-{scene.name}")
        text, rss, share = run_liggghts("bench_bed.in", var, procs, log_path)
    return _peer_result(text, steps, rss, share, log_path)


def _peer_result(text: str, steps: int, rss: float, share, log_path: Path) -> PeerResult:
    """The PeerResult of a LIGGGHTS log: its last "Loop time" line for ``steps`` steps."""
    loops = [t for t in parse_loop_times(text) if t[2] == int(steps)]
    if not loops:
        raise SimulationError(f"bench: no 'Loop time ... for {steps} steps' line in {log_path}")
    loop_s, np_, st, atoms = loops[-1]
    return PeerResult(name="liggghts", processes=np_, particles=atoms, steps=st, loop_s=loop_s,
                      particle_steps_per_s=atoms * st / loop_s if loop_s > 0 else float("nan"), peak_rss_mb=rss,
                      log=str(log_path), cpu_share=share)


def write_liggghts_data(bed: Bed, path: Path, density: float) -> Path:
    """The bed's spheres as a LIGGGHTS ``read_data`` file (atom_style granular: id type diameter density x y z;
    soil = type 1), positions and velocities; written to a temporary name, then renamed."""
    lx, ly, lz = bed.box
    n = bed.n_spheres
    ids = np.arange(1, n + 1)
    atoms = np.column_stack([ids, np.ones(n), 2.0 * bed.radius, np.full(n, density), bed.pos])
    vel = np.column_stack([ids, bed.vel, bed.omega])
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w") as f:
        f.write(f"LIGGGHTS data file from dem_run.bench ({bed.source})\n\n{n} atoms\n2 atom types\n\n"
                f"0.0 {lx!r} xlo xhi\n0.0 {ly!r} ylo yhi\n0.0 {lz!r} zlo zhi\n\nAtoms\n\n")
        np.savetxt(f, atoms, fmt=["%d", "%d", "%.17g", "%.17g", "%.17g", "%.17g", "%.17g"])
        f.write("\nVelocities\n\n")
        np.savetxt(f, vel, fmt=["%d"] + ["%.17g"] * 6)
    os.replace(tmp, path)
    return path


def measure_peer_bed(bed: Bed, procs: int, steps: int, relax: int = 100, contact: str = "jkr",
                     work=None) -> PeerResult:
    """Time LIGGGHTS on an arbitrary bed of single spheres (bench_data.in: the bed as a data file, ``relax``
    untimed steps, then ``steps`` timed ones); the same walls, materials and time step as the bed scenes."""
    if not liggghts_available():
        raise InputError("bench: liggghts is not installed (apt-get install liggghts openmpi-bin)")
    from dem_run import materials

    work = work_dir(work)
    beds = work / "beds"
    beds.mkdir(parents=True, exist_ok=True)
    logs = work / "logs"
    logs.mkdir(exist_ok=True)
    density = float(materials.TABLE3_MATERIALS[0].density)
    data = write_liggghts_data(bed, beds / f"scaled_{bed.n_spheres}_{os.getpid()}.data", density)
    stamp = time.strftime("%Y%m%dT%H%M%S")
    log_path = logs / f"liggghts_data{bed.n_spheres}_np{procs}_{stamp}_{os.getpid()}.log"
    coh, rf = ("sjkr", "cdt") if contact != "hertz-mindlin" else ("off", "off")
    var = dict(data=data, Lx=bed.box[0], Ly=bed.box[1], nrelax=int(relax), nsteps=int(steps), coh=coh, rf=rf,
               tag=f"data-{bed.n_spheres}")
    try:
        text, rss, share = run_liggghts("bench_data.in", var, procs, log_path)
    finally:
        data.unlink(missing_ok=True)
    return _peer_result(text, steps, rss, share, log_path)


def result_json(dem: DemResult | dict, peer: PeerResult | None) -> dict:
    """The result as JSON: scene, particles, threads, particle_steps_per_s, peak_rss_mb, peer{...}, ratio (+ detail)."""
    d = dataclasses.asdict(dem) if isinstance(dem, DemResult) else dict(dem)
    out = {"schema": SCHEMA, "scene": d["scene"], "particles": d["particles"], "threads": d["threads"],
           "particle_steps_per_s": d["particle_steps_per_s"], "peak_rss_mb": d["peak_rss_mb"]}
    out["detail"] = {k: v for k, v in d.items() if k not in out}
    if peer is not None:
        out["peer"] = {"name": peer.name, "processes": peer.processes, "particle_steps_per_s":
                       peer.particle_steps_per_s, "peak_rss_mb": peer.peak_rss_mb, "particles": peer.particles,
                       "steps": peer.steps, "loop_s": peer.loop_s, "log": peer.log,
                       "cpu_share": peer.cpu_share}
        out["ratio"] = d["particle_steps_per_s"] / peer.particle_steps_per_s
        out["rss_ratio"] = d["peak_rss_mb"] / peer.peak_rss_mb if peer.peak_rss_mb > 0 else None
    return out


# ---------------------------------------------------------------------------------------------- profiling
def profile_engine(eng, steps: int) -> dict:
    """Where the time of a step goes (:meth:`dem_run.engine.Engine.profile`, semi-implicit Euler only)."""
    return eng.profile(steps)


# ---------------------------------------------------------------------------------------------- command
@click.command("bench")
@click.argument("scene", type=click.Choice(sorted(SCENES)))
@click.option("--threads", type=click.IntRange(1, 1024), default=1, show_default=True,
              help="dem-run threads (and LIGGGHTS MPI processes with --peer)")
@click.option("--peer", type=click.Choice(["liggghts"]), default=None,
              help="also time the peer on the same bed, right after dem-run (left out, with a warning, where "
                   "LIGGGHTS is not installed)")
@click.option("--steps", type=click.IntRange(1), default=None, help="timed steps (default: the scene's)")
@click.option("--relax", type=click.IntRange(0), default=0, show_default=True,
              help="untimed dem-run steps before the timing (the peer's bed relaxing into dem-run's contact law)")
@click.option("--work", type=click.Path(file_okay=False), default=None,
              help="folder for the cached beds and peer logs [default: $DEM_BENCH_WORK or the checkout's "
                   "build/dem_bench]")
@click.option("--json", "as_json", is_flag=True, help="print the result as one JSON object on stdout")
@click.option("-o", "--out", type=click.Path(dir_okay=False, writable=True), default=None,
              help="also write the JSON to this file (atomically)")
def bench(scene, threads, peer, steps, relax, work, as_json, out):
    """Particle-steps per second and peak memory of dem-run on a benchmark SCENE (beside LIGGGHTS with --peer).

    SCENE: bed20k, bed50k, bed20k-plain (Hertz-Mindlin only), clumps7k, or tiny (tests). The bed is settled
    once by LIGGGHTS where it is installed (else by dem-run from a lattice; clumps7k needs LIGGGHTS) and cached
    in the work folder. The LIGGGHTS decks are the checkout's benchmarks/peers ($DEM_BENCH_PEERS);
    DEM_BENCH_NO_PEER=1 hides LIGGGHTS, DEM_BENCH_SKIN sets dem-run's skin [m] (docs/dem_performance.md).
    """
    sc = get_scene(scene)
    res = measure_dem(sc, threads, steps, work=work, relax=relax)
    pres = None
    if peer == "liggghts":
        if not liggghts_available():
            log.warning("liggghts is not installed: the peer part is left out")
        elif sc.peer is None:
            raise InputError(f"bench: scene {scene} has no LIGGGHTS deck; use one of {', '.join(BENCH_SCENES)}")
        else:
            pres = measure_peer(sc, threads, work=work, steps=res.steps)
    obj = result_json(res, pres)
    if out:
        from beakplanter.atomic import atomic_open

        with atomic_open(out, "w") as f:
            json.dump(obj, f, indent=1)
    if as_json:
        click.echo(json.dumps(obj))
    else:
        line = (f"{scene}: {res.particles} spheres, {res.threads} thread(s): {res.particle_steps_per_s:.3g} "
                f"particle-steps/s, peak RSS {res.peak_rss_mb:.0f} MB")
        if pres is not None:
            line += (f"; liggghts {pres.processes} proc: {pres.particle_steps_per_s:.3g} particle-steps/s, "
                     f"peak RSS {pres.peak_rss_mb:.0f} MB; ratio {obj['ratio']:.2f}")
        click.echo(line)


def _tmp_cache_env() -> dict:
    """Environment with an empty numba cache folder (for first-run JIT timings)."""
    return {"NUMBA_CACHE_DIR": tempfile.mkdtemp(prefix="dem_bench_numba_")}


if __name__ == "__main__":
    from beakplanter import cli as _opts

    _opts.entry(bench, "dem-run bench")()
